"""Hydraulic fluid and reservoir properties shared by every component.

Entrained air (undissolved bubbles, the standard isothermal/polytropic model, e.g. Merritt sec. 2.3 and
Simscape's fluid with entrained air): a volume fraction alpha of free air at the tank pressure p_0, compressed
polytropically with index n, in oil of bulk modulus beta_l (which includes the hoses' compliance). The
effective bulk modulus falls steeply at low pressure,

    1 / beta_e(p) = (1 + alpha (p_0 / p)^(1/n) beta_l / (n p)) / ((1 + alpha) beta_l),

and the network integrates eq. 2 with its antiderivative G(p) = integral dp / beta_e, in closed form:

    G(p) = (p - alpha beta_l (p_0 / p)^(1/n)) / ((1 + alpha) beta_l),

so that "flow in = volume change + V dG" holds exactly per step (alpha = 0: G = p / beta_l, eq. 2 as it
was). With 0.5 % of air, beta_e is 335 MPa at 5 bar and 990 MPa at 50 bar, for beta_l = 1 GPa.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from boomsim.errors import InputError
from boomsim.layout import Layout
from boomsim.params import param

#: the fluid's row in the kernel parameter array (boomsim.layout: FL_<NAME> offsets, FL_SIZE)
FLUID_ROW = Layout("FL_", [
    ("beta", 1, "Pa", "bulk modulus of the oil with the hoses"), ("ptank", 1, "Pa", "tank pressure"),
    ("pcav", 1, "Pa", "vapour (cavitation) pressure"),
    ("pguard", 1, "Pa", "divergence guard: pressures past this stop the run"),
    ("air", 1, "1", "entrained air, volume fraction at tank pressure"), ("npoly", 1, "1", "air polytropic index"),
])
globals().update(FLUID_ROW.constants())


@dataclass(frozen=True, kw_only=True)
class Fluid:
    """Oil and tank (pressures absolute). Defaults: ISO VG 46 mineral oil at 40 C, vented tank."""

    bulk_modulus: float = param("Pa", 1e6, 1e11, doc="bulk modulus beta_l of the oil with the hoses' compliance "
                                "(with air_fraction = 0: the effective beta_e)", default=1.0e9)
    air_fraction: float = param("1", 0.0, 0.2, doc="entrained (free) air, volume fraction at the tank pressure "
                                "(module doc; 0: none)", default=0.0)
    air_polytropic_index: float = param("1", 1.0, 1.4, doc="polytropic index n of the air (1 isothermal, 1.4 "
                                        "adiabatic)", default=1.0)
    density: float = param("kg/m^3", 100.0, 5000.0, doc="density", default=870.0)
    kinematic_viscosity: float = param("m^2/s", 0.0, 1e-2, lo_open=True, doc="kinematic viscosity", default=46e-6)
    critical_reynolds: float = param("1", 1.0, 1e5, doc="orifice laminar/turbulent transition Re", default=150.0)
    tank_pressure: float = param("Pa", 0.0, 1e7, lo_open=True,
                                 doc="tank pressure, absolute; also the ambient pressure on the rod face",
                                 default=101325.0)
    cavitation_pressure: float = param("Pa", 0.0, 1e6, lo_open=True,
                                       doc="chamber pressure floor, absolute (vapour/air release)", default=1.0e3)
    divergence_pressure: float = param("Pa", 1e5, 1e10, doc="a pressure above this stops the run as diverged",
                                       default=5.0e7)

    def check(self, where: str) -> None:
        if self.cavitation_pressure >= self.tank_pressure:
            raise InputError(f"{where}.cavitation_pressure",
                             f"got {self.cavitation_pressure:g}; allowed: (0, tank_pressure={self.tank_pressure:g}) Pa")

    def kernel_row(self) -> np.ndarray:
        row = np.zeros(FL_SIZE)
        row[FL_BETA], row[FL_PTANK], row[FL_PCAV] = self.bulk_modulus, self.tank_pressure, self.cavitation_pressure
        row[FL_PGUARD], row[FL_AIR], row[FL_NPOLY] = (self.divergence_pressure, self.air_fraction,
                                                      self.air_polytropic_index)
        return row

    def effective_bulk_modulus(self, p: float) -> float:
        """beta_e(p) [Pa] at absolute pressure p (module doc)."""
        return 1.0 / compliance(self.kernel_row(), p)[1]


@njit(cache=True, inline="always")
def compliance(fl, p: float) -> tuple[float, float]:
    """(G(p), dG/dp = 1 / beta_e(p)) of the fluid (module doc): G in Pa / Pa = 1, so V dG is a volume."""
    beta, alpha = fl[FL_BETA], fl[FL_AIR]
    if alpha == 0.0:
        return p / beta, 1.0 / beta
    n = fl[FL_NPOLY]
    r = (fl[FL_PTANK] / p) ** (1.0 / n)
    k = 1.0 / ((1.0 + alpha) * beta)
    return k * (p - alpha * beta * r), k * (1.0 + alpha * beta * r / (n * p))
