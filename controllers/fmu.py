"""A co-simulation FMU as a boomsim controller: `controller = "fmu:path/to/controller.fmu"` (the `fmi` extra).

The FMU (FMI 2.0, co-simulation; built in Simulink, OpenModelica, Dymola, pythonfmu, ...) is loaded with
FMPy and stepped once per control sample. Its variables are matched by name (`boomsim.fmi`):

    inputs  (any of)  sensors.<cylinder>.q_rad, sensors.<cylinder>.p_head_Pa, sensors.<cylinder>.p_rod_Pa,
                      sensors.supply.p_Pa                 the readings (every cylinder of the arm)
                      reference.<joint>.q_rad, .qd_rad_s, .qdd_rad_s2
                                                          the scenario's [task] reference, active joints
    outputs           <joint>.u_v1_V .. <joint>.u_v5_V    the five cartridges of every active joint
                      or <joint>.u_spool_V                a four-way spool's signed command instead
                      anything else Real                  telemetry, recorded as ctrl.<name>
    parameters        set from the scenario's [control.fmu] table: parameters = { name = value }

At the sample t_k the inputs are set, doStep(t_k, T) runs (T: the control period) and the outputs read
after it are the commands of that sample, held until t_k+1: the FMU's step is the controller's computation,
with no delay added (a scenario's `run.computation_delay` adds one as for any controller). The reference
starts from the first encoder reading, as the built-in controllers' does. Passive joints keep every valve
shut; an FMU output for one is ignored. An input boomsim does not provide, or an active joint without its
commands, is refused (exit 2) when the scenario is checked.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from ctypes import byref
from pathlib import Path

import numpy as np

from boomsim.errors import InputError
from controllers.base import PlantInfo, SensorReadings
from controllers.fmi_names import parse_command, reference_variables, sensor_variables
from controllers.task import TASK_FIELDS, task_blocks

_CLASSES: dict[tuple, type] = {}
#: one FMU instance (and its log) per file version and process, reset between runs (fmi2Reset): pythonfmu's
#: loader (0.7) mishandles its module's references at each new instantiation, fmi2Reset does not reload
_INSTANCES: dict[tuple, tuple] = {}


def _fmpy():
    try:
        import fmpy
        import fmpy.fmi2
    except ImportError:
        raise InputError("control.controller", "an FMU controller needs FMPy: pip install 'boomsim[fmi]'") from None
    return fmpy


def fmu_controller_class(path_text: str) -> type:
    """The controller class of the FMU at `path_text` (relative to the working directory), its model
    description read and checked once per file version."""
    path = Path(path_text.strip()).expanduser()
    where = "control.controller"
    if not path_text.strip():
        raise InputError(where, "got 'fmu:' with no file; allowed: fmu:path/to/controller.fmu")
    if not path.is_file():
        raise InputError(where, f"fmu: no such file: {path}")
    st = path.resolve().stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key not in _CLASSES:
        _CLASSES[key] = _make_class(path.resolve(), key)
    return _CLASSES[key]


def _make_class(path: Path, key: tuple) -> type:
    fmpy = _fmpy()
    where = "control.controller"
    try:
        md = fmpy.read_model_description(str(path), validate=True)
    except Exception as exc:                  # not a zip, no or a broken modelDescription.xml, schema errors
        why = " ".join(str(exc).split()) or type(exc).__name__
        raise InputError(where, f"{path.name} is not a valid FMU: {why[:300]}") from None
    if md.fmiVersion != "2.0":
        raise InputError(where, f"{path.name} is an FMI {md.fmiVersion} FMU; boomsim runs FMI 2.0 co-simulation FMUs")
    if md.coSimulation is None:
        raise InputError(where, f"{path.name} is a model-exchange FMU; boomsim runs co-simulation FMUs (it does not "
                         "integrate an FMU's equations itself)")
    platforms = fmpy.supported_platforms(str(path))
    if fmpy.platform not in platforms:
        raise InputError(where, f"{path.name} has no binary for this machine ({fmpy.platform}); it has: "
                         f"{', '.join(platforms) or 'none'}")
    variables = {v.name: v for v in md.modelVariables}
    commands = {}
    for v in md.modelVariables:
        if v.causality == "output" and parse_command(v.name) is not None:
            if v.type != "Real":
                raise InputError(where, f"{path.name}: output {v.name!r} is {v.type}; a command is a Real [V]")
            commands[v.name] = parse_command(v.name)
    kinds = {"spool" if c == "spool" else "cartridge" for _, c in commands.values()}
    if not commands:
        raise InputError(where, f"{path.name} has no command outputs; a controller FMU outputs <joint>.u_v1_V .. "
                         "<joint>.u_v5_V (or <joint>.u_spool_V) per active joint")
    if len(kinds) > 1:
        raise InputError(where, f"{path.name} outputs both cartridge and spool commands; one valve block per FMU")
    block = "four_way_spool" if kinds == {"spool"} else "programmable"

    class FmuController(_FmuController):
        name = f"fmu:{path.name}"
        valve_blocks = (block,)
        uses_task = True
        task_fields = TASK_FIELDS

    FmuController.path, FmuController.model, FmuController.variables = path, md, variables
    FmuController.commands, FmuController.key = commands, key
    return FmuController


class FmuLog:
    """The FMU's log messages (the last few: an error's own words for the run's message)."""

    def __init__(self, fmpy):
        from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

        self.messages: list[str] = []
        self.callbacks = cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(self._log)
        cb.allocateMemory = fmpy.fmi2.defaultCallbacks.allocateMemory
        cb.freeMemory = fmpy.fmi2.defaultCallbacks.freeMemory
        from fmpy.logging import addLoggerProxy
        addLoggerProxy(byref(cb))

    def _log(self, component, instance, status, category, message):
        if status >= 2:                        # discard, error, fatal
            text = message.decode("utf-8", "replace").strip()
            self.messages = (self.messages + [text])[-8:]

    def last(self) -> str:
        for m in reversed(self.messages):
            for line in reversed(m.splitlines()):
                if line.strip():
                    return line.strip()
        return ""


