"""Time to the first result: a whole `boomsim run` process against the bare imports it cannot avoid.

    uv run python benchmarks/startup.py [--repeats N]

Numerator: `python -m boomsim.cli run scenarios/paper_boom_50lb.toml --no-recording --quiet` (imports,
model building, loading the numba kernels from their cache, the 10 s simulation, writing signals.parquet
and summary.json), whole process, warm caches. Denominator: `python -c "import mujoco, numba, numpy"`.
Both run as child processes, alternated, median of the repeats (issue 7: target <= 1.6).

Beside it:
- the floor any numba-compiled program has: the same imports plus calling one trivial `@njit(cache=True)`
  function from its cache (numba sets up its typing registries on the first compiled call);
- the cold first run after install: every numba kernel compiled (a fresh NUMBA_CACHE_DIR), as a user's first
  command runs it (the controller's kernel compiled in a second process while the loop compiles here, on a
  machine with two cores: `boomsim.jit_cache`), and in one process (BOOMSIM_NO_AHEAD=1: what a one-core
  machine gets).

"Warm" means what a user's install has after its first command: Python's bytecode caches written and
numba's kernels cached. The children run without PYTHONDONTWRITEBYTECODE (this machine sets it, which
would make every start recompile all of numba's and mujoco's Python source).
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
RUN = [sys.executable, "-m", "boomsim.cli", "run", str(ROOT / "scenarios" / "paper_boom_50lb.toml"),
       "--no-recording", "--quiet"]
BASE = [sys.executable, "-c", "import mujoco, numba, numpy"]
FLOOR_SRC = "from numba import njit\n@njit(cache=True)\ndef f(x):\n    return x + 1.0\n"


def _timed(cmd, env, cwd) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, cwd=cwd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        run = RUN + ["--out", str(tmp / "out")]
        (tmp / "floor_mod.py").write_text(FLOOR_SRC)
        floor = [sys.executable, "-c", "import mujoco, numpy, floor_mod; floor_mod.f(1.0)"]
        floor_env = dict(env, PYTHONPATH=str(tmp))
        for cmd, e in ((run, env), (BASE, env), (floor, floor_env)):      # warm: bytecode and kernel caches
            _timed(cmd, e, ROOT)
        runs, bases, floors = [], [], []
        for _ in range(args.repeats):
            runs.append(_timed(run, env, ROOT))
            bases.append(_timed(BASE, env, ROOT))
            floors.append(_timed(floor, floor_env, ROOT))
        cold = _timed(run, dict(env, NUMBA_CACHE_DIR=str(tmp / "numba-cold")), ROOT)
        cold_one = _timed(run, dict(env, NUMBA_CACHE_DIR=str(tmp / "numba-cold-one"), BOOMSIM_NO_AHEAD="1"), ROOT)
    r, b, f = statistics.median(runs), statistics.median(bases), statistics.median(floors)
    print(f"boomsim run paper_boom_50lb --no-recording: {r:.2f} s (median of {args.repeats}, warm caches)")
    print(f"python -c 'import mujoco, numba, numpy':    {b:.2f} s")
    print(f"ratio run / imports: {r / b:.2f} (target <= 1.6; per repeat "
          f"{', '.join(f'{x / y:.2f}' for x, y in zip(runs, bases))})")
    print(f"floor, the imports + one cached numba function: {f:.2f} s = {f / b:.2f} x the imports; warm run / floor: "
          f"{r / f:.2f} (target <= 1.15; per repeat {', '.join(f'{x / y:.2f}' for x, y in zip(runs, floors))})")
    print(f"cold first run (every kernel compiled): {cold:.1f} s = {cold / b:.1f} x the imports "
          f"(target <= 10 s, <= 20 x); in one process: {cold_one:.1f} s = {cold_one / b:.1f} x")
    return 0 if r / b <= 1.6 else 1


if __name__ == "__main__":
    sys.exit(main())
