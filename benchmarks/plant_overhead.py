"""Cost of the co-simulated plant per simulated second, as a ratio to bare MuJoCo stepping of the same model.

    uv run python benchmarks/plant_overhead.py [SCENARIO.toml] [--repeats N] [--with-files]
                                               [--set KEY=VALUE ...] [--against KEY=VALUE ...]

Numerator: `Simulation.run()` of the scenario (MuJoCo + hydraulics + sensors + controller + buffered
recording) per simulated second, at the scenario's own plant step; with --with-files also writing
signals.parquet and recording.rrd. Denominator: `mujoco.mj_step` of the same compiled model at the fixed
1 ms reference step, per simulated second. Both are measured in this one process, interleaved, and the
median of the repeats is printed (the machines are shared: never compare a wall-clock figure across runs).
Target: <= 2.0 for the open-loop arm. Printed beside it, where the time goes: bare MuJoCo, the plant with
its valves held shut by a compiled held action (MuJoCo, hydraulics, sensors, recording: the loop without a
controller's work; a moving arm's Newton iterations cost somewhat more) and the controller (the rest).
Then, for a controller with a compiled kernel, the kernel alone: called in a compiled loop on the sensor
readings of the scenario's run (recorded once), from the same start state, so that it computes what it
computed in the loop. Its share in the loop is larger: that share also holds what the moving plant costs
beyond the held one (the hydraulics' Newton iterations with valves open) and what running between the
plant's steps costs the kernel (the caches they leave it).
--against runs the same scenario with those overrides as well,
interleaved, and prints the first's cost over the second's: what a feature costs, e.g. pv-arc's fault monitor
(`--against control.pv-arc.monitor.enabled=0`).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import mujoco

ROOT = Path(__file__).resolve().parent.parent


def bare_cost_per_sim_second(model: mujoco.MjModel, sim_seconds: float) -> float:
    m = model
    saved = m.opt.timestep
    m.opt.timestep = 1e-3
    d = mujoco.MjData(m)
    n = int(round(sim_seconds / 1e-3))
    step = mujoco.mj_step
    t0 = time.perf_counter()
    for _ in range(n):
        step(m, d)
    cost = (time.perf_counter() - t0) / sim_seconds
    m.opt.timestep = saved
    return cost


def kernel_alone_per_sim_second(scenario, ctrl, repeats: int) -> float | None:
    """The scenario's controller `ctrl` (a run's, reset here) replayed on its run's sensor readings in a
    compiled loop, per simulated second (module doc); None for a controller without a compiled kernel."""
    import numpy as np
    from numba import njit

    from boomsim.cosim import Simulation
    from controllers.base import call_kernel

    if not hasattr(ctrl, "kernel"):
        return None
    times, readings, start = [], [], []

    class Recorder:                                  # the same controller, through its Python-level step
        name, telemetry_names = ctrl.name, ctrl.telemetry_names

        def __getattr__(self, key):
            if key == "kernel":                      # run it from Python, so that the readings pass here
                raise AttributeError(key)
            return getattr(ctrl, key)

        def reset(self, info):
            ctrl.reset(info)
            start.append(ctrl.kernel_state.copy())

        def step(self, t, sensors, volts):
            times.append(t)
            readings.append(sensors.values.copy())
            ctrl.step(t, sensors, volts)

        def telemetry(self, out):
            ctrl.telemetry(out)

    Simulation(scenario, controller=Recorder()).run()

    @njit
    def replay(kernel, t, sensors, state, params, volts, tele):
        for k in range(t.size):
            call_kernel(kernel, t[k], sensors[k], state, params, volts, tele)

    t, sensors = np.array(times), np.array(readings)
    volts, tele = np.zeros((len(scenario.cylinder_names), 5)), np.zeros(len(ctrl.telemetry_names))
    best = []
    for _ in range(repeats + 1):                     # the first compiles the loop
        state = start[0].copy()
        t0 = time.perf_counter()
        replay(ctrl.kernel, t, sensors, state, ctrl.kernel_params, volts, tele)
        best.append(time.perf_counter() - t0)
    if not np.array_equal(state, ctrl.kernel_state, equal_nan=True):
        raise RuntimeError("the replayed kernel did not end where the run's did: the replay is not that run's")
    return statistics.median(best[1:]) / scenario.run.duration


def main() -> int:
    from boomsim.cosim import Simulation
    from boomsim.output import write_run
    from boomsim.scenario import load_scenario

    ap = argparse.ArgumentParser()
    ap.add_argument("scenario", nargs="?", default=str(ROOT / "scenarios" / "open_loop_boom_raise_lower.toml"))
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--with-files", action="store_true")
    ap.add_argument("--target", type=float, default=2.0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scenario overrides")
    ap.add_argument("--against", action="append", default=[], metavar="KEY=VALUE",
                    help="also run with these overrides (on top of --set), interleaved: cost ratio of the two")
    args = ap.parse_args()
    scenario = load_scenario(args.scenario, args.set)
    other = load_scenario(args.scenario, args.set + args.against) if args.against else None
    for s in (scenario, other):
        if s is not None:
            Simulation(s).run()                   # warm-up: numba compilation / cache load
    ratios, plant_costs, bare_costs, against = [], [], [], []

    def cost(s, controller=None) -> tuple[float, Simulation]:
        sim = Simulation(s, controller=controller)
        t0 = time.perf_counter()
        result = sim.run()
        if args.with_files:
            with tempfile.TemporaryDirectory() as tmp:
                write_run(Path(tmp), result)
        return (time.perf_counter() - t0) / result.summary["sim_time_s"], sim

    def held():
        import controllers
        from boomsim.cosim import valve_block_for
        from boomsim.held import HeldAction
        block = valve_block_for(scenario, controllers.controller_class(scenario.controller))
        return HeldAction(scenario.task, scenario.cylinder_names, "volts", valve_block=block)

    alone = [] if scenario.kind == "arm" else None
    if alone is not None:
        cost(scenario, held())                    # warm-up of the held action's kernel
    for _ in range(args.repeats):
        plant, sim = cost(scenario)
        bare = bare_cost_per_sim_second(sim.plant.model, scenario.run.duration)
        if alone is not None:
            alone.append(cost(scenario, held())[0])
        plant_costs.append(plant)
        bare_costs.append(bare)
        ratios.append(plant / bare)
        if other is not None:
            against.append(cost(other)[0])
    ratio = statistics.median(ratios)
    print(f"scenario: {scenario.name} (plant dt {scenario.run.dt:g} s, control {scenario.run.control_rate:g} Hz, "
          f"{'with' if args.with_files else 'without'} file writing)")
    print(f"plant:  {1e3 * statistics.median(plant_costs):.2f} ms per simulated second")
    print(f"bare mj_step at 1 ms: {1e3 * statistics.median(bare_costs):.2f} ms per simulated second")
    print(f"ratio plant / bare: {ratio:.2f} (median of {args.repeats}; per repeat: "
          f"{', '.join(f'{r:.2f}' for r in ratios)}; target <= {args.target:g})")
    if alone is not None:
        p, b, a = (statistics.median(x) for x in (plant_costs, bare_costs, alone))
        print(f"where the time goes (medians, per simulated second): MuJoCo {1e3 * b:.2f} ms ({b / p:.0%}); "
              f"hydraulics, sensors and recording {1e3 * (a - b):.2f} ms ({(a - b) / p:.0%}; the plant with a held "
              f"action, {a / b:.2f} x bare); the controller {1e3 * (p - a):.2f} ms ({(p - a) / p:.0%})")
        k = kernel_alone_per_sim_second(scenario, sim.controller, args.repeats)
        if k is not None:
            print(f"the controller's kernel alone, replayed on the run's readings (it ends in the run's state): "
                  f"{1e3 * k:.2f} ms per simulated second (median of {args.repeats}); the controller's share above "
                  f"is {(p - a) / k:.2f} x that (it also holds the moving plant's extra cost and the caches the "
                  f"plant's steps leave the kernel)")
    if against:
        # the fastest repeat of each: on a shared machine the least disturbed one (medians of the pairs' ratios
        # swung 0.8-1.4 here)
        print(f"plant / plant with {' '.join(args.against)}: {min(plant_costs) / min(against):.3f} (fastest of "
              f"{args.repeats} each; median of the pairs' ratios "
              f"{statistics.median(p / a for p, a in zip(plant_costs, against)):.3f})")
    return 0 if ratio <= args.target else 1


if __name__ == "__main__":
    sys.exit(main())
