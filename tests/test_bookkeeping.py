"""The books agree with the signals: every summary extreme is its recorded column's, every recorded power
integrates to its energy, the energy balance closes wherever a run stops, and the sweep and report tables
compute what their columns say."""

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from boomsim.cosim import Simulation
from boomsim.scenario import load_scenario

from conftest import SCENARIOS


@pytest.fixture(scope="module")
def tour():
    """modes_tour (all six modes, three joints, load-sensing prices that differ by chamber), every plant step
    recorded, so that the recorded columns are every row the summary saw."""
    return Simulation(load_scenario(SCENARIOS / "modes_tour.toml", ["run.record_rate=1000.0"])).run()


def test_every_summary_extreme_is_the_extreme_of_its_recorded_column(tour):
    s = tour.summary
    assert len(tour.column("time_s")) == round(s["sim_time_s"] / s["plant_dt_s"]) + 1
    names = {"q_min_rad": ("q_rad", np.min), "q_max_rad": ("q_rad", np.max),
             "p_head_max_Pa": ("p_head_Pa", np.max), "p_rod_max_Pa": ("p_rod_Pa", np.max)}
    tracked = 0
    for joint, entry in s["joints"].items():
        for key, (column, reduce) in names.items():
            assert entry[key] == reduce(tour.column(f"{joint}.{column}")), (joint, key)
        if "max_abs_error_rad" not in entry:                    # a passive joint: no tracking metrics
            continue
        err = tour.column(f"{joint}.q_rad") - tour.column(f"ctrl.{joint}.q_ref_rad")
        tracked += 1
        assert entry["max_abs_error_rad"] == pytest.approx(np.max(np.abs(err)), rel=1e-12), joint
        assert entry["rms_error_rad"] == pytest.approx(np.sqrt(np.mean(err ** 2)), rel=1e-9), joint
    assert tracked >= 2
    # the three joints' rod pressures differ: a column mixed up with another would show
    assert len({s["joints"][j]["p_rod_max_Pa"] for j in s["joints"]}) == 3


def test_every_recorded_power_integrates_to_its_energy_in_the_summary(tour):
    dt = tour.summary["plant_dt_s"]
    for power, energy in (("supply.power_cp_W", "supply_cp_J"), ("supply.power_ls_W", "supply_ls_J")):
        total = tour.summary["energy"][energy]
        assert np.sum(tour.column(power)) * dt == pytest.approx(total, rel=1e-9), power
        assert tour.column(f"energy.{energy}")[-1] == pytest.approx(total, rel=1e-12), energy
    assert tour.summary["energy"]["supply_ls_J"] < 0.5 * tour.summary["energy"]["supply_cp_J"]


def test_the_balance_closes_on_a_run_stopped_with_the_supply_off_its_setting():
    """Cut at 2.106 s the three-joint run ends with its 21 L/min pump saturated and the supply 1 MPa below
    its setting: the supply line's compression energy is then a term of the balance, not zero."""
    s = load_scenario(SCENARIOS / "three_joints_shared_supply.toml", ["run.duration=2.106"])
    r = Simulation(s).run()
    p_supply = r.column("supply.p_Pa")[-1]
    assert p_supply < s.hydraulics.supply.pressure - 5e5
    e = r.summary["energy"]
    assert abs(e["balance_residual"]) < 1e-8
    from boomsim.hydraulics.network import ES_COMPRESSION
    net = r.plant.net
    supply_line = net.energy[net.n, ES_COMPRESSION]         # the supply line's share of the stored term
    assert abs(supply_line) > 1e-4 * e["supply_cp_J"]         # large against the residual's 1e-8


def _results(folder, columns: dict, controllers):
    folder.mkdir()
    meta = {b"boomsim.sweep": json.dumps({"controllers": controllers}).encode()}
    table = pa.table(columns).replace_schema_metadata(meta)
    pq.write_table(table, folder / "results.parquet")
    return folder


