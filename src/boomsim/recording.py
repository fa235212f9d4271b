"""Writing a run to a rerun recording (.rrd), for offline viewing in the rerun viewer.

The only module that imports rerun. The run loop hands over plain arrays; everything is sent as columns
(`send_columns`), because per-step `log` calls cost more than the simulation (stack-facts: ~45 us per scalar
and call vs < 0.2 us per scalar in columns).

Entity layout (timeline `sim_time`, seconds of simulated time):
    /<robot>/...                 the arm from its URDF (static), moved by joint transforms in /transforms/<joint>
    /cylinders/<name>            each cylinder drawn as a line between its two pins
    /<joint>/angle               q [rad] (and the controller's reference when it has one)
    /<joint>/mode/*, /force, /estimates/*   the controller's working mode (its index, and mode/log: a line
                                 naming each mode as it is entered), hold and loop-gain scale, force
                                 command and measured force,
                                 parameter estimates (known telemetry names; any other under /controller)
    /<joint>/pressure            P1 head, P2 rod [MPa] (and the off-side reference)
    /<joint>/valve_opening       x_v1..x_v5 [fraction] (a four-way spool: its four edges)
    /<joint>/valve_command       u_v1..u_v5 [V] (a four-way spool: its signed command)
    /<joint>/flow                Q1, Q2 [L/min]
    /<joint>/mode/index          one series per working mode, at the height of its index while it holds
    /supply/pressure, /supply/flow, /power, /energy
    /controller/<name>           controller telemetry (mode, estimates)
    /faults/active, /faults/log  each scenario fault's 0/1 and a line where it starts and ends

Pressures are shown in MPa and flows in L/min (VIEW_UNITS); signals.parquet keeps SI units.
"""

from __future__ import annotations

import time
from pathlib import Path

import os

import numpy as np

# rerun's own log lines (a full disk: "Failed to write log stream ...") would follow boomsim's one-line
# message; boomsim reports every failure of its own writes itself. A user's RUST_LOG is kept.
os.environ.setdefault("RUST_LOG", "off")
import rerun as rr  # noqa: E402
import rerun.blueprint as rrb  # noqa: E402
import rerun.urdf  # noqa: E402

TIMELINE = "sim_time"

#: what the viewer shows of a signal whose column ends so (signals.parquet stays SI): scale, unit
VIEW_UNITS = (("_Pa", 1e-6, "MPa"), ("_m3_s", 6e4, "L/min"))


def view_scale(column: str) -> float:
    """The factor from a signal's SI column to the unit the recording shows it in (VIEW_UNITS)."""
    return next((k for suffix, k, _ in VIEW_UNITS if column.endswith(suffix)), 1.0)

_GROUPS = (
    ("angle", ("q_rad",), ("q",)),
    ("pressure", ("p_head_Pa", "p_rod_Pa"), ("P1 head", "P2 rod")),
    ("valve_opening", tuple(f"x_v{c}" for c in range(1, 6)), tuple(f"valve {c}" for c in range(1, 6))),
    ("valve_command", tuple(f"u_v{c}_V" for c in range(1, 6)), tuple(f"valve {c}" for c in range(1, 6))),
    ("flow", ("q_head_m3_s", "q_rod_m3_s"), ("Q1 into head", "Q2 out of rod")),
)
#: behind a four-way spool (src/boomsim/hydraulics/spool.py) the openings are its edges, in the cartridges'
#: places, and the command is the spool's one signed voltage
_SPOOL_GROUPS = tuple(
    (g, ("x_v1", "x_v2", "x_v4", "x_v5"), ("edge A->T", "edge P->A", "edge P->B", "edge B->T")) if g == "valve_opening"
    else (g, ("u_v1_V",), ("spool command",)) if g == "valve_command" else (g, cols, names)
    for g, cols, names in _GROUPS)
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
    "mode": ("mode/index", "mode index"),
    "holding": ("mode/holding", "in-position hold (1: valves shut)"),
    "loop_gain_scale": ("mode/loop_gain_scale", "force and off-side loop gain scale"),
    "payload_hat_kg": ("estimates/payload_kg", "payload estimate [kg]"),
    "torque_hat_Nm": ("estimates/torque_Nm", "lumped torque estimate [N m]"),
    "coulomb_friction_hat_N": ("estimates/coulomb_friction_N", "Coulomb friction estimate [N]"),
    "beta_hat_Pa": ("estimates/beta_Pa", "bulk modulus estimate [MPa]"),
    **{f"flow_gain_v{k}": (f"estimates/flow_gain/v{k}", f"valve {k} flow gain (plant / nominal)") for k in range(1, 6)},
    "deadband_shift_V": ("estimates/deadband_shift_V", "deadband shift from the datasheet's [V]"),
    "opening_shape": ("estimates/opening_shape", "opening-curve shape c (0: linear)"),
    "residual_head": ("monitor/residual/head", "head flow residual / modelled flow"),
    "residual_rod": ("monitor/residual/rod", "rod flow residual / modelled flow"),
    "fault_alarm": ("monitor/state/alarm", "alarm (1: a fault detected)"),
    "fault_isolated": ("monitor/code/isolated", "fault named (index; the log names it)"),
    "valves_unavailable": ("monitor/code/valves_unavailable", "cartridges no longer commanded (bit c-1)"),
    "fault_stop": ("monitor/state/stop", "controlled stop (1: valves shut, no route)"),
}


