"""The co-simulated plant against physics: analytic steady states, natural frequency, hold, stops, energy."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from boomsim.cosim import Simulation
from boomsim.hydraulics.orifice import flow_coefficient
from boomsim.model import ARM_JOINTS
from boomsim.scenario import load_scenario

from conftest import IDEAL_VALVES, NO_PORT_VALVES, SCENARIOS


def run(name, *overrides):
    return Simulation(load_scenario(SCENARIOS / f"{name}.toml", list(overrides))).run()


def test_bench_orifice_steady_state_matches_analytic_solution():
    """Source -> orifice -> head, rod -> orifice -> tank, viscous load: the quasi-static velocity solves
    A1 v = K2 sqrt(Ps - P1), A2 v = K5 sqrt(P2 - Pt), (P1 - Pt) A1 - (P2 - Pt) A2 = b v."""
    r = run("bench_orifice_flow")
    s = r.scenario
    cyl, b, rho = s.hydraulics.cylinders["bench"], s.bench.viscous_friction, s.hydraulics.fluid.density
    k2, k5 = flow_coefficient(0.61, 4e-6, rho), flow_coefficient(0.61, 6e-6, rho)
    ps, pt = s.bench.source_pressure, s.hydraulics.fluid.tank_pressure

    def force_balance(v):
        p1 = ps - (cyl.head_area * v / k2) ** 2
        p2 = pt + (cyl.rod_area * v / k5) ** 2
        return (p1 - pt) * cyl.head_area - (p2 - pt) * cyl.rod_area - b * v

    v = brentq(force_balance, 1e-6, 1.0)
    assert r.column("bench.v_m_s")[-1] == pytest.approx(v, rel=1e-4)
    assert r.column("bench.p_head_Pa")[-1] == pytest.approx(ps - (cyl.head_area * v / k2) ** 2, rel=1e-4)


def test_bench_rings_at_the_hydraulic_natural_frequency():
    r = run("bench_natural_frequency")
    s = r.scenario
    t, v, x = r.column("time_s"), r.column("bench.v_m_s"), r.column("bench.x_m")
    crossings = t[np.nonzero(np.diff(np.sign(v)))[0]]
    w_measured = math.pi / np.mean(np.diff(crossings))
    cyl = s.hydraulics.cylinders["bench"]
    w_merritt = cyl.natural_frequency(float(np.mean(x)), s.bench.mass, s.hydraulics.fluid.bulk_modulus)
    assert w_measured == pytest.approx(w_merritt, rel=2e-3)
    # the explicit coupling adds no numerical damping: amplitude constant over ~17 cycles
    n = len(x) // 10
    assert np.ptp(x[-n:]) == pytest.approx(np.ptp(x[:n]), rel=2e-3)


def test_closed_valves_hold_the_payload():
    """All cartridges shut, 100 lb at the tip: without leakage the arm holds (only oil compression);
    with the modelled seal leakage it sags slowly, in the direction gravity pulls."""
    tight = run("valves_closed_hold", *[f"hydraulics.cylinders.{j}.internal_leakage=0.0" for j in ARM_JOINTS])
    leaky = run("valves_closed_hold")
    for j in ARM_JOINTS:
        q = tight.column(f"{j}.q_rad")
        assert np.max(np.abs(q - q[0])) < 1e-5, j
    q_boom = leaky.column("boom.q_rad")
    sag = q_boom[-1] - q_boom[0]
    assert -2e-3 < sag < -1e-5                    # boom sags (down is negative), by < 2 mrad in 10 s
    assert leaky.summary["energy"]["loss_leakage_J"] > 0


def test_end_stops_hold_the_stroke():
    """The script drives the boom into its full-stroke stop: the stop holds within 0.3 mm (measured 0.07;
    MuJoCo's default 20 ms limit gave 1.0 mm), pushes no oil back out through valve 2 into the supply, and the
    supply stays under its relief (before: backflow 1.4e-5 m^3/s, supply 7.61 MPa, relief cracked)."""
    r = run("open_loop_boom_raise_lower", *IDEAL_VALVES)      # the script was written for ideal cartridges
    x = r.column("boom.x_m")
    stroke = r.scenario.hydraulics.cylinders["boom"].stroke
    assert r.summary["joints"]["boom"]["end_stop_time_s"] > 0.5          # the script drives into the stop
    assert -0.0003 < x.min() and x.max() < stroke + 0.0003
    assert r.column("boom.q_v2_m3_s").min() > -1e-6
    assert r.column("supply.p_Pa").max() < r.scenario.hydraulics.supply.relief_pressure
    assert r.summary["energy"]["loss_relief_J"] == 0.0


ALL = sorted(p.stem for p in SCENARIOS.glob("*.toml"))


@pytest.mark.parametrize("name", ALL)
def test_energy_balance_closes_in_every_shipped_scenario(name):
    """supply = work + losses + stored change to rounding (backward Euler's own dissipation booked as a
    loss: measured 1e-10 at most), that dissipation under 1 % of the budget on every shipped scenario
    (measured 0.84 % at most, on the imperfect-valve cycle, whose extend oscillates), and each joint's piston
    work = its mechanical work + friction within 0.5 % (booked at each step's midpoint on both sides: exactly
    equal, measured). Before the midpoint booking the lossless bench was -11.8 % out while its amplitude
    stayed constant."""
    from boomsim.cosim import Simulation
    overrides = ["run.duration=60.0"] if name.startswith("soak") else []
    s = Simulation(load_scenario(SCENARIOS / f"{name}.toml", overrides)).run(keep=False).summary
    e = s["energy"]
    assert abs(e["balance_residual"]) < 1e-8, e
    budget = max(e["supply_cp_J"], abs(e["work_J"]), e["losses_J"], abs(e["stored_change_J"]))
    assert abs(e["loss_integration_J"]) < 0.01 * budget, e
    for j, js in s["joints"].items():
        received = js["work_J"] + js["friction_loss_J"]
        assert abs(js["piston_work_J"] - received) < 5e-3 * budget, (j, js["piston_work_J"], received)
    if name == "bench_natural_frequency":
        assert abs(e["balance_residual"]) < 1e-5


def test_the_ledger_closes_and_the_integrator_books_its_own_dissipation():
    """Every term booked, the balance closes to rounding; what backward Euler itself dissipates is its own
    term (`loss_integration_J`), which falls with the step (first order: measured 0.18 -> 0.046 J from 1 ms
    to 0.25 ms on this run); the difference to the state function sum V g^2 / (2 beta) is the linear model's
    and does not."""
    from boomsim.cosim import Simulation
    integration, model = [], []
    for dt in (1e-3, 2.5e-4):
        e = Simulation(load_scenario(SCENARIOS / "open_loop_boom_raise_lower_no_payload.toml",
                                     [f"run.dt={dt}"])).run(keep=False).summary["energy"]
        assert abs(e["balance_residual"]) < 1e-9
        integration.append(abs(e["loss_integration_J"]))
        model.append(e["stored_state_change_J"] - e["stored_change_J"])
    assert integration[1] < 0.4 * integration[0] and integration[0] > 1e-3, integration
    assert model[1] == pytest.approx(model[0], rel=0.05) and abs(model[0]) > 0.1


def test_port_valves_cap_a_trapped_chamber_and_feed_a_starved_one():
    """Ideal valves shut on the descending boom: the head's water hammer reaches 13 MPa without port reliefs
    and is held at the relief (cracking 9 MPa) with them; with the anti-cavitation checks no chamber cavitates
    (it does 500 steps without them), and what the valves pass is booked."""
    free = run("open_loop_boom_raise_lower", *IDEAL_VALVES, *NO_PORT_VALVES)
    capped = run("open_loop_boom_raise_lower", *IDEAL_VALVES)
    assert free.summary["joints"]["boom"]["p_head_max_Pa"] > 1.2e7
    assert 9.0e6 < capped.summary["joints"]["boom"]["p_head_max_Pa"] < 9.0e6 + 1.0e6   # measured +0.x MPa
    assert capped.summary["energy"]["port_relief_volume_m3"] > 0.0
    assert capped.summary["energy"]["loss_port_valves_J"] > 0.0
    fl = capped.scenario.hydraulics.fluid
    lowest = min(np.min(capped.column(f"{c}.{ch}")) for c in capped.plant.names for ch in ("p_head_Pa", "p_rod_Pa"))
    # the checks cannot hold tank pressure against a fast-drawn chamber (measured 32 kPa), but it never cavitates
    assert fl.cavitation_pressure < lowest < fl.tank_pressure - 3.0e4 and capped.summary["guards"]["cavitation_steps"] == 0
    assert free.summary["guards"]["cavitation_steps"] > 100                 # the same run without the checks
    assert capped.summary["energy"]["anticavitation_volume_m3"] > 0.0


def test_load_sensing_energy_and_cavitation_loss_are_booked_as_defined():
    """The summary's load-sensing energy is the integral of (p_LS + margin - p_t) Q_valves over the run,
    recomputed here from the recorded signals (without the 500 kPa margin it would be 21 % less); the void
    growing against a chamber's pressure is a loss, positive (measured 0.223 J in the open-loop run)."""
    from boomsim.cosim import Simulation
    r = Simulation(load_scenario(SCENARIOS / "paper_boom_50lb.toml")).run()
    pt = r.plant.net.fluid.tank_pressure
    margin = r.scenario.hydraulics.supply.ls_margin
    pls, q = r.column("supply.p_ls_Pa"), r.column("supply.q_valves_m3_s")
    power = np.where((q > 0.0) & (pls > 0.0), (pls + margin - pt) * q, 0.0)
    assert np.sum(power) * 1e-3 == pytest.approx(r.summary["energy"]["supply_ls_J"], rel=0.01)
    cav = run("open_loop_boom_raise_lower", *IDEAL_VALVES, *NO_PORT_VALVES).summary   # the checks would stop it
    assert 0.15 < cav["energy"]["loss_cavitation_J"] < 0.35 and cav["guards"]["cavitation_steps"] > 100


def test_regeneration_needs_no_pump_flow():
    r = run("open_loop_regeneration")
    e = r.summary["energy"]
    assert e["pump_volume_m3"] < 1e-9 and e["regen_volume_m3"] > 1e-4
    assert r.summary["joints"]["boom"]["q_min_rad"] < 0.0                   # the boom came down


def test_step_size_convergence():
    """Pressures at dt and dt/4: RMS difference over the run < 1% of the supply pressure; pointwise < 1% in
    the motion segments between events (valve steps, the end-stop impact at ~2.1 s and the stop of the
    descending boom at ~5.6 s are pressure spikes whose peaks the two steps place differently)."""
    coarse = run("open_loop_boom_raise_lower", "run.dt=0.001")
    fine = run("open_loop_boom_raise_lower", "run.dt=0.00025", "run.record_rate=1000.0")
    t = coarse.column("time_s")
    ps = 6.895e6
    away = ((t > 0.6) & (t < 2.0)) | ((t > 2.6) & (t < 3.4)) | ((t > 3.7) & (t < 5.4))
    for c in ("boom.p_head_Pa", "boom.p_rod_Pa", "supply.p_Pa"):
        d = np.abs(coarse.column(c) - fine.column(c))
        assert np.sqrt(np.mean(d ** 2)) < 0.01 * ps, c
        assert np.max(d[away]) < 0.01 * ps, c
    assert np.max(np.abs(coarse.column("boom.q_rad") - fine.column("boom.q_rad"))) < 1e-3
    # the fluid's work on the piston and what MuJoCo's motion received, both booked at each step's midpoint:
    # equal to round-off at either step (with F_(k-1) dx_k on the mechanical side they parted by O(dt))
    for r in (coarse, fine):
        b = r.summary["joints"]["boom"]
        assert abs(b["piston_work_J"] - b["work_J"] - b["friction_loss_J"]) < 1e-9 * abs(b["piston_work_J"])


def test_same_seed_same_numbers():
    a = run("open_loop_boom_raise_lower", "sensors.pressure_noise=1e4", "run.duration=1.0")
    b = run("open_loop_boom_raise_lower", "sensors.pressure_noise=1e4", "run.duration=1.0")
    assert np.array_equal(a.signals, b.signals)


@pytest.mark.parametrize("p0, alpha", [(3.0e6, 0.005), (5.0e5, 0.005), (5.0e5, 0.02)])
def test_entrained_air_softens_the_oil_as_the_air_law_says(p0, alpha):
    """The trapped bench rings at Merritt's w_h with the effective bulk modulus of each chamber at its own
    pressure, beta_e(p) of the entrained-air law (fluid module doc): at 3 MPa 0.5 % of air hardly shows,
    at 5 bar it halves beta_e. And G is the antiderivative of 1 / beta_e (checked by differences)."""
    from boomsim.hydraulics.fluid import compliance
    sets = [f"bench.fluid.air_fraction={alpha}", f"bench.p_head0={p0}", f"bench.p_rod0={p0}", "bench.v0=0.002"]
    r = run("bench_natural_frequency", *sets)
    s = r.scenario
    fl = s.hydraulics.fluid
    t, v, x = r.column("time_s"), r.column("bench.v_m_s"), r.column("bench.x_m")
    crossings = t[np.nonzero(np.diff(np.sign(v)))[0]]
    w_measured = math.pi / np.mean(np.diff(crossings))
    cyl = s.hydraulics.cylinders["bench"]
    v1, v2 = cyl.volumes(float(np.mean(x)))
    p1, p2 = float(np.mean(r.column("bench.p_head_Pa"))), float(np.mean(r.column("bench.p_rod_Pa")))
    w_air = math.sqrt((cyl.head_area ** 2 * fl.effective_bulk_modulus(p1) / v1
                       + cyl.rod_area ** 2 * fl.effective_bulk_modulus(p2) / v2) / s.bench.mass)
    assert w_measured == pytest.approx(w_air, rel=0.01)
    w_oil = cyl.natural_frequency(float(np.mean(x)), s.bench.mass, fl.bulk_modulus)
    if p0 < 1e6:
        assert w_measured < 0.8 * w_oil                               # the air is what sets it
    row = fl.kernel_row()
    for p in (2e4, 5e5, 3e6):
        h = 1e-3 * p
        assert (compliance(row, p + h)[0] - compliance(row, p - h)[0]) / (2 * h) == \
            pytest.approx(compliance(row, p)[1], rel=1e-6)


def test_hose_compliance_softens_the_chamber_as_a_series_spring():
    """2 m hoses of beta_hose = 0.5 GPa on the trapped bench: it rings at Merritt's w_h with each chamber's
    1 / beta_eff = 1 / beta + V_hose / (V beta_hose), the hose a capacitance beside the oil's."""
    sets = ["bench.cylinder.hose_length_head=2.0", "bench.cylinder.hose_length_rod=2.0",
            "bench.cylinder.hose_bulk_modulus=5.0e8"]
    r = run("bench_natural_frequency", *sets)
    s = r.scenario
    t, v, x = r.column("time_s"), r.column("bench.v_m_s"), r.column("bench.x_m")
    crossings = t[np.nonzero(np.diff(np.sign(v)))[0]]
    w_measured = math.pi / np.mean(np.diff(crossings))
    cyl, beta = s.hydraulics.cylinders["bench"], s.hydraulics.fluid.bulk_modulus
    v1, v2 = cyl.volumes(float(np.mean(x)))
    v_hose = cyl.hose_area * 2.0
    beta1 = 1.0 / (1.0 / beta + v_hose / (v1 * 5.0e8))
    beta2 = 1.0 / (1.0 / beta + v_hose / (v2 * 5.0e8))
    w_series = math.sqrt((cyl.head_area ** 2 * beta1 / v1 + cyl.rod_area ** 2 * beta2 / v2) / s.bench.mass)
    assert w_measured == pytest.approx(w_series, rel=3e-3)
    rigid = cyl.natural_frequency(float(np.mean(x)), s.bench.mass, beta)
    assert w_measured < 0.95 * rigid                                  # the hoses are what moved it
    e = r.summary["energy"]
    assert abs(e["balance_residual"]) < 1e-8                         # the swelling is booked as storage


def test_a_load_sensing_pump_holds_the_fed_chamber_plus_its_margin():
    """A load-sensing pump sets its pressure at the highest pressure fed from the supply at the last step (the
    chamber valve 2 or valve 4 opens onto) plus its margin, or its stand-by pressure if higher: raising the
    boom (valves 2 and 5) the load-sensing line reads the head, lowering it (valves 4 and 1) the rod end; the
    pump delivers none above that setting, full flow a regulation band below it, and in proportion between."""
    r = run("open_loop_boom_raise_lower", 'hydraulics.supply.kind="load_sensing"')
    sup = r.scenario.hydraulics.supply
    t, p_s, p_ls = r.column("time_s"), r.column("supply.p_Pa"), r.column("supply.p_ls_Pa")
    for window, chamber, valve in (((1.0, 2.4), "p_head_Pa", "x_v2"), ((4.0, 5.4), "p_rod_Pa", "x_v4")):
        sel = (t > window[0]) & (t < window[1]) & (r.column(f"boom.{valve}") > 0.0)
        assert np.count_nonzero(sel) > 1000, chamber
        assert np.allclose(p_ls[sel], r.column(f"boom.{chamber}")[sel], rtol=1e-12), chamber
        rows = np.nonzero(sel)[0]
        setting = np.maximum(sup.ls_standby, p_ls[rows - 1] + sup.ls_margin)
        gap = setting - p_s[rows]
        q_pump = r.column("supply.q_pump_m3_s")[rows]
        assert np.count_nonzero((q_pump > 0.0) & (q_pump < sup.max_flow)) > 100, chamber   # inside the band
        # the compensator's law about that setting: none above it, full flow a band below
        np.testing.assert_allclose(q_pump, sup.max_flow * np.clip(gap / sup.regulation_band, 0.0, 1.0),
                                   rtol=1e-9, atol=1e-12, err_msg=chamber)


def test_the_scripted_tip_force_is_linear_between_its_points():
    """plant.tip_force: linear between the points, zero before the first, held after the last, as the
    scenario reference says (cosim._tip_force writes the force part of MuJoCo's xfrc_applied row)."""
    from boomsim.cosim import _tip_force
    points = np.array([[0.5, 0.0, 0.0, 0.0], [1.5, 100.0, 0.0, -50.0], [2.5, 100.0, 0.0, -50.0],
                       [3.0, -20.0, 10.0, 0.0]])
    xfrc = np.full(6, 7.0)
    for t, expected in ((0.2, (0.0, 0.0, 0.0)), (0.5, (0.0, 0.0, 0.0)), (1.0, (50.0, 0.0, -25.0)),
                        (1.5, (100.0, 0.0, -50.0)), (2.0, (100.0, 0.0, -50.0)), (2.75, (40.0, 5.0, -25.0)),
                        (9.0, (-20.0, 10.0, 0.0))):
        _tip_force(points, t, xfrc)
        np.testing.assert_allclose(xfrc[:3], expected, atol=1e-12, err_msg=str(t))
        assert np.all(xfrc[3:] == 7.0)                       # the torque part is left alone
