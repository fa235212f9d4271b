"""The `boomsim` command: outputs, bad input (exit 2, one line), divergence and Ctrl-C keep the files."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from boomsim.cli import main
from boomsim.output import read_signals

from conftest import IDEAL_VALVES, NO_PORT_VALVES, ROOT, SCENARIOS, assert_input_error, wait_running

GOOD = SCENARIOS / "open_loop_boom_raise_lower.toml"


def _rrd_verify(path: Path) -> None:
    rerun = Path(sys.executable).with_name("rerun")
    out = subprocess.run([str(rerun), "rrd", "verify", str(path)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def test_run_writes_recording_signals_and_summary(tmp_path, capsys):
    assert main(["run", str(GOOD), "--out", str(tmp_path), "--quiet", "--set", "run.duration=1.0"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    for key in ("scenario", "payload_kg", "status", "sim_time_s", "wall_time_s"):
        assert key in summary
    for key in ("supply_cp_J", "supply_ls_J", "work_J", "losses_J", "balance_residual"):
        assert key in summary["energy"]
    assert set(summary["pressure"]) >= {"max_Pa", "min_Pa"}
    for j in ("swing", "boom", "stick"):
        assert set(summary["joints"][j]) >= {"q_min_rad", "q_max_rad", "end_stop_time_s"}
    assert summary["status"] == "completed" and summary["sim_time_s"] == pytest.approx(1.0)
    signals = read_signals(tmp_path / "signals.parquet")
    assert len(signals["time_s"]) == 1001 and "boom.p_head_Pa" in signals and "supply.q_pump_m3_s" in signals
    _rrd_verify(tmp_path / "recording.rrd")


BAD = [
    ("run.duration=-1", "run.duration"),
    ("run.duration=0", "run.duration"),
    ("plant.payload=-5", "plant.payload"),
    ("hydraulics.fluid.bulk_modulus=0", "hydraulics.fluid.bulk_modulus"),
    ("hydraulics.supply.kind=\"turbo\"", "hydraulics.supply.kind"),
    ("hydraulics.cylinders.boom.rod_area=0.003", "hydraulics.cylinders.boom.rod_area"),
    ("hydraulics.valves.order=3", "hydraulics.valves.order"),
    ("plant.colour=\"red\"", "plant.colour"),
    ("run.duration=\"long\"", "run.duration"),
    ("run.control_rate=300.0", "run.control_rate"),
    ("control.scripted.boom=[{t=0.0, volts=[0,11,0,0,0]}]", "control.scripted.boom[0].volts[1]"),
    ("control.scripted.boom=[{t=1.0, volts=[0,1,0,0,0]}, {t=0.5, volts=[0,0,0,0,0]}]",
     "control.scripted.boom[1].t"),
    ("control.controller=\"nope\"", "control.controller"),
    ("plant.initial.q.elbow=0.3", "plant.initial.q.elbow"),
    ("hydraulics.fluid.divergence_pressure=3e6", "hydraulics.fluid.divergence_pressure"),
    ("plant.hydraulics=\"nowhere.toml\"", "plant.hydraulics"),
]


BAD_CONTROL = [      # on the paper scenario (pv-arc): the controller's own tables
    ("control.pv-arc.adaptation=\"guess\"", "control.pv-arc.adaptation"),
    ("control.pv-arc.gains.k3=-1", "control.pv-arc.gains.k3"),
    ("control.pv-arc.modes.force_margin=1e9", "control.pv-arc.modes.force_margin"),
    ("control.pv-arc.gains.boom.estimator_frequency=0", "control.pv-arc.gains.boom.estimator_frequency"),
]


@pytest.mark.parametrize("override,field", BAD_CONTROL)
def test_bad_controller_input_is_one_line_naming_the_field_exit_2(override, field, tmp_path, capsys):
    paper = GOOD.parent / "paper_boom_50lb.toml"
    code = main(["run", str(paper), "--out", str(tmp_path / "x"), "--quiet", "--set", override])
    assert "allowed" in assert_input_error(code, capsys, field)


@pytest.mark.parametrize("override,field", BAD)
def test_bad_input_is_one_line_naming_the_field_exit_2(override, field, tmp_path, capsys):
    code = main(["run", str(GOOD), "--out", str(tmp_path / "x"), "--quiet", "--set", override])
    err = assert_input_error(code, capsys, field)
    assert "allowed" in err or "required" in err or "not found" in err, err
    assert not (tmp_path / "x").exists()


def test_missing_and_malformed_files(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.toml")]) == 2
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\n[run\nduration = 1\n")
    assert main(["run", str(bad)]) == 2
    missing = tmp_path / "missing.toml"
    missing.write_text("name = 'x'\n")
    assert main(["check", str(missing)]) == 2
    errs = capsys.readouterr().err.strip().splitlines()
    assert len(errs) == 3 and "not found" in errs[0] and "not valid TOML" in errs[1] and "run" in errs[2]


def test_bad_urdf_is_reported(tmp_path, capsys):
    (tmp_path / "arm.urdf").write_text("<robot name='x'><link name='a'/></robot>")
    (tmp_path / "hydraulics.toml").write_text((ROOT / "assets/purdue_arm/hydraulics.toml").read_text())
    sc = tmp_path / "s.toml"
    sc.write_text(GOOD.read_text().replace('model = "purdue_arm"', 'urdf = "arm.urdf"'))
    assert main(["check", str(sc)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "swing" in err


def test_divergence_stops_with_a_diagnostic_and_keeps_the_files(tmp_path, capsys):
    # shutting ideal valves on the descending boom with 50 lb makes a 13 MPa water-hammer spike at ~5.6 s
    # once the port reliefs are taken off: with the divergence limit at 12 MPa (valid: above the 7.6 MPa
    # relief) that run must stop there
    sets = [a for x in ["hydraulics.fluid.divergence_pressure=1.2e7", *IDEAL_VALVES, *NO_PORT_VALVES]
            for a in ("--set", x)]
    code = main(["run", str(GOOD), "--out", str(tmp_path), "--quiet", *sets])
    assert code == 1
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "diverged" and "diverged" in summary["message"]
    assert 5.0 < summary["sim_time_s"] < 6.0 and "boom head pressure" in summary["message"]
    _rrd_verify(tmp_path / "recording.rrd")
    assert len(read_signals(tmp_path / "signals.parquet")["time_s"]) >= 1


@pytest.mark.slow
def test_ctrl_c_leaves_a_valid_recording_marked_interrupted(tmp_path):
    env = dict(os.environ)
    proc = subprocess.Popen([sys.executable, "-m", "boomsim.cli", "run", str(GOOD), "--out", str(tmp_path),
                             "--quiet", "--set", "run.duration=3000.0", "--set", "run.record_rate=10.0",
                             "--set", "run.visual_rate=1.0"],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_running(proc, tmp_path)      # past start-up (imports; a cold cache compiles every kernel first)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "interrupted" and 0 < summary["sim_time_s"] < 3000
    _rrd_verify(tmp_path / "recording.rrd")


def test_compare_writes_figures_and_the_saving_against_the_baseline(tmp_path, capsys):
    """`boomsim compare`: one scenario, two controllers; figures, comparison.json, and each run's summary
    carrying its saving against the four-way ARC of the same scenario (0 % for the baseline itself)."""
    paper = GOOD.parent / "paper_boom_50lb.toml"
    code = main(["compare", str(paper), "--controllers", "pv-arc,4way-arc", "--out", str(tmp_path), "--quiet",
                 "--set", "run.duration=4.0"])
    assert code == 0
    for name in ("pv-arc", "4way-arc"):
        assert (tmp_path / name / "figure.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "comparison.png").is_file()
    rows = {r["controller"]: r for r in json.loads((tmp_path / "comparison.json").read_text())}
    pv, fw = rows["pv-arc"], rows["4way-arc"]
    expected = 100.0 * (1.0 - pv["supply_cp_J"] / fw["supply_cp_J"])
    assert pv["saving_percent"]["4way-arc"]["constant_pressure"] == pytest.approx(expected)
    assert fw["saving_percent"]["4way-arc"]["constant_pressure"] == pytest.approx(0.0)
    summary = json.loads((tmp_path / "pv-arc" / "summary.json").read_text())
    assert summary["energy"]["saving_percent"]["4way-arc"]["constant_pressure"] == pytest.approx(expected)
    assert "saving vs 4way-arc" in capsys.readouterr().out


def test_report_compares_only_runs_of_the_same_scenario(tmp_path):
    """A four-way run of another payload is no baseline for this one."""
    for name, scen, ctrl in (("a", "paper_boom_50lb", "pv-arc"), ("b", "paper_boom_0lb", "4way-arc")):
        assert main(["run", str(GOOD.parent / f"{scen}.toml"), "--out", str(tmp_path / name), "--quiet",
                     "--no-recording", "--set", "run.duration=1.0", "--set", f'control.controller="{ctrl}"']) == 0
    assert main(["report", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path)]) == 0
    rows = {r["controller"]: r for r in json.loads((tmp_path / "comparison.json").read_text())}
    assert "saving_percent" not in rows["pv-arc"]


def test_compare_fails_when_any_controller_fails(tmp_path, capsys):
    """The exit status of `compare` is the worst of its runs', not the last one's: a failing first controller
    and a completing second exit 1."""
    paper = SCENARIOS / "paper_boom_50lb.toml"
    code = main(["compare", str(paper), "--controllers", "user_controllers:Raising,pid", "--out", str(tmp_path),
                 "--quiet", "--set", "run.duration=0.5"])
    err = capsys.readouterr().err
    assert code == 1 and "valve driver fault" in err
    assert json.loads((tmp_path / "pid" / "summary.json").read_text())["status"] == "completed"


@pytest.mark.parametrize("blas", [None, "3"])
def test_the_command_runs_with_the_collector_on_and_one_blas_thread_unless_the_user_set_it(tmp_path, blas):
    """`boomsim` turns Python's collector off for its imports only, numpy's BLAS to one thread and numba's
    message colouring off, each only where the user has not set it (OPENBLAS_NUM_THREADS,
    NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING): a controller that checks them, in the run itself."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")])}
    env.pop("OPENBLAS_NUM_THREADS", None)
    env.pop("NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING", None)
    if blas is not None:
        env["OPENBLAS_NUM_THREADS"] = env["PROBE_BLAS"] = blas
        env["NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING"] = env["PROBE_HIGHLIGHT"] = "0"
    proc = subprocess.run([sys.executable, "-m", "boomsim.cli", "run", str(SCENARIOS / "paper_boom_50lb.toml"),
                           "--out", str(tmp_path / "out"), "--quiet", "--no-recording", "--set", "run.duration=0.1",
                           "--set", 'control.controller="user_controllers:ProcessProbe"'],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["status"] == "completed"
