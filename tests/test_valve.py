"""Cartridge valve: static map, poppet dynamics, programmable-valve wiring (eqs. 3-4)."""

import math

import numpy as np
import pytest

from boomsim.hydraulics.valve import CARTRIDGE_PORTS, CartridgeValve, opening_step

DT = 1e-3


def _response(valve, volts, n):
    row = valve.kernel_row(DT, 870.0, 46e-6, 150.0)
    x = xd = 0.0
    out = []
    for _ in range(n):
        x, xd = opening_step(row, volts, x, xd)
        out.append(x)
    return np.array(out)


def test_static_map_deadband_and_saturation():
    v = CartridgeValve(rated_flow=3e-4, rated_pressure_drop=1e6, deadband=1.0, command_max=10.0)
    assert v.opening_command(0.5) == 0.0
    assert v.opening_command(5.5) == pytest.approx(0.5)
    assert v.opening_command(12.0) == 1.0


def test_first_order_step_is_exponential():
    v = CartridgeValve(rated_flow=3e-4, rated_pressure_drop=1e6, order=1, bandwidth=20.0, deadband=0.0)
    x = _response(v, 5.0, 100)
    t = DT * np.arange(1, 101)
    np.testing.assert_allclose(x, 0.5 * (1 - np.exp(-2 * math.pi * 20.0 * t)), rtol=1e-12, atol=1e-15)


def test_second_order_overshoot_matches_damping_ratio():
    zeta = 0.5
    v = CartridgeValve(rated_flow=3e-4, rated_pressure_drop=1e6, order=2, bandwidth=25.0, damping_ratio=zeta,
                       deadband=0.0)
    x = _response(v, 5.0, 400)                  # half opening: overshoot stays inside the travel
    overshoot = x.max() / 0.5 - 1.0
    assert overshoot == pytest.approx(math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2)), rel=1e-3)
    assert x[-1] == pytest.approx(0.5, abs=1e-6)


def test_poppet_stops_at_its_travel_limits():
    v = CartridgeValve(rated_flow=3e-4, rated_pressure_drop=1e6, order=2, bandwidth=25.0, damping_ratio=0.2)
    x = _response(v, 10.0, 300)
    assert x.max() <= 1.0 and x.min() >= 0.0 and x[-1] == 1.0


def test_programmable_valve_ports_follow_fig_1():
    assert CARTRIDGE_PORTS == (("head", "tank"), ("supply", "head"), ("head", "rod"), ("supply", "rod"),
                               ("rod", "tank"))


@pytest.mark.parametrize("x", [0.02, 0.05, 0.3, 1.0])
@pytest.mark.parametrize("dp", [2e4, 1e5, 1e6])
def test_laminar_transition_is_that_of_the_present_opening(x, dp):
    """f_vi at opening x: the orifice law with p_tr from the hydraulic diameter of the open area x A_full
    (Simscape's definition, computed here independently); switched off, p_tr stays that of full opening."""
    from boomsim.hydraulics.orifice import orifice_flow, transition_pressure
    from boomsim.hydraulics.valve import VP_LAMX, cartridge_flow

    from boomsim.scenario import load_scenario
    from conftest import SCENARIOS
    fl = load_scenario(SCENARIOS / "paper_boom_50lb.toml").hydraulics.fluid      # the arm's oil
    rho, nu, re = fl.density, fl.kinematic_viscosity, fl.critical_reynolds
    v = CartridgeValve(rated_flow=3.3e-4, rated_pressure_drop=1e6, deadband=0.5, order=2, bandwidth=25.0)
    row = v.kernel_row(1e-3, rho, nu, re)
    p_tr_x = transition_pressure(v.discharge_coefficient, x * v.full_area(rho), rho, nu, re)
    assert cartridge_flow(row, x, dp)[0] == pytest.approx(orifice_flow(v.flow_coefficient, x, dp, p_tr_x)[0], rel=1e-12)
    fixed = row.copy()
    fixed[VP_LAMX] = 0.0
    p_tr_1 = transition_pressure(v.discharge_coefficient, v.full_area(rho), rho, nu, re)
    assert cartridge_flow(fixed, x, dp)[0] == pytest.approx(orifice_flow(v.flow_coefficient, x, dp, p_tr_1)[0], rel=1e-12)
    if x == 0.05 and dp == 1e5:       # the figure in the valve module's doc
        assert cartridge_flow(fixed, x, dp)[0] / cartridge_flow(row, x, dp)[0] == pytest.approx(1.124, abs=0.005)


PROGRESSIVE = (0.0, 0.08, 0.22, 0.42, 0.68, 1.0)


def test_characteristic_is_the_table_between_its_points():
    """The steady opening follows the tabulated curve: its points exactly (at commands 0, 0.2, ... of the
    range above the deadband), linear between them; the poppet settles there."""
    v = CartridgeValve(rated_flow=3e-4, rated_pressure_drop=1e6, deadband=1.0, command_max=11.0,
                       characteristic=PROGRESSIVE, order=2, bandwidth=25.0)
    for k, x in enumerate(PROGRESSIVE):
        assert v.opening_command(1.0 + 2.0 * k) == pytest.approx(x, abs=1e-15)
    assert v.opening_command(1.0 + 2.0 * 1.25) == pytest.approx(0.75 * 0.08 + 0.25 * 0.22, rel=1e-12)
    assert _response(v, 6.0, 2000)[-1] == pytest.approx(0.5 * (0.22 + 0.42), rel=1e-9)     # s = 0.5


