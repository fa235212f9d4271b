"""The `boomsim` command.

    boomsim run SCENARIO.toml [--out DIR] [--set key=value ...] [--no-recording] [--quiet]
    boomsim check SCENARIO.toml [--set key=value ...]      validate only
    boomsim compare SCENARIO.toml [--controllers a,b,c] [--out DIR]   one scenario, several controllers, report
    boomsim report RUN_DIR [RUN_DIR ...] [--out DIR]       figures; a comparison for several runs

Exit status: 0 completed; 1 the run diverged or was interrupted (its files are still written);
2 bad input (one line on stderr naming the field and the allowed values).
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from boomsim.errors import InputError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="boomsim", description="Hydraulic-arm co-simulation (MuJoCo + hydraulics).")
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a scenario and write recording.rrd, signals.parquet, summary.json")
    run.add_argument("scenario", type=Path)
    run.add_argument("--out", type=Path, default=None, help="output folder (default runs/<scenario name>)")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario field, e.g. --set plant.payload=45 (repeatable)")
    run.add_argument("--no-recording", action="store_true", help="skip recording.rrd")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    rep = sub.add_parser("report", help="figures of finished runs, and a comparison when several are given")
    rep.add_argument("runs", type=Path, nargs="+", metavar="RUN_DIR")
    rep.add_argument("--out", type=Path, default=None, help="where comparison.* go (default: the first run's parent)")
    cmp_ = sub.add_parser("compare", help="run one scenario with several controllers, then report")
    cmp_.add_argument("scenario", type=Path)
    cmp_.add_argument("--controllers", default="pv-arc,4way-arc,pid", help="comma-separated (default: %(default)s)")
    cmp_.add_argument("--out", type=Path, default=None, help="output folder (default runs/<scenario name>)")
    cmp_.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    cmp_.add_argument("--quiet", action="store_true")
    check = sub.add_parser("check", help="validate a scenario without running it")
    check.add_argument("scenario", type=Path)
    check.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return _dispatch(args)
    except InputError as exc:
        print(f"boomsim: error: {exc}", file=sys.stderr)
        return 2


def _dispatch(args) -> int:
    from boomsim.cosim import Simulation
    from boomsim.scenario import load_scenario

    if args.command == "report":
        return _report(args.runs, args.out)
    if args.command == "compare":
        return _compare(args)

    scenario = load_scenario(args.scenario, args.overrides)
    sim = Simulation(scenario)          # builds the plant and controller: every input error surfaces here
    if args.command == "check":
        print(f"{scenario.name}: ok ({scenario.kind}, {scenario.run.duration:g} s, controller {scenario.controller})")
        return 0
    out = args.out or Path("runs") / scenario.name
    return _run_and_write(sim, out, args.quiet, not args.no_recording)


def _run_and_write(sim, out: Path, quiet: bool, recording: bool = True) -> int:
    from boomsim.output import write_run

    # Ctrl-C: finish the current step, keep what was recorded, write the files, exit 1
    result = sim.run(progress=not quiet)
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)      # do not lose the files to a second Ctrl-C
    try:
        paths = write_run(out, result, recording=recording)
    finally:
        signal.signal(signal.SIGINT, previous)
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
            err = ", ".join(f"{j} {e:.4f}" for j, e in r["max_abs_error_rad"].items() if e is not None)
            print(f"{r['controller']:>9}: supply {r['supply_cp_J']:.0f} J (LS {r['supply_ls_J']:.0f} J), "
                  f"max error {err} rad" + (f", saving vs 4way-arc {saving:.1f}%" if saving is not None else ""))
        print(f"wrote {out / 'comparison.png'}, {out / 'comparison.json'}")
    return 0


def _compare(args) -> int:
    from boomsim.cosim import Simulation
    from boomsim.scenario import load_scenario

    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    sims = [Simulation(load_scenario(args.scenario, args.overrides + [f'control.controller="{c}"'])) for c in names]
    out = args.out or Path("runs") / sims[0].scenario.name
    code = 0
    for name, sim in zip(names, sims):
        code = max(code, _run_and_write(sim, out / name, args.quiet))
    _report([out / name for name in names], out)
    return code


if __name__ == "__main__":
    sys.exit(main())
