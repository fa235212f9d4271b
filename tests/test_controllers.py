"""Controllers: nominal model against MuJoCo, inverse valve maps, mode selection, the paper's targets."""

import ast

import mujoco
import numpy as np
import pytest

from boomsim.cosim import Plant, Simulation
from boomsim.hydraulics.orifice import orifice_flow
from boomsim.model import ARM_JOINTS, tendon_jacobian
from boomsim.scenario import load_scenario
from controllers.arc import MODES
from controllers.arc_kernel import (H_SIZE, M_EO, M_EOR, M_ER, M_ERR, M_RO, M_ROR,
                                    M_RR, MODE_NAMES, S_DIR, S_MODE, S_SIZE, S_SWITCHES, _select_mode, coupling_inertia,
                                    cylinder_length, flow_to_volts, rigid_body)
from controllers.nominal import cylinder_rows, rigid_body_row

from conftest import IDEAL_VALVES, ROOT, SCENARIOS

PAPER = {0.0: "paper_boom_0lb", 22.68: "paper_boom_50lb", 45.36: "paper_boom_100lb"}


@pytest.fixture(scope="module")
def plant():
    # the arm as drawn: the cylinders' moving masses (on the plant, not in the URDF) taken off
    return Plant(load_scenario(SCENARIOS / "open_loop_boom_raise_lower_no_payload.toml",
                               [f"hydraulics.cylinders.{j}.moving_mass=0.0" for j in ARM_JOINTS]))


def test_nominal_cylinder_kinematics_match_mujoco_tendons(plant):
    ck = cylinder_rows(plant.scenario.urdf, ARM_JOINTS, plant.scenario.hydraulics.cylinders)
    m, d = plant.model, plant.data
    for q in ([0.0, 0.0, -1.6], [0.4, 0.5, -1.1], [-0.5, -0.3, -2.1]):
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        jac = tendon_jacobian(m, d)
        for i in range(3):
            length, arm = cylinder_length(ck[i], q[i])
            assert length == pytest.approx(d.ten_length[i], abs=1e-9)
            assert arm == pytest.approx(jac[i, i], abs=1e-9)


def test_nominal_gravity_and_inertia_match_mujoco(plant):
    """G_c and the boom/stick block of the mass matrix (eq. 1) from the URDF, against MuJoCo (no payload)."""
    rb = rigid_body_row(plant.scenario.urdf)
    m, d = plant.model, plant.data
    full = np.zeros((m.nv, m.nv))
    for q in ([0.0, 0.0, -1.6], [0.2, 0.5, -1.1], [0.0, -0.4, -2.2]):
        d.qpos[:] = q
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, full)          # MuJoCo 4: (model, data, dst)
        for joint in (1, 2):
            m0, g0, _, _ = rigid_body(rb, joint, np.array(q))
            assert g0 == pytest.approx(d.qfrc_bias[joint], rel=1e-9, abs=1e-9)
            assert m0 == pytest.approx(full[joint, joint], rel=1e-9)
        assert coupling_inertia(rb, np.array(q), 0.0) == pytest.approx(full[1, 2], rel=1e-9)
        assert rigid_body(rb, 0, np.array(q))[0] == pytest.approx(full[0, 0], rel=0.1)   # swing: approximate


@pytest.mark.parametrize("flow,dp", [(1e-5, 2e5), (1.5e-4, 1e6), (5e-5, 5e6), (2e-4, 3e5)])
def test_inverse_valve_map_delivers_the_flow(flow, dp):
    """flow -> volts -> the plant's static map and orifice law -> the same flow (nominal valve)."""
    k, p_tr, v_db, v_max = 3.3e-4 / 1e3, 2.0e3, 0.5, 10.0
    vp = np.array([k, p_tr, v_db, v_max])
    volts = flow_to_volts(vp, flow, dp, 0.0, 0.0)
    opening = (volts - v_db) / (v_max - v_db)
    delivered = orifice_flow(k, min(opening, 1.0), dp, p_tr)[0]
    if volts < v_max:
        assert delivered == pytest.approx(flow, rel=1e-12)
    else:
        assert delivered < flow                           # saturated: full opening delivers what it can


def test_inverse_valve_map_closes_for_wrong_sign_or_dead_zone():
    vp = np.array([3.3e-7, 2e3, 0.5, 10.0])
    assert flow_to_volts(vp, 1e-4, -1e5, 0.0, 0.0) == 0.0    # the drop would push flow the other way
    assert flow_to_volts(vp, -1e-4, 1e5, 0.0, 0.0) == 0.0
    assert flow_to_volts(vp, 5e-6, 1e6, 1e-5, 0.0) == 0.0      # inside the dead zone


def test_the_inverse_map_inverts_the_identified_opening_curve():
    """flow_to_volts with a shape c returns the command whose opening x = s + c (s^2 - s) passes the flow:
    the model's flow at that command is the flow asked for, for a linear and two progressive curves."""
    from controllers.valve_model import model_flow, shaped_opening
    row = np.array([3.3e-7, 1e4, 0.5, 10.0])
    for c in (0.0, 0.3, 0.7):
        for s_cmd in (0.02, 0.1, 0.5, 0.9):
            flow = model_flow(row, shaped_opening(s_cmd, c), 2e6)
            volts = flow_to_volts(row, flow, 2e6, 0.0, c)
            assert (volts - 0.5) / 9.5 == pytest.approx(s_cmd, rel=1e-9), (c, s_cmd)


def test_the_opening_curve_is_identified_on_progressive_cartridges_and_stays_linear_on_linear_ones():
    """The deadband's shift d and the curve's shape c, identified with the flow gains (hydraulic_estimator). On
    the paper cycle, measured: the datasheet's linear cartridges give d = -0.002 V and c = 0.009; their deadband
    set to 0.8 and 0.35 V (the datasheet's 0.5) gives d = 0.304 and -0.150 V; the imperfect cartridges (a
    progressive curve, x(0.2) = 0.1: a quadratic fit has c = 0.62) give c = 0.54, and the boom's error falls from
    0.0012 rad (the curve not identified) to 0.0009."""
    off = ["control.pv-arc.gains.identification_shape_variance=0",
           "control.pv-arc.gains.identification_deadband_variance=0"]
    found = {}
    for name, scenario, extra in (("linear", "paper_boom_50lb.toml", []),
                                  ("wide", "paper_boom_50lb.toml", ["hydraulics.valves.deadband=0.8"]),
                                  ("narrow", "paper_boom_50lb.toml", ["hydraulics.valves.deadband=0.35"]),
                                  ("imperfect", "paper_boom_50lb_imperfect_valves.toml", []),
                                  ("imperfect_datasheet", "paper_boom_50lb_imperfect_valves.toml", off)):
        r = Simulation(load_scenario(SCENARIOS / scenario, extra)).run()
        found[name] = (r.column("ctrl.boom.deadband_shift_V")[-1], r.column("ctrl.boom.opening_shape")[-1],
                       r.summary["joints"]["boom"]["max_abs_error_rad"])
    assert abs(found["linear"][0]) < 0.02 and found["linear"][1] < 0.03
    assert found["wide"][0] == pytest.approx(0.3, abs=0.03) and found["wide"][1] < 0.03
    assert found["narrow"][0] == pytest.approx(-0.15, abs=0.03) and found["narrow"][1] < 0.03
    assert found["imperfect_datasheet"][:2] == (0.0, 0.0)
    assert 0.4 < found["imperfect"][1] < 0.75
    assert found["imperfect"][2] < found["imperfect_datasheet"][2] - 2e-4       # measured 0.00088 against 0.00116


