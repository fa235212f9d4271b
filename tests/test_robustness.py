"""Nothing lost, never a traceback: bad input (exit 2, one line naming the field), unsafe output folders,
failing user controllers, interrupts at every stage, damaged run folders (issue 8, sections 1 and 2)."""

import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from boomsim.cli import main
from boomsim.output import OutputFolder, read_signals

from conftest import ROOT, SCENARIOS, assert_input_error, wait_running

OPEN = SCENARIOS / "open_loop_boom_raise_lower.toml"
PAPER = SCENARIOS / "paper_boom_50lb.toml"

BAD_SET = [    # (scenario, override, the field the one line must name)
    (OPEN, "hydraulics.cylinders.boom=5", "hydraulics.cylinders.boom"),
    (OPEN, "hydraulics.cylinders.boom=[1]", "hydraulics.cylinders.boom"),
    (OPEN, 'hydraulics.cylinders.boom="abc"', "hydraulics.cylinders.boom"),
    (OPEN, "hydraulics.valves.v1=5", "hydraulics.valves.v1"),
    (OPEN, "hydraulics.valves.v1.x=1", "hydraulics.valves.v1.x"),
    (OPEN, "hydraulics.valves.v2.order=7", "hydraulics.valves.v2.order"),
    (OPEN, "hydraulics.valves.x=1", "hydraulics.valves.x"),
    (OPEN, "hydraulics.fluid=3", "hydraulics.fluid"),
    (PAPER, "control.pv-arc.gains=[1]", "control.pv-arc.gains"),
    (PAPER, "control.pv-arc.modes=5", "control.pv-arc.modes"),
    (PAPER, "control.pv-arc.modes=[{a=1}]", "control.pv-arc.modes"),
    (PAPER, "control.pv-arc.adaptation=[1]", "control.pv-arc.adaptation"),
    (PAPER, "control.pv-arc.gains.boom=5", "control.pv-arc.gains.boom"),
    (PAPER, "control.pv-arc=5", "control.pv-arc"),
    (PAPER, 'control.controller="os:path"', "control.controller"),
    (PAPER, 'control.controller=":Foo"', "control.controller"),
    (PAPER, 'control.controller="os:"', "control.controller"),
    (PAPER, 'control.controller="nosuchmodule_xyz:Foo"', "control.controller"),
    (OPEN, 'control.controller="constant"', "control.constant.volts"),
    (OPEN, "control.scripted.boom=[{t=nan, volts=[0,0,0,0,0]}]", "control.scripted.boom[0].t"),
    (PAPER, "task.x=1", "task.x"),
    (PAPER, "task.trajectory.elbow=[]", "task.trajectory.elbow"),
    (PAPER, "task.passive=[1]", "task.passive"),
    (PAPER, "run.dt=0.01", "run.dt"),
    (PAPER, "run.dt=0.006", "run.dt"),                      # the control period is not a whole number of steps
    (PAPER, "run.seed=-1", "run.seed"),
    (PAPER, "run.seed=1.5", "run.seed"),
    (PAPER, "run.seed=9223372036854775808", "run.seed"),
    (OPEN, 'plant.urdf="nowhere.urdf"', "plant.urdf"),
    (OPEN, 'plant.model="nowhere"', "plant.model"),
    (OPEN, 'name="../../escaped"', "name"),
    (OPEN, 'name="/abs"', "name"),
    (OPEN, 'name=""', "name"),
    (OPEN, 'name=".."', "name"),
]


@pytest.mark.parametrize("scenario,override,field", BAD_SET, ids=[b[1][:40] for b in BAD_SET])
def test_bad_input_is_exit_2_with_one_line_naming_the_field(scenario, override, field, capsys):
    assert_input_error(main(["check", str(scenario), "--set", override]), capsys, field)


