"""boomsim as a Gymnasium environment (the `rl` extra: `pip install boomsim[rl]`).

    import gymnasium as gym, boomsim.envs
    env = gym.make("BoomSim-v0", scenario="scenarios/paper_boom_50lb.toml")
    obs, info = env.reset(seed=3)

`BoomSimEnv` (in `boomsim.envs.arm`) documents the observation, action, reward and episode ends;
`RecordEpisodes` keeps chosen episodes' files; `controllers.policy.ControllerPolicy` runs any boomsim
controller (the paper's ARC) as a policy on the same environment.
"""

try:
    import gymnasium
except ImportError as exc:            # one line that says what to install, not a traceback into gymnasium
    raise ImportError("boomsim.envs needs gymnasium: pip install 'boomsim[rl]'") from exc

from boomsim.envs.arm import BoomSimEnv, RecordEpisodes

if "BoomSim-v0" not in gymnasium.registry:
    gymnasium.register(id="BoomSim-v0", entry_point="boomsim.envs.arm:BoomSimEnv",
                       disable_env_checker=False, order_enforce=True)

__all__ = ["BoomSimEnv", "RecordEpisodes"]
