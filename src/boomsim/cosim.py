"""Co-simulation: MuJoCo rigid bodies + the hydraulic network + sensors + a controller, stepped together.

This is the one module that wires the blocks together (and, with `model`, the only one that touches raw
MuJoCo indices). Per plant step k (dt = scenario `run.dt`, which is also MuJoCo's timestep):

    1. hydraulics: cylinder lengths/rates from MuJoCo's tendons and the held valve commands advance the
       pressures over the last step (implicit, see `hydraulics.network`); the rod forces go into `data.ctrl`
    2. on a control sample (every `run.dt * n` s): sensors are read (with noise and quantisation) and the
       controller writes new valve commands, held until the next sample
    3. on a recording sample: one row of every signal is written to a preallocated buffer
    4. mujoco.mj_step

A run stops early, keeping what it recorded, when the hydraulics diverge (NaN, pressure past
`fluid.divergence_pressure`), MuJoCo reports an unstable acceleration, or the user presses Ctrl-C.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numba import njit

import controllers
from boomsim.errors import InputError
from boomsim.hydraulics.network import (E_CAVITATION, E_CAVITATION_STEPS, E_CAVITATION_VOLUME, E_FRICTION, E_LEAK,
                                        E_LS, E_NEWTON_MAX, E_NOT_CONVERGED, E_P_MAX, E_P_MIN, E_PUMP, E_PUMP_VOLUME, E_REGEN_VOLUME,
                                        E_RELIEF_VOLUME,
                                        E_RELIEF, E_THROTTLE1, E_VMIN_STEPS, E_WORK, O_FORCE, O_P1, O_P2, O_PLS,
                                        O_PS, O_Q1, O_QHEAD, O_QPUMP, O_QRELIEF, O_QROD, O_QSUPPLY, O_V, O_X,
                                        STATUS_DIVERGED, STATUS_OK, HydraulicNetwork, hydraulic_step)
from boomsim.hydraulics.supply import SP_LSMARGIN
from boomsim.model import build_arm, build_bench, check_step_size
from boomsim.scenario import Scenario, hydraulics_from_table, merge, read_toml
from controllers.base import PlantInfo, SensorReadings

#: Per-cylinder signal columns, prefixed "<cylinder>." (units in the name).
CYLINDER_SIGNALS = (
    ("q_rad", "joint angle (bench: position, m)"), ("qd_rad_s", "joint rate (bench: m/s)"),
    ("x_m", "stroke from fully retracted"), ("v_m_s", "stroke rate"), ("force_N", "net rod force on the arm"),
    ("p_head_Pa", "head pressure P_1, absolute"), ("p_rod_Pa", "rod-end pressure P_2, absolute"),
    ("q_head_m3_s", "Q_1 = Q_v2 - Q_v1 - Q_v3 into the head (eq. 3)"),
    ("q_rod_m3_s", "Q_2 = -Q_v3 - Q_v4 + Q_v5 out of the rod end (eq. 3)"),
) + tuple((f"q_v{c}_m3_s", f"flow through cartridge {c} in its port direction (eq. 4)") for c in range(1, 6)) \
  + tuple((f"x_v{c}", f"opening of cartridge {c}, fraction of full") for c in range(1, 6)) \
  + tuple((f"u_v{c}_V", f"command of cartridge {c}") for c in range(1, 6))
SUPPLY_SIGNALS = (
    ("supply.p_Pa", "supply pressure, absolute"), ("supply.q_pump_m3_s", "pump flow"),
    ("supply.q_relief_m3_s", "relief flow to tank"), ("supply.q_valves_m3_s", "flow into valves 2 and 4"),
    ("supply.p_ls_Pa", "highest pressure fed from the supply (load-sensing signal)"),
    ("supply.power_cp_W", "(p_s - p_t) Q_pump"), ("supply.power_ls_W", "(p_LS + margin - p_t) Q_valves"),
    ("energy.supply_cp_J", "cumulative pump energy"), ("energy.supply_ls_J", "cumulative load-sensing energy"),
    ("energy.relief_J", "cumulative relief loss"), ("energy.throttle_J", "cumulative throttling loss, all valves"),
    ("energy.work_J", "cumulative mechanical work on the arm"),
    ("energy.regen_m3", "cumulative cross-port (valve 3) volume"),
)
N_CYL_SIGNALS = len(CYLINDER_SIGNALS)


def signal_names(cylinders, telemetry_names) -> list[str]:
    names = ["time_s"]
    for c in cylinders:
        names += [f"{c}.{s}" for s, _ in CYLINDER_SIGNALS]
    names += [s for s, _ in SUPPLY_SIGNALS]
    names += [f"ctrl.{t}" for t in telemetry_names]
    return names


@njit(cache=True)
def _record_row(row, t, qpos, qvel, qadr, dadr, o, xv, volts, e, ls_margin, p_tank, tele):
    n = xv.shape[0]
    row[0] = t
    k = 1
    for i in range(n):
        row[k] = qpos[qadr[i]]
        row[k + 1] = qvel[dadr[i]]
        row[k + 2] = o[i, O_X]
        row[k + 3] = o[i, O_V]
        row[k + 4] = o[i, O_FORCE]
        row[k + 5] = o[i, O_P1]
        row[k + 6] = o[i, O_P2]
        row[k + 7] = o[i, O_QHEAD]
        row[k + 8] = o[i, O_QROD]
        for c in range(5):
            row[k + 9 + c] = o[i, O_Q1 + c]
            row[k + 14 + c] = xv[i, c]
            row[k + 19 + c] = volts[i, c]
        k += 24
    ps, qsup, pls = o[n, O_PS], o[n, O_QSUPPLY], o[n, O_PLS]
    row[k] = ps
    row[k + 1] = o[n, O_QPUMP]
    row[k + 2] = o[n, O_QRELIEF]
    row[k + 3] = qsup
    row[k + 4] = pls
    row[k + 5] = (ps - p_tank) * o[n, O_QPUMP]
    row[k + 6] = (pls + ls_margin - p_tank) * qsup if (qsup > 0.0 and pls > 0.0) else 0.0
    row[k + 7] = e[n, E_PUMP]
    row[k + 8] = e[n, E_LS]
    row[k + 9] = e[n, E_RELIEF]
    thr = 0.0
    work = 0.0
    regen = 0.0
    for i in range(n):
        for c in range(5):
            thr += e[i, E_THROTTLE1 + c]
        work += e[i, E_WORK]
        regen += e[i, E_REGEN_VOLUME]
    row[k + 10] = thr
    row[k + 11] = work
    row[k + 12] = regen
    k += 13
    for j in range(tele.shape[0]):
        row[k + j] = tele[j]


@njit(cache=True)
def _sense(out_q, out_ph, out_pr, qpos, qadr, p, noise, std_q, res_q, std_p, res_p):
    """Sensor readings with Gaussian noise and quantisation; returns the supply pressure reading."""
    n = out_q.shape[0]
    for i in range(n):
        out_q[i] = qpos[qadr[i]] + std_q * noise[i]
        out_ph[i] = p[2 * i] + std_p * noise[n + i]
        out_pr[i] = p[2 * i + 1] + std_p * noise[2 * n + i]
        if res_q > 0.0:
            out_q[i] = res_q * np.round(out_q[i] / res_q)
        if res_p > 0.0:
            out_ph[i] = res_p * np.round(out_ph[i] / res_p)
            out_pr[i] = res_p * np.round(out_pr[i] / res_p)
    ps = p[2 * n] + std_p * noise[3 * n]
    if res_p > 0.0:
        ps = res_p * np.round(ps / res_p)
    return ps


def _whole_ratio(period: float, dt: float, where: str, what: str) -> int:
    n = period / dt
    if abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) < 1:
        raise InputError(where, f"got a period of {period:g} s; allowed: a whole multiple of the plant step "
                         f"run.dt = {dt:g} s ({what})")
    return int(round(n))


class Plant:
    """The plant of a scenario: MuJoCo model and data, hydraulic network, initial state, sensor settings."""

    def __init__(self, scenario: Scenario):
        s = self.scenario = scenario
        dt = s.run.dt
        hyd = s.hydraulics
        self.names = s.cylinder_names
        if s.kind == "arm":
            self.pm = build_arm(s.urdf, hyd.cylinders, s.arm.payload, dt)
        else:
            self.pm = build_bench(hyd.cylinders["bench"], s.bench.mass, s.bench.viscous_friction, s.bench.x0, dt)
        self.model = self.pm.model
        self.data = mujoco.MjData(self.model)
        assert list(self.pm.tendon_ids) == list(range(len(self.names)))   # tendons == cylinders, in order
        assert list(self.pm.actuator_ids) == list(range(len(self.names)))
        self.net = HydraulicNetwork([hyd.cylinders[n] for n in self.names], [list(hyd.valves[n]) for n in self.names],
                                    hyd.supply, hyd.fluid, dt)
        self.reset()
        check_step_size(self.pm, self.data, hyd.cylinders, hyd.fluid.bulk_modulus, dt)
        self.reset()

    def hold_pressures(self, p_rod: np.ndarray) -> np.ndarray:
        """Head pressures [Pa] that hold the arm still at its current pose against gravity, given p_rod."""
        m, d = self.model, self.data
        mujoco.mj_forward(m, d)
        jac = np.zeros((m.ntendon, m.nv))
        mujoco.mju_sparse2dense(jac, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
        moment = jac[:, self.pm.dof_adr]                       # (cylinders, joints): dx_L/dq
        force = np.linalg.solve(moment.T, d.qfrc_bias[self.pm.dof_adr])
        pt = self.net.fluid.tank_pressure
        return pt + (force + (p_rod - pt) * self.net.cyl[:, 1]) / self.net.cyl[:, 0]

    def reset(self) -> None:
        s, m, d = self.scenario, self.model, self.data
        mujoco.mj_resetData(m, d)
        n = len(self.names)
        if s.kind == "arm":
            for j, adr in zip(self.pm.joints, self.pm.qpos_adr):
                d.qpos[adr] = s.initial_q[j]
            mujoco.mj_forward(m, d)
            p_rod = np.full(n, s.arm.p_rod)
            hold = self.hold_pressures(p_rod)
            p_head = np.array([hold[i] if s.initial_p_head[c] is None else s.initial_p_head[c]
                               for i, c in enumerate(self.names)])
            fl = self.net.fluid
            for i, c in enumerate(self.names):
                if s.initial_p_head[c] is None and not fl.cavitation_pressure < p_head[i] < fl.divergence_pressure:
                    raise InputError(f"plant.initial.q.{c}", f"the {c} cylinder cannot hold this pose with "
                                     f"p_rod = {s.arm.p_rod:g} Pa (needs p_head = {p_head[i]:.4g} Pa)")
        else:
            d.qvel[self.pm.dof_adr[0]] = s.bench.v0
            mujoco.mj_forward(m, d)
            p_head, p_rod = np.array([s.bench.p_head0]), np.array([s.bench.p_rod0])
        mujoco.mj_forward(m, d)
        self.net.reset(d.ten_length.copy(), p_head, p_rod)
        self.stored0 = self.net.stored_energy()
        d.ctrl[:] = 0.0

    def info(self, control_dt: float, nominal) -> PlantInfo:
        cmax = np.array([[v.command_max for v in self.scenario.hydraulics.valves[n]] for n in self.names])
        return PlantInfo(cylinders=self.names, joints=self.pm.joints, control_dt=control_dt, nominal=nominal,
                         urdf=self.scenario.urdf, command_max=cmax)


def nominal_hydraulics(scenario: Scenario):
    """The controllers' nominal parameters: the model's own file without the scenario's [hydraulics] changes."""
    if scenario.kind != "arm":
        return scenario.hydraulics
    base = read_toml(scenario.hydraulics_file, "plant.hydraulics")
    return hydraulics_from_table(merge(base, {}), scenario.cylinder_names, "nominal hydraulics")


