"""Scenario files: TOML parsed once into typed, validated records.

A scenario names the plant (the arm, or the one-cylinder bench), its run settings, its sensors and its
controller. Everything is checked here, at the edge: an unknown key, a missing required key, a wrong type or an
out-of-range value raises a one-line `InputError` naming the field and the allowed values. `--set a.b=value`
overrides are applied to the raw table before validation, so they are checked the same way.

The arm's hydraulic parameters come from the model's `hydraulics.toml`; a scenario's `[hydraulics]` table is
merged over it key by key (this is how a scenario makes the plant differ from the controllers' nominal values).
See README.md, "Scenario files", for every field.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from boomsim.errors import InputError, first_line
from boomsim.hydraulics.cylinder import Cylinder
from boomsim.hydraulics.fluid import Fluid
from boomsim.hydraulics.spool import VALVE_BLOCKS, FourWaySpool
from boomsim.hydraulics.supply import Supply
from boomsim.hydraulics.valve import CartridgeValve, Scatter
from boomsim.model import ARM_JOINTS, assets_dir
from boomsim.params import build, check_value, param

SCENARIO_KINDS = ("arm", "bench")
#: the arm's moving links a scenario may change (`[plant.links.<link>]`)
ARM_LINKS = ("turret", "boom", "stick", "payload_mount")


@dataclass(frozen=True, kw_only=True)
class HydraulicParams:
    """Everything hydraulic about a plant: fluid, supply, per-cylinder geometry and valves."""

    fluid: Fluid
    supply: Supply
    cylinders: dict[str, Cylinder]
    valves: dict[str, tuple[CartridgeValve, ...]]   # five cartridges per cylinder, valve 1..5
    scatter: Scatter = field(default_factory=lambda: Scatter())   # per-cartridge scatter drawn from run.seed
    spool: FourWaySpool | None = None           # the four-way spool a conventional valve block would have
    #: "auto": the block the controller drives (its `valve_blocks`, first choice; the cartridges if the model
    #: has no [spool]); or "programmable" / "four_way_spool", which the controller must be able to drive
    valve_block: str = "auto"


@dataclass(frozen=True, kw_only=True)
class Sensors:
    """Sensor imperfections (the controller sees only these readings)."""

    angle_noise: float = param("rad", 0.0, 1.0, doc="encoder noise standard deviation", default=0.0)
    angle_resolution: float = param("rad", 0.0, 1.0, doc="encoder quantisation step (0 = none)", default=0.0)
    pressure_noise: float = param("Pa", 0.0, 1e7, doc="pressure transducer noise standard deviation", default=0.0)
    pressure_resolution: float = param("Pa", 0.0, 1e7, doc="pressure quantisation step (0 = none)", default=0.0)
    pressure_bandwidth: float = param("Hz", 0.0, 1e5, doc="pressure transducers' first-order bandwidth, before "
                                      "noise and quantisation (0 = ideal)", default=0.0)


@dataclass(frozen=True, kw_only=True)
class RunSettings:
    duration: float = param("s", 0.0, 1e5, lo_open=True, doc="simulated time")
    seed: int = param("1", 0, 2**63 - 1, doc="seed of the run's one random generator", default=0)
    dt: float = param("s", 1e-6, 1e-2, doc="plant (MuJoCo and hydraulics) step; the plant may allow less "
                      "(hydraulic stiffness, friction): `boomsim check` names its bound", default=1e-3)
    control_rate: float = param("Hz", 1.0, 1e6, doc="controller sampling rate (commands held between samples)",
                                default=1000.0)
    record_rate: float = param("Hz", 0.0, 1e6, doc="rate of the rows in signals.parquet and the recording (0: the "
                               "control rate, reduced to keep at most 200000 rows)", default=0.0)
    visual_rate: float = param("Hz", 1.0, 1000.0, doc="rate of 3D poses in the recording", default=50.0)
    computation_delay: int = param("1", 0, 100, doc="control periods between a sample's sensor readings and its "
                                   "commands reaching the valves (the rig computer's compute and output time)",
                                   default=0)


@dataclass(frozen=True, kw_only=True)
class ArmSetup:
    payload: float = param("kg", 0.0, 200.0, doc="payload at the stick tip (the rig: 0-45 kg)", default=0.0)
    p_rod: float = param("Pa", 0.0, 1e8, lo_open=True, doc="initial rod-end pressure, absolute", default=1.0e6)


@dataclass(frozen=True, kw_only=True)
class LinkChange:
    """How a plant link differs from the nominal URDF (`[plant.links.<link>]`): what a drawing gets wrong."""

    mass_scale: float = param("1", 0.1, 10.0, doc="factor on the link's URDF mass", default=1.0)
    inertia_scale: float = param("1", 0.1, 10.0, doc="factor on its URDF inertia tensor (about its centre of "
                                 "mass)", default=1.0)
    com_offset_x: float = param("m", -1.0, 1.0, doc="shift of its centre of mass along the link's x axis", default=0.0)
    com_offset_y: float = param("m", -1.0, 1.0, doc="... along y", default=0.0)
    com_offset_z: float = param("m", -1.0, 1.0, doc="... along z", default=0.0)


@dataclass(frozen=True, kw_only=True)
class BenchSetup:
    """The cylinder test bench: one cylinder, a 1-D mass, an ideal pressure source, fixed orifices."""

    mass: float = param("kg", 0.0, 1e6, lo_open=True, doc="moving mass")
    viscous_friction: float = param("N s/m", 0.0, 1e8, doc="viscous friction on the mass")
    source_pressure: float = param("Pa", 0.0, 1e8, lo_open=True, doc="supply source pressure, absolute")
    x0: float = param("m", 0.0, 10.0, doc="initial stroke")
    v0: float = param("m/s", -100.0, 100.0, doc="initial velocity")
    p_head0: float = param("Pa", 0.0, 1e8, lo_open=True, doc="initial head pressure, absolute")
    p_rod0: float = param("Pa", 0.0, 1e8, lo_open=True, doc="initial rod pressure, absolute")


@dataclass(frozen=True, kw_only=True)
class Scenario:
    name: str
    description: str
    kind: str
    source: Path
    run: RunSettings
    sensors: Sensors
    hydraulics: HydraulicParams
    controller: str
    controller_params: dict[str, Any]
    urdf: Path | None = None
    arm: ArmSetup | None = None
    initial_q: dict[str, float] = field(default_factory=dict)
    initial_p_head: dict[str, float | None] = field(default_factory=dict)   # None: solve for static hold
    bench: BenchSetup | None = None
    bench_open: tuple[bool, ...] = ()          # which of the bench's five orifices are open
    task: dict[str, Any] = field(default_factory=dict)   # [task]: trajectory and held joints, for feedback controllers
    hydraulics_file: Path | None = None        # the arm's nominal hydraulic parameters
    tip_force: tuple = ()                      # (t, fx, fy, fz) points of a scripted force at the tip [s, N]
    links: dict[str, LinkChange] = field(default_factory=dict)   # the plant's links against the nominal URDF
    faults: tuple = ()                         # `boomsim.faults.Fault`s: what fails in the plant, and when

    @property
    def cylinder_names(self) -> tuple[str, ...]:
        return ARM_JOINTS if self.kind == "arm" else ("bench",)


def read_toml(path: Path, where: str, copy_: bool = True) -> dict:
    """A TOML file's table (parsed once per file version); copy_=False: the cached table itself, which the
    caller must not change."""
    path = Path(path)
    if path.is_dir():
        raise InputError(where, f"{path} is a folder; expected a .toml file, e.g. {path / 'paper_boom_50lb.toml'}")
    if not path.is_file():
        raise InputError(where, f"file not found: {path}")
    try:
        stat = path.stat()
        table = _parsed(str(path), stat.st_mtime_ns, stat.st_size)
        return copy.deepcopy(table) if copy_ else table
    except tomllib.TOMLDecodeError as exc:
        raise InputError(str(path), f"not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise InputError(str(path), "not a text file (TOML is UTF-8)") from None
    except (RecursionError, ValueError) as exc:
        raise InputError(str(path), f"cannot be read as a scenario: {_too_much(exc)}") from None
    except OSError as exc:
        raise InputError(str(path), f"cannot read the file: {exc.strerror or exc}") from None


def _too_much(exc: BaseException) -> str:
    """What tomllib's RecursionError or ValueError (an integer of more than 4300 digits) means to a user."""
    if isinstance(exc, RecursionError):
        return "tables or arrays nested too deeply"
    return "a number with more digits than any field takes" if "digits" in str(exc) else first_line(exc)


