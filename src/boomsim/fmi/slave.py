"""The plant of a scenario as a co-simulation slave, FMI 2.0 or 3.0 alike: what `boomsim fmu export` packs
(`boomsim.fmi.plant` wraps it in pythonfmu's FMI 2.0 slave, `boomsim.fmi.plant3` in pythonfmu3's FMI 3.0 one).

The slave is `boomsim run`'s co-simulation (`cosim.Episode`: MuJoCo, the hydraulic network, the sensors,
the faults, one compiled loop) with a held action in the controller's place (`boomsim.held`, the
"volts" action), so the FMU's outputs are the run's signals, sample for sample. One communication step is
one control period of the scenario (or a whole number of them, the inputs held); the plant's own step,
`run.dt`, stays inside.

At a communication point t_k the outputs are the sensors read at t_k (`sensors.*`) and the true state
(`signals.*`, the columns of signals.parquet); the master sets the commands for [t_k, t_k+1) and calls
doStep(t_k, T). That is the order of `boomsim run`: sample, compute, hold. Parameters (the scenario's
main physical quantities, by their dotted keys) are applied when initialization ends; the run lasts the
experiment's stop time if the master gives one (FMI 2.0: fmi2SetupExperiment; pythonfmu3 passes none on),
else the scenario's `run.duration`. Reset starts it again from the scenario's initial state (pythonfmu
builds a new instance).

No exception leaves an FMI call: pythonfmu (0.7) releases the instance's Python objects when one does and
again when the instance is freed, which corrupts the host's memory. An error is logged (status error) and
the step fails (doStep returns false: discard); an error before the first step (a parameter out of its
range, an experiment that does not start at 0) is logged when it happens and fails every step.

Everything the slave needs is in its resources folder: `boomsim_fmu.json` (the scenario's table and the
variable list, written by `boomsim.fmi.export`) and `model/` (the arm's URDF and hydraulics file).
"""

from __future__ import annotations

import ctypes
import json
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement

import numpy as np

from boomsim.fmi.interface import BASE_UNITS

SPEC_FILE = "boomsim_fmu.json"


def keep_alive(namespace: dict) -> None:
    """One more reference to an FMU script's namespace each time the script runs (see the script), never
    given back. pythonfmu gives back one it never held, so the namespace has one holder more than references:
    held in a list it would be freed once finalization had released the list and its module both
    (refcount 2 with three holders, measured), and the last of the three releases would touch freed memory."""
    ctypes.pythonapi.Py_IncRef(ctypes.py_object(namespace))


