"""Single-rod cylinder: two chambers (eq. 2), seal friction, leakage, stroke.

Chamber volumes (eq. 2), with x the stroke measured from fully retracted (0 <= x <= stroke):

    V_1 = V_dead,1 + A_1 x,          V_2 = V_dead,2 + A_2 (stroke - x)

where each dead volume counts the cylinder's end volume and its hose (pi d^2 / 4 * length). A volume is never
allowed below `MIN_VOLUME_FRACTION` of its dead volume (the end stops are soft in MuJoCo); such steps are
counted as a guard in the run summary.

Rod force on the mechanism, with the rod face at ambient (= tank) pressure p_t:

    F = (p_1 - p_t) A_1 - (p_2 - p_t) A_2 - F_friction(v)

Friction is the smooth Stribeck + Coulomb + viscous law of Simscape's Translational Friction block:

    F_friction = sqrt(2e) (F_brk - F_C) exp(-(v/v_St)^2) v/v_St + F_C tanh(v/v_C) + b v,
    v_St = sqrt(2) v_brk,  v_C = v_brk / 10

Hose compliance: each chamber's hose swells with pressure, a capacitance C = V_hose / beta_hose [m^3/Pa]
beside the fluid's V / beta_e (`hose_bulk_modulus`; 0: rigid). Over a chamber of volume V with oil of
beta, the two act as one effective bulk modulus 1 / beta_eff = 1 / beta + V_hose / (V beta_hose).

Leakage is laminar: internal Q_int = C_int (p_1 - p_2), external Q_ext,i = C_ext (p_i - p_t) from each chamber.

Each chamber port has a relief and an anti-cavitation check valve to tank, as on a real arm's valve block
(a shut programmable valve traps the chambers). Both are linear above their cracking pressure (a
pressure-override characteristic, like the supply's relief):

    Q_relief = G_rel (p - p_rel)            for p > p_rel (absolute), to tank
    Q_anticav = G_ac (p_t - p_ac - p)       for p < p_t - p_ac, from tank into the chamber
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from boomsim.errors import InputError
from boomsim.layout import Layout
from boomsim.params import param

MIN_VOLUME_FRACTION = 0.05

#: one cylinder's row in the kernel parameter array (boomsim.layout: CP_<NAME> offsets, CP_SIZE)
CYLINDER_ROW = Layout("CP_", [
    ("a1", 1, "m^2", "head area"), ("a2", 1, "m^2", "annulus (rod-side) area"), ("stroke", 1, "m", "stroke"),
    ("lclosed", 1, "m", "pin-to-pin length retracted"), ("vd1", 1, "m^3", "head dead volume"),
    ("vd2", 1, "m^3", "rod dead volume"), ("bvisc", 1, "N s/m", "viscous friction"),
    ("fc", 1, "N", "Coulomb friction"), ("fbrk", 1, "N", "breakaway friction"),
    ("vbrk", 1, "m/s", "breakaway (Stribeck) velocity"), ("cint", 1, "m^3/(s Pa)", "internal (cross-piston) leakage"),
    ("cext", 1, "m^3/(s Pa)", "external leakage per chamber"), ("prel", 1, "Pa", "port relief cracking pressure"),
    ("grel", 1, "m^3/(s Pa)", "port relief gain"), ("pac", 1, "Pa", "anti-cavitation cracking depression"),
    ("gac", 1, "m^3/(s Pa)", "anti-cavitation gain"), ("chose1", 1, "m^3/Pa", "head hose capacitance"),
    ("chose2", 1, "m^3/Pa", "rod hose capacitance"),
    ("cext1", 1, "m^3/(s Pa)", "a fault's leak from the head to tank, beside cext (0: none)"),
    ("cext2", 1, "m^3/(s Pa)", "a fault's leak from the rod end to tank (0: none)"),
])
globals().update(CYLINDER_ROW.constants())


@dataclass(frozen=True, kw_only=True)
class Cylinder:
    """A single-rod cylinder (module doc). Defaults: Parker 2H, 2 in bore, 1-3/8 in rod (datasheet)."""

    head_area: float = param("m^2", 0.0, 1.0, lo_open=True, doc="piston area A_1", default=2.027e-3)
    rod_area: float = param("m^2", 0.0, 1.0, lo_open=True, doc="annulus area A_2", default=1.069e-3)
    stroke: float = param("m", 0.0, 10.0, lo_open=True, doc="full stroke")
    closed_length: float = param("m", 0.0, 10.0, lo_open=True, doc="pin-to-pin length fully retracted")
    dead_volume_head: float = param("m^3", 0.0, 1.0, lo_open=True, doc="head end volume at x = 0, hose excluded",
                                    default=2.0e-5)
    dead_volume_rod: float = param("m^3", 0.0, 1.0, lo_open=True, doc="rod end volume at x = stroke, hose excluded",
                                   default=2.0e-5)
    hose_length_head: float = param("m", 0.0, 100.0, doc="hose length valve -> head port", default=1.0)
    hose_length_rod: float = param("m", 0.0, 100.0, doc="hose length valve -> rod port", default=1.0)
    hose_inner_diameter: float = param("m", 0.0, 1.0, lo_open=True, doc="hose bore (3/4 in)", default=0.01905)
    hose_bulk_modulus: float = param("Pa", 0.0, 1e12, doc="the hoses' own stiffness, their volume's change with "
                                     "pressure (V_hose / beta_hose of compliance per chamber, on top of the "
                                     "fluid's); 0: rigid, or counted in the fluid's bulk modulus", default=0.0)
    viscous_friction: float = param("N s/m", 0.0, 1e7, doc="viscous friction b", default=0.0)
    coulomb_friction: float = param("N", 0.0, 1e6, doc="Coulomb friction F_C", default=0.0)
    breakaway_friction: float = param("N", 0.0, 1e6, doc="breakaway (static) friction F_brk >= F_C", default=0.0)
    breakaway_velocity: float = param("m/s", 0.0, 10.0, lo_open=True, doc="velocity of the breakaway peak",
                                      default=0.01)
    moving_mass: float = param("kg", 0.0, 1000.0, doc="piston and rod, moving with the rod-end pin (not in the "
                               "URDF: the controllers do not know it)", default=0.0)
    port_relief_pressure: float = param("Pa", 0.0, 1e9, doc="cracking pressure (absolute) of each chamber's "
                                        "port relief to tank; 0: none", default=0.0)
    port_relief_gain: float = param("m^3/(s Pa)", 0.0, 1e-6, doc="port relief flow per Pa above cracking",
                                    default=1.0e-9)
    anticavitation_pressure: float = param("Pa", 0.0, 1e6, doc="drop below tank pressure at which each chamber's "
                                           "anti-cavitation check opens from tank", default=3.0e4)
    anticavitation_gain: float = param("m^3/(s Pa)", 0.0, 1e-6, doc="anti-cavitation flow per Pa past cracking; "
                                       "0: none", default=0.0)
    internal_leakage: float = param("m^3/(s Pa)", 0.0, 1e-8, doc="head <-> rod leakage coefficient", default=0.0)
    external_leakage: float = param("m^3/(s Pa)", 0.0, 1e-8, doc="chamber -> tank leakage coefficient", default=0.0)

    def check(self, where: str) -> None:
        if self.rod_area >= self.head_area:
            raise InputError(f"{where}.rod_area", f"got {self.rod_area:g}; allowed: (0, head_area={self.head_area:g}) m^2")
        if self.breakaway_friction < self.coulomb_friction:
            raise InputError(f"{where}.breakaway_friction",
                             f"got {self.breakaway_friction:g}; allowed: >= coulomb_friction={self.coulomb_friction:g} N")

    @property
    def hose_area(self) -> float:
        return math.pi * self.hose_inner_diameter ** 2 / 4.0

    @property
    def total_dead_volumes(self) -> tuple[float, float]:
        """(head, rod) dead volumes [m^3] including hoses."""
        return (self.dead_volume_head + self.hose_area * self.hose_length_head,
                self.dead_volume_rod + self.hose_area * self.hose_length_rod)

    def volumes(self, x: float) -> tuple[float, float]:
        """Chamber volumes [m^3] at stroke x [m] (eq. 2)."""
        v1, v2, _ = chamber_volumes(self.kernel_row(), x)
        return v1, v2

    def friction(self, v: float) -> float:
        return friction_force(self.kernel_row(), v)

    def natural_frequency(self, x: float, mass: float, bulk_modulus: float) -> float:
        """Hydraulic natural frequency w_h [rad/s] (Merritt): w_h^2 = beta/M (A_1^2/V_1 + A_2^2/V_2)."""
        v1, v2 = self.volumes(x)
        return math.sqrt(bulk_modulus / mass * (self.head_area ** 2 / v1 + self.rod_area ** 2 / v2))

    def kernel_row(self) -> np.ndarray:
        row = np.zeros(CP_SIZE)
        vd1, vd2 = self.total_dead_volumes
        row[CP_A1], row[CP_A2], row[CP_STROKE], row[CP_LCLOSED] = (self.head_area, self.rod_area, self.stroke,
                                                                    self.closed_length)
        row[CP_VD1], row[CP_VD2] = vd1, vd2
        row[CP_BVISC], row[CP_FC], row[CP_FBRK], row[CP_VBRK] = (self.viscous_friction, self.coulomb_friction,
                                                                  self.breakaway_friction, self.breakaway_velocity)
        row[CP_CINT], row[CP_CEXT] = self.internal_leakage, self.external_leakage
        row[CP_PREL], row[CP_GREL] = self.port_relief_pressure, self.port_relief_gain
        row[CP_PAC], row[CP_GAC] = self.anticavitation_pressure, self.anticavitation_gain
        if self.hose_bulk_modulus > 0.0:
            row[CP_CHOSE1] = self.hose_area * self.hose_length_head / self.hose_bulk_modulus
            row[CP_CHOSE2] = self.hose_area * self.hose_length_rod / self.hose_bulk_modulus
        return row


@njit(cache=True, inline="always")
def chamber_volumes(cp, x: float) -> tuple[float, float, bool]:
    """(V_1, V_2, clamped) at stroke x [m]: eq. 2 with the minimum-volume guard."""
    v1 = cp[CP_VD1] + cp[CP_A1] * x
    v2 = cp[CP_VD2] + cp[CP_A2] * (cp[CP_STROKE] - x)
    clamped = False
    if v1 < MIN_VOLUME_FRACTION * cp[CP_VD1]:
        v1 = MIN_VOLUME_FRACTION * cp[CP_VD1]
        clamped = True
    if v2 < MIN_VOLUME_FRACTION * cp[CP_VD2]:
        v2 = MIN_VOLUME_FRACTION * cp[CP_VD2]
        clamped = True
    return v1, v2, clamped


@njit(cache=True, inline="always")
def port_valve_flow(cp, p: float, pt: float) -> tuple[float, float]:
    """Flow [m^3/s] out of a chamber at p [Pa] through its port relief (> 0) or, negative, into it through its
    anti-cavitation check, and d(flow)/dp (module doc)."""
    if cp[CP_PREL] > 0.0 and p > cp[CP_PREL]:
        return cp[CP_GREL] * (p - cp[CP_PREL]), cp[CP_GREL]
    p_open = pt - cp[CP_PAC]
    if cp[CP_GAC] > 0.0 and p < p_open:
        return -cp[CP_GAC] * (p_open - p), cp[CP_GAC]
    return 0.0, 0.0


@njit(cache=True, inline="always")
def friction_force(cp, v: float) -> float:
    """Seal friction [N] opposing rod velocity v [m/s] (Stribeck + Coulomb + viscous, module doc)."""
    v_brk = cp[CP_VBRK]
    v_st = 1.4142135623730951 * v_brk
    v_c = 0.1 * v_brk
    f = cp[CP_BVISC] * v + cp[CP_FC] * math.tanh(v / v_c)
    dfs = cp[CP_FBRK] - cp[CP_FC]
    if dfs > 0.0:
        r = v / v_st
        f += 2.331643981597124 * dfs * math.exp(-r * r) * r     # sqrt(2e)
    return f
