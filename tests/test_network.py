"""The hydraulic network step alone, with prescribed strokes (no MuJoCo): conservation, relief, pump."""

import math

import numpy as np
import pytest

from boomsim.hydraulics.cylinder import Cylinder
from boomsim.hydraulics.fluid import Fluid
from boomsim.hydraulics.network import OS_PS, O_Q1, STATUS_OK, HydraulicNetwork
from boomsim.hydraulics.supply import Supply
from boomsim.hydraulics.valve import CartridgeValve

DT = 1e-3
FLUID = Fluid(bulk_modulus=1e9)


def _network(supply, leak=0.0, n=1):
    cyl = Cylinder(stroke=0.25, closed_length=0.5, internal_leakage=leak, external_leakage=leak / 10)
    valve = CartridgeValve(rated_flow=3e-4, rated_pressure_drop=1e6, order=1, bandwidth=30.0)
    net = HydraulicNetwork([cyl] * n, [[valve] * 5] * n, supply, FLUID, DT)
    net.reset([0.6] * n, [2e6] * n, [1e6] * n)
    return net, cyl


@pytest.mark.parametrize("air, amplitude, p0", [(0.0, 0.05, 2e6), (0.01, 0.005, 5e5)])
def test_flow_in_equals_volume_change_plus_compression_every_step(air, amplitude, p0):
    """Eq. 2 in integral form, per chamber and per step: dt Q_in = dV + V dG - dvoid (to rounding), G = p / beta
    for oil, the air law's antiderivative of 1 / beta_e with entrained air (then through pressures from a few
    bar to the supply's, where the air matters)."""
    from boomsim.hydraulics.fluid import compliance
    fluid = Fluid(bulk_modulus=1e9, air_fraction=air)
    cyl = Cylinder(stroke=0.25, closed_length=0.5, internal_leakage=1e-13, external_leakage=1e-14)
    valve = CartridgeValve(rated_flow=3e-4, rated_pressure_drop=1e6, order=1, bandwidth=30.0)
    supply = Supply(kind="pressure_compensated", pressure=7e6, max_flow=5e-4, relief_pressure=7.6e6)
    net = HydraulicNetwork([cyl], [[valve] * 5], supply, fluid, DT)
    net.reset([0.6], [p0], [p0 / 2])
    pt, row = fluid.tank_pressure, fluid.kernel_row()
    worst, lowest = 0.0, np.inf
    for k in range(2000):
        t = k * DT
        length = 0.6 + amplitude * math.sin(2 * math.pi * 1.5 * t)
        rate = amplitude * 2 * math.pi * 1.5 * math.cos(2 * math.pi * 1.5 * t)
        volts = np.array([[3.0 * (t > 1.0), 6.0 * (t < 1.0), 2.0, 5.0 * (t > 1.0), 6.0 * (t < 1.0)]])
        p_old, v_old, void_old = net.p.copy(), net.vol.copy(), net.void.copy()
        assert net.step(np.array([length]), np.array([rate]), volts) == STATUS_OK
        q = net.outputs[0, O_Q1:O_Q1 + 5]
        p1, p2 = net.p[0], net.p[1]
        q_int = cyl.internal_leakage * (p1 - p2)
        q_in_head = q[1] - q[0] - q[2] - q_int - cyl.external_leakage * (p1 - pt)
        q_in_rod = q[2] + q[3] - q[4] + q_int - cyl.external_leakage * (p2 - pt)
        for j, q_in in ((0, q_in_head), (1, q_in_rod)):
            d_g = compliance(row, net.p[j])[0] - compliance(row, p_old[j])[0]
            storage = (net.vol[j] - v_old[j]) + net.vol[j] * d_g - (net.void[j] - void_old[j])
            worst = max(worst, abs(DT * q_in - storage) / net.vol[j])
            lowest = min(lowest, net.p[j])
    assert worst < 1e-9, worst        # Newton stops at 1e-3 Pa: 1e-12 of volume; rounding far below
    if air:
        assert lowest < 1e6


def test_relief_caps_supply_pressure():
    """Fixed pump into shut valves: all of Q_max goes over the relief, p_s = p_crack + override."""
    supply = Supply(kind="fixed_displacement", pressure=7e6, max_flow=5e-4, relief_pressure=7.6e6,
                    relief_override=4e5)
    net, _ = _network(supply)
    for _ in range(3000):
        net.step(np.array([0.6]), np.array([0.0]), np.zeros((1, 5)))
    assert net.outputs[1, OS_PS] == pytest.approx(7.6e6 + 4e5, rel=1e-9)