def _selector():
    hp = np.zeros(H_SIZE)
    for idx, _, default, *_ in MODES.values():       # the shipped thresholds (force band 1000 N, dwell 0.15 s)
        hp[idx] = default
    return hp, np.zeros(S_SIZE)


def test_mode_selector_picks_the_papers_six_modes():
    cases = [  # desired cylinder velocity, needed force, P1, P2 -> mode (sec. 3.1)
        (0.05, 3000.0, 3e6, 1e6, M_ER), (0.05, -3000.0, 1e6, 2e6, M_EOR), (0.05, -3000.0, 2e6, 1.9e6, M_EO),
        (-0.05, -3000.0, 1e6, 3e6, M_RR), (-0.05, 3000.0, 3e6, 1e6, M_ROR), (-0.05, 3000.0, 1e6, 1.1e6, 4),
    ]
    for v, f, p1, p2, expected in cases:
        hp, st = _selector()
        st[S_MODE] = -1.0
        mode, _ = _select_mode(hp, st, 0.0, v, f, p1, p2, True)
        assert MODE_NAMES[mode] == MODE_NAMES[expected], (v, f, p1, p2)


def test_a_light_resistive_extension_regenerates_and_a_heavy_one_does_not():
    """Beyond the paper: `light` (the head pressure regeneration needs is within the set fraction of the supply)
    turns a resistive extension into extend_resistive_regeneration when the rod is above the head by regen_on;
    retraction cannot regenerate a resistive load (A1 > A2), and a load that grows past the limit leaves for
    extend resistive after the dwell, for the rest of the motion. It is entered only as a new extension starts,
    on `light` alone: the drop the hold left says nothing (the head's set-point makes it), and starting in ER,
    then entering ERR after the dwell and ringing out of it, was 3 switches a move on 4-8 heavy swings per
    three-joint draw (0 after)."""
    hp, st = _selector()
    st[S_MODE] = -1.0
    assert _select_mode(hp, st, 0.0, 0.05, 3000.0, 1e6, 2e6, True, True)[0] == M_ERR
    hp, st = _selector()
    st[S_MODE] = -1.0
    assert _select_mode(hp, st, 0.0, 0.05, 3000.0, 1e6, 1.2e6, True, True)[0] == M_ER       # drop below regen_on
    hp, st = _selector()
    st[S_MODE] = -1.0
    assert _select_mode(hp, st, 0.0, -0.05, -3000.0, 1e6, 3e6, True, True)[0] == M_RR        # retract: no
    hp, st = _selector()
    st[S_MODE] = -1.0
    _select_mode(hp, st, 0.0, 0.05, 3000.0, 1e6, 2e6, True, True)
    assert _select_mode(hp, st, 0.1, 0.05, 9000.0, 1e6, 2e6, False, False)[0] == M_ERR      # within the dwell
    mode, switched = _select_mode(hp, st, 0.2, 0.05, 9000.0, 1e6, 2e6, False, False)
    assert switched and mode == M_ER
    # light again within the motion: not re-entered (on the three-joint sweep's slow poppets a heavy swing rang
    # and went ER -> ERR -> ER -> ERR at the dwell rate: 6 swings above 2 switches a move, the most 5 -> 4 and 3)
    assert _select_mode(hp, st, 0.5, 0.05, 3000.0, 1e6, 2e6, False, True) == (M_ER, False)
    _select_mode(hp, st, 1.95, 0.0, 3000.0, 1e6, 2e6, False, True)                     # the reference rests
    assert _select_mode(hp, st, 2.0, 0.05, 3000.0, 1e6, 2e6, False, True) == (M_ERR, True)  # a new motion may
    hp, st = _selector()                 # a new extension from rest: the set-point makes the drop, not the hold
    st[S_MODE] = -1.0
    assert _select_mode(hp, st, 0.0, -0.05, -3000.0, 2e6, 1e6, True, True)[0] == M_RR
    assert _select_mode(hp, st, 1.95, 0.0, 3000.0, 1e6, 1.1e6, False, True) == (M_RR, False)   # rests
    assert _select_mode(hp, st, 2.0, 0.05, 3000.0, 1e6, 1.1e6, False, True) == (M_ERR, True)   # drop 0.1 MPa
    hp, st = _selector()                 # not entered later in the motion, whatever the drop
    st[S_MODE] = -1.0
    _select_mode(hp, st, 0.0, -0.05, -3000.0, 2e6, 1e6, True, True)
    assert _select_mode(hp, st, 1.0, 0.05, 3000.0, 1e6, 1.1e6, False, False) == (M_ER, True)   # heavy at the start
    assert _select_mode(hp, st, 2.0, 0.05, 3000.0, 1e6, 2e6, False, True) == (M_ER, False)     # light, drop 1 MPa
    hp, st = _selector()                 # a load crossing zero while regenerating relabels nothing
    st[S_MODE] = -1.0
    _select_mode(hp, st, 0.0, 0.05, 3000.0, 1e6, 2e6, True, True)
    assert _select_mode(hp, st, 1.0, 0.05, -3000.0, 1e6, 2e6, False, True) == (M_ERR, False)


def test_a_retraction_regenerates_only_a_load_the_head_can_carry():
    """Retract overrunning regeneration vents the rod, so the head alone carries the force: it is entered only on
    a modelled load above force_margin (1000 N), whatever the measured drop says. A load inside the force band
    keeps the overrunning class (hysteresis) but not regeneration: on the three-joint sweep a light stick entered
    it on a 25 Hz ring of the drop, and both chambers emptied to tank (0.1 MPa) while it fell behind."""
    hp, st = _selector()
    st[S_MODE] = -1.0
    assert _select_mode(hp, st, 0.0, -0.05, 3000.0, 1e6, 1.1e6, True) == (M_RO, True)    # no drop: no regeneration
    assert _select_mode(hp, st, 0.5, -0.05, 500.0, 3e6, 1e6, False) == (M_RO, False)      # drop, light load: none
    assert _select_mode(hp, st, 1.0, -0.05, 3000.0, 3e6, 1e6, False) == (M_ROR, True)     # drop and load: regenerate


def test_a_regeneration_that_ended_forced_is_not_retried_within_the_motion():
    """A regeneration whose drop reverses ends at once (forced, inside the dwell); it is not entered again until
    the reference has rested: on the three-joint sweep a heavy swing on slow poppets otherwise re-entered every
    dwell, and each entry emptied its chambers (59 swings with more than 2 switches a move before, 36 after, the
    most 25 -> 11). At rest and at the first sample no regeneration is chosen: the next motion's direction is not
    known yet (a swing that started in extend resistive regeneration made two switches to start retracting)."""
    hp, st = _selector()
    st[S_MODE] = -1.0
    assert _select_mode(hp, st, 0.0, 0.05, -3000.0, 1e6, 2e6, True)[0] == M_EOR
    assert _select_mode(hp, st, 0.05, 0.05, -3000.0, 2e6, 1e6, False) == (M_EO, True)     # drop reversed: forced
    assert _select_mode(hp, st, 1.0, 0.05, -3000.0, 1e6, 2e6, False) == (M_EO, False)    # not retried
    _select_mode(hp, st, 2.0, 0.0, -3000.0, 1e6, 2e6, False)                             # the reference rests
    assert _select_mode(hp, st, 3.0, 0.05, -3000.0, 1e6, 2e6, False) == (M_EOR, True)    # a new motion may
    hp, st = _selector()
    st[S_MODE], st[S_DIR] = -1.0, 1.0           # as the kernel starts a joint: extending, until it moves
    assert _select_mode(hp, st, 0.0, 0.0, -3000.0, 1e6, 2e6, True)[0] == M_EO            # first, at rest


