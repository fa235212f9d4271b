"""FMI co-simulation both ways, checked with FMPy (a client nobody here wrote): the exported plant replays
`boomsim run` sample for sample, an FMU controller scores as the controller it copies, bad input exits 2."""

import json
import re
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
pytest.importorskip("pythonfmu")

from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.fmi3 import FMU3Slave, fmi3LogMessageCallback  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402
from pythonfmu import FmuBuilder  # noqa: E402

import controllers  # noqa: E402
from boomsim.cli import main  # noqa: E402
from boomsim.errors import InputError  # noqa: E402
from boomsim.cosim import Simulation  # noqa: E402
from boomsim.fmi.export import export_plant  # noqa: E402
from boomsim.output import read_signals  # noqa: E402
from boomsim.scenario import load_scenario  # noqa: E402
from controllers.base import SensorReadings  # noqa: E402
from controllers.fmu import FmuLog  # noqa: E402

from conftest import ROOT, SCENARIOS, assert_input_error  # noqa: E402

PAPER = SCENARIOS / "paper_boom_50lb.toml"
EVERY_SAMPLE = ["run.record_rate=1000"]          # a signal row at every control sample: compare each one
PID_NO_HOLD = ['control.controller="pid"', "control.pid.modes.hold_band=0.0"]


class Plant:
    """The exported plant driven through FMPy's FMU2Slave, as any FMI master drives it."""

    SLAVE = FMU2Slave
    REAL_GET, REAL_SET, INT_SET = "getReal", "setReal", "setInteger"      # the FMI 2.0 names of the value calls

    def __init__(self, path: Path, name: str = "plant", start_values: dict | None = None,
                 stop_time: float | None = None):
        md = fmpy.read_model_description(str(path), validate=True)
        self.md = md
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.dt = md.defaultExperiment.stepSize and float(md.defaultExperiment.stepSize)
        self.fmu = self.SLAVE(guid=md.guid, unzipDirectory=fmpy.extract(str(path)),
                              modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.instantiate()
        self.start(start_values, stop_time)

    def instantiate(self):
        self.log = FmuLog(fmpy)
        self.fmu.instantiate(callbacks=self.log.callbacks, loggingOn=True)

    def start(self, start_values=None, stop_time=None):
        self.fmu.setupExperiment(startTime=0.0, stopTime=stop_time)
        self.fmu.enterInitializationMode()
        self.set_start(start_values)
        self.fmu.exitInitializationMode()

    def set_start(self, start_values) -> None:
        for name, value in (start_values or {}).items():
            setter = self.INT_SET if name == "run.seed" else self.REAL_SET
            getattr(self.fmu, setter)([self.vr[name]], [value])

    def get(self, names) -> np.ndarray:
        return np.array(getattr(self.fmu, self.REAL_GET)([self.vr[n] for n in names]))

    def step(self, t: float, inputs: dict) -> None:
        if inputs:
            getattr(self.fmu, self.REAL_SET)([self.vr[n] for n in inputs], list(inputs.values()))
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=self.dt)

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


class Plant3(Plant):
    """The FMI 3.0 export driven through FMPy's FMU3Slave: the same calls under FMI 3.0's names."""

    SLAVE = FMU3Slave
    REAL_GET, REAL_SET, INT_SET = "getFloat64", "setFloat64", "setInt64"

    def instantiate(self):
        self.messages = []
        self.fmu.instantiate(loggingOn=True, logMessage=fmi3LogMessageCallback(self._log))

    def _log(self, env, status, category, message):
        if status >= 2:
            self.messages.append(message.decode("utf-8", "replace").strip())

    def start(self, start_values=None, stop_time=None):
        self.fmu.enterInitializationMode(startTime=0.0, stopTime=stop_time)
        self.set_start(start_values)
        self.fmu.exitInitializationMode()
        self.fmu.enterStepMode()


@pytest.fixture(scope="module")
def paper_fmu(tmp_path_factory) -> Path:
    return export_plant(PAPER, tmp_path_factory.mktemp("fmu") / "arm.fmu")


