"""The plant of a scenario as an FMI 2.0 co-simulation slave (pythonfmu), what `boomsim fmu export` packs.

The slave is `boomsim run`'s co-simulation (`cosim.Episode`: MuJoCo, the hydraulic network, the sensors,
the faults, one compiled loop) with a held action in the controller's place (`boomsim.held`, the
"volts" action), so the FMU's outputs are the run's signals, sample for sample. One communication step is
one control period of the scenario (or a whole number of them, the inputs held); the plant's own step,
`run.dt`, stays inside.

At a communication point t_k the outputs are the sensors read at t_k (`sensors.*`) and the true state
(`signals.*`, the columns of signals.parquet); the master sets the commands for [t_k, t_k+1) and calls
doStep(t_k, T). That is the order of `boomsim run`: sample, compute, hold. Parameters (the scenario's
main physical quantities, by their dotted keys) are applied when initialization ends; the run lasts the
experiment's stop time if one is set, else the scenario's `run.duration`. fmi2Reset starts it again from
the scenario's initial state (pythonfmu builds a new instance).

No exception leaves an FMI call: pythonfmu (0.7) releases the instance's Python objects when one does and
again when the instance is freed, which corrupts the host's memory. An error is logged (fmi2Error) and
the step fails (doStep returns false: fmi2Discard); an error before the first step (a parameter out of
its range, an experiment that does not start at 0) is logged when it happens and fails every step.

Everything the slave needs is in its resources folder: `boomsim_fmu.json` (the scenario's table and the
variable list, written by `boomsim.fmi.export`) and `model/` (the arm's URDF and hydraulics file).
"""

from __future__ import annotations

import ctypes
import json
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status
from pythonfmu.default_experiment import DefaultExperiment

from boomsim.fmi.interface import BASE_UNITS

SPEC_FILE = "boomsim_fmu.json"


def keep_alive(namespace: dict) -> None:
    """One more reference to an FMU script's namespace each time the script runs (see the script), never
    given back. pythonfmu gives back one it never held, so the namespace has one holder more than references:
    held in a list it would be freed once finalization had released the list and its module both
    (refcount 2 with three holders, measured), and the last of the three releases would touch freed memory."""
    ctypes.pythonapi.Py_IncRef(ctypes.py_object(namespace))


#: every plant an FMU instance built, kept for the life of the process: freeing one (its MuJoCo model and
#: data, its network) after pythonfmu has run it made FMPy's host abort at exit in up to 5 of 8 runs
#: ("corrupted double-linked list"), never when kept (measured). Its run's buffers are freed at terminate
_PLANTS: list = []