@dataclass
class RunResult:
    """What a run produced: signal buffer (rows, columns named in `columns`), 3D poses, summary, status."""

    columns: list[str]
    signals: np.ndarray
    vis_time: np.ndarray
    vis_qpos: np.ndarray
    vis_sites: np.ndarray
    summary: dict
    scenario: Scenario
    plant: Plant = field(repr=False, default=None)

    def column(self, name: str) -> np.ndarray:
        return self.signals[:, self.columns.index(name)]


class Simulation:
    """A scenario's plant and controller, ready to run (`run()` returns a `RunResult`)."""

    def __init__(self, scenario: Scenario, controller=None):
        self.scenario = s = scenario
        dt = s.run.dt
        self.n_ctrl = _whole_ratio(1.0 / s.run.control_rate, dt, "run.control_rate", "the control period")
        rec_rate = s.run.record_rate or s.run.control_rate
        self.n_rec = _whole_ratio(1.0 / rec_rate, dt, "run.record_rate", "the recording period")
        self.n_vis = max(1, int(round(1.0 / (s.run.visual_rate * dt))))
        self.plant = Plant(s)
        info = self.plant.info(self.n_ctrl * dt, nominal_hydraulics(s))
        if controller is None:
            if s.kind == "bench":
                volts = [[1.0 if o else 0.0 for o in s.bench_open]]
                controller = controllers.make("constant", {"volts": volts}, info)
            else:
                controller = controllers.make(s.controller, s.controller_params, info)
        self.controller = controller
        self.info = info
        self.rng = np.random.default_rng(s.run.seed)

    def run(self, progress: bool = False) -> RunResult:
        s, plant = self.scenario, self.plant
        m, d, net = plant.model, plant.data, plant.net
        ctrl = self.controller
        ctrl.reset(self.info)
        dt = s.run.dt
        n = len(plant.names)
        n_steps = int(round(s.run.duration / dt))
        tele_names = tuple(getattr(ctrl, "telemetry_names", ()))
        columns = signal_names(plant.names, tele_names)
        n_rows = n_steps // self.n_rec + 1
        buf = np.full((n_rows, len(columns)), np.nan)
        n_vis_rows = n_steps // self.n_vis + 1
        vis_t = np.zeros(n_vis_rows)
        vis_q = np.zeros((n_vis_rows, m.nq))
        vis_sites = np.zeros((n_vis_rows, m.nsite, 3))
        tele = np.zeros(len(tele_names))
        volts = np.zeros((n, 5))
        sensors = SensorReadings(n)
        sens = s.sensors
        noise_block = 4096
        noise = self.rng.standard_normal((noise_block, 3 * n + 1))
        qadr = plant.pm.qpos_adr.astype(np.int64)
        dadr = plant.pm.dof_adr.astype(np.int64)
        ten_len, ten_vel, qpos, qvel, d_ctrl = d.ten_length, d.ten_velocity, d.qpos, d.qvel, d.ctrl
        p = net.p
        ls_margin = float(net.sup[SP_LSMARGIN])
        pt = net.fluid.tank_pressure
        kargs = net.kernel_args()
        warn_badqacc = int(mujoco.mjtWarning.mjWARN_BADQACC)
        status, message = "completed", ""
        n_not_converged = 0
        row = vis_row = noise_row = 0
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=round(s.run.duration, 6), unit="sim s", disable=None, mininterval=0.5,
                       bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} sim s [{elapsed}<{remaining}]")
        wall0 = time.perf_counter()
        k = 0
        try:
            for k in range(n_steps + 1):
                t = k * dt
                # mj_step1 brings tendon lengths/rates (and sites) up to the present state; forces set before
                # mj_step2 then act over the coming step (MuJoCo's documented control split)
                mujoco.mj_step1(m, d)
                code = hydraulic_step(dt, ten_len, ten_vel, volts, *kargs, d_ctrl)
                if code != STATUS_OK:
                    if code == STATUS_DIVERGED:
                        status = "diverged"
                        worst = int(np.argmax(np.where(np.isfinite(p), p, np.inf)))
                        node = "supply" if worst == 2 * n else f"{plant.names[worst // 2]} {('head', 'rod')[worst % 2]}"
                        message = (f"hydraulics diverged at t = {t:.4f} s: {node} pressure {p[worst]:.4g} Pa "
                                   f"(limit fluid.divergence_pressure = {net.fluid.divergence_pressure:g} Pa)")
                        _record_row(buf[row], t, qpos, qvel, qadr, dadr, net.outputs, net.x_valve, volts, net.energy,
                                    ls_margin, pt, tele)
                        row += 1
                        break
                    n_not_converged += 1
                if k % self.n_ctrl == 0:
                    if noise_row == noise_block:
                        noise = self.rng.standard_normal((noise_block, 3 * n + 1))
                        noise_row = 0
                    sensors.t = t
                    sensors.p_supply = _sense(sensors.q, sensors.p_head, sensors.p_rod, qpos, qadr, p,
                                              noise[noise_row], sens.angle_noise, sens.angle_resolution,
                                              sens.pressure_noise, sens.pressure_resolution)
                    noise_row += 1
                    ctrl.step(t, sensors, volts)
                    if tele_names:
                        ctrl.telemetry(tele)
                if k % self.n_rec == 0:
                    _record_row(buf[row], t, qpos, qvel, qadr, dadr, net.outputs, net.x_valve, volts, net.energy,
                                ls_margin, pt, tele)
                    row += 1
                    if d.warning[warn_badqacc].number > 0 or not math.isfinite(qpos[0]):
                        status = "diverged"
                        message = f"MuJoCo reported an unstable acceleration by t = {t:.4f} s"
                        break
                    if bar is not None and row % 200 == 0:
                        bar.update(round(t - bar.n, 6))
                if k % self.n_vis == 0:
                    vis_t[vis_row] = t
                    vis_q[vis_row] = qpos
                    vis_sites[vis_row] = d.site_xpos
                    vis_row += 1
                if k == n_steps:
                    break
                mujoco.mj_step2(m, d)
        except KeyboardInterrupt:
            status, message = "interrupted", f"interrupted by the user at t = {k * dt:.4f} s"
        wall = time.perf_counter() - wall0
        if bar is not None:
            bar.close()
        buf = buf[:row]
        result = RunResult(columns, buf, vis_t[:vis_row], vis_q[:vis_row], vis_sites[:vis_row], {}, s, plant)
        result.summary = summarize(result, status, message, wall, n_not_converged, self.controller)
        return result


