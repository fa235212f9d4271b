"""Writing a run to a rerun recording (.rrd), for offline viewing in the rerun viewer.

The only module that imports rerun. The run loop hands over plain arrays; everything is sent as columns
(`send_columns`), because per-step `log` calls cost more than the simulation (stack-facts: ~45 us per scalar
and call vs < 0.2 us per scalar in columns).

Entity layout (timeline `sim_time`, seconds of simulated time):
    /<robot>/...                 the arm from its URDF (static), moved by joint transforms in /transforms/<joint>
    /cylinders/<name>            each cylinder drawn as a line between its two pins
    /<joint>/angle               q [rad] (and the controller's reference when it has one)
    /<joint>/mode, /force, /estimates/*   the controller's working mode, force command and measured force,
                                 parameter estimates (known telemetry names; any other under /controller)
    /<joint>/pressure            P1 head, P2 rod [Pa] (and the off-side reference)
    /<joint>/valve_opening       x_v1..x_v5 [fraction]
    /<joint>/valve_command       u_v1..u_v5 [V]
    /<joint>/flow                Q1, Q2 [m^3/s]
    /supply/pressure, /supply/flow, /power, /energy
    /controller/<name>           controller telemetry (mode, estimates)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import rerun.urdf

TIMELINE = "sim_time"

_GROUPS = (
    ("angle", ("q_rad",), ("q",)),
    ("pressure", ("p_head_Pa", "p_rod_Pa"), ("P1 head", "P2 rod")),
    ("valve_opening", tuple(f"x_v{c}" for c in range(1, 6)), tuple(f"valve {c}" for c in range(1, 6))),
    ("valve_command", tuple(f"u_v{c}_V" for c in range(1, 6)), tuple(f"valve {c}" for c in range(1, 6))),
    ("flow", ("q_head_m3_s", "q_rod_m3_s"), ("Q1 into head", "Q2 out of rod")),
)
_SUPPLY = (
    ("supply/pressure", ("supply.p_Pa", "supply.p_ls_Pa"), ("supply", "load-sensing signal")),
    ("supply/flow", ("supply.q_pump_m3_s", "supply.q_valves_m3_s", "supply.q_relief_m3_s"),
     ("pump", "into valves", "relief")),
    ("power", ("supply.power_cp_W", "supply.power_ls_W"), ("constant pressure", "load sensing")),
    ("energy", ("energy.supply_cp_J", "energy.supply_ls_J", "energy.throttle_J", "energy.work_J"),
     ("supply (constant pressure)", "supply (load sensing)", "throttling loss", "work on arm")),
)


#: where known controller telemetry `<joint>.<name>` goes, beside what it belongs to (others: /controller/...)
_TELEMETRY_ROUTES = {
    "q_ref_rad": ("angle/reference", "reference"),
    "p_offside_ref_Pa": ("pressure/offside_reference", "off-side reference"),
    "force_cmd_N": ("force/command", "command F_d"),
    "force_N": ("force/measured", "measured P1 A1 - P2 A2"),
    "mode": ("mode", "mode index"),
    "payload_hat_kg": ("estimates/payload_kg", "payload estimate [kg]"),
    "torque_hat_Nm": ("estimates/torque_Nm", "lumped torque estimate [N m]"),
    "beta_hat_Pa": ("estimates/beta_Pa", "bulk modulus estimate [Pa]"),
    **{f"flow_gain_v{k}": (f"estimates/flow_gain/v{k}", f"valve {k} flow gain (plant / nominal)") for k in range(1, 6)},
}


def _send_group(rec, path, columns, signals, time, cols, names):
    idx = [columns.index(c) for c in cols if c in columns]
    if not idx:
        return
    rec.log(path, rr.SeriesLines(names=[names[i] for i, c in enumerate(cols) if c in columns]), static=True)
    data = signals[:, idx]
    rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=time)],
                     columns=rr.Scalars.columns(scalars=data))


def blueprint(cylinders, has_urdf: bool, telemetry: list[str]) -> rrb.Blueprint:
    per_joint = []
    for c in cylinders:
        mine = {t.partition(".")[2] for t in telemetry if t.startswith(f"{c}.")}
        views = [rrb.TimeSeriesView(origin=f"/{c}/angle", name=f"{c}: angle [rad]")]
        if "mode" in mine:
            views.append(rrb.TimeSeriesView(origin=f"/{c}/mode", name=f"{c}: working mode"))
        if "force_cmd_N" in mine:
            views.append(rrb.TimeSeriesView(origin=f"/{c}/force", name=f"{c}: cylinder force [N]"))
        views += [rrb.TimeSeriesView(origin=f"/{c}/pressure", name=f"{c}: pressures [Pa]"),
                  rrb.TimeSeriesView(origin=f"/{c}/valve_opening", name=f"{c}: valve openings")]
        if "payload_hat_kg" in mine:
            views.append(rrb.Horizontal(rrb.TimeSeriesView(origin=f"/{c}/estimates/payload_kg", name="payload [kg]"),
                                        rrb.TimeSeriesView(origin=f"/{c}/estimates/torque_Nm", name="torque [N m]"),
                                        rrb.TimeSeriesView(origin=f"/{c}/estimates/beta_Pa", name="beta [Pa]"),
                                        rrb.TimeSeriesView(origin=f"/{c}/estimates/flow_gain",
                                                           name="flow gains [1]")))
        views.append(rrb.TimeSeriesView(origin=f"/{c}/flow", name=f"{c}: flows [m^3/s]"))
        per_joint.append(rrb.Vertical(*views, name=c))
    right = rrb.Vertical(
        rrb.Tabs(*per_joint),
        rrb.Horizontal(rrb.TimeSeriesView(origin="/supply", name="supply"),
                       rrb.TimeSeriesView(origin="/power", name="power [W]"),
                       rrb.TimeSeriesView(origin="/energy", name="energy [J]")),
        row_shares=[3, 1])
    left = rrb.Spatial3DView(origin="/", name="arm", contents=["/**", "- /supply/**", "- /power/**"])
    return rrb.Blueprint(rrb.Horizontal(left, right, column_shares=[2, 3]), collapse_panels=True)


def write_recording(path: Path, result, application_id: str = "boomsim") -> None:
    """Write `result` (a cosim.RunResult) to `path` as a .rrd file."""
    s, plant = result.scenario, result.plant
    columns, signals = result.columns, result.signals
    time = signals[:, 0] if len(signals) else np.zeros(0)
    telemetry = [c[len("ctrl."):] for c in columns if c.startswith("ctrl.")]
    rec = rr.RecordingStream(application_id, recording_id=f"{s.name}-seed{s.run.seed}")
    rec.save(str(path), default_blueprint=blueprint(plant.names, s.urdf is not None, telemetry))
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    if len(signals):
        for c in plant.names:
            for group, cols, names in _GROUPS:
                _send_group(rec, f"{c}/{group}", columns, signals, time, tuple(f"{c}.{x}" for x in cols), names)
        for path_, cols, names in _SUPPLY:
            _send_group(rec, path_, columns, signals, time, cols, names)
        for t in telemetry:
            head, _, tail = t.partition(".")
            if head in plant.names and tail in _TELEMETRY_ROUTES:
                sub, label = _TELEMETRY_ROUTES[tail]
                path_ = f"{head}/{sub}"
            else:
                path_, label = (f"controller/{head}/{tail}" if tail else f"controller/{head}"), (tail or head)
            _send_group(rec, path_, columns, signals, time, (f"ctrl.{t}",), (label,))
    _write_3d(rec, result)
    rec.flush()
    rec.disconnect()


def _write_3d(rec, result) -> None:
    s, plant = result.scenario, result.plant
    t = result.vis_time
    if len(t) == 0:
        return
    if s.urdf is not None:
        rec.log_file_from_path(s.urdf, static=True)
        tree = rerun.urdf.UrdfTree.from_file_path(s.urdf)
        for joint in tree.joints():
            if joint.name in plant.pm.joints:
                adr = plant.pm.qpos_adr[plant.pm.joints.index(joint.name)]
                # soft end stops overshoot the URDF limits slightly: show what happened (clamp=False)
                rec.send_columns(f"transforms/{joint.name}", indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                                 columns=joint.compute_transform_columns(result.vis_qpos[:, adr].tolist(),
                                                                         clamp=False))
    else:
        # the bench: a box for the moving mass
        adr = plant.pm.qpos_adr[0]
        x0 = float(plant.model.body("mass").pos[0])
        centers = np.stack([x0 + result.vis_qpos[:, adr], np.zeros_like(t), np.zeros_like(t)], axis=1)
        rec.send_columns("bench/mass", indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                         columns=rr.Boxes3D.columns(centers=centers, half_sizes=np.full((len(t), 3), 0.05)))
    for i, c in enumerate(plant.names):
        base, rod = plant.pm.site_ids[i]
        strips = np.stack([result.vis_sites[:, base], result.vis_sites[:, rod]], axis=1)     # (T, 2, 3)
        rec.log(f"cylinders/{c}", rr.LineStrips3D.from_fields(radii=[0.025], colors=[[200, 60, 40]]), static=True)
        rec.send_columns(f"cylinders/{c}", indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                         columns=rr.LineStrips3D.columns(strips=strips))
