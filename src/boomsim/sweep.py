"""Sweeps: one scenario run over axes of its fields, several controllers and seeds, into one results table.

A sweep file (`sweeps/*.toml`) names a base scenario, the controllers to run and axes over any scenario field,
by the dotted keys of `--set`. Axes combine as a product, or vary together when zipped; each combination is
a *plant sample*, run once with every controller, so comparisons between controllers are paired.

    name = "payload_0_100lb"                  # required: names runs/<name>
    scenario = "../scenarios/paper_boom_50lb.toml"   # required, relative to this file
    controllers = ["pv-arc", "4way-arc", "pid"]      # default: the scenario's own
    baselines = ["4way-arc", "pid"]           # paired savings against these (default: those run of these two)
    seed = 0                                  # default seed of the random axes (each axis draws its own stream)
    zip = [["payload", "beta"]]               # axes that vary together (equal lengths); the rest: a product
    [set]                                     # fixed overrides for every run
    "sensors.pressure_noise" = 2.0e4
    [options]
    recording = false                         # keep each run's recording.rrd
    signals = false                           # keep each run's signals.parquet
    record_rate = 0.0                         # Hz, run.record_rate of every run (0: the scenario's own)
    time_limit = 600.0                        # s of wall time per run (status "timeout" past it)
    [axes.payload]
    key = "plant.payload"                     # or keys = [...]: one value into several fields
    linspace = { start = 0.0, stop = 45.36, num = 10 }
    [report]
    metrics = ["joints.boom.max_abs_error_rad", "energy.supply_cp_J"]   # figures (default: errors, energies)

Axis kinds (exactly one per axis): `values = [...]`; `linspace = {start, stop, num}`;
`logspace = {start, stop, num}` (geometric, start and stop are values, not exponents);
`range = {start, stop, step}` (whole numbers, e.g. seeds); random draws, each with `samples = N` and an optional
`seed`: `uniform = {low, high}`, `normal = {mean, std}` (optional `low`/`high` truncate by redrawing),
`lognormal = {median, sigma}` (median * exp(sigma N(0, 1))), `choice = {values = [...], weights = [...]}`.
`scale = true` makes the axis value a factor on each key's value in the resolved base scenario (e.g. seal
friction x0.5-x3 over three friction fields).

Each run is identified by a hash of its fully resolved scenario table (controller included), of the model
files it reads, of boomsim's version and of the source code that computes it: a finished run is found by that id and not run again, and changing
one axis value reruns only the runs it changes. Runs go to a `concurrent.futures.Executor`: a local process
pool (default, `boomsim.workers.WorkerPool`), an existing Dask cluster (`boomsim.workers.DaskExecutor`), or
this process (`workers = 0`). On the first two a run that overruns `time_limit` (plus its grace) whatever its
controller does has its worker killed and replaced (status "timeout"), and a worker that dies fails only the
run it held (status "crashed", run again on resume); the other runs go on.
"""

from __future__ import annotations

import concurrent.futures as cf
import copy
import functools
import hashlib
import itertools
import json
import math
import os
import signal
import socket
import time
import zlib
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from boomsim.errors import InputError, describe, first_line
from boomsim.output import OutputFolder, claim, swap_in, temporary, write_json
from boomsim.params import check_value

RANDOM_KINDS = ("uniform", "normal", "lognormal", "choice")
GRID_KINDS = ("values", "linspace", "logspace", "range")
AXIS_KINDS = GRID_KINDS + RANDOM_KINDS
#: a run with this status is not run again on resume (timeout: only if the time limit was not raised); a
#: "crashed" run (its worker process died under it: os-level kill, segfault) is run again
FINAL_STATUS = ("completed", "diverged", "failed", "timeout")
DEFAULT_BASELINES = ("4way-arc", "pid")
#: runs in one sweep file: each is validated (~25 ms) and held (~6 KB) before any starts (10^5: ~40 min)
MAX_RUNS = 100_000


@dataclass(frozen=True)
class Axis:
    """One swept quantity: a name, the dotted scenario keys it sets, and its resolved values."""

    name: str
    keys: tuple[str, ...]
    kind: str
    values: tuple                  # the axis values (factors when scale)
    scale: bool = False
    spec: dict = field(default_factory=dict)   # as written, for sweep.json

    @property
    def random(self) -> bool:
        return self.kind in RANDOM_KINDS

    @property
    def numeric(self) -> bool:
        return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in self.values)


@dataclass(frozen=True)
class Sweep:
    name: str
    description: str
    source: Path
    scenario_path: Path
    controllers: tuple[str, ...]
    baselines: tuple[str, ...]
    axes: tuple[Axis, ...]
    groups: tuple[tuple[str, ...], ...]        # axes varying together, in declaration order
    fixed: dict                                # [set]
    recording: bool = False
    signals: bool = False
    record_rate: float = 0.0
    time_limit: float = 600.0
    metrics: tuple[str, ...] = ()
    seed: int = 0


@dataclass
class RunSpec:
    """One run of a sweep: its plant sample, controller, the values it sets, and the resolved scenario."""

    index: int
    sample: int
    controller: str
    values: dict                 # dotted key -> resolved value
    axis_values: dict            # axis name -> axis value (a factor for scale axes)
    raw: dict                    # the resolved scenario table
    run_id: str = ""


# ---------------------------------------------------------------------------------------------- the sweep file

def _number(value, where, lo=None, hi=None, lo_open=False, typ=float):
    return check_value(value, {"lo": lo, "hi": hi, "lo_open": lo_open}, where, typ)


def _params(table, where, required, optional=()):
    if not isinstance(table, dict):
        raise InputError(where, f"expected a table {{{', '.join(required)}}}, got {table!r}")
    for k in table:
        if k not in required and k not in optional:
            raise InputError(f"{where}.{k}", f"unknown field; allowed: {', '.join((*required, *optional))}")
    for k in required:
        if k not in table:
            raise InputError(f"{where}.{k}", "missing; required")
    return table


def _scalar_list(values, where) -> list:
    if not isinstance(values, list) or not values:
        raise InputError(where, "expected a non-empty list of values")
    for i, v in enumerate(values):
        if isinstance(v, (dict, list)):
            raise InputError(f"{where}[{i}]", f"got {v!r}; allowed: a number, string or boolean")
        if isinstance(v, float) and not math.isfinite(v):
            raise InputError(f"{where}[{i}]", f"got {v!r}; allowed: a finite number")
    return values


def _axis_seed(sweep_seed: int, name: str) -> list[int]:
    # an axis without its own seed draws a stream of its own: two axes of the same distribution must not
    # draw the same numbers (crc32 of the name is stable across runs and machines)
    return [sweep_seed, zlib.crc32(name.encode())]