def test_the_largest_seed_is_accepted_and_seeds_are_not_rounded_through_a_float(tmp_path):
    from boomsim.cosim import Simulation
    from boomsim.scenario import load_scenario

    assert main(["check", str(PAPER), "--set", f"run.seed={2**63 - 1}"]) == 0
    # the feedback controller reads the noisy transducers: another seed, other valve commands
    # 0.8 s: the move starts at 0.5 s (before it the valves are shut in the hold, whatever the noise)
    a, b = (Simulation(load_scenario(PAPER, [f"run.seed={s}", "run.duration=0.8"])).run() for s in (2**62, 2**62 + 1))
    assert a.summary["seed"] == 2**62 and b.summary["seed"] == 2**62 + 1
    assert not (a.column("boom.u_v2_V") == b.column("boom.u_v2_V")).all()


def _module(tmp_path: Path, name: str, source: str) -> None:
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(source))


@pytest.mark.parametrize("ref,words", [
    ("user_controllers:BadInit", "ValueError: no calibration file"),
    ("user_controllers:Nothing", "has no 'Nothing'"),
    ("user_broken:X", "SyntaxError"),
    ("user_raises:X", "RuntimeError: cannot start"),
])
def test_a_users_controller_that_cannot_be_built_is_exit_2(ref, words, tmp_path, monkeypatch, capsys):
    _module(tmp_path, "user_broken", "def f(:\n")
    _module(tmp_path, "user_raises", "raise RuntimeError('cannot start')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    err = assert_input_error(main(["check", str(OPEN), "--set", f'control.controller="{ref}"']), capsys,
                             "control.controller")
    assert words in err


@pytest.mark.parametrize("ref,status,words", [
    ("user_controllers:Raising", "failed", "controller 'raising' raised at t = 0.2000 s: RuntimeError: valve driver fault"),
    ("user_controllers:NanVolts", "diverged", "controller 'nan-volts' commanded a non-finite voltage at t = 0.1000 s: "
                                      "boom valve 4 = nan V"),
])
def test_a_users_controller_failing_mid_run_keeps_the_files_exit_1(ref, status, words, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["run", str(OPEN), "--out", str(out), "--quiet", "--set", f'control.controller="{ref}"'])
    assert code == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == status and words in summary["message"], summary["message"]
    assert words in capsys.readouterr().err
    sig = read_signals(out / "signals.parquet")
    assert 0.0 < sig["time_s"][-1] < 0.25 and (out / "recording.rrd").is_file()