def test_the_three_joint_swing_extends_by_regeneration_for_less_pump_energy():
    """The swing's load is its inertia and seal friction: resistive, and light. With
    `regeneration_resistive_fraction` at 0 (the paper's six modes) it extends in extend resistive; at the default
    0.5 by regeneration: measured 6560 -> 5541 J of constant-pressure energy over the scenario, the swing's error
    0.0008 -> 0.0009 rad, LS energy 2311 -> 2087 J (on the three-joint sweep's plants the LS median rises, 2204
    -> 2354 J: the head sits at F / (A1 - A2) and sets the pump's pressure for all three)."""
    runs = {}
    for fraction in (0.0, 0.5):
        r = Simulation(load_scenario(SCENARIOS / "three_joints_shared_supply.toml",
                                     [f"control.pv-arc.modes.regeneration_resistive_fraction={fraction}"])).run()
        runs[fraction] = r
    mode = runs[0.5].column("ctrl.swing.mode")
    t = runs[0.5].column("time_s")
    moving = (t > 5.3) & (t < 7.8)
    assert np.all(mode[moving] == M_ERR) and not np.any(runs[0.0].column("ctrl.swing.mode") == M_ERR)
    e0, e5 = (runs[f].summary["energy"]["supply_cp_J"] for f in (0.0, 0.5))
    assert e5 < 0.88 * e0
    for joint in ("swing", "boom", "stick"):
        assert runs[0.5].summary["joints"][joint]["max_abs_error_rad"] < 0.0045, joint


def test_a_new_direction_classifies_the_load_afresh():
    """Within one motion the band holds the class; a reversal decides by the load's sign alone (the class of
    the old motion says nothing about the new one)."""
    hp, st = _selector()
    st[S_MODE] = -1.0
    _select_mode(hp, st, 0.0, 0.05, 3000.0, 3e6, 1e6, True)                       # extend resistive
    assert _select_mode(hp, st, 1.0, 0.05, -600.0, 1e6, 2e6, False)[0] == M_ER    # inside the band: kept
    mode, switched = _select_mode(hp, st, 2.0, -0.05, -600.0, 1e6, 2e6, False)     # reversal, same small load
    assert switched and mode == M_RR                                              # retract: -600 N resists


def test_mode_selector_hysteresis_and_dwell_bound_the_switches():
    hp, st = _selector()
    st[S_MODE] = -1.0
    _select_mode(hp, st, 0.0, 0.05, 3000.0, 3e6, 1e6, True)
    rng = np.random.default_rng(0)
    for k in range(1, 2000):          # 2 s of a load wandering inside the +-1000 N band (uniform +-950 N): no switch
        _select_mode(hp, st, k * 1e-3, 0.05, rng.uniform(-950.0, 950.0), 3e6, 1e6, False)
    assert st[S_SWITCHES] == 0
    for k in range(2000, 4000):       # a load flipping sign every 10 ms: at most one switch per dwell
        f = 3000.0 if (k // 10) % 2 else -3000.0
        _select_mode(hp, st, k * 1e-3, 0.05, f, 1e6, 1e6, False)
    assert st[S_SWITCHES] <= 2.0 / 0.15 + 1


@pytest.mark.parametrize("payload", sorted(PAPER))
def test_paper_experiment_targets(payload):
    """Max boom error <= 0.01 rad, pump energy during regeneration <= 1% of the cycle's, constant-pressure
    energy <= 70% of the four-way ARC's at comparable accuracy, one mode switch per cycle."""
    path = SCENARIOS / f"{PAPER[payload]}.toml"
    pv = Simulation(load_scenario(path)).run().summary
    four_way = Simulation(load_scenario(path, ['control.controller="4way-arc"'])).run().summary
    boom = pv["joints"]["boom"]
    assert pv["status"] == "completed" and pv["controller"] == "pv-arc"
    assert boom["max_abs_error_rad"] <= 0.01
    assert four_way["joints"]["boom"]["max_abs_error_rad"] <= 0.012          # comparable accuracy
    e = pv["energy"]
    assert e["per_mode_cp_J"].get("retract_overrunning_regeneration", 0.0) <= 0.01 * e["supply_cp_J"]
    assert boom["time_in_mode_s"]["retract_overrunning_regeneration"] > 3.0   # the lowering regenerates
    assert e["supply_cp_J"] <= 0.70 * four_way["energy"]["supply_cp_J"]
    assert boom["mode_switches"] == 1                                         # ER -> ROR, measured


def test_each_of_the_six_modes_is_exercised():
    seen = {}
    for extra in ([], ["control.pv-arc.modes.regen_on=1e7", "control.pv-arc.modes.regen_off=9e6"]):
        s = Simulation(load_scenario(SCENARIOS / "modes_tour.toml", extra)).run().summary
        for j in ("boom", "stick"):
            for mode, seconds in s["joints"][j]["time_in_mode_s"].items():
                seen[mode] = seen.get(mode, 0.0) + seconds
            # measured 0.0012 / 0.0027 both ways (paper: 0.04); the boom, held while the stick lets itself down,
            # was shaken to 0.0047 by a 12 Hz ring of the stick when EOR's head and rod flows took two velocities
            assert s["joints"][j]["max_abs_error_rad"] < {"boom": 0.002, "stick": 0.0035}[j], j
        # switches at what is measured, one per change of direction or load sign: the boom's load never
        # changes sign (1), the stick goes out and back (2); the dwell would allow 44
        assert s["joints"]["boom"]["mode_switches"] == 1
        assert s["joints"]["stick"]["mode_switches"] == 2
    for mode in MODE_NAMES[:6]:
        assert seen.get(mode, 0.0) >= 0.1, mode


@pytest.mark.parametrize("payload", sorted(PAPER))
def test_payload_estimate_moves_toward_the_truth_inside_its_bounds(payload):
    """An exciting trajectory (three full boom sweeps); the controller starts at 0 kg whatever the payload.
    The prediction-error law (the default) ends near the truth for 0, 22.7 and 45.4 kg alike."""
    truth = payload                                                   # kg
    sweeps = ",".join(f"{{t0={0.5 + 5 * k},t1={2.5 + 5 * k},q=0.6}},{{t0={3.0 + 5 * k},t1={5.0 + 5 * k},q=-0.4}}"
                      for k in range(3))
    r = Simulation(load_scenario(SCENARIOS / f"{PAPER[payload]}.toml", [
        "run.duration=15.0", f"task.trajectory.boom=[{sweeps}]"])).run()
    m_hat = r.column("ctrl.boom.payload_hat_kg")
    t = r.column("time_s")
    assert np.all((m_hat >= 0.0) & (m_hat <= 60.0))                  # projection bounds
    late = float(np.mean(m_hat[t > 7.5]))
    assert abs(late - truth) < 0.2 * 45.36                            # within 9 kg (measured: 1.8, 3.9, 6.2)
    if truth > 0.0:
        assert late > 0.5 * truth                                     # moved from 0 most of the way


def test_a_users_python_controller_runs_beside_ours(tmp_path, monkeypatch):
    """The interface without a compiled kernel: a plain-Python controller named by import path."""
    (tmp_path / "my_ctrl.py").write_text(
        "class Hold:\n"
        "    name = 'hold'\n"
        "    def __init__(self, params, info):\n"
        "        self.samples = 0\n"
        "    def reset(self, info):\n"
        "        pass\n"
        "    def step(self, t, sensors, volts):\n"
        "        self.samples += 1\n"
        "        volts[:, :] = 0.0\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    sim = Simulation(load_scenario(SCENARIOS / "valves_closed_hold.toml",
                                   ['control.controller="my_ctrl:Hold"', "run.duration=0.5"]))
    r = sim.run()
    assert r.summary["status"] == "completed" and sim.controller.samples == 501


