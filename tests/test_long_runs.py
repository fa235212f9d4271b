"""Long runs: memory flat in duration (streamed files), nothing drifts over an hour of work cycles, and a
killed run's files hold what it ran (issue 8, section 3). `benchmarks/memory.py` measures the RSS."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from boomsim.cli import main
from boomsim.cosim import ROW_CAPACITY, Simulation, auto_decimation
from boomsim.output import read_signals
from boomsim.scenario import load_scenario

from conftest import IDEAL_VALVES, ROOT, SCENARIOS

SOAK = SCENARIOS / "soak_three_joints_1h.toml"
PAPER = SCENARIOS / "paper_boom_50lb.toml"


def test_the_default_file_rate_keeps_long_runs_bounded():
    assert auto_decimation(10_000) == 1 and auto_decimation(3_600_000) == 20 and auto_decimation(36_000_000) == 200
    sim = Simulation(load_scenario(SOAK))
    assert sim.n_rec == 20 * sim.n_ctrl                       # an hour at 1 kHz: 50 Hz rows, 180001 of them


def test_streamed_and_kept_runs_give_the_same_numbers(tmp_path):
    """The CLI streams (keep=False, rows handed over and forgotten); a library run keeps them: the same
    summary and the same file rows, and the run's buffer never held more than ROW_CAPACITY rows."""
    out = tmp_path / "out"
    assert main(["run", str(PAPER), "--out", str(out), "--quiet", "--set", "run.duration=6.0"]) == 0
    streamed = json.loads((out / "summary.json").read_text())
    kept = Simulation(load_scenario(PAPER, ["run.duration=6.0"])).run()
    for key in ("sim_time_s", "energy", "pressure", "joints", "guards"):
        assert json.dumps(streamed[key], sort_keys=True) == json.dumps(
            json.loads(json.dumps(kept.summary[key], default=float)), sort_keys=True), key
    sig = read_signals(out / "signals.parquet")
    assert np.array_equal(sig["boom.p_head_Pa"], kept.column("boom.p_head_Pa"))
    assert len(sig["time_s"]) == 6001 > ROW_CAPACITY


@pytest.mark.slow
def test_an_hour_of_work_cycles_does_not_drift(tmp_path):
    """120 cycles of the three joints (out and back, then a 22 s hold): the energy balance closes, the hold
    and tracking errors of the last ten cycles are those of the first ten, the estimates settle and stay
    (each bound a margin over what was measured; README 'Long runs')."""
    out = tmp_path / "soak"
    assert main(["run", str(SOAK), "--out", str(out), "--quiet", "--no-recording"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["sim_time_s"] == pytest.approx(3600.0)
    assert abs(summary["energy"]["balance_residual"]) < 1e-8          # measured 5e-11
    assert summary["energy"]["loss_integration_J"] < 2e-4 * summary["energy"]["supply_cp_J"]   # 66 J of 679 kJ
    s = read_signals(out / "signals.parquet")
    t = s["time_s"]
    cycle = (t // 30.0).astype(int)
    hold = (t % 30.0 > 9.0) & (t % 30.0 < 29.5)
    i30 = np.searchsorted(t, 30.0)
    for j in ("swing", "boom", "stick"):
        js = summary["joints"][j]
        assert js["max_abs_error_rad"] < 0.006                          # measured 0.0017 / 0.0011 / 0.0042
        # two per cycle (out, back); the swing, whose load is its own inertia and friction, enters extension
        # resistive and regenerates from 0.15 s on in some of its 120 extensions (measured: 265 / 239 / 240
        # switches, at most 2 in one move)
        assert js["mode_switches"] <= 2 * 120 + 40
        assert js["mode_switches_per_segment_max"] <= 3
        e = np.abs(s[f"{j}.q_rad"] - s[f"ctrl.{j}.q_ref_rad"])
        first, last = e[hold & (cycle < 10)].max(), e[hold & (cycle >= 110)].max()
        assert last <= 1.5 * first + 2e-4, (j, first, last)            # measured 0.5-2.2 mrad, no growth
        beta = s[f"ctrl.{j}.beta_hat_Pa"]
        # it settles over the first ten minutes (learning only while moving), then stays: the last 50 minutes
        # move it by at most 1.5 % (measured)
        i600 = np.searchsorted(t, 600.0)
        assert abs(beta[-1] / beta[i600] - 1.0) < 0.03, (j, beta[i600], beta[-1])
        assert 5.7e8 < beta[-1] < 8.5e8                                 # true 7.5e8: measured 603-731 MPa
        m = s[f"ctrl.{j}.payload_hat_kg"]
        # no drift; the estimate carries what the controllers' URDF lacks: the cylinders' 11.7 kg of piston and
        # rod (assets README) appear as payload (measured 28.2 -> 28.3 kg for a true 22.7)
        assert abs(m[-1] - m[i30]) < 1.0 and 22.68 < m[-1] < 22.68 + 11.7
        for k in range(1, 6):
            assert 0.5 <= s[f"ctrl.{j}.flow_gain_v{k}"][-1] <= 1.5


@pytest.mark.slow
def test_a_600_s_hold_does_not_move_the_estimates():
    """Issue 8: beta_hat fell from 703 to 485 MPa (true 750) over a 600 s hold; the estimator now uses only
    samples whose regressor carries flow (controllers/hydraulic_estimator.py, EXCITATION)."""
    # ideal cartridges: the estimate starts where its model holds (on imperfect ones it is 30 % low)
    r = Simulation(load_scenario(PAPER, ["run.duration=600.0", "run.record_rate=10.0", *IDEAL_VALVES])).run()
    t, beta = r.column("time_s"), r.column("ctrl.boom.beta_hat_Pa")
    i10 = np.searchsorted(t, 10.0)
    assert abs(beta[-1] / beta[i10] - 1.0) < 0.01, (beta[i10], beta[-1])
    # measured 649 MPa (707 when T_n adapted at a fixed N m/rad rate: the first cycle's excitation differs)
    assert 6.0e8 < beta[-1] < 8.0e8
    for k in range(1, 6):
        g = r.column(f"ctrl.boom.flow_gain_v{k}")
        assert abs(g[-1] - g[i10]) < 0.01, k


@pytest.mark.slow
def test_a_killed_run_leaves_readable_partial_files(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "boomsim.cli", "run", str(PAPER), "--out", str(out), "--quiet",
                             "--set", "run.duration=3000.0"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    # long enough for a cold numba cache on a loaded machine (every kernel compiled first: minutes)
    deadline = time.monotonic() + 900
    partial = out / "signals.partial.arrow"
    while time.monotonic() < deadline and (not partial.exists() or partial.stat().st_size < 2_000_000):
        assert proc.poll() is None, proc.communicate()[1][-2000:]
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    assert not (out / "summary.json").exists() and not (out / "signals.parquet").exists()
    sig = read_signals(partial)
    assert len(sig["time_s"]) > 1000 and np.all(np.diff(sig["time_s"]) > 0)
    assert np.all(np.isfinite(sig["boom.p_head_Pa"]))
    rerun = ROOT / ".venv" / "bin" / "rerun"
    rerun = rerun if rerun.exists() else type(rerun)(sys.executable).with_name("rerun")
    printed = subprocess.run([str(rerun), "rrd", "print", str(out / "recording.partial.rrd")], capture_output=True,
                             text=True)
    assert "boom" in printed.stdout, printed.stderr[-500:]
