"""Orifice law (module boomsim.hydraulics.orifice) against the turbulent orifice equation."""

import math

import pytest

from boomsim.hydraulics.orifice import Orifice, flow_coefficient, orifice_flow, transition_pressure

RHO, NU, RE = 870.0, 46e-6, 150.0


def test_turbulent_limit_is_the_orifice_equation():
    o = Orifice(discharge_coefficient=0.61, area=5e-6)
    p_tr = transition_pressure(0.61, 5e-6, RHO, NU, RE)
    for dp in (1e5, 1e6, 5e6):
        q_turbulent = 0.61 * 5e-6 * math.sqrt(2 * dp / RHO)
        # the laminar blend departs from Cd A sqrt(2 dp / rho) by exactly (1 + (p_tr/dp)^2)^(-1/4)
        assert o.flow(dp, RHO, NU, RE) == pytest.approx(q_turbulent * (1 + (p_tr / dp) ** 2) ** -0.25, rel=1e-12)
    assert o.flow(1e6, RHO, NU, RE) == pytest.approx(0.61 * 5e-6 * math.sqrt(2e6 / RHO), rel=2e-5)


def test_sign_both_ways_and_finite_slope_at_zero():
    k, p_tr = flow_coefficient(0.61, 5e-6, RHO), transition_pressure(0.61, 5e-6, RHO, NU, RE)
    q, dq = orifice_flow(k, 1.0, 0.0, p_tr)
    assert q == 0.0 and dq == pytest.approx(k / math.sqrt(p_tr))
    for dp in (10.0, 1e3, 1e6):
        assert orifice_flow(k, 0.7, -dp, p_tr)[0] == -orifice_flow(k, 0.7, dp, p_tr)[0]


@pytest.mark.parametrize("dp", [-3e6, -1e3, -1.0, 0.5, 100.0, 2e4, 7e6])
def test_derivative_matches_finite_difference(dp):
    k, p_tr = 2e-7, 800.0
    h = 1e-4 * max(abs(dp), p_tr)
    fd = (orifice_flow(k, 0.3, dp + h, p_tr)[0] - orifice_flow(k, 0.3, dp - h, p_tr)[0]) / (2 * h)
    assert orifice_flow(k, 0.3, dp, p_tr)[1] == pytest.approx(fd, rel=1e-6)


def test_transition_pressure_from_reynolds_number():
    # p_tr = rho/2 (Re nu / (Cd D_h))^2, D_h = sqrt(4A/pi)
    a = 5e-6
    d_h = math.sqrt(4 * a / math.pi)
    assert transition_pressure(0.61, a, RHO, NU, RE) == pytest.approx(0.5 * RHO * (RE * NU / (0.61 * d_h)) ** 2)
