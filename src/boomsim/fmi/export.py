"""`boomsim fmu export`: a scenario's plant as an FMI 2.0 co-simulation FMU (built with pythonfmu).

The FMU carries the scenario (its table with the overrides applied, without its [control] table: the FMU's
master is the controller), the arm's model folder (URDF and hydraulics file, so that the FMU's plant does
not change with the installed model files) and the variable list (`boomsim.fmi.interface`); its code is
`boomsim.fmi.plant`, which the loading machine's Python must import: the FMU needs boomsim installed.
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
from pathlib import Path

from boomsim.errors import InputError

#: the FMU's model name: pythonfmu names its binaries and model identifier after it
MODEL_NAME = "BoomsimArm"

_SCRIPT = '''"""boomsim's plant as an FMU: the slave is boomsim.fmi.plant.PlantSlave (boomsim must be installed)."""
from boomsim.fmi.plant import PlantSlave, keep_alive

# pythonfmu's loader (0.7) releases this module's namespace once more than it holds it at every
# instantiation; a module without functions of its own then loses it at the second one
keep_alive(globals())


class {name}(PlantSlave):
    pass
'''


def _require_pythonfmu():
    try:
        from pythonfmu import FmuBuilder
    except ImportError:
        raise InputError("fmu export", "needs pythonfmu: pip install 'boomsim[fmi]'") from None
    return FmuBuilder


def plant_spec(path: Path, overrides=(), valve_block: str | None = None) -> tuple[dict, Path]:
    """The FMU's spec (`boomsim.fmi.plant`'s resources file) for a scenario file, and the model folder to
    pack; every check a run makes is made here (InputError)."""
    import controllers
    from boomsim.cosim import Simulation, valve_block_for
    from boomsim.fmi.interface import plant_parameters, signal_variables
    from boomsim.held import HeldAction
    from controllers.fmi_names import command_variables, sensor_variables
    from boomsim.scenario import VALVE_BLOCKS, apply_override, read_toml, scenario_from_table

    raw = read_toml(path, "scenario")
    for assignment in overrides:
        apply_override(raw, assignment)
    scenario = scenario_from_table(raw, path)
    if scenario.kind != "arm":
        raise InputError("kind", f"got {scenario.kind!r}; an FMU exports an arm's plant (kind = \"arm\"): the "
                         "bench's orifices are fixed, it has no commands to take")
    if valve_block is None:
        valve_block = scenario.hydraulics.valve_block
        if valve_block == "auto":
            valve_block = valve_block_for(scenario, controllers.controller_class(scenario.controller))
    elif valve_block not in VALVE_BLOCKS:
        raise InputError("--valve-block", f"got {valve_block!r}; allowed: {', '.join(VALVE_BLOCKS)}")
    held = HeldAction(scenario.task, scenario.cylinder_names, "volts", valve_block=valve_block)
    if not held.active:
        raise InputError("task.passive", "every joint is passive; an FMU takes the commands of the active joints, "
                         "so at least one must be active")
    sim = Simulation(scenario, controller=held)         # refuses what a run would refuse
    model = scenario.urdf.parent
    raw.pop("control", None)
    plant = raw.setdefault("plant", {})
    plant.pop("model", None)
    plant["urdf"] = f"model/{scenario.urdf.name}"
    if scenario.hydraulics_file.parent != model:
        raise InputError("plant.hydraulics", f"{scenario.hydraulics_file} is not in the URDF's folder {model}; "
                         "the FMU packs that one folder")
    plant["hydraulics"] = f"model/{scenario.hydraulics_file.name}"
    cylinders = scenario.cylinder_names
    inputs = command_variables(held.active, valve_block) + [
        (f"tip.f{a}_N", "N", f"external force on the payload mount along world {a}, added to the scenario's "
         "tip_force") for a in "xyz"]
    spec = dict(
        description=f"boomsim plant of scenario {scenario.name!r}: {scenario.description}".strip(),
        scenario=raw, valve_block=valve_block, cylinders=list(cylinders), active=list(held.active),
        control_dt=sim.n_ctrl * scenario.run.dt, duration=scenario.run.duration,
        inputs=inputs, sensors=sensor_variables(cylinders), signals=signal_variables(cylinders),
        parameters=plant_parameters(scenario))
    return spec, model


def export_plant(path: Path, out: Path, overrides=(), valve_block: str | None = None) -> Path:
    """Write the FMU of the scenario file's plant to `out` (a .fmu file); returns its path."""
    FmuBuilder = _require_pythonfmu()
    out = Path(out)
    if out.suffix != ".fmu":
        raise InputError("--out", f"got {str(out)!r}; allowed: a file name ending in .fmu")
    if out.is_dir():
        raise InputError("--out", f"{out} is a folder; allowed: a file name ending in .fmu")
    spec, model = plant_spec(Path(path), overrides, valve_block)
    from boomsim.fmi.plant import SPEC_FILE

    with tempfile.TemporaryDirectory(prefix="boomsim_fmu_") as tmp:
        tmp = Path(tmp)
        script = tmp / f"{MODEL_NAME}.py"
        script.write_text(_SCRIPT.format(name=MODEL_NAME), encoding="utf-8")
        (tmp / SPEC_FILE).write_text(json.dumps(spec, indent=1), encoding="utf-8")
        shutil.copytree(model, tmp / "model", ignore=shutil.ignore_patterns("__pycache__"))
        out.parent.mkdir(parents=True, exist_ok=True)
        path_before = list(sys.path)
        try:
            FmuBuilder.build_FMU(script, dest=out, project_files=[tmp / SPEC_FILE, tmp / "model"])
        finally:
            sys.path[:] = path_before                # the builder puts its script's folder on sys.path
            sys.modules.pop(MODEL_NAME, None)
    return out
