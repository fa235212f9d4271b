"""Proportional cartridge valve and the five-cartridge programmable valve (eqs. 3-4, Fig. 1).

A cartridge maps its command voltage to an opening (the known mapping x_vi(v_i) of eq. 4), moves its poppet
with first- or second-order dynamics, and passes the orifice flow f_vi(dp, x_vi):

    x_cmd = clip((v - v_deadband) / (v_max - v_deadband), 0, 1)         static map with deadband, saturation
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

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numba import njit

from boomsim.errors import InputError
from boomsim.hydraulics.orifice import orifice_flow, transition_pressure
from boomsim.params import param

N_CARTRIDGES = 5
#: (upstream node, downstream node) of each cartridge, positive flow direction (eq. 4).
CARTRIDGE_PORTS = (("head", "tank"), ("supply", "head"), ("head", "rod"), ("supply", "rod"), ("rod", "tank"))

# Layout of one cartridge's row in the kernel parameter array.
VP_K, VP_PTR, VP_VDB, VP_VMAX, VP_PHI00, VP_PHI01, VP_PHI10, VP_PHI11, VP_G0, VP_G1, VP_LAMX = range(11)
VP_SIZE = 11
#: below this opening the laminar transition pressure stops growing (the flow there is ~0 anyway)
X_LAMINAR_MIN = 1.0e-4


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

    def check(self, where: str) -> None:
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
        """Static map x_cmd(v) with deadband and saturation."""
        return min(max((volts - self.deadband) / (self.command_max - self.deadband), 0.0), 1.0)

    def discretise(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact zero-order-hold discretisation (Phi 2x2, Gamma 2) of the poppet dynamics at step dt [s]."""
        w = 2.0 * math.pi * self.bandwidth
        if self.order == 0:
            return np.zeros((2, 2)), np.array([1.0, 0.0])
        if self.order == 1:
            a = math.exp(-w * dt)
            return np.array([[a, 0.0], [0.0, 0.0]]), np.array([1.0 - a, 0.0])
        m = np.zeros((3, 3))
        m[0, 1] = 1.0
        m[1, 0], m[1, 1], m[1, 2] = -w * w, -2.0 * self.damping_ratio * w, w * w
        e = scipy.linalg.expm(m * dt)
        return e[:2, :2].copy(), e[:2, 2].copy()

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
        return row


@njit(cache=True, inline="always")
def cartridge_flow(row, x: float, dp: float) -> tuple[float, float]:
    """Flow [m^3/s] through a cartridge at opening x and drop dp [Pa], and d(flow)/d(dp): eq. 4's f_vi, the
    orifice law with the laminar transition of the present opening when VP_LAMX (module doc)."""
    p_tr = row[VP_PTR]
    if row[VP_LAMX] != 0.0:
        # D_h ~ sqrt(area) ~ sqrt(x): p_tr ~ 1 / D_h^2 ~ 1 / x (orifice module doc)
        p_tr = p_tr / max(x, X_LAMINAR_MIN)
    return orifice_flow(row[VP_K], x, dp, p_tr)


@njit(cache=True, inline="always")
def opening_step(row, volts: float, x: float, xdot: float) -> tuple[float, float]:
    """Advance one poppet by one plant step: (opening, opening rate) after the step (module doc)."""
    x_cmd = (volts - row[VP_VDB]) / (row[VP_VMAX] - row[VP_VDB])
    x_cmd = min(max(x_cmd, 0.0), 1.0)
    x_new = row[VP_PHI00] * x + row[VP_PHI01] * xdot + row[VP_G0] * x_cmd
    xd_new = row[VP_PHI10] * x + row[VP_PHI11] * xdot + row[VP_G1] * x_cmd
    if x_new <= 0.0:
        return 0.0, 0.0
    if x_new >= 1.0:
        return 1.0, 0.0
    return x_new, xd_new
