"""Faults in the plant and its sensors (`boomsim.faults`): each kind changes the plant as its physics says,
the fault-free plant is untouched, and bad [[faults]] entries are one-line errors naming the field."""

import math

import numpy as np
import pytest

from boomsim.cli import main
from boomsim.cosim import Simulation
from boomsim.scenario import load_scenario

from conftest import SCENARIOS, assert_input_error

OPEN_LOOP = SCENARIOS / "open_loop_boom_raise_lower.toml"      # scripted: v2 + v5 from 0.5 s, shut at 2.5 s


def _run(faults: str, path=OPEN_LOOP, sets=(), controller=None, duration=3.0):
    s = load_scenario(path, [f"run.duration={duration}", f"faults=[{faults}]", *sets])
    sim = Simulation(s, controller)
    return sim, sim.run()


def _after(r, name, t0, t1=math.inf):
    t = r.column("time_s")
    return r.column(name)[(t >= t0) & (t < t1)]


def test_a_stuck_closed_cartridge_passes_nothing_whatever_its_command():
    _, r = _run('{kind = "stuck_closed", target = "boom.v2", start = 1.0}')
    assert np.max(_after(r, "boom.u_v2_V", 1.0, 2.5)) == 4.0             # still commanded open
    assert np.all(_after(r, "boom.x_v2", 1.0) == 0.0) and np.all(_after(r, "boom.q_v2_m3_s", 1.001) == 0.0)
    assert np.max(_after(r, "boom.x_v2", 0.8, 1.0)) > 0.3                 # it was open before
    assert r.summary["faults"][0]["applied"] and r.column("fault.1.active")[-1] == 1.0


def test_stuck_holds_the_opening_it_had_and_stuck_open_the_one_given_until_the_end():
    _, r = _run('{kind = "stuck", target = "boom.v2", start = 1.0, end = 2.8}')
    held = _after(r, "boom.x_v2", 1.0, 2.8)
    assert np.ptp(held) == 0.0 and held[0] > 0.3                          # through the 2.5 s shut command
    assert _after(r, "boom.x_v2", 2.95)[-1] < 0.01                        # released: it closes
    _, r = _run('{kind = "stuck_open", target = "boom.v1", start = 0.2, opening = 0.25}')
    assert np.all(_after(r, "boom.x_v1", 0.2) == 0.25)                     # v1 is never commanded here


def test_a_leaking_seat_passes_its_fraction_of_rated_flow_by_the_orifice_law():
    """v1 shut throughout (head -> tank): with a leaking fault it passes fraction * Q_rated sqrt(dp / dp_rated)
    while the drop is well inside the turbulent range."""
    sim, r = _run('{kind = "leaking", target = "boom.v1", start = 0.0, fraction = 0.02}', duration=1.0)
    valve = sim.plant.valves[sim.plant.names.index("boom")][0]
    dp = r.column("boom.p_head_Pa") - sim.scenario.hydraulics.fluid.tank_pressure
    q = r.column("boom.q_v1_m3_s")
    sel = dp > 1e6
    assert sel.sum() > 500
    expected = 0.02 * valve.rated_flow * np.sqrt(dp[sel] / valve.rated_pressure_drop)
    assert np.allclose(q[sel], expected, rtol=0.01)
    _, clean = _run("", duration=1.0)
    assert np.all(clean.column("boom.q_v1_m3_s") == 0.0)


def test_a_slow_poppet_rises_factor_times_slower():
    def rise(faults):
        _, r = _run(faults, duration=1.5)
        t, x = r.column("time_s"), r.column("boom.x_v5")
        final = x[(t > 1.4)].mean()
        return t[np.argmax(x >= 0.63 * final)] - 0.5
    fast = rise("")
    slow = rise('{kind = "slow", target = "boom.v5", start = 0.0, factor = 4.0}')
    assert slow / fast == pytest.approx(4.0, rel=0.1)


