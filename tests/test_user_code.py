"""A user's controller that exits, hangs or kills its process: in `boomsim run`, on the local worker pool and
on a Dask cluster, each is one failed, timed-out or crashed run with its reason, never a silent exit, a
hang or a lost sweep (controllers in tests/user_controllers.py)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from boomsim.cli import main
from boomsim.output import read_signals
from boomsim.sweep import load_sweep, run_sweep

from conftest import ROOT, SCENARIOS

PAPER = SCENARIOS / "paper_boom_50lb.toml"
TESTS = Path(__file__).parent


def _run_args(out: Path, cls: str, *extra: str) -> list[str]:
    return ["run", str(PAPER), "--out", str(out), "--quiet", "--no-recording", "--set", "run.duration=1.0",
            "--set", f'control.controller="user_controllers:{cls}"', *extra]


def _cli(args: list[str]) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    return subprocess.Popen([sys.executable, "-m", "boomsim.cli", *args], cwd=ROOT, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _stuck(out: Path, cls: str, timeout: float = 600.0) -> subprocess.Popen:
    """`boomsim run` with controller `cls`, once its loop runs (its partial signals file exists from the run's
    start) and a second more: by then it is at or past t = 0.2 s, where the controllers under test hold on."""
    proc = _cli(_run_args(out, cls))
    deadline = time.monotonic() + timeout
    while proc.poll() is None and time.monotonic() < deadline:
        if (out / "signals.partial.arrow").exists():
            time.sleep(1.0)
            break
        time.sleep(0.05)
    return proc


def test_a_controller_calling_os_exit_is_a_failed_run_with_its_files(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(_run_args(out, "OsExiting"))
    err = capsys.readouterr().err
    assert code == 1, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and "os._exit(3)" in summary["message"]
    assert 0.19 <= read_signals(out / "signals.parquet")["time_s"][-1] <= 0.21
    assert os._exit.__module__ == "posix"             # given back once the controller has returned


def test_a_controller_sleeping_in_step_is_stopped_at_the_time_limit(tmp_path, capsys):
    """The loop never comes back to check the limit: the alarm a grace later stops the controller."""
    out = tmp_path / "out"
    t0 = time.monotonic()
    code = main(_run_args(out, "Sleeping", "--time-limit", "0.5"))
    wall = time.monotonic() - t0
    err = capsys.readouterr().err
    assert code == 1, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "timeout" and "had not returned" in summary["message"]
    assert wall < 120                                  # not the controller's day of sleep
    assert read_signals(out / "signals.parquet")["time_s"][-1] >= 0.19


@pytest.mark.slow
def test_a_second_ctrl_c_stops_a_controller_that_the_first_could_not(tmp_path):
    out = tmp_path / "out"
    proc = _stuck(out, "Sleeping")
    proc.send_signal(signal.SIGINT)
    time.sleep(0.5)
    assert proc.poll() is None                         # the first only asks the loop, which is not back
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    assert "second interrupt" in err and "Traceback" not in err
    assert json.loads((out / "summary.json").read_text())["status"] == "interrupted"


@pytest.mark.slow
def test_a_controller_killing_its_process_leaves_a_readable_partial_signals_file(tmp_path):
    """Nothing catches SIGKILL; killed before its first chunk (at t = 0.2 s of 0.5 s), the run's partial
    signals still open: the columns, no rows (the file was 0 bytes and unreadable)."""
    out = tmp_path / "out"
    proc = _cli(_run_args(out, "Killing"))
    proc.communicate(timeout=600)
    assert proc.returncode == -signal.SIGKILL
    signals = read_signals(out / "signals.partial.arrow")
    assert "boom.p_head_Pa" in signals and signals["time_s"].size == 0


@pytest.mark.slow
def test_a_controller_spinning_in_compiled_code_is_killed_by_the_watchdog(tmp_path):
    """No Python runs in the process (the spin holds the interpreter lock): the watcher process ends it."""
    out = tmp_path / "out"
    proc = _stuck(out, "Spinning")
    proc.send_signal(signal.SIGINT)
    proc.send_signal(signal.SIGTERM)
    t0 = time.monotonic()
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL, err
    assert 4.0 <= time.monotonic() - t0 < 30.0       # FORCE_S = 5 s after the second signal
    assert "its controller holds the process" in err and len(err.strip().splitlines()) == 1
    assert read_signals(out / "signals.partial.arrow")["time_s"].size == 0     # killed before its first chunk


def _crash_sweep(tmp_path: Path, controllers: list[str], time_limit: float) -> Path:
    path = tmp_path / "crash.toml"
    path.write_text(f'name = "crash"\nscenario = "{PAPER}"\ncontrollers = {json.dumps(controllers)}\n'
                    f'[set]\n"run.duration" = 1.0\n[options]\ntime_limit = {time_limit}\n')
    return path


def _rows(out: Path) -> dict:
    t = pq.read_table(out / "results.parquet").to_pydict()
    return {c: (s, m) for c, s, m in zip(t["controller"], t["status"], t["message"])}


@pytest.mark.slow
def test_the_local_pool_survives_dead_hung_and_exiting_runs(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(TESTS))
    monkeypatch.setenv("PYTHONPATH", str(TESTS))     # the spawned workers import the controllers too
    names = ["pv-arc", "user_controllers:Killing", "user_controllers:Spinning", "user_controllers:Sleeping",
             "user_controllers:OsExiting", "user_controllers:Exiting", "user_controllers:Interrupting"]
    sweep = load_sweep(_crash_sweep(tmp_path, names, 0.5))
    out = tmp_path / "out"
    outcome = run_sweep(sweep, out, workers=2, progress=False)
    assert not outcome.interrupted and outcome.ran == 7
    rows = _rows(out)
    for name, what in (("Exiting", "SystemExit"), ("Interrupting", "KeyboardInterrupt")):
        assert rows[f"user_controllers:{name}"][0] == "failed" and what in rows[f"user_controllers:{name}"][1]
    assert rows["pv-arc"][0] == "completed"
    assert rows["user_controllers:Killing"] == ("crashed", "its worker process killed by signal 9 (SIGKILL)")
    assert rows["user_controllers:Spinning"][0] == "timeout" and "its worker was stopped" in rows[
        "user_controllers:Spinning"][1]
    assert rows["user_controllers:Sleeping"][0] == "timeout" and "had not returned" in rows[
        "user_controllers:Sleeping"][1]
    assert rows["user_controllers:OsExiting"][0] == "failed" and "os._exit(3)" in rows[
        "user_controllers:OsExiting"][1]
    again = run_sweep(sweep, out, workers=2, progress=False)       # only the crashed run is run again
    assert (again.ran, again.skipped) == (1, 6)


@pytest.mark.slow
def test_a_dask_sweep_survives_a_worker_killed_by_its_run_and_a_hung_run(tmp_path, monkeypatch):
    from distributed import LocalCluster

    monkeypatch.syspath_prepend(str(TESTS))
    monkeypatch.setenv("PYTHONPATH", str(TESTS))
    names = ["pv-arc", "user_controllers:Killing", "user_controllers:Sleeping", "user_controllers:Exiting",
             "user_controllers:Interrupting", "user_controllers:OsExiting"]
    sweep = load_sweep(_crash_sweep(tmp_path, names, 0.5))
    out = tmp_path / "out"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=50) as cluster:
        outcome = run_sweep(sweep, out, scheduler=cluster.scheduler_address, progress=False)
    assert not outcome.interrupted and outcome.ran == 6
    rows = _rows(out)
    for name, what in (("Exiting", "SystemExit"), ("Interrupting", "KeyboardInterrupt")):
        assert rows[f"user_controllers:{name}"][0] == "failed" and what in rows[f"user_controllers:{name}"][1]
    # a Dask task runs in a worker thread, where os._exit cannot be held: the worker dies, the run is crashed
    assert rows["user_controllers:OsExiting"][0] == "crashed"
    assert rows["pv-arc"][0] == "completed"
    assert rows["user_controllers:Killing"][0] == "crashed" and "left the cluster" in rows[
        "user_controllers:Killing"][1]
    assert rows["user_controllers:Sleeping"][0] == "timeout"


@pytest.mark.slow
def test_pool_workers_die_with_a_killed_driver(tmp_path):
    path = tmp_path / "long.toml"
    path.write_text(f'name = "long"\nscenario = "{PAPER}"\n[set]\n"run.duration" = 600.0\n')
    proc = subprocess.Popen([sys.executable, "-m", "boomsim.cli", "sweep", str(path), "--out", str(tmp_path / "o"),
                             "--workers", "1", "--quiet"], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children")
    deadline = time.monotonic() + 300
    workers: list[int] = []
    while not workers and time.monotonic() < deadline:
        workers = [int(p) for p in children.read_text().split()] if children.exists() else []
        time.sleep(0.1)
    assert workers, "the sweep never started a worker"
    time.sleep(2.0)
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + 30
    while any(Path(f"/proc/{w}").exists() and "Z" not in _state(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [w for w in workers if Path(f"/proc/{w}").exists() and "Z" not in _state(w)]


def _state(pid: int) -> str:
    try:
        return next(line for line in Path(f"/proc/{pid}/status").read_text().splitlines() if line.startswith("State"))
    except (OSError, StopIteration):
        return "Z"
