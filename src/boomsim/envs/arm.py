"""`BoomSim-v0`: a boomsim arm scenario as a Gymnasium environment.

The environment is the co-simulation of `boomsim run` (MuJoCo, the hydraulic network, the sensors, the same
compiled loop, `cosim.Episode`) with a held action in the controller's place (`boomsim.held`). One
`step` holds the action for `action_repeat` control samples and is one call into compiled code.

Observation (float64 `Box`, named slices in `env.unwrapped.obs_slices`), only what the rig's computer has:

    q          (N,) encoder angles [rad], every cylinder in the scenario's order (swing, boom, stick)
    p_head     (N,) head pressures [Pa, absolute]          with the scenario's noise and quantisation
    p_rod      (N,) rod-end pressures [Pa, absolute]
    p_supply   (1,) supply pressure [Pa, absolute]
    t          (1,) time of this sample [s]
    reference  (n_active * preview,) each active joint's reference angle [rad] at t, t + T, ..., where T is
               the step period (action_repeat / control_rate); the reference is the scenario's [task]
               (`controllers.task`), started from the first encoder reading, as the ARC's is

The first 3N + 1 entries are the `SensorReadings.values` a boomsim controller receives. Pressures are in Pa:
wrap with `gymnasium.wrappers.NormalizeObservation` (or scale yourself) for a neural network.

Action: `action=` "valves" (default, [-1, 1] per cartridge), "valves01", "volts" or "flows", per active joint
(`boomsim.held` has the exact maps). Passive joints keep their valves shut.

Reward per step, with `energy=` "cp" (constant-pressure supply, (p_s - p_t) Q_pump) or "ls" (load-sensing,
(p_LS + margin - p_t) Q_valves):

    r = -error_weight * T * sum_j |q_j - q_ref_j|  -  energy_weight * E_step

q_j is the plant's true angle at the end of the step (as the summary's errors are; the observation stays
sensors only), T [s] the step period and E_step [J] the supply energy drawn during the step, so an episode's
return, -(error_weight * integral of the error + energy_weight * energy), does not depend on action_repeat.
Defaults: error_weight = 1e4 1/(rad s), energy_weight = 0.01 1/J; pv-arc on the paper cycle returns about
-46 (error) - 22 (energy), see `python -m boomsim.envs.demo`.
`info` has "error_rad" (per active joint), "energy_J" (the step's), "energy_cp_J" and "energy_ls_J"
(cumulative), "t"; the last step's `info` also has the episode's "summary", the same `summary.json` as
`boomsim run` writes.

terminated: the run diverged (a NaN state, pressure past `fluid.divergence_pressure`) or, with
`terminate_at_end_stop`, a cylinder ran past its stroke (a hard end-stop hit). An action that is not
finite is refused (InputError "action"); a finite one out of range is clipped. truncated: the scenario's
`run.duration` was reached.

reset(seed=s) is deterministic: the episode's `run.seed` (sensor noise) is s, so the env with the scenario's
own seed is exactly `boomsim run`. Without a seed, the first reset uses the scenario's `run.seed` and later
ones draw from the env's generator. options: {"overrides": {dotted key: value}} changes the scenario for this
episode; {"randomize": False} skips the draw from `uncertainty` (a sweep file whose axes describe the plant
variation, e.g. sweeps/plant_uncertainty.toml: every reset draws a new plant from it).

To keep an episode's files (signals.parquet, summary.json, recording.rrd), wrap the env in
`boomsim.envs.RecordEpisodes`.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from boomsim.cosim import Simulation
from boomsim.held import ACTION_KINDS, ACTION_WIDTH, HeldAction, action_offset, observe
from boomsim.errors import InputError
from boomsim.hydraulics.network import ES_LS, ES_PUMP, O_X
from boomsim.scenario import read_toml, scenario_from_table, set_value

ENERGY_KINDS = {"cp": ES_PUMP, "ls": ES_LS}


#: reference samples per active joint in an observation (each one T ahead of the last)
MAX_PREVIEW = 1000


class BoomSimEnv(gym.Env):
    """The arm of a boomsim scenario file as a Gymnasium environment (module doc)."""

    metadata = {"render_modes": []}

    def __init__(self, scenario: str | Path, overrides: dict[str, Any] | None = None, action: str = "valves",
                 action_repeat: int | None = None, preview: int = 5, energy: str = "cp",
                 error_weight: float = 1.0e4, energy_weight: float = 0.01, uncertainty: str | Path | None = None,
                 terminate_at_end_stop: bool = True, flow_deadzone: float = 0.0, policy_name: str = "policy"):
        self.source = Path(scenario)
        self._raw = read_toml(self.source, "scenario")
        for key, value in (overrides or {}).items():
            set_value(self._raw, key, value, f"overrides[{key!r}]")
        base = self._scenario(self._raw)
        if base.kind != "arm":
            raise InputError("kind", f"got {base.kind!r}; the environment drives the arm (kind = \"arm\")")
        if action not in ACTION_KINDS:
            raise InputError("action", f"got {action!r}; allowed: {', '.join(ACTION_KINDS)}")
        if energy not in ENERGY_KINDS:
            raise InputError("energy", f"got {energy!r}; allowed: {', '.join(ENERGY_KINDS)}")
        for name, value, lo, hi in (("preview", preview, 1, MAX_PREVIEW), ("action_repeat", action_repeat, 1, 10**6)):
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi):
                raise InputError(name, f"got {value!r}; allowed: a whole number from {lo} to {hi}")
        for name, value in (("error_weight", error_weight), ("energy_weight", energy_weight),
                            ("flow_deadzone", flow_deadzone)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value < float("inf"):
                raise InputError(name, f"got {value!r}; allowed: a number >= 0")
        self.base = base
        self.cylinders = base.cylinder_names
        self.action_kind = action
        # default: 10 ms of control samples per step (one sample at a control rate below 100 Hz)
        self.action_repeat = action_repeat or max(1, int(round(0.01 * base.run.control_rate)))
        self.preview = preview
        self.energy_index = ENERGY_KINDS[energy]
        self.error_weight, self.energy_weight = float(error_weight), float(energy_weight)
        self.terminate_at_end_stop = terminate_at_end_stop
        self.flow_deadzone = float(flow_deadzone)
        self.policy_name = policy_name
        self.uncertainty = None
        if uncertainty is not None:
            from boomsim.sweep import UncertaintySet
            self.uncertainty = UncertaintySet.load(uncertainty)
        held = self._held(base)
        self.active = held.active
        n, na = len(self.cylinders), len(held.active)
        width = 3 if action == "flows" else 5
        if action == "volts":
            cmax = np.array([[v.command_max for v in base.hydraulics.valves[c]] for c in held.active])
            self.action_space = gym.spaces.Box(0.0, cmax.reshape(na, 5), dtype=np.float64)
        else:
            self.action_space = gym.spaces.Box(0.0 if action == "valves01" else -1.0, 1.0, shape=(na, width),
                                               dtype=np.float64)
        self._action_width = width
        n_obs = 3 * n + 2 + na * preview
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(n_obs,), dtype=np.float64)
        self.obs_slices = {"q": slice(0, n), "p_head": slice(n, 2 * n), "p_rod": slice(2 * n, 3 * n),
                           "p_supply": slice(3 * n, 3 * n + 1), "t": slice(3 * n + 1, 3 * n + 2),
                           "reference": slice(3 * n + 2, n_obs)}
        self.sim: Simulation | None = None
        self.episode = None
        self.result = None                      # the last finished episode's RunResult (summary, no rows)
        self._record_next: tuple[Path, bool] | None = None
        self._writer = None
        self._first_reset = True

    # ----------------------------------------------------------------------------------------- building
    def _scenario(self, raw: dict):
        return scenario_from_table(copy.deepcopy(raw), self.source)

    def _held(self, scenario) -> HeldAction:
        return HeldAction(scenario.task, scenario.cylinder_names, self.action_kind, self.flow_deadzone,
                          self.policy_name)

    @property
    def plant_info(self):
        """The `PlantInfo` a boomsim controller would be given for this episode (nominal model, never the
        plant's true parameters): what `controllers.policy.ControllerPolicy` builds its controller from."""
        return self.sim.info

    # ------------------------------------------------------------------------------------------ episodes
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is None and self._first_reset:
            seed_run = self.base.run.seed                 # deterministic by default: the scenario's seed
            super().reset(seed=seed_run)
        else:
            super().reset(seed=seed)
            seed_run = seed if seed is not None else int(self.np_random.integers(2**63 - 1))
        self._first_reset = False
        self._end_episode("interrupted", "reset before the episode ended")
        if options is not None and not isinstance(options, dict):
            raise InputError("options", f"got {type(options).__name__}; allowed: a dict with overrides, randomize")
        options = dict(options or {})
        unknown = set(options) - {"overrides", "randomize"}
        if unknown:
            raise InputError(f"options.{sorted(unknown)[0]}", "unknown option; allowed: overrides, randomize")
        overrides = options.get("overrides") or {}
        if not isinstance(overrides, dict) or not all(isinstance(k, str) for k in overrides):
            raise InputError("options.overrides", f"got {overrides!r:.60}; allowed: a dict of dotted scenario "
                             "keys to values, e.g. {\"plant.payload\": 10.0}")
        if not isinstance(options.get("randomize", True), bool):
            raise InputError("options.randomize", f"got {options['randomize']!r}; allowed: true or false")
        raw = copy.deepcopy(self._raw)
        if self.uncertainty is not None and options.get("randomize", True):
            for key, value in self.uncertainty.draw(self.np_random, self.base, self._raw).items():
                set_value(raw, key, value, f"uncertainty {key}")
        for key, value in overrides.items():
            set_value(raw, key, value, f"options.overrides[{key!r}]")
        set_value(raw, "run.seed", int(seed_run), "reset(seed)")
        scenario = self._scenario(raw)
        held = self._held(scenario)
        if held.active != self.active:
            raise InputError("options.overrides", "the active joints must stay those of the scenario")
        self.sim = Simulation(scenario, controller=held)
        sink = None
        if self._record_next is not None:
            from boomsim.output import OutputFolder, RunWriter
            out, recording = self._record_next
            self._record_next = None
            self._folder = OutputFolder(out).open()
            sink = self._writer = RunWriter.for_simulation(out, self.sim, recording=recording)
        self.episode = self.sim.start(sink=sink, keep=False, hold=self.action_repeat)
        self._held_state = held.kernel_state
        off = action_offset(len(self.cylinders))
        na = len(self.active)
        self._action_state = held.kernel_state[off:off + ACTION_WIDTH * na].reshape(na, ACTION_WIDTH)
        self._kparams = held.kernel_params
        self._obs = np.zeros(self.observation_space.shape)
        net, pm, d = self.sim.plant.net, self.sim.plant.pm, self.sim.plant.data
        self._energy, self._outputs = net.energy[net.n], net.outputs
        self._qpos, self._qadr = d.qpos, pm.qpos_adr
        self._active_idx = np.array([self.cylinders.index(c) for c in self.active], dtype=np.int64)
        self._stroke = np.array([c.stroke for c in net.cylinders])
        self._step_period = self.action_repeat * self.sim.n_ctrl * scenario.run.dt
        self.result = None
        self._e_last = 0.0
        self.episode.advance()                         # to the first sample: the sensors are read
        return self._observe(), self._info(np.zeros(len(self.active)), 0.0)

    def step(self, action):
        ep = self.episode
        if ep is None or ep.status is not None:
            raise RuntimeError("step() on an ended episode: call reset() first")
        try:
            a = np.asarray(action, dtype=np.float64).reshape(len(self.active), self._action_width)
        except (TypeError, ValueError):
            raise InputError("action", f"expected {len(self.active) * self._action_width} numbers "
                             f"(the action space {self.action_space.shape}), got {np.shape(action)}") from None
        if not np.all(np.isfinite(a)):
            raise InputError("action", f"got {a.ravel().tolist()}; allowed: finite numbers (out-of-range ones are "
                             "clipped to the action space; NaN and infinities are refused)")
        self._action_state[:, :self._action_width] = a
        ep.advance()
        e_total = float(self._energy[self.energy_index])
        e_step = e_total - self._e_last
        self._e_last = e_total
        obs = self._observe()
        ref = obs[self.obs_slices["reference"]][::self.preview]
        err = self._qpos[self._qadr[self._active_idx]] - ref
        reward = -self.error_weight * self._step_period * float(np.sum(np.abs(err))) - self.energy_weight * e_step
        terminated = truncated = False
        if ep.status is not None:
            terminated = ep.status != "completed"
            truncated = not terminated
        elif self.terminate_at_end_stop:
            x = self._outputs[:len(self.cylinders), O_X]
            if np.any((x < 0.0) | (x > self._stroke)):
                terminated = True
                k = int(np.argmax((x < 0.0) | (x > self._stroke)))
                ep.stop("failed", f"{self.cylinders[k]} cylinder hit its end stop at t = {ep.t:.4f} s "
                        f"(x = {x[k]:.4g} m, stroke {self._stroke[k]:g} m)")
        info = self._info(err, e_step)
        if terminated or truncated:
            info["summary"] = self._end_episode().summary
        return obs, reward, terminated, truncated, info

    def close(self):
        self._end_episode("interrupted", "environment closed before the episode ended")

    # ------------------------------------------------------------------------------------------ helpers
    def _observe(self) -> np.ndarray:
        ep = self.episode
        observe(self._obs, ep.sensors.values, ep.t, self._held_state, self._kparams, self._step_period,
                self.preview)
        return self._obs.copy()

    def _info(self, err, e_step: float) -> dict:
        return {"t": self.episode.t, "error_rad": dict(zip(self.active, np.abs(err).tolist())), "energy_J": e_step,
                "energy_cp_J": float(self._energy[ES_PUMP]), "energy_ls_J": float(self._energy[ES_LS])}

    def _end_episode(self, status: str | None = None, message: str = ""):
        """Finish the episode in progress (summary; files when recorded). Returns its RunResult or None."""
        if self.episode is None:
            return None
        ep, self.episode = self.episode, None
        self.result = ep.finish(status, message)
        if self._writer is not None:
            self._writer.close(self.result.summary)
            self._folder.close()
            self._writer = None
        return self.result

    def record_next_episode(self, out_dir: str | Path, recording: bool = True) -> None:
        """Write the next episode's signals.parquet, summary.json and (with `recording`) recording.rrd into
        `out_dir` (what `RecordEpisodes` calls before a reset)."""
        self._record_next = (Path(out_dir), recording)


class RecordEpisodes(gym.Wrapper):
    """Keep the files of chosen episodes, as `boomsim run` writes them, in `folder/episode-NNNN/`.

    episode_trigger(i) -> bool chooses them (default: every episode); `recording=False` keeps only
    signals.parquet and summary.json. Open them with `boomsim report` or the rerun viewer."""

    def __init__(self, env: gym.Env, folder: str | Path, episode_trigger=None, recording: bool = True):
        super().__init__(env)
        self.folder = Path(folder)
        self.episode_trigger = episode_trigger or (lambda i: True)
        self.recording = recording
        self.episode_index = -1
        self.last_folder: Path | None = None

    def reset(self, **kwargs):
        self.episode_index += 1
        if self.episode_trigger(self.episode_index):
            self.last_folder = self.folder / f"episode-{self.episode_index:04d}"
            self.env.unwrapped.record_next_episode(self.last_folder, self.recording)
        return self.env.reset(**kwargs)
