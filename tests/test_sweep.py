"""`boomsim sweep`: axes, validation, ids and resume, failure rows, determinism across executors, results."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from boomsim.cli import main
from boomsim.output import read_signals
from boomsim.sweep import NONDETERMINISTIC_COLUMNS, expand, load_sweep, run_sweep

from conftest import ROOT, SCENARIOS, assert_input_error

PAPER = SCENARIOS / "paper_boom_50lb.toml"


def _sweep(tmp_path: Path, body: str, name: str = "s") -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(f'name = "{name}"\nscenario = "{PAPER}"\n' + body)
    return path


SHORT = '[set]\n"run.duration" = 1.0\n'


def _table(folder: Path) -> dict:
    t = pq.read_table(folder / "results.parquet")
    return {c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names}


def test_axis_kinds_resolve_to_their_values(tmp_path):
    s = load_sweep(_sweep(tmp_path, """
[axes.a]
key = "plant.payload"
values = [0.0, 10.0]
[axes.b]
key = "hydraulics.fluid.bulk_modulus"
linspace = { start = 6e8, stop = 1e9, num = 3 }
[axes.c]
key = "sensors.pressure_noise"
logspace = { start = 1e3, stop = 1e5, num = 3 }
[axes.d]
key = "run.seed"
range = { start = 1, stop = 7, step = 3 }
"""))
    by = {a.name: a for a in s.axes}
    assert by["a"].values == (0.0, 10.0)
    assert by["b"].values == pytest.approx((6e8, 8e8, 1e9))
    assert by["c"].values == pytest.approx((1e3, 1e4, 1e5))
    assert by["d"].values == (1, 4)
    runs = expand(s, validate=False)
    assert len(runs) == 2 * 3 * 3 * 2                    # a product by default, one controller (the scenario's)
    assert {r.controller for r in runs} == {"pv-arc"}
    assert runs[1].values["run.seed"] == 4 and runs[0].values["plant.payload"] == 0.0   # last axis fastest


def test_random_axes_are_reproducible_distinct_streams_and_zip(tmp_path):
    body = """
zip = [["g1", "g2", "n"]]
[axes.g1]
key = "hydraulics.valves.v1.rated_flow"
uniform = { low = 2.64e-4, high = 3.96e-4 }
samples = 50
[axes.g2]
key = "hydraulics.valves.v2.rated_flow"
uniform = { low = 2.64e-4, high = 3.96e-4 }
samples = 50
[axes.n]
key = "sensors.pressure_noise"
normal = { mean = 1e4, std = 1e4, low = 0.0, high = 2e4 }
samples = 50
[axes.m]
key = "plant.payload"
lognormal = { median = 10.0, sigma = 0.3 }
samples = 2
seed = 7
"""
    a, b = load_sweep(_sweep(tmp_path, body)), load_sweep(_sweep(tmp_path, body))
    assert [x.values for x in a.axes] == [x.values for x in b.axes]            # the same file, the same draws
    g1, g2, n, m = a.axes
    assert g1.values != g2.values                  # same distribution, no seed given: streams of their own
    assert all(2.64e-4 <= v <= 3.96e-4 for v in g1.values)
    assert all(0.0 <= v <= 2e4 for v in n.values) and np.std(n.values) > 2e3   # truncated by redrawing
    rng = np.random.default_rng(7)
    assert m.values == pytest.approx(tuple(10.0 * np.exp(0.3 * rng.standard_normal(2))))
    runs = expand(a, validate=False)
    assert len(runs) == 50 * 2                       # the zipped group (50) times the product axis (2)
    assert runs[0].values["hydraulics.valves.v1.rated_flow"] == g1.values[0]
    assert runs[2].values["hydraulics.valves.v2.rated_flow"] == g2.values[1]


def test_the_sweeps_seed_sets_the_random_axes_draws(tmp_path):
    """Axes without a seed of their own draw from the sweep's top-level `seed`: another seed, other plants;
    an axis's own `seed` is kept whatever the sweep's."""
    body = """
[axes.payload]
key = "plant.payload"
uniform = { low = 0.0, high = 45.36 }
samples = 5
[axes.beta]
key = "hydraulics.fluid.bulk_modulus"
uniform = { low = 4e8, high = 1.2e9 }
samples = 5
seed = 3
"""
    draws = {seed: {a.name: a.values for a in load_sweep(_sweep(tmp_path, f"seed = {seed}\n" + body, f"s{seed}")).axes}
             for seed in (0, 5)}
    assert draws[0]["payload"] != draws[5]["payload"]
    assert draws[0]["beta"] == draws[5]["beta"]
    default = {a.name: a.values for a in load_sweep(_sweep(tmp_path, body, "plain")).axes}
    assert default == draws[0]                                  # no seed given: seed 0


def test_scale_axis_multiplies_the_resolved_base_value(tmp_path):
    s = load_sweep(_sweep(tmp_path, """
