"""Faults injected into the plant and its sensors: a scenario's `[[faults]]` list.

A real rig fails: a cartridge sticks, a seal wears, a transducer drops out, a pump loses pressure. Each entry
names a `kind`, a `target`, a `start` [s], an optional `end` [s] (none: to the end of the run) and the kind's
parameters. Faults act in the compiled loop: `apply_events` changes the plant's kernel rows and states at the
first plant step at or after a fault's start (and puts them back at its end), `sensor_faults` changes each
sample's readings. The controllers never see the list, only what their sensors read.

Targets and kinds (the paper's valve numbers, Fig. 1: v1 head->tank, v2 supply->head, v3 head<->rod,
v4 supply->rod, v5 rod->tank):

    <cylinder>.v1 .. .v5   a cartridge; behind a four-way spool, the metering edge in that cartridge's place
        stuck_closed                 shut whatever its command
        stuck                        held at the opening it has when the fault starts
        stuck_open       opening     held at `opening` (fraction of full)
        leaking          fraction    the seat no longer seals: a bypass passing `fraction` of the rated flow
                                     at the rated drop (an opening below which the cartridge never closes)
        slow             factor      the poppet's bandwidth divided by `factor`
        deadband_shift   shift       the command deadband moved by `shift` [V] (kept in [0, command_max))
      On a four-way spool the edges move together: slow and deadband_shift of any edge are the spool's; v3,
      the cross port, has no edge there (the run says the fault was not applied).
    <cylinder>.spool       the four-way spool itself: stuck, stuck_closed (centred), slow, deadband_shift
    <cylinder>.cylinder
        internal_leak    flow, pressure           a worn piston seal: `flow` [m^3/s] across the piston at a
                                                  `pressure` [Pa] difference, laminar (adds to the seal's own)
        external_leak    chamber, flow, pressure  a leak from the head or rod chamber to tank (a burst hose,
                                                  bounded: laminar, `flow` at `pressure` above tank)
    <cylinder>.q, <cylinder>.p_head, <cylinder>.p_rod, supply.p   an encoder or a pressure transducer
        dropout          reading     no reading: "nan" (a transducer's broken loop; its default) or "hold"
                                     (an encoder's last count; its default)
        stuck                        the reading frozen at its value when the fault starts
        bias             offset      the reading shifted by `offset` [rad or Pa]
        drift            rate        the reading shifted by rate (t - start) [rad/s or Pa/s]
        noise_burst      std         noise of standard deviation `std` [rad or Pa] added (the sensor's own
                                     noise draws, scaled: the burst raises its noise level)
    supply
        pressure_drop    pressure    a pressure-compensated pump's setting falls to `pressure` [Pa, absolute]
        flow_loss        max_flow    the pump's flow limit falls to `max_flow` [m^3/s]
        relief_stuck_open            the relief valve cracks at tank pressure

One fault per target at a time: two on one target must not overlap. A fault's start and end fall on plant
steps (the first step at or after each; `fault.<n>.active` in the signals is 1 from the one to the other).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from boomsim.errors import InputError
from boomsim.hydraulics.cylinder import CP_CEXT1, CP_CEXT2, CP_CINT
from boomsim.hydraulics.spool import SS_X, SS_XDOT, SV_G1, SV_PHI00, SV_VDB
from boomsim.hydraulics.supply import SP_PCRACK, SP_PSET, SP_QMAX
from boomsim.hydraulics.valve import VP_XLEAK
from boomsim.params import build, check_value, param

# ------------------------------------------------------------------------------------- the kinds' parameters


@dataclass(frozen=True, kw_only=True)
class NoParameters:
    """A kind that takes no parameters."""


@dataclass(frozen=True, kw_only=True)
class StuckOpen:
    opening: float = param("1", 0.0, 1.0, lo_open=True, doc="the opening it is held at, fraction of full",
                           default=1.0)


@dataclass(frozen=True, kw_only=True)
class Leaking:
    fraction: float = param("1", 0.0, 1.0, lo_open=True, doc="bypass flow at the rated drop, fraction of the "
                            "rated flow")


@dataclass(frozen=True, kw_only=True)
class Slow:
    factor: float = param("1", 1.0, 1000.0, lo_open=True, doc="the bandwidth is divided by this")


@dataclass(frozen=True, kw_only=True)
class DeadbandShift:
    shift: float = param("V", -100.0, 100.0, doc="added to the command deadband (kept in [0, command_max))")


@dataclass(frozen=True, kw_only=True)
class InternalLeak:
    flow: float = param("m^3/s", 0.0, 1e-2, lo_open=True, doc="flow across the piston at `pressure`")
    pressure: float = param("Pa", 0.0, 1e8, lo_open=True, doc="the pressure difference of `flow`",
                            default=1.0e7)


@dataclass(frozen=True, kw_only=True)
class ExternalLeak:
    chamber: str = param("", doc="the chamber that leaks", choices=("head", "rod"))
    flow: float = param("m^3/s", 0.0, 1e-2, lo_open=True, doc="flow to tank at `pressure` above tank")
    pressure: float = param("Pa", 0.0, 1e8, lo_open=True, doc="the pressure of `flow`, above tank", default=1.0e7)


@dataclass(frozen=True, kw_only=True)
class Dropout:
    reading: str = param("", doc="what the dead sensor reads (default: nan for a pressure transducer, hold for "
                         "an encoder)", choices=("default", "nan", "hold"), default="default")


@dataclass(frozen=True, kw_only=True)
class Bias:
    offset: float = param("rad or Pa", -1e8, 1e8, doc="added to the reading")


@dataclass(frozen=True, kw_only=True)
class Drift:
    rate: float = param("rad/s or Pa/s", -1e8, 1e8, doc="the reading's offset grows at this rate from the start")


@dataclass(frozen=True, kw_only=True)
class NoiseBurst:
    std: float = param("rad or Pa", 0.0, 1e8, lo_open=True, doc="standard deviation of the added noise")


@dataclass(frozen=True, kw_only=True)
class PressureDrop:
    pressure: float = param("Pa", 0.0, 1e8, lo_open=True, doc="the pump's new set pressure, absolute")


@dataclass(frozen=True, kw_only=True)
class FlowLoss:
    max_flow: float = param("m^3/s", 0.0, 1.0, lo_open=True, doc="the pump's new flow limit")


VALVE, SPOOL, CYLINDER, SENSOR, SUPPLY = "valve", "spool", "cylinder", "sensor", "supply"
#: kind -> (the targets it applies to, its parameters)
KINDS: dict[str, tuple[tuple[str, ...], type]] = {
    "stuck_closed": ((VALVE, SPOOL), NoParameters),
    "stuck": ((VALVE, SPOOL, SENSOR), NoParameters),
    "stuck_open": ((VALVE,), StuckOpen),
    "leaking": ((VALVE,), Leaking),
    "slow": ((VALVE, SPOOL), Slow),
    "deadband_shift": ((VALVE, SPOOL), DeadbandShift),
    "internal_leak": ((CYLINDER,), InternalLeak),
    "external_leak": ((CYLINDER,), ExternalLeak),
    "dropout": ((SENSOR,), Dropout),
    "bias": ((SENSOR,), Bias),
    "drift": ((SENSOR,), Drift),
    "noise_burst": ((SENSOR,), NoiseBurst),
    "pressure_drop": ((SUPPLY,), PressureDrop),
    "flow_loss": ((SUPPLY,), FlowLoss),
    "relief_stuck_open": ((SUPPLY,), NoParameters),
}
SENSORS = ("q", "p_head", "p_rod")


@dataclass(frozen=True)
class Fault:
    """One validated `[[faults]]` entry; `end` None: to the end of the run."""

    kind: str
    target: str
    start: float
    end: float | None
    params: Any

    @property
    def target_class(self) -> str:
        return target_class(self.target)

    def describe(self) -> dict:
        """The fault as the summary lists it."""
        return {"kind": self.kind, "target": self.target, "start_s": self.start, "end_s": self.end,
                **dataclasses.asdict(self.params)}


def target_class(target: str) -> str:
    if target == "supply":
        return SUPPLY
    part = target.split(".", 1)[1]
    if part in ("v1", "v2", "v3", "v4", "v5"):
        return VALVE
    return {"spool": SPOOL, "cylinder": CYLINDER}.get(part, SENSOR)


def targets(cylinders: tuple[str, ...]) -> list[str]:
    """Every target a fault may name on a plant of these cylinders."""
    out = [f"{c}.{part}" for c in cylinders for part in ("v1", "v2", "v3", "v4", "v5", "spool", "cylinder",
                                                         *SENSORS)]
    return out + ["supply.p", "supply"]


def faults_from_list(entries: Any, cylinders: tuple[str, ...], duration: float, supply_kind: str
                     ) -> tuple[Fault, ...]:
    """Validate a scenario's `[[faults]]` (module doc): exit-2 errors name `faults[<i>].<field>`."""
    if entries is None:
        return ()
    if not isinstance(entries, list):
        raise InputError("faults", "expected a list of tables: [[faults]] kind = ..., target = ..., start = ...")
    allowed = targets(cylinders)
    out: list[Fault] = []
    for n, entry in enumerate(entries):
        where = f"faults[{n}]"
        if not isinstance(entry, dict):
            raise InputError(where, f"expected a table, got {entry!r}")
        entry = dict(entry)
        for key in ("kind", "target", "start"):
            if key not in entry:
                raise InputError(f"{where}.{key}", "missing; every fault names its kind, target and start (s)")
        kind = check_value(entry.pop("kind"), {"choices": tuple(KINDS)}, f"{where}.kind")
        target = check_value(entry.pop("target"), {"choices": tuple(allowed)}, f"{where}.target")
        classes, params_cls = KINDS[kind]
        if target_class(target) not in classes:
            fits = [t for t in allowed if target_class(t) in classes]
            raise InputError(f"{where}.target", f"got {target!r}; a {kind} fault applies to: "
                             f"{', '.join(fits[:8])}{', ...' if len(fits) > 8 else ''}")
        start = check_value(entry.pop("start"), {"lo": 0.0, "hi": duration, "hi_open": True, "unit": "s"},
                            f"{where}.start")
        end = entry.pop("end", None)
        if end is not None:
            end = check_value(end, {"lo": start, "hi": duration, "lo_open": True, "unit": "s"}, f"{where}.end")
        params = build(params_cls, entry, where)
        if target == "supply" and supply_kind == "ideal":
            raise InputError(f"{where}.target", "the supply is ideal (hydraulics.supply.kind): it has no pump or "
                             "relief to fail; allowed: a pump of another kind")
        if kind == "pressure_drop" and supply_kind != "pressure_compensated":
            raise InputError(f"{where}.kind", f"a pressure_drop needs a pressure-compensated pump; "
                             f"hydraulics.supply.kind is {supply_kind!r}")
        fault = Fault(kind, target, start, end, params)
        for m, other in enumerate(out):
            if other.target == target and start < (other.end if other.end is not None else math.inf) \
                    and other.start < (end if end is not None else math.inf):
                raise InputError(f"{where}.start", f"overlaps faults[{m}] on {target}; allowed: one fault per "
                                 "target at a time")
        out.append(fault)
    return tuple(out)


