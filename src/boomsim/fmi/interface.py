"""The names, units and descriptions of boomsim's FMI variables (the package doc lists them): the plant's
own here, those a controller sees in `controllers.fmi_names`.

Units are the `param()` declarations' and the signal columns' own (`m^3/s` written `m3/s`, as Modelica and
the FMI examples write units); each one an FMU uses is declared in its modelDescription.xml's
UnitDefinitions with its SI base-unit exponents.
"""

from __future__ import annotations

import dataclasses


#: SI base-unit exponents (kg, m, s, A, rad) of every unit an FMU of boomsim's declares
BASE_UNITS: dict[str, dict[str, int]] = {
    "s": {"s": 1}, "Hz": {"s": -1}, "kg": {"kg": 1}, "m": {"m": 1}, "m/s": {"m": 1, "s": -1},
    "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1}, "rad/s2": {"rad": 1, "s": -2},
    "N": {"kg": 1, "m": 1, "s": -2}, "Pa": {"kg": 1, "m": -1, "s": -2}, "m3": {"m": 3},
    "m3/s": {"m": 3, "s": -1}, "W": {"kg": 1, "m": 2, "s": -3}, "J": {"kg": 1, "m": 2, "s": -2},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1}, "kg/m3": {"kg": 1, "m": -3}, "m2/s": {"m": 2, "s": -1},
}

#: a signal column's unit, by the suffix its name ends in (CYLINDER_SIGNALS, SUPPLY_SIGNALS)
_SUFFIX_UNITS = (("_rad_s2", "rad/s2"), ("_rad_s", "rad/s"), ("_rad", "rad"), ("_m3_s", "m3/s"), ("_m3", "m3"),
                 ("_m_s", "m/s"), ("_m", "m"), ("_N", "N"), ("_Pa", "Pa"), ("_W", "W"), ("_J", "J"), ("_V", "V"))


def fmi_unit(unit: str | None) -> str | None:
    """A declaration's unit as an FMU writes it ("m^3/s" -> "m3/s"); None for a pure number ("1", "")."""
    if not unit or unit == "1":
        return None
    return unit.replace("^", "")


def column_unit(column: str) -> str | None:
    for suffix, unit in _SUFFIX_UNITS:
        if column.endswith(suffix):
            return unit
    return None                     # openings (x_v1 ...): fractions


def signal_variables(cylinders) -> list[tuple[str, str | None, str, int]]:
    """(name, unit, description, column index in a signal row) of the plant's true state and energy ledger:
    the signals.parquet columns but time and the commands (those are the FMU's inputs)."""
    from boomsim.cosim import CYLINDER_SIGNALS, SUPPLY_SIGNALS

    out, k = [], 1
    for c in cylinders:
        for s, doc in CYLINDER_SIGNALS:
            if not s.startswith("u_v"):
                out.append((f"signals.{c}.{s}", column_unit(s), f"{c}: {doc} (true)", k))
            k += 1
    for s, doc in SUPPLY_SIGNALS:
        out.append((f"signals.{s}", column_unit(s), f"{doc} (true)", k))
        k += 1
    return out


def _plant_parameters():
    from boomsim.hydraulics.fluid import Fluid
    from boomsim.hydraulics.supply import Supply
    from boomsim.scenario import ArmSetup, RunSettings, Sensors

    def field(cls, name):
        return next(f for f in dataclasses.fields(cls) if f.name == name)

    return (
        ("plant.payload", field(ArmSetup, "payload"), lambda s: s.arm.payload),
        ("hydraulics.fluid.bulk_modulus", field(Fluid, "bulk_modulus"), lambda s: s.hydraulics.fluid.bulk_modulus),
        ("hydraulics.fluid.air_fraction", field(Fluid, "air_fraction"), lambda s: s.hydraulics.fluid.air_fraction),
        ("hydraulics.supply.pressure", field(Supply, "pressure"), lambda s: s.hydraulics.supply.pressure),
        ("hydraulics.supply.max_flow", field(Supply, "max_flow"), lambda s: s.hydraulics.supply.max_flow),
        ("hydraulics.supply.relief_pressure", field(Supply, "relief_pressure"),
         lambda s: s.hydraulics.supply.relief_pressure),
        ("sensors.angle_noise", field(Sensors, "angle_noise"), lambda s: s.sensors.angle_noise),
        ("sensors.pressure_noise", field(Sensors, "pressure_noise"), lambda s: s.sensors.pressure_noise),
        ("run.seed", field(RunSettings, "seed"), lambda s: s.run.seed),
    )


def plant_parameters(scenario) -> list[dict]:
    """The plant FMU's parameters: the scenario's main physical quantities, by the dotted keys `--set` takes,
    with the declarations' units, ranges and descriptions, started at the scenario's values."""
    out = []
    for key, f, value_of in _plant_parameters():
        meta = f.metadata
        out.append(dict(name=key, unit=fmi_unit(meta.get("unit")), description=meta["doc"],
                        start=value_of(scenario), min=meta.get("lo"), max=meta.get("hi"),
                        integer=f.type in (int, "int")))
    return out