def test_a_shifted_deadband_keeps_a_cartridge_shut_below_it():
    # v2 is commanded 4 V: with its 0.5 V deadband moved up 4 V it stays shut, 3 V up it opens less
    _, r = _run('{kind = "deadband_shift", target = "boom.v2", start = 0.0, shift = 4.0}')
    assert np.all(r.column("boom.x_v2") == 0.0)
    _, shifted = _run('{kind = "deadband_shift", target = "boom.v2", start = 0.0, shift = 3.0}')
    _, clean = _run("")
    assert 0.0 < np.max(shifted.column("boom.x_v2")) < 0.5 * np.max(clean.column("boom.x_v2"))


def test_an_external_leak_sinks_the_held_boom_and_its_loss_is_in_the_ledger():
    """All valves shut (valves_closed_hold): a leak from the boom head to tank of Q at P loses c (p - p_t)^2
    per second, c = Q / P, and the boom sinks; without it the boom holds."""
    path = SCENARIOS / "valves_closed_hold.toml"
    flow, pressure = 2e-6, 5e6
    sim, r = _run(f'{{kind = "external_leak", target = "boom.cylinder", start = 0.5, chamber = "head", '
                  f'flow = {flow}, pressure = {pressure}}}', path=path, duration=2.0)
    _, clean = _run("", path=path, duration=2.0)
    sink = r.column("boom.q_rad")[-1] - r.column("boom.q_rad")[0]
    held = clean.column("boom.q_rad")[-1] - clean.column("boom.q_rad")[0]
    assert sink < -10 * abs(held) and sink < -1e-3
    # the ledger's leakage loss against the run's own pressures: every seal's, and the fault's from 0.5 s
    t = r.column("time_s")
    pt = sim.scenario.hydraulics.fluid.tank_pressure
    dt = np.diff(t)[0]
    power = np.zeros_like(t)
    for c, cyl in sim.scenario.hydraulics.cylinders.items():
        p1, p2 = r.column(f"{c}.p_head_Pa"), r.column(f"{c}.p_rod_Pa")
        power += cyl.internal_leakage * (p1 - p2) ** 2 + cyl.external_leakage * ((p1 - pt) ** 2 + (p2 - pt) ** 2)
    fault = (flow / pressure) * (r.column("boom.p_head_Pa") - pt) ** 2 * (t >= 0.5)
    assert np.sum(fault[1:]) * dt > 0.5 * np.sum(power[1:]) * dt          # the fault's loss is no detail
    assert r.summary["energy"]["loss_leakage_J"] == pytest.approx(np.sum((power + fault)[1:]) * dt, rel=0.01)


def test_an_internal_leak_lets_the_chambers_meet():
    path = SCENARIOS / "valves_closed_hold.toml"
    _, r = _run('{kind = "internal_leak", target = "boom.cylinder", start = 0.0, flow = 1e-5, pressure = 1e6}',
                path=path, duration=2.0)
    gap = r.column("boom.p_head_Pa") - r.column("boom.p_rod_Pa")
    _, clean = _run("", path=path, duration=2.0)
    gap0 = clean.column("boom.p_head_Pa") - clean.column("boom.p_rod_Pa")
    assert r.column("boom.q_rad")[-1] < clean.column("boom.q_rad")[-1] - 1e-3      # the boom sinks
    assert abs(gap[-1]) < abs(gap0[-1])


class _Recorder:
    """A controller that keeps every reading it is given (and shuts every valve)."""

    name = "recorder"
    telemetry_names = ()

    def __init__(self):
        self.t, self.readings = [], []

    def reset(self, info):
        self.t, self.readings = [], []

    def step(self, t, sensors, volts):
        volts[:] = 0.0
        self.t.append(t)
        self.readings.append(sensors.values.copy())

    def telemetry(self, out):
        pass


