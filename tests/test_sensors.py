"""The sensors a controller reads: transducer noise of the set standard deviation, encoder quantisation by
rounding (not floor), read at the control sample from the plant's state (cosim._sense)."""

import numpy as np
import pytest

from boomsim.cosim import Simulation
from boomsim.scenario import load_scenario

from conftest import SCENARIOS


class Recorder:
    """A Python controller that keeps every reading it is given and shuts every valve."""

    name = "recorder"
    telemetry_names = ()

    def __init__(self):
        self.rows = []

    def reset(self, info):
        self.rows.clear()

    def step(self, t, sensors, volts):
        self.rows.append(sensors.values.copy())
        volts[:] = 0.0

    def telemetry(self, out):
        pass


def _readings(*overrides):
    s = load_scenario(SCENARIOS / "valves_closed_hold.toml", ["run.duration=2.0", *overrides])
    rec = Recorder()
    r = Simulation(s, controller=rec).run()
    return np.array(rec.rows), r


def test_pressure_noise_has_the_set_standard_deviation_and_no_bias():
    std = 2.0e4
    sensed, r = _readings(f"sensors.pressure_noise={std}")
    n = len(r.plant.names)
    for i, c in enumerate(r.plant.names):
        err = sensed[:, n + i] - r.column(f"{c}.p_head_Pa")
        assert np.std(err) == pytest.approx(std, rel=0.05), c          # 2001 samples: sd within ~3 %
        assert abs(np.mean(err)) < 4 * std / np.sqrt(len(err)), c
    clean, r0 = _readings()
    assert np.array_equal(clean[:, n], r0.column(f"{r0.plant.names[0]}.p_head_Pa"))   # no noise: the plant's


def test_every_transducer_has_noise_of_its_own():
    """Each pressure transducer (head and rod of each cylinder, the supply) draws its own noise: the errors
    of any two are uncorrelated (2001 samples: |r| < 0.1 at 4.5 standard errors), each of the set size."""
    std = 2.0e4
    sensed, r = _readings(f"sensors.pressure_noise={std}")
    n = len(r.plant.names)
    truth = [r.column(f"{c}.p_head_Pa") for c in r.plant.names] + [r.column(f"{c}.p_rod_Pa") for c in r.plant.names]
    truth.append(r.column("supply.p_Pa"))
    errors = np.array([sensed[:, n + k] - truth[k] for k in range(2 * n + 1)])
    assert np.allclose(np.std(errors, axis=1), std, rtol=0.06)
    corr = np.corrcoef(errors)
    off_diagonal = corr[~np.eye(len(corr), dtype=bool)]
    assert np.max(np.abs(off_diagonal)) < 0.1, np.max(np.abs(off_diagonal))


def test_encoder_quantisation_rounds_to_the_nearest_step():
    res = 1.0e-3
    sensed, r = _readings(f"sensors.angle_resolution={res}")
    for i, c in enumerate(r.plant.names):
        err = sensed[:, i] - r.column(f"{c}.q_rad")
        assert np.all(np.abs(err) <= res / 2 + 1e-12), c                # floor would reach a whole step
        assert np.allclose(sensed[:, i] / res, np.round(sensed[:, i] / res))
    # the three joints' quantisation errors together: rounding is unbiased, floor biased by -res/2
    all_err = np.concatenate([sensed[:, i] - r.column(f"{c}.q_rad") for i, c in enumerate(r.plant.names)])
    assert abs(np.mean(all_err)) < 0.25 * res


class Counter(Recorder):
    """Commands valve 1 of the first cylinder with the sample's index (x 0.01 V: below the deadband, so the
    plant stays as it is) and records what it commanded, in `rows`."""

    name = "counter"

    def step(self, t, sensors, volts):
        volts[:] = 0.0
        volts[0, 0] = 0.01 * (len(self.rows) + 1)
        self.rows.append(volts[0, 0])


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_a_computation_delay_holds_each_command_back_that_many_samples(delay):
    s = load_scenario(SCENARIOS / "valves_closed_hold.toml", ["run.duration=0.05", f"run.computation_delay={delay}"])
    ctrl = Counter()
    r = Simulation(s, controller=ctrl).run()
    applied = r.column(f"{r.plant.names[0]}.u_v1_V")           # one row per control sample here
    sent = np.array(ctrl.rows)
    assert len(applied) == len(sent) == 51
    assert np.array_equal(applied[delay:], sent[:len(sent) - delay])
    assert np.all(applied[:delay] == 0.0)                      # nothing was computed yet: valves shut


def test_pressure_transducer_bandwidth_is_a_first_order_lag():
    """The bench rings at its hydraulic natural frequency f_n; a transducer of bandwidth f_c reads that
    ringing at the first-order gain 1 / sqrt(1 + (f_n / f_c)^2) and phase -atan(f_n / f_c)."""
    f_c = 40.0                     # the bench rings at ~37 Hz: gain ~0.74
    s = load_scenario(SCENARIOS / "bench_natural_frequency.toml", ["run.duration=0.3", "run.control_rate=10000.0",
                                                                   f"sensors.pressure_bandwidth={f_c}"])
    rec = Recorder()
    r = Simulation(s, controller=rec).run()
    sensed = np.array(rec.rows)[:, 1]
    t = np.arange(len(sensed)) * 1e-4                               # the control samples
    at = np.searchsorted(r.column("time_s"), t - 1e-9)
    true = r.column("bench.p_head_Pa")[at]
    late = t > 0.1                                                   # the filter's start-up has died out
    a, b = true[late] - true[late].mean(), sensed[late] - sensed[late].mean()
    spectrum = np.abs(np.fft.rfft(a))
    f = np.fft.rfftfreq(len(a), t[1] - t[0])
    f_n = f[np.argmax(spectrum[1:]) + 1]
    gain = 1.0 / np.sqrt(1.0 + (f_n / f_c) ** 2)
    assert 0.2 < gain < 0.9                                          # the test sits where the lag shows
    assert np.std(b) / np.std(a) == pytest.approx(gain, rel=0.05)
    lag = np.angle(np.fft.rfft(b)[np.argmax(spectrum[1:]) + 1] / np.fft.rfft(a)[np.argmax(spectrum[1:]) + 1])
    assert -lag == pytest.approx(np.arctan(f_n / f_c), abs=0.1)
