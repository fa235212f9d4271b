"""Co-simulation: MuJoCo rigid bodies + the hydraulic network + sensors + a controller, stepped together.

This is the one module that wires the blocks together (and, with `model`, the only one that touches raw
MuJoCo indices). Per plant step k (dt = scenario `run.dt`, which is also MuJoCo's timestep):

    1. mj_step1: MuJoCo brings positions, tendon lengths and rates up to the present state
    2. hydraulics: cylinder lengths/rates and the held valve commands advance the pressures over the last
       step (implicit, see `hydraulics.network`); the rod forces go into `data.ctrl`
    3. on a control sample (every `1 / run.control_rate` s): sensors are read (noise, quantisation) and the
       controller writes new valve commands, held until the next sample
    4. on a recording sample: one row of every signal goes into a preallocated buffer (and 3D poses at
       `run.visual_rate`)
    5. mj_step2: MuJoCo applies the forces and integrates

The loop itself is compiled (numba, `_advance`) and calls MuJoCo's C functions directly (`boomsim.mjc`): a
Python-level loop costs more per step than MuJoCo does. It returns to Python every 0.5 s of simulated time
(MuJoCo warnings, progress bar, Ctrl-C), and at every sample of a controller that has no compiled kernel.

A run stops early, keeping what it recorded, when the hydraulics diverge (NaN, pressure past
`fluid.divergence_pressure`), MuJoCo reports an unstable acceleration, or the user presses Ctrl-C.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import math
import signal
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import mujoco
import numpy as np
from numba import njit, typeof
from numba.core import types as nb_types
from numba.core.errors import NumbaExperimentalFeatureWarning
from numba.experimental import structref

import controllers
from boomsim.errors import ControllerExit, HardStop, InputError, describe
from boomsim.faults import FaultSchedule, apply_events, sensor_faults
from boomsim.jit_cache import compile_ahead
from boomsim.usercode import user_code
from boomsim.hydraulics.network import (E_CAVITATION, E_CAVITATION_STEPS, E_COMPRESSION, ES_COMPRESSION, E_CAVITATION_VOLUME, E_FRICTION, E_LEAK,
                                        ES_LS, ES_NEWTON_MAX, ES_NOT_CONVERGED, ES_P_MAX, ES_P_MIN, E_PISTON, E_PORT, E_PORT_RELIEF_VOLUME,
                                        E_ANTICAV_VOLUME, E_INTEGRATION, ES_INTEGRATION, ES_PUMP, ES_PUMP_VOLUME,
                                        E_REGEN_VOLUME,
                                        ES_RELIEF_VOLUME,
                                        ES_RELIEF, E_THROTTLE1, E_VMIN_STEPS, E_WORK, O_FORCE, O_P1, O_P2, OS_PLS,
                                        OS_PS, O_Q1, O_QHEAD, OS_QPUMP, OS_QRELIEF, O_QROD, OS_QSUPPLY, O_V, O_X,
                                        STATUS_DIVERGED, HydraulicNetwork, hydraulic_step)
from boomsim.hydraulics.cylinder import CP_A1, CP_A2
from boomsim.hydraulics.supply import SP_LSMARGIN
from boomsim.mjc import mj_step1, mj_step2
from boomsim.model import PlantModel, build_arm, build_bench, check_step_size, tendon_jacobian
from boomsim.scenario import Scenario, hydraulics_from_table, read_toml
from boomsim.stats import RunStats
from controllers.base import NO_KERNEL, PlantInfo, SensorReadings, call_kernel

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
# where each signal sits in a cylinder's block and in the supply block of a row: from the lists above
_CYL = {name: k for k, (name, _) in enumerate(CYLINDER_SIGNALS)}
R_Q, R_QD, R_X, R_V, R_F = _CYL["q_rad"], _CYL["qd_rad_s"], _CYL["x_m"], _CYL["v_m_s"], _CYL["force_N"]
R_P1, R_P2, R_QH, R_QR = _CYL["p_head_Pa"], _CYL["p_rod_Pa"], _CYL["q_head_m3_s"], _CYL["q_rod_m3_s"]
R_QV1, R_XV1, R_UV1 = _CYL["q_v1_m3_s"], _CYL["x_v1"], _CYL["u_v1_V"]        # then v2..v5
_SUP = {name: k for k, (name, _) in enumerate(SUPPLY_SIGNALS)}
(RS_PS, RS_QPUMP, RS_QRELIEF, RS_QVALVES, RS_PLS, RS_PCP, RS_PLSW, RS_ECP, RS_ELS, RS_ERELIEF, RS_ETHROTTLE, RS_EWORK,
 RS_REGEN) = (_SUP[n] for n in ("supply.p_Pa", "supply.q_pump_m3_s", "supply.q_relief_m3_s", "supply.q_valves_m3_s",
                                "supply.p_ls_Pa", "supply.power_cp_W", "supply.power_ls_W", "energy.supply_cp_J",
                                "energy.supply_ls_J", "energy.relief_J", "energy.throttle_J", "energy.work_J",
                                "energy.regen_m3"))
#: rows the run's signal buffer holds (memory flat in duration: about 1 KB a row)
ROW_CAPACITY = 4096
N_CYL_SIGNALS = len(CYLINDER_SIGNALS)          # the blocks `_record_row` writes, in this order
N_SUPPLY_SIGNALS = len(SUPPLY_SIGNALS)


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
        row[k + R_Q] = qpos[qadr[i]]
        row[k + R_QD] = qvel[dadr[i]]
        row[k + R_X] = o[i, O_X]
        row[k + R_V] = o[i, O_V]
        row[k + R_F] = o[i, O_FORCE]
        row[k + R_P1] = o[i, O_P1]
        row[k + R_P2] = o[i, O_P2]
        row[k + R_QH] = o[i, O_QHEAD]
        row[k + R_QR] = o[i, O_QROD]
        for c in range(5):
            row[k + R_QV1 + c] = o[i, O_Q1 + c]
            row[k + R_XV1 + c] = xv[i, c]
            row[k + R_UV1 + c] = volts[i, c]
        k += N_CYL_SIGNALS
    ps, qsup, pls = o[n, OS_PS], o[n, OS_QSUPPLY], o[n, OS_PLS]
    row[k + RS_PS] = ps
    row[k + RS_QPUMP] = o[n, OS_QPUMP]
    row[k + RS_QRELIEF] = o[n, OS_QRELIEF]
    row[k + RS_QVALVES] = qsup
    row[k + RS_PLS] = pls
    row[k + RS_PCP] = (ps - p_tank) * o[n, OS_QPUMP]
    row[k + RS_PLSW] = (pls + ls_margin - p_tank) * qsup if (qsup > 0.0 and pls > 0.0) else 0.0
    row[k + RS_ECP] = e[n, ES_PUMP]
    row[k + RS_ELS] = e[n, ES_LS]
    row[k + RS_ERELIEF] = e[n, ES_RELIEF]
    thr = 0.0
    work = 0.0
    regen = 0.0
    for i in range(n):
        for c in range(5):
            thr += e[i, E_THROTTLE1 + c]
        work += e[i, E_WORK]
        regen += e[i, E_REGEN_VOLUME]
    row[k + RS_ETHROTTLE] = thr
    row[k + RS_EWORK] = work
    row[k + RS_REGEN] = regen
    k += N_SUPPLY_SIGNALS
    for j in range(tele.shape[0]):
        row[k + j] = tele[j]


@njit(cache=True)
def _sense(values, qpos, qadr, p, noise, std_q, res_q, std_p, res_p):
    """Sensor readings with Gaussian noise and quantisation into `values` = [q (N), p_head (N), p_rod (N),
    p_supply] (the SensorReadings layout)."""
    n = qadr.shape[0]
    for i in range(n):
        values[i] = qpos[qadr[i]] + std_q * noise[i]
        values[n + i] = p[2 * i] + std_p * noise[n + i]
        values[2 * n + i] = p[2 * i + 1] + std_p * noise[2 * n + i]
    values[3 * n] = p[2 * n] + std_p * noise[3 * n]
    if res_q > 0.0:
        for i in range(n):
            values[i] = res_q * np.round(values[i] / res_q)
    if res_p > 0.0:
        for j in range(n, 3 * n + 1):
            values[j] = res_p * np.round(values[j] / res_p)


#: a run's files keep at most this many signal rows by default (run.record_rate = 0): README "Output files"
DEFAULT_MAX_ROWS = 200_000


def auto_decimation(samples: int) -> int:
    """The default recording period in control samples: 1, 2, 5, 10, 20, 50, ... the first that keeps
    `samples` control samples to at most DEFAULT_MAX_ROWS rows (10 s at 1 kHz: 1; an hour: 20, i.e. 50 Hz)."""
    m, ladder = 1, (1, 2, 5)
    for decade in range(12):
        for step in ladder:
            m = step * 10 ** decade
            if samples // m + 1 <= DEFAULT_MAX_ROWS:
                return m
    return m


def _whole_ratio(period: float, dt: float, where: str, what: str) -> int:
    n = period / dt
    if period < dt * (1.0 - 1e-9):
        raise InputError("run.dt", f"got {dt:g} s; allowed: at most {what} {period:g} s ({where})")
    if abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) < 1:
        raise InputError(where, f"got a period of {period:g} s; allowed: a whole multiple of the plant step "
                         f"run.dt = {dt:g} s ({what})")
    return int(round(n))


def plant_model(s: Scenario) -> PlantModel:
    """The scenario's MuJoCo model: the arm from its URDF with cylinders and payload, or the bench."""
    hyd = s.hydraulics
    if s.kind == "arm":
        return build_arm(s.urdf, hyd.cylinders, s.arm.payload, s.run.dt, s.links)
    return build_bench(hyd.cylinders["bench"], s.bench.mass, s.bench.viscous_friction, s.bench.x0, s.run.dt)