def _axis(name: str, t: Any, sweep_seed: int) -> Axis:
    where = f"axes.{name}"
    if not isinstance(t, dict):
        raise InputError(where, "expected a table with key (or keys) and one of " + ", ".join(AXIS_KINDS))
    allowed = {"key", "keys", "scale", "samples", "seed", "description", *AXIS_KINDS}
    for k in t:
        if k not in allowed:
            raise InputError(f"{where}.{k}", f"unknown field; allowed: {', '.join(sorted(allowed))}")
    if ("key" in t) == ("keys" in t):
        raise InputError(f"{where}.key", "give exactly one of key = \"a.b\" or keys = [\"a.b\", ...]")
    keys = [t["key"]] if "key" in t else t["keys"]
    if not isinstance(keys, list) or not keys or not all(isinstance(k, str) and k.strip(".") for k in keys):
        raise InputError(f"{where}.{'key' if 'key' in t else 'keys'}", "expected dotted scenario keys, "
                         "e.g. \"plant.payload\"")
    kinds = [k for k in AXIS_KINDS if k in t]
    if len(kinds) != 1:
        raise InputError(where, f"give exactly one of {', '.join(AXIS_KINDS)}; got {', '.join(kinds) or 'none'}")
    kind = kinds[0]
    spec = t[kind]
    w = f"{where}.{kind}"
    scale = check_value(t.get("scale", False), {}, f"{where}.scale", bool)
    if kind in RANDOM_KINDS:
        if "samples" not in t:
            raise InputError(f"{where}.samples", "missing; a random axis needs its number of draws")
        n = _number(t["samples"], f"{where}.samples", 1, MAX_RUNS, typ=int)
        seed = _number(t["seed"], f"{where}.seed", 0, 2**63 - 1, typ=int) if "seed" in t else None
        rng = np.random.default_rng(seed if seed is not None else _axis_seed(sweep_seed, name))
    else:
        for k in ("samples", "seed"):
            if k in t:
                raise InputError(f"{where}.{k}", f"only for random axes ({', '.join(RANDOM_KINDS)})")
    if kind == "values":
        values = _scalar_list(spec, w)
    elif kind in ("linspace", "logspace"):
        _params(spec, w, ("start", "stop", "num"))
        lo_open = kind == "logspace"
        start = _number(spec["start"], f"{w}.start", 0.0 if lo_open else None, lo_open=lo_open)
        stop = _number(spec["stop"], f"{w}.stop", 0.0 if lo_open else None, lo_open=lo_open)
        num = _number(spec["num"], f"{w}.num", 1, MAX_RUNS, typ=int)
        grid = np.linspace(start, stop, num) if kind == "linspace" else np.geomspace(start, stop, num)
        values = [float(v) for v in grid]
    elif kind == "range":
        _params(spec, w, ("stop",), ("start", "step"))
        start = _number(spec.get("start", 0), f"{w}.start", -2**62, 2**62, typ=int)
        stop = _number(spec["stop"], f"{w}.stop", -2**62, 2**62, typ=int)
        step = _number(spec.get("step", 1), f"{w}.step", typ=int)
        if step == 0 or not 0 < len(range(start, stop, step)) <= MAX_RUNS:
            raise InputError(w, f"got start {start}, stop {stop}, step {step}; allowed: a non-zero step giving "
                             f"1 to {MAX_RUNS} whole numbers")
        values = list(range(start, stop, step))
    elif kind == "uniform":
        _params(spec, w, ("low", "high"))
        low, high = _number(spec["low"], f"{w}.low"), _number(spec["high"], f"{w}.high")
        if high < low:
            raise InputError(f"{w}.high", f"got {high:g}; allowed: >= low = {low:g}")
        if not math.isfinite(high - low):
            raise InputError(w, f"got low {low:g}, high {high:g}; allowed: a finite range (high - low below 1.8e308)")
        values = [float(v) for v in rng.uniform(low, high, n)]
    elif kind == "normal":
        _params(spec, w, ("mean", "std"), ("low", "high"))
        mean, std = _number(spec["mean"], f"{w}.mean"), _number(spec["std"], f"{w}.std", 0.0)
        low = _number(spec["low"], f"{w}.low") if "low" in spec else -math.inf
        high = _number(spec["high"], f"{w}.high") if "high" in spec else math.inf
        if not low < mean < high:
            raise InputError(f"{w}.mean", f"got {mean:g}; allowed: inside (low, high) = ({low:g}, {high:g})")
        values = []
        draws = 0
        while len(values) < n:               # truncation by redrawing: the shape inside the bounds is kept
            x = float(mean + std * rng.standard_normal())
            draws += 1
            if low <= x <= high and math.isfinite(x):
                values.append(x)
            elif draws > 1000 * n + 1000:    # bounded: a std far beyond (low, high) would redraw forever
                raise InputError(f"{w}.std", f"got {std:g}: fewer than 1 draw in 1000 falls inside (low, high) = "
                                 f"({low:g}, {high:g}); allowed: a std that the bounds truncate, not exclude")
    elif kind == "lognormal":
        _params(spec, w, ("median", "sigma"))
        median = _number(spec["median"], f"{w}.median", 0.0, lo_open=True)
        sigma = _number(spec["sigma"], f"{w}.sigma", 0.0)
        with np.errstate(over="ignore"):
            values = [float(v) for v in median * np.exp(sigma * rng.standard_normal(n))]
        if not all(math.isfinite(v) and v > 0.0 for v in values):
            raise InputError(f"{w}.sigma", f"got {sigma:g}: the draws overflow; allowed: a sigma whose draws "
                             "median * exp(sigma z) stay finite (below about 700 / 5)")
    else:   # choice
        _params(spec, w, ("values",), ("weights",))
        options = _scalar_list(spec["values"], f"{w}.values")
        weights = None
        if "weights" in spec:
            weights = spec["weights"]
            if not isinstance(weights, list) or len(weights) != len(options):
                raise InputError(f"{w}.weights", f"expected {len(options)} numbers, one per value")
            weights = np.array([_number(x, f"{w}.weights[{i}]", 0.0) for i, x in enumerate(weights)])
            if weights.sum() <= 0:
                raise InputError(f"{w}.weights", "allowed: non-negative numbers, not all zero")
            weights = weights / weights.sum()
        values = [options[int(i)] for i in rng.choice(len(options), size=n, p=weights)]
    if scale and not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        raise InputError(f"{where}.scale", "a scale axis needs numbers (factors)")
    return Axis(name=name, keys=tuple(k.strip(".") for k in keys), kind=kind, values=tuple(values), scale=scale,
                spec={k: v for k, v in t.items()})