@pytest.fixture(scope="module")
def paper_fmu3(tmp_path_factory) -> Path:
    return export_plant(PAPER, tmp_path_factory.mktemp("fmu3") / "arm3.fmu", fmi_version="3")


@pytest.fixture(scope="module")
def paper_run():
    return Simulation(load_scenario(PAPER, EVERY_SAMPLE)).run()


@pytest.fixture(scope="module")
def pid_fmu(tmp_path_factory) -> Path:
    """The example controller FMU, built here with pythonfmu as its docstring says."""
    return FmuBuilder.build_FMU(ROOT / "docs" / "examples" / "fmu_pid_controller.py",
                                dest=tmp_path_factory.mktemp("pid") / "BoomPid.fmu")


def _signal_names(md):
    return [v.name for v in md.modelVariables if v.name.startswith("signals.")]


def test_model_description_passes_fmpy_validation_with_units_and_ranges(paper_fmu):
    assert validate_fmu(str(paper_fmu)) == []
    md = fmpy.read_model_description(str(paper_fmu), validate=True)
    assert md.fmiVersion == "2.0" and md.coSimulation is not None
    assert float(md.defaultExperiment.stepSize) == 1e-3 and float(md.defaultExperiment.stopTime) == 10.0
    defined = {u.name for u in md.unitDefinitions}
    by_name = {v.name: v for v in md.modelVariables}
    for v in md.modelVariables:
        assert v.causality in ("input", "output", "parameter") and v.variability and v.description, v.name
        assert v.unit is None or v.unit in defined, v.name
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    assert inputs == [f"boom.u_v{k}_V" for k in range(1, 6)] + ["tip.fx_N", "tip.fy_N", "tip.fz_N"]
    assert by_name["sensors.boom.p_head_Pa"].unit == "Pa" and by_name["signals.boom.q_rad"].unit == "rad"
    assert by_name["signals.boom.q_v3_m3_s"].unit == "m3/s" and by_name["signals.energy.supply_cp_J"].unit == "J"
    payload = by_name["plant.payload"]          # the declaration's unit and range, the scenario's value
    assert (payload.unit, float(payload.min), float(payload.max), float(payload.start)) == ("kg", 0.0, 200.0, 22.68)
    beta = by_name["hydraulics.fluid.bulk_modulus"]
    assert (beta.unit, float(beta.start)) == ("Pa", 7.5e8)
    assert by_name["run.seed"].type == "Integer" and int(by_name["run.seed"].start) == 1
    # the signals: every column of signals.parquet but time and the commands (which are the inputs)
    from boomsim.cosim import signal_names
    columns = [c for c in signal_names(("swing", "boom", "stick"), ()) if c != "time_s" and ".u_v" not in c]
    assert [n[len("signals."):] for n in _signal_names(md)] == columns


def test_fmi3_model_description_passes_fmpy_validation_with_time_units_and_ranges(paper_fmu3, paper_fmu):
    """The FMI 3.0 export: the same variables as the FMI 2.0 one, after FMI 3.0's independent variable."""
    assert validate_fmu(str(paper_fmu3)) == []
    md = fmpy.read_model_description(str(paper_fmu3), validate=True)
    assert md.fmiVersion == "3.0" and md.coSimulation is not None
    assert md.coSimulation.canHandleVariableCommunicationStepSize
    assert float(md.defaultExperiment.stepSize) == 1e-3 and float(md.defaultExperiment.stopTime) == 10.0
    time, *rest = md.modelVariables
    assert (time.name, time.causality, time.valueReference, time.unit) == ("time", "independent", 0, "s")
    md2 = fmpy.read_model_description(str(paper_fmu))
    assert [(v.name, v.causality, v.variability, v.unit, v.description) for v in rest] == \
        [(v.name, v.causality, v.variability, v.unit, v.description) for v in md2.modelVariables]
    defined = {u.name for u in md.unitDefinitions}
    assert all(v.unit is None or v.unit in defined for v in md.modelVariables)
    by_name = {v.name: v for v in md.modelVariables}
    payload = by_name["plant.payload"]
    assert (payload.type, float(payload.min), float(payload.max), float(payload.start)) == ("Float64", 0, 200, 22.68)
    seed = by_name["run.seed"]                   # FMI 3.0's Int64: the declaration's whole range
    assert (seed.type, int(seed.start), int(seed.max)) == ("Int64", 1, 2**63 - 1)


