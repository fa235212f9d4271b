"""The controllers' own model of a proportional cartridge valve: what its datasheet says, nothing more.

The plant's cartridges (`boomsim.hydraulics.valve`) have second-order poppet dynamics, a laminar-turbulent
orifice law with the transition computed from the fluid, and whatever else a scenario gives them. A
controller designer has the datasheet: rated flow at a rated drop, command range and deadband, a frequency
response (bandwidth and damping). So the controllers model each cartridge as

    x_cmd = clip((u - u_db) / (u_max - u_db), 0, 1)          static command map with deadband     (eq. 4)
    tau x' = x_cmd - x                                      first-order opening lag, exact for the sample
    Q = K x dp / (dp^2 + DP_REG^2)^(1/4),  K = Q_rated / sqrt(dp_rated)                          (eq. 4)

with tau the lag of the datasheet's response (`equivalent_time_constant`) (the controller may shift u_db by an
identified amount, and the inverse map bend x_cmd into x = s + c (s^2 - s) with an identified shape c:
`controllers.hydraulic_estimator`, `flow_to_volts`), and the square-root orifice made
linear below DP_REG = 0.1 bar so that its inverse stays finite at a vanishing drop (a conditioning choice
of the controller, not a claim about laminar flow).

Row layout (VM_*) of one cartridge, built by `valve_row` from the nominal parameter record:
K [m^3/(s Pa^0.5)], DP_REG [Pa], u_db [V], u_max [V], a = exp(-T / tau) (the lag over one sample T).
"""

from __future__ import annotations

import math

from numba import njit

from boomsim.jit_cache import njit_one

DP_REG = 1.0e4                   # Pa: below this drop the model's flow is linear in dp
VM_K, VM_DPREG, VM_UDB, VM_UMAX, VM_LAG = range(5)
VM_SIZE = 5
IM_SIZE = VM_UMAX + 1            # an inverse-map row (`flow_to_volts`): the first four fields, no lag


def equivalent_time_constant(valve) -> float:
    """The first-order lag [s] with the nominal response's low-frequency phase: 2 zeta / w_n for a
    datasheet's second-order response (w_n = 2 pi bandwidth), 1 / w for a first-order one, 0 for none.

    Fitted to the response, not taken as 1 / (2 pi f_-3dB): that under-states a damped poppet's lag by a
    third (zeta = 0.8), and the identified bulk modulus then comes out 30 % low (520 against 750 MPa on
    the paper cycle, measured), which puts the force loop at hold into a limit cycle (227 W)."""
    order = getattr(valve, "order", 1)
    if order == 0:
        return 0.0
    w = 2.0 * math.pi * valve.bandwidth
    return 2.0 * valve.damping_ratio / w if order == 2 else 1.0 / w


def valve_row(valve, control_dt: float) -> tuple[float, ...]:
    """The VM_* row of a cartridge from its datasheet fields (rated_flow, rated_pressure_drop, deadband,
    command_max, bandwidth: attributes of the nominal parameter record) for the sampling period [s]."""
    k = valve.rated_flow / math.sqrt(valve.rated_pressure_drop)
    tau = equivalent_time_constant(valve)
    return (k, DP_REG, float(valve.deadband), float(valve.command_max),
            math.exp(-control_dt / tau) if tau > 0.0 else 0.0)


def spool_edge_rows(spool, control_dt: float) -> list[tuple[float, ...]]:
    """The VM_* rows of a four-way spool's metering edges, in the places of the cartridges they replace
    (1 A->T, 2 P->A, 4 P->B, 5 B->T; 3 none), from its datasheet (rated_flow per edge, rated_pressure_drop,
    rod_side_ratio, bandwidth): each edge is modelled as a cartridge "commanded" by its opening, u_db = 0,
    u_max = 1, with the spool's lag. The spool command itself is `spool_volts`."""
    k = spool.rated_flow / math.sqrt(spool.rated_pressure_drop)
    tau = equivalent_time_constant(spool)
    lag = math.exp(-control_dt / tau) if tau > 0.0 else 0.0
    a, b = (k, DP_REG, 0.0, 1.0, lag), (k * spool.rod_side_ratio, DP_REG, 0.0, 1.0, lag)
    return [a, a, (0.0, DP_REG, 0.0, 1.0, lag), b, b]


