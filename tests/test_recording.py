"""The recording as the viewer resolves it, read back with rerun's own reader (rerun.chunk.RrdReader):
every entity drawn in 3D names a transform frame that reaches the URDF's root, the blueprint has a tab for
each joint with the first moving joint open and a camera framing the arm, and a run shows only what its
controller produces (issue 8, section 4). `../shared/tools/rrd-screenshot` shows the same in the viewer."""

from pathlib import Path

import numpy as np
import pytest
import rerun.chunk

from boomsim.cli import main

from conftest import SCENARIOS

GEOMETRY = ("Boxes3D:", "Cylinders3D:", "LineStrips3D:", "Points3D:", "Mesh3D:", "Asset3D:", "Ellipsoids3D:")


def _record(tmp_path: Path, scenario: str, *overrides: str) -> Path:
    out = tmp_path / scenario
    args = ["run", str(SCENARIOS / f"{scenario}.toml"), "--out", str(out), "--quiet", "--set", "run.duration=0.2"]
    for o in overrides:
        args += ["--set", o]
    assert main(args) == 0
    return out / "recording.rrd"


def _data(path: Path):
    """entity -> components; entity -> its named frame; frame edges child -> parent."""
    comps, frames, edges = {}, {}, {}
    for chunk in rerun.chunk.RrdReader(path).stream():
        rb = chunk.to_record_batch()
        e = chunk.entity_path
        comps.setdefault(e, set()).update(n for n in rb.schema.names if ":" in n)
        if "CoordinateFrame:frame" in rb.schema.names:
            frames[e] = rb.column("CoordinateFrame:frame").to_pylist()[-1][0]
        if "Transform3D:child_frame" in rb.schema.names:
            for child, parent in zip(rb.column("Transform3D:child_frame").to_pylist(),
                                     rb.column("Transform3D:parent_frame").to_pylist()):
                edges[child[0]] = parent[0]
    return comps, frames, edges


def _blueprint(path: Path):
    """Containers and views of the default blueprint: id -> {field: value}."""
    reader = rerun.chunk.RrdReader(path)
    items = {}
    for chunk in reader.stream(store=reader.blueprints()[0]):
        rb = chunk.to_record_batch()
        fields = items.setdefault(chunk.entity_path.strip("/"), {})
        for n in rb.schema.names:
            if ":" in n:
                fields[n.split(":", 1)[1]] = rb.column(n).to_pylist()[-1]
    return items


def _tabs(bp: dict) -> tuple[dict[str, list[str]], str]:
    """{joint tab name: its views' space origins}, and the name of the open tab."""
    tabs = next(v for v in bp.values() if "active_tab" in v)
    names = {cid: bp[cid]["display_name"][0] for cid in tabs["contents"]}

    def origins(cid):
        out = []
        for item in bp[cid]["contents"]:
            out += origins(item) if item.startswith("container/") else [bp[item]["space_origin"][0]]
        return out
    return {names[cid]: origins(cid) for cid in tabs["contents"]}, names[tabs["active_tab"][0]]


def test_every_3d_entity_reaches_the_urdf_root_and_the_boom_tab_is_open(tmp_path):
    path = _record(tmp_path, "paper_boom_50lb")
    comps, frames, edges = _data(path)
    drawn = [e for e, c in comps.items() if any(k.startswith(GEOMETRY) for k in c)]
    assert {"/cylinders/swing", "/cylinders/boom", "/cylinders/stick"} <= set(drawn)
    assert len(drawn) >= 10                                     # the URDF's visuals and the three cylinders
    for e in drawn:
        frame, seen = frames.get(e), set()
        assert frame is not None, f"{e} has no transform frame: the viewer cannot place it"
        while frame != "base_link":
            assert frame in edges and frame not in seen, f"{e}: no transform path from {frames[e]!r} to base_link"
            seen.add(frame)
            frame = edges[frame]
    tabs, active = _tabs(_blueprint(path))
    # "faults": pv-arc's fault monitor, its residuals and state (a fault-free run: how far from an alarm)
    assert set(tabs) == {"swing", "boom", "boom controller", "stick", "faults"} and active == "boom"
    assert {"/boom/monitor/residual", "/monitor/log"} <= set(tabs["faults"])
    assert {"/boom/mode/index", "/boom/force", "/boom/pressure", "/boom/flow"} <= set(tabs["boom"])
    assert {"/boom/estimates/beta_Pa", "/boom/mode"} <= set(tabs["boom controller"])      # a tab of their own
    # the paper's swing and stick are passive: the plant's panels, no empty controller panels
    assert not any(o.startswith(("/swing/mode", "/swing/force", "/swing/estimates")) for o in tabs["swing"])
    assert "/swing/pressure" in tabs["swing"] and not any(e.startswith("/swing/estimates") for e in comps)