class PlantCore:
    """The slave's model, whichever FMI version wraps it. A wrapper subclasses it before its library's slave
    class and names that library's pieces (the class attributes below); it routes the library's getters and
    setters of reals through `_get` and `_set` (with the library's own, unbound, for what is not an input or
    output), and its experiment set-up through `_setup`."""

    #: the library's variable classes, enumerations, status and default-experiment class, set by the wrapper
    REAL = INTEGER = CAUSALITY = VARIABILITY = STATUS = DEFAULT_EXPERIMENT = None
    #: the element tag of a real variable's type in the model description ("Real", "Float64")
    REAL_TAG = "Real"
    #: value references before the inputs (FMI 3.0's independent variable, time)
    VR0 = 0
    #: the FMI functions that get and set reals, as a log names them
    GET_NAME, SET_NAME = "getReal", "setReal"

    author = "boomsim"
    license = "Apache-2.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.spec = spec = json.loads((Path(self.resources) / SPEC_FILE).read_text(encoding="utf-8"))
        from boomsim.fmi.unload import finalize_fmu_binaries_at_exit

        finalize_fmu_binaries_at_exit(Path(self.resources).parent)    # its binary's exit-time fault (there)
        self.description = spec["description"]
        self.default_experiment = self.DEFAULT_EXPERIMENT(start_time=0.0, stop_time=spec["duration"],
                                                          step_size=spec["control_dt"])
        self._u = [0.0] * len(spec["inputs"])     # a list: a master sets them at every step
        self._y = np.full(len(spec["sensors"]) + len(spec["signals"]), np.nan)
        self._par = {p["name"]: p["start"] for p in spec["parameters"]}
        self._units = {}
        self._t_end = 0.0                          # the plant's time once its run's buffers are freed
        self._register_first()
        causality, variability = self.CAUSALITY, self.VARIABILITY
        for i, (name, unit, doc) in enumerate(spec["inputs"]):
            self._add(self.REAL(name, start=0.0, causality=causality.input, variability=variability.continuous,
                                description=doc, getter=lambda i=i: self._u[i],
                                setter=lambda v, i=i: self._set_u(i, v)), unit)
        outputs = [(name, unit, doc, variability.discrete) for name, unit, doc in spec["sensors"]]
        outputs += [(name, unit, doc, variability.continuous) for name, unit, doc, _ in spec["signals"]]
        for j, (name, unit, doc, var) in enumerate(outputs):
            self._add(self.REAL(name, causality=causality.output, variability=var, description=doc,
                                getter=lambda j=j: self._y[j]), unit)
        for p in spec["parameters"]:
            cls = self.INTEGER if p["integer"] else self.REAL
            name = p["name"]
            self._add(cls(name, causality=causality.parameter, variability=variability.fixed,
                          description=p["description"], getter=lambda name=name: self._par[name],
                          setter=lambda v, name=name: self._par.__setitem__(name, v)),
                      p["unit"], p["min"], p["max"])
        self._stop_time = None
        self._h, self._m = None, 0                 # a communication step size checked, in control periods
        self.episode = None
        self._failed = ""                          # why the plant cannot step (module doc)
        self._n_in = len(spec["inputs"])          # value references: inputs, outputs, then parameters
        self._n_y = len(self._y)
        self._ns = len(spec["sensors"])
        self._sensors = self._y[:self._ns]         # after initialization: the episode's readings themselves
        self._dest = [(self._u, i) for i in range(self._n_in)]    # where each input is written
        self._stale = False                        # the signals outputs wait for the next read
        self._read: dict = {}                      # getters' value references -> where in the sensors

    def _register_first(self) -> None:
        """Variables a version needs before the inputs (value references 0 .. VR0 - 1)."""

    def _add(self, var, unit, lo=None, hi=None) -> None:
        self.register_variable(var, nested=False)
        self._units[var.name] = (unit, lo, hi)

    def _set_u(self, i: int, value: float) -> None:
        self._u[i] = value

    def _time(self) -> float:
        return self.episode.t if self.episode is not None else self._t_end

    # ------------------------------------------------------------------------------------- model description
    def to_xml(self, model_options=dict()) -> Element:
        """The library's description, with what it does not write: each variable's unit (and a parameter's
        range) and the units' definitions."""
        root = super().to_xml(model_options)
        used = set()
        for sv in root.find("ModelVariables"):
            unit, lo, hi = self._units[sv.get("name")]
            typed = self._typed(sv)
            if unit is not None:
                typed.set("unit", unit)
                used.add(unit)
            if typed.tag == self.REAL_TAG:
                if lo is not None:
                    typed.set("min", f"{lo:.16g}")
                if hi is not None:
                    typed.set("max", f"{hi:.16g}")
            else:
                top = 2**31 - 1 if typed.tag == "Integer" else 2**63 - 1
                if lo is not None:
                    typed.set("min", str(int(lo)))
                if hi is not None:
                    typed.set("max", str(min(int(hi), top)))
        units = Element("UnitDefinitions")
        for unit in sorted(used):
            u = SubElement(units, "Unit", name=unit)
            SubElement(u, "BaseUnit", {k: str(v) for k, v in BASE_UNITS[unit].items()})
        root.insert(list(root).index(root.find("CoSimulation")) + 1, units)
        return root

    @staticmethod
    def _typed(sv: Element) -> Element:
        """The element that carries a variable's unit and range (FMI 2.0: its type's child element)."""
        return sv[0]

    # fast paths of the library's per-variable getters and setters for the inputs and outputs (a master calls
    # these at every step); parameters and anything unexpected go through the library's own checks
    def _set(self, vrs, values, checked) -> None:
        n, v0, u, dest = self._n_in, self.VR0, self._u, self._dest
        if not vrs or (max(vrs) < n + v0 and (v0 == 0 or min(vrs) >= v0)):
            for vr, v in zip(vrs, values):
                u[vr - v0] = v
                a, i = dest[vr - v0]
                a[i] = v
        else:
            try:
                checked(self, vrs, values)
            except Exception as exc:               # not a real: the master's error, logged (module doc)
                self.log(f"{self.SET_NAME}: {exc}", self.STATUS.error)

    def _get(self, vrs, checked):
        key = tuple(vrs)
        try:
            sensors = self._read[key]
        except KeyError:
            if len(self._read) > 64:               # a master reading ever new sets: keep a few
                self._read.clear()
            sensors = self._read[key] = self._sensor_index(key)
        if sensors is not None:                    # the rig's readings alone: what a controller reads
            return self._sensors[sensors].tolist()
        n, ns, ny, v0 = self._n_in, self._ns, self._n_y, self.VR0
        out = []
        for vr in vrs:
            if vr < v0:
                break
            j = vr - n - v0
            if j < 0:
                out.append(self._u[vr - v0])
            elif j < ns:
                out.append(self._sensors[j])
            elif j < ny:
                if self._stale:
                    self._signals()
                out.append(self._y[j])
            else:
                break
        else:
            return out
        try:
            return checked(self, vrs)
        except Exception as exc:                   # not a real: the master's error, logged (module doc)
            self.log(f"{self.GET_NAME}: {exc}", self.STATUS.error)
            return [float("nan")] * len(vrs)

    def _sensor_index(self, vrs: tuple) -> slice | np.ndarray | None:
        """Where these value references are in the sensor readings: a slice (consecutive, in order) or an
        index array; None if any of them is not a sensor output."""
        n = self._n_in + self.VR0
        if not vrs or not all(n <= vr < n + self._ns for vr in vrs):
            return None
        if list(vrs) == list(range(vrs[0], vrs[-1] + 1)):
            return slice(vrs[0] - n, vrs[-1] - n + 1)
        return np.array(vrs, dtype=np.int64) - n

    # ------------------------------------------------------------------------------------------- running
    def _fail(self, why: str) -> bool:
        self._failed = self._failed or why
        self.log(why, self.STATUS.error)
        return False

    def _setup(self, start_time, stop_time) -> None:
        if start_time is not None and start_time != 0.0:
            self._fail(f"the experiment starts at t = {start_time:g} s; a scenario starts at 0")
        self._stop_time = stop_time

    def exit_initialization_mode(self):
        try:
            self._initialize()
        except Exception as exc:                   # an InputError names the field: its own line
            from boomsim.errors import describe
            self._fail(f"the plant cannot be built: {describe(exc)}")

    def _initialize(self):
        from boomsim.cosim import Simulation
        from boomsim.held import ACTION_WIDTH, HeldAction, action_offset
        from boomsim.scenario import scenario_from_table, set_value

        spec = self.spec
        raw = json.loads(json.dumps(spec["scenario"]))
        for p in spec["parameters"]:
            if self._par[p["name"]] != p["start"]:
                set_value(raw, p["name"], self._par[p["name"]], "FMU parameter")
        if self._stop_time is not None and self._stop_time != spec["duration"]:
            set_value(raw, "run.duration", float(self._stop_time), "the experiment's stop time")
        scenario = scenario_from_table(raw, Path(self.resources) / "scenario.toml")
        cylinders = scenario.cylinder_names
        held = HeldAction(scenario.task, cylinders, "volts", valve_block=spec["valve_block"])
        self.sim = Simulation(scenario, controller=held)
        ep = self.episode = self.sim.start(keep=False, hold=1, statistics=False)    # no summary: outputs only
        # each input straight into where the loop reads it: the held action's command slots (row-major,
        # ACTION_WIDTH per active joint; a spool's command in the first), then the tip force
        off = action_offset(len(cylinders))
        width = 1 if spec["valve_block"] == "four_way_spool" else 5
        force = ep.tip_force_input
        force[0] = 1.0                             # the tip force inputs act (0 N until set)
        n_cmd = len(held.active) * width
        self._dest = [(held.kernel_state, off + ACTION_WIDTH * (i // width) + i % width) for i in range(n_cmd)]
        self._dest += [(force, 1 + a) for a in range(3)]
        for i, (a, at) in enumerate(self._dest):
            a[at] = self._u[i]                     # values set before initialization ended
        self._row = np.zeros(len(ep.columns))
        self._cols = np.array([k for *_, k in spec["signals"]], dtype=np.int64)
        self._dt = self.sim.n_ctrl * scenario.run.dt
        ep.advance()                                # to the first sample: the sensors are read
        self._sensors = ep.sensors.values
        self._stale = True

    def _signals(self) -> None:
        self.episode.signal_row(self._row)
        self._y[self._ns:] = self._row[self._cols]
        self._stale = False

    def do_step(self, current_time, step_size):
        ep = self.episode
        if self._failed or ep is None:
            return self._fail(self._failed or "doStep before initialization ended")
        t = ep.t
        if abs(current_time - t) > 1e-9 * max(1.0, t):
            self.log(f"doStep from t = {current_time:.9g} s, but the plant is at t = {t:.9g} s", self.STATUS.error)
            return False
        if step_size == self._h:                  # the step size last checked
            m = self._m
        else:
            samples = step_size / self._dt
            m = round(samples)
            if m < 1 or abs(samples - m) > 1e-6:
                self.log(f"communication step {step_size:g} s; allowed: a whole number of control periods "
                         f"({self._dt:g} s, the scenario's run.control_rate)", self.STATUS.error)
                return False
            self._h, self._m = step_size, m
        try:
            for _ in range(m):
                if ep.status is not None or not ep.advance():
                    self._stale = True
                    if ep.status == "completed":
                        self.log(f"doStep past the end of the run, t = {ep.t:g} s (the experiment's stop time, "
                                 "or the scenario's run.duration)", self.STATUS.error)
                        return False
                    return self._fail(f"the plant {ep.status}: {ep.message}")
        except Exception as exc:
            from boomsim.errors import describe
            return self._fail(f"the plant failed at t = {ep.t:g} s: {describe(exc)}")
        self._stale = True
        return True

    def terminate(self):
        try:
            if self.episode is not None:
                self.episode.stop("interrupted", "the FMU was terminated")
        except Exception as exc:
            self.log(f"terminate: {exc}", self.STATUS.warning)
        self._release()

    def _release(self) -> None:
        """Free the run and its plant (the last outputs stay readable)."""
        if self.episode is not None:
            if self._stale:
                self._signals()
            self._y[:self._ns] = self.episode.sensors.values      # the last outputs stay readable
            self._sensors = self._y[:self._ns]
            self._dest = [(self._u, i) for i in range(self._n_in)]
            self._t_end = self.episode.t
            self.sim.episode = self.episode = None
            self.sim = None