def moving_joints(scenario) -> list[str]:
    """The joints the scenario moves: a feedback task's trajectories (not passive), or the cylinders a
    scripted controller opens a valve of; the first cylinder if neither says."""
    names = list(scenario.cylinder_names)
    task = scenario.task or {}
    traj, passive = task.get("trajectory", {}) or {}, task.get("passive", []) or []
    moving = [c for c in names if traj.get(c) and c not in passive]
    if not moving and scenario.controller == "scripted":
        table = scenario.controller_params
        moving = [c for c in names if any(any(v > 0 for v in pt.get("volts", [])) for pt in table.get(c, []))]
    return moving or names[:1]


def workspace(plant) -> tuple[np.ndarray, float]:
    """Where the camera looks and how far the arm reaches: the centre of the arm's bodies at the start pose
    (the arm reaches out from its pivot: looking at the pivot put half the view on empty floor), and the
    radius the chain can reach from the first moving link's pivot (the sum of the link offsets to the
    farthest body, a bound for every angle)."""
    m = plant.model
    chain = np.zeros(m.nbody)
    for b in range(1, m.nbody):                          # bodies are stored parents first
        chain[b] = chain[m.body_parentid[b]] + float(np.linalg.norm(m.body_pos[b]))
    pivot_body = m.jnt_bodyid[m.joint(plant.pm.joints[1 if len(plant.pm.joints) > 1 else 0]).id]
    data = plant.data
    reach = float(max(chain[b] - chain[pivot_body] for b in range(m.nbody))) + 0.3
    if not np.any(data.xpos[pivot_body]):               # no pose computed yet: the pivot from the model
        return np.array(m.body_pos[pivot_body]), reach
    bodies = np.array(data.xpos[1:])
    return (bodies.min(axis=0) + bodies.max(axis=0)) / 2.0, reach


#: a text log's columns: time and text only (entity and level say nothing in these logs)
_BODY_ONLY = rrb.archetypes.TextLogColumns(text_log_columns=[
    rrb.components.TextLogColumn(kind, visible=kind == "Body") for kind in ("EntityPath", "LogLevel", "Body")])