def test_a_bad_output_folder_fails_before_the_run(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    for out in (afile, afile / "below", tmp_path / ("n" * 300)):
        t0 = time.perf_counter()
        code = main(["run", str(PAPER), "--out", str(out), "--quiet"])
        assert_input_error(code, capsys, "--out")
        assert time.perf_counter() - t0 < 60          # loose: it must not have simulated the run first
    assert afile.read_text() == "x"
    assert_input_error(main(["run", str(PAPER), "--out", str(tmp_path / "a\0b"), "--quiet"]), capsys, "--out")


def test_a_folder_another_live_run_writes_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    with OutputFolder(out):                       # stands for a live run's lock (flock, per open file)
        code = main(["run", str(OPEN), "--out", str(out), "--quiet", "--set", "run.duration=0.1"])
        assert "another boomsim run" in assert_input_error(code, capsys, "--out")
    assert main(["run", str(OPEN), "--out", str(out), "--quiet", "--set", "run.duration=0.1"]) == 0


def test_a_rerun_replaces_the_earlier_runs_files_and_leaves_no_stale_one(tmp_path):
    out = tmp_path / "out"
    assert main(["run", str(OPEN), "--out", str(out), "--quiet", "--set", "run.duration=0.2"]) == 0
    assert main(["report", str(out)]) == 0                       # boomsim's figure.png of the earlier run
    assert main(["run", str(OPEN), "--out", str(out), "--quiet", "--no-recording", "--set", "run.duration=0.1"]) == 0
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == ["signals.parquet", "summary.json"]
    assert len(read_signals(out / "signals.parquet")["time_s"]) == 101


@pytest.mark.parametrize("command", ["run", "report"])
def test_a_users_own_files_in_the_output_folder_are_never_replaced(command, tmp_path, capsys):
    """A file of a name boomsim writes that boomsim did not write (its marker lists its own): refused, kept."""
    out = tmp_path / "out"
    assert main(["run", str(OPEN), "--out", str(out), "--quiet", "--set", "run.duration=0.1"]) == 0
    (out / "figure.png").write_bytes(b"the user's own")
    args = {"run": ["run", str(OPEN), "--out", str(out), "--quiet", "--set", "run.duration=0.1"],
            "report": ["report", str(out)]}[command]
    assert "was not written by boomsim" in assert_input_error(main(args), capsys, "")
    assert (out / "figure.png").read_bytes() == b"the user's own"
    (out / "figure.png").unlink()
    (out / "figure.png").mkdir()                                  # a folder of that name: refused too
    assert "is a folder" in assert_input_error(main(args), capsys, "")


def test_a_user_folder_with_a_foreign_summary_is_refused_before_the_run(tmp_path, capsys):
    (tmp_path / "summary.json").write_text('{"mine": 1}')
    code = main(["run", str(OPEN), "--out", str(tmp_path), "--quiet", "--set", "run.duration=0.1"])
    assert "summary.json was not written by boomsim" in assert_input_error(code, capsys, "--out")
    assert (tmp_path / "summary.json").read_text() == '{"mine": 1}'
    assert not (tmp_path / "signals.partial.arrow").exists()


def test_a_failure_while_writing_leaves_the_earlier_run_whole(tmp_path, monkeypatch, capsys):
    """A disk that fills mid-run: one line, exit 1; the earlier run's files are untouched (the new ones are
    swapped in only once all are written); the partial signals hold what was written."""
    import boomsim.output
    out = tmp_path / "out"
    assert main(["run", str(OPEN), "--out", str(out), "--quiet", "--set", "run.duration=0.2"]) == 0
    before = {name: (out / name).read_bytes() for name in ("summary.json", "signals.parquet", "recording.rrd")}
    real_write, calls = boomsim.output.RunWriter.write, []

    def filling_disk(self, *chunk):
        calls.append(1)
        if len(calls) > 2:
            raise OSError(28, "No space left on device")
        real_write(self, *chunk)
    monkeypatch.setattr(boomsim.output.RunWriter, "write", filling_disk)
    code = main(["run", str(OPEN), "--out", str(out), "--quiet", "--set", "run.duration=3.0"])
    err = capsys.readouterr().err.strip()
    assert code == 1 and len(err.splitlines()) == 1 and "No space left on device" in err, err
    assert {name: (out / name).read_bytes() for name in before} == before
    assert 0.5 <= read_signals(out / "signals.partial.arrow")["time_s"][-1] < 3.0


def test_a_full_disk_while_the_files_are_finished_leaves_the_earlier_run_whole(tmp_path, monkeypatch, capsys):
    import pyarrow.parquet
    out = tmp_path / "out"
    assert main(["run", str(OPEN), "--out", str(out), "--quiet", "--set", "run.duration=0.2"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if not p.name.startswith(".")}

    class FullDisk(pyarrow.parquet.ParquetWriter):
        def write_table(self, *a, **k):
            raise OSError(28, "No space left on device")
    monkeypatch.setattr(pyarrow.parquet, "ParquetWriter", FullDisk)
    code = main(["run", str(OPEN), "--out", str(out), "--quiet", "--set", "run.duration=1.0"])
    err = capsys.readouterr().err.strip()
    assert code == 1 and "No space left on device" in err and len(err.splitlines()) == 1, err
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.name in before} == before
    assert not [p.name for p in out.iterdir() if p.name.endswith(".tmp")]


def _start(args, tmp_path):
    return subprocess.Popen([sys.executable, "-m", "boomsim.cli", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


LONG = ["--set", "run.duration=3000.0", "--set", "run.record_rate=10.0", "--set", "run.visual_rate=1.0"]


@pytest.mark.parametrize("signals", [[signal.SIGTERM], [signal.SIGINT, signal.SIGINT], [signal.SIGINT, signal.SIGTERM]],
                         ids=["sigterm", "double-ctrl-c", "ctrl-c-then-sigterm"])
@pytest.mark.slow
def test_interrupts_mid_run_end_in_whole_files(signals, tmp_path):
    out = tmp_path / "out"
    proc = _start(["run", str(OPEN), "--out", str(out), "--quiet", *LONG], tmp_path)
    wait_running(proc, out)
    for i, sig in enumerate(signals):
        proc.send_signal(sig)
        time.sleep(0.02 if i == 0 else 0.0)      # the second one while the summary and files are made
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    assert len(read_signals(out / "signals.parquet")["time_s"]) >= 1
    rerun = Path(sys.executable).with_name("rerun")
    assert subprocess.run([str(rerun), "rrd", "verify", str(out / "recording.rrd")], capture_output=True).returncode == 0


def _wait_handlers_installed(proc, timeout=60.0) -> None:
    """Until the command has installed its own SIGINT/SIGTERM handlers (the start of `main`): before that
    moment a Ctrl-C is the interpreter's own, as for any Python program. Read from /proc (SigCgt: the
    caught signals; SIGTERM is caught only once boomsim's handler is in)."""
    status = Path(f"/proc/{proc.pid}/status")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            caught = next(int(line.split()[1], 16) for line in status.read_text().splitlines()
                          if line.startswith("SigCgt:"))
        except (OSError, StopIteration):
            caught = 0
        if caught & (1 << (signal.SIGTERM - 1)):
            return
        time.sleep(0.002)
    raise AssertionError("the command never installed its signal handlers")


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads the signal mask from /proc (Linux)")
@pytest.mark.parametrize("delay", [0.0, 0.05, 0.15, 0.3, 0.6, 1.2])
def test_ctrl_c_during_start_up_writes_nothing_and_prints_no_traceback(tmp_path, delay):
    """A Ctrl-C at any moment of start-up (imports of mujoco and numba, the kernels' loading, the model's
    building) is an interrupt: exit 1 and one line, nothing written; past start-up, a run with whole files."""
    out = tmp_path / "out"
    proc = _start(["run", str(PAPER), "--out", str(out), "--quiet"], tmp_path)
    _wait_handlers_installed(proc)
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=180)
    assert "Traceback" not in err and "internal error" not in err, err
    if "before the run started" in err:
        assert proc.returncode == 1 and len(err.strip().splitlines()) == 1, err
        assert not (out / "summary.json").exists()
    else:                                        # past start-up: the run's files, whole
        assert proc.returncode in (0, 1), err
        assert json.loads((out / "summary.json").read_text())["status"] in ("completed", "interrupted")


def test_an_interrupt_an_extension_turned_into_its_own_error_is_an_interrupt(capsys):
    """pybind11 modules turn a KeyboardInterrupt raised during their initialisation into "ImportError:
    initialization failed" (seen with `import mujoco`): after boomsim's handler raised the interrupt, that
    error is the interrupt, exit 1, not an internal error (exit 3)."""
    from boomsim.cli import _Interrupts, _guarded

    class Args:
        pass

    def start_up(args):
        try:
            args.interrupts.handler(signal.SIGINT, None)         # Ctrl-C inside the extension's init
        except KeyboardInterrupt:
            raise ImportError("initialization failed") from None

    args = Args()
    args.interrupts = _Interrupts()
    assert _guarded(start_up, args) == 1
    assert capsys.readouterr().err.strip() == "boomsim: interrupted before the run started; nothing written"

    def fault(args):
        raise ImportError("a real fault")

    args.interrupts = _Interrupts()
    assert _guarded(fault, args) == 3                           # no interrupt: still boomsim's own fault


@pytest.mark.slow
def test_compare_stops_at_ctrl_c_and_reports_no_saving_against_unfinished_runs(tmp_path):
    out = tmp_path / "out"
    proc = _start(["compare", str(PAPER), "--out", str(out), "--quiet", "--controllers", "pv-arc,4way-arc,pid",
                   "--set", "run.duration=3000.0", "--set", "run.record_rate=10.0", "--set", "run.visual_rate=1.0"],
                  tmp_path)
    wait_running(proc, out / "pv-arc")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 1, err
    assert "compare stopped after pv-arc; not run: 4way-arc, pid" in err
    assert not (out / "4way-arc").exists() and not (out / "pid").exists()
    summary = json.loads((out / "pv-arc" / "summary.json").read_text())
    assert summary["status"] == "interrupted" and "saving_percent" not in summary["energy"]


def test_report_on_damaged_run_folders_is_exit_2(tmp_path, capsys):
    good = tmp_path / "good"
    assert main(["run", str(OPEN), "--out", str(good), "--quiet", "--no-recording", "--set", "run.duration=0.1"]) == 0
    capsys.readouterr()
    cases = {"corrupt": ("summary.json", "{not json"), "no-joints": ("summary.json", None),
             "truncated": ("signals.parquet", good.joinpath("signals.parquet").read_bytes()[:3000]),
             "binary": ("summary.json", b"\xff\xfe\x00")}
    for name, (file, content) in cases.items():
        d = tmp_path / name
        d.mkdir()
        for f in ("summary.json", "signals.parquet"):
            (d / f).write_bytes((good / f).read_bytes())
        if content is None:
            s = json.loads((good / "summary.json").read_text())
            del s["joints"]
            (d / file).write_text(json.dumps(s))
        elif isinstance(content, bytes):
            (d / file).write_bytes(content)
        else:
            (d / file).write_text(content)
        assert_input_error(main(["report", str(d)]), capsys, str(d / file))


def test_an_unreadable_scenario_is_exit_2(tmp_path, capsys):
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00name")
    (tmp_path / "dir.toml").mkdir()
    assert_input_error(main(["check", str(tmp_path / "bin.toml")]), capsys, "bin.toml")
    assert_input_error(main(["check", str(tmp_path / "dir.toml")]), capsys, "scenario")


def test_ctrl_c_inside_numbas_compiler_callback_stops_the_run_before_it_starts():
    """A Ctrl-C that lands inside llvmlite's object-cache callback (a kernel compiled at start-up) cannot be
    raised there (ctypes prints and swallows it: measured once in the suite, a traceback on stderr and the run
    went on to t = 0.5 s); it is held and raised where the run would start."""
    import types
    from boomsim.cli import _Interrupts
    it = _Interrupts()
    frame = types.SimpleNamespace(f_code=types.SimpleNamespace(co_filename="/x/llvmlite/binding/executionengine.py"))
    it.handler(signal.SIGINT, frame)                          # no exception inside the callback
    assert it.fired
    with pytest.raises(KeyboardInterrupt):
        it.running()
    it = _Interrupts()
    with pytest.raises(KeyboardInterrupt):                    # anywhere else at start-up: at once
        it.handler(signal.SIGINT, types.SimpleNamespace(f_code=types.SimpleNamespace(co_filename="cli.py")))


@pytest.mark.parametrize("command", ["run", "compare", "sweep", "report"])
def test_an_empty_out_is_refused_not_taken_for_the_current_folder(command, tmp_path, capsys, monkeypatch):
    """`--out ''` is bad input naming --out (Path('') is '.': a run would have replaced the files of the
    folder the user stands in), refused before anything is built or written."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "summary.json").write_text("the user's own")
    target = {"run": str(OPEN), "compare": str(OPEN), "sweep": str(ROOT / "sweeps" / "payload_0_100lb.toml"),
              "report": str(tmp_path)}[command]
    code = main([command, target, "--out", ""])
    assert_input_error(code, capsys, "--out")
    assert (tmp_path / "summary.json").read_text() == "the user's own"


@pytest.mark.parametrize("ref, words", [
    ("user_controllers:NoReset", "has no reset()"),
    ("user_controllers:NoneKernel", "has kernel = NoneType"),
])
def test_a_controller_missing_what_the_loop_calls_is_bad_input(ref, words, tmp_path, capsys):
    code = main(["run", str(PAPER), "--out", str(tmp_path / "o"), "--quiet", "--no-recording", "--set",
                 "run.duration=0.1", "--set", f'control.controller="{ref}"'])
    assert words in assert_input_error(code, capsys, "control.controller")


def test_os_exit_on_import_or_in_the_constructor_is_bad_input(tmp_path, capsys):
    (tmp_path / "exit_import.py").write_text("import os\nos._exit(4)\n")
    (tmp_path / "exit_init.py").write_text("import os\nclass X:\n    def __init__(self, p, i):\n        os._exit(5)\n"
                                           "    uses_task = True\n    def reset(self, info): pass\n    def step(self, t, s, v): pass\n")
    for name, code in (("exit_import.py", "4"), ("exit_init.py", "5")):
        rc = main(["check", str(PAPER), "--set", f'control.controller="{tmp_path / name}:X"'])
        assert f"os._exit({code})" in assert_input_error(rc, capsys, "control.controller")


@pytest.mark.parametrize("cls, what", [("Exiting", "SystemExit"), ("Interrupting", "KeyboardInterrupt")])
def test_a_controller_that_exits_or_interrupts_itself_is_a_failed_run(cls, what, tmp_path, capsys):
    """sys.exit() or a KeyboardInterrupt raised inside a controller's step is the controller's failure: exit 1,
    status failed naming it, the files written (not exit 0 with nothing, nor 'interrupted by the user')."""
    out = tmp_path / "out"
    code = main(["run", str(PAPER), "--out", str(out), "--quiet", "--no-recording", "--set", "run.duration=0.5",
                 "--set", f'control.controller="user_controllers:{cls}"'])
    err = capsys.readouterr().err
    assert code == 1, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and what in summary["message"] and "interrupted" not in summary["message"]
    assert len(read_signals(out / "signals.parquet")["time_s"]) > 100


def test_a_controller_module_that_exits_on_import_is_bad_input(tmp_path, capsys):
    (tmp_path / "exits_on_import.py").write_text("import sys\nsys.exit(7)\n")
    code = main(["check", str(PAPER), "--set", f'control.controller="{tmp_path / "exits_on_import.py"}:X"'])
    err = assert_input_error(code, capsys, "control.controller")
    assert "SystemExit" in err


@pytest.mark.parametrize("override, field", [
    ("task.trajectory.boom=[{t0=0.5,t1=3.5,q=3.0}]", "task.trajectory.boom[0].q"),     # beyond the URDF's 0.80
    ("plant.initial.q.boom=1.2", "plant.initial.q.boom"),
    ("hydraulics.cylinders.boom.stroke=0.001", "plant.initial.q.boom"),                  # the pose off the stroke
    ("hydraulics.cylinders.boom.closed_length=10", "plant.initial.q.boom"),
    ("hydraulics.fluid.tank_pressure=1e7", "hydraulics.fluid.tank_pressure"),             # tank above the supply
])
def test_impossible_plants_and_tasks_are_refused_before_the_run(override, field, capsys):
    """Each of these passed `check` and ran to exit 0 (the boom sent to 3 rad missed by 2.85 rad; a pose past
    an end stop started at 27 MPa; a tank above the supply booked no supply energy): now exit 2 naming the
    field, with the allowed range."""
    code = main(["check", str(PAPER), "--set", override])
    err = assert_input_error(code, capsys, field)
    assert "allowed" in err


def test_an_interrupt_the_moment_the_handlers_are_in_is_an_interrupt(monkeypatch, capsys):
    """A Ctrl-C can land between the handlers' installation and the guarded call's own try (seen once in
    five loaded rounds: a traceback of KeyboardInterrupt raised on entering _guarded): still exit 1, one line."""
    import boomsim.cli as cli

    def lands_on_entry(fn, args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_guarded", lands_on_entry)
    assert cli.main(["check", str(PAPER)]) == 1
    assert capsys.readouterr().err.strip() == "boomsim: interrupted before the run started; nothing written"


def test_out_naming_a_file_is_bad_input_for_sweep_and_report(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'name = "s"\nscenario = "{PAPER}"\n[set]\n"run.duration" = 0.1\n')
    assert "not a folder" in assert_input_error(main(["sweep", str(sweep), "--out", str(afile), "--workers", "0",
                                                      "--quiet"]), capsys, "--out")
    runs = [tmp_path / "a", tmp_path / "b"]
    for r in runs:
        assert main(["run", str(OPEN), "--out", str(r), "--quiet", "--no-recording", "--set", "run.duration=0.1"]) == 0
    capsys.readouterr()
    assert "not a folder" in assert_input_error(main(["report", *map(str, runs), "--out", str(afile)]), capsys, "--out")
    assert afile.read_text() == "x"


@pytest.mark.parametrize("errno, words", [(30, "Read-only file system"), (28, "No space left on device")])
def test_a_file_system_that_refuses_writes_is_exit_1_with_one_line(errno, words, tmp_path, monkeypatch, capsys):
    """sweep, report and sweep-report on a read-only mount or a full disk: a failed write (exit 1), not a
    fault of boomsim's (exit 3)."""
    import boomsim.output
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'name = "s"\nscenario = "{OPEN}"\n[set]\n"run.duration" = 0.1\n'
                     '[axes.seed]\nkey = "run.seed"\nvalues = [0, 1]\n')          # an axis: a figure to draw
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    assert main(["run", str(OPEN), "--out", str(tmp_path / "r"), "--quiet", "--set", "run.duration=0.1"]) == 0
    capsys.readouterr()

    def refuse(*a, **k):
        raise OSError(errno, words, str(out / "x"))
    monkeypatch.setattr(boomsim.output, "swap_in", refuse)
    monkeypatch.setattr(boomsim.output, "mark", refuse)
    for args in (["sweep", str(sweep), "--out", str(tmp_path / "new"), "--workers", "0", "--quiet"],
                 ["report", str(tmp_path / "r")], ["sweep-report", str(out)]):
        code = main(args)
        err = capsys.readouterr().err.strip()
        assert code == 1 and len(err.splitlines()) == 1 and words in err and "internal" not in err, (args, err)


def test_files_and_values_no_field_takes_are_bad_input_naming_them(tmp_path, capsys):
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 5000 + "]" * 5000 + "\n")
    long_name = "n" * 300
    cases = [
        (["check", str(PAPER), "--set", "run.duration=" + "1" * 100000], "--set run.duration", "more digits"),
        (["check", str(PAPER), "--set", "a." * 3000 + "b=1"], "--set", "at most 12"),
        (["check", str(deep)], str(deep), "nested too deeply"),
        (["check", str(SCENARIOS)], "scenario", "is a folder"),
        (["check", str(PAPER), "--set", f'name="{long_name}"'], "name", "1 to 100 characters"),
        (["run", str(PAPER), "--out", str(tmp_path / "o"), "--quiet", "--set", "run.duration=0.1", "--set",
          'control.controller="user_controllers:DuplicateTelemetry"'], "control.controller", "more than once"),
    ]
    for args, field, words in cases:
        assert words in assert_input_error(main(args), capsys, field), args[:3]


