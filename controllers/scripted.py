"""Open-loop controllers: scripted cartridge commands (exercise the plant without feedback).

Scenario table `[control.scripted]`:

    interpolation = "hold"        # "hold" (piecewise constant) or "linear" between points
    boom = [ { t = 0.0, volts = [0, 0, 0, 0, 0] },
             { t = 1.0, volts = [0, 6, 0, 0, 6] } ]   # valve 1..5 [V] from t [s] on

A cylinder not listed keeps all five cartridges closed (0 V).
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray, njit

from boomsim.errors import InputError
from controllers.base import Kernel, PlantInfo, SensorReadings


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
                if (isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t < 0
                        or (times and t <= times[-1])):
                    raise InputError(f"{w}.t", f"got {t!r}; allowed: a number >= 0 s, increasing")
                v = pt["volts"]
                if not isinstance(v, list) or len(v) != 5:
                    raise InputError(f"{w}.volts", f"got {v!r}; allowed: a list of 5 voltages")
                check_volts(v, info.command_max[i], f"{w}.volts")
                times.append(float(t))
                volts.append([float(x) for x in v])
            self._schedules.append((np.array(times), np.array(volts)))
        # compiled form (controllers.base): flat params [n, k_max, linear, counts (n), times (n k_max),
        # table (n k_max 5)], state = one cursor per cylinder
        k_max = max(len(times) for times, _ in self._schedules)
        times = np.full((n, k_max), np.inf)
        table = np.zeros((n, k_max, 5))
        counts = np.zeros(n)
        for i, (tt, vv) in enumerate(self._schedules):
            times[i, :len(tt)], table[i, :len(tt)], counts[i] = tt, vv, len(tt)
        self.kernel_params = np.concatenate([[n, k_max, float(self.interpolation == "linear")], counts,
                                             times.ravel(), table.ravel()])
        self.kernel_state = np.zeros(n)
        self.kernel = SCRIPTED_KERNEL

    def reset(self, info: PlantInfo) -> None:
        self.kernel_state[:] = 0.0

    def step(self, t: float, sensors: SensorReadings, volts: np.ndarray) -> None:
        self.kernel(t, sensors.values, self.kernel_state, self.kernel_params, volts, np.zeros(0))

    def telemetry(self, out: np.ndarray) -> None:
        pass


@njit(cache=True)
def scripted_step(t, cursor, params, volts):
    """Schedule lookup: advance each cylinder's cursor to the last point at or before t."""
    n, k_max, linear = int(params[0]), int(params[1]), params[2] > 0.0
    counts = params[3:3 + n]
    times = params[3 + n:3 + n + n * k_max].reshape(n, k_max)
    table = params[3 + n + n * k_max:].reshape(n, k_max, 5)
    for i in range(n):
        k = int(cursor[i])
        while k + 1 < counts[i] and times[i, k + 1] <= t:
            k += 1
        cursor[i] = k
        # element by element: an array's slice assignment compiles a shape check with its message
        if t < times[i, 0]:
            for c in range(volts.shape[1]):
                volts[i, c] = 0.0
        elif linear and k + 1 < counts[i]:
            a = (t - times[i, k]) / (times[i, k + 1] - times[i, k])
            for c in range(volts.shape[1]):
                volts[i, c] = (1.0 - a) * table[i, k, c] + a * table[i, k + 1, c]
        else:
            for c in range(volts.shape[1]):
                volts[i, c] = table[i, k, c]


def _scripted_kernel(t, sensors, ns, state, nst, params, npar, volts, nv, tele, nt):
    scripted_step(t, carray(state, (nst,)), carray(params, (npar,)), carray(volts, (nv // 5, 5)))


SCRIPTED_KERNEL = Kernel(source=_scripted_kernel)   # compiled when a run first uses it


def check_volts(v, command_max, where: str) -> None:
    """Five cartridge commands, each a number in [0, command_max] V."""
    if not isinstance(v, (list, tuple)) or len(v) != 5:
        raise InputError(where, f"got {v!r}; allowed: a list of 5 voltages")
    for c, x in enumerate(v):
        hi = float(command_max[c])
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not 0.0 <= x <= hi:
            raise InputError(f"{where}[{c}]", f"got {x!r}; allowed: a number in [0, {hi:g}] V")


class ConstantValves:
    """Fixed cartridge commands: params = {"volts": [[v1..v5] per cylinder]} (the bench's fixed orifices;
    on the arm: [control.constant] volts = [[0, 0, 0, 0, 0], [...], [...]], swing, boom, stick)."""

    name = "constant"
    telemetry_names: tuple[str, ...] = ()

    def __init__(self, params: dict, info: PlantInfo):
        n = len(info.cylinders)
        for key in params:
            if key != "volts":
                raise InputError(f"control.constant.{key}", "unknown field; allowed fields: volts")
        volts = params.get("volts")
        if not isinstance(volts, (list, tuple)) or len(volts) != n:
            raise InputError("control.constant.volts", f"got {volts!r}; required: a list of {n} lists of 5 "
                             f"voltages, one per cylinder ({', '.join(info.cylinders)})")
        for i, row in enumerate(volts):
            check_volts(row, info.command_max[i], f"control.constant.volts[{i}]")
        self.kernel_params = np.asarray(volts, dtype=float).ravel().copy()
        self.kernel_state = np.zeros(0)
        self.kernel = CONSTANT_KERNEL

    def reset(self, info: PlantInfo) -> None:
        pass

    def step(self, t: float, sensors: SensorReadings, volts: np.ndarray) -> None:
        volts[:, :] = self.kernel_params.reshape(volts.shape)

    def telemetry(self, out: np.ndarray) -> None:
        pass


def _constant_kernel(t, sensors, ns, state, nst, params, npar, volts, nv, tele, nt):
    out, values = carray(volts, (nv,)), carray(params, (npar,))
    for k in range(nv):              # element by element: a slice assignment compiles a shape check
        out[k] = values[k]


CONSTANT_KERNEL = Kernel(source=_constant_kernel)   # compiled when a run first uses it
