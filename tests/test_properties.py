"""Property-based tests (hypothesis) of the flow laws, the network's conservation and ledger, and the
scenario loader's round trip and ranges. Derandomized: the same examples every run, so CI is repeatable;
`BOOMSIM_PROPERTY_EXAMPLES` raises their number for a longer local hunt."""

import dataclasses
import math
import os
import tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from boomsim.errors import InputError
from boomsim.hydraulics.cylinder import Cylinder
from boomsim.hydraulics.fluid import Fluid, compliance
from boomsim.hydraulics.network import O_Q1, STATUS_OK, HydraulicNetwork
from boomsim.hydraulics.orifice import orifice_flow
from boomsim.hydraulics.supply import Supply
from boomsim.hydraulics.valve import CartridgeValve, cartridge_flow, command_opening
from boomsim.scenario import load_scenario, scenario_from_table

from conftest import SCENARIOS

N = int(os.environ.get("BOOMSIM_PROPERTY_EXAMPLES", "0"))
PROPERTY = settings(max_examples=N or 200, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
SLOW_PROPERTY = settings(PROPERTY, max_examples=N or 25)

pressures = st.floats(min_value=-4e7, max_value=4e7, allow_nan=False)
openings = st.floats(min_value=0.0, max_value=1.0)
gains = st.floats(min_value=1e-9, max_value=1e-5)
transitions = st.floats(min_value=1.0, max_value=1e6)


# ------------------------------------------------------------------------------------------ flow laws

@PROPERTY
@given(k=gains, x=openings, dp=pressures, p_tr=transitions)
def test_orifice_flow_is_odd_zero_at_rest_and_its_derivative_is_its_slope(k, x, dp, p_tr):
    q, dq = orifice_flow(k, x, dp, p_tr)
    q_minus, dq_minus = orifice_flow(k, x, -dp, p_tr)
    assert q_minus == -q and dq_minus == dq                       # odd in the drop, slope even
    assert orifice_flow(k, 0.0, dp, p_tr) == (0.0, 0.0)
    assert orifice_flow(k, x, 0.0, p_tr)[0] == 0.0
    assert q * dp >= 0.0 and dq >= 0.0                           # flows from high to low, never against
    if x > 1e-6 and abs(dp) > 1e-3:
        assert q != 0.0
    h = 1e-6 * max(abs(dp), p_tr)
    slope = (orifice_flow(k, x, dp + h, p_tr)[0] - orifice_flow(k, x, dp - h, p_tr)[0]) / (2 * h)
    assert dq == pytest.approx(slope, rel=1e-5, abs=1e-18)


@PROPERTY
@given(k=gains, x=openings, x2=openings, dp=st.floats(0.0, 4e7), dp2=st.floats(0.0, 4e7), p_tr=transitions)
def test_orifice_flow_is_monotone_in_opening_and_drop(k, x, x2, dp, dp2, p_tr):
    lo_x, hi_x = sorted((x, x2))
    lo_p, hi_p = sorted((dp, dp2))
    assert orifice_flow(k, lo_x, dp, p_tr)[0] <= orifice_flow(k, hi_x, dp, p_tr)[0]
    assert orifice_flow(k, x, lo_p, p_tr)[0] <= orifice_flow(k, x, hi_p, p_tr)[0]


@PROPERTY
@given(k=gains, x=st.floats(1e-3, 1.0), p_tr=transitions, side=st.sampled_from([-1.0, 1.0]))
def test_orifice_flow_is_continuous_across_the_laminar_turbulent_transition(k, x, p_tr, side):
    """No step where the law passes from laminar (q ~ dp) to turbulent (q ~ sqrt(dp)): within 1e-9 of the
    transition drop the flow moves by what its slope says."""
    dp = side * p_tr
    h = 1e-9 * p_tr
    q0, dq = orifice_flow(k, x, dp, p_tr)
    q1 = orifice_flow(k, x, dp + h, p_tr)[0]
    assert abs(q1 - q0) <= 2.0 * dq * h + 1e-30
    # the asymptotes: laminar far below, turbulent far above
    assert orifice_flow(k, x, 1e-4 * p_tr, p_tr)[0] == pytest.approx(k * x * 1e-4 * math.sqrt(p_tr), rel=1e-6)
    assert orifice_flow(k, x, 1e4 * p_tr, p_tr)[0] == pytest.approx(k * x * 100.0 * math.sqrt(p_tr), rel=1e-6)


VALVE_ROW = CartridgeValve(rated_flow=3e-4, rated_pressure_drop=1e6, deadband=0.5,
                           characteristic=(0.0, 0.1, 0.26, 0.46, 0.71, 1.0)).kernel_row(1e-3, 870.0, 4.6e-5, 100.0)


@PROPERTY
@given(x=openings, x2=openings, dp=pressures, u=st.floats(-20.0, 20.0), u2=st.floats(-20.0, 20.0))
def test_cartridge_flow_and_opening_are_monotone_and_odd(x, x2, dp, u, u2):
    """The cartridge's law with its opening-dependent laminar transition (eq. 4's f_vi): odd in the drop,
    zero shut, monotone in the opening; its command map monotone, 0 below the deadband, 1 at saturation."""
    q, dq = cartridge_flow(VALVE_ROW, x, dp)
    assert cartridge_flow(VALVE_ROW, x, -dp)[0] == -q and dq >= 0.0
    assert cartridge_flow(VALVE_ROW, 0.0, dp) == (0.0, 0.0)
    lo, hi = sorted((x, x2))
    assert abs(cartridge_flow(VALVE_ROW, lo, dp)[0]) <= abs(cartridge_flow(VALVE_ROW, hi, dp)[0])
    lo_u, hi_u = sorted((u, u2))
    assert command_opening(VALVE_ROW, lo_u) <= command_opening(VALVE_ROW, hi_u)
    assert command_opening(VALVE_ROW, min(u, 0.5)) == 0.0 and command_opening(VALVE_ROW, max(u, 10.0)) == 1.0


# ------------------------------------------------------------------------------------------ the network

def _node_slope(net, j, cp, fl_row, pt) -> float:
    """dt |d(residual)/dp| of chamber j (0 head, 1 rod) of a one-cylinder network [m^3/Pa]: compression plus
    the slopes of the three cartridges on it, the leakage and its port valves."""
    from boomsim.hydraulics.cylinder import port_valve_flow
    from boomsim.hydraulics.network import _cartridge_nodes
    dt = net.dt
    slope = net.vol[j] * compliance(fl_row, net.p[j])[1] / dt
    for c in range(5):
        a, b = _cartridge_nodes(c, 0, 1, 2)
        if j in (a, b):
            pb = pt if b < 0 else net.p[b]
            slope += abs(cartridge_flow(net.vlv[0, c], net.x_valve[0, c], net.p[a] - pb)[1])
    cyl = net.cylinders[0]
    slope += cyl.internal_leakage + cyl.external_leakage + port_valve_flow(cp, net.p[j], pt)[1]
    return dt * slope


@PROPERTY
@given(volts=st.lists(st.floats(0.0, 10.0), min_size=5, max_size=5), p1=st.floats(2e5, 9e6),
       p2=st.floats(2e5, 9e6), x=st.floats(0.02, 0.23), rate=st.floats(-0.2, 0.2),
       p_set=st.floats(3e6, 7e6), kind=st.sampled_from(["pressure_compensated", "load_sensing", "fixed_displacement"]),
       air=st.sampled_from([0.0, 0.005]), steps=st.integers(1, 20))
def test_each_chamber_conserves_volume_for_any_commands_and_state(volts, p1, p2, x, rate, p_set, kind, air, steps):
    """Eq. 2 in integral form, per chamber and per step, from any state under any commands: the net inflow
    (cartridges, leakage, port valves) equals the volume change plus the compression plus the void change.
    The Newton solve stops once its correction is under 1e-3 Pa (1e-12 of the volume for oil alone)."""
    from boomsim.hydraulics.cylinder import port_valve_flow
    fluid = Fluid(bulk_modulus=1e9, air_fraction=air)
    cyl = Cylinder(stroke=0.25, closed_length=0.5, internal_leakage=1e-13, external_leakage=1e-14)
    valve = CartridgeValve(rated_flow=3e-4, rated_pressure_drop=1e6, order=1, bandwidth=30.0)
    supply = Supply(kind=kind, pressure=p_set, max_flow=5e-4, relief_pressure=p_set + 6e5)
    net = HydraulicNetwork([cyl], [[valve] * 5], supply, fluid, 1e-3)
    length = 0.5 + x
    net.reset([length], [p1], [p2])
    pt, row, cp = fluid.tank_pressure, fluid.kernel_row(), cyl.kernel_row()
    u = np.array([volts])
    for _ in range(steps):
        length += rate * 1e-3
        p_old, v_old, void_old = net.p.copy(), net.vol.copy(), net.void.copy()
        assert net.step(np.array([length]), np.array([rate]), u) == STATUS_OK
        q = net.outputs[0, O_Q1:O_Q1 + 5]
        pa, pb = net.p[0], net.p[1]
        q_int = cyl.internal_leakage * (pa - pb)
        inflow = (q[1] - q[0] - q[2] - q_int - cyl.external_leakage * (pa - pt) - port_valve_flow(cp, pa, pt)[0],
                  q[2] + q[3] - q[4] + q_int - cyl.external_leakage * (pb - pt) - port_valve_flow(cp, pb, pt)[0])
        for j in (0, 1):
            d_g = compliance(row, net.p[j])[0] - compliance(row, p_old[j])[0]
            storage = (net.vol[j] - v_old[j]) + net.vol[j] * d_g - (net.void[j] - void_old[j])
            # Newton stops once its correction d is under 1e-3 Pa, unapplied: the residual left is about J d,
            # dt |J_jj| 1e-3 Pa (compression and every flow's slope at the node); ten times that bounds it where
            # a flow law bends within the last step (measured: 1.2 times). A leak of 1e-13 m^3/(s Pa) over
            # 1 MPa books 1e-10 m^3 a step, 1e7 times more.
            tol = 1e-2 * _node_slope(net, j, cp, row, pt) + 1e-15 * net.vol[j]     # 1e-2 Pa: ten times the stop
            assert abs(1e-3 * inflow[j] - storage) <= tol, j


@SLOW_PROPERTY
@given(points=st.lists(st.tuples(st.floats(0.0, 0.6), st.lists(st.floats(0.0, 10.0), min_size=5, max_size=5)),
                       min_size=1, max_size=4, unique_by=lambda p: p[0]),
       joint=st.sampled_from(["boom", "stick", "swing"]), supply=st.sampled_from(["pressure_compensated", "load_sensing"]),
       payload=st.floats(0.0, 45.36))
def test_the_energy_ledger_closes_for_random_scripted_commands(points, joint, supply, payload):
    """Any sequence of cartridge commands on any joint: supply energy = work + losses + stored change to
    1e-6 of the supply energy (the ledger books every step; hydraulics.network module doc)."""
    table = ", ".join(f"{{ t = {t!r}, volts = [{', '.join(repr(v) for v in vs)}] }}" for t, vs in sorted(points))
    s = load_scenario(SCENARIOS / "open_loop_boom_raise_lower.toml",
                      ["run.duration=0.8", f"plant.payload={payload!r}", f'hydraulics.supply.kind="{supply}"',
                       f"control.scripted={{ interpolation = \"hold\", {joint} = [{table}] }}"])
    from boomsim.cosim import Simulation
    r = Simulation(s).run()
    e = r.summary["energy"]
    assume(r.summary["status"] == "completed")
    assert abs(e["balance_residual"]) <= 1e-6, e


# ------------------------------------------------------------------------------------------ scenario files

def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return "{" + ", ".join(f'"{k}" = {_toml(v)}' for k, v in value.items()) + "}"


def write_scenario(raw: dict) -> str:
    return "\n".join(f'"{k}" = {_toml(v)}' for k, v in raw.items()) + "\n"


def _declared(prefix: str, cls) -> list[tuple[str, dict, type]]:
    """(key, metadata, type) of every numeric field `cls` declares, under the scenario key `prefix`."""
    import typing
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        typ = hints[f.name]
        if f.metadata.get("choices") or typ not in (float, int) or "unit" not in f.metadata:
            continue
        if f.metadata.get("lo") is None and f.metadata.get("hi") is None:
            continue
        out.append((f"{prefix}.{f.name}", dict(f.metadata), typ))
    return out


def _fields():
    from boomsim.hydraulics.spool import FourWaySpool
    from boomsim.scenario import ArmSetup, LinkChange, RunSettings, Sensors
    return (_declared("run", RunSettings) + _declared("sensors", Sensors) + _declared("plant", ArmSetup)
            + _declared("plant.links.stick", LinkChange)
            + _declared("hydraulics.fluid", Fluid) + _declared("hydraulics.supply", Supply)
            + _declared("hydraulics.cylinders.boom", Cylinder) + _declared("hydraulics.valves.v2", CartridgeValve)
            + _declared("hydraulics.spool", FourWaySpool))


FIELDS = _fields()
BASE = SCENARIOS / "paper_boom_50lb.toml"


def _inside(meta, typ):
    lo, hi = meta["lo"], meta["hi"]
    lo = -1e12 if lo is None else lo
    hi = 1e12 if hi is None else hi
    if typ is int:
        return st.integers(int(math.ceil(lo)) + meta["lo_open"], int(math.floor(hi)) - meta["hi_open"])
    return st.floats(lo, hi, exclude_min=meta["lo_open"], exclude_max=meta["hi_open"], allow_nan=False)


def _outside(meta, typ):
    if typ is int:
        return st.one_of([st.integers(max_value=meta["lo"] - 1 + meta["lo_open"]),
                          st.integers(min_value=meta["hi"] + 1 - meta["hi_open"])])
    choices = []
    if meta["lo"] is not None:
        below = st.floats(max_value=meta["lo"], exclude_max=not meta["lo_open"], allow_nan=False,
                          allow_infinity=False, min_value=-1e300)
        choices.append(below)
    if meta["hi"] is not None:
        above = st.floats(min_value=meta["hi"], exclude_min=not meta["hi_open"], allow_nan=False,
                          allow_infinity=False, max_value=1e300)
        choices.append(above)
    return st.one_of(choices)


def test_the_property_fields_cover_every_section():
    prefixes = {k.rsplit(".", 1)[0] for k, _, _ in FIELDS}
    assert len(FIELDS) > 60 and len(prefixes) == 9, prefixes


@SLOW_PROPERTY
@given(data=st.data())
def test_a_valid_scenario_survives_a_write_and_load_round_trip(data, tmp_path_factory):
    """Any scenario the loader accepts, written back out as TOML and loaded, is the same scenario."""
    from boomsim.scenario import read_toml, set_value
    raw = read_toml(BASE, "scenario")
    for key, meta, typ in data.draw(st.lists(st.sampled_from(FIELDS), max_size=4, unique_by=lambda f: f[0])):
        set_value(raw, key, data.draw(_inside(meta, typ), label=key), key)
    try:
        first = scenario_from_table(tomllib.loads(write_scenario(raw)), BASE)
    except InputError:
        assume(False)                                    # a cross-field check refused the draw: not valid
    folder = tmp_path_factory.mktemp("round")
    path = folder / "s.toml"
    path.write_text(write_scenario(raw))
    again = load_scenario(path)
    assert dataclasses.replace(again, source=BASE) == first


@PROPERTY
@given(data=st.data())
def test_a_value_outside_its_declared_range_is_refused_naming_the_field(data):
    key, meta, typ = data.draw(st.sampled_from(FIELDS), label="field")
    value = data.draw(_outside(meta, typ), label="value")
    with pytest.raises(InputError) as err:
        load_scenario(BASE, [f"{key}={_toml(value)}"])
    assert str(err.value).startswith(key), (key, value, str(err.value))