#: what `controllers/` may use of mujoco: its URDF reader for the nominal drawing, never a model, data or step
MUJOCO_FOR_CONTROLLERS = {"MjSpec", "from_file", "mju_quat2Mat"}


def test_controllers_never_touch_the_plant():
    """Architecture: the controller package imports nothing of the plant (boomsim's hydraulics, model,
    co-simulation: of boomsim only its InputError, the array-layout bookkeeping, numba's cache folder, where
    a kernel compiled in a second process is waited for, and the exit-time release of a pythonfmu FMU's
    binary, which an FMU controller loads), and uses mujoco only to
    read the nominal URDF (no MjModel, MjData, compile or step)."""
    for path in (ROOT / "controllers").glob("*.py"):
        tree = ast.parse(path.read_text())
        names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        names |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        # of boomsim only the one-line input errors: no plant code (hydraulics, model, co-simulation), so the
        # controllers' valve and fluid model is their own datasheet model (controllers/valve_model.py)
        allowed = {"boomsim.errors", "boomsim.layout", "boomsim.jit_cache", "boomsim.fmi.unload"}
        assert all(n in allowed for n in names if n.split(".")[0] == "boomsim"), \
            f"{path.name} imports {sorted(n for n in names if n.startswith('boomsim') and n not in allowed)}"
        assert not any(isinstance(n, ast.ImportFrom) and n.module and n.module.startswith("mujoco")
                       for n in ast.walk(tree)), f"{path.name}: use mujoco.<name>, so its use is visible"
        used = {n.attr for n in ast.walk(tree)
                if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name) and n.value.id == "mujoco"}
        assert used <= MUJOCO_FOR_CONTROLLERS, f"{path.name} uses mujoco.{sorted(used - MUJOCO_FOR_CONTROLLERS)}"


def test_controller_rate_is_its_own_and_the_closed_loop_converges_in_the_plant_step():
    """Commands are held between 1 kHz samples while the plant steps at 0.25 ms: the same cycle results
    (closed-loop step-size convergence), and a 500 Hz controller is still within target."""
    # on ideal cartridges: on imperfect ones (paper_boom_50lb_imperfect_valves) pv-arc's extend runs in a
    # 28 Hz pressure oscillation whose energy moves with the step (2391 J at 1 ms, 2521 J at 0.25 ms: a limit
    # cycle, issue 9), not convergence
    base = Simulation(load_scenario(SCENARIOS / "paper_boom_50lb.toml", IDEAL_VALVES)).run().summary
    fine = Simulation(load_scenario(SCENARIOS / "paper_boom_50lb.toml", IDEAL_VALVES + ["run.dt=0.00025"])).run().summary
    slow = Simulation(load_scenario(SCENARIOS / "paper_boom_50lb.toml", ["run.control_rate=500.0"])).run().summary
    b, f = base["joints"]["boom"], fine["joints"]["boom"]
    # the max error is a ~2 mrad peak now; dt/4 may move it by a few tenths of a mrad: hold it to 10% of the target
    assert f["max_abs_error_rad"] == pytest.approx(b["max_abs_error_rad"], abs=0.1 * 0.01)
    assert fine["energy"]["supply_cp_J"] == pytest.approx(base["energy"]["supply_cp_J"], rel=0.02)
    assert slow["joints"]["boom"]["max_abs_error_rad"] <= 0.01


def test_three_joints_on_one_flow_limited_supply_hold_the_target():
    """Beyond the paper: swing, boom and stick move at once; the pump reaches its flow limit and the supply
    pressure sags, and every joint stays within 0.01 rad with at most three mode switches per motion segment
    (entering the motion, one load reversal, regeneration ending and resuming once; docs/arc-derivation.md sec. 5)."""
    r = Simulation(load_scenario(SCENARIOS / "three_joints_shared_supply.toml")).run()
    s = r.summary
    assert s["status"] == "completed"
    q_pump, p_supply = r.column("supply.q_pump_m3_s"), r.column("supply.p_Pa")
    q_max = 3.5e-4
    assert np.sum(q_pump > 0.99 * q_max) * 1e-3 > 0.2                # the flow limit is felt ...
    assert p_supply.min() < 6.996325e6 - 0.5e6                        # ... as a sag of the supply pressure
    for joint in ("swing", "boom", "stick"):
        j = s["joints"][joint]
        # a margin over what is measured (0.0008 / 0.0008 / 0.0034 rad; 1 switch each), not the 0.01
        # target: with the off-side reference ignoring the load's need the stick ran at 0.0099 and passed
        assert j["max_abs_error_rad"] <= {"swing": 0.0012, "boom": 0.0012, "stick": 0.0042}[joint], joint
        assert j["mode_switches"] <= 3, joint


def test_an_empty_stick_does_not_ring_on_its_torque_estimate():
    """The three-joint scenario without payload: the stick's inertia falls to 6.9 kg m^2 (29.5 with the 50 lb).
    T_n adapted at a fixed N m/rad rate then closed a loop z2 -> T_n at 38 rad/s with damping 0.33: the stick
    rang at 5 Hz, its flow bursts took the shared pump to its limit, the supply fell to 0.8 MPa and swing and
    stick left their references by 0.024 and 0.034 rad (measured). Adapted per unit inertia (`gamma_torque`),
    the corner is the same on every joint and payload: measured 0.0013 / 0.0018 / 0.0087 rad, supply >= 5.97 MPa."""
    r = Simulation(load_scenario(SCENARIOS / "three_joints_shared_supply.toml", ["plant.payload=0.0"])).run()
    assert r.summary["status"] == "completed"
    assert r.column("supply.p_Pa").min() > 5.0e6
    for joint, bound in (("swing", 0.003), ("boom", 0.003), ("stick", 0.012)):
        j = r.summary["joints"][joint]
        assert j["max_abs_error_rad"] < bound and j["mode_switches_per_segment_max"] == 1, joint


