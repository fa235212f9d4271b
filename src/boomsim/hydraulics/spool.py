"""A four-way proportional spool valve: the conventional valve block of the baselines (issue 9, sec. 5).

One spool, one position s in [-1, 1] (fraction of its stroke), four metering edges cut on it, so meter-in
and meter-out are linked mechanically (Yao et al. 2000's four-way valve, against the programmable valve's
five independent cartridges of Fig. 1):

    u = play(v; hysteresis h)                                   the command the spool follows
    s_cmd = sign(u) clip((|u| - v_deadband) / (v_max - v_deadband), 0, 1)
    order 0: s = s_cmd;  1: tau s' = s_cmd - s;  2: s'' = w^2 (s_cmd - s) - 2 zeta w s'   (stops at +-1)
    edge opening  a(s) = clip((s - o) / (1 - o), 0, 1)           o: overlap (> 0) or underlap (< 0)
    s > 0:  P->A and B->T open by a(s);   s < 0:  P->B and A->T open by a(-s)
    Q_edge = orifice_flow(K_edge, a, dp, p_tr(a)),   K_edge = Q_rated / sqrt(dp_rated) (B edges x ratio)

With overlap o > 0 the centred spool seals every edge until |s| > o (the flow deadband of a proportional
valve); with underlap o < 0 all four edges stand open by -o / (1 - o) at centre, so the centred valve leaks
from the supply to tank through both chambers (a servo valve's null leakage). The edges sit in the network
where the cartridges they replace do (A->T = valve 1, P->A = 2, P->B = 4, B->T = 5; no cross port), so flows,
energy and the load-sensing signal use the same code. Steady flow forces on the spool are taken as held by
its position control (a proportional valve with spool-position feedback) and are not modelled.

The command is the first element of the cylinder's (5,) command row, signed [V]; `SPOOL_COMMAND`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from boomsim.errors import InputError
from boomsim.hydraulics.orifice import transition_pressure
from boomsim.hydraulics.valve import (N_CARTRIDGES, V1, V2, V3, V4, V5, VP_K, VP_LAMX, VP_PTR, VP_SIZE,
                                     CartridgeValve, lag_step, play)
from boomsim.layout import Layout
from boomsim.params import param

#: the valve block of a plant's cylinders: five cartridges (Fig. 1) or one four-way spool
VALVE_BLOCKS = ("programmable", "four_way_spool")
BLOCK_PROGRAMMABLE, BLOCK_SPOOL = range(2)
#: where a spool block reads its signed command [V] in the cylinder's command row
SPOOL_COMMAND = 0

#: one cylinder's valve-block row in the kernel parameter array (SV_<NAME> offsets, SV_SIZE)
SPOOL_ROW = Layout("SV_", [
    ("kind", 1, "1", "BLOCK_PROGRAMMABLE (the cartridges' own rows apply) or BLOCK_SPOOL"),
    ("vdb", 1, "V", "spool command deadband"), ("vmax", 1, "V", "command at full stroke"),
    ("overlap", 1, "1", "edge overlap, fraction of the stroke (< 0: underlap)"),
    ("hyst", 1, "V", "command play (hysteresis) width"),
    ("phi00", 1, "1", "spool step matrix (exact discretisation), row 0"), ("phi01", 1, "s", ""),
    ("phi10", 1, "1/s", "row 1"), ("phi11", 1, "1", ""),
    ("g0", 1, "1", "spool step input vector"), ("g1", 1, "1/s", ""),
])
globals().update(SPOOL_ROW.constants())
assert (SV_PHI01, SV_PHI10, SV_PHI11, SV_G0, SV_G1) == tuple(SV_PHI00 + k for k in range(1, 6))   # lag_step
#: the spool's state per cylinder, spool[i, :]
SPOOL_STATE = Layout("SS_", [
    ("x", 1, "1", "spool position, fraction of the stroke (+: P->A, B->T)"), ("xdot", 1, "1/s", "its rate"),
    ("u", 1, "V", "the command after the play"),
])
globals().update(SPOOL_STATE.constants())


@dataclass(frozen=True, kw_only=True)
class FourWaySpool:
    """A four-way proportional directional valve with spool-position control (module doc); sizes are
    estimates (assets/purdue_arm/README.md)."""

    rated_flow: float = param("m^3/s", 0.0, 1.0, lo_open=True,
                              doc="flow of one P->A or A->T edge fully open at the rated drop")
    rated_pressure_drop: float = param("Pa", 0.0, 1e8, lo_open=True, doc="pressure drop of the rated flow, per edge")
    rod_side_ratio: float = param("1", 0.0, 10.0, lo_open=True, doc="flow of the B edges over the A edges' "
                                  "(1: symmetric spool; 0.5: matched to a 2:1 cylinder)", default=1.0)
    command_max: float = param("V", 0.0, 1000.0, lo_open=True, doc="command voltage for full stroke", default=10.0)
    deadband: float = param("V", 0.0, 1000.0, doc="command deadband of the valve's electronics", default=0.0)
    overlap: float = param("1", -0.2, 0.5, doc="edge overlap as a fraction of the stroke: the spool travel "
                           "before an edge opens (< 0: underlap, every edge open at centre)", default=0.0)
    order: int = param("1", 0, 2, doc="spool dynamics order: 0 ideal, 1 first, 2 second", default=2)
    bandwidth: float = param("Hz", 0.0, 1e4, lo_open=True, doc="spool bandwidth (corner frequency)", default=25.0)
    damping_ratio: float = param("1", 0.0, 10.0, lo_open=True, doc="second-order damping ratio", default=0.8)
    discharge_coefficient: float = param("1", 0.0, 1.0, lo_open=True, doc="Cd, for the laminar transition",
                                         default=0.61)
    hysteresis: float = param("V", 0.0, 100.0, doc="width of the command's play", default=0.0)

    def check(self, where: str) -> None:
        if self.deadband >= self.command_max:
            raise InputError(f"{where}.deadband", f"got {self.deadband:g}; allowed: [0, command_max="
                             f"{self.command_max:g}) V")

    def _as_cartridge(self, rated_flow: float) -> CartridgeValve:
        """One metering edge as an orifice of the cartridge model (its K and laminar transition)."""
        return CartridgeValve(rated_flow=rated_flow, rated_pressure_drop=self.rated_pressure_drop,
                              discharge_coefficient=self.discharge_coefficient, order=self.order,
                              bandwidth=self.bandwidth, damping_ratio=self.damping_ratio)

    def edge_rows(self, density: float, kinematic_viscosity: float, critical_reynolds: float) -> np.ndarray:
        """(5, VP_SIZE) cartridge rows for the network's flow paths: the four edges in their cartridges'
        places (only K, the laminar transition and its opening rule are read), the cross port shut."""
        rows = np.zeros((N_CARTRIDGES, VP_SIZE))
        for c, ratio in ((V1, 1.0), (V2, 1.0), (V4, self.rod_side_ratio), (V5, self.rod_side_ratio)):
            edge = self._as_cartridge(self.rated_flow * ratio)
            rows[c, VP_K] = edge.flow_coefficient
            rows[c, VP_PTR] = transition_pressure(self.discharge_coefficient, edge.full_area(density), density,
                                                  kinematic_viscosity, critical_reynolds)
            rows[c, VP_LAMX] = 1.0
        rows[V3, VP_PTR] = 1.0
        return rows

    def kernel_row(self, dt: float) -> np.ndarray:
        """The block row (layout SV_*) for the compiled network step at plant step dt [s]."""
        phi, gam = self._as_cartridge(self.rated_flow).discretise(dt)
        row = np.zeros(SV_SIZE)
        row[SV_KIND] = BLOCK_SPOOL
        row[SV_VDB], row[SV_VMAX], row[SV_OVERLAP], row[SV_HYST] = (self.deadband, self.command_max, self.overlap,
                                                                    self.hysteresis)
        row[SV_PHI00], row[SV_PHI01], row[SV_PHI10], row[SV_PHI11] = phi.ravel()
        row[SV_G0], row[SV_G1] = gam
        return row

    def edge_opening(self, s: float) -> float:
        """Opening [0, 1] of the edges a spool position s > 0 opens (module doc)."""
        return float(edge_opening(s, self.overlap))


def programmable_row() -> np.ndarray:
    """The block row of a cylinder behind a programmable valve: its cartridges' own rows apply."""
    row = np.zeros(SV_SIZE)
    row[SV_KIND] = BLOCK_PROGRAMMABLE
    return row


