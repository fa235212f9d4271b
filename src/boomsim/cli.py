"""The `boomsim` command.

    boomsim run SCENARIO.toml [--out DIR] [--set key=value ...] [--no-recording] [--quiet] [--time-limit S]
    boomsim check SCENARIO.toml [--set key=value ...]      validate only
    boomsim compare SCENARIO.toml [--controllers a,b,c] [--out DIR] [--no-recording]   one scenario, several
                                                           controllers, report (default runs/<name>/compare)
    boomsim report RUN_DIR [RUN_DIR ...] [--out DIR]       figures; a comparison for several runs
    boomsim sweep SWEEP.toml [--out DIR] [--workers N] [--scheduler ADDRESS] [--limit N] [--dry-run]
    boomsim sweep-report DIR                               redraw a sweep's figures from its results table
    boomsim fmu export SCENARIO.toml [--out FILE.fmu] [--set key=value ...] [--valve-block B] [--fmi-version 2|3]
                                                           the scenario's plant as an FMI 2.0 (or 3.0)
                                                           co-simulation FMU

Exit status: 0 completed (a sweep: every run has its row, whatever its status); 1 the run diverged or was
interrupted (its files are still written; a sweep: interrupted, the finished runs are kept);
2 bad input (one line on stderr naming the field and the allowed values); 3 a fault of boomsim's own (one
line; BOOMSIM_DEBUG=1 shows the traceback, BOOMSIM_DEBUG=0 or unset does not). A run whose controller holds
the process in compiled code past a second interrupt or its --time-limit is killed by boomsim's watcher
(status 137, one line; the streamed signals stay in signals.partial.arrow).
"""

from __future__ import annotations

import argparse
import gc
import os
import signal
import sys
import time
from pathlib import Path

from boomsim.errors import InputError, describe


class _EmptyPath(Path().__class__):
    """An --out given as '' (kept apart from '.', which Path('') would silently become)."""


def _out_path(value: str) -> Path:
    return _EmptyPath(".") if not value.strip() else Path(value)


def _checked_out(out: Path | None) -> Path | None:
    if isinstance(out, _EmptyPath):
        raise InputError("--out", "got an empty path; allowed: a folder path (the current folder is '.')")
    return out


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="boomsim", description="Hydraulic-arm co-simulation (MuJoCo + hydraulics).")
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a scenario and write recording.rrd, signals.parquet, summary.json")
    run.add_argument("scenario", type=Path, help="scenario file (TOML), e.g. scenarios/paper_boom_50lb.toml")
    run.add_argument("--out", type=_out_path, default=None, help="output folder (default runs/<scenario name>)")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario field, e.g. --set plant.payload=45 (repeatable)")
    run.add_argument("--no-recording", action="store_true", help="skip recording.rrd")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--time-limit", type=float, default=None, metavar="SECONDS",
                     help="stop the run (status timeout, files written) after this much wall time")
    rep = sub.add_parser("report", help="figures of finished runs, and a comparison when several are given")
    rep.add_argument("runs", type=Path, nargs="+", metavar="RUN_DIR", help="folders of finished runs")
    rep.add_argument("--out", type=_out_path, default=None, help="where comparison.* go (default: the first run's parent)")
    cmp_ = sub.add_parser("compare", help="run one scenario with several controllers, then report")
    cmp_.add_argument("scenario", type=Path, help="scenario file (TOML)")
    cmp_.add_argument("--controllers", default="pv-arc,4way-arc,pid",
                      help="comma-separated registry names, module:Class or file.py:Class (default: %(default)s)")
    cmp_.add_argument("--out", type=_out_path, default=None,
                      help="output folder: one subfolder per controller (default runs/<scenario name>/compare)")
    cmp_.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                      help="override a scenario field for every controller's run (repeatable)")
    cmp_.add_argument("--no-recording", action="store_true", help="skip each run's recording.rrd")
    cmp_.add_argument("--quiet", action="store_true", help="no progress bar")
    cmp_.add_argument("--time-limit", type=float, default=None, metavar="SECONDS",
                      help="stop each controller's run after this much wall time (status timeout)")
    sw = sub.add_parser("sweep", help="run a sweep file: a scenario over axes, controllers and seeds")
    sw.add_argument("sweep", type=Path, help="sweep file (TOML), e.g. sweeps/payload_0_100lb.toml")
    sw.add_argument("--out", type=_out_path, default=None, help="output folder (default runs/<sweep name>)")
    sw.add_argument("--workers", type=int, default=None,
                    help="local worker processes (default: one per core; 0: run in this process)")
    sw.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run on the Dask cluster at ADDRESS (default: $DASK_SCHEDULER_ADDRESS if set)")
    sw.add_argument("--limit", type=int, default=None, metavar="N", help="run at most N of the runs still to run")
    sw.add_argument("--dry-run", action="store_true", help="validate every run and list them; run nothing")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    swr = sub.add_parser("sweep-report", help="redraw a sweep's figures and percentiles from results.parquet")
    swr.add_argument("dir", type=Path, metavar="DIR", help="a sweep's output folder (with results.parquet)")
    check = sub.add_parser("check", help="validate a scenario without running it")
    check.add_argument("scenario", type=Path, help="scenario file (TOML)")
    check.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                       help="override a scenario field before validation (repeatable)")
    fmu = sub.add_parser("fmu", help="FMI co-simulation: export a scenario's plant as an FMU")
    fmu_sub = fmu.add_subparsers(dest="fmu_command", required=True)
    exp = fmu_sub.add_parser("export", help="the scenario's plant as an FMI 2.0 or 3.0 co-simulation FMU (needs the "
                             "fmi extra); the machine that loads it needs Python with boomsim")
    exp.add_argument("scenario", type=Path, help="scenario file (TOML) of an arm")
    exp.add_argument("--out", type=_out_path, default=None, help="the .fmu file (default <scenario name>.fmu)")
    exp.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario field before export (repeatable)")
    exp.add_argument("--valve-block", default=None, choices=("programmable", "four_way_spool"),
                     help="the valve block whose commands are the inputs (default: the scenario's "
                          "hydraulics.valve_block, or the block its controller drives)")
    exp.add_argument("--fmi-version", default="2", choices=("2", "3"),
                     help="FMI 2.0 (pythonfmu, default) or 3.0 (pythonfmu3) co-simulation")
    return p


