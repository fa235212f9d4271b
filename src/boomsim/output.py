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


def write_json(path: Path, obj, where: str = "--out") -> None:
    """Write a JSON file (summary.json, sweep.json) through a temporary file: a reader sees the old file or
    the new one, never half. NaN/inf become null; the folder is made if needed. Only over a file boomsim
    wrote (`claim`, InputError naming `where`); the folder's marker then lists it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _write_through(path, where, lambda tmp: tmp.write_text(json_text(obj)))


def json_text(obj) -> str:
    """A JSON file's text as boomsim writes it (NaN/inf as null, indented)."""
    return json.dumps(clean_json(obj), indent=2) + "\n"


def save_figure(fig, path: Path, where: str = "--out", **savefig) -> Path:
    """A matplotlib figure into `path` the way write_json writes (claimed, through a temporary file)."""
    path = Path(path)
    _write_through(path, where, lambda tmp: fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", **savefig))
    return path


def _write_through(path: Path, where: str, write) -> None:
    """`write(tmp)` a file beside `path`, then swap it in: only over a file boomsim wrote (`claim`)."""
    claim(path.parent, [path.name], where)
    tmp = temporary(path)
    try:
        write(tmp)
        swap_in(path.parent, {path.name: tmp})
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


#: every file a run may leave in its folder (report adds figure.png); an earlier run's are replaced
RUN_FILES = ("signals.parquet", "recording.rrd", "summary.json", "figure.png")
LOCK_NAME = ".boomsim.lock"
#: in every folder boomsim writes into: the names of the files it wrote there (it replaces or removes only
#: those, never a user's file of the same name)
MARKER = ".boomsim-files.json"


def owned_files(folder: Path) -> set[str]:
    """The files of `folder` boomsim wrote (its marker). A folder an older boomsim wrote, without a marker,
    is recognised by its own JSON: a run's summary.json, a sweep's sweep.json, a comparison.json."""
    folder = Path(folder)
    try:
        data = json.loads((folder / MARKER).read_text())
        return {str(n) for n in data.get("files", [])} if isinstance(data, dict) else set()
    except (OSError, ValueError):
        pass
    owned: set[str] = set()
    for name, keys, files in _LEGACY:
        try:
            data = json.loads((folder / name).read_text())
        except (OSError, ValueError):
            continue
        first = data[0] if isinstance(data, list) and data else data
        if isinstance(first, dict) and keys <= set(first):
            owned |= set(files) | ({p.name for p in folder.glob("sweep_*.png")} if name == "sweep.json" else set())
    return owned


#: how a folder an older boomsim wrote (no marker) is recognised: its JSON file, keys of it, the files it owns
_LEGACY = (("summary.json", {"status", "energy", "scenario"}, RUN_FILES),
           ("sweep.json", {"runs_total", "executor", "timing"}, ("sweep.json", "results.parquet", "results.csv")),
           ("comparison.json", {"controller", "supply_cp_J", "run"}, ("comparison.json", "comparison.png")))


def claim(folder: Path, names, where: str = "--out") -> None:
    """Refuse (InputError naming `where`) to write `names` into `folder` where a file or folder of such a
    name is there that boomsim did not write."""
    folder = Path(folder)
    mine = owned_files(folder)
    for name in names:
        path = folder / name
        if path.is_dir() and not path.is_symlink():
            raise InputError(where, f"{path} is a folder; boomsim writes a file of that name there: choose "
                             "another --out, or move the folder")
        if (path.exists() or path.is_symlink()) and name not in mine:
            raise InputError(where, f"{path} was not written by boomsim, which replaces only its own files: "
                             "choose another --out, or move the file")


def mark(folder: Path, add=(), remove=()) -> None:
    """Record in the folder's marker that boomsim wrote `add` and no longer holds `remove`."""
    folder = Path(folder)
    _write_marker(folder, (owned_files(folder) | set(add)) - set(remove))


def _write_marker(folder: Path, names: set[str]) -> None:
    tmp = temporary(folder / MARKER)
    try:
        tmp.write_text(json.dumps({"files": sorted(names)}) + "\n")
        os.replace(tmp, folder / MARKER)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def swap_in(folder: Path, new: dict[str, Path], drop=()) -> None:
    """Move each written temporary file `new[name]` over `folder/name`, and remove the boomsim files of
    `drop` that this write does not replace (an earlier run's recording when this one has none): the old
    files stay whole until everything new is written, so a failed write leaves the earlier results."""
    folder = Path(folder)
    mine = owned_files(folder) | set(new)
    _write_marker(folder, mine)                     # first: a kill mid-swap leaves nothing unclaimed
    for name, tmp in new.items():
        os.replace(tmp, folder / name)
    gone = [n for n in drop if n not in new and n in mine]
    for name in gone:
        (folder / name).unlink(missing_ok=True)
    if gone:
        _write_marker(folder, mine - set(gone))


def temporary(path: Path) -> Path:
    """Where a file is written before it is swapped in (hidden, beside it: the same file system)."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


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
                       mode_names=result.mode_names, fault_names=result.fault_names)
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

    At the start the folder is checked: a file there of a name boomsim writes that boomsim did not write
    (`claim`) is refused. An earlier run's files stay until the end. During the run the signals stream to
    `signals.partial.arrow` (an Arrow IPC stream, readable up to its last whole batch: `read_signals`) and
    the recording to `recording.partial.rrd`. `close(summary)` converts the signals to a temporary parquet
    file in row groups of ROW_GROUP rows, writes the summary beside it, and only then swaps the new files in
    over the earlier run's (`swap_in`): a run that fails to write (a full disk) leaves the earlier results
    whole. Without a summary (a sweep's worker: the driver writes it) only the signals and recording."""

    def __init__(self, out_dir: Path, scenario, plant, telemetry_shown=None, signals: bool = True,
                 recording: bool = True, mode_names=None, fault_names=None):
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        partials = (SIGNALS_PARTIAL, RECORDING_PARTIAL)
        claim(self.out, RUN_FILES + partials)
        for name in partials:
            (self.out / name).unlink(missing_ok=True)
        mark(self.out, add=[n for n, on in zip(partials, (signals, recording)) if on])
        self.signals, self.recording = signals, recording
        self.scenario, self.plant, self.telemetry_shown = scenario, plant, telemetry_shown
        self.mode_names, self.fault_names = mode_names, fault_names
        self._schema = None
        self._ipc = self._file = self._rec = None

    @classmethod
    def for_simulation(cls, out_dir: Path, sim, signals: bool = True, recording: bool = True) -> "RunWriter":
        """The writer of a `cosim.Simulation`'s run (the CLI's and a sweep worker's)."""
        return cls(out_dir, sim.scenario, sim.plant, getattr(sim.controller, "telemetry_shown", None),
                   signals=signals, recording=recording, mode_names=getattr(sim.controller, "mode_names", None),
                   fault_names=getattr(sim.controller, "fault_names", None))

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
                                        self.telemetry_shown, mode_names=self.mode_names,
                                        fault_names=self.fault_names)

    def write(self, rows: np.ndarray, vis_t: np.ndarray, vis_qpos: np.ndarray, vis_sites: np.ndarray) -> None:
        if self._ipc is not None and len(rows):
            batch = pa.record_batch([pa.array(rows[:, i]) for i in range(rows.shape[1])], schema=self._schema)
            self._ipc.write_batch(batch)
            self._file.flush()                            # to the OS: a killed process keeps it
        if self._rec is not None:
            self._rec.write(rows, vis_t, vis_qpos, vis_sites)

    def close(self, summary: dict | None) -> dict[str, Path]:
        try:
            return self._finish(summary)
        except BaseException:            # a full disk: the earlier run's files stay, the partial ones too
            self.abort()
            for name in ("signals.parquet", "summary.json"):      # the temporaries, swapped in or not
                temporary(self.out / name).unlink(missing_ok=True)
            raise

    def abort(self) -> None:
        """Close the streams without finishing the files (an error path): the partial files keep what
        reached them, and no rerun stream is left for a finaliser to flush into a failing disk."""
        if self._ipc is not None:
            for f in (self._ipc.close, self._file.close):
                try:
                    f()
                except Exception:            # noqa: BLE001  (the error being handled says what went wrong)
                    pass
            self._ipc = None
        if self._rec is not None:
            self._rec.abort()
            self._rec = None

    def _finish(self, summary) -> dict[str, Path]:
        import pyarrow.ipc

        paths: dict[str, Path] = {}
        new: dict[str, Path] = {}                       # name -> the file to swap in under it
        if self._ipc is not None:
            self._ipc.close()
            self._file.close()
            partial, final = self.out / SIGNALS_PARTIAL, self.out / "signals.parquet"
            tmp = temporary(final)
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
            new["signals.parquet"] = tmp
            paths["signals"] = final
        if self._rec is not None:
            self._rec.close()
            new["recording.rrd"] = self.out / RECORDING_PARTIAL
            paths["recording"] = self.out / "recording.rrd"
        if summary is not None:
            tmp = temporary(self.out / "summary.json")
            tmp.write_text(json_text(summary))
            new["summary.json"] = tmp
            paths["summary"] = self.out / "summary.json"
        # the earlier run's files go now, all but the summary of a sweep's run (its driver writes it)
        swap_in(self.out, new, drop=[n for n in RUN_FILES if summary is not None or n != "summary.json"])
        if self._ipc is not None:
            (self.out / SIGNALS_PARTIAL).unlink(missing_ok=True)
        mark(self.out, remove=(SIGNALS_PARTIAL, RECORDING_PARTIAL))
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