@njit(cache=True, inline="always")
def edge_opening(s: float, overlap: float) -> float:
    """Opening of an edge at spool position s (its opening direction positive), past the overlap."""
    a = (s - overlap) / (1.0 - overlap)
    return min(max(a, 0.0), 1.0)


@njit(cache=True, inline="always")
def spool_step(row, volts: float, st, xv) -> None:
    """Advance the spool of one cylinder by one plant step under a held command [V] (module doc): its state
    `st` (SS_*) in place, and the edge openings into xv (5,) in the cartridges' places."""
    u = play(volts, st[SS_U], row[SV_HYST])
    st[SS_U] = u
    m = (abs(u) - row[SV_VDB]) / (row[SV_VMAX] - row[SV_VDB])
    s_cmd = math.copysign(min(max(m, 0.0), 1.0), u)
    x_new, xd_new = lag_step(row, SV_PHI00, st[SS_X], st[SS_XDOT], s_cmd)
    if x_new >= 1.0 or x_new <= -1.0:            # the spool's end of travel
        x_new, xd_new = math.copysign(1.0, x_new), 0.0
    st[SS_X], st[SS_XDOT] = x_new, xd_new
    o = row[SV_OVERLAP]
    a_plus, a_minus = edge_opening(x_new, o), edge_opening(-x_new, o)
    xv[V2], xv[V5] = a_plus, a_plus
    xv[V4], xv[V1] = a_minus, a_minus
    xv[V3] = 0.0