@functools.lru_cache(maxsize=64)
def _parsed(path: str, mtime_ns: int, size: int) -> dict:
    # keyed by the file's stamp: a sweep reads the model's hydraulics file once per run (400 parses, 4 s);
    # utf-8-sig: a byte-order mark some editors write is not part of the TOML
    return tomllib.loads(Path(path).read_text(encoding="utf-8-sig"))


def apply_override(raw: dict, assignment: str) -> None:
    """Apply one `--set dotted.key=value` (value in TOML syntax; a bare word is taken as a string)."""
    if "=" not in assignment:
        raise InputError("--set", f"got {assignment!r}; expected key=value, e.g. plant.payload=22.7")
    key, text = assignment.split("=", 1)
    try:
        value = tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = text.strip()
    except (RecursionError, ValueError) as exc:
        raise InputError(f"--set {key.strip()[:60]}", f"cannot be read: {_too_much(exc)}") from None
    set_value(raw, key.strip(), value, "--set")


#: the deepest dotted key of any scenario field is 5 parts (`control.<controller>.<table>.<field>...`)
MAX_KEY_PARTS = 12


def set_value(raw: dict, key: str, value: Any, where: str) -> None:
    """Set the field at a dotted key (`hydraulics.valves.v3.rated_flow`) of a raw scenario table, creating
    the tables on the way (the value is validated later with the rest of the scenario). A table set onto a
    table is merged into it field by field (`--set 'run={duration=0.5}'` keeps the run's other fields)."""
    parts = [p for p in key.split(".") if p]
    if not parts:
        raise InputError(where, f"got {key!r}; the key is empty")
    if len(parts) > MAX_KEY_PARTS:
        raise InputError(f"{where} {key[:60]}...", f"a key of {len(parts)} parts; allowed: at most "
                         f"{MAX_KEY_PARTS} (no scenario field is deeper)")
    node = raw
    for p in parts[:-1]:
        node = _child(node, p, where, key)
        if not isinstance(node, (dict, list)):
            raise InputError(f"{where} {key}", f"{p!r} is not a table")
    if isinstance(node, list):
        raise InputError(f"{where} {key}", "a key ends in a field of an entry, e.g. faults.0.start")
    old = node.get(parts[-1])
    node[parts[-1]] = merge(old, value) if isinstance(old, dict) and isinstance(value, dict) else value