def test_the_percentile_table_reads_percent_not_fractions(tmp_path):
    """Over 1..100 the 95th percentile (linear interpolation) is 95.05 and the median 50.5; for a saving,
    where less is worse, the table's 95th is the 5th percentile (5.95) and the worst its least value."""
    from boomsim.report import percentile_table
    v = np.arange(1.0, 101.0)
    folder = _results(tmp_path / "s", {"controller": ["a"] * 100, "status": ["completed"] * 100,
                                       "joints.boom.max_abs_error_rad": v,
                                       "saving_vs.b.constant_pressure_percent": v}, ["a"])
    row = percentile_table(folder)[0]
    err = row["joints.boom.max_abs_error_rad"]
    assert err == {"median": 50.5, "p95": pytest.approx(95.05), "worst": 100.0}
    saving = row["saving_vs.b.constant_pressure_percent"]
    assert saving == {"median": 50.5, "p95": pytest.approx(5.95), "worst": 1.0}
    assert row["runs"] == 100 and row["not_completed"] == 0


def test_time_in_each_mode_and_its_supply_energy_are_the_recorded_rows(tour):
    """summary joints.<j>.time_in_mode_s: the rows in each mode times the row period (they add up to the
    run), and supply_cp_by_mode_J: (p_s - p_t)(Q_v2 + Q_v4) summed over those rows, keyed by mode name."""
    from controllers.arc import MODE_NAMES
    s = tour.summary
    dt, pt = s["plant_dt_s"], tour.scenario.hydraulics.fluid.tank_pressure
    checked = 0
    for joint, entry in s["joints"].items():
        if "time_in_mode_s" not in entry:
            continue
        mode = tour.column(f"ctrl.{joint}.mode").astype(int)
        draw = (tour.column("supply.p_Pa") - pt) * (tour.column(f"{joint}.q_v2_m3_s") + tour.column(f"{joint}.q_v4_m3_s"))
        assert sum(entry["time_in_mode_s"].values()) == pytest.approx(len(mode) * dt, rel=1e-12)
        for k in np.unique(mode):
            name = MODE_NAMES[k]
            assert entry["time_in_mode_s"][name] == pytest.approx(np.count_nonzero(mode == k) * dt, rel=1e-12)
            assert entry["supply_cp_by_mode_J"][name] == pytest.approx(np.sum(draw[mode == k]) * dt, rel=1e-9,
                                                                       abs=1e-9)
        checked += 1
    assert checked >= 2


def test_sweep_report_prints_an_aligned_table_in_words(tmp_path):
    """sweep-report's table: a row per metric named in words with its unit, median / 95th / worst per
    controller, columns aligned; no column of a baseline's saving against itself. Each controller keeps one
    style (colour, marker, dash) in every figure."""
    from boomsim.report import controller_style, metric_label, percentile_text
    v = np.arange(1.0, 101.0)
    folder = _results(tmp_path / "s", {"controller": ["pv-arc"] * 100 + ["pid"] * 100,
                                       "status": ["completed"] * 200,
                                       "joints.boom.max_abs_error_rad": np.concatenate([v, 2 * v]),
                                       "saving_vs.pid.load_sensing_percent": np.concatenate([v, 0 * v])},
                      ["pv-arc", "pid"])
    lines = percentile_text(folder).splitlines()
    assert "pv-arc (100 runs)" in lines[0] and "pid (100 runs)" in lines[0]
    boom = next(line for line in lines if line.startswith("max boom error [rad]"))
    assert "50.5 / 95.05 / 100" in boom and "101 / 190.1 / 200" in boom
    saving = next(line for line in lines if line.startswith("saving against pid, load sensing [%]"))
    assert saving.rstrip().endswith("-")                                   # pid against itself: nothing
    assert len({len(line) for line in lines[:2]}) == 1                    # header and rule aligned
    assert metric_label("energy.supply_cp_J") == "supply energy, constant pressure [J]"
    assert controller_style("pid", ["pid"]) == controller_style("pid", ["pv-arc", "4way-arc", "pid"])
    assert controller_style("pv-arc")["color"] != controller_style("4way-arc")["color"]


def test_summary_json_is_strict_json_with_null_for_what_was_not_measured(tmp_path):
    """JSON has no NaN or infinity: a summary entry that could not be measured is written as null, so that
    any JSON reader (not only Python's lenient one) reads summary.json and sweep.json."""
    from boomsim.output import write_json

    def strict(text):
        return json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in strict JSON"))

    write_json(tmp_path / "s.json", {"a": float("nan"), "b": [float("inf"), 1.5], "c": {"d": -float("inf")},
                                     "e": np.float64(2.0), "f": np.int64(3)})
    assert strict((tmp_path / "s.json").read_text()) == {"a": None, "b": [None, 1.5], "c": {"d": None}, "e": 2.0,
                                                           "f": 3}