@pytest.mark.parametrize("fault,check", [
    ('{kind = "dropout", target = "boom.p_head", start = 0.5}', lambda v, true, t: np.all(np.isnan(v[t >= 0.5]))),
    ('{kind = "dropout", target = "boom.q", start = 0.5}', lambda v, true, t: np.ptp(v[t >= 0.5]) == 0.0),
    ('{kind = "stuck", target = "supply.p", start = 0.5}', lambda v, true, t: np.ptp(v[t >= 0.5]) == 0.0),
    ('{kind = "bias", target = "boom.p_rod", start = 0.5, end = 1.0, offset = 2e5}',
     lambda v, true, t: np.allclose((v - true)[(t >= 0.5) & (t < 1.0)], 2e5) and np.allclose(v[t >= 1.0],
                                                                                             true[t >= 1.0])),
    ('{kind = "drift", target = "boom.q", start = 0.5, rate = 0.01}',
     lambda v, true, t: np.allclose((v - true)[t >= 0.5], 0.01 * (t[t >= 0.5] - 0.5), atol=1e-12)),
    ('{kind = "noise_burst", target = "boom.p_head", start = 0.5, std = 5e4}',
     lambda v, true, t: 4.5e4 < np.std((v - true)[t >= 0.5]) < 5.5e4 and np.all(v[t < 0.5] == true[t < 0.5])),
])
def test_a_faulty_sensor_reads_what_its_fault_says(fault, check):
    """The controller's readings against the plant's own values (no sensor noise or quantisation here)."""
    target = fault.split('target = "')[1].split('"')[0]
    rec = _Recorder()
    sim, r = _run(fault, sets=["sensors.angle_resolution=0.0"], controller=rec, duration=1.5)
    t = np.array(rec.t)
    v = np.array(rec.readings)
    n = len(sim.plant.names)
    from boomsim.faults import sensor_index
    j = sensor_index(target, sim.plant.names)
    column = {"q": "q_rad", "p_head": "p_head_Pa", "p_rod": "p_rod_Pa"}
    name = "supply.p_Pa" if target == "supply.p" else f"{target.split('.')[0]}.{column[target.split('.')[1]]}"
    true = np.interp(t, r.column("time_s"), r.column(name))
    assert check(v[:, j], true, t)
    others = [k for k in range(3 * n + 1) if k != j]
    assert not np.any(np.isnan(v[:, others]))


def test_supply_faults_act_on_the_pump_and_relief():
    path = SCENARIOS / "paper_boom_50lb.toml"
    # a dead-headed line keeps its pressure when the setting falls; once the boom draws oil (from 0.5 s) the
    # pump holds the new setting, less its regulation band under flow
    _, r = _run('{kind = "pressure_drop", target = "supply", start = 0.2, pressure = 3.5e6}', path=path,
                duration=2.0)
    assert np.all(_after(r, "supply.p_Pa", 0.2, 0.5) > 6.9e6)
    late = _after(r, "supply.p_Pa", 1.2)
    assert np.max(late) < 3.5e6 + 1e4 and np.min(late) > 3.0e6
    _, r = _run('{kind = "relief_stuck_open", target = "supply", start = 0.2}', path=path, duration=0.5)
    assert np.max(_after(r, "supply.p_Pa", 0.4)) < 2e6
    _, r = _run('{kind = "flow_loss", target = "supply", start = 0.0, max_flow = 2e-5}', path=path, duration=2.0)
    assert np.max(r.column("supply.q_pump_m3_s")) <= 2e-5 * (1 + 1e-12)


def test_spool_faults_act_on_the_baselines_valve():
    path = SCENARIOS / "paper_boom_50lb.toml"
    _, r = _run('{kind = "stuck_closed", target = "boom.spool", start = 0.0}', path=path,
                sets=["control.controller=4way-arc"], duration=1.5)
    assert r.summary["valve_block"] == "four_way_spool"
    assert all(np.all(r.column(f"boom.x_v{c}") == 0.0) for c in (1, 2, 4, 5))
    assert np.max(np.abs(r.column("boom.u_v1_V"))) > 1.0                     # commanded, it did not move
    # v3 has no edge on a spool: the run says so instead of pretending
    _, r = _run('{kind = "stuck_closed", target = "boom.v3", start = 0.0}', path=path,
                sets=["control.controller=pid"], duration=0.2)
    assert r.summary["faults"][0]["applied"] is False and "cross port" in r.summary["faults"][0]["not_applied_because"]
    assert np.all(r.column("fault.1.active") == 0.0)


