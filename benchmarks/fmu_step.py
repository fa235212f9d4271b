"""Cost of one communication step of the exported plant FMU driven from FMPy, against the same control
period inside `boomsim run`.

    uv run --extra fmi python benchmarks/fmu_step.py [SCENARIO.toml] [--repeats N] [--steps N]

The scenario's plant is exported (`boomsim fmu export`) and stepped the way an FMI master steps it: per
communication step (one control period) fmi2SetReal of the active joints' commands, fmi2DoStep, fmi2GetReal
of the rig's sensor readings (what a controller reads), replaying the commands its own controller gave in
a `boomsim run` of the scenario. Against: a control period of `boomsim run` itself (the whole run's wall
time over its control samples: plant and compiled controller, no Python per sample), and, printed beside
it, a run of the same plant with the held action alone (the plant's share), and the floor of the FMI
layers themselves: a pythonfmu FMU with the same inputs and outputs whose step does nothing, stepped the
same way (FMPy's ctypes calls and pythonfmu's C++ and Python wrappers, which boomsim does not control).
Interleaved in this process, median of the repeats. Target (the FMI issue): FMU step / `boomsim run`
period <= 3.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = ROOT / "scenarios" / "paper_boom_50lb.toml"


_NULL = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class NullStep(Fmi2Slave):
    """The same variables, nothing done: what the FMI layers cost by themselves."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.values = {}
        for name in INPUTS:
            self.values[name] = 0.0
            self.register_variable(Real(name, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                                        start=0.0, getter=lambda n=name: self.values[n],
                                        setter=lambda v, n=name: self.values.__setitem__(n, v)), nested=False)
        for name in OUTPUTS:
            self.values[name] = 0.0
            self.register_variable(Real(name, causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                                        getter=lambda n=name: self.values[n]), nested=False)

    def do_step(self, t, h):
        return True
'''


def null_fmu(folder: Path, inputs: list[str], outputs: list[str]) -> Path:
    from pythonfmu import FmuBuilder

    script = folder / "NullStep.py"
    script.write_text(f"INPUTS = {inputs!r}\nOUTPUTS = {outputs!r}\n" + _NULL)
    return FmuBuilder.build_FMU(script, dest=folder / "NullStep.fmu")


def fmu_step_cost(path: Path, commands: np.ndarray, names: list[str], sensors: list[str], dt: float) -> float:
    """Seconds per communication step of dt over the rows of `commands` (one instance, from t = 0)."""
    import fmpy
    from fmpy.fmi2 import FMU2Slave

    md = fmpy.read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(path)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    u_vr, y_vr = [vr[n] for n in names], [vr[n] for n in sensors]
    rows = [r.tolist() for r in commands]
    t0 = time.perf_counter()
    for k, u in enumerate(rows):
        fmu.setReal(u_vr, u)
        fmu.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
        fmu.getReal(y_vr)
    cost = (time.perf_counter() - t0) / len(rows)
    fmu.terminate()
    fmu.freeInstance()
    return cost


def run_period(scenario, controller=None) -> float:
    """Wall seconds per control sample of a whole run (`Simulation.run`, no files)."""
    from boomsim.cosim import Simulation

    sim = Simulation(scenario, controller=controller)
    t0 = time.perf_counter()
    result = sim.run(keep=False)
    assert result.summary["status"] == "completed", result.summary["message"]
    return (time.perf_counter() - t0) / (round(scenario.run.duration / scenario.run.dt) // sim.n_ctrl + 1)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("scenario", nargs="?", default=str(DEFAULT))
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=3000, help="communication steps per repeat")
    ap.add_argument("--target", type=float, default=3.0)
    args = ap.parse_args()

    from boomsim.cosim import Simulation
    from boomsim.fmi.export import export_plant, plant_spec
    from boomsim.held import HeldAction
    from boomsim.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    every = load_scenario(args.scenario, [f"run.record_rate={scenario.run.control_rate}"])
    reference = Simulation(every).run()              # the commands to replay, one row per control sample
    spec, _ = plant_spec(Path(args.scenario))
    names = [n for n, *_ in spec["inputs"] if not n.startswith("tip.")]
    sensors = [n for n, *_ in spec["sensors"]]
    cols = [reference.columns.index(n.replace("u_spool_V", "u_v1_V")) for n in names]
    commands = reference.signals[:args.steps, cols]
    with tempfile.TemporaryDirectory() as tmp:
        path = export_plant(Path(args.scenario), Path(tmp) / "plant.fmu")
        null = null_fmu(Path(tmp), names, sensors)
        fmu_step_cost(path, commands[:200], names, sensors, spec["control_dt"])          # warm-up: imports, numba caches
        run_period(scenario)
        fmu, run, held, floor = [], [], [], []
        for _ in range(args.repeats):
            fmu.append(fmu_step_cost(path, commands, names, sensors, spec["control_dt"]))
            floor.append(fmu_step_cost(null, commands, names, sensors, spec["control_dt"]))
            run.append(run_period(scenario))
            held.append(run_period(scenario, HeldAction(scenario.task, scenario.cylinder_names, "volts",
                                                        valve_block=spec["valve_block"])))
    ratios = [a / b for a, b in zip(fmu, run)]
    ratio = statistics.median(ratios)
    print(f"scenario: {scenario.name}, communication step = control period {spec['control_dt']:g} s "
          f"({round(spec['control_dt'] / scenario.run.dt)} plant steps), {len(names)} inputs, {len(sensors)} "
          "sensor outputs read per step")
    print(f"FMU step from FMPy (setReal, doStep, getReal): {1e6 * statistics.median(fmu):.1f} us; boomsim run's "
          f"control period ({scenario.controller}): {1e6 * statistics.median(run):.1f} us; the plant alone "
          f"(held action, compiled loop): {1e6 * statistics.median(held):.1f} us")
    print(f"ratio FMU step / boomsim run period: {ratio:.2f} (median of {args.repeats}; per repeat: "
          f"{', '.join(f'{x:.2f}' for x in ratios)}; target <= {args.target:g})")
    print(f"where the FMU step goes: FMPy and pythonfmu's layers (the same calls on an FMU that does nothing) "
          f"{1e6 * statistics.median(floor):.1f} us = {statistics.median(floor) / statistics.median(run):.2f} x the "
          f"run period; boomsim's own step (the rest) {1e6 * (statistics.median(fmu) - statistics.median(floor)):.1f} us")
    return 0 if ratio <= args.target else 1


if __name__ == "__main__":
    sys.exit(main())