def test_the_camera_frames_the_whole_workspace(tmp_path):
    path = _record(tmp_path, "paper_boom_50lb")
    eye = next(v for v in _blueprint(path).values() if "position" in v and "look_target" in v)
    position, target = np.array(eye["position"]).reshape(3), np.array(eye["look_target"]).reshape(3)
    comps, _, _ = _data(path)
    # the eye looks at the middle of the arm at its start pose: out from the boom pivot (0.15, 0, 0.85)
    # towards the payload (x 1.2 m); the arm reaches ~2.5 m from the pivot: the eye stands outside that
    from boomsim.cosim import Simulation
    from boomsim.scenario import load_scenario
    d = Simulation(load_scenario(SCENARIOS / "paper_boom_50lb.toml")).plant.data
    bodies = np.array(d.xpos[1:])
    assert np.allclose(target, (bodies.min(axis=0) + bodies.max(axis=0)) / 2, atol=1e-6)
    assert 0.3 < target[0] < 1.2
    assert 3.0 < np.linalg.norm(position - target) < 8.0 and position[1] < 0.0 and position[2] > target[2]


@pytest.mark.parametrize("controller,absent,present", [
    ("pid", ("/boom/mode/index", "/boom/force", "/boom/estimates"), ("/boom/angle", "/boom/mode/holding")),
    ("4way-arc", ("/boom/mode/index", "/boom/pressure/offside_reference"),
     ("/boom/force", "/boom/estimates/beta_Pa", "/boom/mode/holding", "/boom/mode/loop_gain_scale")),
])
def test_a_run_shows_only_what_its_controller_produces(controller, absent, present, tmp_path):
    path = _record(tmp_path, "paper_boom_50lb", f'control.controller="{controller}"')
    comps, _, _ = _data(path)
    tabs, active = _tabs(_blueprint(path))
    for prefix in absent:
        assert not any(e.startswith(prefix) for e in comps), prefix
        assert not any(o.startswith(prefix) for o in tabs["boom"]), prefix
    for prefix in present:
        assert any(e.startswith(prefix) for e in comps), prefix
    assert active == "boom"


def test_open_loop_and_bench_recordings(tmp_path):
    _, active = _tabs(_blueprint(_record(tmp_path, "open_loop_boom_raise_lower")))
    assert active == "boom"                                     # the scripted valves move the boom
    comps, frames, _ = _data(_record(tmp_path, "bench_orifice_flow"))
    assert "/bench/mass" in comps and "/cylinders/bench" in comps and not frames   # implicit frames, one root


def _series_names(path: Path, entity: str) -> list[str]:
    for chunk in rerun.chunk.RrdReader(path).stream():
        rb = chunk.to_record_batch()
        if chunk.entity_path == entity and "SeriesLines:names" in rb.schema.names:
            return rb.column("SeriesLines:names").to_pylist()[-1]
    raise AssertionError(f"no series names logged for {entity}")


def test_a_four_way_spool_run_labels_its_edges_and_its_one_command(tmp_path):
    spool = _record(tmp_path, "paper_boom_50lb", 'control.controller="pid"')
    assert _series_names(spool, "/boom/valve_opening") == ["edge A->T", "edge P->A", "edge P->B", "edge B->T"]
    assert _series_names(spool, "/boom/valve_command") == ["spool command"]
    cartridges = _record(tmp_path / "pv", "paper_boom_50lb")
    assert _series_names(cartridges, "/boom/valve_opening") == [f"valve {c}" for c in range(1, 6)]