class _Interrupts:
    """Ctrl-C and SIGTERM for one command, in three phases. Before a run (imports, building): a
    KeyboardInterrupt, nothing is written yet. During a run (`running`): only a flag, which the simulation
    checks where its compiled loop returns to Python and stops there, so no interrupt ever lands inside the
    writing of a chunk. Once the loop has ended (`hold`): held back until the files are written."""

    def __init__(self):
        self.phase = "raise"
        self.fired = False           # an interrupt came: the command stops after the files it owes
        self.raised = False          # ... and was raised as a KeyboardInterrupt (before a run)
        self.previous = {}
        self.sim = None              # the run in progress: its episode says whether a controller holds on
        self.during_run = 0          # interrupts since the run started
        self.watchdog = None

    def handler(self, signum, frame):
        self.fired = True
        if self.phase == "flag":
            # the first stops the run where its loop next returns to Python; a second also stops a Python
            # controller that has not returned (its files are still written)
            self.during_run += 1
            episode = self.sim.episode if self.sim is not None else None
            if self.during_run >= 2 and episode is not None and episode.in_user_code:
                from boomsim.errors import HardStop
                raise HardStop("interrupted", f"stopped by a second interrupt at t = {episode.t:.4f} s: the "
                               "controller had not returned from step()")
        if self.phase == "raise":
            if frame is not None and "llvmlite" in frame.f_code.co_filename:
                # inside numba's compiler callback (a kernel compiled at start-up): an exception raised
                # there is printed and swallowed by ctypes, so stop at the run's start instead
                self.phase = "pending"
                return
            self.phase = "hold"
            self.raised = True
            raise KeyboardInterrupt

    def running(self, sim=None, out: Path | None = None, time_limit: float | None = None) -> None:
        if self.phase == "pending":         # interrupted during start-up: the run does not start
            self.phase = "hold"
            self.raised = True
            raise KeyboardInterrupt
        self.phase = "flag"
        self.sim, self.during_run = sim, 0
        if sim is not None and self.previous:
            self.watchdog = _Watchdog(sim, out, time_limit)

    def hold(self) -> None:
        self.phase = "hold"
        if self.watchdog is not None:
            self.watchdog.stop()
            self.watchdog = None

    def rearm(self) -> None:
        """For the next run of the same command (compare), unless the user has already interrupted."""
        self.phase = "hold" if self.fired else "raise"

    def __enter__(self):
        import threading
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.previous[sig] = signal.signal(sig, self.handler)
        return self

    def __exit__(self, *exc):
        if self.watchdog is not None:
            self.watchdog.stop()
            self.watchdog = None
        for sig, old in self.previous.items():
            signal.signal(sig, old)