[axes.friction]
keys = ["hydraulics.cylinders.boom.coulomb_friction", "hydraulics.valves.v3.rated_flow", "sensors.pressure_noise"]
scale = true
values = [0.5, 1.5]
"""))
    runs = expand(s, validate=False)
    # coulomb friction from the model's hydraulics.toml (100 N), v3 and the noise from the scenario file
    assert runs[1].values == {"hydraulics.cylinders.boom.coulomb_friction": 150.0,
                              "hydraulics.valves.v3.rated_flow": pytest.approx(4.2e-4),
                              "sensors.pressure_noise": 1.5e4}


BAD_SWEEPS = [
    ("colour = 1\n", "colour"),
    ("[axes.a]\nkey = \"plant.payload\"\n", "axes.a"),
    ("[axes.a]\nkey = \"plant.payload\"\nvalues = [1.0]\nlinspace = { start = 0, stop = 1, num = 2 }\n", "axes.a"),
    ("[axes.a]\nkey = \"plant.payload\"\nlinspace = { start = 0, stop = 1, num = 0 }\n", "axes.a.linspace.num"),
    ("[axes.a]\nkey = \"plant.payload\"\nuniform = { low = 0, high = 1 }\n", "axes.a.samples"),
    ("[axes.a]\nkey = \"plant.payload\"\nvalues = []\n", "axes.a.values"),
    ("zip = [[\"a\", \"b\"]]\n[axes.a]\nkey = \"plant.payload\"\nvalues = [1.0]\n"
     "[axes.b]\nkey = \"run.seed\"\nvalues = [1, 2]\n", "zip[0]"),
    ("zip = [[\"nope\"]]\n", "zip[0]"),
    ("controllers = [\"pv-arc\", \"nope\"]\n", "control.controller"),
    ("[axes.a]\nkey = \"plant.payload\"\nvalues = [10.0, -5.0]\n", "plant.payload"),
    ("[axes.a]\nkey = \"plant.colour\"\nvalues = [1.0]\n", "plant.colour"),
    ("[axes.a]\nkey = \"control.pv-arc.gains.k3\"\nvalues = [-1.0]\n", "control.pv-arc.gains.k3"),
    ("[axes.a]\nkey = \"plant.nothing\"\nscale = true\nvalues = [2.0]\n", "axes.a.keys"),
    ("[options]\ntime_limit = 0\n", "options.time_limit"),
    ("[set]\n\"run.dt\" = 0.5\n", "run.dt"),
    ("[set]\ncontrollers = [\"pid\"]\n", "set: controllers"),
    # draws that cannot be served: an unbounded redraw, an overflow, a range wider than a float
    ("[axes.a]\nkey = \"plant.payload\"\nnormal = { mean = 0.5, std = 1e300, low = 0, high = 1 }\nsamples = 3\n",
     "axes.a.normal.std"),
    ("[axes.a]\nkey = \"plant.payload\"\nlognormal = { median = 1, sigma = 1e300 }\nsamples = 3\n",
     "axes.a.lognormal.sigma"),
    ("[axes.a]\nkey = \"plant.payload\"\nuniform = { low = -1e308, high = 1e308 }\nsamples = 3\n",
     "axes.a.uniform"),
    ("controllers = [\"pv-arc\"]\nbaselines = [\"4way-arc\"]\n", "baselines"),
    ("baselines = [\"pid\"]\n", "baselines"),
    # more runs than validation can hold, and draws past the cap
    ("[axes.a]\nkey = \"plant.payload\"\nlinspace = { start = 0, stop = 1, num = 1000 }\n"
     "[axes.b]\nkey = \"run.seed\"\nrange = { start = 0, stop = 1000 }\n", "axes: 1000000 plant samples"),
    ("[axes.a]\nkey = \"plant.payload\"\nuniform = { low = 0, high = 1 }\nsamples = 1000000\n",
     "axes.a.samples"),
    # a figure of a column the table will not have (a typo)
    ("[report]\nmetrics = [\"joints.boom.max_abs_eror_rad\"]\n", "report.metrics"),
    ("[report]\nmetrics = [\"saving_vs.nobody.constant_pressure_percent\"]\n", "report.metrics"),
]


@pytest.mark.parametrize("body,field", BAD_SWEEPS)
def test_bad_sweep_is_one_line_naming_the_field_before_anything_runs(body, field, tmp_path, capsys):
    code = main(["sweep", str(_sweep(tmp_path, body)), "--out", str(tmp_path / "out"), "--quiet"])
    assert_input_error(code, capsys, field)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("axis,field", [
    # the plant: a 4 ms step holds the arm with the paper's payload (its limit 5.3 ms) but not unloaded (1.7 ms)
    ('[set]\n"run.dt" = 0.004\n"run.control_rate" = 250.0\n'
     '[axes.p]\nkey = "plant.payload"\nvalues = [22.68, 0.0]\n', "run.dt"),
    # the controller: a gain past its range in the second sample only
    ('[axes.k]\nkey = "control.pv-arc.gains.boom.k1"\nvalues = [15.0, 2000.0]\n', "control.pv-arc.gains.boom.k1"),
])
def test_validation_shared_between_runs_still_checks_every_sample(axis, field, tmp_path, capsys):
    """Validation builds a plant or a controller once for the runs that share it: a sample whose own plant or
    controller is refused is still refused, by its sample."""
    path = _sweep(tmp_path, 'controllers = ["pid", "pv-arc"]\n' + axis)
    code = main(["sweep", str(path), "--dry-run", "--out", str(tmp_path / "out")])
    err = assert_input_error(code, capsys, "sample 1")
    assert field in err, err


def test_bad_sweep_name_and_missing_scenario(tmp_path, capsys):
    (tmp_path / "c.toml").write_text(f'name = "   "\nscenario = "{PAPER}"\n')
    assert main(["sweep", str(tmp_path / "c.toml")]) == 2 and "name" in capsys.readouterr().err
    (tmp_path / "a.toml").write_text(f'name = "../up"\nscenario = "{PAPER}"\n')
    (tmp_path / "b.toml").write_text('name = "b"\nscenario = "nowhere.toml"\n')
    assert main(["sweep", str(tmp_path / "a.toml")]) == 2
    assert main(["sweep", str(tmp_path / "b.toml")]) == 2
    errs = capsys.readouterr().err.strip().splitlines()
    assert errs[0].startswith("boomsim: error: name") and "scenario" in errs[1] and "not found" in errs[1]


PAIRED = 'controllers = ["pv-arc", "4way-arc"]\n' + SHORT + """
[axes.payload]
key = "plant.payload"
values = [0.0, 22.68]
"""


def test_results_table_columns_and_paired_savings(tmp_path, capsys):
    sweep = _sweep(tmp_path, PAIRED)
    assert main(["sweep", str(sweep), "--out", str(tmp_path / "out"), "--workers", "0", "--quiet"]) == 0
    t = _table(tmp_path / "out")
    assert list(t["controller"]) == ["pv-arc", "4way-arc", "pv-arc", "4way-arc"]
    assert list(t["sample"]) == [0, 0, 1, 1]
    assert list(t["plant.payload"]) == [0.0, 0.0, 22.68, 22.68] and list(t["axis.payload"]) == list(t["plant.payload"])
    assert set(t["status"]) == {"completed"}
    for col in ("run_id", "message", "sim_time_s", "wall_time_s", "joints.boom.max_abs_error_rad",
                "energy.supply_cp_J", "energy.supply_ls_J", "guards.cavitation_steps",
                "joints.boom.throttle_loss_J.v3"):
        assert col in t, col
    cp = t["energy.supply_cp_J"]
    saving = t["saving_vs.4way-arc.constant_pressure_percent"]
    assert saving[0] == pytest.approx(100 * (1 - cp[0] / cp[1])) and saving[1] == 0.0
    assert saving[2] == pytest.approx(100 * (1 - cp[2] / cp[3]))
    ls = t["energy.supply_ls_J"]
    ls_saving = t["saving_vs.4way-arc.load_sensing_percent"]
    assert ls_saving[0] == pytest.approx(100 * (1 - ls[0] / ls[1]), rel=1e-12) and ls_saving[1] == 0.0
    assert ls_saving[2] == pytest.approx(100 * (1 - ls[2] / ls[3]), rel=1e-12)
    assert abs(ls_saving[2] - saving[2]) > 1.0                 # the two prices give different savings
    # each run's folder keeps its summary, with the sweep's record of it
    summary = json.loads((tmp_path / "out" / "runs" / t["run_id"][2] / "summary.json").read_text())
    assert summary["sweep"]["values"] == {"plant.payload": 22.68} and summary["payload_kg"] == 22.68
    assert not (tmp_path / "out" / "runs" / t["run_id"][2] / "signals.parquet").exists()   # off by default
    kept = _sweep(tmp_path, PAIRED.replace("[axes.payload]", "[options]\nsignals = true\nrecording = true\n"
                                           "[axes.payload]"), name="kept")
    assert main(["sweep", str(kept), "--out", str(tmp_path / "kept"), "--workers", "0", "--quiet"]) == 0
    run_dir = next((tmp_path / "kept" / "runs").iterdir())
    assert sorted(p.name for p in run_dir.iterdir() if not p.name.startswith(".")) == \
        ["recording.rrd", "signals.parquet", "summary.json"]
    assert len(read_signals(run_dir / "signals.parquet")["time_s"]) == 1001
    meta = json.loads((tmp_path / "out" / "sweep.json").read_text())
    assert meta["runs_total"] == 4 and meta["status_counts"] == {"completed": 4}
    assert meta["versions"]["mujoco"] and meta["executor"]["kind"] == "inline"
    assert meta["timing"]["workers"][0]["startup_s"] > 0          # the worker's one-time start-up is recorded
    assert (tmp_path / "out" / "results.csv").read_text().splitlines()[0].startswith('"run_id"')
    # the figures come from the table alone
    (tmp_path / "out" / "sweep_payload.png").unlink()
    (tmp_path / "out" / "sweep.json").unlink()
    assert main(["sweep-report", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "sweep_payload.png").read_bytes()[:4] == b"\x89PNG"
    out = capsys.readouterr().out
    assert "pv-arc (2 runs)" in out and "max boom error [rad]" in out


@pytest.mark.slow
def test_resume_reruns_nothing_finished_and_only_what_an_axis_change_changes(tmp_path):
    path = _sweep(tmp_path, PAIRED)
    out = tmp_path / "out"
    first = run_sweep(load_sweep(path), out, workers=0, limit=3, progress=False)
    assert (first.ran, first.skipped) == (3, 0) and len(_table(out)["run_id"]) == 3
    second = run_sweep(load_sweep(path), out, workers=0, progress=False)
    assert (second.ran, second.skipped) == (1, 3)
    third = run_sweep(load_sweep(path), out, workers=0, progress=False)
    assert (third.ran, third.skipped) == (0, 4)
    path.write_text(path.read_text().replace("values = [0.0, 22.68]", "values = [0.0, 30.0]"))
    fourth = run_sweep(load_sweep(path), out, workers=0, progress=False)
    assert (fourth.ran, fourth.skipped) == (2, 2)                 # only the changed sample's two runs


def test_failures_become_rows_and_never_stop_the_sweep(tmp_path, capsys):
    # a user's controller raising at t = 0.2 s, and a run past its wall-time limit (checked every 0.5 s of
    # simulated time and not at the end: the 0.4 s run meets none, the 2 s run three)
    body = 'controllers = ["pv-arc", "user_controllers:Raising"]\n' + SHORT + """
