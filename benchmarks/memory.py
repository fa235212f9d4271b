"""Memory and file size of long runs: peak RSS flat in duration, files a known function of their rates.

    uv run python benchmarks/memory.py [--durations 60,3600] [--no-recording]

Each run is `boomsim run scenarios/soak_three_joints_1h.toml --set run.duration=D` (three joints, pv-arc,
recording on), in a fresh child process whose peak RSS is read with getrusage in a parent of its own.
Printed: peak RSS per duration and their ratio (flat: about 1), the files' sizes, and bytes per signal row
and per 3D pose, the numbers behind the README's size formula. Targets (issue 8): the hour under 400 MB.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SOAK = ROOT / "scenarios" / "soak_three_joints_1h.toml"
_MEASURE = """
import resource, subprocess, sys
subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL)
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
"""


def measure(duration: float, out: Path, recording: bool) -> dict:
    cmd = [sys.executable, "-m", "boomsim.cli", "run", str(SOAK), "--out", str(out), "--quiet",
           "--set", f"run.duration={duration}"] + ([] if recording else ["--no-recording"])
    kb = int(subprocess.run([sys.executable, "-c", _MEASURE, *cmd], capture_output=True, text=True, check=True,
                            cwd=ROOT).stdout)
    summary = json.loads((out / "summary.json").read_text())
    import pyarrow.parquet as pq
    rows = pq.ParquetFile(out / "signals.parquet").metadata.num_rows
    sizes = {p.name: p.stat().st_size for p in out.iterdir() if not p.name.startswith(".")}
    return {"rss_MB": kb / 1024, "rows": rows, "sizes": sizes, "status": summary["status"]}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--durations", default="60,3600")
    ap.add_argument("--no-recording", action="store_true")
    args = ap.parse_args()
    durations = [float(d) for d in args.durations.split(",")]
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for d in durations:
            results[d] = measure(d, Path(tmp) / f"d{d:g}", not args.no_recording)
    for d, r in results.items():
        sizes = ", ".join(f"{k} {v / 1e6:.1f} MB" for k, v in sorted(r["sizes"].items()) if k != "summary.json")
        per_row = {k: v / r["rows"] for k, v in r["sizes"].items() if k != "summary.json"}
        print(f"{d:g} s simulated: peak RSS {r['rss_MB']:.0f} MB, {r['rows']} rows; {sizes}; per row: "
              + ", ".join(f"{k} {v:.0f} B" for k, v in sorted(per_row.items())))
    first, last = results[durations[0]], results[durations[-1]]
    print(f"RSS {durations[-1]:g} s / {durations[0]:g} s: {last['rss_MB'] / first['rss_MB']:.2f} (flat: ~1); "
          f"the longest run {last['rss_MB']:.0f} MB (target < 400 MB)")
    return 0 if last["rss_MB"] < 400 else 1


if __name__ == "__main__":
    sys.exit(main())
