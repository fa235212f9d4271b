"""The four-way spool valve block (src/boomsim/hydraulics/spool.py) on its own, then in the network and under
the baselines: linked edges, overlap and underlap, dynamics, the orifice law, null pressures, a load held."""

import math

import numpy as np
import pytest

from boomsim.cosim import Simulation
from boomsim.hydraulics.cylinder import Cylinder
from boomsim.hydraulics.fluid import Fluid
from boomsim.hydraulics.network import O_Q1, O_QHEAD, O_QROD, STATUS_OK, HydraulicNetwork
from boomsim.hydraulics.orifice import orifice_flow
from boomsim.hydraulics.spool import SS_SIZE, SS_X, FourWaySpool, spool_step
from boomsim.hydraulics.supply import Supply
from boomsim.hydraulics.valve import V1, V2, V3, V4, V5, VP_PTR, CartridgeValve
from boomsim.scenario import load_scenario
from tests.conftest import SCENARIOS

DT = 1e-3
FLUID = Fluid(bulk_modulus=1e9)
SUPPLY = Supply(kind="ideal", pressure=7e6)


def _spool(**kw):
    return FourWaySpool(**{"rated_flow": 3.3e-4, "rated_pressure_drop": 1e6, **kw})


def _openings(spool, volts, steps=1):
    row, st, xv = spool.kernel_row(DT), np.zeros(SS_SIZE), np.zeros(5)
    for _ in range(steps):
        spool_step(row, volts, st, xv)
    return st, xv


@pytest.mark.parametrize("overlap", [0.0, 0.1])
def test_edges_are_linked_and_open_past_the_overlap(overlap):
    """One position opens P->A with B->T (or P->B with A->T) by (s - o) / (1 - o); the cross port never."""
    spool = _spool(order=0, overlap=overlap, deadband=0.5)
    for volts in (-10.0, -6.0, -1.0, 0.0, 0.7, 3.0, 10.0):
        _, xv = _openings(spool, volts)
        s = math.copysign(max(abs(volts) - 0.5, 0.0) / 9.5, volts)
        a_plus = min(max((s - overlap) / (1 - overlap), 0.0), 1.0)
        a_minus = min(max((-s - overlap) / (1 - overlap), 0.0), 1.0)
        assert xv[V2] == pytest.approx(a_plus) and xv[V5] == pytest.approx(a_plus)
        assert xv[V4] == pytest.approx(a_minus) and xv[V1] == pytest.approx(a_minus)
        assert xv[V3] == 0.0
        assert min(xv[V2], xv[V4]) == 0.0           # never both directions with overlap >= 0
    _, xv = _openings(spool, 0.5 + 9.5 * overlap * 0.99)
    assert xv.max() == 0.0                           # inside the overlap: sealed


def test_underlap_leaves_every_edge_open_at_centre():
    _, xv = _openings(_spool(order=0, overlap=-0.05), 0.0)
    assert xv[[V1, V2, V4, V5]] == pytest.approx([0.05 / 1.05] * 4)


def test_spool_dynamics_are_the_datasheet_second_order_response():
    """A step to 50 % stroke: the position follows the exact step response of the second-order spool, the same
    discretisation the cartridges use (and stops at the end of travel)."""
    spool = _spool(order=2, bandwidth=25.0, damping_ratio=0.8)
    w, z = 2 * math.pi * 25.0, 0.8
    wd = w * math.sqrt(1 - z * z)
    for steps in (5, 10, 20, 60):
        st, _ = _openings(spool, 5.0, steps)
        t = steps * DT
        step = 1 - math.exp(-z * w * t) * (math.cos(wd * t) + z / math.sqrt(1 - z * z) * math.sin(wd * t))
        assert st[SS_X] == pytest.approx(0.5 * step, rel=1e-9, abs=1e-12)
    st, _ = _openings(_spool(order=2, damping_ratio=0.2), 10.0, 40)
    assert st[SS_X] <= 1.0


def _cylinder_network(spool, p_head=2e6, p_rod=2e6):
    cyl = Cylinder(stroke=0.25, closed_length=0.5, internal_leakage=0.0, external_leakage=0.0)
    valve = CartridgeValve(rated_flow=3e-4, rated_pressure_drop=1e6)
    net = HydraulicNetwork([cyl], [[valve] * 5], SUPPLY, FLUID, DT, spools=[spool])
    net.reset([0.6], [p_head], [p_rod])
    return net, cyl


