"""The Gymnasium environment (boomsim.envs): the same plant as `boomsim run`, bit for bit; Gymnasium's own
checks; determinism of seeded episodes, serially and on an AsyncVectorEnv; what ends an episode; the flows
action against the flow it asks for; domain randomisation from a sweep file's uncertainty set."""

import json
import math
import tomllib

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
import boomsim.envs  # noqa: E402,F401  (registers BoomSim-v0)
from boomsim.cli import main  # noqa: E402
from boomsim.cosim import Simulation  # noqa: E402
from boomsim.envs import BoomSimEnv, RecordEpisodes  # noqa: E402
from boomsim.errors import InputError  # noqa: E402
from boomsim.hydraulics.network import O_QHEAD  # noqa: E402
from boomsim.output import read_signals  # noqa: E402
from boomsim.scenario import load_scenario  # noqa: E402
from controllers.policy import ControllerPolicy  # noqa: E402

from conftest import IDEAL_VALVES, ROOT, SCENARIOS  # noqa: E402

PAPER = SCENARIOS / "paper_boom_50lb.toml"
UNCERTAINTY = ROOT / "sweeps" / "plant_uncertainty.toml"
#: summary entries that come from a controller's own telemetry (its working mode) or name, or the wall clock:
#: the environment records the reference only, so these are the run's and not the episode's
NOT_FROM_THE_PLANT = ("controller", "wall_time_s", "time_in_mode_s", "supply_cp_by_mode_J", "mode_switches",
                      "mode_switches_per_segment_max",
                      "per_mode_cp_J", "monitor")          # monitor: pv-arc's fault monitor, from its telemetry


def _without(d, keys):
    if isinstance(d, dict):
        return {k: _without(v, keys) for k, v in d.items() if k not in keys}
    return d


def _episode(env, policy, seed=None, options=None):
    obs, info = env.reset(seed=seed, options=options)
    if callable(getattr(policy, "reset", None)):
        policy.reset()
    rewards, observations = [], [obs]
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        rewards.append(reward)
        observations.append(obs)
        if terminated or truncated:
            return np.array(observations), np.array(rewards), terminated, truncated, info


@pytest.mark.parametrize("controller, delay", [("pv-arc", 0), ("pid", 0), ("pv-arc", 1)])
def test_a_controller_through_the_environment_is_boomsim_run_bit_for_bit(tmp_path, controller, delay):
    """The paper cycle: pv-arc (and pid; and pv-arc behind a one-sample computation delay) stepped by
    ControllerPolicy on the env's observations give the same signals and summary as `boomsim run` of the
    same scenario and seed: the env is the plant."""
    # the environment drives the cartridges: pid runs on them here too (its default is the four-way spool)
    overrides = [f'control.controller="{controller}"', f"run.computation_delay={delay}",
                 'hydraulics.valve_block="programmable"']
    run = Simulation(load_scenario(PAPER, overrides)).run()
    env = RecordEpisodes(gym.make("BoomSim-v0", scenario=PAPER, action="volts", action_repeat=1,
                                  overrides={"control.controller": controller, "run.computation_delay": delay,
                                             "hydraulics.valve_block": "programmable"}),
                         tmp_path, recording=False)
    env.reset(seed=1)
    policy = ControllerPolicy.from_scenario(env)
    _, _, terminated, truncated, info = _episode(env, policy, seed=1)
    assert truncated and not terminated
    ep = read_signals(env.last_folder / "signals.parquet")
    for name in ep:                                    # every plant signal and the reference
        assert np.array_equal(ep[name], run.column(name), equal_nan=True), name
    assert len(ep) == sum(not c.startswith("ctrl.") for c in run.columns) + 3
    mine = _without(info["summary"], NOT_FROM_THE_PLANT)
    assert mine == _without(run.summary, NOT_FROM_THE_PLANT)
    assert mine["joints"]["boom"]["max_abs_error_rad"] == run.summary["joints"]["boom"]["max_abs_error_rad"]
    assert json.loads((env.last_folder / "summary.json").read_text())["status"] == "completed"