class _Watchdog:
    """The last resort while a run's loop runs. Python's signal handlers only run when the main thread
    executes Python, so a controller stuck in compiled code (a kernel's endless loop holds the interpreter
    lock, so no thread of this process can act either) would ignore every Ctrl-C and SIGTERM. A small watcher
    process reads each signal from the wakeup fd (written by the C-level handler, whatever the main thread
    does) and, when the run has not ended FORCE_S seconds after a second signal or three graces past its
    wall-time limit, prints one line and kills this process (exit status 137: the files streamed so far stay
    readable). The run's end closes the pipe, and the watcher leaves."""

    FORCE_S = 5.0

    def __init__(self, sim, out: Path | None, time_limit: float | None):
        import subprocess

        from boomsim.cosim import wall_grace

        read_fd, self._w = os.pipe()
        os.set_blocking(self._w, False)
        deadline = -1.0 if time_limit is None else time_limit + 3 * wall_grace(time_limit)
        why_limit = f"the run did not stop at its wall-time limit of {time_limit:g} s" if time_limit else ""
        where = f" in {out}" if out is not None else ""
        tail = (": its controller holds the process; killed it, without summary.json: the signals streamed "
                f"so far are in signals.partial.arrow{where}")
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-I", "-S", "-c", _WATCHER, str(read_fd), str(os.getpid()), repr(deadline),
                 repr(self.FORCE_S), f"the run did not stop within {self.FORCE_S:g} s of a second interrupt" + tail,
                 why_limit + tail], pass_fds=(read_fd,), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                start_new_session=True)     # its own session: the terminal's Ctrl-C reaches only boomsim
        except OSError:                      # no process to spare: the run goes on without the last resort
            self._proc = None
        os.close(read_fd)
        self._previous_fd = signal.set_wakeup_fd(self._w, warn_on_full_buffer=False) if self._proc else None

    def stop(self) -> None:
        if self._proc is not None:
            try:
                signal.set_wakeup_fd(self._previous_fd)
            except ValueError:
                pass
        os.close(self._w)                    # EOF: the watcher leaves
        self._proc = None


#: the watcher process of _Watchdog: argv = read fd, pid, deadline s (< 0: none), force s, two messages
_WATCHER = """
import os, select, signal, sys, time
fd, pid, deadline, force = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
t0, count, second = time.monotonic(), 0, None
while True:
    now = time.monotonic() - t0
    waits = [t - now for t in ((deadline if deadline >= 0 else None), (None if second is None else second + force))
             if t is not None]
    ready, _, _ = select.select([fd], [], [], max(0.0, min(waits)) if waits else None)
    if ready:
        data = os.read(fd, 256)
        if not data:
            sys.exit(0)
        count += sum(b in (signal.SIGINT, signal.SIGTERM) for b in data)
        if count >= 2 and second is None:
            second = time.monotonic() - t0
    now = time.monotonic() - t0
    why = sys.argv[5] if second is not None and now >= second + force else (
        sys.argv[6] if deadline >= 0 and now >= deadline else None)
    if why:
        os.write(2, ("boomsim: " + why + chr(10)).encode())
        os.kill(pid, signal.SIGKILL)
        sys.exit(0)
"""


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command in ("sweep", "sweep-report"):      # the sweep driver handles its own interrupts
        return _guarded(_dispatch, args)
    args.interrupts = _Interrupts()
    try:                    # outside the handlers: a Ctrl-C the moment they are in, before _guarded's own try
        with args.interrupts:
            return _guarded(_dispatch, args)
    except KeyboardInterrupt:
        return _interrupted_at_start()


_INTERRUPTED_AT_START = False


def _interrupted_at_start() -> int:
    global _INTERRUPTED_AT_START
    _INTERRUPTED_AT_START = True
    print("boomsim: interrupted before the run started; nothing written", file=sys.stderr)
    return 1


