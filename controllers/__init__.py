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
    joints) merged under its own parameters; for any other, a non-empty [task] is an error."""
    if name in REGISTRY:
        cls = REGISTRY[name]
    elif ":" in name:
        module, _, attr = name.partition(":")
        try:
            cls = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise InputError("control.controller", f"cannot import {name!r}: {exc}") from None
    else:
        raise InputError("control.controller",
                         f"got {name!r}; allowed: one of {', '.join(sorted(REGISTRY))} or 'module:Class'")
    if getattr(cls, "uses_task", False):
        params = {**(task or {}), **params}
    elif task:
        raise InputError("task", f"the {name!r} controller takes no [task] table")
    return cls(params, info)


__all__ = ["Controller", "PlantInfo", "SensorReadings", "REGISTRY", "make"]
