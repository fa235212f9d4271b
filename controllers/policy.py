"""Any boomsim controller as a policy of the Gymnasium environment (`boomsim.envs`).

    env = gym.make("BoomSim-v0", scenario=path, action="volts", action_repeat=1)
    obs, info = env.reset(seed=1)
    policy = ControllerPolicy.from_scenario(env, "pv-arc")       # or ControllerPolicy(env, controller)
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))

The controller is built the way `boomsim run` builds it (the env's `PlantInfo`: the nominal model only, and
the scenario's [task] and [control.<name>] tables) and stepped at every control sample on the observation's
sensor readings (its first 3N + 1 entries and t), so it needs `action="volts"` and `action_repeat=1`. It then
commands exactly what it commands under `boomsim run`: the test of that equivalence is what shows that the
environment is the plant, not a copy (tests/test_envs.py).
"""

from __future__ import annotations

import numpy as np

import controllers
from controllers.base import SensorReadings


class ControllerPolicy:
    """obs -> action of a boomsim controller (module doc)."""

    def __init__(self, env, controller):
        base = env.unwrapped
        if base.action_kind != "volts" or base.action_repeat != 1:
            raise ValueError("a controller policy needs the environment's action='volts' and action_repeat=1 "
                             f"(got {base.action_kind!r}, {base.action_repeat})")
        self.controller = controller
        n = len(base.cylinders)
        self.sensors = SensorReadings(n)
        self.volts = np.zeros((n, 5))
        self.rows = np.array([base.cylinders.index(c) for c in base.active])
        self.tele = np.zeros(len(getattr(controller, "telemetry_names", ())))
        self._t = base.obs_slices["t"].start
        if base.policy_name == "policy":            # unnamed: the episodes' summaries name the controller
            base.policy_name = getattr(controller, "name", type(controller).__name__)
        controller.reset(base.plant_info)

    @classmethod
    def from_scenario(cls, env, name: str | None = None) -> "ControllerPolicy":
        """The controller `name` (default: the scenario's own) with the scenario's tables, for this episode."""
        s = env.unwrapped.sim.scenario
        name = name or s.controller
        params = s.controller_params if name == s.controller else {}
        return cls(env, controllers.make(name, params, env.unwrapped.plant_info, s.task))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        n3 = self.sensors.values.size
        self.sensors.values[:] = obs[:n3]
        self.sensors.t = float(obs[self._t])
        self.controller.step(self.sensors.t, self.sensors, self.volts)
        if self.tele.size:
            self.controller.telemetry(self.tele)
        return self.volts[self.rows].copy()