def _guarded(fn, args) -> int:
    interrupts = getattr(args, "interrupts", None)
    try:
        return fn(args)
    except KeyboardInterrupt:
        return _interrupted_at_start()
    except InputError as exc:
        print(f"boomsim: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # the reader went away (`boomsim ... | head`): not a fault; keep Python from complaining at exit
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1
    except OSError as exc:
        # the file system, not boomsim (a read-only mount, a full disk): a failed write, one line
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"boomsim: cannot write: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1
    except Exception as exc:
        if interrupts is not None and interrupts.raised:
            # the KeyboardInterrupt landed inside an extension's initialisation (`import mujoco`), which
            # turned it into its own error ("ImportError: initialization failed"): it is the interrupt
            return _interrupted_at_start()
        # a fault of boomsim's, not of the input: one line (BOOMSIM_DEBUG=1 shows the traceback), exit 3
        if debug_enabled():
            raise
        print(f"boomsim: internal error: {describe(exc)} (please report it; BOOMSIM_DEBUG=1 shows the "
              "traceback)", file=sys.stderr)
        return 3


def debug_enabled() -> bool:
    """BOOMSIM_DEBUG set to anything but empty, 0, false, no or off: tracebacks instead of one line."""
    return os.environ.get("BOOMSIM_DEBUG", "").strip().lower() not in ("", "0", "false", "no", "off")


def controller_folders(names: list[str], instances) -> list[str]:
    """A folder name per controller of a compare that every OS accepts: a registry name as it is, a user's
    controller ("module:Class", "file.py:Class") by its `name` attribute (else its class name), reduced to
    letters, digits, '.', '_' and '-'; repeated names get -2, -3, ..."""
    import re

    import controllers

    out: list[str] = []
    for name, ctl in zip(names, instances):
        label = name if name in controllers.REGISTRY else str(getattr(ctl, "name", "") or type(ctl).__name__)
        label = re.sub(r"[^A-Za-z0-9._-]+", "-", label).strip("-.") or "controller"
        unique, k = label, 2
        while unique in out:
            unique, k = f"{label}-{k}", k + 1
        out.append(unique)
    return out


def _user_code_line() -> str:
    """Whether validating imported (so ran) a user's controller module: a scenario naming one is code."""
    import controllers

    if not controllers.USER_MODULES:
        return "user code: none imported (only boomsim's own controllers)"
    return "user code: imported and ran " + ", ".join(sorted(set(controllers.USER_MODULES.values())))


def _checked_time_limit(limit: float | None) -> float | None:
    import math

    if limit is not None and not (math.isfinite(limit) and limit > 0):
        raise InputError("--time-limit", f"got {limit:g}; allowed: seconds of wall time > 0")
    return limit


def _dispatch(args) -> int:
    from boomsim.cosim import Simulation
    from boomsim.scenario import load_scenario

    _imports_done()

    _checked_out(getattr(args, "out", None))      # before anything is built or run
    _checked_time_limit(getattr(args, "time_limit", None))
    if args.command == "report":
        return _report(args.runs, _checked_out(args.out))
    if args.command == "compare":
        return _compare(args)
    if args.command == "sweep":
        return _sweep(args)
    if args.command == "sweep-report":
        return _sweep_report(args.dir)
    if args.command == "fmu":
        return _fmu_export(args)

    scenario = load_scenario(args.scenario, args.overrides)
    sim = Simulation(scenario)          # builds the plant and controller: every input error surfaces here
    if args.command == "check":
        print(f"{scenario.name}: ok ({scenario.kind}, {scenario.run.duration:g} s, controller {scenario.controller})")
        for (applied, why), f in zip(sim.plant.faults.applied, scenario.faults):
            until = f" to {f.end:g} s" if f.end is not None else ""
            print(f"fault: {f.target} {f.kind} from {f.start:g} s{until}" + ("" if applied else f" (not applied: {why})"))
        print(_user_code_line())
        return 0
    out = _checked_out(args.out) or Path("runs") / scenario.name
    return _run_and_write(sim, out, args.quiet, not args.no_recording, args.interrupts, args.time_limit)


def _fmu_export(args) -> int:
    from boomsim.fmi.export import export_plant
    from boomsim.scenario import read_toml

    out = _checked_out(args.out)
    if out is None:
        name = read_toml(args.scenario, "scenario").get("name")
        out = Path(f"{name if isinstance(name, str) and name.strip() else args.scenario.stem}.fmu")
    path = export_plant(args.scenario, out, args.overrides, args.valve_block, args.fmi_version)
    print(f"wrote {path} (FMI {args.fmi_version}.0 co-simulation; loading it needs Python with boomsim installed)")
    return 0


def _run_and_write(sim, out: Path, quiet: bool, recording: bool, interrupts: _Interrupts,
                   time_limit: float | None = None) -> int:
    """Check and hold the output folder, run (Ctrl-C or SIGTERM: finish the current step, keep what was
    recorded), write the files whole, exit 1 unless the run completed."""
    from boomsim.output import OutputFolder, RunWriter

    with OutputFolder(out):                 # a bad --out fails now, not after the simulation
        sim.after_loop = interrupts.hold
        sim.stop_requested = lambda: interrupts.fired
        interrupts.running(sim, out, time_limit)
        writer = None
        try:
            writer = RunWriter.for_simulation(out, sim, recording=recording)
            result = sim.run(progress=not quiet, sink=writer, keep=False, wall_limit=time_limit)   # memory flat
            paths = writer.close(result.summary)
        except OSError as exc:              # the disk, not the input: what was streamed stays readable
            if writer is not None:
                writer.abort()
            print(f"boomsim: cannot write the run's files in {out}: {exc.strerror or exc}; an earlier run's files "
                  "there are untouched, and what this run wrote stays in its partial files", file=sys.stderr)
            return 1
    s = result.summary
    e = s["energy"]
    line = (f"{s['scenario']}: {s['status']} at {s['sim_time_s']:.3f} s in {s['wall_time_s']:.2f} s wall; "
            f"supply {e['supply_cp_J']:.1f} J (load-sensing {e['supply_ls_J']:.1f} J), work {e['work_J']:.1f} J, "
            f"balance residual {100 * e['balance_residual']:.3f}%")
    print(line)
    print(f"wrote {', '.join(str(p) for p in paths.values())}")
    if s["status"] != "completed":
        print(f"boomsim: {s['message']}", file=sys.stderr)
        return 1
    return 0


def _report(runs: list[Path], out: Path | None) -> int:
    from boomsim.report import comparison, run_figure

    for d in runs:
        print(f"wrote {run_figure(d)}")
    if len(runs) > 1:
        out = out or Path(runs[0]).parent
        result = comparison(runs, out)
        for r in result["runs"]:
            saving = r.get("saving_percent", {}).get("4way-arc", {}).get("constant_pressure")
            if r["controller"] == "4way-arc":
                saving = None                   # the baseline against itself says nothing
            err = ", ".join(f"{j} {e:.4f}" for j, e in r["max_abs_error_rad"].items() if e is not None)
            print(f"{r['controller']:>9}: supply {r['supply_cp_J']:.0f} J (LS {r['supply_ls_J']:.0f} J), "
                  f"max error {err} rad" + (f", saving vs 4way-arc {saving:.1f}%" if saving is not None else ""))
        print(f"wrote {out / 'comparison.png'}, {out / 'comparison.json'}")
    return 0


def _compare(args) -> int:
    from boomsim.cosim import Simulation
    from boomsim.scenario import load_scenario

    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    if not names:
        raise InputError("--controllers", f"got {args.controllers!r}; allowed: comma-separated controller names, "
                         "e.g. pv-arc,4way-arc,pid")
    sims = [Simulation(load_scenario(args.scenario, args.overrides + [f'control.controller="{c}"'])) for c in names]
    out = _checked_out(args.out) or Path("runs") / sims[0].scenario.name / "compare"
    folders = controller_folders(names, [s.controller for s in sims])
    code, done = 0, []
    for name, folder, sim in zip(names, folders, sims):
        code = max(code, _run_and_write(sim, out / folder, args.quiet, not args.no_recording, args.interrupts,
                                        args.time_limit))
        done.append(out / folder)
        if args.interrupts.fired:           # interrupted: the runs not started are not started
            print(f"boomsim: compare stopped after {name}; not run: {', '.join(names[len(done):]) or 'none'}",
                  file=sys.stderr)
            break
        args.interrupts.rearm()
    written = [d for d in done if (d / "summary.json").is_file() and (d / "signals.parquet").is_file()]
    if written:                             # runs whose files could not be written are not compared
        _report(written, out)
    return code


def _sweep(args) -> int:
    from boomsim.sweep import expand, load_sweep, run_sweep

    if args.workers is not None and args.workers < 0:
        raise InputError("--workers", f"got {args.workers}; allowed: 0 (this process) or more")
    if args.limit is not None and args.limit < 1:
        raise InputError("--limit", f"got {args.limit}; allowed: 1 or more")
    sweep = load_sweep(args.sweep)
    out = _checked_out(args.out) or Path("runs") / sweep.name
    t0 = time.perf_counter()
    if args.limit is None:
        runs = expand(sweep, progress=not args.quiet)      # every run validated before any starts
    else:                                         # only the runs --limit will start are built
        from boomsim.sweep import _finished, validate_runs
        runs = expand(sweep, validate=False, progress=not args.quiet)
        validate_runs(sweep, [r for r in runs if _finished(out, r, sweep) is None][:args.limit])
    validated_in = time.perf_counter() - t0
    samples = len({r.sample for r in runs})
    controllers = list(dict.fromkeys(r.controller for r in runs))
    print(f"{sweep.name}: {len(runs)} runs = {samples} plant samples x {len(controllers)} controllers "
          f"({', '.join(controllers)}), validated in {validated_in:.1f} s")
    if args.dry_run:
        from boomsim.sweep import _finished
        done = sum(_finished(out, r, sweep) is not None for r in runs)
        print(f"{done} finished in {out}, {len(runs) - done} to run")
        print(_user_code_line())
        for r in runs[:10]:
            vals = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v!r}"
                             for k, v in r.axis_values.items())
            print(f"  {r.run_id}  sample {r.sample:>4}  {r.controller:<9} {vals}")
        if len(runs) > 10:
            print(f"  ... {len(runs) - 10} more")
        return 0
    outcome = run_sweep(sweep, out, workers=args.workers, scheduler=args.scheduler, limit=args.limit,
                        progress=not args.quiet, runs=runs, validated_in=validated_in)
    counts: dict[str, int] = {}
    for s in outcome.summaries.values():
        counts[s.get("status", "?")] = counts.get(s.get("status", "?"), 0) + 1
    print(f"{sweep.name}: ran {outcome.ran}, found {outcome.skipped} finished; "
          + ", ".join(f"{v} {k}" for k, v in sorted(counts.items())) + f"; {outcome.timing['wall_s']:.1f} s wall")
    failed = [s for s in outcome.summaries.values() if s.get("status") != "completed"]
    for s in failed[:10]:
        meta = s.get("sweep", {})
        print(f"  {meta.get('run_id', '?')} {meta.get('controller', '')}: {s.get('status')}: {s.get('message', '')}")
    if len(failed) > 10:
        print(f"  ... {len(failed) - 10} more not completed: see the status and message columns of results.csv")
    if outcome.table_path is not None:
        print(f"wrote {outcome.table_path}, {out / 'results.csv'}, {out / 'sweep.json'}")
    if outcome.interrupted:
        print("boomsim: sweep interrupted; the finished runs are kept: run the same command to go on",
              file=sys.stderr)
        return 1
    return 0


