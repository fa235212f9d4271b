"""The names of a controller's FMI variables (`controllers.fmu`), shared with the exported plant FMU
(`boomsim.fmi`) so that the two connect by name: the readings, the commands and the reference."""

from __future__ import annotations

import re


def sensor_variables(cylinders) -> list[tuple[str, str, str]]:
    """(name, unit, description) of what the rig's computer reads, in the SensorReadings order."""
    out = [(f"sensors.{c}.q_rad", "rad", f"{c} encoder angle, with the scenario's sensor model") for c in cylinders]
    out += [(f"sensors.{c}.p_head_Pa", "Pa", f"{c} head pressure transducer, absolute") for c in cylinders]
    out += [(f"sensors.{c}.p_rod_Pa", "Pa", f"{c} rod-end pressure transducer, absolute") for c in cylinders]
    return out + [("sensors.supply.p_Pa", "Pa", "supply pressure transducer, absolute")]


def command_variables(active, valve_block: str) -> list[tuple[str, str, str]]:
    """(name, unit, description) of the valve commands of the active joints (row-major, as the plant's
    (N, 5) command array: five cartridges, or a spool's signed command)."""
    if valve_block == "four_way_spool":
        return [(f"{c}.u_spool_V", "V", f"{c} four-way spool command, signed (> 0: P->A, B->T)") for c in active]
    names = ("head -> tank", "supply -> head", "head <-> rod", "supply -> rod", "rod -> tank")
    return [(f"{c}.u_v{k + 1}_V", "V", f"{c} cartridge {k + 1} ({names[k]}) command") for c in active for k in range(5)]


def reference_variables(active) -> list[tuple[str, str, str]]:
    """(name, unit, description) of the reference a controller FMU may take, per active joint."""
    out = []
    for c in active:
        out += [(f"reference.{c}.q_rad", "rad", f"{c} reference angle (the scenario's [task])"),
                (f"reference.{c}.qd_rad_s", "rad/s", f"{c} reference rate"),
                (f"reference.{c}.qdd_rad_s2", "rad/s2", f"{c} reference acceleration")]
    return out


_COMMAND = re.compile(r"^(?P<joint>[A-Za-z_]\w*)\.u_(?:v(?P<valve>[1-5])|(?P<spool>spool))_V$")


def parse_command(name: str):
    """(joint, valve column 0-4 or "spool") of a command variable's name, or None."""
    m = _COMMAND.match(name)
    if m is None:
        return None
    return m["joint"], "spool" if m["spool"] else int(m["valve"]) - 1