class Plant:
    """The plant of a scenario: MuJoCo model and data, hydraulic network, initial state, sensor settings."""

    def __init__(self, scenario: Scenario, valve_block: str = "programmable"):
        """valve_block: "programmable" (each cylinder behind its five cartridges, Fig. 1) or
        "four_way_spool" (behind the scenario's `hydraulics.spool`); `valve_block_for` picks it."""
        s = self.scenario = scenario
        hyd = s.hydraulics
        self.names = s.cylinder_names
        self.pm = plant_model(s)
        self.model = self.pm.model
        self.data = mujoco.MjData(self.model)
        assert list(self.pm.tendon_ids) == list(range(len(self.names)))   # tendons == cylinders, in order
        assert list(self.pm.actuator_ids) == list(range(len(self.names)))
        #: each cartridge of this plant, its scatter drawn from the run's seed
        self.valves = hyd.scatter.apply([list(hyd.valves[n]) for n in self.names], s.run.seed)
        self._connect(valve_block)
        check_step_size(self.pm, self.data, hyd.cylinders, hyd.fluid.bulk_modulus, s.run.dt)   # changes no state

    def _connect(self, valve_block: str) -> None:
        """The hydraulic network of the cylinders behind `valve_block`, and the initial state."""
        hyd = self.scenario.hydraulics
        self.valve_block = valve_block
        spools = [hyd.spool] * len(self.names) if valve_block == "four_way_spool" else None
        self.net = HydraulicNetwork([hyd.cylinders[n] for n in self.names], self.valves, hyd.supply, hyd.fluid,
                                    self.scenario.run.dt, spools)
        #: the scenario's faults on this network (the controllers never see them)
        self.faults = FaultSchedule(self.scenario.faults, self)
        self.reset()

    def behind(self, valve_block: str) -> "Plant":
        """This plant behind another valve block: its own network, the same model, MjData and cartridges (so
        one of the two at a time: `check_buildable` checks a sample's plant for each block this way)."""
        other = copy.copy(self)
        other._connect(valve_block)
        return other

    def hold_pressures(self, p_rod: np.ndarray) -> np.ndarray:
        """Head pressures [Pa] that hold the arm still at its current pose against gravity, given p_rod."""
        m, d = self.model, self.data
        mujoco.mj_forward(m, d)
        moment = tendon_jacobian(m, d)[:, self.pm.dof_adr]     # (cylinders, joints): dx_L/dq
        force = np.linalg.solve(moment.T, d.qfrc_bias[self.pm.dof_adr])
        pt = self.net.fluid.tank_pressure
        return pt + (force + (p_rod - pt) * self.net.cyl[:, CP_A2]) / self.net.cyl[:, CP_A1]

    def reset(self) -> None:
        s, m, d = self.scenario, self.model, self.data
        self.faults.reset()                    # the kernel rows as built: no fault acts before its start
        mujoco.mj_resetData(m, d)
        n = len(self.names)
        if s.kind == "arm":
            for j, adr in zip(self.pm.joints, self.pm.qpos_adr):
                d.qpos[adr] = s.initial_q[j]
            self._check_pose(d)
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
            p_head, p_rod = np.array([s.bench.p_head0]), np.array([s.bench.p_rod0])
        mujoco.mj_forward(m, d)
        self.net.reset(d.ten_length.copy(), p_head, p_rod)
        self.stored0 = self.net.stored_energy()
        d.ctrl[:] = 0.0

    def _check_pose(self, d) -> None:
        """The initial pose inside every joint's URDF limits and every cylinder inside its stroke (a pose
        past an end stop starts on the stop's spring: 27 MPa against a 9 MPa relief, measured)."""
        m, s = self.model, self.scenario
        for j, adr in zip(self.pm.joints, self.pm.qpos_adr):
            self._check_in_limits(j, d.qpos[adr], f"plant.initial.q.{j}")
        mujoco.mj_kinematics(m, d)
        mujoco.mj_tendon(m, d)
        for i, c in enumerate(self.names):
            cyl = s.hydraulics.cylinders[c]
            x = d.ten_length[self.pm.tendon_ids[i]] - cyl.closed_length
            if not 0.0 <= x <= cyl.stroke:
                raise InputError(f"plant.initial.q.{self.pm.joints[i]}",
                                 f"puts the {c} cylinder at {x:.4g} m of its stroke; allowed: [0, {cyl.stroke:g}] m "
                                 f"(hydraulics.cylinders.{c}.closed_length = {cyl.closed_length:g} m, "
                                 f"stroke = {cyl.stroke:g} m)")

    def check_reference(self, blocks) -> None:
        """Every trajectory target inside its joint's URDF limits (`controllers.task.task_blocks` rows)."""
        from controllers.arc_kernel import J_NSEG, J_SEG
        for i, j in enumerate(self.pm.joints):
            for k in range(int(blocks[i, J_NSEG])):
                self._check_in_limits(j, blocks[i, J_SEG + 3 * k + 2], f"task.trajectory.{j}[{k}].q")

    def _check_in_limits(self, joint: str, q: float, where: str) -> None:
        m = self.model
        jid = m.joint(joint).id
        lo, hi = m.jnt_range[jid]
        if m.jnt_limited[jid] and not lo <= q <= hi:
            raise InputError(where, f"got {q:g} rad; allowed: within the URDF's limits [{lo:g}, {hi:g}] rad")

    def info(self, control_dt: float, nominal) -> PlantInfo:
        cmax = np.array([[v.command_max for v in self.scenario.hydraulics.valves[n]] for n in self.names])
        return PlantInfo(cylinders=self.names, joints=self.pm.joints, control_dt=control_dt, nominal=nominal,
                         urdf=self.scenario.urdf, command_max=cmax, valve_block=self.valve_block)