[options]
time_limit = 1e-9
[axes.d]
key = "run.duration"
values = [0.4, 2.0]
"""
    assert main(["sweep", str(_sweep(tmp_path, body)), "--out", str(tmp_path / "out"), "--workers", "0",
                 "--quiet"]) == 0
    t = _table(tmp_path / "out")
    status = dict(zip(zip(t["sample"], t["controller"]), t["status"]))
    message = dict(zip(zip(t["sample"], t["controller"]), t["message"]))
    assert status[(0, "pv-arc")] == "completed"            # 0.4 s: ends before the first check
    assert status[(1, "pv-arc")] == "timeout" and "wall-time limit" in message[(1, "pv-arc")]
    for sample in (0, 1):
        key = (sample, "user_controllers:Raising")
        assert status[key] == "failed" and "RuntimeError: valve driver fault" in message[key]
    assert "2 failed" in capsys.readouterr().out


def _comparable(t: dict) -> dict:
    return {c: v for c, v in t.items() if c not in NONDETERMINISTIC_COLUMNS}


def _assert_same_tables(a: dict, b: dict) -> None:
    a, b = _comparable(a), _comparable(b)
    assert list(a) == list(b)
    for c in a:
        if a[c].dtype.kind == "f":
            assert np.array_equal(a[c], b[c], equal_nan=True), c       # bit for bit, NaN where NaN
        else:
            assert list(a[c]) == list(b[c]), c


@pytest.mark.slow
def test_same_table_serially_on_a_process_pool_and_on_a_dask_cluster(tmp_path):
    from distributed import LocalCluster

    path = _sweep(tmp_path, PAIRED + """[axes.noise]
