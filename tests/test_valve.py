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