def valve_block_for(scenario: Scenario, controller) -> str:
    """The valve block a run's plant has: the scenario's `hydraulics.valve_block`, or with "auto" the first of
    the controller's `valve_blocks` (a class or an instance; default: the programmable valve only) that the
    model describes. A controller that cannot drive the scenario's block is an InputError."""
    if scenario.kind != "arm":
        return "programmable"
    blocks = tuple(getattr(controller, "valve_blocks", ("programmable",)))
    name = getattr(controller, "name", getattr(controller, "__name__", "the controller"))
    wanted = scenario.hydraulics.valve_block
    if wanted == "auto":
        for block in blocks:
            if block == "programmable" or scenario.hydraulics.spool is not None:
                return block
        raise InputError("hydraulics.valve_block", f"{name!r} drives only {', '.join(blocks)}; this model's "
                         "hydraulics file has no [spool]")
    if wanted not in blocks:
        raise InputError("hydraulics.valve_block", f"got {wanted!r}; {name!r} drives: {', '.join(blocks)}")
    return wanted


def nominal_hydraulics(scenario: Scenario):
    """The controllers' nominal parameters: the model's own file without the scenario's [hydraulics] changes."""
    if scenario.kind != "arm":
        return scenario.hydraulics
    path = Path(scenario.hydraulics_file)
    stat = path.stat()
    return _nominal_of(str(path), stat.st_mtime_ns, stat.st_size, scenario.cylinder_names)


@functools.lru_cache(maxsize=16)
def _nominal_of(path: str, mtime_ns: int, size: int, names: tuple[str, ...]):
    """The nominal model of one hydraulics file, by its path and stamp: read once per process, not per run."""
    return hydraulics_from_table(read_toml(Path(path), "plant.hydraulics"), names, "nominal hydraulics")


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
    telemetry_shown: tuple | None = None         # the controller's telemetry worth a panel (None: all)
    mode_names: tuple | None = None              # what `ctrl.<joint>.mode` indexes (None: no modes)
    fault_names: tuple | None = None             # what `ctrl.<joint>.fault_isolated` indexes (None: no monitor)

    def column(self, name: str) -> np.ndarray:
        return self.signals[:, self.columns.index(name)]


