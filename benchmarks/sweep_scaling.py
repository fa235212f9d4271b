"""How a sweep scales: process pool with 2 workers against 1, a Dask cluster against the pool, and the
sweep machinery's own overhead, as ratios measured in this one run.

    uv run --extra cluster python benchmarks/sweep_scaling.py [--runs N] [--duration S]

The runs: the paper cycle (`scenarios/paper_boom_50lb.toml`, pv-arc) stretched to `--duration` simulated
seconds (default 100 s, about 1 s of wall time each, recorded at 100 Hz), one seed per run. Each
measurement is a fresh sweep into a temporary folder, timed from submission to the written table, worker
start-up included (a user waits for it): a pool's workers are spawned by the sweep, the Dask cluster is
started before (it stands for a cluster that already exists) and its workers warm up in the sweep.

Printed, with targets (issue 7):
- throughput with 2 workers / 1 worker, on this 2-core machine: >= 1.8. Beside it, the machine's own
  ceiling, measured here too: two independent processes running the same simulations (no sweep code)
  against one. Two vCPUs that share caches and memory bandwidth do not give twice one (seen: 1.6-1.7).
- Dask LocalCluster (2 processes, 1 thread each) throughput / process pool of 2: >= 0.9
- sweep machinery overhead per run, 1 worker: the extra wall time a run costs in a sweep over its own
  wall time, from two sweep lengths (N and N/4 runs), so that the fixed costs (spawning and warming the
  worker, validation, table and figures) drop out: <= 1.05. The fixed seconds are printed, and the whole
  ratio (sweep wall / sum of run walls) of the long sweep too.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _sweep_file(folder: Path, runs: int, duration: float) -> Path:
    path = folder / "scaling.toml"
    path.write_text(f'''name = "scaling"
scenario = "{ROOT / 'scenarios' / 'paper_boom_50lb.toml'}"
controllers = ["pv-arc"]
[set]
"run.duration" = {duration}
"run.record_rate" = 100.0
[axes.seed]
key = "run.seed"
range = {{ start = 0, stop = {runs} }}
''')
    return path


def _measure(sweep, workers=None, scheduler=None) -> dict:
    from boomsim.sweep import run_sweep

    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        outcome = run_sweep(sweep, Path(out), workers=workers, scheduler=scheduler, progress=False)
        wall = time.perf_counter() - t0
    assert outcome.ran == len(outcome.runs), "every run must execute"
    bad = [s["status"] for s in outcome.summaries.values() if s["status"] != "completed"]
    assert not bad, bad
    startups = [w["startup_s"] or 0.0 for w in outcome.timing["workers"]]
    tm = outcome.timing
    print(f"    validate {tm['validate_s']:.2f} s, runs {tm['wall_s']:.2f} s, table and figures {tm['results_s']:.2f} s")
    return {"wall": wall, "runs": outcome.ran, "run_sum": outcome.timing["run_wall_sum_s"],
            "startup_max": max(startups, default=0.0), "workers": len(outcome.timing["workers"])}


_BARE = """
import sys, time
from boomsim.cosim import Simulation
from boomsim.scenario import load_scenario
s = load_scenario(sys.argv[1], ["run.duration=" + sys.argv[2], "run.record_rate=100.0"])
Simulation(s).run()                                   # warm: imports and kernels, as a sweep worker's start-up
t0 = time.perf_counter()
for _ in range(int(sys.argv[3])):
    Simulation(s).run()
print(time.perf_counter() - t0)
"""


def hardware_ceiling(duration: float, runs: int) -> float:
    """Throughput of two independent processes running `runs` simulations each, over one alone."""
    import subprocess
    cmd = [sys.executable, "-c", _BARE, str(ROOT / "scenarios" / "paper_boom_50lb.toml"), str(duration), str(runs)]
    alone = float(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)
    pair = [subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True) for _ in range(2)]
    both = max(float(p.communicate()[0]) for p in pair)
    return 2 * alone / both


def main() -> int:
    from distributed import LocalCluster

    from boomsim.sweep import load_sweep

    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=24)
    ap.add_argument("--duration", type=float, default=100.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        sweep = load_sweep(_sweep_file(Path(tmp), args.runs, args.duration))
        short = load_sweep(_sweep_file(Path(tmp), max(1, args.runs // 4), args.duration))
        _measure(short, workers=0)              # the driver's own first validation and imports, not measured
        ceiling = hardware_ceiling(args.duration, max(2, args.runs // 4))
        one_short = _measure(short, workers=1)
        one = _measure(sweep, workers=1)
        two = _measure(sweep, workers=2)
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
            dask = _measure(sweep, scheduler=cluster.scheduler_address)
    tput = {k: m["runs"] / m["wall"] for k, m in (("one", one), ("two", two), ("dask", dask))}
    print(f"{args.runs} runs of the paper cycle at {args.duration:g} s simulated "
          f"(median run {one['run_sum'] / one['runs']:.2f} s wall at 1 worker)")
    for name, m in (("pool, 1 worker", one), ("pool, 2 workers", two), ("dask, 2 workers", dask)):
        print(f"  {name:<16} {m['wall']:6.1f} s wall, {m['runs'] / m['wall']:.2f} runs/s "
              f"(worker start-up up to {m['startup_max']:.2f} s)")
    scaling = tput["two"] / tput["one"]
    dask_ratio = tput["dask"] / tput["two"]
    per_run = (one["wall"] - one_short["wall"]) / (one["run_sum"] - one_short["run_sum"])
    fixed = one["wall"] - per_run * one["run_sum"]
    print(f"throughput 2 workers / 1 worker: {scaling:.2f} (target >= 1.8); the machine's ceiling, two bare "
          f"processes / one: {ceiling:.2f}; the sweep reaches {scaling / ceiling:.0%} of it")
    print(f"throughput dask / process pool: {dask_ratio:.2f} (target >= 0.9)")
    print(f"sweep machinery overhead per run, 1 worker: {per_run:.3f} (target <= 1.05); fixed cost "
          f"{fixed:.2f} s per sweep; whole ratio at {one['runs']} runs: {one['wall'] / one['run_sum']:.3f}")
    return 0 if scaling >= 1.8 and dask_ratio >= 0.9 and per_run <= 1.05 else 1


if __name__ == "__main__":
    sys.exit(main())
