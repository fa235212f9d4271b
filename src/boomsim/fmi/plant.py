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

Everything the slave needs is in its resources folder: `boomsim_fmu.json` (the scenario's table and the
variable list, written by `boomsim.fmi.export`) and `model/` (the arm's URDF and hydraulics file).
"""

from __future__ import annotations

import json
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.default_experiment import DefaultExperiment

from boomsim.fmi.interface import BASE_UNITS

SPEC_FILE = "boomsim_fmu.json"

_KEPT: list = []


def keep_alive(namespace: dict) -> None:
    """Hold one more reference to an FMU script's namespace each time the script runs (see the script)."""
    _KEPT.append(namespace)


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
        self._u = np.zeros(len(spec["inputs"]))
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
        self.episode = None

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

    # ------------------------------------------------------------------------------------------- running
    def setup_experiment(self, start_time, stop_time, tolerance):
        if start_time is not None and start_time != 0.0:
            raise ValueError(f"the experiment starts at t = {start_time:g} s; a scenario starts at 0")
        self._stop_time = stop_time

    def exit_initialization_mode(self):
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
        ep = self.episode = self.sim.start(keep=False, hold=1)
        na = len(held.active)
        off = action_offset(len(cylinders))
        self._action = held.kernel_state[off:off + ACTION_WIDTH * na].reshape(na, ACTION_WIDTH)
        self._width = 1 if spec["valve_block"] == "four_way_spool" else 5
        self._n_cmd = na * self._width
        self._force = ep.tip_force_input
        self._force[0] = 1.0                       # the tip force inputs act (0 N until set)
        self._row = np.zeros(len(ep.columns))
        self._cols = np.array([k for *_, k in spec["signals"]], dtype=np.int64)
        self._ns = len(spec["sensors"])
        self._dt = self.sim.n_ctrl * scenario.run.dt
        ep.advance()                                # to the first sample: the sensors are read
        self._observe()

    def _observe(self) -> None:
        ep = self.episode
        ep.signal_row(self._row)
        self._y[:self._ns] = ep.sensors.values
        self._y[self._ns:] = self._row[self._cols]

    def do_step(self, current_time, step_size):
        ep = self.episode
        if ep is None:
            raise RuntimeError("doStep before initialization ended")
        if abs(current_time - ep.t) > 1e-9 * max(1.0, ep.t):
            raise ValueError(f"doStep from t = {current_time:.9g} s, but the plant is at t = {ep.t:.9g} s")
        samples = step_size / self._dt
        m = round(samples)
        if m < 1 or abs(samples - m) > 1e-6:
            raise ValueError(f"communication step {step_size:g} s; allowed: a whole number of control periods "
                             f"({self._dt:g} s, the scenario's run.control_rate)")
        u = self._u
        self._action[:, :self._width] = u[:self._n_cmd].reshape(-1, self._width)
        self._force[1:] = u[self._n_cmd:self._n_cmd + 3]
        for _ in range(m):
            if ep.status is not None or not ep.advance():
                if ep.status == "completed":
                    raise RuntimeError(f"doStep past the end of the run, t = {ep.t:g} s (the experiment's stop "
                                       "time, or the scenario's run.duration)")
                raise RuntimeError(f"the plant {ep.status}: {ep.message}")
        self._observe()
        return True

    def terminate(self):
        if self.episode is not None and self.episode.status is None:
            self.episode.finish("interrupted", "the FMU was terminated")