class _FmuController:
    """What `fmu_controller_class` subclasses per FMU file (module doc)."""

    path: Path
    model = None
    variables: dict = {}
    commands: dict = {}
    key: tuple = ()

    def __init__(self, params: dict, info: PlantInfo):
        where = "control.fmu"
        params = dict(params)
        task = {k: params.pop(k) for k in TASK_FIELDS if k in params}
        values = params.pop("parameters", {})
        for k in params:
            raise InputError(f"{where}.{k}", "unknown field; allowed fields: parameters (and the [task] table's)")
        if not isinstance(values, dict):
            raise InputError(f"{where}.parameters", f"got {values!r}; allowed: a table of the FMU's parameters")
        self.parameters = []
        for name, value in values.items():
            v = self.variables.get(name)
            if v is None or v.causality != "parameter":
                allowed = sorted(n for n, x in self.variables.items() if x.causality == "parameter")
                raise InputError(f"{where}.parameters.{name}", f"{self.path.name} has no such parameter; allowed: "
                                 f"{', '.join(allowed) or 'none'}")
            self.parameters.append((v, _checked_parameter(v, value, f"{where}.parameters.{name}")))
        self.blocks, passive = task_blocks(task, info.cylinders)
        self.active = tuple(c for c in info.cylinders if c not in passive)
        self.rows = {c: i for i, c in enumerate(info.cylinders)}
        self.active_rows = [self.rows[c] for c in self.active]
        offered = _offered(info.cylinders, self.active)
        wrong = [v.name for v in self.variables.values() if v.causality == "input" and v.name not in offered]
        if wrong:
            raise InputError("control.controller", f"{self.path.name} has input {wrong[0]!r}, which boomsim does not "
                             f"provide; allowed: sensors.<cylinder>.q_rad/.p_head_Pa/.p_rod_Pa, sensors.supply.p_Pa, "
                             f"reference.<joint>.q_rad/.qd_rad_s/.qdd_rad_s2 (joints: {', '.join(self.active)})")
        bad = [v.name for v in self.variables.values() if v.causality == "input" and v.type != "Real"]
        if bad:
            raise InputError("control.controller", f"{self.path.name}: input {bad[0]!r} is not a Real")
        spool = self.valve_blocks[0] == "four_way_spool"
        for c in self.active:
            need = [f"{c}.u_spool_V"] if spool else [f"{c}.u_v{k}_V" for k in range(1, 6)]
            missing = [n for n in need if n not in self.commands]
            if missing:
                raise InputError("control.controller", f"{self.path.name} has no output {missing[0]!r}; an active "
                                 f"joint needs {', '.join(need)}")
        # the sensor inputs, as indices into SensorReadings.values; the reference inputs, (row, derivative)
        n = len(info.cylinders)
        sensors = {}
        for i, c in enumerate(info.cylinders):
            sensors[f"sensors.{c}.q_rad"] = i
            sensors[f"sensors.{c}.p_head_Pa"] = n + i
            sensors[f"sensors.{c}.p_rod_Pa"] = 2 * n + i
        sensors["sensors.supply.p_Pa"] = 3 * n
        inputs = [v for v in self.variables.values() if v.causality == "input"]
        self.sensor_vr = [v.valueReference for v in inputs if v.name in sensors]
        self.sensor_at = np.array([sensors[v.name] for v in inputs if v.name in sensors], dtype=np.int64)
        ref_kind = {"q_rad": 0, "qd_rad_s": 1, "qdd_rad_s2": 2}
        self.ref_vr, self.ref_at = [], []
        for v in inputs:
            if v.name.startswith("reference."):
                _, joint, quantity = v.name.split(".", 2)
                self.ref_vr.append(v.valueReference)
                self.ref_at.append((self.rows[joint], ref_kind[quantity]))
        self.cmd_vr, self.cmd_at = [], []
        for name, (joint, col) in self.commands.items():
            if joint in self.active:
                self.cmd_vr.append(self.variables[name].valueReference)
                self.cmd_at.append((self.rows[joint], 0 if col == "spool" else col))
        extra = [v for v in self.variables.values() if v.causality == "output" and v.type == "Real"
                 and v.name not in self.commands]
        self.tele_vr = [v.valueReference for v in extra]
        self.telemetry_names = tuple(f"{c}.q_ref_rad" for c in self.active) + tuple(v.name for v in extra)
        self.telemetry_shown = self.telemetry_names
        self.dt = info.control_dt
        self.instance = None
        self._q0 = None
        self._tele = np.full(len(self.telemetry_names), np.nan)

    # ------------------------------------------------------------------------------------------ interface
    def reset(self, info: PlantInfo) -> None:
        fmpy = _fmpy()
        if self.key in _INSTANCES:
            fmu, self.log = _INSTANCES[self.key]
            self.instance = fmu
            self._call("reset", fmu.reset)
        else:
            folder = tempfile.mkdtemp(prefix="boomsim_fmu_ctrl_")
            atexit.register(shutil.rmtree, folder, True)
            self.log = FmuLog(fmpy)
            md = self.model
            fmu = fmpy.fmi2.FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(self.path), unzipdir=folder),
                                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="controller")
            self.instance = fmu
            self._call("instantiate", fmu.instantiate, callbacks=self.log.callbacks, loggingOn=True)
            _INSTANCES[self.key] = (fmu, self.log)
            from boomsim.fmi.unload import finalize_fmu_binaries_at_exit

            finalize_fmu_binaries_at_exit(folder)    # a pythonfmu binary's exit-time fault (boomsim.fmi.unload)
        self._call("setupExperiment", fmu.setupExperiment, startTime=0.0)
        self._call("enterInitializationMode", fmu.enterInitializationMode)
        for v, value in self.parameters:
            setter = {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean,
                      "String": fmu.setString, "Enumeration": fmu.setInteger}[v.type]
            self._call(f"set {v.name}", setter, [v.valueReference], [value])
        self._call("exitInitializationMode", fmu.exitInitializationMode)
        self._q0 = None
        self._ref = np.zeros(len(self.ref_vr))

    def step(self, t: float, sensors: SensorReadings, volts: np.ndarray) -> None:
        from controllers.arc_kernel import reference

        fmu = self.instance
        if self._q0 is None:
            self._q0 = sensors.q.copy()
        # each active joint's reference (q, qd, qdd) once: the FMU's reference inputs and the telemetry
        refs = {row: reference(self.blocks[row], self._q0[row], t) for row in self.active_rows}
        for k, (row, kind) in enumerate(self.ref_at):
            self._ref[k] = refs[row][kind]
        if self.sensor_vr:
            self._call("setReal", fmu.setReal, self.sensor_vr, sensors.values[self.sensor_at].tolist())
        if self.ref_vr:
            self._call("setReal", fmu.setReal, self.ref_vr, self._ref.tolist())
        self._call("doStep", fmu.doStep, currentCommunicationPoint=t, communicationStepSize=self.dt)
        out = self._call("getReal", fmu.getReal, self.cmd_vr)
        volts[:] = 0.0
        for (row, col), u in zip(self.cmd_at, out):
            volts[row, col] = u
        for k, row in enumerate(self.active_rows):
            self._tele[k] = refs[row][0]
        if self.tele_vr:
            self._tele[len(self.active):] = self._call("getReal", fmu.getReal, self.tele_vr)

    def telemetry(self, out: np.ndarray) -> None:
        out[:] = self._tele

    # ------------------------------------------------------------------------------------------ helpers
    def _call(self, what: str, fn, *args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except Exception as exc:
            why = self.log.last() if hasattr(self, "log") else ""
            # an FMU that failed is not called again, not even to free it: after a Python exception a
            # pythonfmu (0.7) FMU has released its objects already and would release them again
            _INSTANCES.pop(self.key, None)
            self.instance = None
            raise RuntimeError(f"{self.path.name}: {what} failed ({exc})" + (f": {why}" if why else "")) from None



def _offered(cylinders, active) -> set[str]:
    return {n for n, *_ in sensor_variables(cylinders)} | {n for n, *_ in reference_variables(active)}


def _checked_parameter(v, value, where: str):
    if v.type == "Real":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(where, f"got {value!r}; allowed: a number")
        lo = float(v.min) if v.min is not None else -np.inf
        hi = float(v.max) if v.max is not None else np.inf
        if not lo <= value <= hi:
            raise InputError(where, f"got {value!r}; allowed: a number in [{lo:g}, {hi:g}]"
                             + (f" {v.unit}" if v.unit else ""))
        return float(value)
    if v.type in ("Integer", "Enumeration"):
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(where, f"got {value!r}; allowed: a whole number")
        return value
    if v.type == "Boolean":
        if not isinstance(value, bool):
            raise InputError(where, f"got {value!r}; allowed: true or false")
        return value
    if not isinstance(value, str):
        raise InputError(where, f"got {value!r}; allowed: a string")
    return value