def _scenario_controller(path: Path) -> str:
    from boomsim.scenario import read_toml
    control = read_toml(path, "scenario").get("control", {})
    return str(control.get("controller", "")) if isinstance(control, dict) else ""


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file (module doc); raises InputError naming the field."""
    from boomsim.scenario import read_toml

    path = Path(path)
    raw = read_toml(path, "sweep")
    top = {"name", "description", "scenario", "controllers", "baselines", "seed", "zip", "set", "options",
           "axes", "report"}
    for k in raw:
        if k not in top:
            raise InputError(k, f"unknown field; allowed fields: {', '.join(sorted(top))}")
    for k in ("name", "scenario"):
        if k not in raw:
            raise InputError(k, "missing; required: a string")
    name = check_value(raw["name"], {}, "name", str)
    from boomsim.scenario import MAX_NAME
    if (not name.strip() or name != name.strip() or name in (".", "..") or any(c in name for c in "/\\\0")
            or len(name) > MAX_NAME):
        raise InputError("name", f"got {name[:60]!r}{'...' if len(name) > 60 else ''}; allowed: a folder name of 1 "
                         f"to {MAX_NAME} characters (no separators)")
    description = check_value(raw.get("description", ""), {}, "description", str)
    scenario_path = (path.parent / check_value(raw["scenario"], {}, "scenario", str)).resolve()
    if not scenario_path.is_file():
        raise InputError("scenario", f"file not found: {scenario_path}")
    controllers = raw.get("controllers")
    if controllers is not None:
        if not isinstance(controllers, list) or not controllers or not all(isinstance(c, str) and c for c in controllers):
            raise InputError("controllers", "expected a non-empty list of controller names")
        if len(set(controllers)) != len(controllers):
            raise InputError("controllers", "each controller once")
    seed = _number(raw.get("seed", 0), "seed", 0, 2**63 - 1, typ=int)
    axes_t = raw.get("axes", {})
    if not isinstance(axes_t, dict):
        raise InputError("axes", "expected tables [axes.<name>]")
    axes = tuple(_axis(n, t, seed) for n, t in axes_t.items())
    names = [a.name for a in axes]
    zipped = raw.get("zip", [])
    if not isinstance(zipped, list) or not all(isinstance(g, list) and g for g in zipped):
        raise InputError("zip", "expected a list of lists of axis names, e.g. [[\"payload\", \"beta\"]]")
    seen: set[str] = set()
    for i, g in enumerate(zipped):
        for a in g:
            if a not in names:
                raise InputError(f"zip[{i}]", f"got {a!r}; allowed: axis names {', '.join(names) or '(none)'}")
            if a in seen:
                raise InputError(f"zip[{i}]", f"axis {a!r} is zipped twice")
            seen.add(a)
        lengths = {len(next(x for x in axes if x.name == a).values) for a in g}
        if len(lengths) != 1:
            raise InputError(f"zip[{i}]", f"zipped axes need equal lengths; got {sorted(lengths)}")
    keys_seen: dict[str, str] = {}
    for a in axes:
        for k in a.keys:
            if k in keys_seen:
                raise InputError(f"axes.{a.name}.key", f"{k!r} is already set by axis {keys_seen[k]!r}")
            keys_seen[k] = a.name
    groups, placed = [], set()
    for a in axes:                           # a group stands where its first axis was declared
        if a.name in placed:
            continue
        g = next((tuple(g) for g in zipped if a.name in g), (a.name,))
        groups.append(g)
        placed.update(g)
    fixed = raw.get("set", {})
    if not isinstance(fixed, dict):
        raise InputError("set", "expected a table of \"dotted.key\" = value")
    options = raw.get("options", {})
    if not isinstance(options, dict):
        raise InputError("options", "expected a table")
    opt_allowed = ("recording", "signals", "record_rate", "time_limit")
    for k in options:
        if k not in opt_allowed:
            raise InputError(f"options.{k}", f"unknown field; allowed: {', '.join(opt_allowed)}")
    report = raw.get("report", {})
    if not isinstance(report, dict) or any(k != "metrics" for k in report):
        raise InputError("report", "expected a table with metrics = [\"dotted.summary.key\", ...]")
    metrics = report.get("metrics", [])
    if not isinstance(metrics, list) or not all(isinstance(m, str) and m for m in metrics):
        raise InputError("report.metrics", "expected a list of summary keys, e.g. \"energy.supply_cp_J\"")
    baselines = raw.get("baselines")
    if baselines is not None and (not isinstance(baselines, list) or not all(isinstance(b, str) for b in baselines)):
        raise InputError("baselines", "expected a list of controller names")
    if baselines:
        run_by = list(controllers) if controllers else [_scenario_controller(scenario_path)]
        for b in baselines:
            if b not in run_by:
                raise InputError("baselines", f"got {b!r}; allowed: controllers the sweep runs: {', '.join(run_by)}")
    return Sweep(
        name=name, description=description, source=path.resolve(), scenario_path=scenario_path,
        controllers=tuple(controllers or ()), baselines=tuple(baselines) if baselines is not None else None,
        axes=axes, groups=tuple(groups), fixed=dict(fixed),
        recording=check_value(options.get("recording", False), {}, "options.recording", bool),
        signals=check_value(options.get("signals", False), {}, "options.signals", bool),
        record_rate=_number(options.get("record_rate", 0.0), "options.record_rate", 0.0, 1e6),
        time_limit=_number(options.get("time_limit", 600.0), "options.time_limit", 0.0, 1e7, lo_open=True),
        metrics=tuple(metrics), seed=seed)


# ------------------------------------------------------------------------------------------ resolving the runs

def _resolved_base_value(scenario, raw: dict, key: str, where: str) -> float:
    """The value a dotted key has in the validated base scenario (file, model defaults and [set] applied)."""
    parts = key.split(".")
    node: Any = raw
    for p in parts:                          # written in the scenario (or [set])
        node = node.get(p) if isinstance(node, dict) else None
    if isinstance(node, (int, float)) and not isinstance(node, bool):
        return float(node)
    obj: Any = None
    head, rest = parts[0], parts[1:]
    hyd = scenario.hydraulics
    if head == "hydraulics" and len(rest) == 2 and rest[0] in ("fluid", "supply"):
        obj, attr = getattr(hyd, rest[0]), rest[1]
    elif head == "hydraulics" and len(rest) == 3 and rest[0] == "cylinders" and rest[1] in hyd.cylinders:
        obj, attr = hyd.cylinders[rest[1]], rest[2]
    elif head == "hydraulics" and len(rest) == 3 and rest[0] == "valves" and rest[1] in ("v1", "v2", "v3", "v4", "v5"):
        obj, attr = next(iter(hyd.valves.values()))[int(rest[1][1]) - 1], rest[2]
    elif head == "hydraulics" and len(rest) == 2 and rest[0] == "valves":
        values = {getattr(v, rest[1], None) for v in next(iter(hyd.valves.values()))}
        if len(values) == 1:
            obj, attr = next(iter(hyd.valves.values()))[0], rest[1]
        else:
            raise InputError(where, f"{key!r} differs between valves v1..v5 in the base scenario; scale "
                             "hydraulics.valves.v1.<field> .. v5.<field> instead")
    elif head in ("run", "sensors") and len(rest) == 1:
        obj, attr = getattr(scenario, head), rest[0]
    elif head == "plant" and len(rest) == 1 and scenario.arm is not None:
        obj, attr = scenario.arm, rest[0]
    value = getattr(obj, attr, None) if obj is not None else None
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    raise InputError(where, f"{key!r} has no numeric value in the base scenario to scale; set it there or "
                     "use absolute values")


def _file_digest(path: Path | None) -> str:
    if path is None or not Path(path).is_file():
        return ""
    st = Path(path).stat()
    return _digest_of(str(path), st.st_mtime_ns, st.st_size)


@functools.cache
def _digest_of(path: str, mtime_ns: int, size: int) -> str:
    # keyed by the file's stamp: every run of a sweep names the same model files
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _version() -> str:
    return _versions().get("boomsim", "unknown")


@functools.cache
def code_digest(controller_module: str = "") -> str:
    """Hash of the source that computes a run: every .py file of boomsim and controllers, and the module of
    a user's controller named by import path (`controller_key`). The version alone stays the same across
    commits, and a changed estimator must not find the old results 'finished' (computed once per process)."""
    import controllers
    from boomsim.jit_cache import source_digest
    h = hashlib.sha256(source_digest().encode())          # every .py file of boomsim and controllers
    if controller_module:
        source = controllers.module_file(controller_module)
        if source is not None:
            h.update(source.read_bytes())
    return h.hexdigest()


def controller_key(controller: str) -> str:
    """The module of a controller named "module:Class" or "file.py:Class" (registry names: "")."""
    return controller.rpartition(":")[0] if ":" in controller else ""


def run_id(raw: dict, scenario) -> str:
    """Hash of the resolved scenario table, the files it reads (URDF, hydraulics), boomsim's version and the
    source code that computes it (`code_digest`)."""
    ident = {"scenario": raw, "urdf": _file_digest(scenario.urdf),
             "hydraulics": _file_digest(scenario.hydraulics_file), "boomsim": _version(),
             "code": code_digest(controller_key(scenario.controller))}
    text = json.dumps(ident, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def single_threaded_blas():
    """Limit numpy's BLAS and any OpenMP pool in this process to one thread (a context manager; as a plain
    call, for the rest of the process). A run's linear algebra is on 3x3 to 7x7 matrices, where a pool's
    threads only wait for each other, and two sweep workers with a pool each oversubscribe two cores:
    validating the 600 runs of plant_uncertainty.toml took 76 s with the pool and 38 s without, on a
    loaded 2-core machine (measured)."""
    from threadpoolctl import threadpool_limits
    return threadpool_limits(limits=1)


def expand(sweep: Sweep, validate: bool = True, progress: bool = False) -> list[RunSpec]:
    """Every run of the sweep, in order (plant samples in axis order, controllers innermost), each scenario
    validated (and, with `validate`, its plant and controller built, and the report's metrics checked)
    before anything runs. With `progress`, a bar on stderr for sweeps of more than PROGRESS_RUNS runs."""
    with single_threaded_blas():
        runs = _expand(sweep, validate, progress)
        if validate:
            check_metrics(sweep, runs)
        return runs


#: a sweep of more runs shows a progress bar while it is validated
PROGRESS_RUNS = 500


def _bar(total: int, progress: bool, what: str):
    if not progress or total <= PROGRESS_RUNS:
        return None
    from tqdm import tqdm
    return tqdm(total=total, unit="run", desc=what, disable=None, mininterval=0.5, leave=False)


def _expand(sweep: Sweep, validate: bool, progress: bool = False) -> list[RunSpec]:
    from boomsim.scenario import read_toml, set_value

    base_raw = read_toml(sweep.scenario_path, "scenario")
    _validated(base_raw, sweep.scenario_path, "scenario")      # the file itself, then with the sweep's [set]
    for key, value in sweep.fixed.items():
        set_value(base_raw, key, value, f"set.{key}")
    if sweep.record_rate > 0:
        set_value(base_raw, "run.record_rate", sweep.record_rate, "options.record_rate")
    base = _validated(base_raw, sweep.scenario_path, "set" if sweep.fixed else "options")
    controllers = sweep.controllers or (base.controller,)
    by_name = {a.name: a for a in sweep.axes}
    bases = {k: _resolved_base_value(base, base_raw, k, f"axes.{a.name}.keys") for a in sweep.axes if a.scale
             for k in a.keys}
    # each group: a list of {axis name: value} rows; the product over groups gives the plant samples
    group_rows = [[{n: by_name[n].values[i] for n in g} for i in range(len(by_name[g[0]].values))]
                  for g in sweep.groups]
    n_samples = math.prod(len(r) for r in group_rows) if group_rows else 1
    n_runs = n_samples * len(controllers)
    if n_runs > MAX_RUNS:
        raise InputError("axes", f"{n_samples} plant samples x {len(controllers)} controllers = {n_runs} runs; "
                         f"allowed: at most {MAX_RUNS} in one sweep file (every run is validated, and held in "
                         f"memory, before any starts): split it into several sweep files")
    runs: list[RunSpec] = []
    built: dict[str, Any] = {}
    shared: dict = {}
    bar = _bar(n_runs, progress, "validating")
    for sample, combo in enumerate(itertools.product(*group_rows) if group_rows else [()]):
        axis_values = {k: v for part in combo for k, v in part.items()}
        values = {}
        raw = _paths_copied(base_raw, [k for name in axis_values for k in by_name[name].keys])
        for name, v in axis_values.items():
            a = by_name[name]
            for key in a.keys:
                values[key] = bases[key] * v if a.scale else v
                set_value(raw, key, values[key], f"axes.{name}.key")
        for c in controllers:
            # the runs of one sample differ only in [control]; the rest is shared (nothing changes a run's table)
            r = {**raw, "control": copy.deepcopy(raw.get("control", {}))}
            set_value(r, "control.controller", c, "controllers")
            where = _describe(sample, c, axis_values)
            scenario = _validated(r, sweep.scenario_path, where)
            spec = RunSpec(index=len(runs), sample=sample, controller=c, values=dict(values),
                           axis_values=dict(axis_values), raw=r, run_id=run_id(r, scenario))
            if validate and spec.run_id not in built:
                _build(scenario, where, shared)
                built[spec.run_id] = True
            runs.append(spec)
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    return runs


def _paths_copied(raw: dict, keys: list[str]) -> dict:
    """A copy of `raw` in which the tables along each dotted key are new (what set_value will change); the
    rest is shared (nothing changes a run's table in place)."""
    out = dict(raw)
    for key in keys:
        node = out
        for part in key.split(".")[:-1]:
            if isinstance(node, list):             # [[faults]]: faults.0.start
                if not (part.isdigit() and int(part) < len(node)):
                    break                          # set_value names the index
                part = int(part)
            elif not isinstance(node.get(part), (dict, list)):
                break                              # set_value makes the table (or names the non-table)
            node[part] = type(node[part])(node[part])
            node = node[part]
    return out


def check_metrics(sweep: Sweep, runs: list[RunSpec]) -> None:
    """Refuse a report.metrics entry the results table will not have: the columns of a two-step run of each
    controller's first run, its savings against the baselines, its axes and the keys they set."""
    if not sweep.metrics or not runs:
        return
    from boomsim.cosim import Simulation
    from boomsim.scenario import scenario_from_table

    known: set[str] = set()
    for r in {r.controller: r for r in reversed(runs)}.values():
        summary = Simulation(scenario_from_table(_cut_to_steps(r.raw, 2, "report"), sweep.scenario_path)).run().summary
        numbers: dict = {}
        _flatten(summary, "", numbers)
        known |= {k for k, v in numbers.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
        known |= {f"axis.{n}" for n in r.axis_values} | set(r.values)
    for b in baselines_of(sweep, sweep.controllers or [r.controller for r in runs]):
        known |= {f"saving_vs.{b}.{kind}_percent" for kind in ("constant_pressure", "load_sensing")}
    for m in sweep.metrics:
        if m not in known:
            import difflib
            near = difflib.get_close_matches(m, sorted(known), n=3, cutoff=0.5)
            raise InputError("report.metrics", f"{m!r} is not a column of the results table; "
                             + (f"did you mean {', '.join(map(repr, near))}? " if near else "")
                             + "allowed: numeric summary keys, e.g. 'joints.boom.max_abs_error_rad', "
                             "'energy.supply_cp_J', 'saving_vs.<baseline>.constant_pressure_percent'")


def _cut_to_steps(raw: dict, steps: int, where: str) -> dict:
    """A copy of a run's table that runs only `steps` plant steps (its dt; 1 ms where dt is not a number),
    its faults acting from the start (a fault must start inside the run; the summary's keys stay the same)."""
    from boomsim.scenario import set_value

    r = copy.deepcopy(raw)
    dt = r.get("run", {}).get("dt", 1e-3)
    set_value(r, "run.duration", steps * (dt if isinstance(dt, (int, float)) and dt > 0 else 1e-3), where)
    for fault in r.get("faults", []) if isinstance(r.get("faults"), list) else []:
        if isinstance(fault, dict):
            fault["start"] = 0.0
            fault.pop("end", None)
    return r


def _build(scenario, where: str, shared: dict) -> None:
    from boomsim.cosim import check_buildable
    try:
        check_buildable(scenario, shared)        # the plant and the controller check what the file cannot
    except InputError as exc:
        raise InputError(where, str(exc)) from None


def validate_runs(sweep: Sweep, runs: list[RunSpec]) -> None:
    """Build the plant and controller of each of `runs` (from `expand(sweep, validate=False)`): what
    `expand` does for every run, for the runs a `--limit` will start."""
    with single_threaded_blas():
        shared: dict = {}
        for spec in {r.run_id: r for r in runs}.values():
            where = _describe(spec.sample, spec.controller, spec.axis_values)
            _build(_validated(spec.raw, sweep.scenario_path, where), where, shared)
        check_metrics(sweep, runs)


class UncertaintySet:
    """A sweep file's axes (and its [set]) as a distribution of plants, drawn one sample at a time: domain
    randomisation with the project's own description of plant variation (`boomsim.envs`).

    A draw gives every random axis a fresh value from its distribution (not one of the sweep's pre-drawn
    samples) and every grid axis one of its values, the same index for axes zipped together; scale axes
    multiply the base scenario's value. The sweep's `scenario` and `controllers` are not used."""

    def __init__(self, sweep: Sweep):
        self.sweep = sweep
        self.fixed = dict(sweep.fixed)
        self.by_name = {a.name: a for a in sweep.axes}

    @classmethod
    def load(cls, path: str | Path) -> "UncertaintySet":
        return cls(load_sweep(path))

    def draw(self, rng: np.random.Generator, base_scenario, base_raw: dict) -> dict[str, Any]:
        """One plant sample: {dotted key: value}, [set] included, to apply over `base_raw`."""
        values = dict(self.fixed)
        for group in self.sweep.groups:
            pick = int(rng.integers(len(self.by_name[group[0]].values)))
            for name in group:
                a = self.by_name[name]
                if a.random:           # a fresh draw from the axis's distribution, from the caller's generator
                    spec = {k: v for k, v in a.spec.items() if k not in ("samples", "seed")}
                    v = _axis(name, {**spec, "samples": 1, "seed": int(rng.integers(2**63 - 1))}, 0).values[0]
                else:
                    v = a.values[pick]
                for key in a.keys:
                    values[key] = (_resolved_base_value(base_scenario, base_raw, key, f"axes.{name}.keys") * v
                                   if a.scale else v)
        return values


def _describe(sample: int, controller: str, axis_values: dict) -> str:
    vals = ", ".join(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v!r}" for k, v in axis_values.items())
    return f"sample {sample} ({vals}{', ' if vals else ''}controller {controller})"


def _validated(raw: dict, source: Path, where: str):
    from boomsim.scenario import scenario_from_table
    try:
        return scenario_from_table(raw, source)         # which leaves its table as it was (tested)
    except InputError as exc:
        if where == "scenario":
            raise
        raise InputError(where, str(exc)) from None


# ---------------------------------------------------------------------------------------------- the worker side

_WORKER: dict[str, Any] = {"startup_s": None, "reported": False}


def _worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _warm_up(raw: dict, source: Path) -> float:
    """Import the engine and load (or compile) every numba kernel once in this process: a few plant steps of
    the run's own scenario. Returns the seconds it took (the worker's start-up cost, paid once)."""
    t0 = time.perf_counter()
    from boomsim.cosim import Simulation
    from boomsim.scenario import scenario_from_table

    r = _cut_to_steps(raw, 20, "warm-up")
    try:
        sim = Simulation(scenario_from_table(r, source))
        sim.run()
        # and the loop a Python controller's run takes (its arguments packed), so that a later run of this
        # worker does not compile it inside its wall-time limit
        from boomsim.cosim import packed_loop_args
        packed_loop_args(sim.episode)
    except Exception:        # the run itself reports its own failure; warming up must not hide it
        pass
    return time.perf_counter() - t0


def execute(task: dict) -> dict:
    """Run one sweep run (in a worker process): returns its summary, or a failure row; never raises for a run
    that goes wrong (a diverged, timed-out or raising run is a row with its status and message)."""
    from boomsim.output import clean_json

    source = Path(task["source"])
    if _WORKER["startup_s"] is None:
        if _WORKER.get("blas") is None:
            _WORKER["blas"] = single_threaded_blas()        # for the worker's life (see single_threaded_blas)
        _WORKER["startup_s"] = _warm_up(task["raw"], source)
    startup = None
    if not _WORKER["reported"]:
        startup, _WORKER["reported"] = _WORKER["startup_s"], True
    from boomsim.workers import start_clock
    start_clock(task.get("clock_key"))           # the run's hard wall-time deadline counts from here
    t0 = time.perf_counter()
    try:
        from boomsim.cosim import Simulation
        from boomsim.scenario import scenario_from_table
        writer = None
        sim = Simulation(scenario_from_table(copy.deepcopy(task["raw"]), source))
        if task["signals"] or task["recording"]:       # streamed like a single run's (the driver writes the summary)
            from boomsim.output import RunWriter
            writer = RunWriter.for_simulation(Path(task["out_dir"]), sim, signals=task["signals"],
                                              recording=task["recording"])
        result = sim.run(wall_limit=task["time_limit"], sink=writer, keep=False)   # memory flat in duration
        summary = result.summary
        if writer is not None:
            writer.close(None)
    except InputError as exc:
        summary = {"status": "failed", "message": str(exc)}
    except (Exception, SystemExit) as exc:   # a run must never stop the sweep: its row says what happened
        if writer is not None:
            writer.abort()
        summary = {"status": "failed", "message": describe(exc)}
    return {"run_id": task["run_id"], "summary": clean_json(summary), "worker": _worker_id(),
            "startup_s": startup, "run_wall_s": time.perf_counter() - t0}


def _ignore_sigint() -> None:
    # workers leave Ctrl-C to the driver, which cancels what has not started and stops the pool
    signal.signal(signal.SIGINT, signal.SIG_IGN)


# ------------------------------------------------------------------------------------------------- executors

class InlineExecutor(cf.Executor):
    """Runs each task in this process when it is submitted (`--workers 0`: debugging, the serial reference)."""

    def submit(self, fn, /, *args, **kwargs):
        fut: cf.Future = cf.Future()
        fut.set_running_or_notify_cancel()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001  (KeyboardInterrupt reaches the driver through the future)
            fut.set_exception(exc)
        return fut


@dataclass
class Backend:
    """An executor and what sweep.json says of it."""

    executor: cf.Executor
    kind: str
    workers: int
    address: str = ""

    def submit(self, task: dict) -> cf.Future:
        """One run: on the local pool with a hard deadline (its worker is killed and replaced past it)."""
        if self.kind in ("process-pool", "dask"):
            from boomsim.cosim import wall_grace
            limit = task["time_limit"]
            return self.executor.submit(execute, task, deadline_s=limit + 2 * wall_grace(limit))
        return self.executor.submit(execute, task)


def lost_run(exc: BaseException, time_limit: float) -> dict:
    """The summary of a run whose future failed: its worker died (status "crashed", retried on resume) or
    overran its hard deadline (status "timeout"), or the backend lost it."""
    from boomsim.workers import WorkerCrashed, WorkerOverran

    if isinstance(exc, WorkerOverran):
        return {"status": "timeout", "message": f"past the wall-time limit of {time_limit:g} s the run did not "
                f"return: {exc} and replaced"}
    if isinstance(exc, WorkerCrashed):
        return {"status": "crashed", "message": f"its worker process {exc}"}
    return {"status": "crashed", "message": f"the backend lost the run: {describe(exc)}"}


@contextmanager
def open_backend(workers: int | None, scheduler: str | None):
    """A local process pool of `workers` (default: one per core), this process (`workers = 0`), or the Dask
    cluster at `scheduler` (or DASK_SCHEDULER_ADDRESS)."""
    scheduler = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS") or None
    if scheduler:
        try:
            from distributed import Client
        except ImportError:
            raise InputError("--scheduler", "needs dask and distributed: install the 'cluster' extra "
                             "(uv run --extra cluster boomsim sweep ...)") from None
        try:
            client = Client(scheduler, timeout=10)
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError("--scheduler", f"cannot reach the Dask scheduler at {scheduler!r}: "
                             f"{first_line(exc) or type(exc).__name__}") from None
        try:
            n = len(client.scheduler_info().get("workers", {}))
            if n == 0:
                try:
                    client.wait_for_workers(1, timeout=30)
                except TimeoutError:
                    raise InputError("--scheduler", f"no worker joined the Dask scheduler at {scheduler!r} "
                                     "within 30 s; start one: dask worker ADDRESS --nthreads 1") from None
                n = len(client.scheduler_info().get("workers", {}))
            from boomsim.workers import DaskExecutor
            yield Backend(DaskExecutor(client), "dask", n, scheduler)
        finally:
            client.close()
        return
    if workers == 0:
        yield Backend(InlineExecutor(), "inline", 1)
        return
    from boomsim.workers import WorkerPool
    n = workers or os.cpu_count() or 1
    pool = WorkerPool(n, initializer=_ignore_sigint)
    try:
        yield Backend(pool, "process-pool", n)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


# ------------------------------------------------------------------------------------------------ the driver

def _run_dir(out: Path, run: RunSpec) -> Path:
    return out / "runs" / run.run_id


def _finished(out: Path, run: RunSpec, sweep: Sweep) -> dict | None:
    """The summary of an earlier finished run with this id, or None when it must run (again)."""
    path = _run_dir(out, run) / "summary.json"
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    meta = summary.get("sweep", {}) if isinstance(summary, dict) else {}
    status = summary.get("status") if isinstance(summary, dict) else None
    if meta.get("run_id") != run.run_id or status not in FINAL_STATUS:
        return None
    if status == "timeout" and not meta.get("time_limit_s", 0.0) >= sweep.time_limit:
        return None
    if sweep.signals and not (path.parent / "signals.parquet").is_file():
        return None
    if sweep.recording and not (path.parent / "recording.rrd").is_file():
        return None
    return summary


@dataclass
class SweepOutcome:
    runs: list[RunSpec]
    summaries: dict                # run_id -> summary (finished runs only)
    ran: int                       # runs executed by this invocation
    skipped: int                   # found finished
    interrupted: bool
    table_path: Path | None
    timing: dict


def run_sweep(sweep: Sweep, out: Path, workers: int | None = None, scheduler: str | None = None,
              limit: int | None = None, progress: bool = True, runs: list[RunSpec] | None = None,
              validated_in: float | None = None) -> SweepOutcome:
    """Run every run of the sweep not already finished in `out` (module doc); write the results table.
    `runs` (with the seconds `validated_in`) when the caller has expanded and validated them already."""
    out = Path(out)
    t_start = time.perf_counter()
    if runs is None:
        runs = expand(sweep)
        validated_in = time.perf_counter() - t_start
    validate_s = validated_in
    summaries: dict[str, dict] = {}
    pending: list[RunSpec] = []
    queued: set[str] = set()
    for r in runs:
        if r.run_id in summaries or r.run_id in queued:
            continue
        done = _finished(out, r, sweep)
        if done is not None:
            summaries[r.run_id] = done
        else:
            pending.append(r)
            queued.add(r.run_id)
    skipped = len(summaries)
    if limit is not None:
        pending = pending[:limit]
    workers_seen: dict[str, dict] = {}
    failures = sum(1 for s in summaries.values() if s.get("status") != "completed")
    interrupted = False
    wall0 = time.perf_counter()
    run_walls: list[float] = []
    ran = 0                                   # runs this invocation gave a row (a lost run's too)
    bar = None
    unique_total = len({r.run_id for r in runs})
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=unique_total, initial=skipped, unit="run", disable=None, mininterval=0.5,
                   bar_format="{l_bar}{bar}| {n}/{total} runs [{elapsed}<{remaining}]{postfix}")
        bar.set_postfix_str(f"failures {failures}")
    # both installed explicitly: a sweep started in the background inherits SIGINT ignored
    previous = {sig: signal.signal(sig, _raise_interrupt) for sig in (signal.SIGINT, signal.SIGTERM)} \
        if _main_thread() else {}
    backend_info: dict = {}
    folder = None
    try:
        with open_backend(workers, scheduler) as backend:
            backend_info = {"kind": backend.kind, "workers": backend.workers, "address": backend.address}
            if backend.kind == "inline":     # this process is the worker: each sweep records its start-up
                _WORKER["reported"] = False
            # only once there is somewhere to run; held for the sweep (two sweeps into one folder: the second
            # is refused, as a second run into a run's folder is)
            folder = OutputFolder(out).open()
            claim(out, ["results.parquet", "results.csv", "sweep.json"])     # before a run, not after them all
            window = max(2, 2 * backend.workers)
            todo = iter(pending)
            inflight: dict[cf.Future, RunSpec] = {}
            try:
                while True:
                    while len(inflight) < window:
                        r = next(todo, None)
                        if r is None:
                            break
                        inflight[backend.submit(_task(r, sweep, out))] = r
                    if not inflight:
                        break
                    poll = getattr(backend.executor, "POLL_S", None)
                    done, _ = cf.wait(list(inflight), timeout=poll, return_when=cf.FIRST_COMPLETED)
                    if poll is not None:
                        backend.executor.overdue()       # overrun runs fail their futures (seen next round)
                    for fut in done:
                        r = inflight.pop(fut)
                        try:
                            res = fut.result()               # execute() never raises for a run's own failure
                        except KeyboardInterrupt:
                            raise
                        except Exception as exc:             # ... but its worker can die under it
                            res = {"summary": lost_run(exc, sweep.time_limit), "worker": None}
                        summary = res["summary"]
                        if summary.get("status") == "interrupted":
                            raise KeyboardInterrupt
                        summary["sweep"] = _sweep_meta(r, sweep, res)
                        with _INTERRUPTS.held():       # the summary file and the table's row, or neither
                            write_json(_run_dir(out, r) / "summary.json", summary)
                            summaries[r.run_id] = summary
                        ran += 1
                        if res["worker"] is not None:
                            run_walls.append(res["run_wall_s"])
                            w = workers_seen.setdefault(res["worker"], {"worker": res["worker"], "runs": 0,
                                                                        "startup_s": None})
                            w["runs"] += 1
                            if res["startup_s"] is not None:
                                w["startup_s"] = res["startup_s"]
                        failures += summary.get("status") != "completed"
                        if bar is not None:
                            bar.update(1)
                            bar.set_postfix_str(f"failures {failures}")
            except KeyboardInterrupt:
                interrupted = True
                for fut in inflight:
                    fut.cancel()
                if backend.kind == "process-pool":
                    backend.executor.kill()
    except KeyboardInterrupt:
        interrupted = True
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - wall0
    timing = {"wall_s": wall, "validate_s": validate_s, "runs_executed": ran, "runs_skipped": skipped,
              "run_wall_sum_s": float(sum(run_walls)),
              "run_wall_median_s": float(np.median(run_walls)) if run_walls else None,
              "run_wall_max_s": float(max(run_walls)) if run_walls else None,
              "workers": sorted(workers_seen.values(), key=lambda w: w["worker"])}
    t_table = time.perf_counter()
    held = {}
    if _main_thread():                       # the table is written whole: further interrupts wait for it
        held = {sig: signal.signal(sig, signal.SIG_IGN) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        table_path = write_results(sweep, runs, summaries, out, backend_info, timing, interrupted)
    finally:
        for sig, old in held.items():
            signal.signal(sig, old)
        if folder is not None:
            folder.close()
    timing["results_s"] = time.perf_counter() - t_table     # (sweep.json has it from the next invocation on)
    return SweepOutcome(runs, summaries, ran, skipped, interrupted, table_path, timing)


def _main_thread() -> bool:
    import threading
    return threading.current_thread() is threading.main_thread()


class _DriverInterrupts:
    """The driver's Ctrl-C and SIGTERM: a KeyboardInterrupt, except inside `held()`, after which it comes."""

    def __init__(self):
        self.holding = False
        self.pending = False

    def handler(self, signum, frame):
        if self.holding:
            self.pending = True
            return
        raise KeyboardInterrupt

    @contextmanager
    def held(self):
        self.holding = True
        try:
            yield
        finally:
            self.holding = False
        if self.pending:
            self.pending = False
            raise KeyboardInterrupt


_INTERRUPTS = _DriverInterrupts()
_raise_interrupt = _INTERRUPTS.handler


def _task(r: RunSpec, sweep: Sweep, out: Path) -> dict:
    return {"run_id": r.run_id, "raw": r.raw, "source": str(sweep.scenario_path), "time_limit": sweep.time_limit,
            "signals": sweep.signals, "recording": sweep.recording, "out_dir": str(_run_dir(out, r))}


def _sweep_meta(r: RunSpec, sweep: Sweep, res: dict) -> dict:
    return {"name": sweep.name, "run_id": r.run_id, "sample": r.sample, "controller": r.controller,
            "values": r.values, "axes": r.axis_values, "time_limit_s": sweep.time_limit, "worker": res["worker"],
            "run_wall_s": res.get("run_wall_s")}


# ------------------------------------------------------------------------------------------------ the results

#: columns that differ between identical sweeps (wall times, which worker): left out of determinism checks
NONDETERMINISTIC_COLUMNS = ("wall_time_s", "run_wall_s", "worker")


def _flatten(obj, prefix: str, out: dict) -> None:
    for k, v in obj.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            _flatten(v, f"{name}.", out)
        elif isinstance(v, bool):
            out[name] = float(v)
        elif isinstance(v, (int, float)):
            out[name] = float(v)
        elif v is None:
            out[name] = math.nan


def baselines_of(sweep: Sweep, controllers) -> tuple[str, ...]:
    if sweep.baselines is not None:
        return tuple(sweep.baselines)
    return tuple(b for b in DEFAULT_BASELINES if b in controllers)


def results_rows(sweep: Sweep, runs: list[RunSpec], summaries: dict) -> list[dict]:
    """One flat row per run with a finished summary, in run order (module doc, and README 'Sweeps')."""
    controllers = sweep.controllers or tuple(dict.fromkeys(r.controller for r in runs))
    baselines = baselines_of(sweep, controllers)
    rows = []
    for r in runs:
        s = summaries.get(r.run_id)
        if s is None:
            continue
        meta = s.get("sweep", {})
        row = {"run_id": r.run_id, "index": r.index, "sample": r.sample, "controller": r.controller,
               "status": s.get("status", ""), "message": s.get("message", "")}
        for name, v in r.axis_values.items():
            row[f"axis.{name}"] = v
        for key, v in r.values.items():
            row[key] = v
        row["worker"] = meta.get("worker", "")
        row["run_wall_s"] = meta.get("run_wall_s", math.nan)
        numbers: dict = {}
        _flatten({k: v for k, v in s.items() if k != "sweep"}, "", numbers)
        for k, v in numbers.items():
            row.setdefault(k, v)
        rows.append(row)
    by_sample: dict[int, dict[str, dict]] = {}
    for row in rows:
        by_sample.setdefault(row["sample"], {})[row["controller"]] = row
    for row in rows:
        for b in baselines:
            ref = by_sample[row["sample"]].get(b)
            for kind, col in (("constant_pressure", "energy.supply_cp_J"), ("load_sensing", "energy.supply_ls_J")):
                value = math.nan
                if (ref is not None and ref["status"] == "completed" and row["status"] == "completed"
                        and ref.get("sim_time_s") == row.get("sim_time_s") and ref.get(col, 0.0) > 0.0):
                    value = 100.0 * (1.0 - row[col] / ref[col])
                row[f"saving_vs.{b}.{kind}_percent"] = value
    return rows


def write_results(sweep: Sweep, runs: list[RunSpec], summaries: dict, out: Path, backend: dict, timing: dict,
                  interrupted: bool) -> Path | None:
    """results.parquet, results.csv and sweep.json into `out`; figures when matplotlib is there."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    rows = results_rows(sweep, runs, summaries)
    meta = sweep_json(sweep, runs, summaries, backend, timing, interrupted)
    try:                                     # a resumed sweep keeps the timing of the invocations before it
        earlier = json.loads((out / "sweep.json").read_text())
        meta["earlier_invocations"] = earlier.get("earlier_invocations", []) + [
            {"executor": earlier.get("executor"), "timing": earlier.get("timing"),
             "interrupted": earlier.get("interrupted")}]
    except (OSError, ValueError, AttributeError):
        pass
    write_json(out / "sweep.json", meta)
    if not rows:
        return None
    columns: dict[str, None] = {}
    for row in rows:
        for k in row:
            columns.setdefault(k, None)
    arrays = {}
    for c in columns:
        vals = [row.get(c) for row in rows]
        if c in ("index", "sample"):
            arrays[c] = pa.array(vals, type=pa.int64())
        elif all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in vals):
            arrays[c] = pa.array([math.nan if v is None else float(v) for v in vals], type=pa.float64())
        else:
            arrays[c] = pa.array(["" if v is None else str(v) for v in vals], type=pa.string())
    table = pa.table(arrays)
    # an axis zipped with random draws varies with them: a distribution, not a line over the axis
    random_groups = {n for g in sweep.groups if any(a.random for a in sweep.axes if a.name in g) for n in g}
    info = {"axes": [{"name": a.name, "keys": list(a.keys), "kind": a.kind, "random": a.name in random_groups,
                      "numeric": a.numeric, "scale": a.scale} for a in sweep.axes],
            "controllers": list(sweep.controllers or dict.fromkeys(r.controller for r in runs)),
            "baselines": list(baselines_of(sweep, sweep.controllers or [r.controller for r in runs])),
            "metrics": list(sweep.metrics), "name": sweep.name}
    table = table.replace_schema_metadata({"boomsim.sweep": json.dumps(info)})
    path = out / "results.parquet"
    tmp_parquet, tmp_csv = temporary(path), temporary(out / "results.csv")
    try:                                     # both written, then both swapped in
        pq.write_table(table, tmp_parquet, use_dictionary=False)
        pacsv.write_csv(table, tmp_csv)
        swap_in(out, {"results.parquet": tmp_parquet, "results.csv": tmp_csv})
    finally:
        tmp_parquet.unlink(missing_ok=True)
        tmp_csv.unlink(missing_ok=True)
    try:
        from boomsim.report import sweep_figures
        sweep_figures(out)
    except InputError:                       # no matplotlib: the table is the result, figures are extra
        pass
    return path


@functools.cache
def _versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version
    out = {}
    for pkg in ("boomsim", "mujoco", "numpy", "numba", "rerun-sdk", "pyarrow", "dask", "distributed"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            pass
    import platform
    out["python"] = platform.python_version()
    return out


def sweep_json(sweep: Sweep, runs, summaries, backend: dict, timing: dict, interrupted: bool) -> dict:
    status: dict[str, int] = {}
    for s in summaries.values():
        status[s.get("status", "?")] = status.get(s.get("status", "?"), 0) + 1
    return {
        "name": sweep.name, "description": sweep.description, "file": str(sweep.source),
        "scenario": str(sweep.scenario_path),
        "controllers": list(sweep.controllers or dict.fromkeys(r.controller for r in runs)),
        "axes": [{"name": a.name, "keys": list(a.keys), "kind": a.kind, "scale": a.scale, "spec": a.spec,
                  "values": list(a.values)} for a in sweep.axes],
        "groups": [list(g) for g in sweep.groups], "set": sweep.fixed,
        "options": {"recording": sweep.recording, "signals": sweep.signals, "record_rate": sweep.record_rate,
                    "time_limit_s": sweep.time_limit},
        "runs_total": len(runs), "runs_unique": len({r.run_id for r in runs}),
        "runs_finished": len(summaries), "status_counts": status, "interrupted": interrupted,
        "executor": backend, "timing": timing, "versions": _versions(),
    }
