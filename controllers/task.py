"""The scenario's `[task]` table: each joint's reference trajectory, the passive joints, the period.

Parsed once here, into the per-joint parameter blocks of `controllers.arc_kernel` (J_ACTIVE, J_NSEG, J_SEG,
J_PERIOD), so that the ARC stack and anything else that follows the same reference (the Gymnasium
environment's observation, `boomsim.envs`) evaluate one function, `arc_kernel.reference`.

    [task]
    trajectory.boom = [ { t0 = 0.5, t1 = 3.5, q = 0.5 },     # quintic move to q [rad] between t0 and t1 [s]
                        { t0 = 5.5, t1 = 8.5, q = -0.2 } ]   # a joint without one holds its initial angle
    passive = ["swing"]                                       # joints left with all valves shut
    period = 20.0                                             # optional: the moves repeat every 20 s
"""

from __future__ import annotations

import numpy as np

from boomsim.errors import InputError
from controllers.arc_kernel import J_ACTIVE, J_NSEG, J_PERIOD, J_SEG, J_SIZE, MAX_SEG

#: the fields of [task]
TASK_FIELDS = ("trajectory", "passive", "period")


def number(value, lo, hi, where, unit):
    """A number in [lo, hi], or a one-line InputError naming `where`."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
        raise InputError(where, f"got {value!r}; allowed: a number in [{lo:g}, {hi:g}] {unit}".rstrip())
    return float(value)


def task_blocks(task: dict, cylinders: tuple[str, ...]) -> tuple[np.ndarray, tuple[str, ...]]:
    """The task's (N, J_SIZE) blocks, with J_ACTIVE, J_NSEG, J_SEG (t0 [s], t1 [s], q1 [rad]) and J_PERIOD
    [s] set and every other entry 0, and the passive joints. Fields are checked (InputError)."""
    traj = task.get("trajectory", {})
    if not isinstance(traj, dict):
        raise InputError("task.trajectory", "expected a table of joint = [ {t0, t1, q}, ... ]")
    for key in traj:
        if key not in cylinders:
            raise InputError(f"task.trajectory.{key}", f"unknown joint; allowed: {', '.join(cylinders)}")
    passive = task.get("passive", [])
    if not isinstance(passive, list) or any(not isinstance(p, str) or p not in cylinders for p in passive):
        raise InputError("task.passive", f"got {passive!r}; allowed: a list of {', '.join(cylinders)}")
    period = number(task.get("period", 0.0), 0.0, 1e6, "task.period", "s (0: the trajectory runs once)")
    blocks = np.zeros((len(cylinders), J_SIZE))
    for i, joint in enumerate(cylinders):
        jp = blocks[i]
        jp[J_ACTIVE] = 0.0 if joint in passive else 1.0
        segments = traj.get(joint, [])
        if not isinstance(segments, list) or len(segments) > MAX_SEG:
            raise InputError(f"task.trajectory.{joint}", f"expected a list of at most {MAX_SEG} segments")
        t_last = 0.0
        for k, seg in enumerate(segments):
            w = f"task.trajectory.{joint}[{k}]"
            if not isinstance(seg, dict) or set(seg) != {"t0", "t1", "q"}:
                raise InputError(w, "expected { t0 = s, t1 = s, q = rad }")
            t0 = number(seg["t0"], t_last, 1e6, f"{w}.t0", "s (not before the previous segment's end)")
            t1 = number(seg["t1"], t0 + 1e-3, 1e6, f"{w}.t1", "s (after t0)")
            q1 = number(seg["q"], -6.3, 6.3, f"{w}.q", "rad")
            jp[J_SEG + 3 * k:J_SEG + 3 * k + 3] = (t0, t1, q1)
            t_last = t1
        jp[J_NSEG] = len(segments)
        if period and segments and t_last > period:
            raise InputError("task.period", f"got {period:g} s; allowed: 0 or at least the {joint} trajectory's "
                             f"end, {t_last:g} s")
        jp[J_PERIOD] = period
    return blocks, tuple(passive)
