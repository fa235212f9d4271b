"""A run's files: signals.parquet (every signal, SI units in the column names), summary.json, recording.rrd."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from boomsim.errors import InputError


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


def write_json(path: Path, obj) -> None:
    """Write a JSON file (summary.json, sweep.json) through a temporary file: a reader sees the old file or
    the new one, never half. NaN/inf become null; the folder is made if needed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(clean_json(obj), indent=2) + "\n")
    os.replace(tmp, path)


#: every file a run may leave in its folder (report adds figure.png); an earlier run's are removed
RUN_FILES = ("signals.parquet", "recording.rrd", "summary.json", "figure.png")
LOCK_NAME = ".boomsim.lock"


class OutputFolder:
    """A run's output folder, checked before the run starts and held (flock) while the run lives.

    `open()` raises a one-line InputError naming `--out` when the folder cannot be made or written, or when
    another live boomsim run holds it; the lock dies with the process, so a killed run leaves no stale lock,
    and a run that ends removes the lock file.
    """

    def __init__(self, path: Path, where: str = "--out"):
        self.path = Path(path)
        self.where = where
        self._fd: int | None = None

    def open(self) -> "OutputFolder":
        path, where = self.path, self.where
        if "\0" in str(path):
            raise InputError(where, f"got {str(path)!r}; a path cannot hold a NUL character")
        try:
            path.mkdir(parents=True, exist_ok=True)
        except FileExistsError:
            raise InputError(where, f"{path} exists and is not a folder") from None
        except OSError as exc:
            raise InputError(where, f"cannot create {path}: {exc.strerror or exc}") from None
        if not path.is_dir():
            raise InputError(where, f"{path} exists and is not a folder")
        import fcntl
        try:
            self._fd = os.open(path / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise InputError(where, f"cannot write into {path}: {exc.strerror or exc}") from None
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(self._fd)
            self._fd = None
            raise InputError(where, f"{path}: another boomsim run is writing into this folder; wait for it or "
                             "choose another --out") from None
        return self

    def close(self) -> None:
        if self._fd is not None:
            try:
                os.unlink(self.path / LOCK_NAME)     # while still held: a finished folder keeps no lock file
            except OSError:
                pass
            os.close(self._fd)                       # releases the lock
            self._fd = None

    def __enter__(self) -> "OutputFolder":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()


def write_run(out_dir: Path, result, recording: bool = True) -> dict[str, Path]:
    """Write the files of a run held in memory (a `cosim.RunResult`, run with keep=True) into out_dir: the
    same writer a streaming run uses, fed once (files renamed into place, the summary last)."""
    writer = RunWriter(out_dir, result.scenario, result.plant, result.telemetry_shown, recording=recording,
                       mode_names=result.mode_names)
    writer.start(result.columns)
    writer.write(result.signals, result.vis_time, result.vis_qpos, result.vis_sites)
    return writer.close(result.summary)


SIGNALS_PARTIAL = "signals.partial.arrow"
RECORDING_PARTIAL = "recording.partial.rrd"
#: rows per parquet row group when the streamed signals are converted (bounds the memory of the conversion)
ROW_GROUP = 8192


class RunWriter:
    """A run's files written while it runs (the CLI's sink for `Simulation.run`): memory flat in duration,
    and a killed run leaves files that hold everything up to the last chunk handed over.

    At the start an earlier run's files in the folder are removed. During the run the signals stream to
    `signals.partial.arrow` (an Arrow IPC stream, readable up to its last whole batch: `read_signals`) and
    the recording to `recording.partial.rrd`. `close(summary)` converts the signals to `signals.parquet` in
    row groups of ROW_GROUP rows, renames the recording into place and writes `summary.json` last. Without
    a summary (a sweep's worker: the driver writes it) only the signals and recording are finished."""

    def __init__(self, out_dir: Path, scenario, plant, telemetry_shown=None, signals: bool = True,
                 recording: bool = True, mode_names=None):
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        for name in RUN_FILES + (SIGNALS_PARTIAL, RECORDING_PARTIAL):
            (self.out / name).unlink(missing_ok=True)
        self.signals, self.recording = signals, recording
        self.scenario, self.plant, self.telemetry_shown = scenario, plant, telemetry_shown
        self.mode_names = mode_names
        self._schema = None
        self._ipc = self._file = self._rec = None

    @classmethod
    def for_simulation(cls, out_dir: Path, sim, signals: bool = True, recording: bool = True) -> "RunWriter":
        """The writer of a `cosim.Simulation`'s run (the CLI's and a sweep worker's)."""
        return cls(out_dir, sim.scenario, sim.plant, getattr(sim.controller, "telemetry_shown", None),
                   signals=signals, recording=recording, mode_names=getattr(sim.controller, "mode_names", None))

    def start(self, columns: list[str]) -> None:
        """Called by the run before its first chunk, with the signal column names."""
        import pyarrow.ipc

        if self.signals:
            self._schema = pa.schema([(c, pa.float64()) for c in columns],
                                     metadata={"scenario": self.scenario.name,
                                               "units": "SI; the unit is the last part of each column name"})
            self._file = open(self.out / SIGNALS_PARTIAL, "wb")
            self._ipc = pyarrow.ipc.new_stream(self._file, self._schema)
            # the schema is written with the first batch: an empty one now, so that a run killed before its
            # first chunk still leaves a readable file (no rows)
            self._ipc.write_batch(pa.record_batch([pa.array([], pa.float64())] * len(columns), schema=self._schema))
            self._file.flush()
        if self.recording:
            from boomsim.recording import RecordingWriter      # rerun costs ~0.4 s of import: only when used
            self._rec = RecordingWriter(self.out / RECORDING_PARTIAL, self.scenario, self.plant, columns,
                                        self.telemetry_shown, mode_names=self.mode_names)

    def write(self, rows: np.ndarray, vis_t: np.ndarray, vis_qpos: np.ndarray, vis_sites: np.ndarray) -> None:
        if self._ipc is not None and len(rows):
            batch = pa.record_batch([pa.array(rows[:, i]) for i in range(rows.shape[1])], schema=self._schema)
            self._ipc.write_batch(batch)
            self._file.flush()                            # to the OS: a killed process keeps it
        if self._rec is not None:
            self._rec.write(rows, vis_t, vis_qpos, vis_sites)

    def close(self, summary: dict | None) -> dict[str, Path]:
        import pyarrow.ipc

        paths: dict[str, Path] = {}
        if self._ipc is not None:
            self._ipc.close()
            self._file.close()
            partial, final = self.out / SIGNALS_PARTIAL, self.out / "signals.parquet"
            tmp = final.with_name(f".{final.name}.{os.getpid()}.tmp")
            with pa.OSFile(str(partial), "rb") as source:     # read, not mapped: mapped pages count as memory
                reader = pyarrow.ipc.open_stream(source)
                schema = reader.schema
                # float signals do not repeat: dictionary pages only cost time (60 -> 13 ms for 10k rows x 125
                # columns) and size (4.0 -> 3.6 MB); per-page statistics serve no reader of these files
                with pq.ParquetWriter(tmp, schema, use_dictionary=False, write_statistics=False) as writer:
                    pending, n = [], 0
                    for batch in reader:
                        pending.append(batch)
                        n += batch.num_rows
                        if n >= ROW_GROUP:
                            writer.write_table(pa.Table.from_batches(pending, schema))
                            pending, n = [], 0
                    if pending:
                        writer.write_table(pa.Table.from_batches(pending, schema))
            os.replace(tmp, final)
            partial.unlink()
            paths["signals"] = final
        if self._rec is not None:
            self._rec.close()
            os.replace(self.out / RECORDING_PARTIAL, self.out / "recording.rrd")
            paths["recording"] = self.out / "recording.rrd"
        if summary is not None:
            paths["summary"] = self.out / "summary.json"
            write_json(paths["summary"], summary)
        return paths


def read_signals(path: Path) -> dict[str, np.ndarray]:
    """The signals of signals.parquet, or of a killed run's signals.partial.arrow up to its last whole batch."""
    path = Path(path)
    if path.suffix == ".arrow":
        import pyarrow.ipc
        batches = []
        with pa.OSFile(str(path), "rb") as source:
            try:
                reader = pyarrow.ipc.open_stream(source)
            except pa.ArrowInvalid:
                raise InputError(str(path), "holds no signals: the run was stopped before it wrote any") from None
            schema = reader.schema
            try:
                for batch in reader:
                    batches.append(batch)
            except (pa.ArrowInvalid, OSError):          # a batch cut off by the kill
                pass
        table = pa.Table.from_batches(batches, schema)
    else:
        table = pq.read_table(path)
    return {name: table.column(name).to_numpy() for name in table.column_names}