def test_edge_flows_are_the_orifice_equation_at_the_edge_opening():
    """Cylinder moving at a constant rate, spool at a fixed position: each edge passes the orifice law at its
    own opening and drop, and eq. 3 adds them up into the chambers."""
    spool = _spool(order=0, overlap=0.05, rod_side_ratio=0.5)
    net, _ = _cylinder_network(spool)
    row = spool.edge_rows(FLUID.density, FLUID.kinematic_viscosity, FLUID.critical_reynolds)
    volts = np.array([[4.0, 0.0, 0.0, 0.0, 0.0]])
    for k in range(200):
        assert net.step(np.array([0.6 + 0.01 * k * DT]), np.array([0.01]), volts) == STATUS_OK
    a = (0.4 - 0.05) / 0.95
    p1, p2, ps, pt = net.p[0], net.p[1], SUPPLY.pressure, FLUID.tank_pressure
    q = net.outputs[0, O_Q1:O_Q1 + 5]
    k_a, k_b = 3.3e-4 / 1e3, 0.5 * 3.3e-4 / 1e3
    assert q[V2] == pytest.approx(orifice_flow(k_a, a, ps - p1, row[V2][VP_PTR] / a)[0], rel=1e-12)
    assert q[V5] == pytest.approx(orifice_flow(k_b, a, p2 - pt, row[V5][VP_PTR] / a)[0], rel=1e-12)
    assert q[V1] == q[V3] == q[V4] == 0.0
    assert net.outputs[0, O_QHEAD] == pytest.approx(q[V2]) and net.outputs[0, O_QROD] == pytest.approx(q[V5])
    # steady: the head takes A1 v, the rod end gives A2 v (to the compressibility of a settled pressure)
    cyl = net.cylinders[0]
    assert q[V2] == pytest.approx(cyl.head_area * 0.01, rel=1e-3)
    assert q[V5] == pytest.approx(cyl.rod_area * 0.01, rel=1e-3)


def test_underlapped_spool_at_centre_holds_both_chambers_at_half_supply():
    """The null pressure of a symmetric underlapped (or critically centred) four-way valve: at centre each
    chamber sits between equal P->X and X->T orifices, so p = (p_s + p_t) / 2 (turbulent law)."""
    net, _ = _cylinder_network(_spool(order=0, overlap=-0.03), p_head=1e6, p_rod=5e6)
    for _ in range(3000):
        assert net.step(np.array([0.6]), np.array([0.0]), np.zeros((1, 5))) == STATUS_OK
    half = 0.5 * (SUPPLY.pressure + FLUID.tank_pressure)
    assert net.p[0] == pytest.approx(half, rel=1e-6) and net.p[1] == pytest.approx(half, rel=1e-6)


def test_overlapped_spool_at_centre_holds_the_load():
    """Centred inside the overlap every edge is sealed: a loaded, leak-free cylinder keeps its pressures."""
    net, _ = _cylinder_network(_spool(overlap=0.05), p_head=4e6, p_rod=1e6)
    for _ in range(2000):
        assert net.step(np.array([0.6]), np.array([0.0]), np.array([[0.3, 0.0, 0.0, 0.0, 0.0]])) == STATUS_OK
    assert net.p[0] == 4e6 and net.p[1] == 1e6


def test_the_baselines_drive_the_spool_and_the_arc_refuses_it():
    """4way-arc and pid run on the model's four-way spool by default (one signed command, edges linked, no
    cross port); the energy books close on it; pv-arc cannot drive it (exit-2 error naming the field)."""
    from boomsim.errors import InputError
    path = SCENARIOS / "paper_boom_50lb.toml"
    for name, bound in (("4way-arc", 0.004), ("pid", 0.006)):        # measured 0.0019 / 0.0041 rad
        res = Simulation(load_scenario(path, [f'control.controller="{name}"'])).run()
        s = res.summary
        assert s["valve_block"] == "four_way_spool" and s["status"] == "completed"
        assert s["joints"]["boom"]["max_abs_error_rad"] < bound
        assert abs(s["energy"]["balance_residual"]) < 1e-6
        for c in (2, 3, 4, 5):
            assert np.all(res.column(f"boom.u_v{c}_V") == 0.0)
        assert np.all(res.column("boom.x_v3") == 0.0)
        assert np.all(np.minimum(res.column("boom.x_v2"), res.column("boom.x_v4")) == 0.0)
        assert np.array_equal(res.column("boom.x_v2"), res.column("boom.x_v5"))
        assert res.column("boom.u_v1_V").min() < -1.0 < 1.0 < res.column("boom.u_v1_V").max()
    on_cartridges = Simulation(load_scenario(path, ['control.controller="4way-arc"',
                                                    'hydraulics.valve_block="programmable"'])).run().summary
    assert on_cartridges["valve_block"] == "programmable"
    with pytest.raises(InputError, match="hydraulics.valve_block"):
        Simulation(load_scenario(path, ['hydraulics.valve_block="four_way_spool"']))