def test_a_light_stick_on_progressive_cartridges_moves_smoothly_and_leaves_the_pump_to_the_boom():
    """The three-joint scenario with a 0.4 kg payload on the sweeps' progressive cartridges. With the paper's
    measured velocity in the working flow A xdot (`flow_velocity_blend = 1`) and the datasheet's linear opening
    curve, the cartridges' flow error became an acceleration error rho ~5 times the velocity loop's
    (docs/arc-derivation.md sec. 3): the stick went stop-and-go at 3 Hz, its lurches drained the 21 L/min pump
    (supply down to 1.32 MPa) and the boom fell behind (measured 0.0033 / 0.0186 / 0.0256 rad). The defaults (the
    blend, the identified curve): 0.0014 / 0.0012 / 0.0049 rad, the supply at 5.45 MPa at least (the pump at its
    limit, as on the nominal scenario). Each alone: the blend 0.0087 on the stick, the curve 0.0215."""
    light = ["plant.payload=0.4", "hydraulics.valves.characteristic=[0.0, 0.1, 0.26, 0.46, 0.71, 1.0]"]
    paper_law = ["control.pv-arc.gains.flow_velocity_blend=1.0", "control.pv-arc.gains.identification_shape_variance=0",
                 "control.pv-arc.gains.identification_deadband_variance=0"]
    paper, default = (Simulation(load_scenario(SCENARIOS / "three_joints_shared_supply.toml", light + extra)).run()
                      for extra in (paper_law, []))
    assert paper.summary["status"] == default.summary["status"] == "completed"
    assert paper.column("supply.p_Pa").min() < 2.0e6
    assert paper.summary["joints"]["stick"]["max_abs_error_rad"] > 0.02
    assert paper.summary["joints"]["boom"]["max_abs_error_rad"] > 0.012
    assert default.column("supply.p_Pa").min() > 5.0e6
    for joint, bound in (("swing", 0.0025), ("boom", 0.002), ("stick", 0.0065)):
        assert default.summary["joints"][joint]["max_abs_error_rad"] < bound, joint


@pytest.mark.parametrize("scale", [0.5, 1.0, 2.0, 3.0])
def test_the_coulomb_estimate_follows_the_light_sticks_seal_friction(scale):
    """The three-joint scenario with the stick's seal friction (viscous, Coulomb, breakaway) scaled: its
    Coulomb estimate (docs/arc-derivation.md sec. 2, from 150 N) ends at the plant's Coulomb force within 25 N
    or 15 %, whichever is larger (measured at x0.5 / 1 / 2 / 3: 29 / 82 / 182 / 329 N against 50 / 100 / 200 /
    300; a term fixed at 150 N misses all but one by more). At x3 the estimate takes the stick's worst error,
    at the start of its lowering, below 0.85 of the fixed term's (measured 0.0036 rad)."""
    sets = [f"hydraulics.cylinders.stick.{k}={v * scale}"
            for k, v in (("viscous_friction", 2000.0), ("coulomb_friction", 100.0), ("breakaway_friction", 150.0))]
    r = Simulation(load_scenario(SCENARIOS / "three_joints_shared_supply.toml", sets)).run()
    assert r.summary["status"] == "completed"
    f_c = r.column("ctrl.stick.coulomb_friction_hat_N")[-1]
    assert abs(f_c - 100.0 * scale) < max(25.0, 0.15 * 100.0 * scale), f_c
    if scale == 3.0:
        fixed = Simulation(load_scenario(SCENARIOS / "three_joints_shared_supply.toml",
                                         sets + ["control.pv-arc.gains.gamma_coulomb=0"])).run()
        assert fixed.column("ctrl.stick.coulomb_friction_hat_N")[-1] == 150.0
        error = r.summary["joints"]["stick"]["max_abs_error_rad"]
        assert error < 0.85 * fixed.summary["joints"]["stick"]["max_abs_error_rad"] and error < 0.004


def _sweep_plant(sweep, sample, controller="pv-arc", overrides=()):
    """One plant sample of a shipped sweep, as the sweep runs it, with `--set`-style overrides on top."""
    import copy
    from boomsim.scenario import apply_override, scenario_from_table
    from boomsim.sweep import expand, load_sweep
    path = ROOT / "sweeps" / f"{sweep}.toml"
    run = next(r for r in expand(load_sweep(path), validate=False) if r.sample == sample and r.controller == controller)
    raw = copy.deepcopy(run.raw)
    for assignment in overrides:
        apply_override(raw, assignment)
    return scenario_from_table(raw, path)


@pytest.mark.slow
def test_the_four_way_arc_shares_the_blended_flow_term():
    """Sample 161 of sweeps/plant_uncertainty.toml on the baselines' spool (12.7 Hz): with the paper's measured
    velocity in its flow term the four-way ARC missed by 0.037 rad and cycled at rest at 169 W with the Coulomb
    term fixed; with it adapted, 0.029 rad and 6.4 W; with pv-arc's blend (the same gains) 0.012 rad and 3.0 W
    (measured)."""
    out = {kappa: Simulation(_sweep_plant("plant_uncertainty", 161, "4way-arc",
                                          [f"control.4way-arc.gains.flow_velocity_blend={kappa}"])).run().summary
           for kappa in (1.0, 0.7)}
    assert out[1.0]["joints"]["boom"]["max_abs_error_rad"] > 0.025
    assert out[0.7]["joints"]["boom"]["max_abs_error_rad"] < 0.015 and out[0.7]["hold"]["supply_cp_W"] < 5.0
    assert out[0.7]["hold"]["supply_cp_W"] < out[1.0]["hold"]["supply_cp_W"]


def test_tip_force_disturbance_is_rejected():
    """A scripted +-150 N at the tip (unknown to the controller) while holding and moving: boom within 0.01 rad."""
    s = Simulation(load_scenario(SCENARIOS / "disturbance_tip_push.toml")).run().summary
    assert s["status"] == "completed"
    assert s["joints"]["boom"]["max_abs_error_rad"] <= 0.01


def test_the_field_reference_lists_every_controller_field_with_its_default():
    """The documentation's gain and mode tables are the code's GAINS and MODES (names, units, ranges, defaults)."""
    from controllers.arc import GAINS
    page = (ROOT / "docs" / "reference" / "fields.md").read_text()
    for table in (GAINS, MODES):
        for key, (_, unit, default, lo, hi, *_rest) in table.items():
            assert f"| `{key}` | {unit} | [{lo:g}, {hi:g}] | {default:g} |" in page, key


def test_offside_adaptation_holds_while_regeneration_vents_the_rod():
    """Issue 9: in retract-overrunning regeneration valve 5 vents the rod, and theta_Q (eq. 18) integrated
    p2 - P_ref there up to its bound: on the next cycles the rod sat 114 kPa above its reference while
    extending. Held in that mode, theta_Q ends at 1 % of its bound and the rod is regulated every cycle."""
    from controllers.arc_kernel import S_QR, S_SIZE
    sim = Simulation(load_scenario(SCENARIOS / "paper_boom_50lb.toml", ["run.duration=30.0", "task.period=10.0"]))
    r = sim.run()
    boom = list(sim.plant.names).index("boom")
    theta_q = sim.controller.kernel_state[boom * S_SIZE + S_QR]
    assert abs(theta_q) < 0.1 * 3.0e-5, theta_q                     # measured 6e-7 (was at the bound, -3e-5)
    t = r.column("time_s")
    err = r.column("boom.p_rod_Pa") - r.column("ctrl.boom.p_offside_ref_Pa")
    for cycle in range(3):
        sel = (t > 10.0 * cycle + 1.0) & (t < 10.0 * cycle + 3.0)    # extending: the rod is the off-side
        assert abs(np.mean(err[sel])) < 30e3, (cycle, np.mean(err[sel]))   # measured -5 / -3 / -5 kPa