def test_fmi3_export_replays_the_run_bit_for_bit_and_resets(paper_fmu3, paper_run):
    """FMPy's FMU3Slave with pv-arc's commands of `boomsim run`: every true-state output equals the run's
    signal at every sample; after fmi3Reset the first samples again, bit for bit."""
    cols = paper_run.columns
    rows = paper_run.signals
    plant = Plant3(paper_fmu3)
    names = _signal_names(plant.md)
    at = [cols.index(n[len("signals."):]) for n in names]
    cmd = [cols.index(f"boom.u_v{k}_V") for k in range(1, 6)]
    inputs = [f"boom.u_v{k}_V" for k in range(1, 6)]

    def replay(n):
        mismatched = []
        for k, row in enumerate(rows[:n]):
            if not np.array_equal(plant.get(names), row[at]):
                mismatched.append(k)
            assert plant.fmu.getFloat64([0])[0] == pytest.approx(row[0], abs=1e-12)
            if k < len(rows) - 1:
                plant.step(row[0], dict(zip(inputs, row[cmd].tolist())))
        return mismatched

    assert replay(len(rows)) == []
    plant.fmu.reset()
    plant.start()
    assert replay(1500) == []                    # through the start of the extension
    with pytest.raises(Exception, match="fmi3DoStep"):
        plant.fmu.doStep(currentCommunicationPoint=1.5, communicationStepSize=1.5e-3)
    assert "whole number of control periods" in plant.messages[-1]
    plant.close()


def test_an_fmi2_and_an_fmi3_plant_step_side_by_side_in_one_host(paper_fmu, paper_fmu3):
    """Each FMU's script is a module of its own name: the second loaded does not get the first's slave."""
    plants = [Plant(paper_fmu, "two"), Plant3(paper_fmu3, "three")]
    for k in range(100):
        for plant in plants:
            plant.step(k * 1e-3, {"boom.u_v2_V": 6.0, "boom.u_v5_V": 6.0})
    q = [plant.get(["signals.boom.q_rad"])[0] for plant in plants]
    for plant in plants:
        plant.close()
    assert q[0] == q[1] and q[0] > -0.3 + 1e-3                 # the same plant, moved the same


def test_fmi3_parameters_reach_the_plant_and_bad_ones_fail_the_step(paper_fmu3):
    held = Plant3(paper_fmu3, "held")
    light = Plant3(paper_fmu3, "light", start_values={"plant.payload": 0.0})
    p = [plant.get(["signals.boom.p_head_Pa"])[0] for plant in (held, light)]
    assert p[1] < p[0] - 3e5                     # a lighter payload needs less head pressure to hold
    held.close()
    light.close()
    bad = Plant3(paper_fmu3, "bad", start_values={"plant.payload": 500.0})
    with pytest.raises(Exception, match="fmi3DoStep"):
        bad.step(0.0, {})
    assert "plant.payload" in bad.messages[-1] and "[0, 200] kg" in bad.messages[-1]
    bad.close()


def test_fmi3_from_the_command_line_and_its_bad_input(paper_fmu3, tmp_path, capsys):
    out = tmp_path / "arm3.fmu"
    assert main(["fmu", "export", str(PAPER), "--out", str(out), "--fmi-version", "3"]) == 0
    assert "FMI 3.0" in capsys.readouterr().out
    assert fmpy.read_model_description(str(out)).fmiVersion == "3.0"
    with pytest.raises(SystemExit) as bad:
        main(["fmu", "export", str(PAPER), "--out", str(out), "--fmi-version", "4"])
    assert bad.value.code == 2 and "--fmi-version" in capsys.readouterr().err
    with pytest.raises(InputError, match="--fmi-version"):
        export_plant(PAPER, out, fmi_version="3.0")
    # an FMI 3.0 FMU is not taken as a controller: boomsim runs FMI 2.0 controller FMUs
    message = assert_input_error(main(["check", str(PAPER), "--set", f'control.controller="fmu:{paper_fmu3}"']),
                                 capsys, "control.controller")
    assert "FMI 3.0" in message