key = "sensors.pressure_noise"
uniform = { low = 0.0, high = 3e4 }
samples = 2
""")
    sweep = load_sweep(path)
    run_sweep(sweep, tmp_path / "serial", workers=0, progress=False)
    pool = run_sweep(sweep, tmp_path / "pool", workers=2, progress=False)
    assert pool.ran == 8 and len(pool.timing["workers"]) == 2
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        dask = run_sweep(sweep, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False)
    assert dask.ran == 8
    assert json.loads((tmp_path / "dask" / "sweep.json").read_text())["executor"]["kind"] == "dask"
    serial = _table(tmp_path / "serial")
    _assert_same_tables(serial, _table(tmp_path / "pool"))
    _assert_same_tables(serial, _table(tmp_path / "dask"))


@pytest.mark.slow
def test_ctrl_c_keeps_finished_runs_and_the_same_command_carries_on(tmp_path):
    path = _sweep(tmp_path, """[set]
"run.duration" = 12.0
"run.record_rate" = 100.0
[axes.seed]
key = "run.seed"
range = { start = 0, stop = 16 }
""")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "boomsim.cli", "sweep", str(path), "--out", str(out), "--workers", "1", "--quiet"]
    # a terminal's Ctrl-C goes to the whole process group: the driver and its worker. The sweep starts with
    # SIGINT ignored, as a background job of a script leaves it: the sweep installs its handler itself (it
    # used to inherit the ignore and run to its end, exit 0)
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    deadline = time.monotonic() + 120
    while len(list(out.glob("runs/*/summary.json"))) < 3 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert "interrupted" in err and "Traceback" not in err
    finished = len(list(out.glob("runs/*/summary.json")))
    assert 3 <= finished < 16
    assert len(_table(out)["run_id"]) == finished              # the table of what finished is written
    again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"ran {16 - finished}, found {finished} finished" in again.stdout
    assert len(_table(out)["run_id"]) == 16


@pytest.mark.slow
@pytest.mark.parametrize("name", ["payload_0_100lb", "plant_uncertainty", "plant_uncertainty_extended",
                                  "faults_paper"])
def test_shipped_sweeps_validate(name):
    sweep = load_sweep(ROOT / "sweeps" / f"{name}.toml")
    runs = expand(sweep)
    controllers = {"pv-arc", "4way-arc", "pid"}
    assert {r.controller for r in runs} == controllers
    samples = len({r.sample for r in runs})
    assert samples == {"payload_0_100lb": 10, "faults_paper": 90}.get(name, 200) and len(runs) == 3 * samples
    assert len({r.run_id for r in runs}) == len(runs)
    if name == "payload_0_100lb":
        assert sorted({r.values["plant.payload"] for r in runs}) == pytest.approx(list(np.linspace(0, 45.36, 10)))


def test_a_run_folder_counts_as_finished_only_for_its_own_run(tmp_path):
    """Resume reads a run's summary.json only when its recorded run id is the run's own and its status is
    final: a folder's summary of another run (copied, or an id's collision) is not taken for this one."""
    from boomsim.sweep import _finished, _run_dir
    sweep = load_sweep(_sweep(tmp_path, PAIRED))
    run = expand(sweep, validate=False)[0]
    folder = _run_dir(tmp_path / "out", run)
    folder.mkdir(parents=True)
    for recorded, status, finished in ((run.run_id, "completed", True), ("0123456789abcdef", "completed", False),
                                       (run.run_id, "interrupted", False), (run.run_id, "diverged", True)):
        (folder / "summary.json").write_text(json.dumps({"status": status, "sweep": {"run_id": recorded}}))
        assert (_finished(tmp_path / "out", run, sweep) is not None) == finished, (recorded, status)


def test_a_sweep_folder_another_live_sweep_writes_is_refused(tmp_path, capsys):
    from boomsim.output import OutputFolder

    path = _sweep(tmp_path, SHORT)
    out = tmp_path / "out"
    with OutputFolder(out):                        # the first sweep, still running
        code = main(["sweep", str(path), "--out", str(out), "--workers", "0", "--quiet"])
        err = assert_input_error(code, capsys, "--out")
    assert "another boomsim run is writing into this folder" in err
    assert not (out / "results.parquet").exists()