#: Pa, margins over the measured RMS of (off-side pressure - reference) on the modes tour: extend resistive
#: 27 / 93 kPa (boom / stick: the stick's 0.1 s in it as its move starts), extend overrunning 171 kPa (stick),
#: retract resistive 21 kPa (stick), retract overrunning 62 kPa (boom); the reference is 0.5 MPa and up. The
#: loop's gain is set on the nominal beta (robust to the estimate): on this plant's softer oil it is looser
#: than on beta_hat (it was 37 / 55, 128, 20, 44 kPa)
OFFSIDE_RMS_BOUND = {"extend_resistive": 120e3, "extend_overrunning": 220e3, "retract_resistive": 35e3,
                     "retract_overrunning": 90e3}

#: the modes tour without regeneration visits the four non-regenerative modes (with it, ER, RR, EOR, ROR)
NO_REGENERATION = "control.pv-arc.modes.regen_on=1e7"


def _tour(*overrides):
    r = Simulation(load_scenario(SCENARIOS / "modes_tour.toml", list(overrides))).run()
    return r, {c: r.column(c) for c in r.columns}


def test_the_papers_valve_sets_use_only_their_two_cartridges():
    """modes.reverse_flow_threshold large: sec. 3.1's sets. Extending, valve 2 feeds the head and valve 5
    drains the rod; retracting, valve 4 and valve 1; "the remaining three valves are closed". Over the modes
    tour, every sample of those modes (by flow sign, the default, the other two open too: README)."""
    from controllers.arc import MODE_NAMES
    r, sig = _tour("control.pv-arc.modes.reverse_flow_threshold=1.0", NO_REGENERATION)
    shut = {"extend_resistive": (1, 3, 4), "extend_overrunning": (1, 3, 4),
            "retract_resistive": (2, 3, 5), "retract_overrunning": (2, 3, 5)}
    seen = set()
    for joint in ("boom", "stick"):
        mode = sig[f"ctrl.{joint}.mode"]
        for name, valves in shut.items():
            rows = mode == MODE_NAMES.index(name)
            if rows.any():
                seen.add(name)
            for v in valves:
                assert np.all(sig[f"{joint}.u_v{v}_V"][rows] == 0.0), (joint, name, v)
    assert seen == set(shut)


def test_off_side_pressure_follows_its_reference_in_each_mode():
    """The pressure ARC (eqs. 6-18) holds the off-side chamber (the rod when the head works: extend
    resistive, retract overrunning; the head otherwise) on its reference in every mode it runs in, after
    the 50 ms of each switch's (and each hold's end's) bumpless approach. Bounds: margins over the measured
    RMS per mode."""
    rms = {}
    for regen in (True, False):
        r, sig = _tour(*([] if regen else [NO_REGENERATION]))
        _offside_rms(sig, rms)
    assert {name for _, name in rms} >= {"extend_resistive", "extend_overrunning", "retract_resistive",
                                         "retract_overrunning"}
    for key, value in rms.items():
        assert value < OFFSIDE_RMS_BOUND[key[1]], (key, value)


def _offside_rms(sig, rms):
    """RMS of (off-side pressure - its reference) per (joint, mode), outside the 50 ms after each switch and
    outside the in-position hold (its valves are shut: nothing regulates)."""
    from controllers.arc import MODE_NAMES
    t = sig["time_s"]
    for joint in ("boom", "stick"):
        mode = sig[f"ctrl.{joint}.mode"].astype(int)
        settled = np.ones(len(t), bool)
        holding = sig[f"ctrl.{joint}.holding"]
        for ts in t[1:][(np.diff(mode) != 0) | (np.diff(holding) < 0)]:      # a switch, or the hold's end
            settled &= ~((t >= ts) & (t < ts + 0.05))
        for k, name in enumerate(MODE_NAMES[:5]):
            rows = (mode == k) & settled & (holding == 0.0)
            if name == "extend_overrunning_regeneration" or rows.sum() < 50:
                continue
            head_works = name in ("extend_resistive", "retract_overrunning")
            off = sig[f"{joint}.p_rod_Pa" if head_works else f"{joint}.p_head_Pa"]
            rms[(joint, name)] = float(np.sqrt(np.mean((off[rows] - sig[f"ctrl.{joint}.p_offside_ref_Pa"][rows]) ** 2)))


def test_a_mode_switch_hands_the_force_over_bumplessly():
    """At each switch of the modes tour the cylinder force stays near its command: the largest |F - F_d| in
    the 50 ms after a switch (measured 643 N boom, 249 N stick) is within twice the 99th percentile away from
    switches (518 N, 224 N) plus 200 N; a reset of the off-side reference or of the force loop would show
    as kilonewtons."""
    r, sig = _tour()
    t = sig["time_s"]
    for joint in ("boom", "stick"):
        mode = sig[f"ctrl.{joint}.mode"].astype(int)
        err = np.abs(sig[f"ctrl.{joint}.force_N"] - sig[f"ctrl.{joint}.force_cmd_N"])
        switch_t = t[1:][np.diff(mode) != 0]
        assert len(switch_t) >= 1
        near = np.zeros(len(t), bool)
        for ts in switch_t:
            near |= (t >= ts) & (t < ts + 0.05)
        active = np.isfinite(err) & (t > 0.5)
        assert err[near & active].max() < 2.0 * np.percentile(err[~near & active], 99) + 200.0, joint


SLOW_POPPETS = "hydraulics.valves.bandwidth=12.0"         # half the datasheet's 25 Hz: 2 zeta w_n = 121 1/s


def _paper(*overrides):
    r = Simulation(load_scenario(SCENARIOS / "paper_boom_50lb.toml", list(overrides))).run()
    return r, r.summary


def test_poppets_half_as_fast_as_the_datasheet_do_not_cycle():
    """With 12 Hz poppets the force loop (gain 160 1/s with its backstepping part) is past the
    Routh bound 2 zeta w_n = 121 1/s. Each of the three measures counts: without the hold and the ripple
    detector the boom draws 153 W at rest (a 16 Hz pressure cycle), with the detector alone 42 W, with both
    none; tracking stays within 0.0027 rad and the cycle's energy within 1.4 % of the nominal plant's (measured)."""
    _, nominal = _paper()
    r, both = _paper(SLOW_POPPETS)
    _, detector = _paper(SLOW_POPPETS, "control.pv-arc.modes.hold_band=0")
    _, neither = _paper(SLOW_POPPETS, "control.pv-arc.modes.hold_band=0",
                        "control.pv-arc.gains.oscillation_pressure=0")
    assert neither["hold"]["supply_cp_W"] > 90.0                               # measured 153 W
    assert detector["hold"]["supply_cp_W"] < 0.5 * neither["hold"]["supply_cp_W"]   # measured 42 W
    assert both["hold"]["supply_cp_W"] < 2.0                                   # measured 0
    assert max(s["joints"]["boom"]["max_abs_error_rad"] for s in (both, detector, neither)) < 0.005
    assert both["energy"]["supply_cp_J"] < 1.04 * nominal["energy"]["supply_cp_J"]     # 2175 against 2145 J
    assert np.nanmin(r.column("ctrl.boom.loop_gain_scale")) < 0.35       # detuned: measured 0.28 (detune_min 0.25)


def test_the_ripple_detector_leaves_the_datasheet_plant_alone():
    """On the paper's plant (datasheet poppets) the gains stay full: the detector sees no ripple."""
    r, _ = _paper()
    assert np.all(r.column("ctrl.boom.loop_gain_scale") == 1.0)