def test_exported_plant_replays_the_run_bit_for_bit(paper_fmu, paper_run):
    """FMPy drives the FMU with the commands pv-arc gave in `boomsim run`: every true-state output equals the
    run's signal at every sample of the 10 s cycle (the same compiled loop, seed and sensor noise)."""
    cols = paper_run.columns
    rows = paper_run.signals
    assert len(rows) == 10001
    plant = Plant(paper_fmu)
    names = _signal_names(plant.md)
    at = [cols.index(n[len("signals."):]) for n in names]
    cmd = [cols.index(f"boom.u_v{k}_V") for k in range(1, 6)]
    inputs = [f"boom.u_v{k}_V" for k in range(1, 6)]
    mismatched = []
    for k, row in enumerate(rows):
        y = plant.get(names)
        if not np.array_equal(y, row[at]):
            mismatched.append(k)
        if k < len(rows) - 1:
            plant.step(row[0], dict(zip(inputs, row[cmd].tolist())))
    plant.close()
    assert mismatched == []
    assert np.ptp(rows[:, cols.index("boom.q_rad")]) > 0.6          # the cycle moved the boom


def test_pv_arc_on_the_fmus_sensors_commands_what_it_commanded_in_the_run(paper_fmu, paper_run):
    """The closed loop through FMI: pv-arc reads the FMU's sensor outputs, its commands go back in; they equal
    its commands in `boomsim run`, so the sensor outputs are the run's readings (noise, quantisation)."""
    s = load_scenario(PAPER)
    info = Simulation(s).info
    ctrl = controllers.make("pv-arc", s.controller_params, info, s.task)
    ctrl.reset(info)
    plant = Plant(paper_fmu)
    n = len(info.cylinders)
    readings = SensorReadings(n)
    sensor_names = [f"sensors.{c}.q_rad" for c in info.cylinders] + [f"sensors.{c}.p_head_Pa" for c in info.cylinders] \
        + [f"sensors.{c}.p_rod_Pa" for c in info.cylinders] + ["sensors.supply.p_Pa"]
    volts = np.zeros((n, 5))
    inputs = [f"boom.u_v{k}_V" for k in range(1, 6)]
    cols = paper_run.columns
    cmd = [cols.index(f"boom.u_v{k}_V") for k in range(1, 6)]
    steps = 3000                                 # the extension and the stop
    got = np.zeros((steps, 5))
    for k in range(steps):
        t = k * 1e-3
        readings.values[:] = plant.get(sensor_names)
        readings.t = t
        ctrl.step(t, readings, volts)
        got[k] = volts[1]
        plant.step(t, dict(zip(inputs, volts[1].tolist())))
    plant.close()
    assert np.array_equal(got, paper_run.signals[:steps][:, cmd])
    assert np.max(got[:, 1]) > 1.0               # valve 2 opened: the extension was driven