def test_a_byte_order_mark_and_a_table_in_set_are_read_as_meant(tmp_path, capsys):
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + PAPER.read_bytes())
    assert main(["check", str(bom)]) == 0
    from boomsim.scenario import load_scenario
    s = load_scenario(PAPER, ["run={duration=0.5}"])              # merged into [run], not replacing it
    base = load_scenario(PAPER)
    assert s.run.duration == 0.5 and (s.run.dt, s.run.seed, s.run.control_rate) == (
        base.run.dt, base.run.seed, base.run.control_rate)


def test_check_and_dry_run_say_whether_they_ran_user_code(tmp_path, capsys, monkeypatch):
    import controllers
    monkeypatch.setattr(controllers, "USER_MODULES", {})
    assert main(["check", str(PAPER)]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1] == "user code: none imported (only boomsim's own controllers)"
    mine = tmp_path / "mine.py"
    mine.write_text("class C:\n    uses_task = True\n    def __init__(self, p, i): pass\n"
                    "    def reset(self, info): pass\n    def step(self, t, s, v): v[:] = 0.0\n")
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'name = "s"\nscenario = "{PAPER}"\ncontrollers = ["pv-arc", "{mine}:C"]\n')
    for args in (["check", str(PAPER), "--set", f'control.controller="{mine}:C"'],
                 ["sweep", str(sweep), "--dry-run", "--out", str(tmp_path / "o")]):
        monkeypatch.setattr(controllers, "USER_MODULES", {})
        assert main(args) == 0
        assert f"user code: imported and ran {mine}" in capsys.readouterr().out