def _child(node, part: str, where: str, key: str):
    """The table under `part`: a key of a table (made if missing), or the index of a list of tables
    (`faults.0.start`: the first [[faults]] entry's start)."""
    if isinstance(node, list):
        if not part.isdigit() or int(part) >= len(node):
            raise InputError(f"{where} {key}", f"{part!r}: allowed: an entry's index, 0 to {len(node) - 1}"
                             if node else f"{part!r}: the list is empty")
        return node[int(part)]
    return node.setdefault(part, {})


def merge(base: dict, over: dict) -> dict:
    """Deep merge of TOML tables: `over` wins key by key (a new table; neither argument is changed)."""
    out = copy.deepcopy(base)
    _merge_into(out, over)
    return out


def _merge_into(out: dict, over: dict) -> None:
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            _merge_into(out[k], v)
        else:
            out[k] = copy.deepcopy(v)


def _table(raw: dict, key: str, where: str) -> dict:
    value = raw.get(key, {})
    if not isinstance(value, dict):
        raise InputError(f"{where}{key}", f"expected a table, got {value!r}")
    return value


def _reject_unknown(raw: dict, allowed: set[str], where: str) -> None:
    for k in raw:
        if k not in allowed:
            raise InputError(f"{where}{k}", f"unknown field; allowed fields: {', '.join(sorted(allowed))}")


