"""The hydraulic estimator (controllers.hydraulic_estimator) against a plant whose bulk modulus and cartridge
gains are known: fed the plant's own pressures (with transducer noise), stroke and velocity, and the volts
that drove it, it must recover them, with its own datasheet model of the valves (first-order lag, square-root
orifice), not the plant's second-order poppets. Both on ideal cartridges (linear, no play, no flow forces,
no scatter): what the estimator's model describes. On imperfect cartridges (paper_boom_50lb_imperfect_valves)
the closed-loop beta estimate settles near 490 MPa for a true 750 (measured): their characteristic, play
and flow forces are flow errors its model has no parameter for (issue 9). And the closed loop: the estimates the ARC controller uses."""

import numpy as np
import pytest

from boomsim.cosim import Simulation, nominal_hydraulics
from boomsim.scenario import load_scenario
from controllers import hydraulic_estimator as hest
from controllers.filters import coefficients
from controllers.valve_model import VM_SIZE, valve_row

from conftest import IDEAL_VALVES, SCENARIOS

# the plant: bulk modulus -25 %, each cartridge's gain off by its own amount (nominal rated flow 3.3e-4)
BETA = 7.5e8
RATED = (2.97e-4, 3.63e-4, 2.8e-4, 3.8e-4, 3.135e-4)
OFF_NOMINAL = [f"hydraulics.fluid.bulk_modulus={BETA}"] + [
    f"hydraulics.valves.v{k + 1}.rated_flow={q}" for k, q in enumerate(RATED)]
# open loop, every cartridge of the boom used: raise (2, 5), retract (4, 1), lower by regeneration (3, 1)
VOLTS = ("[{t=0.0,volts=[0,0,0,0,0]},{t=0.5,volts=[0,4.0,0,0,6.0]},{t=2.0,volts=[0,0,0,0,0]},"
         "{t=2.5,volts=[4.0,0,0,3.5,0]},{t=3.5,volts=[0,0,0,0,0]},{t=4.0,volts=[2.0,0,4.0,0,0]},"
         "{t=5.5,volts=[0,0,0,0,0]}]")


def _estimator_row(scenario, w, dt):
    nom = nominal_hydraulics(scenario)
    hp = np.zeros(hest.HP_SIZE)
    hp[hest.HP_BNOM], hp[hest.HP_BMIN], hp[hest.HP_BMAX] = nom.fluid.bulk_modulus, 3e8, 2e9
    hp[hest.HP_NOISE], hp[hest.HP_P0] = 1e-2, 1.0
    hp[hest.HP_FIL:hest.HP_FIL + 6] = coefficients(w, 1.0, dt)
    for k, v in enumerate(nom.valves["boom"]):          # the controllers' datasheet model of each cartridge
        hp[hest.HP_VROWS + VM_SIZE * k:hest.HP_VROWS + VM_SIZE * (k + 1)] = valve_row(v, dt)
    return hp, nom.cylinders["boom"]


def test_recovers_bulk_modulus_and_cartridge_gains_from_pressures():
    s = load_scenario(SCENARIOS / "open_loop_boom_raise_lower.toml",
                      OFF_NOMINAL + IDEAL_VALVES + ["run.duration=6.0", f"control.scripted.boom={VOLTS}"])
    r = Simulation(s).run()
    hp, cyl = _estimator_row(s, 100.0, s.run.dt)
    rng = np.random.default_rng(0)
    col = r.column
    p1 = col("boom.p_head_Pa") + rng.normal(0.0, 1e4, len(col("time_s")))
    p2 = col("boom.p_rod_Pa") + rng.normal(0.0, 1e4, len(col("time_s")))
    x, v, ps = col("boom.x_m"), col("boom.v_m_s"), col("supply.p_Pa")
    volts = np.stack([col(f"boom.u_v{k}_V") for k in range(1, 6)], axis=1)
    vd1, vd2 = cyl.total_dead_volumes
    st = np.zeros(hest.HS_SIZE)
    hest.reset(hp, st, p1[0], p2[0])
    for k in range(len(p1)):
        hest.step(hp, st, volts[k], p1[k], p2[k], ps[k], 101325.0, vd1 + cyl.head_area * x[k],
                  vd2 + cyl.rod_area * (cyl.stroke - x[k]), cyl.head_area, cyl.rod_area, v[k], True)
    # the estimator's first-order datasheet lag against the plant's second-order poppets costs some accuracy:
    # measured: beta -3.2 % (it was -0.x % with the plant's own poppet model), gains within 0.5 %
    assert hest.beta_hat(hp, st) == pytest.approx(BETA, rel=0.05)
    for k in range(5):
        assert hest.gain_hat(st, k) == pytest.approx(RATED[k] / 3.3e-4, rel=0.01), f"valve {k + 1}"