# ------------------------------------------------------------------------------------- the compiled schedule

#: an event's columns: the plant step it acts at, what it does, cylinder (or sensor), cartridge, value, row
EV_K, EV_ACT, EV_I, EV_C, EV_VALUE, EV_ROW = range(6)
ACT_VALVE_ROW, ACT_BLOCK_ROW, ACT_CYLINDER_ROW, ACT_SUPPLY_ROW, ACT_FORCE, ACT_SPOOL_AT, ACT_SENSOR_ROW = range(7)
#: ACT_FORCE's value that holds a cartridge where it is; -1 releases it
HOLD_HERE = -2.0
#: a sensor's fault row sf[j, :]: what it does, its value, the fault's start, the reading it holds
SF_MODE, SF_VALUE, SF_T0, SF_HELD = range(4)
SF_SIZE = 4
MODE_NONE, MODE_NAN, MODE_HOLD, MODE_BIAS, MODE_DRIFT, MODE_NOISE = range(6)


@njit(cache=True)
def _copy_row(dst, src):
    for k in range(dst.shape[0]):
        dst[k] = src[k]


@njit(cache=True)
def apply_events(k, t, ev, at, rows, vlv, blk, cyl, sup, xforced, xv, spool, sf):
    """Apply the events due by plant step k from index `at` (events sorted by step); returns the next index."""
    while at < ev.shape[0] and ev[at, EV_K] <= k:
        act, i, c, value, r = int(ev[at, EV_ACT]), int(ev[at, EV_I]), int(ev[at, EV_C]), ev[at, EV_VALUE], \
            int(ev[at, EV_ROW])
        # rows copied element by element (numba's slice assignment compiles a shape check and its message)
        if act == ACT_VALVE_ROW:
            _copy_row(vlv[i, c], rows[r])
        elif act == ACT_BLOCK_ROW:
            _copy_row(blk[i], rows[r])
        elif act == ACT_CYLINDER_ROW:
            _copy_row(cyl[i], rows[r])
        elif act == ACT_SUPPLY_ROW:
            _copy_row(sup, rows[r])
        elif act == ACT_FORCE:
            xforced[i, c] = xv[i, c] if value == HOLD_HERE else value
        elif act == ACT_SPOOL_AT:          # the spool jammed at `value`
            spool[i, SS_X] = value
            spool[i, SS_XDOT] = 0.0
        elif act == ACT_SENSOR_ROW:
            _copy_row(sf[i], rows[r])
            sf[i, SF_T0] = t
        at += 1
    return at


