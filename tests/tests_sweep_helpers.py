"""A user's controller that fails inside step(), for the sweep's failure rows (tests/test_sweep.py)."""

import numpy as np


class RaisingController:
    name = "raising"
    uses_task = True                # runs on the paper scenario, which has a [task] table
    telemetry_names = ()

    def __init__(self, params, info):
        self.n = len(info.cylinders)

    def reset(self, info):
        pass

    def step(self, t, sensors, volts):
        if t >= 0.2:
            raise RuntimeError("valve driver fault")
        volts[:] = 0.0

    def telemetry(self, out: np.ndarray) -> None:
        pass