def test_fmpy_simulate_fmu_parameters_and_inputs(paper_fmu):
    """FMPy's own simulate_fmu: shut valves hold the boom (its leak aside); a lighter payload needs less head
    pressure to hold; opening valves 2 and 5 raises the boom."""
    out = ["signals.boom.q_rad", "signals.boom.p_head_Pa", "sensors.boom.q_rad"]
    held = fmpy.simulate_fmu(str(paper_fmu), stop_time=1.0, step_size=1e-3, output_interval=1e-3, output=out)
    assert len(held) == 1001 and held["time"][-1] == pytest.approx(1.0)
    assert np.max(np.abs(held["signals.boom.q_rad"] - (-0.3))) < 2e-3
    light = fmpy.simulate_fmu(str(paper_fmu), stop_time=0.2, step_size=1e-3, output_interval=1e-3, output=out,
                              start_values={"plant.payload": 0.0})
    assert light["signals.boom.p_head_Pa"][0] < held["signals.boom.p_head_Pa"][0] - 3e5
    signal = np.array([(0.0, 0.0, 0.0), (0.1, 0.0, 0.0), (0.1, 8.0, 8.0), (1.0, 8.0, 8.0)],
                      dtype=[("time", float), ("boom.u_v2_V", float), ("boom.u_v5_V", float)])
    raised = fmpy.simulate_fmu(str(paper_fmu), stop_time=1.0, step_size=1e-3, output_interval=1e-3, output=out,
                               input=signal)
    assert raised["signals.boom.q_rad"][-1] > -0.3 + 0.1


def test_reset_and_a_second_instance_give_the_same_outputs(paper_fmu):
    names = ["sensors.boom.q_rad", "sensors.boom.p_head_Pa", "signals.boom.q_rad", "signals.energy.supply_cp_J"]

    def drive(plant):
        ys = []
        for k in range(400):
            plant.step(k * 1e-3, {"boom.u_v2_V": 6.0 if k > 50 else 0.0, "boom.u_v5_V": 6.0 if k > 50 else 0.0,
                                  "tip.fz_N": -50.0})
            ys.append(plant.get(names))
        return np.array(ys)

    a = Plant(paper_fmu, "a")
    first = drive(a)
    a.fmu.reset()
    a.start()
    again = drive(a)
    b = Plant(paper_fmu, "b")
    other = drive(b)
    a.close()
    b.close()
    assert np.array_equal(first, again) and np.array_equal(first, other)
    assert first[-1, 2] > -0.3 + 0.02            # it moved, so equality says something


def test_tip_force_input_acts_on_the_payload(paper_fmu):
    plant = Plant(paper_fmu)
    plant.step(0.0, {})
    p0 = plant.get(["signals.boom.p_head_Pa"])[0]
    for k in range(1, 300):                       # a downward push, valves shut: the head pressure carries it
        plant.step(k * 1e-3, {"tip.fz_N": -200.0})
    p1 = plant.get(["signals.boom.p_head_Pa"])[0]
    plant.close()
    assert p1 > p0 + 3e5


def test_step_size_the_end_of_the_run_and_bad_parameters_are_fmi_errors(paper_fmu):
    """Each refused with the reason in the FMU's log, and the instance stays sound to terminate and free
    (an exception out of a pythonfmu slave would corrupt the host's memory)."""
    plant = Plant(paper_fmu)
    with pytest.raises(Exception, match="fmi2DoStep failed"):
        plant.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1.5e-3)
    assert "whole number of control periods" in plant.log.last()
    plant.step(0.0, {})                          # a step of the right size still goes
    plant.close()
    short = Plant(paper_fmu, "short", stop_time=0.01)       # the experiment's stop time is the run's duration
    short.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)      # ten samples at once
    assert short.get(["signals.boom.q_rad"])[0] == pytest.approx(-0.3, abs=1e-3)
    with pytest.raises(Exception, match="fmi2DoStep failed"):
        short.fmu.doStep(currentCommunicationPoint=0.01, communicationStepSize=1e-3)
    assert "past the end of the run" in short.log.last()
    short.close()
    bad = Plant(paper_fmu, "bad", start_values={"plant.payload": 500.0})
    with pytest.raises(Exception, match="fmi2DoStep failed"):
        bad.step(0.0, {})
    assert "plant.payload" in bad.log.last() and "[0, 200] kg" in bad.log.last()
    bad.close()