@njit(cache=True, inline="always")
def spool_volts(opening, positive, overlap, deadband, command_max):
    """The signed spool command [V] that opens the edges of one direction (positive: P->A and B->T) to
    `opening` (0-1) on the datasheet's spool: past its deadband and, when it is overlapped, past the
    overlap (the amplifier's jump); an underlapped spool is commanded from centre."""
    o = max(overlap, 0.0)
    s = o + opening * (1.0 - o)
    v = deadband + s * (command_max - deadband)
    return v if positive else -v


@njit(cache=True)
def model_flow(row, opening, dp):
    """Modelled flow [m^3/s] through a cartridge at `opening` (0-1) and drop dp [Pa] (module doc)."""
    kx = row[VM_K] * opening
    if kx == 0.0:
        return 0.0
    return kx * dp / math.sqrt(math.sqrt(dp * dp + row[VM_DPREG] * row[VM_DPREG]))


@njit(cache=True, inline="always")
def shaped_opening(s, shape):
    """The opening at command fraction s (0-1) on the curve x = s + c (s^2 - s) of shape c (0: linear);
    `flow_to_volts` inverts it."""
    return s + shape * (s * s - s)


@njit(cache=True)
def opening_command(row, volts, db_shift=0.0):
    """Static map x_cmd(u) with deadband (the datasheet's plus `db_shift` [V]) and saturation."""
    u_db = row[VM_UDB] + db_shift
    x = (volts - u_db) / (row[VM_UMAX] - u_db)
    return min(max(x, 0.0), 1.0)


@njit(cache=True)
def opening_lag(row, volts, x, db_shift=0.0):
    """The modelled opening one sample later, the command `volts` held over the sample."""
    x_cmd = opening_command(row, volts, db_shift)
    return x_cmd + row[VM_LAG] * (x - x_cmd)


@njit(cache=True)
def opening_command_slope_db(row, volts, db_shift=0.0):
    """d x_cmd / d u_db [1/V] of `opening_command`: -(u_max - u) / (u_max - u_db)^2 on the open range, else 0."""
    u_db = row[VM_UDB] + db_shift
    if volts <= u_db or volts >= row[VM_UMAX]:
        return 0.0
    span = row[VM_UMAX] - u_db
    return -(row[VM_UMAX] - volts) / (span * span)


@njit(cache=True, inline="always")
def inverse_row(rows, c):
    """Cartridge c's row (IM_SIZE wide) of a valve block's inverse-map rows, flattened (nominal.inverse_map_rows)."""
    return rows[IM_SIZE * c:IM_SIZE * (c + 1)]


# one signature (`shape` has no default: a call that left it out compiled a second one)
@njit_one("float64(float64[::1], float64, float64, float64, float64)")
def flow_to_volts(row, flow, dp, flow_deadzone, shape):
    """Pressure-compensated inverse of the model: flow [m^3/s] at drop dp [Pa] -> command [V].

    `shape` c bends the command map into x = s + c (s^2 - s) (s the command fraction past the deadband; 0:
    the datasheet's linear map; the identified curve, controllers.hydraulic_estimator), inverted exactly.
    Flows below `flow_deadzone` give 0 V: lifting them over the valve deadband would turn sensor noise into
    alternating openings of opposite cartridges (a limit cycle that costs pump energy while holding)."""
    if flow <= flow_deadzone or dp <= 0.0:
        return 0.0
    x = flow * math.sqrt(math.sqrt(dp * dp + row[VM_DPREG] * row[VM_DPREG])) / (row[VM_K] * dp)
    if x >= 1.0:
        return row[VM_UMAX]
    if shape > 0.0:             # root of c s^2 + (1 - c) s - x = 0 in [0, 1]
        b = 1.0 - shape
        x = 2.0 * x / (b + math.sqrt(b * b + 4.0 * shape * x))
    return row[VM_UDB] + x * (row[VM_UMAX] - row[VM_UDB])
