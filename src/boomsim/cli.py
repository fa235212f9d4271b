"""The `boomsim` command.

    boomsim run SCENARIO.toml [--out DIR] [--set key=value ...] [--no-recording] [--quiet]
    boomsim check SCENARIO.toml [--set key=value ...]      validate only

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

    scenario = load_scenario(args.scenario, args.overrides)
    sim = Simulation(scenario)          # builds the plant and controller: every input error surfaces here
    if args.command == "check":
        print(f"{scenario.name}: ok ({scenario.kind}, {scenario.run.duration:g} s, controller {scenario.controller})")
        return 0
    from boomsim.output import write_run

    out = args.out or Path("runs") / scenario.name
    # Ctrl-C: finish the current step, keep what was recorded, write the files, exit 1
    result = sim.run(progress=not args.quiet)
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)      # do not lose the files to a second Ctrl-C
    try:
        paths = write_run(out, result, recording=not args.no_recording)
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


if __name__ == "__main__":
    sys.exit(main())