def test_closed_loop_estimates_move_to_the_truth_inside_their_bounds():
    """The paper's 50 lb cycle (plant as in the scenario: beta -25 %, gains -15..+15 %): the ARC controller's
    beta estimate goes from its nominal 1e9 Pa most of the way to 7.5e8 (measured: 675 MPa after 5 s, the
    estimator learning only while the reference moves; 637 MPa on average after 5 s, 654 with the datasheet's
    opening curve not identified, 665 with the paper's measured velocity in the flow term as well), the flow
    gains of the cartridges the cycle uses to within 5 % of their true ratios, all inside the projection
    bounds."""
    r = Simulation(load_scenario(SCENARIOS / "paper_boom_50lb.toml", IDEAL_VALVES)).run()
    t, beta = r.column("time_s"), r.column("ctrl.boom.beta_hat_Pa")
    assert np.all((beta >= 3e8) & (beta <= 2e9))
    assert abs(np.mean(beta[t > 5.0]) - BETA) < 0.5 * (1e9 - BETA)
    # 2 (raise, meter-in), 3 (the lowering's whole head outflow, regeneration), 5 (rod -> tank); valve 1 is
    # shut on this cycle (measured: 1.077, 0.831, 0.930 for 1.10, 0.848, 0.95)
    for k in (2, 3, 5):
        g = r.column(f"ctrl.boom.flow_gain_v{k}")
        assert np.all((g >= hest.G_MIN) & (g <= hest.G_MAX))
        assert g[-1] == pytest.approx(RATED[k - 1] / 3.3e-4, rel=0.05), f"valve {k}"


def test_every_identified_parameter_stays_inside_its_projection():
    """A plant far off the datasheet (valve 2 at twice its rated flow, valve 3 at 0.42): the identified flow
    gains ride their projection bounds [G_MIN, G_MAX] (where the RLS would leave them), beta_hat stays within
    gains.beta_min/beta_max, the deadband shift and the curve shape within their ranges."""
    from controllers import hydraulic_estimator as he
    from controllers.arc import GAINS
    r = Simulation(load_scenario(SCENARIOS / "paper_boom_50lb.toml", ["hydraulics.valves.v2.rated_flow=6.6e-4",
                                                                      "hydraulics.valves.v3.rated_flow=1.4e-4"])).run()
    gains = np.array([r.column(f"ctrl.boom.flow_gain_v{k}") for k in range(1, 6)])
    assert np.all(np.isfinite(gains))
    assert np.all(gains >= he.G_MIN - 1e-12) and np.all(gains <= he.G_MAX + 1e-12)
    assert np.max(gains[1]) == pytest.approx(he.G_MAX, abs=1e-12)            # valve 2 rides the bound
    beta = r.column("ctrl.boom.beta_hat_Pa")
    assert GAINS["beta_min"][2] - 1.0 <= beta.min() and beta.max() <= GAINS["beta_max"][2] + 1.0
    deadband = nominal_hydraulics(r.scenario).valves["boom"][0].deadband        # the datasheet's
    shift = r.column("ctrl.boom.deadband_shift_V")
    lo, hi = he.DB_SHIFT_RANGE
    assert lo * deadband - 1e-12 <= shift.min() and shift.max() <= hi * deadband + 1e-12
    shape = r.column("ctrl.boom.opening_shape")
    assert 0.0 <= shape.min() and shape.max() <= he.SHAPE_MAX