def _sweep_report(folder: Path) -> int:
    from boomsim.report import percentile_text, sweep_figures

    table = percentile_text(folder)          # reads the table first: a foreign folder fails before figures
    try:
        for path in sweep_figures(folder):
            print(f"wrote {path}")
    except InputError as exc:
        if "matplotlib" not in str(exc):
            raise
        print("boomsim: no figures without matplotlib (the 'report' extra); the table:", file=sys.stderr)
    print(table)
    return 0


def _imports_done() -> None:
    """The collector back on after the imports (`console_main` turned it off), what they built frozen:
    numba's, MuJoCo's and boomsim's modules are some hundred thousand objects that live as long as the
    process, and the collector's passes over them as they were built were a tenth of a warm run's CPU
    (measured with perf); frozen, no later pass visits them."""
    global _GC_HELD
    if _GC_HELD:
        _GC_HELD = False
        gc.freeze()
        gc.enable()


_GC_HELD = False                      # the command turned the collector off for its imports


def console_main() -> None:
    """The `boomsim` command (and `python -m boomsim.cli`)."""
    global _GC_HELD
    # numpy's and scipy's OpenBLAS each start a pool of one thread per core, which spin between calls: on a
    # run's 3x3 to 7x7 matrices they only burn the other core (0.3-0.5 s of CPU in a warm 2 s `boomsim run`,
    # measured). Before numpy is first imported (this module imports none); a user's own setting stands, and
    # sweep workers inherit it. Here, not at import: importing boomsim.cli changes nothing in a caller's process
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    # numba colours the messages of the typing attempts that fail, which it builds whether or not they are
    # ever shown (a compile tries many): plain text cut a cold first run's compile by ~5 % (one process, three
    # pairs: 34.5 s against 36.3 s, measured). It reads this when it is first imported; a user's setting stands
    os.environ.setdefault("NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING", "1")
    if gc.isenabled():
        gc.disable()                  # through the imports (`_imports_done`)
        _GC_HELD = True
    code = main()
    if _INTERRUPTED_AT_START:
        # a Ctrl-C that landed inside an extension's import code is flagged by CPython as unhandled, and the
        # interpreter would then end itself by SIGINT (exit -2) although it was handled: nothing is written
        # yet, so leave with the status we promise
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    console_main()
