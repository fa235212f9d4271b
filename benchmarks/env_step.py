"""Cost of a Gymnasium env step, and the throughput of the vector env with 2 workers against 1.

    uv run --extra rl python benchmarks/env_step.py [SCENARIO.toml] [--repeats N] [--steps N]

1. Env step: `env.step` of `gym.make("BoomSim-v0", ...)` (the wrappers a user gets) at action_repeat = 10
   control samples (10 ms at 1 kHz: 10 plant steps), with a seeded random valve action, against 10 bare
   `mujoco.mj_step` calls of the same compiled model at the same timestep, interleaved in this one process;
   the median of the repeats. Resets are not in the step cost (printed apart). Target (issue 10): <= 4.
2. Vector env: env steps per second of `gymnasium.vector.AsyncVectorEnv` with 2 environments in 2 worker
   processes, against 1 in 1, the same per-env work, medians of interleaved repeats; printed with what this machine's cores give 2
   independent processes against 1 (bare MuJoCo stepping, and env steps without a vector env), which
   bounds what any vector env can reach here.
   Target (issue 10): >= 1.7.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = ROOT / "scenarios" / "paper_boom_50lb.toml"


def _make(scenario: str):
    import gymnasium as gym
    import boomsim.envs  # noqa: F401
    return gym.make("BoomSim-v0", scenario=scenario)


def _random_actions(space, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    # valves mostly shut and opening at random: the arm moves without running into an end stop too often
    return rng.uniform(space.low, space.low + 0.6 * (space.high - space.low), (n,) + space.shape)


def env_step_cost(env, steps: int, seed: int) -> tuple[float, float, int]:
    """(seconds per step, seconds per reset, resets) over `steps` env steps."""
    acts = _random_actions(env.action_space, steps, seed)
    t_step = t_reset = 0.0
    resets = 0
    t0 = time.perf_counter()
    env.reset(seed=seed)
    t_reset += time.perf_counter() - t0
    for a in acts:
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(a)
        t_step += time.perf_counter() - t0
        if terminated or truncated:
            t0 = time.perf_counter()
            env.reset()
            t_reset += time.perf_counter() - t0
            resets += 1
    return t_step / steps, t_reset / (resets + 1), resets


def bare_step_cost(model: mujoco.MjModel, steps: int) -> float:
    d = mujoco.MjData(model)
    step = mujoco.mj_step
    t0 = time.perf_counter()
    for _ in range(steps):
        step(model, d)
    return (time.perf_counter() - t0) / steps


def vector_throughput(scenario: str, workers: int, steps: int) -> float:
    import gymnasium as gym
    venv = gym.vector.AsyncVectorEnv([lambda: _make(scenario)] * workers, context="spawn")
    try:
        venv.reset(seed=list(range(workers)))
        acts = _random_actions(venv.action_space, steps + 20, 0)
        for a in acts[:20]:                          # warm-up: the workers' numba caches, first resets
            venv.step(a)
        t0 = time.perf_counter()
        for a in acts[20:]:
            venv.step(a)                             # autoreset inside the workers
        return workers * steps / (time.perf_counter() - t0)
    finally:
        venv.close()


def _bare_worker(model_path: str, steps: int, barrier, out) -> None:
    m = mujoco.MjModel.from_binary_path(model_path)
    bare_step_cost(m, 1000)
    barrier.wait()                                   # both processes step at the same time
    out.put(steps / (bare_step_cost(m, steps) * steps))


def _env_worker(scenario: str, steps: int, barrier, out) -> None:
    env = _make(scenario)
    env_step_cost(env, 200, 99)
    barrier.wait()
    out.put(1.0 / env_step_cost(env, steps, 1)[0])


def process_ceiling(target, args_of, n_max: int = 2) -> float:
    """Summed throughput of 2 independent processes running `target` at once, against 1 (each times its
    own loop, started together): what this machine's cores give any 2-worker scheme for that work."""
    ctx = mp.get_context("spawn")
    rates = []
    for n in (1, n_max):
        q, barrier = ctx.Queue(), ctx.Barrier(n)
        procs = [ctx.Process(target=target, args=(*args_of, barrier, q)) for _ in range(n)]
        for p in procs:
            p.start()
        rates.append(sum(q.get() for _ in range(n)))
        for p in procs:
            p.join()
    return rates[1] / rates[0]


def bare_ceiling(model: mujoco.MjModel, steps: int) -> float:
    """process_ceiling of bare mj_step of the model."""
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "arm.mjb")
        mujoco.mj_saveModel(model, path, None)
        return process_ceiling(_bare_worker, (path, steps))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("scenario", nargs="?", default=str(DEFAULT))
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=2000, help="env steps per repeat")
    ap.add_argument("--vector-steps", type=int, default=3000)
    ap.add_argument("--vector-repeats", type=int, default=3)
    ap.add_argument("--target", type=float, default=4.0)
    ap.add_argument("--vector-target", type=float, default=1.7)
    args = ap.parse_args()
    env = _make(args.scenario)
    env_step_cost(env, 200, 99)                       # warm-up: numba caches
    base = env.unwrapped
    repeat = base.action_repeat * base.sim.n_ctrl     # plant steps per env step
    model = base.sim.plant.model
    ratios, costs, bares, reset_costs = [], [], [], []
    for r in range(args.repeats):
        cost, reset_cost, _ = env_step_cost(env, args.steps, r)
        bare = bare_step_cost(model, args.steps * repeat) * repeat
        ratios.append(cost / bare)
        costs.append(cost)
        bares.append(bare)
        reset_costs.append(reset_cost)
    ratio = statistics.median(ratios)
    print(f"scenario: {base.sim.scenario.name}, action_repeat {base.action_repeat} control samples = {repeat} "
          f"plant steps of {model.opt.timestep:g} s")
    print(f"env step: {1e6 * statistics.median(costs):.1f} us; {repeat} bare mj_step: "
          f"{1e6 * statistics.median(bares):.1f} us; reset: {1e3 * statistics.median(reset_costs):.1f} ms")
    print(f"ratio env step / {repeat} bare mj_step: {ratio:.2f} (median of {args.repeats}; per repeat: "
          f"{', '.join(f'{x:.2f}' for x in ratios)}; target <= {args.target:g})")
    # interleaved repeats, medians: one measurement of each swung from 0.9 to 1.9 on these shared vCPUs
    ones, twos = [], []
    for _ in range(args.vector_repeats):
        ones.append(vector_throughput(args.scenario, 1, args.vector_steps))
        twos.append(vector_throughput(args.scenario, 2, args.vector_steps))
    one, two = statistics.median(ones), statistics.median(twos)
    ceiling = bare_ceiling(model, 300_000)
    env_ceiling = process_ceiling(_env_worker, (args.scenario, args.steps))
    scaling = two / one
    print(f"AsyncVectorEnv: 1 worker {one:.0f} env steps/s, 2 workers {two:.0f} env steps/s (medians of "
          f"{args.vector_repeats}: {', '.join(f'{a:.0f}/{b:.0f}' for a, b in zip(ones, twos))}); "
          f"ratio {scaling:.2f} (target >= {args.vector_target:g})")
    print(f"this machine, 2 processes / 1 at once: bare mj_step {ceiling:.2f}, env steps without a vector env "
          f"{env_ceiling:.2f}")
    return 0 if ratio <= args.target and scaling >= args.vector_target else 1


if __name__ == "__main__":
    sys.exit(main())