@pytest.mark.slow
def test_spool_plant_replays_the_pid_run(tmp_path):
    """Behind a four-way spool the input is the signed spool command (the held action's spool path)."""
    path = export_plant(PAPER, tmp_path / "spool.fmu", PID_NO_HOLD)
    md = fmpy.read_model_description(str(path))
    assert [v.name for v in md.modelVariables if v.causality == "input"][0] == "boom.u_spool_V"
    run = Simulation(load_scenario(PAPER, EVERY_SAMPLE + PID_NO_HOLD)).run()
    cols = run.columns
    plant = Plant(path)
    at = cols.index("boom.q_rad")
    u = cols.index("boom.u_v1_V")                # column 0 of the command row: the spool's
    q = []
    for row in run.signals:
        q.append(plant.get(["signals.boom.q_rad"])[0])
        if row[0] < 10.0:
            plant.step(row[0], {"boom.u_spool_V": row[u]})
    plant.close()
    assert np.array_equal(np.array(q), run.signals[:, at])
    assert np.min(run.signals[:, u]) < 0.0 < np.max(run.signals[:, u])   # both signs were driven


def test_fmu_pid_controller_scores_as_the_builtin_pid(pid_fmu, tmp_path, capsys):
    """The example PID, an FMU built with pythonfmu, runs the paper cycle as a boomsim controller; its law is
    the built-in pid's (hold off), so every number of the summary is the same, bit for bit."""
    fmu_out, pid_out = tmp_path / "fmu", tmp_path / "pid"
    assert main(["run", str(PAPER), "--out", str(fmu_out), "--quiet", "--no-recording",
                 "--set", f'control.controller="fmu:{pid_fmu}"']) == 0
    assert main(["run", str(PAPER), "--out", str(pid_out), "--quiet", "--no-recording",
                 *sum((["--set", s] for s in PID_NO_HOLD), [])]) == 0
    a = json.loads((fmu_out / "summary.json").read_text())
    b = json.loads((pid_out / "summary.json").read_text())
    assert a["controller"] == "fmu:BoomPid.fmu" and a["valve_block"] == "four_way_spool"
    b["energy"].pop("per_mode_cp_J")             # the built-in one reports its (one) mode; an FMU has none
    assert a["energy"] == b["energy"]
    assert a["joints"]["boom"]["max_abs_error_rad"] == b["joints"]["boom"]["max_abs_error_rad"]
    assert a["joints"]["boom"]["rms_error_rad"] == b["joints"]["boom"]["rms_error_rad"]
    assert a["joints"]["boom"]["max_abs_error_rad"] < 0.05          # it tracked
    sa, sb = read_signals(fmu_out / "signals.parquet"), read_signals(pid_out / "signals.parquet")
    assert np.array_equal(sa["boom.u_v1_V"], sb["boom.u_v1_V"])
    assert np.array_equal(sa["ctrl.boom.q_ref_rad"], sb["ctrl.boom.q_ref_rad"])


def _fmu_from(tmp_path: Path, source: str, name: str) -> Path:
    script = tmp_path / f"{name}.py"
    script.write_text(textwrap.dedent(source))
    return FmuBuilder.build_FMU(script, dest=tmp_path / f"{name}.fmu")


_FAILING = """
    from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

    class {name}(Fmi2Slave):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.q = 0.0
            self.u = 0.0
            self.register_variable(Real("{input}", causality=Fmi2Causality.input,
                                        variability=Fmi2Variability.continuous, start=0.0,
                                        getter=lambda: self.q, setter=lambda v: setattr(self, "q", v)),
                                   nested=False)
            self.register_variable(Real("boom.u_spool_V", causality=Fmi2Causality.output,
                                        variability=Fmi2Variability.discrete, getter=lambda: self.u), nested=False)

        def do_step(self, t, h):
            if t >= 0.5:
                raise RuntimeError("the controller's solver failed at t = 0.5 s")
            return True
"""


