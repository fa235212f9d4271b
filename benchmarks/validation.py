"""How long a sweep takes to validate before it runs, against one `boomsim check` of its base scenario.

    uv run python benchmarks/validation.py [SWEEP] [--repeats N]

Numerator: `boomsim sweep SWEEP --dry-run` (every run's scenario checked, and what its plant and controller
would refuse: what a sweep does before its first run; a plant or controller that several runs share is
built once), whole process. Denominator: `boomsim check` of the sweep's
base scenario, whole process. Both warm (bytecode and numba caches), alternated, median of the repeats.
Beside it: `--dry-run --limit 8`, which builds only the runs a `--limit 8` would start. Target: the
600-run plant_uncertainty.toml within 2 times the check.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _timed(cmd) -> float:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, cwd=ROOT, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep", nargs="?", default=str(ROOT / "sweeps" / "plant_uncertainty.toml"))
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "src"))
    from boomsim.sweep import load_sweep
    sweep = load_sweep(args.sweep)
    cli = [sys.executable, "-m", "boomsim.cli"]
    with tempfile.TemporaryDirectory() as tmp:
        dry = cli + ["sweep", args.sweep, "--dry-run", "--out", str(Path(tmp) / "out")]
        check = cli + ["check", str(sweep.scenario_path)]
        for cmd in (check, dry):
            _timed(cmd)                                   # warm-up: bytecode and kernel caches
        drys, checks, limited = [], [], []
        for _ in range(args.repeats):
            drys.append(_timed(dry))
            checks.append(_timed(check))
            limited.append(_timed(dry + ["--limit", "8"]))
    d, c, lim = (statistics.median(x) for x in (drys, checks, limited))
    print(f"{Path(args.sweep).name}: validating every run {d:.1f} s = {d / c:.2f} x one boomsim check ({c:.2f} s); "
          f"--limit 8: {lim:.2f} s = {lim / c:.2f} x (median of {args.repeats}; target for every run: <= 2)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
