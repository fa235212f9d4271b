"""Cost of one communication step of the exported plant FMU driven from FMPy, against the same control
period inside `boomsim run`.

    uv run --extra fmi python benchmarks/fmu_step.py [SCENARIO.toml] [--repeats N] [--steps N]

The scenario's plant is exported (`boomsim fmu export`) and stepped the way an FMI master steps it: per
communication step (one control period) fmi2SetReal of the active joints' commands, fmi2DoStep, fmi2GetReal
of the rig's sensor readings (what a controller reads), replaying the commands its own controller gave in
a `boomsim run` of the scenario. Two masters: one calling FMI's C functions through FMPy with its value
arrays made once (what a compiled master, Simulink's or a Modelica tool's, does: the ratio of record; the
FMI 3.0 export, pythonfmu3's, is stepped the same way through its fmi3 functions, printed beside), and
one through FMPy's Python methods (`setReal`, `getReal`), which build C arrays from Python lists at every
call (the Python master's own cost, printed beside). Against: a control period of `boomsim run` itself (the
whole run's wall time over its control samples: plant and compiled controller, no Python per sample), and,
printed beside it, a run of the same plant with the held action alone (the plant's share), and the floor of
the FMI layers themselves: a pythonfmu FMU with the same inputs and outputs whose step does nothing,
stepped the same way (pythonfmu's C++ and Python wrappers, which boomsim does not control). Interleaved in
this process, median of the repeats. Target (the FMI issue): FMU step / `boomsim run` period <= 3.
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


def fmu_step_cost(path: Path, commands: np.ndarray, names: list[str], sensors: list[str], dt: float,
                  python_api: bool = False) -> float:
    """Seconds per communication step of dt over the rows of `commands` (one instance, from t = 0): FMI's C
    functions called with arrays made once, or (`python_api`) FMPy's setReal / getReal on Python lists. An
    FMI 3.0 FMU is stepped through its C functions (fmi3SetFloat64, fmi3DoStep, fmi3GetFloat64)."""
    import fmpy

    md = fmpy.read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    u_vr, y_vr = [vr[n] for n in names], [vr[n] for n in sensors]
    nu, ny = len(u_vr), len(y_vr)
    if md.fmiVersion.startswith("3"):
        from ctypes import byref

        from fmpy.fmi3 import FMU3Slave, fmi3Boolean, fmi3Float64, fmi3True, fmi3ValueReference

        fmu = FMU3Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(path)),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
        fmu.instantiate()
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.enterStepMode()
        c_u_vr, c_y_vr = (fmi3ValueReference * nu)(*u_vr), (fmi3ValueReference * ny)(*y_vr)
        c_y = (fmi3Float64 * ny)()
        rows = [(fmi3Float64 * nu)(*r) for r in commands]
        flags = [byref(fmi3Boolean()) for _ in range(3)]
        end = byref(fmi3Float64())
        instance, set_f, do_step, get_f = fmu.component, fmu.fmi3SetFloat64, fmu.fmi3DoStep, fmu.fmi3GetFloat64
        t0 = time.perf_counter()
        for k, u in enumerate(rows):
            set_f(instance, c_u_vr, nu, u, nu)
            do_step(instance, k * dt, dt, fmi3True, *flags, end)
            get_f(instance, c_y_vr, ny, c_y, ny)
    else:
        from fmpy.fmi2 import FMU2Slave, fmi2Real, fmi2True, fmi2ValueReference

        fmu = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(path)),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        if python_api:
            rows = [r.tolist() for r in commands]
            t0 = time.perf_counter()
            for k, u in enumerate(rows):
                fmu.setReal(u_vr, u)
                fmu.doStep(currentCommunicationPoint=k * dt, communicationStepSize=dt)
                fmu.getReal(y_vr)
        else:
            c_u_vr, c_y_vr = (fmi2ValueReference * nu)(*u_vr), (fmi2ValueReference * ny)(*y_vr)
            c_y = (fmi2Real * ny)()
            rows = [(fmi2Real * nu)(*r) for r in commands]      # the master's own buffers, as a C master has
            component, set_real, do_step, get_real = fmu.component, fmu.fmi2SetReal, fmu.fmi2DoStep, fmu.fmi2GetReal
            t0 = time.perf_counter()
            for k, u in enumerate(rows):
                set_real(component, c_u_vr, nu, u)
                do_step(component, k * dt, dt, fmi2True)
                get_real(component, c_y_vr, ny, c_y)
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
        path3 = export_plant(Path(args.scenario), Path(tmp) / "plant3.fmu", fmi_version="3")
        null = null_fmu(Path(tmp), names, sensors)
        fmu_step_cost(path, commands[:200], names, sensors, spec["control_dt"])          # warm-up: imports, numba caches
        fmu_step_cost(path3, commands[:200], names, sensors, spec["control_dt"])
        run_period(scenario)
        fmu, fmu3, python_api, run, held, floor = [], [], [], [], [], []
        for _ in range(args.repeats):
            fmu.append(fmu_step_cost(path, commands, names, sensors, spec["control_dt"]))
            fmu3.append(fmu_step_cost(path3, commands, names, sensors, spec["control_dt"]))
            python_api.append(fmu_step_cost(path, commands, names, sensors, spec["control_dt"], python_api=True))
            floor.append(fmu_step_cost(null, commands, names, sensors, spec["control_dt"]))
            run.append(run_period(scenario))
            held.append(run_period(scenario, HeldAction(scenario.task, scenario.cylinder_names, "volts",
                                                        valve_block=spec["valve_block"])))
    ratios = [a / b for a, b in zip(fmu, run)]
    ratio = statistics.median(ratios)
    med = {k: statistics.median(v) for k, v in (("fmu", fmu), ("fmu3", fmu3), ("python_api", python_api), ("run", run),
                                                 ("held", held), ("floor", floor))}
    print(f"scenario: {scenario.name}, communication step = control period {spec['control_dt']:g} s "
          f"({round(spec['control_dt'] / scenario.run.dt)} plant steps), {len(names)} inputs, {len(sensors)} "
          "sensor outputs read per step")
    print(f"FMU step from FMPy (fmi2SetReal, fmi2DoStep, fmi2GetReal on arrays made once): {1e6 * med['fmu']:.1f} us; "
          f"boomsim run's control period ({scenario.controller}): {1e6 * med['run']:.1f} us; the plant alone "
          f"(held action, compiled loop): {1e6 * med['held']:.1f} us")
    print(f"ratio FMU step / boomsim run period: {ratio:.2f} (median of {args.repeats}; per repeat: "
          f"{', '.join(f'{x:.2f}' for x in ratios)}; target <= {args.target:g})")
    print(f"the FMI 3.0 export (pythonfmu3) the same way (fmi3SetFloat64, fmi3DoStep, fmi3GetFloat64): "
          f"{1e6 * med['fmu3']:.1f} us = {statistics.median(a / b for a, b in zip(fmu3, run)):.2f} x the run period")
    print(f"through FMPy's Python methods (setReal, doStep, getReal: C arrays built from lists at each call): "
          f"{1e6 * med['python_api']:.1f} us = {statistics.median(a / b for a, b in zip(python_api, run)):.2f} x "
          "the run period")
    print(f"where the FMU step goes: pythonfmu's layers (the same calls on an FMU that does nothing) "
          f"{1e6 * med['floor']:.1f} us = {med['floor'] / med['run']:.2f} x the run period; boomsim's own step "
          f"(the rest) {1e6 * (med['fmu'] - med['floor']):.1f} us")
    return 0 if ratio <= args.target else 1


if __name__ == "__main__":
    sys.exit(main())
