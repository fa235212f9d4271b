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
