"""Proportional cartridge valve and the five-cartridge programmable valve (eqs. 3-4, Fig. 1).

A cartridge maps its command voltage to an opening (the known mapping x_vi(v_i) of eq. 4), moves its poppet
with first- or second-order dynamics, and passes the orifice flow f_vi(dp, x_vi):

    u = play(v; hysteresis h)                                          the command the poppet follows
    s = clip((u - v_deadband) / (v_max - v_deadband), 0, 1)            deadband, saturation
    x_cmd = characteristic(s) / (1 + dp / p_ff)                        tabulated curve; flow forces
    order 0:  x = x_cmd
    order 1:  tau x' = x_cmd - x,                 tau = 1 / (2 pi f_bw)
    order 2:  x'' = w^2 (x_cmd - x) - 2 zeta w x', w = 2 pi f_bw
    Q = orifice_flow(K, x, dp, p_tr(x)),          K = Q_rated / sqrt(dp_rated)

The laminar transition p_tr comes from the hydraulic diameter of the area that is open now: p_tr(x) =
p_tr(1) / x (`laminar_at_opening`, default). Fixed at full opening, a 5 %-open cartridge passed 12 % more
flow at 0.1 MPa, 36 % more at 50 kPa, than its own hydraulic diameter allows (tests/test_valve.py).

The dynamics are discretised exactly for the plant step (zero-order hold on x_cmd, matrix exponential), so
they are stable at any step; the poppet stops at its travel limits 0 and 1 (velocity zeroed there).

The programmable valve of Fig. 1 wires five cartridges (index = paper's valve number - 1):
    valve 1: head -> tank       valve 2: supply -> head      valve 3: head -> rod (cross port, both ways)
    valve 4: supply -> rod      valve 5: rod -> tank
so that Q_1 = Q_v2 - Q_v1 - Q_v3 flows into the head and Q_2 = -Q_v3 - Q_v4 + Q_v5 out of the rod end (eq. 3).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numba import njit

from boomsim.errors import InputError
from boomsim.hydraulics.orifice import orifice_flow, transition_pressure
from boomsim.layout import Layout
from boomsim.params import param

N_CARTRIDGES = 5
#: a cartridge's index in a programmable valve's arrays: the paper's valve number minus one (Fig. 1)
V1, V2, V3, V4, V5 = range(N_CARTRIDGES)
#: (upstream node, downstream node) of each cartridge, positive flow direction (eq. 4).
CARTRIDGE_PORTS = (("head", "tank"), ("supply", "head"), ("head", "rod"), ("supply", "rod"), ("rod", "tank"))

N_CHAR = 6                     # the characteristic's openings at commands 0, 0.2, ..., 1 of the range
#: one cartridge's row in the kernel parameter array (boomsim.layout: VP_<NAME> offsets, VP_SIZE)
VALVE_ROW = Layout("VP_", [
    ("k", 1, "m^3/(s Pa^0.5)", "flow coefficient Cd A_max sqrt(2 / rho)"),
    ("ptr", 1, "Pa", "laminar-turbulent transition drop at full opening"),
    ("vdb", 1, "V", "command deadband"), ("vmax", 1, "V", "command at full opening"),
    ("phi00", 1, "1", "poppet step matrix (exact discretisation), row 0"), ("phi01", 1, "s", ""),
    ("phi10", 1, "1/s", "row 1"), ("phi11", 1, "1", ""),
    ("g0", 1, "1", "poppet step input vector"), ("g1", 1, "1/s", ""),
    ("lamx", 1, "1", "1: the laminar transition is computed at the present opening"),
    ("hyst", 1, "V", "command play (hysteresis) width"),
    ("pff", 1, "Pa", "drop that halves the opening (flow forces; 0: none)"),
    ("char", N_CHAR, "1", "steady opening at commands 0, 0.2, ..., 1 of the range"),
    ("xleak", 1, "1", "opening the seat never seals below: a leaking fault's bypass (0: it seals)"),
])
globals().update(VALVE_ROW.constants())
assert (VP_PHI01, VP_PHI10, VP_PHI11, VP_G0, VP_G1) == tuple(VP_PHI00 + k for k in range(1, 6))   # lag_step
LINEAR = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)
#: below this opening the laminar transition pressure stops growing (the flow there is ~0 anyway)
X_LAMINAR_MIN = 1.0e-4


@functools.lru_cache(maxsize=256)
def _poppet_zoh(order: int, bandwidth: float, damping_ratio: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """`CartridgeValve.discretise`, once per distinct poppet (a plant's cartridges mostly share theirs)."""
    w = 2.0 * math.pi * bandwidth
    if order == 0:
        return np.zeros((2, 2)), np.array([1.0, 0.0])
    if order == 1:
        a = math.exp(-w * dt)
        return np.array([[a, 0.0], [0.0, 0.0]]), np.array([1.0 - a, 0.0])
    m = np.zeros((3, 3))
    m[0, 1] = 1.0
    m[1, 0], m[1, 1], m[1, 2] = -w * w, -2.0 * damping_ratio * w, w * w
    e = scipy.linalg.expm(m * dt)
    return e[:2, :2].copy(), e[:2, 2].copy()


@dataclass(frozen=True, kw_only=True)
class CartridgeValve:
    """One proportional poppet cartridge (Vickers-type, estimated: see assets/purdue_arm/README.md)."""

    rated_flow: float = param("m^3/s", 0.0, 1.0, lo_open=True, doc="flow fully open at the rated pressure drop")
    rated_pressure_drop: float = param("Pa", 0.0, 1e8, lo_open=True, doc="pressure drop of the rated flow")
    command_max: float = param("V", 0.0, 1000.0, lo_open=True, doc="command voltage for full opening", default=10.0)
    deadband: float = param("V", 0.0, 1000.0, doc="command below which the valve stays shut", default=0.0)
    order: int = param("1", 0, 2, doc="poppet dynamics order: 0 ideal, 1 first, 2 second", default=1)
    bandwidth: float = param("Hz", 0.0, 1e4, lo_open=True, doc="poppet bandwidth (corner frequency)", default=30.0)
    damping_ratio: float = param("1", 0.0, 10.0, lo_open=True, doc="second-order damping ratio", default=0.8)
    discharge_coefficient: float = param("1", 0.0, 1.0, lo_open=True, doc="Cd, for the laminar transition",
                                         default=0.61)
    laminar_at_opening: bool = param("1", doc="laminar transition from the present opening's hydraulic diameter "
                                     "(p_tr = p_tr,full / x); false: fixed at full opening", default=True)
    characteristic: tuple[float, ...] = param("1", 0.0, 1.0, length=N_CHAR, increasing=True,
                                              doc="steady opening at commands 0, 0.2, ..., 1 of the range above the "
                                              "deadband (0 ... 1; 0, 0.2, ..., 1 is linear)", default=LINEAR)
    hysteresis: float = param("V", 0.0, 100.0, doc="width of the command's play (magnetic hysteresis and "
                              "friction of the poppet): the opening follows a rising command h/2 late, a falling "
                              "one h/2 early", default=0.0)
    flow_force_pressure: float = param("Pa", 0.0, 1e9, doc="drop at which flow forces halve the steady opening "
                                       "(x / (1 + dp / p_ff)); 0: none", default=0.0)

    def check(self, where: str) -> None:
        if self.characteristic[0] != 0.0 or self.characteristic[-1] != 1.0:
            raise InputError(f"{where}.characteristic", f"got {list(self.characteristic)}; allowed: from 0 (shut at "
                             "the deadband) to 1 (open at command_max), increasing")
        if self.deadband >= self.command_max:
            raise InputError(f"{where}.deadband", f"got {self.deadband:g}; allowed: [0, command_max={self.command_max:g}) V")

    @property
    def flow_coefficient(self) -> float:
        """K [m^3/(s Pa^0.5)]: full-open flow per square root of pressure drop."""
        return self.rated_flow / math.sqrt(self.rated_pressure_drop)

    def full_area(self, density: float) -> float:
        """Equivalent full-open area [m^2] at the declared discharge coefficient."""
        return self.flow_coefficient / (self.discharge_coefficient * math.sqrt(2.0 / density))

    def opening_command(self, volts: float) -> float:
        """Static map x_cmd(v): deadband, the characteristic, saturation (no play, no flow force)."""
        row = np.zeros(VP_SIZE)                # the static map reads only these
        row[VP_VDB], row[VP_VMAX] = self.deadband, self.command_max
        row[VP_CHAR:VP_CHAR + N_CHAR] = self.characteristic
        return float(command_opening(row, volts))

    def discretise(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact zero-order-hold discretisation (Phi 2x2, Gamma 2) of the poppet dynamics at step dt [s]."""
        phi, gam = _poppet_zoh(self.order, self.bandwidth, self.damping_ratio, dt)
        return phi.copy(), gam.copy()

    def kernel_row(self, dt: float, density: float, kinematic_viscosity: float, critical_reynolds: float) -> np.ndarray:
        """This cartridge's parameter row for the compiled network step (layout VP_*)."""
        phi, gam = self.discretise(dt)
        row = np.zeros(VP_SIZE)
        row[VP_K] = self.flow_coefficient
        row[VP_PTR] = transition_pressure(self.discharge_coefficient, self.full_area(density), density,
                                          kinematic_viscosity, critical_reynolds)
        row[VP_VDB], row[VP_VMAX] = self.deadband, self.command_max
        row[VP_PHI00], row[VP_PHI01], row[VP_PHI10], row[VP_PHI11] = phi.ravel()
        row[VP_G0], row[VP_G1] = gam
        row[VP_LAMX] = 1.0 if self.laminar_at_opening else 0.0
        row[VP_HYST], row[VP_PFF] = self.hysteresis, self.flow_force_pressure
        row[VP_CHAR:VP_CHAR + N_CHAR] = self.characteristic
        return row


@njit(cache=True, inline="always")
def cartridge_flow(row, x: float, dp: float) -> tuple[float, float]:
    """Flow [m^3/s] through a cartridge at opening x and drop dp [Pa], and d(flow)/d(dp): eq. 4's f_vi, the
    orifice law with the laminar transition of the present opening when VP_LAMX (module doc)."""
    x = max(x, row[VP_XLEAK])            # a leaking seat passes its bypass whatever the poppet does
    p_tr = row[VP_PTR]
    if row[VP_LAMX] != 0.0:
        # D_h ~ sqrt(area) ~ sqrt(x): p_tr ~ 1 / D_h^2 ~ 1 / x (orifice module doc)
        p_tr = p_tr / max(x, X_LAMINAR_MIN)
    return orifice_flow(row[VP_K], x, dp, p_tr)


@njit(cache=True, inline="always")
def command_opening(row, volts: float) -> float:
    """Steady opening [0, 1] for a command [V]: deadband, then the tabulated characteristic (linear between
    its points), saturated at command_max."""
    s = (volts - row[VP_VDB]) / (row[VP_VMAX] - row[VP_VDB])
    if s <= 0.0:
        return 0.0
    if s >= 1.0:
        return 1.0
    f = s * (N_CHAR - 1)
    k = min(int(f), N_CHAR - 2)
    a = f - k
    return (1.0 - a) * row[VP_CHAR + k] + a * row[VP_CHAR + k + 1]


@njit(cache=True, inline="always")
def play(volts: float, u_prev: float, width: float) -> float:
    """`volts` through a play (backlash) of `width` [V] around the last value `u_prev`: a reversal moves what
    follows it only after the width (a cartridge's or a spool's hysteresis)."""
    h = 0.5 * width
    return min(max(u_prev, volts - h), volts + h)


@njit(cache=True, inline="always")
def command_play(row, volts: float, u_prev: float) -> float:
    """The command the poppet follows [V]: `volts` through the cartridge's play of width VP_HYST."""
    return play(volts, u_prev, row[VP_HYST])


@njit(cache=True, inline="always")
def lag_step(row, at: int, x: float, xdot: float, u: float) -> tuple[float, float]:
    """One exact zero-order-hold step of a lag of order 0-2 (`CartridgeValve.discretise`) whose matrix and
    input vector sit in `row` from offset `at` as phi00, phi01, phi10, phi11, g0, g1: (x, xdot) after it,
    unlimited (the caller applies its travel limits)."""
    return (row[at] * x + row[at + 1] * xdot + row[at + 4] * u,
            row[at + 2] * x + row[at + 3] * xdot + row[at + 5] * u)


@njit(cache=True, inline="always")
def flow_force_factor(row, dp: float) -> float:
    """Steady-flow forces push a poppet toward its seat: the opening is reduced by 1 / (1 + dp / p_ff)."""
    if row[VP_PFF] <= 0.0 or dp <= 0.0:
        return 1.0
    return 1.0 / (1.0 + dp / row[VP_PFF])


@njit(cache=True, inline="always")
def poppet_step(row, x_cmd: float, x: float, xdot: float) -> tuple[float, float]:
    """Advance one poppet toward the opening x_cmd by one plant step: (opening, opening rate) (module doc)."""
    x_new, xd_new = lag_step(row, VP_PHI00, x, xdot, x_cmd)
    if x_new <= 0.0:
        return 0.0, 0.0
    if x_new >= 1.0:
        return 1.0, 0.0
    return x_new, xd_new


@njit(cache=True, inline="always")
def opening_step(row, volts: float, x: float, xdot: float) -> tuple[float, float]:
    """Advance one poppet by one plant step at a command (no play, no flow force): (opening, rate)."""
    return poppet_step(row, command_opening(row, volts), x, xdot)


@dataclass(frozen=True, kw_only=True)
class Scatter:
    """Cartridge-to-cartridge scatter (`[hydraulics.scatter]`): every cartridge of the plant gets its own
    gain, deadband and bandwidth, drawn from the run's seed (a stream of its own: the sensor noise is not
    moved by it). Normal draws, truncated at 3 standard deviations."""

    rated_flow: float = param("1", 0.0, 0.3, doc="relative standard deviation of each cartridge's flow gain",
                              default=0.0)
    deadband: float = param("V", 0.0, 5.0, doc="standard deviation of each cartridge's deadband", default=0.0)
    bandwidth: float = param("1", 0.0, 0.3, doc="relative standard deviation of each poppet's bandwidth",
                             default=0.0)

    def apply(self, valves: list[list[CartridgeValve]], seed: int) -> list[list[CartridgeValve]]:
        """The cartridges with their scatter drawn from `seed` (the same seed, the same plant)."""
        if not (self.rated_flow or self.deadband or self.bandwidth):
            return valves
        import dataclasses
        rng = np.random.default_rng([seed, SCATTER_STREAM])

        def z():
            return float(np.clip(rng.standard_normal(), -3.0, 3.0))
        out = []
        for row in valves:
            mine = []
            for v in row:
                zq, zd, zb = z(), z(), z()          # three draws per cartridge whatever is switched on
                mine.append(dataclasses.replace(
                    v, rated_flow=v.rated_flow * (1.0 + self.rated_flow * zq),
                    deadband=min(max(v.deadband + self.deadband * zd, 0.0), 0.5 * v.command_max),
                    bandwidth=v.bandwidth * (1.0 + self.bandwidth * zb)))
            out.append(mine)
        return out


#: the scatter's own random stream beside the run's seed
SCATTER_STREAM = 0x5CA77E2
