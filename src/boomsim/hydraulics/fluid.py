"""Hydraulic fluid and reservoir properties shared by every component."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from boomsim.errors import InputError
from boomsim.params import param

FL_BETA, FL_PTANK, FL_PCAV, FL_PGUARD = range(4)
FL_SIZE = 4


@dataclass(frozen=True, kw_only=True)
class Fluid:
    """Oil and tank (pressures absolute). Defaults: ISO VG 46 mineral oil at 40 C, vented tank."""

    bulk_modulus: float = param("Pa", 1e6, 1e11, doc="effective bulk modulus beta_e (oil, hoses, air)",
                                default=1.0e9)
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
        return np.array([self.bulk_modulus, self.tank_pressure, self.cavitation_pressure, self.divergence_pressure])