def test_each_mode_entered_is_named_in_a_text_log_beside_its_index(tmp_path):
    """`<joint>/mode/index` is a number; `<joint>/mode/log` names each mode as it is entered (the three-joint
    cycle: the swing retracts resistive, then extends by regeneration from 5.1 s on)."""
    out = tmp_path / "three"
    assert main(["run", str(SCENARIOS / "three_joints_shared_supply.toml"), "--out", str(out), "--quiet"]) == 0
    logs = {}
    for chunk in rerun.chunk.RrdReader(out / "recording.rrd").stream():
        if chunk.entity_path.endswith("/mode/log"):
            rb = chunk.to_record_batch()
            times = [t.total_seconds() for t in rb.column("sim_time").to_pylist()]
            logs.setdefault(chunk.entity_path, []).extend(zip(times, (x[0] for x in rb.column("TextLog:text").to_pylist())))
    swing = sorted(logs["/swing/mode/log"])
    assert [text for _, text in swing][1:] == ["swing: retract_resistive", "swing: extend_resistive_regeneration"]
    assert 5.0 < swing[-1][0] < 5.3
    assert set(logs) == {"/swing/mode/log", "/boom/mode/log", "/stick/mode/log"}
    bp = _blueprint(out / "recording.rrd")
    assert any(v.get("class_identifier") == ["TextLog"] and v.get("space_origin") == ["/swing/mode/log"]
               for v in bp.values())


def text_log(path: Path, entity: str) -> list[tuple[float, str]]:
    """(time [s], text) of every line an entity's TextLog got, in the order written."""
    lines = []
    for chunk in rerun.chunk.RrdReader(path).stream():
        if chunk.entity_path == entity:
            rb = chunk.to_record_batch()
            lines += zip((t.total_seconds() for t in rb.column("sim_time").to_pylist()),
                         (x[0] for x in rb.column("TextLog:text").to_pylist()))
    return lines


def _scalars(path: Path, entity: str) -> np.ndarray:
    rows = []
    for chunk in rerun.chunk.RrdReader(path).stream():
        rb = chunk.to_record_batch()
        if chunk.entity_path == entity and "Scalars:scalars" in rb.schema.names:
            rows += rb.column("Scalars:scalars").to_pylist()
    return np.array(rows, dtype=float)


def test_the_viewer_shows_mpa_and_l_per_min_and_each_mode_by_name(tmp_path):
    """signals.parquet stays SI; the recording's pressures are MPa and flows L/min (one quantity per panel),
    and the mode is one series per mode name at the height of its index."""
    from boomsim.output import read_signals
    path = _record(tmp_path, "paper_boom_50lb", "run.duration=1.0", "run.record_rate=100.0")
    sig = read_signals(path.parent / "signals.parquet")
    p = _scalars(path, "/boom/pressure")
    assert np.allclose(p[:, 0], sig["boom.p_head_Pa"] * 1e-6, rtol=0, atol=1e-12)
    q = _scalars(path, "/boom/flow")
    assert np.allclose(q[:, 0], sig["boom.q_head_m3_s"] * 6e4, rtol=0, atol=1e-12)
    modes = _scalars(path, "/boom/mode/index")
    names = _series_names(path, "/boom/mode/index")
    assert names[0].startswith("0: ") and modes.shape == (len(sig["time_s"]), len(names))
    for row, m in zip(modes, sig["ctrl.boom.mode"]):
        assert np.count_nonzero(np.isfinite(row)) == 1 and row[int(m)] == m
    views = {v["space_origin"][0]: v["display_name"][0] for v in _blueprint(path).values()
             if "space_origin" in v and "display_name" in v}
    assert views["/boom/pressure"].endswith("[MPa]") and views["/boom/flow"].endswith("[L/min]")
    assert views["/supply/pressure"].endswith("[MPa]") and views["/supply/flow"].endswith("[L/min]")
    spool = _record(tmp_path / "spool", "paper_boom_50lb", 'control.controller="pid"')
    tabs, _ = _tabs(_blueprint(spool))
    assert "/boom/valve_command" in tabs["boom"] and "/boom/valve_opening" not in tabs["boom"]
    assert tabs["boom controller"] == ["/boom/mode"]          # a PID: its hold flag, no estimates


def test_a_faults_start_and_end_are_in_the_recording_and_its_faults_tab(tmp_path):
    """A fault scenario's recording: each fault's 0/1 series, a line where it starts and ends, and the tab."""
    out = tmp_path / "p1"
    assert main(["run", str(SCENARIOS / "paper_boom_50lb_p1_dropout.toml"), "--set", "run.duration=5.0",
                 "--out", str(out), "--quiet"]) == 0
    lines = text_log(out / "recording.rrd", "/faults/log")
    assert sorted(lines) == [(4.0, "boom.p_head dropout starts"), (4.5, "boom.p_head dropout ends")]
    active = _scalars(out / "recording.rrd", "/faults/active")
    assert active.max() == 1.0 and active.min() == 0.0
    bp = _blueprint(out / "recording.rrd")
    assert any(v.get("space_origin") == ["/faults/log"] for v in bp.values())