def test_a_joint_in_position_holds_with_its_valves_shut_and_leaves_the_hold_when_pushed():
    """The reference at rest, the boom within half the hold band: every cartridge at 0 V (measured: 99.97 %
    of the rest time held, the rest is the settling after each move). The shut valves are stiff: the
    disturbance scenario's 150 N at the tip deflects the held boom by 0.6 mrad (oil compliance), within the
    default band; with a 0.3 mrad band the push's reversal takes it out and control resumes."""
    r, s = _paper()
    t, holding = r.column("time_s"), r.column("ctrl.boom.holding")
    rest = (t < 0.5) | ((t > 3.5) & (t < 5.5)) | (t > 8.5)
    assert holding[rest].mean() > 0.99 and not np.any(holding[~rest & (t > 0.6) & (t < 3.4)])
    volts = sum(np.abs(r.column(f"boom.u_v{c}_V")) for c in range(1, 6))
    assert np.all(volts[holding == 1.0] == 0.0)
    assert s["hold"]["supply_cp_W"] < 0.1                                      # measured 0.02 W
    path = SCENARIOS / "disturbance_tip_push.toml"
    for band, leaves in ((2e-3, False), (3e-4, True)):
        pushed = Simulation(load_scenario(path, [f"control.pv-arc.modes.hold_band={band}"])).run()
        t, holding = pushed.column("time_s"), pushed.column("ctrl.boom.holding")
        during = (t > 1.0) & (t < 3.0)                                         # the push, the boom at rest
        assert holding[t < 1.0][-1] == 1.0 and np.any(np.diff(holding[during]) < 0) == leaves, band
        assert pushed.summary["joints"]["boom"]["max_abs_error_rad"] < 0.005       # measured 0.0027 both


def test_a_joint_left_at_rest_holds_where_it_settled_and_leaves_that_hold_when_pushed():
    """`hold_settle_time` (0.5 s): a joint the reference has left at rest that long enters the hold within
    `detune_band` (a stick with stiff seals creeping to its reference by stick-slip drew 34 W at rest on the
    three-joint sweep, seed 7: 25 W since), and leaves it when its error moves `hold_band` from where it was held."""
    from controllers.arc import GAINS
    from controllers.arc_kernel import J_SIZE, S_HOLD, S_LAM, S_ZF, S_ZFD, S_ZHOLD, _hold
    hp, st = _selector()
    st[S_LAM] = 1.0                                     # gains not lowered (the detector's widening is apart)
    jp = np.zeros(J_SIZE)
    for idx, _, default, *_ in GAINS.values():
        jp[idx] = default
    z = 0.004                                           # 4 mrad off, still: outside half the 2 mrad band
    st[S_ZF], st[S_ZFD] = z, 0.0
    assert not _hold(hp, jp, st, z, 0.01, 0.0)          # moving
    assert not _hold(hp, jp, st, z, 0.0, 0.4)           # at rest 0.4 s: not yet
    assert _hold(hp, jp, st, z, 0.0, 0.6) and st[S_ZHOLD] == z
    st[S_ZF] = z + 0.0015
    assert _hold(hp, jp, st, z + 0.0015, 0.0, 0.7)      # moved 1.5 mrad: held
    st[S_ZF] = z + 0.0025
    assert not _hold(hp, jp, st, z + 0.0025, 0.0, 0.8) and st[S_HOLD] == 0.0     # 2.5 mrad: a push
    hp[MODES["hold_settle_time"][0]] = 0.0
    st[S_ZF] = z
    assert not _hold(hp, jp, st, z, 0.0, 5.0)           # off: never within half the band


def test_the_hold_is_entered_within_half_its_band_only():
    """A still joint at rest enters the hold only within half of `hold_band` (the other half is the room it
    leaves for the load settling on the oil), and stays in it out to the whole band."""
    from controllers.arc import GAINS
    from controllers.arc_kernel import J_SIZE, S_HOLD, S_LAM, S_ZF, S_ZFD, _hold
    hp, st = _selector()
    hp[MODES["hold_settle_time"][0]] = 0.0                 # the settled hold's wider entry apart
    band = hp[MODES["hold_band"][0]]
    st[S_LAM] = 1.0
    jp = np.zeros(J_SIZE)
    for idx, _, default, *_ in GAINS.values():
        jp[idx] = default
    for z in (0.55 * band, 0.9 * band, -0.7 * band):       # between half and all of the band: not entered
        st[S_ZF], st[S_ZFD], st[S_HOLD] = z, 0.0, 0.0
        assert not _hold(hp, jp, st, z, 0.0, 1.0), z / band
    st[S_ZF] = 0.45 * band
    assert _hold(hp, jp, st, 0.45 * band, 0.0, 1.0)
    st[S_ZF] = 0.9 * band                                  # once in, held out to the whole band
    assert _hold(hp, jp, st, 0.9 * band, 0.0, 1.1)
    st[S_ZF] = 0.5 * band
    st[S_ZFD] = 2.0 * hp[MODES["hold_speed"][0]]           # moving too fast: not entered
    st[S_HOLD] = 0.0
    assert not _hold(hp, jp, st, 0.3 * band, 0.0, 1.2)


def test_the_pid_integrates_only_while_its_command_is_unsaturated():
    """Anti-windup: the PID's integrator grows while its command is inside +-1 and stops while it saturates
    (a fast boom move saturates it; a wound-up integrator overshoots afterwards)."""
    from controllers.arc_kernel import S_INT, S_SIZE
    from controllers.base import SensorReadings
    sim = Simulation(load_scenario(SCENARIOS / "paper_boom_50lb.toml", ["control.controller=pid"]))
    ctl, info = sim.controller, sim.info
    ctl.reset(info)
    boom = info.joints.index("boom")
    sensors = SensorReadings(len(info.joints))
    sensors.q[:] = [0.0, -0.3, -1.6]
    sensors.p_head[:], sensors.p_rod[:], sensors.values[-1] = 3e6, 1e6, 7e6
    volts = np.zeros((len(info.joints), 5))
    integ = lambda: ctl.kernel_state[boom * S_SIZE + S_INT]  # noqa: E731
    dt = info.control_dt
    ctl.step(0.0, sensors, volts)
    # a small error (the reference just started): unsaturated, the integrator grows
    for k in range(1, 40):
        ctl.step(0.5 + k * dt, sensors, volts)
    small = integ()
    assert small > 0.0
    # the rig stuck at -0.3 rad while the reference runs on to 0.4 rad: the command saturates
    ctl.step(2.5, sensors, volts)
    wound = integ()
    for k in range(1, 200):
        ctl.step(2.5 + k * dt, sensors, volts)
    assert abs(volts[boom, 0]) > 0.0
    assert integ() == wound                                 # held while saturated


def test_the_summary_hold_power_and_switches_per_move_are_the_signals():
    """summary.hold is the mean supply power over the rows whose reference did not change over a control
    period; mode_switches_per_segment_max counts the switches from one move's start to the next's."""
    r, s = _paper("control.pv-arc.modes.hold_band=0")
    ref, power = r.column("ctrl.boom.q_ref_rad"), r.column("supply.power_cp_W")
    rest = np.concatenate([[True], ref[1:] == ref[:-1]])
    assert s["hold"]["supply_cp_W"] == pytest.approx(power[rest].mean(), rel=1e-12)
    assert s["hold"]["time_s"] == pytest.approx(rest.sum() * 1e-3)
    mode = r.column("ctrl.boom.mode")
    starts = np.nonzero(~rest[1:] & rest[:-1])[0] + 1                        # each move's first row
    per_move = [np.count_nonzero(np.diff(mode[a:b])) for a, b in zip([0, *starts], [*starts, len(mode)])]
    assert s["joints"]["boom"]["mode_switches_per_segment_max"] == max(per_move) == 1