class Simulation:
    """A scenario's plant and controller, ready to run (`run()` returns a `RunResult`)."""

    def __init__(self, scenario: Scenario, controller=None, _shared: dict | None = None):
        """_shared (`check_buildable`): plants and controllers built before, by what they are built from; a
        Simulation that takes one of them only checks, it must not run."""
        self.scenario = s = scenario
        dt = s.run.dt
        self.n_ctrl = _whole_ratio(1.0 / s.run.control_rate, dt, "run.control_rate", "the control period")
        if s.run.record_rate:
            self.n_rec = _whole_ratio(1.0 / s.run.record_rate, dt, "run.record_rate", "the recording period")
        else:
            self.n_rec = self.n_ctrl * auto_decimation(int(round(s.run.duration / dt)) // self.n_ctrl)
        self.n_vis = max(1, int(round(1.0 / (s.run.visual_rate * dt))))
        # the plant gets the valve block its controller drives (a bench has fixed orifices whatever drives it)
        if controller is None and s.kind == "arm":
            with user_code():                            # importing a user's module runs its code
                driver = controllers.controller_class(s.controller)
        else:
            driver = controller
        block = valve_block_for(s, driver)
        if _shared is None:
            self.plant = Plant(s, block)
        else:       # what a plant is built from: the scenario but its names and controller (a model per block);
            # its hydraulics by identity (a sample's runs share one object, `scenario._ARM`, and an entry of
            # `shared` keeps it alive, so no other object has its id meanwhile)
            plant = (id(s.hydraulics), repr(dataclasses.replace(s, name="", description="", controller="",
                                                                 controller_params={}, hydraulics=None)))

            def build_plant():
                same = [p for k, p in _shared.get("plant", {}).items() if k[1] == plant]
                return same[0].behind(block) if same else Plant(s, block)
            self.plant = _built(_shared, ("plant", plant, block), build_plant)
        if s.kind == "arm" and s.task:
            from controllers.task import task_blocks
            self.plant.check_reference(task_blocks(s.task, self.plant.names)[0])
        info = self.plant.info(self.n_ctrl * dt, nominal_hydraulics(s))
        if controller is None:
            if s.kind == "bench":
                volts = [[1.0 if o else 0.0 for o in s.bench_open]]
                controller = controllers.make("constant", {"volts": volts}, info)
            else:
                def make():
                    with user_code():
                        return controllers.make(s.controller, s.controller_params, info, s.task)
                # what a controller is built from: its name and table, the task, what it knows of the plant
                controller = make() if _shared is None else _built(_shared, (
                    "controller", s.controller, json.dumps(s.controller_params, sort_keys=True, default=repr),
                    json.dumps(s.task, sort_keys=True, default=repr), str(s.hydraulics_file),
                    repr(dataclasses.replace(info, nominal=None, command_max=None)), info.command_max.tobytes()),
                    make)
        self.controller = controller
        self.info = info
        self.rng = np.random.default_rng(s.run.seed)
        #: called the moment the loop ends (completed, stopped or interrupted), before the summary is made:
        #: the CLI holds back further Ctrl-C / SIGTERM from there on, so the files are always written whole
        self.after_loop = None
        #: asked where the loop returns to Python (every 0.5 s simulated, or every sample of a Python
        #: controller): True stops the run as "interrupted" there (the CLI's Ctrl-C, never mid-write)
        self.stop_requested = None
        #: the run in progress (`start`), for the CLI's signal handlers
        self.episode: Episode | None = None

    def run(self, progress: bool = False, wall_limit: float | None = None, sink=None, keep: bool = True) -> RunResult:
        """Run the scenario to its end, a divergence, Ctrl-C or, with `wall_limit` [s], that much wall time
        (status "timeout"; checked every 0.5 s of simulated time, and in the main thread also by an alarm
        `wall_grace(wall_limit)` later that stops a Python controller which has not returned).

        Memory does not grow with the run: the loop records into a buffer of at most `ROW_CAPACITY` rows,
        handed over every 0.5 s of simulated time (or sooner) to the summary's statistics, to `sink` (an
        object with `write(rows, vis_t, vis_qpos, vis_sites)`, e.g. `output.RunWriter`) and, with `keep`,
        to the RunResult (what a library user or a test reads; leave it off for long runs with a sink).
        Rows are taken at every control sample (and every recording sample if finer) for the statistics;
        the sink and the result get the recording rate's rows, plus the last row of a run that stopped."""
        episode = self.start(sink=sink, keep=keep, progress=progress, wall_limit=wall_limit)
        try:
            with _wall_alarm(episode, wall_limit):
                episode.advance()
        except KeyboardInterrupt:
            episode.stop("interrupted", f"interrupted by the user at t = {episode.k * self.scenario.run.dt:.4f} s")
        except HardStop as exc:
            episode.stop(exc.status, exc.message)
        finally:
            if self.after_loop is not None:
                self.after_loop()
        return episode.finish()

    def start(self, sink=None, keep: bool = True, progress: bool = False, wall_limit: float | None = None,
              hold: int = 0, statistics: bool = True) -> Episode:
        """The run as an `Episode` to advance step by step (what `run()` drives to its end).

        hold > 0 (the Gymnasium environment, `boomsim.envs`): the controller must be compiled; the loop
        pauses every `hold` control samples, after the sensors are read and before the kernel is called, so
        that the caller can change the kernel's state (the held action) first. statistics=False: no run
        statistics are kept (the exported FMU reads the plant's state itself and has no summary: 0.9 us of a
        1 kHz sample, measured); such an episode is ended with `stop`, not `finish`."""
        self.episode = Episode(self, sink, keep, progress, wall_limit, hold, statistics)
        return self.episode

    def _bad_command_message(self, t: float, volts: np.ndarray) -> str:
        i, c = (int(x) for x in np.argwhere(~np.isfinite(volts))[0])
        name = getattr(self.controller, "name", type(self.controller).__name__)
        return (f"controller {name!r} commanded a non-finite voltage at t = {t:.4f} s: "
                f"{self.plant.names[i]} valve {c + 1} = {volts[i, c]} V")


#: how many plants and controllers `check_buildable` keeps of each kind (the latest: a sweep's runs come in
#: plant samples, so a plant is asked for again only by the next few runs; memory stays flat over any sweep)
SHARED_KEPT = 32


def _built(shared: dict, k: tuple, build):
    """build(), or the object an equal key `k` built before (kept in `shared`)."""
    kept = shared.setdefault(k[0], {})
    if k not in kept:
        if len(kept) >= SHARED_KEPT:
            del kept[next(iter(kept))]
        kept[k] = build()
    return kept[k]


def check_buildable(scenario: Scenario, shared: dict) -> None:
    """Check what `Simulation(scenario)` checks (InputError if it would refuse the scenario), building a plant
    or controller only where `shared` (a dict kept across calls) holds none from the same inputs: a sweep's
    runs of one plant sample differ only in their controller, and its controllers see one nominal model."""
    Simulation(scenario, _shared=shared)


class Episode:
    """A run in progress (`Simulation.start`): the compiled loop's buffers and counters, advanced by
    `advance`, ended by `finish`. One loop for `boomsim run`, sweeps and the Gymnasium environment."""

    def __init__(self, sim: Simulation, sink, keep: bool, progress: bool, wall_limit: float | None, hold: int,
                 statistics: bool = True):
        s, plant = sim.scenario, sim.plant
        m, d, net = plant.model, plant.data, plant.net
        self.sim, self.sink, self.keep, self.wall_limit = sim, sink, keep, wall_limit
        ctrl = sim.controller
        try:
            with user_code():
                ctrl.reset(sim.info)
        except (Exception, SystemExit, ControllerExit) as exc:   # a user's reset(): before anything is written
            raise InputError("control.controller", f"{getattr(ctrl, 'name', type(ctrl).__name__)!r} could not be "
                             f"reset: {describe(exc)}") from None
        self.dt = dt = s.run.dt
        n = len(plant.names)
        self.n_steps = n_steps = int(round(s.run.duration / dt))
        self.tele_names = tele_names = _telemetry_names(ctrl)
        self.columns = columns = signal_names(plant.names, tele_names) + [
            f"fault.{m + 1}.active" for m in range(len(s.faults))]
        plant.faults.reset()
        #: the fault columns, filled from the schedule when rows are handed over
        self.fault_cols = slice(len(columns) - len(s.faults), len(columns))
        n_row = math.gcd(sim.n_ctrl, sim.n_rec)        # the statistics' row period, in plant steps
        self.decimate = sim.n_rec // n_row               # recording rows: every decimate-th row
        # back to Python every 0.5 s of simulated time (a few ms of wall time), or when the buffer would fill:
        # warnings, progress, Ctrl-C, the hand-over of rows; each return costs ~20 us, so not more often
        self.chunk = chunk = max(1, min(int(round(0.5 / dt)), (ROW_CAPACITY - 2) * n_row))
        self.buf = buf = np.full((min(ROW_CAPACITY, n_steps // n_row + 2), len(columns)), np.nan)
        n_vis_rows = min(chunk // sim.n_vis + 2, n_steps // sim.n_vis + 2)
        self.vis_t = vis_t = np.zeros(n_vis_rows)
        self.vis_q = vis_q = np.zeros((n_vis_rows, m.nq))
        self.vis_sites = vis_sites = np.zeros((n_vis_rows, m.nsite, 3))
        self.tele = np.full(len(tele_names), np.nan)    # telemetry a controller never writes stays NaN
        self.volts = np.zeros((n, 5))                   # the commands at the valves
        delay = s.run.computation_delay
        # the controller writes into cmds[slot]: a ring of the last `delay` samples' commands (none: volts)
        self.cmds = np.zeros((max(delay, 1), n, 5))
        self.delay = delay
        self.sensors = SensorReadings(n)
        sens = s.sensors
        self.noise = sim.rng.standard_normal((4096, 3 * n + 1))
        self.counters = np.zeros(4, dtype=np.int64)     # recorded rows, 3D rows, noise rows used, command slot
        self.compiled = compiled = hasattr(ctrl, "kernel")
        if hold and not compiled:
            raise ValueError("hold > 0 needs a controller with a compiled kernel")
        if compiled:
            _check_kernel(ctrl)
            if ctrl.kernel.source is not None and not ctrl.kernel.loaded:
                # a cold cache: the kernel compiles in a second process while this one compiles the loop
                compile_ahead(ctrl.kernel.source, _advance_packed if hold else _advance,
                              meanwhile=ctrl.kernel.meanwhile)
        kernel = ctrl.kernel if compiled else NO_KERNEL
        kstate = ctrl.kernel_state if compiled else np.zeros(0)
        kparams = ctrl.kernel_params if compiled else np.zeros(0)
        qadr, dadr = plant.pm.qpos_adr.astype(np.int64), plant.pm.dof_adr.astype(np.int64)
        plant_io = (d.ten_length, d.ten_velocity, d.qpos, d.qvel, d.ctrl, d.site_xpos, qadr, dadr)
        # the pressure transducers' first-order lag, exact per plant step (alpha = 1: none)
        alpha = 1.0 - math.exp(-2.0 * math.pi * sens.pressure_bandwidth * dt) if sens.pressure_bandwidth > 0 else 1.0
        self.p_transducer = net.p.copy()
        sense = (self.sensors.values, float(sens.angle_noise), float(sens.angle_resolution),
                 float(sens.pressure_noise), float(sens.pressure_resolution), alpha, self.p_transducer)
        ls_margin, p_tank = float(net.sup[SP_LSMARGIN]), net.fluid.tank_pressure
        rec = (buf, vis_t, vis_q, vis_sites, ls_margin, p_tank)
        # what `signal_row` passes to `_record_row`: the arrays the loop records from
        self._row_args = (d.qpos, d.qvel, qadr, dadr, net.outputs, net.x_valve, self.volts, net.energy, ls_margin,
                          p_tank, self.tele)
        rates = (n_steps, sim.n_ctrl, n_row, sim.n_vis, int(hold), int(delay))
        # scripted tip force: (K, 4) points (t, fx, fy, fz) applied to the payload mount through xfrc_applied
        force_pts = np.array(s.tip_force, dtype=float).reshape(-1, 4)
        tip_body = m.body("payload_mount").id if s.kind == "arm" else 0
        #: a tip force [N] set from outside (the FMU's input), added to the scripted one: [on, fx, fy, fz]
        self.tip_force_input = np.zeros(4)
        disturb = (force_pts, d.xfrc_applied[tip_body], self.tip_force_input)
        #: everything `_advance` takes after (k, k_stop, resume), in its order
        self._args = (mj_step1, mj_step2, m._address, d._address, dt, rates, plant_io, net.kernel_args(), sense,
                      self.noise, self.counters, kernel, kstate, kparams, compiled, self.volts, self.cmds, self.tele,
                      rec, disturb, (plant.faults.events, plant.faults.at, plant.faults.rows, plant.faults.sf))
        self.stats = None                                # statistics=False: nobody reads them (`start`)
        if statistics:
            self.stats = RunStats(columns, plant.names, [c.stroke for c in net.cylinders],
                                  getattr(ctrl, "mode_names", None), net.fluid.tank_pressure, n_row * dt,
                                  control_rows=max(1, sim.n_ctrl // n_row), fault_start=plant.faults.first_start(),
                                  fault_names=getattr(ctrl, "fault_names", None),
                                  fault_targets=getattr(ctrl, "fault_targets", None),
                                  fault_target=plant.faults.first_target())
        self.kept: list = []
        self.flushed = 0                                 # rows handed over so far
        self.status, self.message = None, ""             # None while the run goes on
        self.bar = None
        if progress:
            from tqdm import tqdm
            self.bar = tqdm(total=round(s.run.duration, 6), unit="sim s", disable=None, mininterval=0.5,
                            bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} sim s [{elapsed}<{remaining}]")
        if sink is not None:
            sink.start(columns)
        self.k, self.resume = 0, False
        self.k_stop = min(chunk, n_steps)                # fixed boundaries, also for a Python controller
        # back in Python at every sample (a Python controller, a held action): the arguments packed once, the
        # loop that takes them compiled (or loaded) now, before the run's wall time starts
        self._packed, self._loop = packed_loop_args(self) if (hold or not compiled) else (None, None)
        self.wall0 = time.perf_counter()

    #: True while a Python controller's step() runs: where boomsim's handlers may raise HardStop
    in_user_code = False

    def command_target(self) -> np.ndarray:
        """Where this sample's commands go: the valves, or (with a computation delay) the delay line."""
        return self.cmds[self.counters[3]] if self.delay else self.volts

    @property
    def t(self) -> float:
        """Simulated time of the present plant step [s]."""
        return self.k * self.dt

    def signal_row(self, out: np.ndarray) -> None:
        """The plant's present state as a row of signals.parquet (`columns`) into `out`: what the loop records
        at this step, with the commands last applied to the valves (the FMU's true-state outputs)."""
        _record_row(out, self.t, *self._row_args)

    def stop(self, status: str, message: str) -> None:
        """End the run here with this status (a later `advance` does nothing)."""
        if self.status is None:
            self.status, self.message = status, message

    def advance(self) -> bool:
        """Run on until the end, a failure or a stop; with `hold`, until the next held-action sample.
        Returns True when paused at such a sample (the sensors are read; the caller sets the action and calls
        `advance` again), False when the run has ended (`status` says how)."""
        sim, ctrl, dt = self.sim, self.sim.controller, self.dt
        counters = self.counters
        while self.status is None:
            if self._packed is None:
                self.k, code = _advance(self.k, self.k_stop, self.resume, *self._args)
            else:
                self.k, code = self._loop(self.k, self.k_stop, self.resume, self._packed)
            self.resume = False
            k = self.k
            if sim.stop_requested is not None and sim.stop_requested():
                self.stop("interrupted", f"interrupted by the user at t = {k * dt:.4f} s")
            elif code == _CODE_CONTROL:
                self.sensors.t = k * dt
                self.resume = True
                if self.compiled:                       # a held-action sample: the caller's turn
                    return True
                try:                                    # a Python controller's sample (sensors are filled)
                    with user_code(self):
                        ctrl.step(self.sensors.t, self.sensors, self.command_target())
                        if self.tele_names:
                            ctrl.telemetry(self.tele)
                except HardStop:                        # boomsim's own handlers: run() ends the run
                    raise
                except BaseException as exc:            # a user's controller: the run ends, its files are kept
                    if (isinstance(exc, KeyboardInterrupt) and threading.current_thread() is threading.main_thread()
                            and signal.getsignal(signal.SIGINT) is signal.default_int_handler):
                        raise                           # Python's own Ctrl-C: the user's (run() says so)
                    # SystemExit, os._exit and a KeyboardInterrupt the controller raised itself (the CLI's
                    # Ctrl-C only sets a flag) are the controller's failure like any exception
                    self.stop("failed", f"controller {getattr(ctrl, 'name', type(ctrl).__name__)!r} "
                              f"{'called' if isinstance(exc, ControllerExit) else 'raised'} at "
                              f"t = {k * dt:.4f} s: {exc if isinstance(exc, ControllerExit) else describe(exc)}")
            elif code == _CODE_NOISE:
                self.noise[:] = sim.rng.standard_normal(self.noise.shape)
                counters[2] = 0
            elif code == _CODE_CHUNK:
                self._hand_over()
                self.k_stop = min(k + self.chunk, self.n_steps)
                if sim.plant.data.warning[_WARN_BADQACC].number > 0:
                    self.stop("diverged", f"MuJoCo reported an unstable acceleration by t = {k * dt:.4f} s")
                elif (self.wall_limit is not None and k < self.n_steps
                      and time.perf_counter() - self.wall0 > self.wall_limit):
                    self.stop("timeout", f"stopped at the wall-time limit of {self.wall_limit:g} s at t = {k * dt:.4f} s")
                elif self.bar is not None:
                    self.bar.update(round(k * dt - self.bar.n, 6))
            elif code == _CODE_DIVERGED:
                self.stop("diverged", self._diverged_message(k * dt))
            elif code == _CODE_BAD_COMMAND:
                self.stop("diverged", sim._bad_command_message(k * dt, self.volts))
            elif code == _CODE_NAN:
                self.stop("diverged", f"joint state became non-finite at t = {k * dt:.4f} s")
            else:                                       # _CODE_END
                self.stop("completed", "")
        return False

    def _diverged_message(self, t: float) -> str:
        plant = self.sim.plant
        net, n = plant.net, len(plant.names)
        p = net.p
        worst = int(np.argmax(np.where(np.isfinite(p), p, np.inf)))
        node = "supply" if worst == 2 * n else f"{plant.names[worst // 2]} {('head', 'rod')[worst % 2]}"
        return (f"hydraulics diverged at t = {t:.4f} s: {node} pressure {p[worst]:.4g} Pa "
                f"(limit fluid.divergence_pressure = {net.fluid.divergence_pressure:g} Pa)")

    def _hand_over(self, stopped: bool = False) -> None:
        counters = self.counters
        r, v = int(counters[0]), int(counters[1])
        if self.stats is None and self.sink is None and not self.keep:     # nobody reads the rows
            self.flushed += r
            counters[0] = counters[1] = 0
            return
        rows = self.buf[:r]
        if self.fault_cols.start < self.fault_cols.stop:
            rows[:, self.fault_cols] = self.sim.plant.faults.active(rows[:, 0])
        if self.stats is not None:
            self.stats.update(rows)
        sel = (self.flushed + np.arange(r)) % self.decimate == 0
        if stopped and r:
            sel[-1] = True                               # the moment a run stopped is always kept
        out = (rows[sel], self.vis_t[:v], self.vis_q[:v], self.vis_sites[:v])
        if self.sink is not None:
            self.sink.write(*out)
        if self.keep:
            self.kept.append(tuple(a.copy() for a in out))
        self.flushed += r
        counters[0] = counters[1] = 0

    def finish(self, status: str | None = None, message: str = "") -> RunResult:
        """Hand over the last rows and make the RunResult and its summary. An episode still running ends with
        `status` (default "interrupted")."""
        if self.stats is None:
            raise RuntimeError("an episode started with statistics=False has no summary: end it with stop()")
        self.stop(status or "interrupted", message or f"stopped at t = {self.t:.4f} s")
        wall = time.perf_counter() - self.wall0
        if self.bar is not None:
            self.bar.close()
        self._hand_over(stopped=self.status != "completed")
        m = self.sim.plant.model
        parts = list(zip(*self.kept)) if self.kept else [[np.zeros((0, len(self.columns)))], [np.zeros(0)],
                                                          [np.zeros((0, m.nq))], [np.zeros((0, m.nsite, 3))]]
        sim = self.sim
        result = RunResult(self.columns, *(np.concatenate(p) for p in parts), {}, sim.scenario, sim.plant,
                           getattr(sim.controller, "telemetry_shown", None), getattr(sim.controller, "mode_names", None),
                           getattr(sim.controller, "fault_names", None))
        result.summary = summarize(result, self.status, self.message, wall, sim.controller, self.stats)
        return result


_WARN_BADQACC = int(mujoco.mjtWarning.mjWARN_BADQACC)


def wall_grace(wall_limit: float) -> float:
    """Seconds past a wall-time limit before a run that has not come back is stopped harder: the alarm
    (`Simulation.run`), then killing its worker (sweeps) or the process (`boomsim run --time-limit`)."""
    return max(5.0, 0.05 * wall_limit)


def _telemetry_names(ctrl) -> tuple[str, ...]:
    """A controller's telemetry_names, refused when the signal table could not hold them (one column each)."""
    names = getattr(ctrl, "telemetry_names", ())
    who = getattr(ctrl, "name", type(ctrl).__name__)
    if isinstance(names, str) or not all(isinstance(n, str) and n.strip() for n in names):
        raise InputError("control.controller", f"{who!r} has telemetry_names = {names!r}; allowed: a tuple of "
                         "non-empty strings")
    names = tuple(names)
    dups = sorted({n for n in names if names.count(n) > 1})
    if dups:
        raise InputError("control.controller", f"{who!r} names telemetry {', '.join(map(repr, dups))} more than "
                         "once; each name is one column of signals.parquet")
    return names


def _check_kernel(ctrl) -> None:
    """A controller with a `kernel` attribute is run compiled: refuse what the compiled loop cannot call."""
    from controllers.base import Kernel

    name = getattr(ctrl, "name", type(ctrl).__name__)
    if not isinstance(ctrl.kernel, Kernel):
        raise InputError("control.controller", f"{name!r} has kernel = {type(ctrl.kernel).__name__}; allowed: a "
                         "controllers.base.Kernel wrapping a numba cfunc, or no kernel attribute (a Python "
                         "controller, docs/controllers.md)")
    for attr in ("kernel_state", "kernel_params"):
        a = getattr(ctrl, attr, None)
        if not (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.ndim == 1 and a.flags.c_contiguous):
            raise InputError("control.controller", f"{name!r} has {attr} = {type(a).__name__}; allowed: a "
                             "one-dimensional C-contiguous float64 numpy array")


class _wall_alarm:
    """SIGALRM `wall_grace` after the wall-time limit (main thread, POSIX): raises HardStop("timeout") if a
    Python controller has not returned, else asks the loop to stop where it next returns to Python."""

    def __init__(self, episode: Episode, wall_limit: float | None):
        self.episode, self.wall_limit = episode, wall_limit
        self.armed = (wall_limit is not None and hasattr(signal, "setitimer")
                      and threading.current_thread() is threading.main_thread())
        self.previous = None

    def _fire(self, signum, frame):
        ep = self.episode
        msg = (f"stopped at the wall-time limit of {self.wall_limit:g} s at t = {ep.t:.4f} s: the controller "
               f"had not returned {wall_grace(self.wall_limit):g} s past it")
        if ep.in_user_code:
            raise HardStop("timeout", msg)
        ep.stop("timeout", msg)

    def __enter__(self):
        if self.armed:
            self.previous = signal.signal(signal.SIGALRM, self._fire)
            signal.setitimer(signal.ITIMER_REAL, self.wall_limit + wall_grace(self.wall_limit))

    def __exit__(self, *exc):
        if self.armed:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, self.previous)


_CODE_END, _CODE_CHUNK, _CODE_CONTROL, _CODE_NOISE, _CODE_DIVERGED, _CODE_NAN, _CODE_BAD_COMMAND = range(7)


@njit(cache=True)
def _tip_force(points, t, xfrc):
    """The scripted tip force at time t (linear between points, held after the last) into xfrc_applied."""
    k = 0
    while k + 1 < points.shape[0] and points[k + 1, 0] <= t:
        k += 1
    if t < points[0, 0]:
        xfrc[:3] = 0.0
    elif k + 1 < points.shape[0]:
        a = (t - points[k, 0]) / (points[k + 1, 0] - points[k, 0])
        for m in range(3):
            xfrc[m] = (1.0 - a) * points[k, 1 + m] + a * points[k + 1, 1 + m]
    else:
        for m in range(3):
            xfrc[m] = points[k, 1 + m]


@njit(cache=True)
def _copy2(dst, src):
    """dst[:, :] = src, element by element: numba's slice assignment of an array compiles a shape check with
    its error message (string formatting: ~8 s of a cold first run's compile, measured)."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]


@njit(cache=True)
def _all_finite(a):
    for x in a.flat:
        if not math.isfinite(x):
            return False
    return True


@njit(cache=True)
def _advance(k, k_stop, resume, step1, step2, mp, dp, dt, rates, plant_io, hyd, sense, noise, counters, kernel,
             kstate, kparams, compiled, volts, cmds, tele, rec, disturb, faults):
    """Run plant steps k .. k_stop (see module doc) without returning to Python, except for a Python
    controller's sample or, with rates' hold > 0, every hold-th sample of a compiled one, after the sensors
    are read and before its kernel is called (_CODE_CONTROL, resumed with resume=True), an exhausted noise block, the end of the
    chunk, the end of the run or a failure. Returns (k, code)."""
    n_steps, n_ctrl, n_row, n_vis, hold, delay = rates
    ten_len, ten_vel, qpos, qvel, force, site_xpos, qadr, dadr = plant_io
    p, vol, void, xv, xvd, uplay, spool, mech, xforced, cyl, vlv, blk, sup, fl, e, o, work, jac = hyd
    values, std_q, res_q, std_p, res_p, alpha, p_sensor = sense
    buf, vis_t, vis_q, vis_sites, ls_margin, p_tank = rec
    fev, fat, frows, sf = faults
    while True:
        t = k * dt
        sampled = resume                             # a control sample whose commands are to be set now
        if not resume:
            if k % n_ctrl == 0 and counters[2] >= noise.shape[0]:
                return k, _CODE_NOISE
            if fat[0] < fev.shape[0] and fev[fat[0], 0] <= k:      # a fault starts or ends at this step
                fat[0] = apply_events(k, t, fev, fat[0], frows, vlv, blk, cyl, sup, xforced, xv, spool, sf)
            step1(mp, dp)
            code = hydraulic_step(dt, ten_len, ten_vel, volts, p, vol, void, xv, xvd, uplay, spool, mech, xforced,
                                  cyl, vlv, blk, sup, fl, e, o, work, jac, force)
            if code == STATUS_DIVERGED:
                _record_row(buf[counters[0]], t, qpos, qvel, qadr, dadr, o, xv, volts, e, ls_margin, p_tank, tele)
                counters[0] += 1
                return k, _CODE_DIVERGED
            if alpha < 1.0:                          # transducers follow the pressures with their lag
                for j in range(p.shape[0]):
                    p_sensor[j] += alpha * (p[j] - p_sensor[j])
            if k % n_ctrl == 0:
                _sense(values, qpos, qadr, p if alpha >= 1.0 else p_sensor, noise[counters[2]], std_q, res_q, std_p,
                       res_p)
                sensor_faults(values, sf, t, noise[counters[2]])
                counters[2] += 1
                if delay > 0:                        # the command computed `delay` samples ago reaches the valves
                    _copy2(volts, cmds[counters[3]])
                if not compiled or (hold > 0 and (k // n_ctrl) % hold == 0):
                    return k, _CODE_CONTROL
                sampled = True
        if sampled:     # the compiled kernel sets the commands (resumed: a Python controller, or the held action)
            if compiled:
                call_kernel(kernel, t, values, kstate, kparams, cmds[counters[3]] if delay > 0 else volts, tele)
            if delay > 0:
                counters[3] = (counters[3] + 1) % delay
        resume = False
        # this sample's commands, from the compiled kernel or (resumed) from a Python controller
        if k % n_ctrl == 0 and not _all_finite(volts):
            return k, _CODE_BAD_COMMAND
        if k % n_row == 0:                           # a row for the statistics (and the recording)
            _record_row(buf[counters[0]], t, qpos, qvel, qadr, dadr, o, xv, volts, e, ls_margin, p_tank, tele)
            counters[0] += 1
            for j in range(qpos.shape[0]):
                if not math.isfinite(qpos[j]):
                    return k, _CODE_NAN
        if k % n_vis == 0:
            r = counters[1]
            vis_t[r] = t
            for j in range(qpos.shape[0]):
                vis_q[r, j] = qpos[j]
            _copy2(vis_sites[r], site_xpos)
            counters[1] += 1
        if k >= n_steps:
            return k, _CODE_END
        force_pts, xfrc, force_in = disturb
        if force_pts.shape[0] > 0:
            _tip_force(force_pts, t, xfrc)
        if force_in[0] != 0.0:
            for m in range(3):
                xfrc[m] = force_in[1 + m] + (xfrc[m] if force_pts.shape[0] > 0 else 0.0)
        step2(mp, dp)
        k += 1
        if k >= k_stop:
            return k, _CODE_CHUNK


# the loop takes MuJoCo's step functions and the controller kernel as first-class functions (`boomsim.mjc`),
# deliberately; numba says at each compile that the feature is experimental (its message starts with
# terminal colour codes), which is not for the user
warnings.filterwarnings("ignore", message=".*First-class function type feature is experimental",
                        category=NumbaExperimentalFeatureWarning)


@structref.register
class _LoopArgsType(nb_types.StructRef):
    pass


class _LoopArgs(structref.StructRefProxy):
    """`_advance`'s arguments after (k, k_stop, resume), unboxed once: a run that returns to Python at every
    sample (a Python controller, the environment, the FMU) would otherwise pay numba's unboxing of some 50
    arrays at each return (26 us of a 1 kHz sample, measured; 3.6 us through this)."""


structref.define_proxy(_LoopArgs, _LoopArgsType, ["args"])


@njit(cache=True)
def _pack_loop_args(args):
    return _LoopArgs(args)


@njit(cache=True)
def _advance_packed(k, k_stop, resume, packed):
    return _advance(k, k_stop, resume, *packed.args)


def packed_loop_args(episode: "Episode") -> tuple[_LoopArgs, Callable]:
    """The episode's loop arguments packed, and the loop that takes them compiled (or loaded from the cache),
    as its compiled entry point for exactly their types: called directly, since numba's dispatcher spends
    1.7 us typing the struct argument at each call (2.4 us against 0.7 us, measured), paid at every sample
    of a run that returns to Python. What a sweep worker's warm-up calls on its first run, whatever that
    run's controller."""
    packed = _pack_loop_args(episode._args)
    return packed, _advance_packed.compile((nb_types.int64, nb_types.int64, nb_types.boolean, typeof(packed)))


def energy_terms(net: HydraulicNetwork, stored0: float) -> dict[str, float]:
    """The run's energy balance (J): supply in, work out, losses, change of stored compression energy."""
    e, n = net.energy, net.n
    throttle = float(np.sum(e[:n, E_THROTTLE1:E_THROTTLE1 + 5]))
    losses = {
        "throttle_J": throttle,
        "relief_J": float(e[n, ES_RELIEF]),
        "friction_J": float(np.sum(e[:n, E_FRICTION])),
        "leakage_J": float(np.sum(e[:n, E_LEAK])),
        "cavitation_J": float(np.sum(e[:n, E_CAVITATION])),
        "port_valves_J": float(np.sum(e[:n, E_PORT])),
    }
    supply = float(e[n, ES_PUMP])
    work = float(np.sum(e[:n, E_WORK]))
    # what eq. 2 stores (hydraulics.network module doc), not the change of sum V g^2 / (2 beta)
    stored = float(np.sum(e[:n, E_COMPRESSION]) + e[n, ES_COMPRESSION])
    losses["integration_J"] = float(np.sum(e[:n, E_INTEGRATION]) + e[n, ES_INTEGRATION])
    total_losses = sum(losses.values())
    # fraction of the supply energy; of the largest term when the pump delivered (almost) nothing
    scale = max(supply, abs(work), total_losses, abs(stored))
    residual = (supply - work - total_losses - stored) / scale if scale > 0 else 0.0
    return dict(supply_cp_J=supply, supply_ls_J=float(e[n, ES_LS]), work_J=work, losses_J=total_losses,
                stored_change_J=stored, stored_state_change_J=net.stored_energy() - stored0,
                balance_residual=residual, **{f"loss_{k}": v for k, v in losses.items()})


def summarize(result: RunResult, status: str, message: str, wall: float, controller, stats: RunStats) -> dict:
    """summary.json (README, "Output files"): the energy balance from the network's ledger, the signal
    statistics from `stats` (every row of the run, not only the recorded ones)."""
    s, plant = result.scenario, result.plant
    net = plant.net
    e, n = net.energy, net.n
    sim_time = stats.last_time if stats.rows else 0.0
    summary = {
        "scenario": s.name,
        "kind": s.kind,
        "controller": getattr(controller, "name", type(controller).__name__),
        "valve_block": plant.valve_block,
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
    summary["energy"]["pump_volume_m3"] = float(e[n, ES_PUMP_VOLUME])
    summary["energy"]["relief_volume_m3"] = float(e[n, ES_RELIEF_VOLUME])
    summary["energy"]["regen_volume_m3"] = float(np.sum(e[:n, E_REGEN_VOLUME]))
    summary["energy"]["port_relief_volume_m3"] = float(np.sum(e[:n, E_PORT_RELIEF_VOLUME]))
    summary["energy"]["anticavitation_volume_m3"] = float(np.sum(e[:n, E_ANTICAV_VOLUME]))
    summary["pressure"] = {"max_Pa": float(e[n, ES_P_MAX]), "min_Pa": float(e[n, ES_P_MIN])}
    joints = {}
    for i, c in enumerate(plant.names):
        joints[c] = {**stats.joint_summary(c),
                     "throttle_loss_J": {f"v{k + 1}": float(e[i, E_THROTTLE1 + k]) for k in range(5)},
                     "friction_loss_J": float(e[i, E_FRICTION]),
                     "work_J": float(e[i, E_WORK]),
                     # the same work seen from the fluid (sum of (p - p_t) dV): equals work_J + friction_loss_J
                     # when hydraulics and mechanics exchange energy consistently
                     "piston_work_J": float(e[i, E_PISTON])}
    summary["joints"] = joints
    if s.faults:
        summary["faults"] = plant.faults.summary()
    stats.tracking(summary)
    stats.monitor(summary)
    summary["guards"] = {
        "cavitation_steps": int(np.sum(e[:n, E_CAVITATION_STEPS])),
        "max_void_volume_m3": float(np.max(e[:n, E_CAVITATION_VOLUME])),
        "min_volume_steps": int(np.sum(e[:n, E_VMIN_STEPS])),
        "newton_not_converged_steps": int(e[n, ES_NOT_CONVERGED]),
        "newton_max_iterations": int(e[n, ES_NEWTON_MAX]),
    }
    return summary