def blueprint(cylinders, has_urdf: bool, telemetry: list[str], active: str | None = None,
              camera: tuple[np.ndarray, float] | None = None, spool: bool = False, faults: bool = False
              ) -> rrb.Blueprint:
    """The default layout: the arm in 3D (the camera framing `camera` = (centre, radius) from the side)
    beside one tab per joint, `active` open, with only the panels of what the run recorded, one quantity
    per panel (pressures in MPa, flows in L/min), and the controller's estimates (and hold and gain scale) in a tab of their own, "<joint> controller"."""
    tabs_in = []
    active_index = 0
    for c in cylinders:
        mine = {t.partition(".")[2] for t in telemetry if t.startswith(f"{c}.")}
        views = [rrb.TimeSeriesView(origin=f"/{c}/angle", name=f"{c}: angle [rad]")]
        if "mode" in mine:
            # each mode a series of its own, named in the legend, at the height of its index; beside it the
            # modes entered, by name (time and text only: entity and level say nothing here)
            mode_view = rrb.TimeSeriesView(origin=f"/{c}/mode/index", name=f"{c}: working mode")
            log = rrb.TextLogView(origin=f"/{c}/mode/log", name=f"{c}: modes entered", columns=_BODY_ONLY)
            views.append(rrb.Horizontal(mode_view, log, column_shares=[2, 1]))
        if "force_cmd_N" in mine:
            views.append(rrb.TimeSeriesView(origin=f"/{c}/force", name=f"{c}: cylinder force [N]"))
        views.append(rrb.TimeSeriesView(origin=f"/{c}/pressure", name=f"{c}: chamber pressures [MPa]"))
        if spool:                            # one signed command says what a spool does; its edges follow it
            views.append(rrb.TimeSeriesView(origin=f"/{c}/valve_command", name=f"{c}: spool command [V]"))
        else:
            views.append(rrb.TimeSeriesView(origin=f"/{c}/valve_opening", name=f"{c}: cartridge openings [1]"))
        views.append(rrb.TimeSeriesView(origin=f"/{c}/flow", name=f"{c}: chamber flows [L/min]"))
        if c == active:
            active_index = len(tabs_in)
        tabs_in.append(rrb.Vertical(*views, name=c))
        # one panel per estimate, where its route puts it (the five flow gains share estimates/flow_gain)
        estimates = [rrb.TimeSeriesView(origin=f"/{c}/" + "/".join(_TELEMETRY_ROUTES[key][0].split("/")[:2]),
                                        name=f"{c}: {label}") for key, label in (
            ("payload_hat_kg", "payload [kg]"), ("torque_hat_Nm", "lumped torque [N m]"),
            ("coulomb_friction_hat_N", "Coulomb friction [N]"), ("beta_hat_Pa", "bulk modulus [MPa]"),
            ("flow_gain_v1", "flow gains, plant / nominal [1]"), ("deadband_shift_V", "deadband shift [V]"),
            ("opening_shape", "opening-curve shape c [1]")) if key in mine]
        if "holding" in mine or "loop_gain_scale" in mine:
            estimates.append(rrb.TimeSeriesView(origin=f"/{c}/mode", name=f"{c}: in-position hold, loop gain scale [1]",
                                                contents=[f"/{c}/mode/holding", f"/{c}/mode/loop_gain_scale"]))
        if estimates:                        # the controller's inner state: a tab of its own
            # rows of two, not rrb.Grid: clicked, a Grid tab of 8 panels was still empty 3 s later and full at
            # 12 s, the same panels in rows full at 3 s (headless viewer, software rasterizer)
            rows = [rrb.Horizontal(*estimates[i:i + 2]) for i in range(0, len(estimates), 2)]
            tabs_in.append(rrb.Vertical(*rows, name=f"{c} controller"))
    monitored = [c for c in cylinders if f"{c}.residual_head" in telemetry]
    if faults or monitored:
        # what failed when (each fault's 0/1, a line at each change), and what the controller's monitor saw:
        # its residuals, its state, and a line when it raised the alarm, named a fault or stopped a joint
        logs = rrb.Horizontal(
            rrb.TextLogView(origin="/faults/log", name="faults started and ended", columns=_BODY_ONLY),
            rrb.TextLogView(origin="/monitor/log", name="fault monitor: detected, named, stopped",
                            columns=_BODY_ONLY))
        views = [rrb.Horizontal(rrb.TimeSeriesView(origin="/faults/active", name="faults acting [1]"), logs,
                                column_shares=[1, 2])]
        for c in monitored:
            views.append(rrb.Horizontal(
                rrb.TimeSeriesView(origin=f"/{c}/monitor/residual", name=f"{c}: flow residuals [1]"),
                rrb.TimeSeriesView(origin=f"/{c}/monitor/state", name=f"{c}: alarm, controlled stop [1]"),
                rrb.TimeSeriesView(origin=f"/{c}/monitor/code", name=f"{c}: fault named, cartridges masked"),
                column_shares=[2, 1, 1]))
        tabs_in.append(rrb.Vertical(*views, name="faults"))
    tabs = rrb.Tabs(*tabs_in, active_tab=active_index)
    right = rrb.Vertical(
        tabs,
        rrb.Horizontal(rrb.TimeSeriesView(origin="/supply/pressure", name="supply pressure [MPa]"),
                       rrb.TimeSeriesView(origin="/supply/flow", name="supply flows [L/min]"),
                       rrb.TimeSeriesView(origin="/power", name="supply power [W]"),
                       rrb.TimeSeriesView(origin="/energy", name="energy [J]")),
        row_shares=[3, 1])
    eye = None
    if camera is not None:
        centre, radius = camera
        # from the front, to the side the boom and stick swing in (the x-z plane), a little above. The sphere
        # bounds every pose (2 radii would fit all of it in the ~60 degree field); at 1.4 radii the arm of
        # one pose fills the panel (the screenshot at 1600x1000 in docs/recordings.md)
        direction = np.array([0.45, -1.0, 0.35])
        direction /= np.linalg.norm(direction)
        eye = rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=(centre + 1.4 * radius * direction).tolist(),
                                look_target=centre.tolist(), eye_up=[0.0, 0.0, 1.0])
    left = rrb.Spatial3DView(origin="/", name="arm", contents=["/**", "- /supply/**", "- /power/**", "- /faults/**", "- /monitor/**"],
                             eye_controls=eye)
    return rrb.Blueprint(rrb.Horizontal(left, right, column_shares=[2, 3]), collapse_panels=True)