def test_shared_supply_sags_when_demand_exceeds_pump_flow():
    """Three cylinders on one supply: a demand above Q_max pulls p_s down for all of them."""
    # 4 V on valves 2 and 1 in series passes ~2.3e-4 m^3/s at 7 MPa: one cylinder fits under Q_max, three do not
    supply = Supply(kind="pressure_compensated", pressure=7e6, max_flow=5e-4, relief_pressure=7.6e6)
    net, _ = _network(supply, n=3)
    lengths, rates = np.full(3, 0.6), np.zeros(3)
    one = np.zeros((3, 5))
    one[0, 1] = one[0, 0] = 4.0                # one cylinder: supply -> head -> tank
    for _ in range(300):
        net.step(lengths, rates, one)
    p_one = net.outputs[3, OS_PS]
    everyone = np.zeros((3, 5))
    everyone[:, 1] = everyone[:, 0] = 4.0
    for _ in range(300):
        net.step(lengths, rates, everyone)
    p_all = net.outputs[3, OS_PS]
    assert p_one > 6.8e6                  # within the compensator band
    assert p_all < p_one - 1e6            # the pump saturated: everyone sees the lower supply pressure


def test_the_kernels_rows_are_declared_and_their_doc_is_current():
    """Issue 9: every parameter row, accumulator and output array of the hydraulic kernel is generated from
    one declaration (boomsim.layout): contiguous offsets, the supply's rows inside the cylinders' width,
    every kernel_row filled by name, and src/boomsim/hydraulics/KERNEL_LAYOUT.md current."""
    from pathlib import Path
    from boomsim.hydraulics import network
    from boomsim.hydraulics.cylinder import CYLINDER_ROW
    from boomsim.hydraulics.fluid import FLUID_ROW
    from boomsim.hydraulics.supply import SUPPLY_ROW
    from boomsim.hydraulics.valve import VALVE_ROW
    doc = Path(network.__file__).with_name("KERNEL_LAYOUT.md")
    assert doc.read_text() == network.layout_doc()
    for layout in (VALVE_ROW, CYLINDER_ROW, FLUID_ROW, SUPPLY_ROW, network.ENERGY, network.SUPPLY_ENERGY,
                   network.OUTPUT, network.SUPPLY_OUTPUT):
        offsets = [f.offset for f in layout.fields]
        assert offsets == list(np.cumsum([0] + [f.size for f in layout.fields[:-1]])), layout.prefix
        assert all(f.unit for f in layout.fields), layout.prefix
    assert network.ES_SIZE <= network.E_SIZE and network.OS_SIZE <= network.O_SIZE
    fluid = Fluid(bulk_modulus=8e8, air_fraction=0.01)
    row = fluid.kernel_row()
    assert row.shape == (FLUID_ROW.size,) and row[FLUID_ROW["beta"]] == 8e8 and row[FLUID_ROW["air"]] == 0.01


@pytest.mark.parametrize("feed", ["v4", "v2"])
def test_load_sensing_prices_the_supply_flow_at_the_chamber_it_feeds(feed):
    """The load-sensing line reads the chamber the supply feeds: the rod end while only valve 4 feeds it
    (retracting), the head while only valve 2 does (extending); each step books (p_LS + margin - p_t) Q dt."""
    from boomsim.hydraulics.network import ES_LS, OS_PLS, OS_QSUPPLY
    supply = Supply(kind="pressure_compensated", pressure=7e6, max_flow=5e-4, relief_pressure=7.6e6)
    net, cyl = _network(supply)
    pt = FLUID.tank_pressure
    volts = np.zeros((1, 5))
    fed, drained = (1, 0) if feed == "v4" else (0, 1)          # node of the fed and the drained chamber
    volts[0, [3, 0] if feed == "v4" else [1, 4]] = 6.0         # supply -> fed chamber, other chamber -> tank
    rate = -0.03 if feed == "v4" else 0.03
    length = 0.6
    for k in range(400):
        length += rate * DT
        e_before = net.energy[1, ES_LS]
        net.step(np.array([length]), np.array([rate]), volts)
        q_supply, p_ls = net.outputs[1, OS_QSUPPLY], net.outputs[1, OS_PLS]
        if k > 50:
            assert q_supply > 1e-5
            assert p_ls == pytest.approx(net.p[fed], rel=1e-12)
            assert net.p[fed] > net.p[drained] + 5e5
            assert net.energy[1, ES_LS] - e_before == pytest.approx(
                (net.p[fed] + supply.ls_margin - pt) * q_supply * DT, rel=1e-12)
