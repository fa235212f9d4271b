"""Supply: pump, relief valve and supply line, shared by all cylinders.

The supply line is a capacitive node (volume `volume`, pressure p_s). Into it the pump delivers

    ideal:                p_s is held at `pressure` whatever the flow (a test source; no node equation)
    fixed_displacement:   Q_pump = Q_max; the relief valve sets the pressure
    pressure_compensated: Q_pump = Q_max * clip((p_set - p_s) / band, 0, 1)     (constant-pressure pump)
    load_sensing:         the same law with p_set = max(p_standby, p_LS + margin), p_LS being the highest
                          chamber pressure fed from the supply (through valve 2 or 4) at the previous step

and the relief valve returns Q_relief = K_r * max(p_s - p_crack, 0) to tank, K_r = Q_max / override, so the
relief passes the whole pump flow `override` above cracking. One supply feeds all three programmable valves,
so a large demand on one cylinder lowers p_s for the others once the pump reaches Q_max.

The pump's outlet has a check valve: Q_pump is never negative, whatever p_s. Oil pushed back into the line
(a chamber squeezed through valve 2 or 4) cannot run back through the pump; it raises p_s until the relief
opens.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from boomsim.errors import InputError
from boomsim.layout import Layout
from boomsim.params import param

SUPPLY_KINDS = ("ideal", "fixed_displacement", "pressure_compensated", "load_sensing")
KIND_IDEAL, KIND_FIXED, KIND_PC, KIND_LS = range(4)

#: the supply's row in the kernel parameter array (boomsim.layout: SP_<NAME> offsets, SP_SIZE)
SUPPLY_ROW = Layout("SP_", [
    ("kind", 1, "1", "KIND_IDEAL, KIND_FIXED, KIND_PC or KIND_LS"), ("pset", 1, "Pa", "set pressure"),
    ("band", 1, "Pa", "compensator band"), ("qmax", 1, "m^3/s", "pump's largest flow"),
    ("vol", 1, "m^3", "supply line volume"), ("pcrack", 1, "Pa", "relief cracking pressure"),
    ("krelief", 1, "m^3/(s Pa)", "relief gain"), ("lsmargin", 1, "Pa", "load-sensing margin"),
    ("lsstandby", 1, "Pa", "load-sensing standby pressure"),
])
globals().update(SUPPLY_ROW.constants())


@dataclass(frozen=True, kw_only=True)
class Supply:
    """Pump + relief + supply line (module doc). Pressures absolute."""

    kind: str = param("", doc="pump type", choices=SUPPLY_KINDS, default="pressure_compensated")
    pressure: float = param("Pa", 0.0, 1e8, lo_open=True, doc="no-flow (compensator) or source pressure, absolute")
    max_flow: float = param("m^3/s", 0.0, 1.0, lo_open=True, doc="pump flow limit", default=1.0)
    regulation_band: float = param("Pa", 0.0, 1e7, lo_open=True, doc="pressure fall from no flow to full flow",
                                   default=2.0e5)
    volume: float = param("m^3", 0.0, 1.0, lo_open=True, doc="supply line and pump outlet volume", default=5.7e-4)
    relief_pressure: float = param("Pa", 0.0, 1e8, lo_open=True, doc="relief cracking pressure, absolute",
                                   default=1e8 - 1.0)
    relief_override: float = param("Pa", 0.0, 1e7, lo_open=True, doc="rise over cracking that passes max_flow",
                                   default=5.0e5)
    ls_margin: float = param("Pa", 0.0, 1e7, doc="load-sensing margin over the highest working pressure",
                             default=5.0e5)
    ls_standby: float = param("Pa", 0.0, 1e8, doc="load-sensing stand-by pressure, absolute", default=1.5e6)

    def check(self, where: str) -> None:
        if self.kind != "ideal" and self.relief_pressure <= self.pressure and self.kind != "fixed_displacement":
            raise InputError(f"{where}.relief_pressure",
                             f"got {self.relief_pressure:g}; allowed: above supply.pressure={self.pressure:g} Pa")

    def kernel_row(self) -> np.ndarray:
        row = np.zeros(SP_SIZE)
        row[SP_KIND] = SUPPLY_KINDS.index(self.kind)
        row[SP_PSET], row[SP_BAND], row[SP_QMAX], row[SP_VOL] = (self.pressure, self.regulation_band,
                                                                  self.max_flow, self.volume)
        row[SP_PCRACK], row[SP_KRELIEF] = self.relief_pressure, self.max_flow / self.relief_override
        row[SP_LSMARGIN], row[SP_LSSTANDBY] = self.ls_margin, self.ls_standby
        return row


@njit(cache=True, inline="always")
def pump_flow(sp, p_supply: float, p_ls: float) -> tuple[float, float]:
    """Pump flow [m^3/s] into the supply line and d(flow)/d(p_supply); p_ls is the load-sensing signal [Pa]."""
    kind = int(sp[SP_KIND])
    qmax = sp[SP_QMAX]
    if kind == KIND_FIXED:
        return qmax, 0.0
    p_set = sp[SP_PSET]
    if kind == KIND_LS:
        p_set = max(sp[SP_LSSTANDBY], p_ls + sp[SP_LSMARGIN])
    s = (p_set - p_supply) / sp[SP_BAND]
    if s <= 0.0:
        return 0.0, 0.0
    if s >= 1.0:
        return qmax, 0.0
    return qmax * s, -qmax / sp[SP_BAND]


@njit(cache=True, inline="always")
def relief_flow(sp, p_supply: float) -> tuple[float, float]:
    """Relief flow [m^3/s] from the supply line to tank and its derivative d(flow)/d(p_supply)."""
    over = p_supply - sp[SP_PCRACK]
    if over <= 0.0:
        return 0.0, 0.0
    return sp[SP_KRELIEF] * over, sp[SP_KRELIEF]
