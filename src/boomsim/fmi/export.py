"""`boomsim fmu export`: a scenario's plant as an FMI 2.0 co-simulation FMU (built with pythonfmu) or an FMI 3.0
one (`--fmi-version 3`, built with pythonfmu3).

The FMU carries the scenario (its table with the overrides applied, without its [control] table: the FMU's
master is the controller), the arm's model folder (URDF and hydraulics file, so that the FMU's plant does
not change with the installed model files) and the variable list (`boomsim.fmi.interface`); its code is
`boomsim.fmi.plant` (FMI 2.0) or `boomsim.fmi.plant3` (FMI 3.0), which the loading machine's Python must
import: the FMU needs boomsim installed.
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
from pathlib import Path

from boomsim.errors import InputError

#: the FMU's model name, by FMI version: pythonfmu names its binaries, model identifier and script module
#: after it, and a process imports a module name once: an FMI 2.0 and an FMI 3.0 plant loaded in one host
#: under one name would both get the first one's slave class
MODEL_NAMES = {"2": "BoomsimArm", "3": "BoomsimArm3"}

#: the FMU's script, by FMI version: its head, and its model class's bases. pythonfmu's loader (0.7) releases
#: the script's namespace once more than it holds it at every instantiation (refcount 2, then freed memory,
#: measured; pythonfmu3's stays at 2), hence `keep_alive`. pythonfmu3 finds the model class by a base named
#: Fmi3Slave in its class statement, so that base is written out
_SLAVES = {
    "2": ("from boomsim.fmi.plant import PlantSlave, keep_alive\n\nkeep_alive(globals())", "PlantSlave"),
    "3": ("from pythonfmu3 import Fmi3Slave\n\nfrom boomsim.fmi.plant3 import PlantSlave3", "PlantSlave3, Fmi3Slave"),
}

_SCRIPT = '''"""boomsim's plant as an FMU: its slave is boomsim's (boomsim must be installed)."""
{head}


class {name}({bases}):
    pass
'''

#: the allowed `--fmi-version`s
FMI_VERSIONS = tuple(_SLAVES)


def _require_builder(fmi_version: str):
    """The FmuBuilder of the library that builds an FMU of that FMI version."""
    library = "pythonfmu" if fmi_version == "2" else "pythonfmu3"
    try:
        module = __import__(library)
    except ImportError:
        raise InputError("fmu export", f"needs {library}: pip install 'boomsim[fmi]'") from None
    return module.FmuBuilder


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


def export_plant(path: Path, out: Path, overrides=(), valve_block: str | None = None,
                 fmi_version: str = "2") -> Path:
    """Write the FMU of the scenario file's plant to `out` (a .fmu file), FMI 2.0 or 3.0 ("2", "3"); returns
    its path."""
    if fmi_version not in FMI_VERSIONS:
        raise InputError("--fmi-version", f"got {fmi_version!r}; allowed: {', '.join(FMI_VERSIONS)}")
    FmuBuilder = _require_builder(fmi_version)
    out = Path(out)
    if out.suffix != ".fmu":
        raise InputError("--out", f"got {str(out)!r}; allowed: a file name ending in .fmu")
    if out.is_dir():
        raise InputError("--out", f"{out} is a folder; allowed: a file name ending in .fmu")
    spec, model = plant_spec(Path(path), overrides, valve_block)
    from boomsim.fmi.slave import SPEC_FILE

    head, bases = _SLAVES[fmi_version]
    with tempfile.TemporaryDirectory(prefix="boomsim_fmu_") as tmp:
        tmp = Path(tmp)
        name = MODEL_NAMES[fmi_version]
        script = tmp / f"{name}.py"
        script.write_text(_SCRIPT.format(name=name, head=head, bases=bases), encoding="utf-8")
        (tmp / SPEC_FILE).write_text(json.dumps(spec, indent=1), encoding="utf-8")
        shutil.copytree(model, tmp / "model", ignore=shutil.ignore_patterns("__pycache__"))
        out.parent.mkdir(parents=True, exist_ok=True)
        path_before = list(sys.path)
        try:
            if fmi_version == "2":
                FmuBuilder.build_FMU(script, dest=out, project_files=[tmp / SPEC_FILE, tmp / "model"])
            else:        # pythonfmu3 names the file after the model (dest: a folder), and writes the
                         # step-size flag false unless told: the plant takes any whole number of periods
                built = FmuBuilder.build_FMU(script, dest=tmp / "built", project_files=[tmp / SPEC_FILE,
                                                                                      tmp / "model"],
                                             canHandleVariableCommunicationStepSize=True)
                shutil.move(built, out)
        finally:
            sys.path[:] = path_before                # the builder puts its script's folder on sys.path
            sys.modules.pop(name, None)
    return out
