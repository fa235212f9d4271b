"""One episode of a random policy and one of the paper's ARC on the same plant, side by side.

    python -m boomsim.envs.demo [SCENARIO.toml] [--seed N] [--out DIR]

Both run in `BoomSim-v0` on the scenario (default: the paper's 50 lb boom cycle) with the same seed: the
random policy draws uniform valve actions (action "valves", 10 ms per step), the ARC is pv-arc through
`controllers.policy.ControllerPolicy` (action "volts", one control sample per step). The table gives each
one's episode return (the env's reward, independent of the step length), its status and the summary
metrics `boomsim run` reports; with --out, both episodes' files are kept for `boomsim report` and the viewer.
Needs only the `rl` extra (gymnasium), no learning library.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

import boomsim.envs  # noqa: F401  (registers BoomSim-v0)
from boomsim.envs import RecordEpisodes
from controllers.policy import ControllerPolicy

DEFAULT = Path(__file__).resolve().parents[1] / "scenarios" / "paper_boom_50lb.toml"
if not DEFAULT.is_file():                     # a source checkout: the scenarios beside src/
    DEFAULT = Path(__file__).resolve().parents[3] / "scenarios" / "paper_boom_50lb.toml"


def episode(env, policy, seed: int) -> tuple[float, int, dict]:
    """(return, steps, summary) of one episode."""
    obs, _ = env.reset(seed=seed)
    if policy == "arc":
        policy = ControllerPolicy.from_scenario(env, "pv-arc")
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += reward
        steps += 1
        if terminated or truncated:
            return total, steps, info["summary"]


def _rows(name: str, ret: float, steps: int, s: dict, joints) -> list[tuple[str, str]]:
    rows = [("return", f"{ret:.1f}"), ("steps", str(steps)), ("status", s["status"]),
            ("simulated time [s]", f"{s['sim_time_s']:.2f}")]
    for j in joints:
        js = s["joints"][j]
        rows += [(f"{j} max |error| [rad]", f"{js.get('max_abs_error_rad', float('nan')):.4f}"),
                 (f"{j} RMS error [rad]", f"{js.get('rms_error_rad', float('nan')):.4f}")]
    e = s["energy"]
    rows += [("constant-pressure energy [J]", f"{e['supply_cp_J']:.0f}"),
             ("load-sensing energy [J]", f"{e['supply_ls_J']:.0f}")]
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default=str(DEFAULT))
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=None, help="keep both episodes' files here")
    args = ap.parse_args(argv)

    def make(name, **kw):
        # the episode's controller name in its summary.json: what `boomsim report` labels it by
        env = gym.make("BoomSim-v0", scenario=args.scenario, policy_name=f"{name} policy", **kw)
        return RecordEpisodes(env, args.out / name) if args.out else env

    random_env = make("random")
    rng = np.random.default_rng(args.seed)
    space = random_env.action_space
    results = {"random policy": episode(random_env, lambda obs: rng.uniform(space.low, space.high), args.seed),
               "pv-arc (ControllerPolicy)": episode(make("pv-arc", action="volts", action_repeat=1), "arc",
                                                    args.seed)}
    joints = random_env.unwrapped.active
    table = {name: _rows(name, *r, joints) for name, r in results.items()}
    names = list(table)
    width = max(len(k) for k, _ in table[names[0]])
    print(f"{'':{width}}  " + "  ".join(f"{n:>26}" for n in names))
    for i, (key, _) in enumerate(table[names[0]]):
        print(f"{key:{width}}  " + "  ".join(f"{table[n][i][1]:>26}" for n in names))
    for name, r in results.items():
        if r[2].get("message"):
            print(f"{name}: {r[2]['message']}")
    if args.out:
        print(f"files: {args.out}/random/episode-0000, {args.out}/pv-arc/episode-0000 (boomsim report DIR)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