@pytest.mark.parametrize("bad", [[0.0, 0.3, 0.2, 0.6, 0.8, 1.0], [0.1, 0.2, 0.4, 0.6, 0.8, 1.0], [0.0, 0.5, 1.0],
                                 [0.0, 0.2, 0.4, 0.6, 0.8, 1.2]])
def test_a_characteristic_must_rise_from_shut_to_open(bad):
    from boomsim.errors import InputError
    from boomsim.params import build
    with pytest.raises(InputError, match="valves.characteristic"):
        build(CartridgeValve, {"rated_flow": 3e-4, "rated_pressure_drop": 1e6, "characteristic": bad}, "valves")


def test_hysteresis_is_a_play_of_its_width():
    """A command ramped up then down: the rising branch opens h/2 late, the falling one closes h/2 early, and
    after the reversal the opening stands still for h of command (a play, Fig.-style loop of width h)."""
    from boomsim.hydraulics.valve import command_opening, command_play
    h = 0.8
    v = CartridgeValve(rated_flow=3e-4, rated_pressure_drop=1e6, deadband=0.0, command_max=10.0, hysteresis=h,
                       order=0)
    row = v.kernel_row(DT, 870.0, 46e-6, 150.0)
    up = np.linspace(0.0, 8.0, 161)
    down = np.linspace(8.0, 2.0, 121)
    u, x_up, x_down = 0.0, [], []
    for c in up:
        u = command_play(row, c, u)
        x_up.append(command_opening(row, u))
    for c in down:
        u = command_play(row, c, u)
        x_down.append(command_opening(row, u))
    np.testing.assert_allclose(x_up[20:], (up[20:] - h / 2) / 10.0, rtol=1e-12)
    flat = np.array(x_down) == x_up[-1]
    assert np.count_nonzero(flat) == 1 + int(round(h / 0.05))             # 0.05 V a step: h of command
    np.testing.assert_allclose(np.array(x_down)[~flat], (down[~flat] + h / 2) / 10.0, rtol=1e-12)


def test_flow_forces_reduce_the_steady_opening_by_the_drop():
    """A cylinder held still, valves 2 and 1 open (supply -> head -> tank): each poppet settles at
    characteristic(u) / (1 + dp / p_ff) with dp its own steady drop, computed in the network step."""
    from boomsim.hydraulics.cylinder import Cylinder
    from boomsim.hydraulics.fluid import Fluid
    from boomsim.hydraulics.network import HydraulicNetwork
    from boomsim.hydraulics.supply import Supply
    p_ff = 5.0e6
    v = CartridgeValve(rated_flow=3e-4, rated_pressure_drop=1e6, order=2, bandwidth=25.0, flow_force_pressure=p_ff)
    fluid = Fluid(bulk_modulus=1e9)
    net = HydraulicNetwork([Cylinder(stroke=0.25, closed_length=0.5)], [[v] * 5],
                           Supply(kind="ideal", pressure=7e6), fluid, DT)
    net.reset([0.6], [2e6], [1e6])
    volts = np.array([[6.0, 4.0, 0.0, 0.0, 0.0]])
    for _ in range(3000):
        net.step(np.array([0.6]), np.array([0.0]), volts)
    p1, ps, pt = net.p[0], net.p[2], fluid.tank_pressure
    assert net.x_valve[0, 0] == pytest.approx(0.6 / (1.0 + (p1 - pt) / p_ff), rel=1e-6)
    assert net.x_valve[0, 1] == pytest.approx(0.4 / (1.0 + (ps - p1) / p_ff), rel=1e-6)
    assert 0.1 < net.x_valve[0, 0] / 0.6 < 0.9                     # the effect is there, not vanishing


def test_scatter_gives_every_cartridge_its_own_drawn_from_the_seed():
    """[hydraulics.scatter]: each of the arm's 15 cartridges gets its own gain, deadband and bandwidth; the
    same seed the same plant, another seed another; over many seeds the set standard deviations."""
    from boomsim.cosim import Plant
    from boomsim.scenario import load_scenario
    from conftest import SCENARIOS
    sets = ["hydraulics.scatter.rated_flow=0.05", "hydraulics.scatter.deadband=0.1",
            "hydraulics.scatter.bandwidth=0.1", "run.duration=0.1"]
    path = SCENARIOS / "three_joints_shared_supply.toml"

    def cartridges(seed):
        plant = Plant(load_scenario(path, sets + [f"run.seed={seed}"]))
        return np.array([[v.rated_flow, v.deadband, v.bandwidth] for row in plant.valves for v in row])
    unscattered = ["run.duration=0.1", "hydraulics.scatter.rated_flow=0.0", "hydraulics.scatter.deadband=0.0",
                   "hydraulics.scatter.bandwidth=0.0"]
    nominal = np.array([[v.rated_flow, v.deadband, v.bandwidth] for row in
                        Plant(load_scenario(path, unscattered)).valves for v in row])
    a, b = cartridges(1), cartridges(1)
    assert np.array_equal(a, b) and not np.array_equal(a, cartridges(2))
    assert len({tuple(r) for r in a}) == 15                               # every cartridge its own
    draws = np.concatenate([cartridges(s) for s in range(3, 43)])        # 600 cartridges
    rel = draws / np.tile(nominal, (40, 1))
    assert np.std(rel[:, 0]) == pytest.approx(0.05, rel=0.12)
    assert np.std(draws[:, 1] - np.tile(nominal[:, 1], 40)) == pytest.approx(0.1, rel=0.12)
    assert np.std(rel[:, 2]) == pytest.approx(0.1, rel=0.12)
    assert abs(np.mean(rel[:, 0]) - 1.0) < 4 * 0.05 / np.sqrt(600)