def hydraulics_from_table(table: dict, names: tuple[str, ...], where: str,
                          require_all: bool = False, with_valves: bool = True) -> HydraulicParams:
    """Validate a hydraulics table: [fluid], [supply], [valves] (+ [valves.v1]..[valves.v5]), [cylinders.<name>],
    [scatter], [spool] and valve_block."""
    _reject_unknown(table, {"fluid", "supply", "valves", "cylinders", "scatter", "spool", "valve_block"}, f"{where}.")
    fluid_t = _table(table, "fluid", f"{where}.")
    if require_all:
        _require_all(Fluid, fluid_t, f"{where}.fluid", optional=("air_fraction", "air_polytropic_index"))
    fluid = build(Fluid, fluid_t, f"{where}.fluid")
    supply = build(Supply, _table(table, "supply", f"{where}."), f"{where}.supply")
    valves = ()
    if with_valves:
        valves_t = dict(_table(table, "valves", f"{where}."))
        per_valve = {k: valves_t.pop(k) for k in [k for k in valves_t if k in ("v1", "v2", "v3", "v4", "v5")]}
        # each table is checked under its own name first: a bad v3 entry is reported as valves.v3.<field>
        build(CartridgeValve, merge(valves_t, {"rated_flow": 1.0, "rated_pressure_drop": 1.0}), f"{where}.valves")
        valves = []
        for i in range(5):
            own = _table(per_valve, f"v{i + 1}", f"{where}.valves.")
            fields = {f.name for f in dataclasses.fields(CartridgeValve)}
            _reject_unknown(own, fields, f"{where}.valves.v{i + 1}.")
            valves.append(build(CartridgeValve, merge(valves_t, own), f"{where}.valves.v{i + 1}" if own else
                                f"{where}.valves"))
        valves = tuple(valves)
    cyl_t = _table(table, "cylinders", f"{where}.")
    _reject_unknown(cyl_t, set(names), f"{where}.cylinders.")
    cylinders = {}
    for n in names:
        if n not in cyl_t:
            raise InputError(f"{where}.cylinders.{n}", "missing; every cylinder needs its table")
        if require_all:        # the bench's moving mass is bench.mass: its cylinder has none of its own
            _require_all(Cylinder, cyl_t[n], f"{where}.cylinders.{n}", optional=(
                "moving_mass", "port_relief_pressure", "port_relief_gain", "anticavitation_pressure",
                "anticavitation_gain", "hose_bulk_modulus"))         # port valves: off unless the bench sets them
            if "moving_mass" in cyl_t[n]:
                raise InputError(f"{where}.cylinders.{n}.moving_mass", "not on the bench: set bench.mass")
        cylinders[n] = build(Cylinder, cyl_t[n], f"{where}.cylinders.{n}")
    scatter = build(Scatter, _table(table, "scatter", f"{where}."), f"{where}.scatter")
    spool = build(FourWaySpool, _table(table, "spool", f"{where}."), f"{where}.spool") if "spool" in table else None
    block = check_value(table.get("valve_block", "auto"), {"choices": ("auto", *VALVE_BLOCKS)},
                        f"{where}.valve_block", str)
    if block == "four_way_spool" and spool is None:
        raise InputError(f"{where}.valve_block", "'four_way_spool' needs the spool's [hydraulics.spool] table; "
                         "this model's hydraulics file has none")
    return HydraulicParams(fluid=fluid, supply=supply, cylinders=cylinders, valves={n: valves for n in names},
                           scatter=scatter, spool=spool, valve_block=block)


def _check_limits(hyd: HydraulicParams, where: str) -> None:
    if hyd.fluid.tank_pressure >= hyd.supply.pressure:
        raise InputError(f"{where}.fluid.tank_pressure",
                         f"got {hyd.fluid.tank_pressure:g} Pa; allowed: below {where}.supply.pressure = "
                         f"{hyd.supply.pressure:g} Pa (the supply must lie above tank)")
    top = hyd.supply.pressure if hyd.supply.kind == "ideal" else max(hyd.supply.pressure, hyd.supply.relief_pressure)
    if hyd.fluid.divergence_pressure <= top:
        raise InputError(f"{where}.fluid.divergence_pressure",
                         f"got {hyd.fluid.divergence_pressure:g}; allowed: above the supply's highest setting "
                         f"{top:g} Pa (it marks pressures far past relief)")


def _require_all(cls, table: dict, where: str, optional: tuple[str, ...] = ()) -> None:
    if not isinstance(table, dict):
        raise InputError(where, f"expected a table, got {table!r}")
    for f in dataclasses.fields(cls):
        if f.name not in table and f.name not in optional:
            raise InputError(f"{where}.{f.name}", "missing; the bench sets every parameter explicitly")