def test_an_fmu_that_fails_mid_run_fails_the_run_and_keeps_its_files(tmp_path, capsys):
    fmu = _fmu_from(tmp_path, _FAILING.format(name="Failing", input="sensors.boom.q_rad"), "Failing")
    out = tmp_path / "run"
    code = main(["run", str(PAPER), "--out", str(out), "--quiet", "--no-recording",
                 "--set", f'control.controller="fmu:{fmu}"'])
    assert code == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed"
    assert "doStep failed" in summary["message"] and "solver failed" in summary["message"]
    assert read_signals(out / "signals.parquet")["time_s"][-1] == pytest.approx(0.499)     # the last sample before


def test_bad_fmu_input_exits_2_naming_what_is_wrong(tmp_path, capsys, pid_fmu):
    bench = SCENARIOS / "bench_orifice_flow.toml"
    assert_input_error(main(["fmu", "export", str(bench), "--out", str(tmp_path / "b.fmu")]), capsys, "kind")
    assert_input_error(main(["fmu", "export", str(PAPER), "--out", str(tmp_path / "p.fmu"),
                             "--set", 'task.passive=["swing", "boom", "stick"]']),
                       capsys, "task.passive")
    assert_input_error(main(["fmu", "export", str(PAPER), "--out", str(tmp_path / "p.zip")]), capsys, "--out")
    assert_input_error(main(["fmu", "export", str(PAPER), "--set", "plant.payload=-1"]), capsys, "plant.payload")

    def check(controller: str, field: str, *sets: str) -> str:
        args = ["check", str(PAPER), "--set", f'control.controller="fmu:{controller}"']
        for s in sets:
            args += ["--set", s]
        return assert_input_error(main(args), capsys, field)

    assert "no such file" in check(str(tmp_path / "none.fmu"), "control.controller")
    junk = tmp_path / "junk.fmu"
    junk.write_text("not a zip")
    assert "not a valid FMU" in check(str(junk), "control.controller")
    me = tmp_path / "me.fmu"                      # the same FMU, described as model exchange only
    with zipfile.ZipFile(pid_fmu) as src, zipfile.ZipFile(me, "w") as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = re.sub(rb"<CoSimulation[^>]*>", b'<ModelExchange modelIdentifier="BoomPid"/>', data)
            dst.writestr(item, data)
    assert "model-exchange" in check(str(me), "control.controller")
    other = tmp_path / "win.fmu"                  # the same FMU with the Windows binary only
    with zipfile.ZipFile(pid_fmu) as src, zipfile.ZipFile(other, "w") as dst:
        for item in src.infolist():
            if not item.filename.startswith("binaries/linux64/"):
                dst.writestr(item, src.read(item.filename))
    assert "no binary for this machine" in check(str(other), "control.controller")
    wrong = _fmu_from(tmp_path, _FAILING.format(name="Wrong", input="sensors.elbow.q_rad"), "Wrong")
    assert "sensors.elbow.q_rad" in check(str(wrong), "control.controller")
    assert "stick.u_spool_V" in check(str(pid_fmu), "control.controller", 'task.passive=["swing"]')
    assert "ki, kp, kv" in check(str(pid_fmu), "control.fmu.parameters.gain", "control.fmu.parameters={gain=1.0}")
    assert "a number" in check(str(pid_fmu), "control.fmu.parameters.kp", 'control.fmu.parameters={kp="high"}')


def test_fmu_parameters_from_the_scenario_reach_the_fmu(pid_fmu, tmp_path, capsys):
    """[control.fmu] parameters: a zero proportional and integral gain leaves only the feed-forward, which
    tracks far worse than the full PID."""
    out = tmp_path / "ff"
    assert main(["run", str(PAPER), "--out", str(out), "--quiet", "--no-recording", "--set", "run.duration=4.0",
                 "--set", f'control.controller="fmu:{pid_fmu}"', "--set",
                 "control.fmu.parameters={kp=0.0, ki=0.0}"]) == 0
    ff = json.loads((out / "summary.json").read_text())["joints"]["boom"]["max_abs_error_rad"]
    assert ff > 0.1