def energy_terms(net: HydraulicNetwork, stored0: float) -> dict[str, float]:
    """The run's energy balance (J): supply in, work out, losses, change of stored compression energy."""
    e, n = net.energy, net.n
    throttle = float(np.sum(e[:n, E_THROTTLE1:E_THROTTLE1 + 5]))
    losses = {
        "throttle_J": throttle,
        "relief_J": float(e[n, E_RELIEF]),
        "friction_J": float(np.sum(e[:n, E_FRICTION])),
        "leakage_J": float(np.sum(e[:n, E_LEAK])),
        "cavitation_J": float(np.sum(e[:n, E_CAVITATION])),
    }
    supply = float(e[n, E_PUMP])
    work = float(np.sum(e[:n, E_WORK]))
    stored = net.stored_energy() - stored0
    total_losses = sum(losses.values())
    # fraction of the supply energy; of the largest term when the pump delivered (almost) nothing
    scale = max(supply, abs(work), total_losses, abs(stored))
    residual = (supply - work - total_losses - stored) / scale if scale > 0 else 0.0
    return dict(supply_cp_J=supply, supply_ls_J=float(e[n, E_LS]), work_J=work, losses_J=total_losses,
                stored_change_J=stored, balance_residual=residual, **{f"loss_{k}": v for k, v in losses.items()})