class PlantSlave(Fmi2Slave):
    """The FMU's model class (module doc); the exported script subclasses it under the FMU's model name."""

    author = "boomsim"
    license = "Apache-2.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.spec = spec = json.loads((Path(self.resources) / SPEC_FILE).read_text(encoding="utf-8"))
        self.description = spec["description"]
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=spec["duration"],
                                                    step_size=spec["control_dt"])
        self._u = [0.0] * len(spec["inputs"])     # a list: a master sets them at every step
        self._y = np.full(len(spec["sensors"]) + len(spec["signals"]), np.nan)
        self._par = {p["name"]: p["start"] for p in spec["parameters"]}
        self._units = {}
        for i, (name, unit, doc) in enumerate(spec["inputs"]):
            self._add(Real(name, start=0.0, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                           description=doc, getter=lambda i=i: self._u[i], setter=lambda v, i=i: self._set_u(i, v)),
                      unit)
        outputs = [(name, unit, doc, Fmi2Variability.discrete) for name, unit, doc in spec["sensors"]]
        outputs += [(name, unit, doc, Fmi2Variability.continuous) for name, unit, doc, _ in spec["signals"]]
        for j, (name, unit, doc, variability) in enumerate(outputs):
            self._add(Real(name, causality=Fmi2Causality.output, variability=variability, description=doc,
                           getter=lambda j=j: self._y[j]), unit)
        for p in spec["parameters"]:
            cls = Integer if p["integer"] else Real
            name = p["name"]
            self._add(cls(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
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
        self._read: dict = {}                      # get_real's value references -> where in the sensors

    def _add(self, var, unit, lo=None, hi=None) -> None:
        self.register_variable(var, nested=False)
        self._units[var.name] = (unit, lo, hi)

    def _set_u(self, i: int, value: float) -> None:
        self._u[i] = value

    # ------------------------------------------------------------------------------------- model description
    def to_xml(self, model_options=dict()) -> Element:
        """pythonfmu's description, with what it does not write: each variable's unit (and a parameter's
        range), the units' definitions and the initial unknowns."""
        root = super().to_xml(model_options)
        used = set()
        for sv in root.find("ModelVariables"):
            unit, lo, hi = self._units[sv.get("name")]
            typed = sv[0]
            if unit is not None:
                typed.set("unit", unit)
                used.add(unit)
            if typed.tag == "Real":
                if lo is not None:
                    typed.set("min", f"{lo:.16g}")
                if hi is not None:
                    typed.set("max", f"{hi:.16g}")
            elif typed.tag == "Integer":
                if lo is not None:
                    typed.set("min", str(int(lo)))
                if hi is not None:
                    typed.set("max", str(min(int(hi), 2**31 - 1)))
        units = Element("UnitDefinitions")
        for unit in sorted(used):
            u = SubElement(units, "Unit", name=unit)
            SubElement(u, "BaseUnit", {k: str(v) for k, v in BASE_UNITS[unit].items()})
        root.insert(list(root).index(root.find("CoSimulation")) + 1, units)
        # the outputs are calculated at initialization too (FMI 2.0 sec. 2.2.8: they are initial unknowns)
        structure = root.find("ModelStructure")
        initial = SubElement(structure, "InitialUnknowns")
        for unknown in structure.find("Outputs"):
            SubElement(initial, "Unknown", index=unknown.get("index"))
        return root

    # fast paths of pythonfmu's per-variable getters and setters for the inputs and outputs (a master calls
    # these at every step); parameters and anything unexpected go through pythonfmu's own checks
    def set_real(self, vrs, values):
        n, u, dest = self._n_in, self._u, self._dest
        if not vrs or max(vrs) < n:
            for vr, v in zip(vrs, values):
                u[vr] = v
                a, i = dest[vr]
                a[i] = v
        else:
            try:
                super().set_real(vrs, values)
            except Exception as exc:               # not a Real: the master's error, logged (module doc)
                self.log(f"setReal: {exc}", Fmi2Status.error)

    def get_real(self, vrs):
        key = tuple(vrs)
        try:
            sensors = self._read[key]
        except KeyError:
            if len(self._read) > 64:               # a master reading ever new sets: keep a few
                self._read.clear()
            sensors = self._read[key] = self._sensor_index(key)
        if sensors is not None:                    # the rig's readings alone: what a controller reads
            return self._sensors[sensors].tolist()
        n, ns, ny = self._n_in, self._ns, self._n_y
        out = []
        for vr in vrs:
            j = vr - n
            if j < 0:
                out.append(self._u[vr])
            elif j < ns:
                out.append(self._sensors[j])
            elif j < ny:
                if self._stale:
                    self._signals()
                out.append(self._y[j])
            else:
                try:
                    return super().get_real(vrs)
                except Exception as exc:           # not a Real: the master's error, logged (module doc)
                    self.log(f"getReal: {exc}", Fmi2Status.error)
                    return [float("nan")] * len(vrs)
        return out

    def _sensor_index(self, vrs: tuple) -> slice | np.ndarray | None:
        """Where these value references are in the sensor readings: a slice (consecutive, in order) or an
        index array; None if any of them is not a sensor output."""
        n = self._n_in
        if not vrs or not all(n <= vr < n + self._ns for vr in vrs):
            return None
        if list(vrs) == list(range(vrs[0], vrs[-1] + 1)):
            return slice(vrs[0] - n, vrs[-1] - n + 1)
        return np.array(vrs, dtype=np.int64) - n

    # ------------------------------------------------------------------------------------------- running
    def _fail(self, why: str) -> bool:
        self._failed = self._failed or why
        self.log(why, Fmi2Status.error)
        return False

    def setup_experiment(self, start_time, stop_time, tolerance):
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
        _PLANTS.append(self.sim)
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
            self.log(f"doStep from t = {current_time:.9g} s, but the plant is at t = {t:.9g} s", Fmi2Status.error)
            return False
        if step_size == self._h:                  # the step size last checked
            m = self._m
        else:
            samples = step_size / self._dt
            m = round(samples)
            if m < 1 or abs(samples - m) > 1e-6:
                self.log(f"communication step {step_size:g} s; allowed: a whole number of control periods "
                         f"({self._dt:g} s, the scenario's run.control_rate)", Fmi2Status.error)
                return False
            self._h, self._m = step_size, m
        try:
            for _ in range(m):
                if ep.status is not None or not ep.advance():
                    self._stale = True
                    if ep.status == "completed":
                        self.log(f"doStep past the end of the run, t = {ep.t:g} s (the experiment's stop time, "
                                 "or the scenario's run.duration)", Fmi2Status.error)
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
            self.log(f"terminate: {exc}", Fmi2Status.warning)
        self._release()

    def _release(self) -> None:
        """Free the run's buffers; the plant stays (`_PLANTS`)."""
        if self.episode is not None:
            if self._stale:
                self._signals()
            self._y[:self._ns] = self.episode.sensors.values      # the last outputs stay readable
            self._sensors = self._y[:self._ns]
            self._dest = [(self._u, i) for i in range(self._n_in)]
            self.sim.episode = self.episode = None
