"""boomsim's controllers: the programmable-valve ARC stack and the baselines, behind one interface.

See `controllers.base` for the interface. `make(name, params, info)` builds a controller from the registry
or from an import path "package.module:ClassName" (a user's own controller sits beside ours that way).
"""

from __future__ import annotations

import importlib

from boomsim.errors import InputError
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
        raise InputError("task", f"the {name!r} controller takes no [task] table")
    try:
        return cls(params, info)
    except InputError:
        raise
    except Exception as exc:      # a user's constructor: its own words, on one line
        raise InputError("control.controller", f"{name!r} could not be built: "
                         f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}") from None


def controller_class(name: str) -> type:
    """The class a scenario's `control.controller` names (registry key or "module:Class"); InputError if none."""
    return _resolve(name)


def _resolve(name: str) -> type:
    if name in REGISTRY:
        return REGISTRY[name]
    module, sep, attr = name.partition(":")
    if not sep or not module.strip() or not attr.strip():
        raise InputError("control.controller",
                         f"got {name!r}; allowed: one of {', '.join(sorted(REGISTRY))} or 'package.module:Class'")
    try:
        obj = importlib.import_module(module.strip())
    except Exception as exc:      # ImportError, SyntaxError or whatever the module raised on import
        msg = str(exc).splitlines()[0] if str(exc) else ""
        raise InputError("control.controller", f"cannot import {module.strip()!r}: {type(exc).__name__}: {msg}") from None
    for part in attr.strip().split("."):
        if not hasattr(obj, part):
            raise InputError("control.controller", f"cannot import {name!r}: {module.strip()!r} has no {part!r}")
        obj = getattr(obj, part)
    if not isinstance(obj, type):
        raise InputError("control.controller", f"got {name!r}: a {type(obj).__name__}, not a controller class")
    return obj


__all__ = ["Controller", "PlantInfo", "SensorReadings", "REGISTRY", "make", "controller_class"]