@pytest.mark.filterwarnings("ignore:.*Box observation space:UserWarning")   # pressures are unbounded
def test_check_env_passes():
    from gymnasium.utils.env_checker import check_env
    for action in ("valves", "valves01", "volts", "flows"):
        env = gym.make("BoomSim-v0", scenario=PAPER, action=action, overrides={"run.duration": 0.2})
        check_env(env.unwrapped, skip_render_check=True)


def _random_policy(env, seed):
    rng = np.random.default_rng(seed)
    space = env.action_space

    def policy(obs):
        # valves mostly shut, opening at random: the arm moves without reaching an end stop in 1 s
        return rng.uniform(space.low, space.low + 0.6 * (space.high - space.low))
    return policy


def test_seeded_episodes_repeat_and_seeds_differ():
    env = gym.make("BoomSim-v0", scenario=PAPER, overrides={"run.duration": 0.5})
    a = _episode(env, _random_policy(env, 0), seed=3)
    b = _episode(env, _random_policy(env, 0), seed=3)
    c = _episode(env, _random_policy(env, 0), seed=4)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    p_head = env.unwrapped.obs_slices["p_head"]
    assert not np.array_equal(a[0][:, p_head], c[0][:, p_head])    # another seed: other sensor noise
    # the observation is the sensors: pressures on the transducer's 1 kPa grid, angles on the encoder's
    assert np.allclose(a[0][:, p_head] / 1e3, np.round(a[0][:, p_head] / 1e3))
    q = a[0][:, env.unwrapped.obs_slices["q"]]
    assert np.allclose(q / 9.59e-5, np.round(q / 9.59e-5))
    # without a seed the first reset is the scenario's own seed (run.seed = 1)
    fresh = gym.make("BoomSim-v0", scenario=PAPER, overrides={"run.duration": 0.5})
    assert np.array_equal(_episode(fresh, _random_policy(fresh, 0))[0], _episode(env, _random_policy(env, 0), seed=1)[0])


def test_async_vector_env_with_two_workers_is_reproducible():
    def make():
        return gym.make("BoomSim-v0", scenario=PAPER, overrides={"run.duration": 0.3})

    def batch():
        venv = gym.vector.AsyncVectorEnv([make, make])
        try:
            obs, _ = venv.reset(seed=[11, 12])
            rng = np.random.default_rng(5)
            out = [obs]
            for _ in range(20):
                act = rng.uniform(-1.0, -0.4, venv.action_space.shape)
                obs, reward, term, trunc, _ = venv.step(act)
                out += [obs, reward[:, None]]
            return np.concatenate(out, axis=1)
        finally:
            venv.close()
    first, second = batch(), batch()
    assert np.array_equal(first, second)
    serial = make()
    obs, _ = serial.reset(seed=12)
    assert np.array_equal(first[1, :obs.size], obs)            # worker 2 = the same env run alone


def test_reward_and_info_are_the_documented_sums():
    env = gym.make("BoomSim-v0", scenario=PAPER, overrides={"run.duration": 1.0}, energy_weight=0.05,
                   error_weight=300.0)
    obs, info = env.reset(seed=1)
    base = env.unwrapped
    act = np.full(env.action_space.shape, -1.0)
    act[0, 1] = act[0, 4] = -0.5                              # valves 2 and 5 a quarter open: the boom rises
    for _ in range(5):
        e_before = info["energy_cp_J"]
        obs, reward, *_, info = env.step(act)
    assert info["energy_J"] == pytest.approx(info["energy_cp_J"] - e_before)
    assert info["energy_J"] > 0.0
    assert reward == pytest.approx(-300.0 * 0.01 * sum(info["error_rad"].values()) - 0.05 * info["energy_J"])
    assert list(info["error_rad"]) == list(base.active) == ["boom"]
    ls = gym.make("BoomSim-v0", scenario=PAPER, overrides={"run.duration": 1.0}, energy="ls")
    ls.reset(seed=1)
    for _ in range(4):
        *_, info_ls = ls.step(act)
    ls_before = info_ls["energy_ls_J"]
    *_, info_ls = ls.step(act)
    assert info_ls["energy_ls_J"] > 0.0
    assert info_ls["energy_J"] == pytest.approx(info_ls["energy_ls_J"] - ls_before, rel=1e-9)