def test_a_reset_plant_starts_without_its_faults_and_runs_them_again_the_same():
    sim, r = _run('{kind = "stuck_closed", target = "boom.v2", start = 1.0}', duration=1.5)
    boom = sim.plant.names.index("boom")
    held = sim.plant.net.x_forced
    assert held[boom, 1] == 0.0 and np.sum(held >= 0.0) == 1          # v2 of the boom, and nothing else
    sim.plant.reset()
    assert np.all(sim.plant.net.x_forced == -1.0)
    again = sim.run()
    assert np.array_equal(again.signals, r.signals, equal_nan=True)      # the same run, fault and all


BAD_FAULTS = [
    ('{kind = "melted", target = "boom.v2", start = 1.0}', "faults[0].kind"),
    ('{kind = "stuck_closed", target = "boom.v6", start = 1.0}', "faults[0].target"),
    ('{kind = "stuck_closed", target = "boom.p_head", start = 1.0}', "faults[0].target"),
    ('{kind = "stuck_closed", target = "boom.v2"}', "faults[0].start"),
    ('{kind = "stuck_closed", target = "boom.v2", start = 3.0}', "faults[0].start"),
    ('{kind = "stuck_closed", target = "boom.v2", start = 1.0, end = 0.5}', "faults[0].end"),
    ('{kind = "leaking", target = "boom.v2", start = 1.0, fraction = 1.5}', "faults[0].fraction"),
    ('{kind = "leaking", target = "boom.v2", start = 1.0}', "faults[0].fraction"),
    ('{kind = "slow", target = "boom.v2", start = 1.0, factor = 2.0, colour = 1}', "faults[0].colour"),
    ('{kind = "stuck_closed", target = "boom.v2", start = 0.5, end = 1.5}, '
     '{kind = "leaking", target = "boom.v2", start = 1.0, fraction = 0.1}', "faults[1].start"),
    ('{kind = "stuck_closed", target = "boom.spool", start = 1.0}', "faults[0].target"),
    ('{kind = "external_leak", target = "boom.cylinder", start = 1.0, chamber = "piston", flow = 1e-6}',
     "faults[0].chamber"),
]


@pytest.mark.parametrize("entries,field", BAD_FAULTS)
def test_a_bad_fault_is_one_line_naming_the_field(entries, field, capsys, tmp_path):
    code = main(["check", str(OPEN_LOOP), "--set", "run.duration=3.0", "--set", f"faults=[{entries}]"])
    assert_input_error(code, capsys, field)


def test_a_sweep_axis_names_a_faults_field(tmp_path):
    from boomsim.sweep import expand, load_sweep
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'name = "s"\nscenario = "{OPEN_LOOP}"\n'
                     '[set]\n"run.duration" = 3.0\n'
                     'faults = [{ kind = "stuck_closed", target = "boom.v2", start = 1.0 }]\n'
                     '[axes.onset]\nkey = "faults.0.start"\nvalues = [0.5, 1.0, 2.0]\n')
    runs = expand(load_sweep(sweep))
    assert [r.raw["faults"][0]["start"] for r in runs] == [0.5, 1.0, 2.0]
    assert len({r.run_id for r in runs}) == 3


def test_the_summary_says_what_the_rest_of_the_cycle_cost_after_the_first_fault():
    """Errors and supply energy from the first fault's step on, against the same from the signals."""
    sim, r = _run('{kind = "leaking", target = "boom.v5", start = 1.2, fraction = 0.1}, '
                  '{kind = "stuck_closed", target = "boom.v2", start = 2.0}', path=SCENARIOS / "paper_boom_50lb.toml",
                  duration=3.0)
    t = r.column("time_s")
    after = t >= 1.2 - 1e-9
    err = (r.column("boom.q_rad") - r.column("ctrl.boom.q_ref_rad"))[after]
    boom = r.summary["joints"]["boom"]
    assert boom["max_abs_error_after_fault_rad"] == pytest.approx(np.max(np.abs(err)), rel=1e-12)
    assert boom["rms_error_after_fault_rad"] == pytest.approx(np.sqrt(np.mean(err ** 2)), rel=1e-9)
    e = r.column("energy.supply_cp_J")
    assert r.summary["energy"]["supply_cp_after_fault_J"] == pytest.approx(e[-1] - e[after][0], rel=1e-12)
    _, clean = _run("", path=SCENARIOS / "paper_boom_50lb.toml", duration=3.0)
    assert "max_abs_error_after_fault_rad" not in clean.summary["joints"]["boom"]


