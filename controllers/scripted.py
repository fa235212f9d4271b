"""Open-loop controllers: scripted cartridge commands (exercise the plant without feedback).

Scenario table `[control.scripted]`:

    interpolation = "hold"        # "hold" (piecewise constant) or "linear" between points
    boom = [ { t = 0.0, volts = [0, 0, 0, 0, 0] },
             { t = 1.0, volts = [0, 6, 0, 0, 6] } ]   # valve 1..5 [V] from t [s] on

A cylinder not listed keeps all five cartridges closed (0 V).
"""

from __future__ import annotations

import numpy as np

from boomsim.errors import InputError
from controllers.base import PlantInfo, SensorReadings


class ScriptedValves:
    """Piecewise-constant or piecewise-linear cartridge commands from a table (module doc)."""

    name = "scripted"
    telemetry_names: tuple[str, ...] = ()

    def __init__(self, params: dict, info: PlantInfo):
        params = dict(params)
        self.interpolation = params.pop("interpolation", "hold")
        if self.interpolation not in ("hold", "linear"):
            raise InputError("control.scripted.interpolation",
                             f"got {self.interpolation!r}; allowed: one of 'hold', 'linear'")
        n = len(info.cylinders)
        self._schedules = []
        for key in params:
            if key not in info.cylinders:
                raise InputError(f"control.scripted.{key}",
                                 f"unknown field; allowed: interpolation, {', '.join(info.cylinders)}")
        for i, name in enumerate(info.cylinders):
            points = params.get(name, [{"t": 0.0, "volts": [0.0] * 5}])
            where = f"control.scripted.{name}"
            if not isinstance(points, list) or not points:
                raise InputError(where, "expected a list of { t = s, volts = [5 numbers] }")
            times, volts = [], []
            for k, pt in enumerate(points):
                w = f"{where}[{k}]"
                if not isinstance(pt, dict) or set(pt) != {"t", "volts"}:
                    raise InputError(w, "expected { t = s, volts = [v1, v2, v3, v4, v5] }")
                t = pt["t"]
                if isinstance(t, bool) or not isinstance(t, (int, float)) or t < 0 or (times and t <= times[-1]):
                    raise InputError(f"{w}.t", f"got {t!r}; allowed: a number >= 0 s, increasing")
                v = pt["volts"]
                if not isinstance(v, list) or len(v) != 5:
                    raise InputError(f"{w}.volts", f"got {v!r}; allowed: a list of 5 voltages")
                for c, x in enumerate(v):
                    hi = float(info.command_max[i, c])
                    if isinstance(x, bool) or not isinstance(x, (int, float)) or not 0.0 <= x <= hi:
                        raise InputError(f"{w}.volts[{c}]", f"got {x!r}; allowed: a number in [0, {hi:g}] V")
                times.append(float(t))
                volts.append([float(x) for x in v])
            self._schedules.append((np.array(times), np.array(volts)))
        self._n = n
        self._cursor = np.zeros(n, dtype=int)

    def reset(self, info: PlantInfo) -> None:
        self._cursor[:] = 0

    def step(self, t: float, sensors: SensorReadings, volts: np.ndarray) -> None:
        for i, (times, table) in enumerate(self._schedules):
            k = self._cursor[i]
            while k + 1 < len(times) and times[k + 1] <= t:
                k += 1
            self._cursor[i] = k
            if t < times[0]:
                volts[i, :] = 0.0
            elif self.interpolation == "linear" and k + 1 < len(times):
                a = (t - times[k]) / (times[k + 1] - times[k])
                volts[i, :] = (1.0 - a) * table[k] + a * table[k + 1]
            else:
                volts[i, :] = table[k]

    def telemetry(self, out: np.ndarray) -> None:
        pass


class ConstantValves:
    """Fixed cartridge commands (the bench's fixed orifices): params = {"volts": (N, 5) array}."""

    name = "constant"
    telemetry_names: tuple[str, ...] = ()

    def __init__(self, params: dict, info: PlantInfo):
        self._volts = np.asarray(params["volts"], dtype=float).reshape(len(info.cylinders), 5)

    def reset(self, info: PlantInfo) -> None:
        pass

    def step(self, t: float, sensors: SensorReadings, volts: np.ndarray) -> None:
        volts[:, :] = self._volts

    def telemetry(self, out: np.ndarray) -> None:
        pass
