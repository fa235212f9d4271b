"""A held action in the controller's place: a compiled kernel that applies commands set from outside.

The Gymnasium environment (`boomsim.envs.arm`) and the exported FMU (`boomsim.fmi.plant`) drive the plant
through the same compiled loop as `boomsim run`, with this kernel in the controller's place. The loop
pauses every `action_repeat` control samples, after the sensors are read (the policy's observation) and
before the kernel is called; the policy's action is written into the kernel's state, and the kernel turns
it into cartridge commands at every sample until the next pause. So one env step is one call into compiled
code, and the plant cannot tell a policy from a controller.

Action kinds (per *active* joint, in the scenario's cylinder order; passive joints keep every valve shut):

    "valves"    (n_active, 5) in [-1, 1]: cartridge k's command u_k = (a + 1) / 2 * command_max_k   [V]
    "valves01"  (n_active, 5) in [0, 1]:  u_k = a * command_max_k
    "volts"     (n_active, 5) in [0, command_max] V, as the controller interface writes them (bit-exact:
                what `controllers.policy.ControllerPolicy` uses to run a boomsim controller as a policy);
                behind a four-way spool (valve_block = "four_way_spool") column 0 is the spool's signed
                command in [-command_max, command_max] V of the nominal spool, the rest ignored
    "flows"     (n_active, 3) in [-1, 1], times the cylinder's largest nominal rated flow [m^3/s]:
                q_head (into the head: > 0 through valve 2 from the supply, < 0 through valve 1 to tank),
                q_rod  (into the rod end: > 0 through valve 4 from the supply, < 0 through valve 5 to tank),
                q_cross (head to rod through valve 3, > 0; rod to head < 0; only where the pressures allow);
                each mapped at every control sample through the nominal pressure-compensated inverse valve
                map (eq. 4 inverted, `controllers.valve_model.flow_to_volts`) at the sensed pressures.

Out-of-range actions are clipped; `BoomSimEnv.step` refuses NaN and infinite ones (InputError "action").
Telemetry: each joint's reference angle `<joint>.q_ref_rad` (NaN for passive joints), the reference the
ARC stack follows (`controllers.task`), so the summary's tracking metrics are the same as `boomsim run`'s.
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray, njit

from boomsim.layout import Layout

from controllers.arc_kernel import J_ACTIVE, J_SIZE, reference
from controllers.valve_model import IM_SIZE, flow_to_volts, inverse_row
from controllers.base import Kernel, PlantInfo, SensorReadings
from controllers.nominal import CV1, CV2, CV3, CV4, CV5, inverse_map_rows
from controllers.task import task_blocks

ACTION_KINDS = ("valves", "valves01", "volts", "flows")
A_VALVES, A_VALVES01, A_VOLTS, A_FLOWS = range(4)

# parameter layout (declared, boomsim.layout): the header P_*, then per joint a block B_*, then per joint the
# task's J_SIZE block
HEADER = Layout("P_", [
    ("n", 1, "1", "number of joints"), ("kind", 1, "1", "the action kind (A_*)"),
    ("deadzone", 1, "m^3/s", "flows action: demands below this close the cartridge"),
    ("ptank", 1, "Pa", "tank pressure (nominal)"),
    ("spool", 1, "V", "behind a four-way spool: its command_max (0: the programmable valve)"),
])
globals().update(HEADER.constants())
JOINT = Layout("B_", [
    ("slot", 1, "1", "index of the joint's action row (-1: passive)"),
    ("cmax", 5, "V", "command_max of cartridges 1..5"),
    ("qmax", 1, "m^3/s", "flow scale of the flows action"),
    ("vp", 5 * IM_SIZE, "-", "nominal inverse-map rows (5 x valve_model.IM_SIZE)"),
])
globals().update(JOINT.constants())
# state layout: started flag, the reference's start angle per joint (the first encoder reading), the action
S_STARTED = 0
S_Q0 = 1
ACTION_WIDTH = 5               # state slots per action row (the flows action uses 3)


def state_size(n: int, n_active: int) -> int:
    return S_Q0 + n + ACTION_WIDTH * n_active


def action_offset(n: int) -> int:
    """Where the action rows start in the kernel state."""
    return S_Q0 + n


@njit(cache=True)
def start(sensors, state, n):
    """At the first sample: the reference starts from the first encoder reading (as the ARC's does)."""
    if state[S_STARTED] == 0.0:
        state[S_STARTED] = 1.0
        for i in range(n):
            state[S_Q0 + i] = sensors[i]


@njit(cache=True)
def held_step(t, sensors, state, params, volts, tele):
    n = int(params[P_N])
    kind = int(params[P_KIND])
    dz, pt = params[P_DEADZONE], params[P_PTANK]
    ps = sensors[3 * n]
    start(sensors, state, n)
    a0 = S_Q0 + n
    for i in range(n):
        jb = params[P_SIZE + i * B_SIZE:P_SIZE + (i + 1) * B_SIZE]
        task = params[P_SIZE + n * B_SIZE + i * J_SIZE:P_SIZE + n * B_SIZE + (i + 1) * J_SIZE]
        for c in range(5):
            volts[i, c] = 0.0
        slot = int(jb[B_SLOT])
        if slot < 0:
            tele[i] = np.nan
            continue
        tele[i] = reference(task, state[S_Q0 + i], t)[0]
        a = state[a0 + ACTION_WIDTH * slot:a0 + ACTION_WIDTH * (slot + 1)]
        if kind == A_FLOWS:
            p1, p2 = sensors[n + i], sensors[2 * n + i]
            vp = jb[B_VP:B_VP + 5 * IM_SIZE]
            qh = min(max(a[0], -1.0), 1.0) * jb[B_QMAX]
            qr = min(max(a[1], -1.0), 1.0) * jb[B_QMAX]
            qx = min(max(a[2], -1.0), 1.0) * jb[B_QMAX]
            if math.isnan(qh) or math.isnan(qr) or math.isnan(qx):
                volts[i, 0] = np.nan
                continue
            if qh > 0.0:
                volts[i, CV2] = flow_to_volts(inverse_row(vp, CV2), qh, ps - p1, dz, 0.0)
            elif qh < 0.0:
                volts[i, CV1] = flow_to_volts(inverse_row(vp, CV1), -qh, p1 - pt, dz, 0.0)
            if qr > 0.0:
                volts[i, CV4] = flow_to_volts(inverse_row(vp, CV4), qr, ps - p2, dz, 0.0)
            elif qr < 0.0:
                volts[i, CV5] = flow_to_volts(inverse_row(vp, CV5), -qr, p2 - pt, dz, 0.0)
            if qx > 0.0:
                volts[i, CV3] = flow_to_volts(inverse_row(vp, CV3), qx, p1 - p2, dz, 0.0)
            elif qx < 0.0:
                volts[i, CV3] = flow_to_volts(inverse_row(vp, CV3), -qx, p2 - p1, dz, 0.0)
            continue
        if params[P_SPOOL] > 0.0:               # a four-way spool: its signed command in column 0
            u, smax = a[0], params[P_SPOOL]
            volts[i, 0] = min(max(u, -smax), smax) if not math.isnan(u) else u
            continue
        for c in range(5):
            cmax = jb[B_CMAX + c]
            if kind == A_VALVES:
                u = 0.5 * (a[c] + 1.0) * cmax
            elif kind == A_VALVES01:
                u = a[c] * cmax
            else:
                u = a[c]
            volts[i, c] = min(max(u, 0.0), cmax) if not math.isnan(u) else u


def _held_kernel(t, sensors, ns, state, nst, params, npar, volts, nv, tele, nt):
    held_step(t, carray(sensors, (ns,)), carray(state, (nst,)), carray(params, (npar,)),
              carray(volts, (nv // 5, 5)), carray(tele, (nt,)))


HELD_KERNEL = Kernel(source=_held_kernel)       # compiled when an environment first steps


@njit(cache=True)
def observe(obs, sensors, t, state, params, preview_dt, n_preview):
    """The observation (`arm.BoomSimEnv` doc): sensor readings, t, each active joint's reference at
    t, t + preview_dt, ..., (n_preview samples)."""
    n = int(params[P_N])
    start(sensors, state, n)
    m = 3 * n + 1
    for j in range(m):
        obs[j] = sensors[j]
    obs[m] = t
    k = m + 1
    for i in range(n):
        jb = params[P_SIZE + i * B_SIZE:P_SIZE + (i + 1) * B_SIZE]
        if jb[B_SLOT] < 0:
            continue
        task = params[P_SIZE + n * B_SIZE + i * J_SIZE:P_SIZE + n * B_SIZE + (i + 1) * J_SIZE]
        for h in range(n_preview):
            obs[k] = reference(task, state[S_Q0 + i], t + h * preview_dt)[0]
            k += 1


class HeldAction:
    """The controller-interface object the environment's Simulation runs (module doc)."""

    name = "policy"
    uses_task = True

    def __init__(self, task: dict, cylinders: tuple[str, ...], kind: str, flow_deadzone: float = 0.0,
                 name: str = "policy", valve_block: str = "programmable"):
        if valve_block != "programmable" and kind != "volts":
            raise ValueError(f"a four-way spool takes the 'volts' action only (got {kind!r})")
        self.valve_blocks = (valve_block,)
        self.kind = ACTION_KINDS.index(kind)
        self.name = name
        self.task, self.passive = task_blocks(task, cylinders)
        self.active = tuple(c for c in cylinders if c not in self.passive)
        self.flow_deadzone = float(flow_deadzone)
        self.telemetry_names = tuple(f"{c}.q_ref_rad" for c in cylinders)
        self.telemetry_shown = tuple(f"{c}.q_ref_rad" for c in self.active)
        n = len(cylinders)
        self.kernel = HELD_KERNEL
        self.kernel_state = np.zeros(state_size(n, len(self.active)))
        self.kernel_params = np.zeros(P_SIZE + n * B_SIZE + n * J_SIZE)
        self._tele = np.zeros(n)

    def reset(self, info: PlantInfo) -> None:
        n = len(info.cylinders)
        p = self.kernel_params
        p[P_N], p[P_KIND], p[P_DEADZONE] = n, self.kind, self.flow_deadzone
        p[P_PTANK] = info.nominal.fluid.tank_pressure
        p[P_SPOOL] = info.nominal.spool.command_max if info.valve_block == "four_way_spool" else 0.0
        for i, c in enumerate(info.cylinders):
            jb = p[P_SIZE + i * B_SIZE:P_SIZE + (i + 1) * B_SIZE]
            jb[B_SLOT] = self.active.index(c) if c in self.active else -1
            jb[B_CMAX:B_CMAX + 5] = info.command_max[i]
            jb[B_QMAX] = max(v.rated_flow for v in info.nominal.valves[c])
            jb[B_VP:B_VP + 5 * IM_SIZE] = inverse_map_rows(info.nominal, c, info.control_dt).ravel()
        p[P_SIZE + n * B_SIZE:] = self.task.ravel()
        assert np.all(self.task[:, J_ACTIVE] == [0.0 if c in self.passive else 1.0 for c in info.cylinders])
        self.kernel_state[:] = 0.0

    def step(self, t: float, sensors: SensorReadings, volts: np.ndarray) -> None:
        self.kernel(t, sensors.values, self.kernel_state, self.kernel_params, volts, self._tele)

    def telemetry(self, out: np.ndarray) -> None:
        out[:] = self._tele