def load_scenario(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """Read, override and validate a scenario file (module doc)."""
    path = Path(path)
    raw = read_toml(path, "scenario")
    for assignment in overrides:
        apply_override(raw, assignment)
    return scenario_from_table(raw, path)


#: characters in a scenario's or a sweep's name: it names folders (runs/<name>/compare/<controller>/...)
MAX_NAME = 100


def scenario_from_table(raw: dict, source: Path) -> Scenario:
    from controllers import REGISTRY
    top = {"name", "description", "kind", "run", "plant", "hydraulics", "sensors", "control", "task", "bench",
           "faults"}
    _reject_unknown(raw, top, "")
    if "name" not in raw:
        raise InputError("name", "missing; required: a string")
    name = check_value(raw["name"], {}, "name", str)
    if not name.strip() or name in (".", "..") or any(c in name for c in "/\\\0") or len(name) > MAX_NAME:
        raise InputError("name", f"got {name[:60]!r}{'...' if len(name) > 60 else ''} ({len(name)} characters); "
                         f"allowed: a folder name (it names runs/<name>) of 1 to {MAX_NAME} characters, without "
                         "separators")
    description = check_value(raw.get("description", ""), {}, "description", str)
    kind = check_value(raw.get("kind", "arm"), {"choices": SCENARIO_KINDS}, "kind")
    if "run" not in raw:
        raise InputError("run", "missing; required: a table with at least duration (s)")
    run = build(RunSettings, _table(raw, "run", ""), "run")
    sensors = build(Sensors, _table(raw, "sensors", ""), "sensors")
    control = dict(_table(raw, "control", ""))
    controller = check_value(control.pop("controller", "scripted"), {}, "control.controller", str)
    if controller not in REGISTRY and ":" not in controller:
        raise InputError("control.controller",
                         f"got {controller!r}; allowed: one of {', '.join(sorted(REGISTRY))} or 'module:Class'")
    table = "fmu" if controller.startswith("fmu:") else controller     # an FMU's settings: [control.fmu]
    ctrl_params = control.pop(table, {}) if isinstance(control.get(table, {}), dict) else None
    if ctrl_params is None:
        raise InputError(f"control.{table}", "expected a table of the controller's parameters")
    for key in control:      # tables of the other registered controllers may stay in the file, unused
        if key not in REGISTRY and key != "fmu":
            raise InputError(f"control.{key}", f"unknown field; allowed: controller, and [control.<name>] tables "
                             f"of {', '.join(sorted(REGISTRY))} or fmu")
    task = _table(raw, "task", "")
    common = dict(name=name, description=description, kind=kind, source=source, run=run, sensors=sensors,
                  controller=controller, controller_params=ctrl_params, task=dict(task))
    if kind == "bench":
        if "plant" in raw or "hydraulics" in raw:
            raise InputError("plant" if "plant" in raw else "hydraulics",
                             "a bench scenario sets everything in its [bench] table")
        scenario = _bench_scenario(raw, common)
    else:
        if "bench" in raw:
            raise InputError("bench", "only for kind = \"bench\"")
        scenario = _arm_scenario(raw, common)
    if "faults" not in raw:
        return scenario
    from boomsim.faults import faults_from_list
    return dataclasses.replace(scenario, faults=faults_from_list(
        raw["faults"], scenario.cylinder_names, run.duration, scenario.hydraulics.supply.kind))


#: the validated [plant] and [hydraulics] of arm scenarios, by their text and the files they read: a sweep's
#: runs of one plant sample differ only in [control] (the Scenario's fields are frozen or never changed)
_ARM: dict[tuple, tuple[dict, tuple]] = {}


def _arm_scenario(raw: dict, common: dict) -> Scenario:
    key = (str(common["source"]), json.dumps([raw.get("plant"), raw.get("hydraulics")], sort_keys=True, default=repr))
    fields, stamps = _ARM.get(key, (None, None))
    if fields is None or stamps is None or stamps != _stamps(fields):
        fields = _arm_fields(raw, common["source"])
        if len(_ARM) >= 64:
            _ARM.clear()
        _ARM[key] = fields, _stamps(fields)
    return Scenario(**common, **fields)


def _stamps(fields: dict) -> tuple | None:
    """The URDF's and the hydraulics file's modification times and sizes (None: one is gone)."""
    try:
        return tuple((st.st_mtime_ns, st.st_size) for st in (fields["urdf"].stat(), fields["hydraulics_file"].stat()))
    except OSError:
        return None


def _arm_fields(raw: dict, source: Path) -> dict:
    """The arm scenario's own fields from its [plant] and [hydraulics] tables, validated."""
    plant = dict(_table(raw, "plant", ""))
    disturbance = _disturbance(plant.pop("tip_force", None))
    model = plant.pop("model", "purdue_arm")
    urdf_text = plant.pop("urdf", None)
    hyd_text = plant.pop("hydraulics", None)
    initial = dict(_table(plant, "initial", "plant."))
    plant.pop("initial", None)
    links_t = dict(_table(plant, "links", "plant."))
    plant.pop("links", None)
    links = {}
    for link, t in links_t.items():
        if link not in ARM_LINKS:
            raise InputError(f"plant.links.{link}", f"unknown link; allowed: {', '.join(ARM_LINKS)}")
        if not isinstance(t, dict):
            raise InputError(f"plant.links.{link}", f"expected a table, e.g. mass_scale = 1.1; got {t!r}")
        links[link] = build(LinkChange, t, f"plant.links.{link}")
    if urdf_text is not None:
        urdf = (source.parent / check_value(urdf_text, {}, "plant.urdf", str)).resolve()
        hyd_base_path = urdf.with_name("hydraulics.toml")
    else:
        folder = assets_dir() / check_value(model, {}, "plant.model", str)
        if not folder.is_dir():
            models = sorted(p.name for p in assets_dir().iterdir() if p.is_dir())
            raise InputError("plant.model", f"got {model!r}; allowed: one of {', '.join(models)}")
        urdf = folder / f"{folder.name}.urdf"
        hyd_base_path = folder / "hydraulics.toml"
    if not urdf.is_file():
        raise InputError("plant.urdf" if urdf_text is not None else "plant.model", f"file not found: {urdf}")
    if hyd_text is not None:
        hyd_base_path = (source.parent / check_value(hyd_text, {}, "plant.hydraulics", str)).resolve()
    arm = build(ArmSetup, plant, "plant")
    if not hyd_base_path.is_file():
        raise InputError("plant.hydraulics", f"file not found: {hyd_base_path} (the arm's hydraulic parameters; "
                         "default: hydraulics.toml beside the URDF)")
    hydraulics = _arm_hydraulics(hyd_base_path, _table(raw, "hydraulics", ""))
    _reject_unknown(initial, {"q", "p_head"}, "plant.initial.")
    q_t = _table(initial, "q", "plant.initial.")
    _reject_unknown(q_t, set(ARM_JOINTS), "plant.initial.q.")
    initial_q = {j: check_value(q_t.get(j, 0.0), {"lo": -6.3, "hi": 6.3, "unit": "rad"}, f"plant.initial.q.{j}")
                 for j in ARM_JOINTS}
    ph = initial.get("p_head", "hold")
    if ph == "hold":
        initial_p_head = {j: None for j in ARM_JOINTS}
    else:
        ph_t = ph if isinstance(ph, dict) else {j: ph for j in ARM_JOINTS}
        _reject_unknown(ph_t, set(ARM_JOINTS), "plant.initial.p_head.")
        meta = {"lo": 0.0, "hi": 1e8, "lo_open": True, "unit": "Pa"}
        initial_p_head = {j: (None if ph_t.get(j, "hold") == "hold"
                              else check_value(ph_t[j], meta, f"plant.initial.p_head.{j}")) for j in ARM_JOINTS}
    return dict(urdf=urdf, arm=arm, hydraulics=hydraulics, initial_q=initial_q, initial_p_head=initial_p_head,
                hydraulics_file=hyd_base_path, tip_force=disturbance, links=links)


def _arm_hydraulics(path: Path, changes: dict) -> HydraulicParams:
    """The model's hydraulics file with a scenario's [hydraulics] changes, validated."""
    hyd = hydraulics_from_table(merge(read_toml(path, "plant.hydraulics", copy_=False), changes), ARM_JOINTS,
                                "hydraulics")
    _check_limits(hyd, "hydraulics")
    return hyd


def _disturbance(points) -> tuple[tuple[float, float, float, float], ...]:
    """plant.tip_force = [ { t = s, force = [fx, fy, fz] N }, ... ]: a world-frame force on the payload mount,
    linear between points, held after the last (none: no force)."""
    if points is None:
        return ()
    where = "plant.tip_force"
    if not isinstance(points, list) or not points:
        raise InputError(where, "expected a list of { t = s, force = [fx, fy, fz] }")
    out, t_last = [], -1.0
    for k, pt in enumerate(points):
        w = f"{where}[{k}]"
        if not isinstance(pt, dict) or set(pt) != {"t", "force"}:
            raise InputError(w, "expected { t = s, force = [fx, fy, fz] }")
        t = check_value(pt["t"], {"lo": 0.0, "hi": 1e5, "unit": "s"}, f"{w}.t")
        if t <= t_last:
            raise InputError(f"{w}.t", f"got {t:g}; allowed: increasing times")
        f = pt["force"]
        if not isinstance(f, list) or len(f) != 3:
            raise InputError(f"{w}.force", f"got {f!r}; allowed: a list of 3 numbers (N)")
        fv = [check_value(x, {"lo": -1e6, "hi": 1e6, "unit": "N"}, f"{w}.force[{i}]") for i, x in enumerate(f)]
        out.append((t, *fv))
        t_last = t
    return tuple(out)


def _bench_scenario(raw: dict, common: dict) -> Scenario:
    bench_t = dict(_table(raw, "bench", ""))
    if not bench_t:
        raise InputError("bench", "missing; a bench scenario needs a [bench] table")
    sub = {k: bench_t.pop(k) for k in ("cylinder", "fluid", "orifices") if k in bench_t}
    for k in ("cylinder", "fluid", "orifices"):
        if k not in sub:
            raise InputError(f"bench.{k}", "missing; the bench sets every parameter explicitly")
    _require_all(BenchSetup, bench_t, "bench")
    bench = build(BenchSetup, bench_t, "bench")
    orifices = sub["orifices"]
    if not isinstance(orifices, dict):
        raise InputError("bench.orifices", "expected a table v1..v5")
    _reject_unknown(orifices, {"v1", "v2", "v3", "v4", "v5"}, "bench.orifices.")
    from boomsim.hydraulics.orifice import Orifice
    fluid_t = sub["fluid"]
    valves = []
    for i in range(5):
        o_t = orifices.get(f"v{i + 1}")            # an orifice not listed is closed
        if o_t is None:
            o_t = {"area": 0.0}
        else:
            _require_all(Orifice, o_t, f"bench.orifices.v{i + 1}")
        valves.append(o_t)
    table = {"fluid": fluid_t,
             "supply": {"kind": "ideal", "pressure": bench.source_pressure},
             "cylinders": {"bench": sub["cylinder"]}}
    hyd = hydraulics_from_table(table, ("bench",), "bench", require_all=True, with_valves=False)
    cartridges, open_mask = [], []
    for i, o_t in enumerate(valves):
        orifice = build(Orifice, o_t, f"bench.orifices.v{i + 1}")
        k = orifice.coefficient(hyd.fluid.density)
        # A fixed orifice is an always-open ideal cartridge of the same flow coefficient (K sqrt(1 Pa) at 1 Pa).
        # (a closed orifice keeps a nominal size and is never commanded open)
        cartridges.append(CartridgeValve(rated_flow=k if k > 0.0 else 1e-9, rated_pressure_drop=1.0, order=0,
                                         deadband=0.0, command_max=1.0,
                                         discharge_coefficient=orifice.discharge_coefficient))
        open_mask.append(orifice.area > 0.0)
    hyd = dataclasses.replace(hyd, valves={"bench": tuple(cartridges)})
    _check_limits(hyd, "bench")
    ctrl = common["controller_params"]
    if common["controller"] != "scripted" or ctrl:
        raise InputError("control", "the bench's orifices are fixed: it takes no controller settings")
    return Scenario(**common, hydraulics=hyd, bench=bench, bench_open=tuple(open_mask))
