"""Supply (pump, relief) and cylinder (eq. 2 volumes, friction) component equations."""

import math

import pytest

from boomsim.hydraulics.cylinder import Cylinder, friction_force
from boomsim.hydraulics.supply import Supply, pump_flow, relief_flow


def test_pressure_compensated_pump_law():
    s = Supply(kind="pressure_compensated", pressure=7e6, max_flow=6e-4, regulation_band=2e5, relief_pressure=8e6)
    row = s.kernel_row()
    assert pump_flow(row, 6.7e6, 0.0)[0] == 6e-4                    # below the band: full flow
    assert pump_flow(row, 6.9e6, 0.0)[0] == pytest.approx(3e-4)     # half way down the band
    assert pump_flow(row, 7.1e6, 0.0)[0] == 0.0


def test_load_sensing_pump_tracks_highest_pressure_plus_margin():
    s = Supply(kind="load_sensing", pressure=7e6, max_flow=6e-4, regulation_band=1e5, relief_pressure=8e6,
               ls_margin=5e5, ls_standby=1.5e6)
    row = s.kernel_row()
    assert pump_flow(row, 3.5e6, 3.0e6)[0] == 0.0                   # at p_LS + margin: no flow
    assert pump_flow(row, 3.45e6, 3.0e6)[0] == pytest.approx(3e-4)
    assert pump_flow(row, 1.45e6, 0.0)[0] == pytest.approx(3e-4)    # stand-by pressure


def test_relief_passes_full_flow_at_override():
    s = Supply(kind="fixed_displacement", pressure=7e6, max_flow=6e-4, relief_pressure=7.6e6, relief_override=5e5)
    row = s.kernel_row()
    assert relief_flow(row, 7.5e6)[0] == 0.0
    assert relief_flow(row, 8.1e6)[0] == pytest.approx(6e-4)


def test_chamber_volumes_eq_2_include_hoses():
    c = Cylinder(stroke=0.254, closed_length=0.48, hose_length_head=1.0, hose_length_rod=2.0)
    hose = math.pi * 0.01905 ** 2 / 4
    v1, v2 = c.volumes(0.1)
    assert v1 == pytest.approx(2e-5 + hose + 2.027e-3 * 0.1)
    assert v2 == pytest.approx(2e-5 + 2 * hose + 1.069e-3 * 0.154)


def test_friction_is_odd_with_a_stribeck_peak():
    c = Cylinder(stroke=0.3, closed_length=0.5, viscous_friction=1000.0, coulomb_friction=100.0,
                 breakaway_friction=150.0, breakaway_velocity=0.01)
    row = c.kernel_row()
    assert friction_force(row, 0.0) == 0.0
    assert friction_force(row, -0.02) == -friction_force(row, 0.02)
    peak = max(friction_force(row, v) for v in [i * 1e-4 for i in range(1, 400)])
    assert peak == pytest.approx(150.0 + 1000.0 * 0.01, rel=0.05)           # breakaway near v_brk
    assert friction_force(row, 0.5) == pytest.approx(100.0 + 500.0, rel=1e-3)  # Coulomb + viscous


def test_natural_frequency_formula():
    c = Cylinder(stroke=0.5, closed_length=0.5, hose_length_head=0.0, hose_length_rod=0.0,
                 dead_volume_head=1e-4, dead_volume_rod=1e-4)
    v1, v2 = 1e-4 + 2.027e-3 * 0.25, 1e-4 + 1.069e-3 * 0.25
    w = math.sqrt(1e9 / 200.0 * (2.027e-3 ** 2 / v1 + 1.069e-3 ** 2 / v2))
    assert c.natural_frequency(0.25, 200.0, 1e9) == pytest.approx(w)


@pytest.mark.parametrize("kind", ["fixed_displacement", "pressure_compensated", "load_sensing"])
def test_the_pump_outlet_check_lets_no_oil_back_through_the_pump(kind):
    """Whatever the line pressure (up to far past the relief) and the load-sensing signal, Q_pump >= 0."""
    s = Supply(kind=kind, pressure=7e6, max_flow=5e-4, relief_pressure=7.6e6)
    row = s.kernel_row()
    for p_s in (1e5, 6.9e6, 7e6, 7.2e6, 8e6, 2e7, 5e7):
        for p_ls in (0.0, 3e6, 2e7):
            assert pump_flow(row, p_s, p_ls)[0] >= 0.0
    if kind != "fixed_displacement":
        assert pump_flow(row, 2e7, 0.0) == (0.0, 0.0)              # shut, and no slope to run backwards on


def test_port_relief_and_anticavitation_valves_crack_where_their_pressures_say():
    """Each chamber's port relief passes G_rel (p - p_rel) above its cracking pressure; its anti-cavitation
    check opens only below tank by its cracking drop, passing G_ac (p_t - p_ac - p) into the chamber."""
    from boomsim.hydraulics.cylinder import port_valve_flow
    cyl = Cylinder(stroke=0.25, closed_length=0.5, port_relief_pressure=9e6, port_relief_gain=6.7e-10,
                   anticavitation_pressure=3e4, anticavitation_gain=3.3e-9)
    cp, pt = cyl.kernel_row(), 1e5
    g_ac, g_rel = cyl.anticavitation_gain, cyl.port_relief_gain
    for p in (pt, pt - 2e4, pt + 5e5, 8.99e6):
        assert port_valve_flow(cp, p, pt) == (0.0, 0.0), p          # shut between the two
    q, dq = port_valve_flow(cp, pt - 4e4, pt)
    assert q == pytest.approx(-g_ac * 1e4, rel=1e-12) and dq == g_ac
    q, dq = port_valve_flow(cp, 9.5e6, pt)
    assert q == pytest.approx(g_rel * 5e5, rel=1e-12) and dq == g_rel