def test_the_kernels_arrays_are_declared_and_their_doc_is_current():
    """Issue 9: the ARC kernel's parameter, state and telemetry offsets come from one declaration each
    (boomsim.layout); the GAINS and MODES tables point at the fields declared for them, with the same unit,
    and controllers/KERNEL_LAYOUT.md is what the declarations say."""
    import controllers.arc_kernel as k
    from boomsim.layout import Layout
    from controllers.arc import GAINS
    assert (ROOT / "controllers" / "KERNEL_LAYOUT.md").read_text() == k.layout_doc()
    assert k.TELEMETRY == k.TELE.names() and k.T_SIZE == len(k.TELEMETRY)
    for table, layout, section in ((GAINS, k.JOINT, "gains"), (MODES, k.HEADER, "modes")):
        fields = {f.offset: f for f in layout.fields}
        for name, (index, unit, *_rest) in table.items():
            if name in ("identification_noise", "identification_covariance", "identification_shape_variance",
                        "identification_deadband_variance"):
                assert k.J_HE <= index < k.J_HE + k.J_HE_SIZE        # inside the hydraulic estimator's block
                continue
            assert fields[index].meaning == f"{section}.{name}" and fields[index].unit == unit, name
    for layout in (k.HEADER, k.JOINT, k.STATE, k.TELE):              # contiguous, nothing counted twice
        assert [f.offset for f in layout.fields] == list(np.cumsum([0] + [f.size for f in layout.fields[:-1]]))
    with pytest.raises(ValueError, match="repeated"):
        Layout("X_", [("a", 1, "1", ""), ("a", 1, "1", "")])


def test_a_joint_pushed_out_of_position_at_rest_gets_its_full_gains_back():
    """The ripple detector lowers the loop gains at rest; a joint then displaced by more than
    `detune_band` (0.01 rad) gets them back. Sample 124 of sweeps/three_joints_uncertainty.toml: the flow-limited
    pump sags to 0.5 MPa, and with the gains left low the stick fell 0.33 rad during a common rest
    (measured; now 0.086 rad, its largest error over the cycle, in motion: 0.049 with full gains while moving,
    `detune_motion_min` = 1)."""
    s = Simulation(_sweep_plant("three_joints_uncertainty", 124)).run().summary
    assert s["status"] == "completed"
    assert s["joints"]["stick"]["max_abs_error_rad"] < 0.1


@pytest.mark.parametrize("regen_off, exit_time, switches", [(None, None, 1), (1e5, 0.0, 3), (1e5, None, 1)])
def test_regeneration_rides_out_a_dip_of_the_cross_port_drop(regen_off, exit_time, switches):
    """Sample 161 of sweeps/plant_uncertainty_extended.toml, lowered with the paper's split of the head's outflow
    over valves 3 and 1: mid-lowering the cross port's drop dips below 1 bar. With `regen_off` at 1 bar (the old
    default) the selector left regeneration and came back (3 switches in the move, +2 J); with the default (0)
    it stays: one switch per cycle, the error unchanged (both measured; over the sweep's 200 plants, 15 against
    2 with more than two switches). Sample 14, the first such plant, now leaves through the forced exit as well:
    with T_n adapted per unit inertia its lowering rings at 8 Hz and the drop reverses. The drop the exit sees
    is now low-passed over `regen_exit_time` (20 ms): with it, regen_off at 1 bar rides the dip out as well."""
    modes = {"regeneration_excess_valve1": 1.0, "regen_off": regen_off, "regen_exit_time": exit_time}
    s = Simulation(_sweep_plant("plant_uncertainty_extended", 161, overrides=[
        f"control.pv-arc.modes.{k}={v}" for k, v in modes.items() if v is not None])).run().summary
    boom = s["joints"]["boom"]
    assert boom["mode_switches"] == switches and boom["mode_switches_per_segment_max"] == switches
    # measured 0.0033 both ways with the paper's flow term (flow_velocity_blend = 1); 0.0052 with the default,
    # at the end of the raise on these 12.7 Hz poppets
    assert boom["max_abs_error_rad"] < 0.006


@pytest.mark.parametrize("exit_time, switches", [(None, 1), (0.0, 2)])
def test_a_lowering_that_starts_with_a_ring_stays_in_regeneration(exit_time, switches):
    """Sample 128 of sweeps/plant_uncertainty.toml (10.4 Hz poppets at zeta 0.40): each lowering starts with a
    20 Hz ring of the head pressure whose dips touch the vented rod's for a few ms. On the drop itself the
    selector leaves regeneration there (it came back 0.15 s later, twice, 6 switches in the move, until a forced
    exit was made final for the motion: now 2, and the rest of the lowering is pumped, 4555 J against 3503);
    on the drop low-passed over `regen_exit_time` (20 ms) it stays: 1, the error unchanged (0.0095 rad both,
    measured; 0.0051 with the datasheet's opening curve, not identified: the slowest poppets of the set bias the
    identified curve)."""
    overrides = [] if exit_time is None else [f"control.pv-arc.modes.regen_exit_time={exit_time}"]
    boom = Simulation(_sweep_plant("plant_uncertainty", 128, overrides=overrides)).run().summary["joints"]["boom"]
    assert boom["mode_switches"] == switches and boom["mode_switches_per_segment_max"] == switches
    assert boom["max_abs_error_rad"] < 0.011


def test_a_joint_whose_gains_reached_their_floor_holds_a_few_mrad_off_instead_of_hunting():
    """Sample 128 of sweeps/plant_uncertainty.toml (10.4 Hz poppets at zeta 0.40: 2 zeta w_n = 52 1/s, below
    even the floored loop's gain): the joint hunted about its reference at rest (170 W, measured) and never
    came within half of `hold_band`. With the ripple detector at its floor the hold band widens to
    `detune_band`: measured 1.8 W at rest, error 0.0095 rad (4.4 W and 0.0070 rad with the datasheet's opening
    curve, not identified)."""
    s = Simulation(_sweep_plant("plant_uncertainty", 128)).run().summary
    assert s["hold"]["supply_cp_W"] < 15.0
    assert s["joints"]["boom"]["max_abs_error_rad"] < 0.011


def test_the_ripple_detector_lowers_the_loop_gains_no_further_than_their_floor():
    """_detune: while the force error's ripple stays above oscillation_pressure, lambda falls with time
    constant detune_time, and stops at detune_min (the backstepping's own feedback stays in the loop)."""
    from controllers.arc import GAINS
    from controllers.arc_kernel import J_SIZE, S_LAM, _detune
    jp = np.zeros(J_SIZE)
    for idx, _, default, *_ in GAINS.values():
        jp[idx] = default
    _, st = _selector()
    st[S_LAM] = 1.0
    ripple = 10.0 * GAINS["oscillation_pressure"][2]
    lam = [_detune(jp, st, ripple * (-1.0) ** k, k == 0, 1e-3) for k in range(20000)]      # 20 s of ripple
    assert lam[-1] == GAINS["detune_min"][2] and min(lam) == GAINS["detune_min"][2]
    assert lam[100] < 1.0                                                                  # it did fall
