"""A run's files: signals.parquet (every signal, SI units in the column names), summary.json, recording.rrd."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq


def write_signals(path: Path, result) -> None:
    table = pa.table({name: pa.array(result.signals[:, i]) for i, name in enumerate(result.columns)})
    table = table.replace_schema_metadata({"scenario": result.scenario.name,
                                           "units": "SI; the unit is the last part of each column name"})
    # float signals do not repeat: dictionary pages only cost time (60 -> 13 ms for 10k rows x 125 columns)
    # and size (4.0 -> 3.6 MB); per-page statistics serve no reader of these files
    pq.write_table(table, path, use_dictionary=False, write_statistics=False)


def clean_json(obj):
    """JSON has no NaN/inf: write them as null."""
    if isinstance(obj, dict):
        return {k: clean_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean_json(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def write_summary(path: Path, summary: dict) -> None:
    path.write_text(json.dumps(clean_json(summary), indent=2) + "\n")


def write_run(out_dir: Path, result, recording: bool = True) -> dict[str, Path]:
    """Write the three files of a run into out_dir (created); returns their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"signals": out_dir / "signals.parquet", "summary": out_dir / "summary.json"}
    write_signals(paths["signals"], result)
    if recording:
        from boomsim.recording import write_recording      # rerun costs ~0.4 s of import: only when used

        paths["recording"] = out_dir / "recording.rrd"
        write_recording(paths["recording"], result)
    write_summary(paths["summary"], result.summary)
    return paths


def read_signals(path: Path) -> dict[str, np.ndarray]:
    table = pq.read_table(path)
    return {name: table.column(name).to_numpy() for name in table.column_names}