def test_divergence_and_end_stops_terminate_with_a_summary():
    env = gym.make("BoomSim-v0", scenario=PAPER)
    env.reset(seed=1)
    act = np.full(env.action_space.shape, -1.0)
    env.unwrapped.sim.plant.net.p[2] = 1e10                 # the boom's head far past divergence_pressure
    *_, terminated, truncated, info = env.step(act)
    assert terminated and not truncated
    assert info["summary"]["status"] == "diverged" and "boom head pressure" in info["summary"]["message"]
    env.reset(seed=1)
    act = np.full(env.action_space.shape, -1.0)
    act[0, 1] = act[0, 4] = 1.0                               # valves 2 and 5 wide open: the boom extends
    for k in range(2000):
        *_, terminated, truncated, info = env.step(act)
        if terminated or truncated:
            break
    assert terminated and not truncated and info["t"] < 5.0
    assert info["summary"]["status"] == "failed" and "end stop" in info["summary"]["message"]
    with pytest.raises(RuntimeError):
        env.step(act)


def test_truncated_at_the_scenario_duration():
    env = gym.make("BoomSim-v0", scenario=PAPER, overrides={"run.duration": 0.1})
    _, rewards, terminated, truncated, info = _episode(env, lambda obs: np.full(env.action_space.shape, -1.0), 1)
    assert truncated and not terminated
    assert len(rewards) == 11                                 # samples at 0, 10, ..., 100 ms
    assert info["summary"]["sim_time_s"] == pytest.approx(0.1)


def test_flows_action_delivers_the_flow_it_asks_for():
    """Desired head and rod flows through the nominal inverse maps, on a plant whose cartridges are nominal
    (the paper scenario's flow-gain errors undone, ideal cartridges): the measured head flow within 6 % of the command."""
    nominal = {f"hydraulics.valves.v{c}.rated_flow": 3.3e-4 for c in range(1, 6)}
    for o in IDEAL_VALVES:                                          # a plant the datasheet map describes
        key, value = o.split("=", 1)
        nominal[key] = tomllib.loads(f"v = {value}")["v"]
    env = gym.make("BoomSim-v0", scenario=PAPER, action="flows", overrides={"run.duration": 2.0, **nominal},
                   terminate_at_end_stop=True)
    env.reset(seed=1)
    q_max = 3.3e-4
    for sign in (1.0, -1.0):
        act = np.array([[0.15 * sign, -0.15 * sign * 0.55, 0.0]])      # in at one end, out at the other
        heads = []
        for _ in range(40):                                   # 0.4 s per direction
            obs, _, terminated, _, info = env.step(act)
            assert not terminated
            heads.append(env.unwrapped.sim.plant.net.outputs[1, O_QHEAD])   # the boom
        flow = np.mean(heads[10:])                            # after the valves have opened
        assert flow == pytest.approx(0.15 * sign * q_max, rel=0.06)   # measured: 0.0 % and 3.7 %