PAPER = SCENARIOS / "paper_boom_50lb.toml"


@pytest.mark.parametrize("controller", ["pv-arc", "4way-arc"])
@pytest.mark.parametrize("target", ["boom.p_head", "boom.p_rod"])
def test_a_dead_chamber_transducer_degrades_the_arc_to_the_pid_law_not_a_runaway(controller, target):
    """Mid-extension the boom's transducer reads nothing (NaN) for 1.5 s: the joint goes on with the PID law
    on the same valves (angles only), flagged in telemetry, and the ARC resumes after it; the error stays
    within 0.05 rad (the fault-free run's is 1-2 mrad). Measured: 0.013 rad, both controllers."""
    sim, r = _run(f'{{kind = "dropout", target = "{target}", start = 1.5, end = 3.0}}', path=PAPER,
                  sets=[f"control.controller={controller}"], duration=6.0)
    assert r.summary["status"] == "completed", r.summary.get("message")
    assert r.summary["joints"]["boom"]["max_abs_error_rad"] < 0.05
    t, lost = r.column("time_s"), r.column("ctrl.boom.sensor_lost")
    assert np.all(lost[(t >= 1.5) & (t < 3.0)] == 1.0) and np.all(lost[(t < 1.5) | (t >= 3.001)] == 0.0)
    if controller == "pv-arc":                     # the PID law is the four-way mode; the ARC's modes after
        mode = r.column("ctrl.boom.mode")
        assert np.all(mode[(t >= 1.6) & (t < 3.0)] == 6) and np.all(mode[t > 3.1] != 6)


def test_a_dead_supply_transducer_leaves_the_arc_on_the_pumps_nominal_setting():
    _, r = _run('{kind = "dropout", target = "supply.p", start = 1.0}', path=PAPER, duration=4.0)
    _, clean = _run("", path=PAPER, duration=4.0)
    err, err0 = (x.summary["joints"]["boom"]["max_abs_error_rad"] for x in (r, clean))
    assert err < 2.0 * err0 + 1e-3 and np.all(r.column("ctrl.boom.sensor_lost") == 0.0)


def test_a_lost_encoder_is_a_controlled_stop_with_every_valve_shut():
    """An encoder reading NaN mid-extension: no law can run, the boom's cartridges shut and it holds where
    it was (oil compression only) until the reading is back."""
    _, r = _run('{kind = "dropout", target = "boom.q", start = 1.5, end = 2.5, reading = "nan"}', path=PAPER,
                duration=4.0)
    t = r.column("time_s")
    stop = (t >= 1.502) & (t < 2.5)
    assert all(np.all(r.column(f"boom.u_v{c}_V")[stop] == 0.0) for c in range(1, 6))
    q = r.column("boom.q_rad")[stop]
    assert np.ptp(q) < 0.01
    assert r.summary["status"] == "completed" and np.all(r.column("ctrl.boom.sensor_lost")[stop] == 1.0)


def test_fault_free_runs_never_flag_a_lost_sensor():
    _, r = _run("", path=PAPER, duration=2.0)
    assert np.nanmax(r.column("ctrl.boom.sensor_lost")) == 0.0


def test_check_lists_a_scenarios_faults(capsys):
    assert main(["check", str(SCENARIOS / "paper_boom_50lb_p1_dropout.toml")]) == 0
    assert "fault: boom.p_head dropout from 4 s to 4.5 s" in capsys.readouterr().out
    assert main(["check", str(PAPER), "--set", "control.controller=pid", "--set",
                 'faults=[{kind = "stuck_closed", target = "boom.v3", start = 1.0}]']) == 0
    assert "fault: boom.v3 stuck_closed from 1 s (not applied: a four-way spool has no cross port (v3))" \
        in capsys.readouterr().out
