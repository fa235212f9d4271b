"""A controller in one file: proportional meter-in / meter-out on the programmable valve, in plain Python.

Run it on the paper's cycle (from the repository root):

    uv run boomsim run scenarios/paper_boom_50lb.toml --set 'control.controller="docs/examples/p_controller.py:ProportionalValves"'

It follows the scenario's [task] trajectory and, on each active joint, opens supply -> head with rod -> tank
(valves 2 and 5) to extend and supply -> rod with head -> tank (valves 4 and 1) to retract, by an amount
proportional to the position error, past the cartridges' deadband. It knows only what a `PlantInfo` gives:
names, the control period and the nominal (datasheet) valve data.
"""

from __future__ import annotations

import numpy as np

from controllers.arc_kernel import J_ACTIVE, reference
from controllers.task import TASK_FIELDS, task_blocks

EXTEND = (1, 4)     # valve 2 supply -> head, valve 5 rod -> tank (0-based columns of the (N, 5) command array)
RETRACT = (3, 0)    # valve 4 supply -> rod, valve 1 head -> tank


class ProportionalValves:
    name = "proportional"                  # the run's folder and label in figures
    uses_task = True                       # give me the scenario's [task] table (trajectory, passive joints)
    task_fields = TASK_FIELDS
    telemetry_names = ("boom.q_ref_rad",)  # recorded as ctrl.boom.q_ref_rad

    def __init__(self, params: dict, info):
        """`params`: the scenario's [control.proportional] table merged with its [task] table."""
        self.gain = float(params.get("gain", 100.0))                    # V per rad of error
        self.cylinders = info.cylinders
        self.blocks, _ = task_blocks({k: params[k] for k in TASK_FIELDS if k in params}, info.cylinders)
        valves = info.nominal.valves
        self.deadband = np.array([[v.deadband for v in valves[c]] for c in info.cylinders])
        self.command_max = info.command_max
        self.q0 = None
        self.q_ref = np.zeros(len(info.cylinders))

    def reset(self, info) -> None:
        self.q0 = None

    def step(self, t: float, sensors, volts: np.ndarray) -> None:
        if self.q0 is None:
            self.q0 = sensors.q.copy()                                  # the reference starts where the arm is
        volts[:] = 0.0
        for i in range(len(self.cylinders)):
            if self.blocks[i, J_ACTIVE] == 0.0:
                continue                                                # passive: all five shut
            self.q_ref[i] = reference(self.blocks[i], self.q0[i], t)[0]
            u = self.gain * (self.q_ref[i] - sensors.q[i])
            for c in (EXTEND if u > 0.0 else RETRACT):
                volts[i, c] = min(self.deadband[i, c] + abs(u), self.command_max[i, c]) if abs(u) > 0.02 else 0.0

    def telemetry(self, out: np.ndarray) -> None:
        out[0] = self.q_ref[self.cylinders.index("boom")]