def summarize(result: RunResult, status: str, message: str, wall: float, n_not_converged: int, controller) -> dict:
    s, plant = result.scenario, result.plant
    net = plant.net
    e, n = net.energy, net.n
    rec_dt = 1.0 / (s.run.record_rate or s.run.control_rate)
    sim_time = float(result.signals[-1, 0]) if len(result.signals) else 0.0
    summary = {
        "scenario": s.name,
        "kind": s.kind,
        "controller": getattr(controller, "name", type(controller).__name__),
        "payload_kg": s.arm.payload if s.arm else 0.0,
        "status": status,
        "sim_time_s": sim_time,
        "wall_time_s": wall,
        "seed": s.run.seed,
        "plant_dt_s": s.run.dt,
        "control_rate_Hz": s.run.control_rate,
    }
    if message:
        summary["message"] = message
    summary["energy"] = energy_terms(net, plant.stored0)
    summary["energy"]["pump_volume_m3"] = float(e[n, E_PUMP_VOLUME])
    summary["energy"]["relief_volume_m3"] = float(e[n, E_RELIEF_VOLUME])
    summary["energy"]["regen_volume_m3"] = float(np.sum(e[:n, E_REGEN_VOLUME]))
    summary["pressure"] = {"max_Pa": float(e[n, E_P_MAX]), "min_Pa": float(e[n, E_P_MIN])}
    joints = {}
    for i, c in enumerate(plant.names):
        cyl = net.cylinders[i]
        q = result.column(f"{c}.q_rad")
        x = result.column(f"{c}.x_m")
        at_stop = (x < 0.0) | (x > cyl.stroke)
        joints[c] = {"q_min_rad": float(np.min(q)) if len(q) else math.nan,
                     "q_max_rad": float(np.max(q)) if len(q) else math.nan,
                     "end_stop_time_s": float(np.count_nonzero(at_stop) * rec_dt),
                     "p_head_max_Pa": float(np.max(result.column(f"{c}.p_head_Pa"))) if len(q) else math.nan,
                     "p_rod_max_Pa": float(np.max(result.column(f"{c}.p_rod_Pa"))) if len(q) else math.nan}
    summary["joints"] = joints
    summary["guards"] = {
        "cavitation_steps": int(np.sum(e[:n, E_CAVITATION_STEPS])),
        "max_void_volume_m3": float(np.max(e[:n, E_CAVITATION_VOLUME])),
        "min_volume_steps": int(np.sum(e[:n, E_VMIN_STEPS])),
        "newton_not_converged_steps": int(e[n, E_NOT_CONVERGED]),
        "newton_max_iterations": int(e[n, E_NEWTON_MAX]),
    }
    return summary