@njit(cache=True)
def sensor_faults(values, sf, t, noise):
    """A sample's readings `values` (the SensorReadings layout) through their sensors' faults, in place;
    `noise` is the sample's row of standard normal draws (the sensors' own)."""
    for j in range(values.shape[0]):
        mode = int(sf[j, SF_MODE])
        if mode == MODE_NONE:
            continue
        if mode == MODE_NAN:
            values[j] = np.nan
        elif mode == MODE_HOLD:
            if math.isnan(sf[j, SF_HELD]):
                sf[j, SF_HELD] = values[j]
            values[j] = sf[j, SF_HELD]
        elif mode == MODE_BIAS:
            values[j] += sf[j, SF_VALUE]
        elif mode == MODE_DRIFT:
            values[j] += sf[j, SF_VALUE] * (t - sf[j, SF_T0])
        elif mode == MODE_NOISE:
            values[j] += sf[j, SF_VALUE] * noise[j]


class FaultSchedule:
    """A plant's faults as events for `apply_events` and rows for `sensor_faults` (module doc).

    Built from the plant's own kernel rows (its scattered cartridges, its valve block); `reset` puts every row
    back as it was before the first event (a plant is reset between episodes)."""

    def __init__(self, faults: tuple[Fault, ...], plant) -> None:
        net, names, dt = plant.net, plant.names, plant.scenario.run.dt
        self.faults = faults
        self.dt = dt
        self._originals = (net.vlv.copy(), net.blk.copy(), net.cyl.copy(), net.sup.copy())
        self._net = net
        n = len(names)
        self.sf = np.zeros((3 * n + 1, SF_SIZE))
        width = max(net.vlv.shape[2], net.blk.shape[1], net.cyl.shape[1], net.sup.shape[0], SF_SIZE)
        rows: list[np.ndarray] = []
        events: list[tuple] = []
        #: per fault: whether it acts on this plant, and if not why (a spool has no cross port)
        self.applied: list[tuple[bool, str]] = []

        def row(values) -> int:
            r = np.zeros(width)
            r[:len(values)] = values
            rows.append(r)
            return len(rows) - 1

        for m, fault in enumerate(faults):
            k_on = self.step_of(fault.start)
            k_off = self.step_of(fault.end) if fault.end is not None else None
            on, off = [], []                                 # (act, i, c, value, row) at start, at end
            kind, p = fault.kind, fault.params
            cls = fault.target_class
            applied, why = True, ""
            if cls in (VALVE, SPOOL):
                cyl_name, part = fault.target.split(".")
                i = names.index(cyl_name)
                spool = net.spools[i]
                if cls == SPOOL and spool is None:
                    raise InputError(f"faults[{m}].target", f"{fault.target}: the {cyl_name} cylinder is behind "
                                     "the programmable valve here (hydraulics.valve_block), it has no spool")
                c = int(part[1]) - 1 if cls == VALVE else -1
                if spool is not None and c == 2:
                    applied, why = False, "a four-way spool has no cross port (v3)"
                elif spool is not None and (cls == SPOOL or kind in ("slow", "deadband_shift")):
                    # the spool as a whole: its edges move together
                    if kind in ("stuck", "stuck_closed"):
                        held = self._originals[1][i].copy()
                        held[SV_PHI00:SV_G1 + 1] = (1.0, 0.0, 0.0, 0.0, 0.0, 0.0)      # it goes nowhere
                        on.append((ACT_BLOCK_ROW, i, 0, 0.0, row(held)))
                        if kind == "stuck_closed":
                            on.append((ACT_SPOOL_AT, i, 0, 0.0, 0))
                    elif kind == "slow":
                        on.append((ACT_BLOCK_ROW, i, 0, 0.0, row(dataclasses.replace(
                            spool, bandwidth=spool.bandwidth / p.factor).kernel_row(dt))))
                    else:
                        shifted = self._originals[1][i].copy()
                        shifted[SV_VDB] = _shifted_deadband(spool.deadband, p.shift, spool.command_max)
                        on.append((ACT_BLOCK_ROW, i, 0, 0.0, row(shifted)))
                    off.append((ACT_BLOCK_ROW, i, 0, 0.0, row(self._originals[1][i])))
                elif kind in ("stuck", "stuck_closed", "stuck_open"):
                    value = {"stuck": HOLD_HERE, "stuck_closed": 0.0}.get(kind, getattr(p, "opening", 0.0))
                    on.append((ACT_FORCE, i, c, value, 0))
                    off.append((ACT_FORCE, i, c, -1.0, 0))
                else:
                    original = self._originals[0][i, c]
                    if kind == "leaking":
                        faulty = original.copy()
                        faulty[VP_XLEAK] = p.fraction
                    else:
                        valve = plant.valves[i][c]
                        fl = net.fluid
                        if kind == "slow":
                            valve = dataclasses.replace(valve, bandwidth=valve.bandwidth / p.factor)
                        else:
                            valve = dataclasses.replace(valve, deadband=_shifted_deadband(
                                valve.deadband, p.shift, valve.command_max))
                        faulty = valve.kernel_row(dt, fl.density, fl.kinematic_viscosity, fl.critical_reynolds)
                    on.append((ACT_VALVE_ROW, i, c, 0.0, row(faulty)))
                    off.append((ACT_VALVE_ROW, i, c, 0.0, row(original)))
            elif cls == CYLINDER:
                i = names.index(fault.target.split(".")[0])
                faulty = self._originals[2][i].copy()
                col = CP_CINT if kind == "internal_leak" else (CP_CEXT1 if p.chamber == "head" else CP_CEXT2)
                faulty[col] += p.flow / p.pressure
                on.append((ACT_CYLINDER_ROW, i, 0, 0.0, row(faulty)))
                off.append((ACT_CYLINDER_ROW, i, 0, 0.0, row(self._originals[2][i])))
            elif cls == SUPPLY:
                faulty = self._originals[3].copy()
                if kind == "pressure_drop":
                    faulty[SP_PSET] = p.pressure
                elif kind == "flow_loss":
                    faulty[SP_QMAX] = p.max_flow
                else:
                    faulty[SP_PCRACK] = net.fluid.tank_pressure
                on.append((ACT_SUPPLY_ROW, 0, 0, 0.0, row(faulty)))
                off.append((ACT_SUPPLY_ROW, 0, 0, 0.0, row(self._originals[3])))
            else:
                j = sensor_index(fault.target, names)
                encoder = fault.target.endswith(".q")
                mode = {"stuck": MODE_HOLD, "bias": MODE_BIAS, "drift": MODE_DRIFT, "noise_burst": MODE_NOISE}.get(kind)
                if kind == "dropout":
                    reading = p.reading if p.reading != "default" else ("hold" if encoder else "nan")
                    mode = MODE_HOLD if reading == "hold" else MODE_NAN
                value = {"bias": "offset", "drift": "rate", "noise_burst": "std"}.get(kind)
                on.append((ACT_SENSOR_ROW, j, 0, 0.0, row([mode, getattr(p, value) if value else 0.0, 0.0, np.nan])))
                off.append((ACT_SENSOR_ROW, j, 0, 0.0, row([MODE_NONE, 0.0, 0.0, np.nan])))
            self.applied.append((applied, why))
            if not applied:
                continue
            events += [(k_on, *e) for e in on]
            if k_off is not None:
                events += [(k_off, *e) for e in off]
        # by step; at one step an end comes before a start (a fault that ends where the next begins)
        order = sorted(range(len(events)), key=lambda m: (events[m][0], m))
        self.events = np.array([events[m] for m in order], dtype=float).reshape(-1, 6)
        self.rows = np.array(rows, dtype=float).reshape(-1, width) if rows else np.zeros((1, width))
        self.at = np.zeros(1, dtype=np.int64)

    def step_of(self, t: float) -> int:
        """The first plant step at or after time t [s]."""
        return int(math.ceil(t / self.dt - 1e-9))

    def reset(self) -> None:
        """Every kernel row back as the plant was built, no cartridge held, no sensor faulty."""
        net = self._net
        net.vlv[:], net.blk[:], net.cyl[:], net.sup[:] = self._originals
        net.x_forced[:] = -1.0
        self.sf[:] = 0.0
        self.sf[:, SF_HELD] = np.nan
        self.at[0] = 0

    def active(self, t: np.ndarray) -> np.ndarray:
        """(len(t), number of faults) 1.0 where a fault acts at the rows' times t [s], else 0.0."""
        k = np.rint(np.asarray(t) / self.dt)
        out = np.zeros((len(k), len(self.faults)))
        for m, fault in enumerate(self.faults):
            if not self.applied[m][0]:
                continue
            on = k >= self.step_of(fault.start)
            if fault.end is not None:
                on &= k < self.step_of(fault.end)
            out[:, m] = on
        return out

    def _first_acting(self) -> tuple[int, str] | None:
        """(step, target) of the first applied fault to act (None: none acts)."""
        acting = [(self.step_of(f.start), f.target) for f, (applied, _) in zip(self.faults, self.applied) if applied]
        return min(acting) if acting else None

    def first_start(self) -> float | None:
        """The time [s] of the step at which the first applied fault acts (None: none acts)."""
        first = self._first_acting()
        return first[0] * self.dt if first else None

    def first_target(self) -> str | None:
        """The target of the first applied fault to act (None: none acts)."""
        first = self._first_acting()
        return first[1] if first else None

    def summary(self) -> list[dict]:
        out = []
        for fault, (applied, why) in zip(self.faults, self.applied):
            entry = fault.describe()
            entry["applied"] = applied
            if why:
                entry["not_applied_because"] = why
            out.append(entry)
        return out


def sensor_index(target: str, cylinders: tuple[str, ...]) -> int:
    """Where a sensor target's reading sits in SensorReadings.values: q (N), p_head (N), p_rod (N), p_supply."""
    n = len(cylinders)
    if target == "supply.p":
        return 3 * n
    name, sensor = target.split(".")
    return SENSORS.index(sensor) * n + cylinders.index(name)


def _shifted_deadband(deadband: float, shift: float, command_max: float) -> float:
    return min(max(deadband + shift, 0.0), 0.999 * command_max)
