"""Property-based fuzzing of the scenario and sweep loaders (hypothesis): any TOML value at any key, existing
or new, gives exit 0 or exit 2 with one line on stderr, never a traceback and never an internal error (3).

The examples are derandomized (the same every run, so CI is repeatable); `BOOMSIM_FUZZ_EXAMPLES` raises
their number for a longer local hunt.
"""

import json
import math
import os
import tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from boomsim.cli import main

from conftest import ROOT, SCENARIOS

EXAMPLES = int(os.environ.get("BOOMSIM_FUZZ_EXAMPLES", "600"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

# TOML values: scalars of every kind (incl. nan, inf, huge and negative numbers), arrays, inline tables
scalars = (st.integers(min_value=-2**64, max_value=2**64) | st.sampled_from([0, 1, -1, 2, 5, 10**9])
           | st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([0.0, 1e-9, 0.5, 1e7, -3.0])
           | st.booleans() | st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=12)
           | st.sampled_from(["", "hold", "pv-arc", "load_sensing", "a.b", "../x", "os:path"]))
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=4)
                      | st.dictionaries(st.sampled_from(["t", "q", "t0", "t1", "volts", "x", "key", "values",
                                                         "low", "high", "num", "start", "stop", "a"]), inner,
                                        max_size=4), max_leaves=8)


def toml_value(v) -> str:
    """Inline TOML for a generated value."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"


def key_paths(table: dict, prefix: str = "") -> list[str]:
    out = []
    for k, v in table.items():
        path = f"{prefix}{k}"
        out.append(path)
        if isinstance(v, dict):
            out += key_paths(v, f"{path}.")
    return out


def _check_exit(code: int, err: str) -> None:
    assert code in (0, 2), f"exit {code}: {err}"
    assert "Traceback" not in err
    if code == 2:
        assert len(err.strip().splitlines()) == 1, err


SCENARIO_FILES = ["paper_boom_50lb", "open_loop_boom_raise_lower", "bench_orifice_flow", "three_joints_shared_supply"]
_PATHS = {name: key_paths(tomllib.loads((SCENARIOS / f"{name}.toml").read_text())) for name in SCENARIO_FILES}
# keys the files do not set but the scenario knows (and some it does not)
EXTRA_KEYS = ["hydraulics.valves.v3.rated_flow", "hydraulics.cylinders.boom.coulomb_friction", "hydraulics.supply.kind",
              "hydraulics.fluid.bulk_modulus", "control.pv-arc.gains.boom.k1", "control.pv-arc.modes.dwell",
              "control.scripted.interpolation", "plant.tip_force", "plant.initial.p_head", "run.seed",
              "sensors.angle_resolution", "task.trajectory.stick", "bench.orifices.v2.area", "plant.urdf",
              "control.controller", "kind", "name", "nonsense.key", "run.nonsense"]
# every table and field of the model's hydraulics.toml, which a scenario's [hydraulics] is merged over
EXTRA_KEYS += ["hydraulics." + k for k in key_paths(tomllib.loads((ROOT / "assets/purdue_arm/hydraulics.toml").read_text()))]
EXTRA_KEYS += sorted({".".join(k.split(".")[:i]) for k in EXTRA_KEYS for i in range(1, k.count(".") + 1)})


@pytest.mark.slow
@FUZZ
@given(data=st.data())
def test_any_value_at_any_scenario_key_is_exit_0_or_2(data, capsys):
    name = data.draw(st.sampled_from(SCENARIO_FILES), label="scenario")
    keys = _PATHS[name] + EXTRA_KEYS
    # half the draws replace a whole table (where a loader expects one), half any key
    pool = [k for k in keys if any(o.startswith(k + ".") for o in keys)] if data.draw(st.booleans()) else keys
    key = data.draw(st.sampled_from(pool), label="key")
    if data.draw(st.booleans(), label="new child key"):
        key += "." + data.draw(st.sampled_from(["x", "boom", "v1", "k1", "t"]), label="child")
    value = data.draw(values, label="value")
    code = main(["check", str(SCENARIOS / f"{name}.toml"), "--set", f"{key}={toml_value(value)}"])
    _check_exit(code, capsys.readouterr().err)


SWEEP = {
    "name": "fuzz", "scenario": str(SCENARIOS / "paper_boom_50lb.toml"), "controllers": ["pv-arc", "pid"],
    "seed": 3, "zip": [["payload", "noise"]], "set": {"run.duration": 0.2},
    "options": {"recording": False, "signals": False, "record_rate": 0.0, "time_limit": 60.0},
    "axes": {"payload": {"key": "plant.payload", "linspace": {"start": 0.0, "stop": 20.0, "num": 2}},
             "noise": {"key": "sensors.pressure_noise", "uniform": {"low": 0.0, "high": 1e4}, "samples": 2},
             "friction": {"keys": ["hydraulics.cylinders.boom.coulomb_friction"], "scale": True, "values": [1.0]}},
    "report": {"metrics": ["energy.supply_cp_J"]},
}


def _set_path(table: dict, path: str, value) -> dict:
    node = table
    parts = path.split(".")
    for p in parts[:-1]:
        if not isinstance(node.get(p), dict):
            node[p] = {}
        node = node[p]
    node[parts[-1]] = value
    return table


@pytest.mark.slow
@FUZZ
@given(data=st.data())
def test_any_value_at_any_sweep_key_is_exit_0_or_2(data, tmp_path_factory, capsys):
    paths = key_paths(SWEEP) + ["axes.new.key", "axes.new.range", "options.nonsense", "baselines", "description"]
    key = data.draw(st.sampled_from(paths), label="key")
    value = data.draw(values, label="value")
    sweep = _set_path(json.loads(json.dumps(SWEEP)), key, value)
    folder = tmp_path_factory.mktemp("fuzz")
    path = folder / "s.toml"
    path.write_text("\n".join(f"{json.dumps(k)} = {toml_value(v)}" for k, v in sweep.items()) + "\n")
    code = main(["sweep", str(path), "--dry-run", "--out", str(folder / "out")])
    _check_exit(code, capsys.readouterr().err)
    assert not (folder / "out" / "runs").exists()          # a dry run runs nothing


def test_the_unmutated_sweep_is_valid(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text("\n".join(f"{json.dumps(k)} = {toml_value(v)}" for k, v in SWEEP.items()) + "\n")
    assert main(["sweep", str(path), "--dry-run", "--out", str(tmp_path / "out")]) == 0
    assert "4 runs = 2 plant samples x 2 controllers" in capsys.readouterr().out
    assert ROOT.joinpath("sweeps").is_dir()