class RecordingWriter:
    """A run's recording written as it runs: static parts (URDF, layout, series names) at the start, then
    each chunk of signal rows and 3D poses as columns, flushed to the file about once a second of wall time,
    so a killed run's file holds everything up to its last flush. `close()` ends the file."""

    FLUSH_EVERY_S = 1.0
    #: rows (and 3D poses) gathered before they are sent: each send is one rerun chunk per entity, with its
    #: own metadata, so a chunk per 0.5 s of simulation would multiply the file (measured: 4 KB per row)
    BATCH_ROWS = 4096

    def __init__(self, path: Path, scenario, plant, columns: list[str], telemetry_shown=None,
                 application_id: str = "boomsim", mode_names=None, fault_names=None):
        self.scenario, self.plant, self.columns = scenario, plant, list(columns)
        recorded = [c[len("ctrl."):] for c in columns if c.startswith("ctrl.")]
        # only what the controller produces gets a series and a panel (a PID has no estimates to show)
        self.telemetry = [t for t in recorded if telemetry_shown is None or t in set(telemetry_shown)]
        rec = self.rec = rr.RecordingStream(application_id, recording_id=f"{scenario.name}-seed{scenario.run.seed}")
        camera = workspace(plant) if scenario.urdf is not None else None
        spool = getattr(plant, "valve_block", "programmable") == "four_way_spool"
        faults = tuple(getattr(scenario, "faults", ()))
        rec.save(str(path), default_blueprint=blueprint(plant.names, scenario.urdf is not None, self.telemetry,
                                                        moving_joints(scenario)[0], camera, spool=spool,
                                                        faults=bool(faults)))
        rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        # every time series: its entity path, column indices and view scale (VIEW_UNITS); names logged once
        self.series = []
        groups = _SPOOL_GROUPS if getattr(plant, "valve_block", "programmable") == "four_way_spool" else _GROUPS
        for c in plant.names:
            for group, cols, names in groups:
                self._series(f"{c}/{group}", tuple(f"{c}.{x}" for x in cols), names)
        for path_, cols, names in _SUPPLY:
            self._series(path_, cols, names)
        #: each fault: [its label, its column, the last row's value] for the started/ended lines
        self.faults = [[f"{f.target} {f.kind}", self.columns.index(f"fault.{m + 1}.active"), None]
                       for m, f in enumerate(faults) if f"fault.{m + 1}.active" in self.columns]
        self._series("faults/active", tuple(f"fault.{m + 1}.active" for m in range(len(faults))),
                     tuple(f"{m + 1}: {f.target} {f.kind}" for m, f in enumerate(faults)))
        for tel in self.telemetry:
            head, _, tail = tel.partition(".")
            if head in plant.names and tail == "mode" and mode_names:
                continue                     # below: a series per mode
            if head in plant.names and tail in _TELEMETRY_ROUTES:
                sub, label = _TELEMETRY_ROUTES[tail]
                path_ = f"{head}/{sub}"
            else:
                path_, label = (f"controller/{head}/{tail}" if tail else f"controller/{head}"), (tail or head)
            self._series(path_, (f"ctrl.{tel}",), (label,))
        # each joint's mode column: [joint, column, the last row's mode] for one series per mode, at the
        # height of its index while it is the mode (NaN, a gap, elsewhere; the legend names them), and a
        # text line per mode entered
        self.mode_names = tuple(mode_names) if mode_names else ()
        #: each monitored joint: [joint, alarm, isolated and stop columns, their last row's values]
        self.fault_names = tuple(fault_names) if fault_names else ()
        self.monitors = [[c, [self.columns.index(f"ctrl.{c}.{k}") for k in ("fault_alarm", "fault_isolated", "fault_stop")],
                          None] for c in plant.names if self.fault_names and f"{c}.fault_alarm" in self.telemetry]
        self.modes = [[c, self.columns.index(f"ctrl.{c}.mode"), None] for c in plant.names
                      if self.mode_names and f"{c}.mode" in self.telemetry and f"ctrl.{c}.mode" in self.columns]
        for c, _, _ in self.modes:
            rec.log(f"{c}/mode/index", rr.SeriesLines(names=[f"{k}: {n}" for k, n in enumerate(self.mode_names)]),
                    static=True)
        self.joints = []
        root_frame = None
        if scenario.urdf is not None:
            rec.log_file_from_path(scenario.urdf, static=True)
            tree = rerun.urdf.UrdfTree.from_file_path(scenario.urdf)
            self.joints = [(j, plant.pm.qpos_adr[plant.pm.joints.index(j.name)]) for j in tree.joints()
                           if j.name in plant.pm.joints]
            # the URDF's links are named transform frames; the cylinders' pins come from MuJoCo in world
            # coordinates, which are the root link's (MuJoCo merges the root link into the world)
            root_frame = tree.root_link().name
        for c in plant.names:
            rec.log(f"cylinders/{c}", rr.LineStrips3D.from_fields(radii=[0.025], colors=[[200, 60, 40]]), static=True)
            if root_frame is not None:
                rec.log(f"cylinders/{c}", rr.CoordinateFrame(root_frame), static=True)
        self._flushed = time.perf_counter()
        self._rows: list = []
        self._vis: list = []
        self._n_rows = self._n_vis = 0

    def _series(self, path: str, cols, names) -> None:
        present = [(c, n) for c, n in zip(cols, names) if c in self.columns]
        if present:
            self.rec.log(path, rr.SeriesLines(names=[n for _, n in present]), static=True)
            self.series.append((path, [self.columns.index(c) for c, _ in present],
                                np.array([view_scale(c) for c, _ in present])))

    def write(self, rows: np.ndarray, vis_t: np.ndarray, vis_qpos: np.ndarray, vis_sites: np.ndarray) -> None:
        """Gather a chunk; send what was gathered once it reaches BATCH_ROWS (memory: a few MB)."""
        if len(rows):
            self._rows.append(rows.copy())
            self._n_rows += len(rows)
        if len(vis_t):
            self._vis.append((vis_t.copy(), vis_qpos.copy(), vis_sites.copy()))
            self._n_vis += len(vis_t)
        if self._n_rows >= self.BATCH_ROWS or self._n_vis >= self.BATCH_ROWS:
            self._send()

    def _send(self) -> None:
        rows = np.concatenate(self._rows) if self._rows else np.zeros((0, len(self.columns)))
        vis_t, vis_qpos, vis_sites = ((np.concatenate(a) for a in zip(*self._vis)) if self._vis
                                      else (np.zeros(0), None, None))
        self._rows, self._vis, self._n_rows, self._n_vis = [], [], 0, 0
        rec, plant = self.rec, self.plant
        if len(rows):
            index = [rr.TimeColumn(TIMELINE, duration=rows[:, 0])]
            for path, idx, scale in self.series:
                rec.send_columns(path, indexes=index, columns=rr.Scalars.columns(scalars=rows[:, idx] * scale))
            levels = np.arange(len(self.mode_names), dtype=float)
            for entry in self.modes:
                mode = rows[:, entry[1]]            # spread over one series per mode
                rec.send_columns(f"{entry[0]}/mode/index", indexes=index, columns=rr.Scalars.columns(
                    scalars=np.where(mode[:, None] == levels, levels, np.nan)))
                self._send_modes(entry, rows)
            for entry in self.faults:
                self._send_faults(entry, rows)
            for entry in self.monitors:
                self._send_monitor(entry, rows)
        if len(vis_t):
            index = [rr.TimeColumn(TIMELINE, duration=vis_t)]
            for joint, adr in self.joints:
                # soft end stops overshoot the URDF limits slightly: show what happened (clamp=False)
                rec.send_columns(f"transforms/{joint.name}", indexes=index,
                                 columns=joint.compute_transform_columns(vis_qpos[:, adr].tolist(), clamp=False))
            if self.scenario.urdf is None:             # the bench: a box for the moving mass
                adr = plant.pm.qpos_adr[0]
                x0 = float(plant.model.body("mass").pos[0])
                centers = np.stack([x0 + vis_qpos[:, adr], np.zeros_like(vis_t), np.zeros_like(vis_t)], axis=1)
                rec.send_columns("bench/mass", indexes=index,
                                 columns=rr.Boxes3D.columns(centers=centers, half_sizes=np.full((len(vis_t), 3), 0.05)))
            for i, c in enumerate(plant.names):
                base, rod = plant.pm.site_ids[i]
                strips = np.stack([vis_sites[:, base], vis_sites[:, rod]], axis=1)     # (T, 2, 3)
                rec.send_columns(f"cylinders/{c}", indexes=index, columns=rr.LineStrips3D.columns(strips=strips))
        if time.perf_counter() - self._flushed > self.FLUSH_EVERY_S:
            rec.flush()
            self._flushed = time.perf_counter()

    def _send_modes(self, entry, rows: np.ndarray) -> None:
        """A text line at each row whose mode differs from the row before (the first row of the run too)."""
        c, col, last = entry
        mode = rows[:, col]
        prev = np.concatenate([[np.nan if last is None else last], mode[:-1]])
        at = np.flatnonzero(np.isfinite(mode) & ~(mode == prev))
        entry[2] = mode[-1]
        if not len(at):
            return
        names = [self.mode_names[int(m)] if 0 <= int(m) < len(self.mode_names) else f"mode {int(m)}"
                 for m in mode[at]]
        self.rec.send_columns(f"{c}/mode/log", indexes=[rr.TimeColumn(TIMELINE, duration=rows[at, 0])],
                              columns=rr.TextLog.columns(text=[f"{c}: {n}" for n in names],
                                                         level=["INFO"] * len(at)))

    def _send_monitor(self, entry, rows: np.ndarray) -> None:
        """A text line where a joint's monitor raises its alarm, names a fault, or starts or ends a stop."""
        c, cols, last = entry
        state = np.nan_to_num(rows[:, cols])
        prev = np.vstack([np.zeros((1, 3)) if last is None else last[None, :], state[:-1]])
        entry[2] = state[-1]
        lines, times = [], []
        for k in np.flatnonzero(np.any(state != prev, axis=1)):
            alarm, code, stop = state[k]
            if alarm != prev[k, 0] and alarm:
                lines.append(f"{c}: alarm")
            if code != prev[k, 1] and 0 < code < len(self.fault_names) - 1:      # the last: not yet isolated
                lines.append(f"{c}: {self.fault_names[int(code)]}")
            if stop != prev[k, 2]:
                lines.append(f"{c}: controlled stop {'starts' if stop else 'ends'}")
            times += [rows[k, 0]] * (len(lines) - len(times))
        if lines:
            self.rec.send_columns("monitor/log", indexes=[rr.TimeColumn(TIMELINE, duration=np.array(times))],
                                  columns=rr.TextLog.columns(text=lines, level=["WARN"] * len(lines)))

    def _send_faults(self, entry, rows: np.ndarray) -> None:
        """A text line where a fault starts or ends."""
        label, col, last = entry
        active = rows[:, col]
        prev = np.concatenate([[0.0 if last is None else last], active[:-1]])
        at = np.flatnonzero(active != prev)
        entry[2] = active[-1]
        if len(at):
            self.rec.send_columns("faults/log", indexes=[rr.TimeColumn(TIMELINE, duration=rows[at, 0])],
                                  columns=rr.TextLog.columns(
                                      text=[f"{label} {'starts' if active[a] else 'ends'}" for a in at],
                                      level=["WARN"] * len(at)))

    def close(self) -> None:
        self._send()
        try:
            self.rec.flush(timeout_sec=self.CLOSE_TIMEOUT_S)
        except Exception as exc:       # rerun's file writer failed (a full disk) or hangs: the disk's error
            self.abort()
            raise OSError(f"the recording could not be written: {exc}") from None
        self.rec.disconnect()

    #: seconds a recording's last flush may take before it counts as a failed write (rerun's file writer
    #: can wait forever for a disk that is full)
    CLOSE_TIMEOUT_S = 120.0

    def abort(self) -> None:
        """Drop the stream without waiting for its file (an error path: the file keeps what reached it)."""
        try:
            self.rec.flush(timeout_sec=0.0)
        except Exception:              # noqa: BLE001  (already failing: nothing more to say)
            pass
        try:
            self.rec.disconnect()
        except Exception:              # noqa: BLE001
            pass


def write_recording(path: Path, result, application_id: str = "boomsim") -> None:
    """Write `result` (a cosim.RunResult held in memory) to `path` as a .rrd file."""
    writer = RecordingWriter(path, result.scenario, result.plant, result.columns, result.telemetry_shown,
                             application_id, mode_names=result.mode_names, fault_names=result.fault_names)
    writer.write(result.signals, result.vis_time, result.vis_qpos, result.vis_sites)
    writer.close()