def test_uncertainty_set_draws_a_new_plant_per_reset_deterministically():
    env = gym.make("BoomSim-v0", scenario=PAPER, uncertainty=UNCERTAINTY, overrides={"run.duration": 0.1})
    payloads = []
    for seed in (1, 2, 1):
        env.reset(seed=seed)
        s = env.unwrapped.sim.scenario
        payloads.append((s.arm.payload, s.hydraulics.fluid.bulk_modulus, s.run.dt))
    assert payloads[0] == payloads[2] != payloads[1]
    assert all(0.0 <= p <= 45.36 and 4e8 <= b <= 1.2e9 and dt == 5e-4 for p, b, dt in payloads)
    env.reset(seed=1, options={"randomize": False})
    assert env.unwrapped.sim.scenario.arm.payload == 22.68    # the scenario's own plant
    env.reset(seed=1, options={"overrides": {"plant.payload": 10.0}, "randomize": False})
    assert env.unwrapped.sim.scenario.arm.payload == 10.0


@pytest.mark.parametrize("kwargs, field", [
    ({"action": "torques"}, "action"), ({"energy": "hydrogen"}, "energy"), ({"action_repeat": 0}, "action_repeat"),
    ({"preview": 1.5}, "preview"), ({"error_weight": -1.0}, "error_weight"),
    ({"overrides": {"plant.payload": -3.0}}, "plant.payload"),
    ({"scenario": SCENARIOS / "bench_orifice_flow.toml"}, "kind"),
    ({"uncertainty": SCENARIOS / "nope.toml"}, "sweep"),
])
def test_bad_arguments_name_the_field(kwargs, field):
    with pytest.raises(InputError) as err:
        BoomSimEnv(**{"scenario": PAPER, **kwargs})
    assert field in str(err.value) and "\n" not in str(err.value)


def test_a_recorded_episode_opens_in_boomsim_report(tmp_path, capsys):
    env = RecordEpisodes(gym.make("BoomSim-v0", scenario=PAPER, overrides={"run.duration": 0.5}), tmp_path,
                         episode_trigger=lambda i: i == 1)
    for _ in range(2):
        _episode(env, _random_policy(env, 1), seed=2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episode-0001"]
    folder = tmp_path / "episode-0001"
    assert {"signals.parquet", "summary.json", "recording.rrd"} <= {p.name for p in folder.iterdir()}
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["controller"] == "policy" and summary["joints"]["boom"]["max_abs_error_rad"] > 0.0
    assert main(["report", str(folder), "--out", str(tmp_path / "report")]) == 0


def test_the_demo_prints_a_random_policy_beside_the_arc(capsys):
    from boomsim.envs.demo import main as demo
    assert demo(["--seed", "1"]) == 0
    out = capsys.readouterr().out
    rows = {line[:30].strip(): line[30:].split() for line in out.splitlines()[1:] if line[:30].strip()}
    random_err, arc_err = (float(x) for x in rows["boom max |error| [rad]"])
    assert arc_err < 0.005 < 0.1 < random_err                 # measured: 0.0012 and 0.42 rad
    random_ret, arc_ret = (float(x) for x in rows["return"])
    assert arc_ret > 10 * random_ret                          # both negative: the ARC's is 390 times smaller


def test_bad_options_preview_and_non_finite_actions_are_refused_naming_them():
    from boomsim.errors import InputError
    with pytest.raises(InputError, match="^preview: .* from 1 to 1000"):
        gym.make("BoomSim-v0", scenario=str(PAPER), preview=10**7)
    env = gym.make("BoomSim-v0", scenario=str(PAPER)).unwrapped      # the env itself, not gymnasium's checker
    for options, field in (({"overrides": "str"}, "options.overrides"), ({"randomize": "yes"}, "options.randomize"),
                           ("overrides", "options")):
        with pytest.raises(InputError, match=f"^{field}: "):
            env.reset(options=options)
    env.reset(seed=1)
    for bad in (np.inf, -np.inf, np.nan):
        action = np.zeros(env.action_space.shape)
        action.flat[0] = bad
        with pytest.raises(InputError, match="^action: .*finite"):
            env.step(action)
    obs, *_ = env.step(np.full(env.action_space.shape, 1e12))       # finite: clipped, the episode goes on
    assert np.all(np.isfinite(obs))
    env.close()
