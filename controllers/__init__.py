"""boomsim's controllers: the programmable-valve ARC stack and the baselines, behind one interface.

See `controllers.base` for the interface. `make(name, params, info)` builds a controller from the registry,
from an import path "package.module:ClassName", from a file "path/to/file.py:ClassName" (a user's own
controller sits beside ours that way) or from a co-simulation FMU "fmu:path/to/controller.fmu"
(`controllers.fmu`).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path

from boomsim.errors import ControllerExit, InputError, describe
from controllers.base import Controller, PlantInfo, SensorReadings
from controllers.arc import ArcController, FourWayArc, Pid
from controllers.scripted import ConstantValves, ScriptedValves

REGISTRY: dict[str, type] = {
    "scripted": ScriptedValves,
    "constant": ConstantValves,
    "pv-arc": ArcController,
    "4way-arc": FourWayArc,
    "pid": Pid,
}


def make(name: str, params: dict, info: PlantInfo, task: dict | None = None) -> Controller:
    """Build the controller called `name` (registry key or "module:Class") with its scenario table.

    A controller class with `uses_task = True` also receives the scenario's [task] table (trajectory, held
    joints) merged under its own parameters, and names the fields it reads in `task_fields`; for any other,
    a non-empty [task] is an error. Whatever goes wrong importing or building a user's controller is one
    InputError naming `control.controller` (the CLI's exit 2), never a traceback."""
    cls = _resolve(name)
    missing = [m for m in ("reset", "step") + (("telemetry",) if getattr(cls, "telemetry_names", ()) else ())
               if not callable(getattr(cls, m, None))]
    if missing:
        raise InputError("control.controller", f"{name!r} has no {' or '.join(f'{m}()' for m in missing)}; a "
                         "controller needs reset(info), step(t, sensors, volts) and, with telemetry_names, "
                         "telemetry(out) (docs/controllers.md)")
    if not isinstance(params, dict):
        raise InputError(f"control.{name}", f"expected a table of the controller's parameters, got {params!r}")
    if getattr(cls, "uses_task", False):
        fields = getattr(cls, "task_fields", None)
        for key in (task or {}):
            if fields is not None and key not in fields:
                raise InputError(f"task.{key}", f"unknown field; allowed fields: {', '.join(fields)}")
            if key in params:
                raise InputError(f"control.{name}.{key}", "set in [task]; give it once")
        params = {**(task or {}), **params}
    elif task:
        raise InputError("task", f"the {name!r} controller takes no [task] table; a controller that follows the "
                         "scenario's trajectory declares it with the class attribute uses_task = True "
                         "(docs/controllers.md)")
    try:
        return cls(params, info)
    except InputError:
        raise
    except (Exception, SystemExit, ControllerExit) as exc:      # a user's constructor: its own words, one line
        raise InputError("control.controller", f"{name!r} could not be built: {describe(exc)}") from None


def controller_class(name: str) -> type:
    """The class a scenario's `control.controller` names (registry key or "module:Class"); InputError if none."""
    return _resolve(name)


def is_file_path(module: str) -> bool:
    """A controller's module given as a file ("my_controller.py", "lab/ctl.py") rather than an import path."""
    return module.endswith(".py") or "/" in module or "\\" in module


def module_file(module: str) -> Path | None:
    """The source file of a user's controller module (a file path, or an import path found on sys.path or in
    the working directory), or None."""
    if is_file_path(module):
        path = Path(module).expanduser()
        return path.resolve() if path.is_file() else None
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError):
        spec = None
    if spec is None and (Path.cwd() / (module.replace(".", "/") + ".py")).is_file():
        return Path.cwd() / (module.replace(".", "/") + ".py")
    return Path(spec.origin) if spec is not None and spec.origin and Path(spec.origin).is_file() else None


def _import(module: str):
    """Import a user's controller module by file path, or by import path (where that finds nothing, the
    working directory is searched as well, as `python -m` would)."""
    if is_file_path(module):
        path = Path(module).expanduser()
        if not path.is_file():
            raise FileNotFoundError(f"no such file: {path}")
        key = "boomsim_user_controller_" + hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:12]
        if key in sys.modules:
            return sys.modules[key]
        spec = importlib.util.spec_from_file_location(key, path.resolve())
        mod = importlib.util.module_from_spec(spec)
        sys.modules[key] = mod
        try:
            spec.loader.exec_module(mod)
        except BaseException:
            del sys.modules[key]
            raise
        return mod
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        here = str(Path.cwd())
        if exc.name != module.split(".")[0] or here in sys.path:
            raise
        sys.path.append(here)          # a module in the working directory, as `python -m` would find it
        return importlib.import_module(module)


#: the users' controller modules imported by this process (import path or file -> its file): their code ran
USER_MODULES: dict[str, str] = {}


def _resolve(name: str) -> type:
    if name in REGISTRY:
        return REGISTRY[name]
    if name.startswith("fmu:"):                 # a co-simulation FMU (controllers.fmu)
        from controllers.fmu import fmu_controller_class
        return fmu_controller_class(name[len("fmu:"):])
    module, sep, attr = name.rpartition(":")
    if not sep or not module.strip() or not attr.strip():
        raise InputError("control.controller",
                         f"got {name!r}; allowed: one of {', '.join(sorted(REGISTRY))}, 'package.module:Class' "
                         "or 'path/to/file.py:Class'")
    try:
        mod = obj = _import(module.strip())
        USER_MODULES[module.strip()] = getattr(mod, "__file__", None) or module.strip()
    except (Exception, SystemExit, ControllerExit) as exc:      # ImportError, SyntaxError, sys.exit(), os._exit
        # (ControllerExit: the engine holds os._exit while it imports and builds a user's controller)
        raise InputError("control.controller", f"cannot import {module.strip()!r}: {describe(exc)}") from None
    for part in attr.strip().split("."):
        if not hasattr(obj, part):
            raise InputError("control.controller", f"cannot import {name!r}: {module.strip()!r} has no {part!r}")
        obj = getattr(obj, part)
    if not isinstance(obj, type):
        raise InputError("control.controller", f"got {name!r}: a {type(obj).__name__}, not a controller class")
    return obj


__all__ = ["Controller", "PlantInfo", "SensorReadings", "REGISTRY", "make", "controller_class"]
