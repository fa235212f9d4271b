"""Sharp-edged orifice with a smooth laminar region (the f_vi of eq. 4).

    Q = K * x * dp / (dp^2 + p_tr^2)^(1/4)

with K = Cd * A_max * sqrt(2 / rho) the full-open flow coefficient [m^3/(s Pa^0.5)], x in [0, 1] the opening
and dp [Pa] the drop in the flow direction. For |dp| >> p_tr this is the turbulent orifice equation
Q = K x sign(dp) sqrt(|dp|); near zero it is linear with slope K x / sqrt(p_tr), so the flow is smooth, has the
right sign both ways and a finite conductance at zero drop (what an implicit solver needs). The transition
pressure follows from a critical Reynolds number the way Simscape's orifice blocks do:

    p_tr = rho / 2 * (Re_cr * nu / (Cd * D_h))^2,   D_h = sqrt(4 A_max / pi).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from numba import njit

from boomsim.params import param


@njit(cache=True, inline="always")
def orifice_flow(k_flow: float, opening: float, dp: float, p_transition: float) -> tuple[float, float]:
    """Flow [m^3/s] and its derivative d(flow)/d(dp) [m^3/(s Pa)] through an orifice (see module doc)."""
    kx = k_flow * opening
    if kx == 0.0:
        return 0.0, 0.0
    s = dp * dp + p_transition * p_transition
    r4 = math.sqrt(math.sqrt(s))          # s^(1/4)
    q = kx * dp / r4
    dq = kx * (0.5 * dp * dp + p_transition * p_transition) / (s * r4)
    return q, dq


def flow_coefficient(discharge_coefficient: float, area: float, density: float) -> float:
    """K = Cd A sqrt(2/rho) [m^3/(s Pa^0.5)] of an orifice of area A [m^2]."""
    return discharge_coefficient * area * math.sqrt(2.0 / density)


def transition_pressure(discharge_coefficient: float, area: float, density: float,
                        kinematic_viscosity: float, critical_reynolds: float) -> float:
    """Laminar/turbulent transition pressure drop p_tr [Pa] of an orifice of area A [m^2] (module doc)."""
    if area <= 0.0:
        return 1.0
    d_h = math.sqrt(4.0 * area / math.pi)
    return 0.5 * density * (critical_reynolds * kinematic_viscosity / (discharge_coefficient * d_h)) ** 2


@dataclass(frozen=True, kw_only=True)
class Orifice:
    """A fixed orifice: discharge coefficient and area, in a fluid of given density and viscosity."""

    discharge_coefficient: float = param("1", 0.0, 1.0, lo_open=True, doc="discharge coefficient Cd", default=0.61)
    area: float = param("m^2", 0.0, 1.0, doc="flow area (0 = closed)")

    def coefficient(self, density: float) -> float:
        return flow_coefficient(self.discharge_coefficient, self.area, density)

    def flow(self, dp: float, density: float, kinematic_viscosity: float, critical_reynolds: float) -> float:
        """Flow [m^3/s] for a drop dp [Pa] (positive in the flow direction)."""
        p_tr = transition_pressure(self.discharge_coefficient, self.area, density, kinematic_viscosity,
                                   critical_reynolds)
        return orifice_flow(self.coefficient(density), 1.0, dp, p_tr)[0]