@pytest.mark.slow
def test_a_plain_fmpy_script_exits_cleanly(paper_fmu, paper_fmu3, tmp_path):
    """The FMU in a process of its own that imports only FMPy: run twice (instantiated, run, freed: the
    first plant freed before the second is built), the process prints its results and exits 0, FMI 2.0 and
    3.0. pythonfmu's binary resets a static it has already destroyed at exit (a count decremented in freed
    memory): without the release boomsim.fmi.unload registers, 5 of 10 such hosts aborted (1-3 in 100 with
    one run); the script also checks that the release was registered."""
    import subprocess
    import sys

    for fmu, runs in ((paper_fmu, 4), (paper_fmu3, 2)):
        script = tmp_path / "plain.py"
        script.write_text(textwrap.dedent(f"""
            import fmpy
            for _ in range(2):
                r = fmpy.simulate_fmu({str(fmu)!r}, stop_time=0.2, step_size=1e-3, output_interval=1e-3,
                                      output=["sensors.boom.q_rad"])
            from boomsim.fmi.unload import _registered
            print(len(r), len(_registered), flush=True)
        """))
        for _ in range(runs):
            out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
            assert (out.returncode, out.stdout.strip()) == (0, "201 2"), (out.returncode, out.stderr[-500:])


def test_the_exit_release_takes_only_a_loaded_pythonfmu_binary(tmp_path):
    from boomsim.fmi.unload import finalize_at_exit

    assert not finalize_at_exit(tmp_path / "none.so")          # not loaded: nothing is loaded for it
    assert not finalize_at_exit("libc.so.6")                  # loaded, but not pythonfmu's


@pytest.mark.slow
def test_an_fmu_controller_in_a_sweep_worker_scores_as_the_builtin_pid_on_every_plant(pid_fmu, tmp_path, capsys):
    """One worker process runs the FMU for several plants in turn (fmi2Reset between runs, the warm-up's
    instance reused): each row equals the built-in pid's on the same plant."""
    import pyarrow.parquet as pq

    sweep = tmp_path / "fmu_sweep.toml"
    sweep.write_text(f'name = "fmu_sweep"\nscenario = "{PAPER}"\ncontrollers = ["fmu:{pid_fmu}", "pid"]\n'
                     '[set]\n"run.duration" = 2.0\n"control.pid.modes.hold_band" = 0.0\n'
                     '[axes.payload]\nkey = "plant.payload"\nvalues = [0.0, 22.68, 45.36]\n')
    assert main(["sweep", str(sweep), "--out", str(tmp_path / "out"), "--workers", "1", "--quiet"]) == 0
    rows = pq.read_table(tmp_path / "out" / "results.parquet").to_pylist()
    assert len(rows) == 6 and all(r["status"] == "completed" for r in rows)
    by = {(r["controller"] == "pid", r["plant.payload"]): r for r in rows}
    for payload in (0.0, 22.68, 45.36):
        a, b = by[(False, payload)], by[(True, payload)]
        assert a["energy.supply_cp_J"] == b["energy.supply_cp_J"]
        assert a["joints.boom.max_abs_error_rad"] == b["joints.boom.max_abs_error_rad"]
    assert len({by[(True, p)]["energy.supply_ls_J"] for p in (0.0, 22.68, 45.36)}) == 3    # the plants differ


@pytest.mark.slow
def test_three_joints_export_takes_fifteen_cartridge_commands(tmp_path):
    path = export_plant(SCENARIOS / "three_joints_shared_supply.toml", tmp_path / "three.fmu")
    assert validate_fmu(str(path)) == []
    md = fmpy.read_model_description(str(path))
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    assert inputs[:15] == [f"{j}.u_v{k}_V" for j in ("swing", "boom", "stick") for k in range(1, 6)]
    plant = Plant(path)
    q0 = plant.get(["signals.stick.q_rad"])[0]
    for k in range(300):                          # the stick's supply -> head and rod -> tank open
        plant.step(k * 1e-3, {"stick.u_v2_V": 8.0, "stick.u_v5_V": 8.0})
    assert abs(plant.get(["signals.stick.q_rad"])[0] - q0) > 0.02
    plant.close()
