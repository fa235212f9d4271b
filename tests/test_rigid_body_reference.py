"""The arm's rigid body against Pinocchio, an independent dynamics library reading the same URDF.

Pinocchio (the `pin` wheel) builds its own model of `purdue_arm.urdf`; the bodies boomsim adds at build time
(each cylinder's moving mass on its rod pin, the payload below the mount) are appended to it from their
documented definitions, not from MuJoCo's compiled model. At random poses and velocities the joint-space
mass matrix, the gravity torques and the Coriolis/centrifugal terms must agree to 1e-9 relative.
The controllers' nominal model is compared too, with its documented simplifications as tolerances.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from boomsim.cosim import Plant
from boomsim.model import ARM_JOINTS
from boomsim.scenario import load_scenario
from conftest import NO_PORT_VALVES, SCENARIOS

pin = pytest.importorskip("pinocchio", reason="the `pin` wheel (test extra) is not installed")

PAYLOAD_OFFSET = np.array([0.0, 0.0, -0.06])    # m, the payload's centre in the mount frame (model.build_arm)
PAYLOAD_RADIUS_OF_GYRATION2 = 0.4 * 0.05 ** 2  # m^2, the payload's inertia per kg (a 10 cm sphere)
REL = 1e-9


def _append(pmodel, frame: str, mass: float, inertia_per_kg: float, offset) -> None:
    """A point-like body of `mass` [kg] at `offset` [m] in URDF link `frame`, inertia mass * inertia_per_kg."""
    f = pmodel.frames[pmodel.getFrameId(frame)]
    inertia = pin.Inertia(mass, np.zeros(3), np.eye(3) * mass * inertia_per_kg)
    pmodel.appendBodyToJoint(f.parentJoint, inertia, f.placement * pin.SE3(np.eye(3), np.asarray(offset, float)))


def pinocchio_arm(scenario, payload_kg: float, moving_masses: bool = True, payload_offset=PAYLOAD_OFFSET,
                  payload_inertia: bool = True):
    pmodel = pin.buildModelFromUrdf(str(scenario.urdf))
    if moving_masses:
        for j in ARM_JOINTS:
            m_rod = scenario.hydraulics.cylinders[j].moving_mass
            if m_rod > 0.0:
                _append(pmodel, f"{j}_cyl_rod", m_rod, 1e-6, [0.0, 0.0, 0.0])
    if payload_kg > 0.0:
        _append(pmodel, "payload_mount", payload_kg, PAYLOAD_RADIUS_OF_GYRATION2 if payload_inertia else 0.0,
                payload_offset)
    assert tuple(pmodel.names[1:]) == ARM_JOINTS          # q in the same order as MuJoCo's
    return pmodel


def _pin_terms(pmodel, pdata, q, v):
    g = pin.computeGeneralizedGravity(pmodel, pdata, q)
    mass = pin.crba(pmodel, pdata, q)
    mass = np.triu(mass) + np.triu(mass, 1).T              # crba fills the upper triangle
    coriolis = pin.rnea(pmodel, pdata, q, v, np.zeros_like(v)) - g
    return g, mass, coriolis


def _mujoco_terms(m, d, q, v):
    d.qpos[:] = q
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)
    g = d.qfrc_bias.copy()
    mass = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, mass)
    d.qvel[:] = v
    mujoco.mj_forward(m, d)
    return g, mass, d.qfrc_bias - g


def _random_states(m, rng, n):
    lo_hi = [m.jnt_range[m.joint(j).id] for j in ARM_JOINTS]
    for _ in range(n):
        yield np.array([rng.uniform(lo, hi) for lo, hi in lo_hi]), rng.normal(0.0, 1.0, 3)


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


@pytest.mark.parametrize("payload_kg", [0.0, 22.68, 45.36])
@pytest.mark.parametrize("moving_mass", [True, False])
def test_mujoco_plant_matches_pinocchio(payload_kg, moving_mass):
    """The plant as a run builds it (`Plant`), against Pinocchio on the same URDF plus the same added bodies:
    gravity, mass matrix and Coriolis terms within 1e-9 relative at 40 random poses and velocities. A
    payload's centre of mass placed at twice its offset (MuJoCo copying the body's `pos` into `ipos`) is
    13 N m off on the boom at 22.7 kg."""
    overrides = [f"plant.payload={payload_kg}"]
    if not moving_mass:
        overrides += [f"hydraulics.cylinders.{j}.moving_mass=0.0" for j in ARM_JOINTS]
    scenario = load_scenario(SCENARIOS / "paper_boom_50lb.toml", overrides)
    plant = Plant(scenario)
    m, d = plant.model, plant.data
    pmodel = pinocchio_arm(scenario, payload_kg, moving_masses=moving_mass)
    pdata = pmodel.createData()
    worst = np.zeros(3)
    for q, v in _random_states(m, np.random.default_rng(7), 40):
        ours = _mujoco_terms(m, d, q, v)
        ref = _pin_terms(pmodel, pdata, q, v)
        worst = np.maximum(worst, [_rel(a, b) for a, b in zip(ours, ref)])
    assert np.all(worst < REL), f"gravity, mass matrix, Coriolis: worst relative errors {worst}"


def test_added_bodies_have_their_centre_of_mass_where_the_model_puts_it():
    """Every inertial frame of the compiled plant: a URDF link's centre of mass where its <inertial> says
    (yourdfpy's reading), and each body boomsim adds centred on its own frame."""
    import yourdfpy

    scenario = load_scenario(SCENARIOS / "paper_boom_50lb.toml")
    plant = Plant(scenario)
    m, d = plant.model, plant.data
    d.qpos[:] = [0.3, 0.2, -1.5]
    mujoco.mj_forward(m, d)
    urdf = yourdfpy.URDF.load(str(scenario.urdf), load_meshes=False, build_collision_scene_graph=False)
    urdf.update_cfg(dict(zip(ARM_JOINTS, d.qpos)))
    checked = 0
    for b in range(1, m.nbody):
        name = m.body(b).name
        if name in urdf.link_map and urdf.link_map[name].inertial is not None:
            origin = urdf.link_map[name].inertial.origin
            com_urdf = urdf.get_transform(name, "base_link") @ (np.eye(4) if origin is None else origin)
            if m.body_mass[b] > 0.0:
                np.testing.assert_allclose(d.xipos[b], com_urdf[:3, 3], atol=1e-12, err_msg=name)
                checked += 1
    for name in ("payload", *(f"{j}_cyl_moving_mass" for j in ARM_JOINTS)):
        b = m.body(name).id
        np.testing.assert_allclose(d.xipos[b], d.xpos[b], atol=1e-15, err_msg=name)
    # the payload sits 6 cm below the mount, along the mount's own z
    mount, payload = m.body("payload_mount").id, m.body("payload").id
    np.testing.assert_allclose(d.xpos[payload], d.xpos[mount] + d.xmat[mount].reshape(3, 3) @ PAYLOAD_OFFSET,
                               atol=1e-15)
    assert checked >= 4                          # turret, boom, stick, mount at least


@pytest.mark.parametrize("payload_kg", [0.0, 45.36])
def test_controllers_nominal_rigid_body_against_pinocchio(payload_kg):
    """The controllers' nominal model (`controllers.nominal`, eq. 1) from the URDF alone, against Pinocchio.

    Its documented simplifications are the tolerances: boom and stick gravity, their inertias and the
    boom-stick coupling are exact for the URDF with the payload as a point at the mount (1e-9); the swing
    inertia sums the links at their horizontal radii (measured within 9.4 % empty, 4.2 % at 100 lb; 10 %);
    the plant's payload, 6 cm below the mount with a sphere's inertia, differs from that point by at most
    m_L g 0.06 in gravity; the cylinders' moving masses are not in it."""
    from controllers.arc_kernel import coupling_inertia, rigid_body
    from controllers.nominal import GRAVITY, rigid_body_row

    scenario = load_scenario(SCENARIOS / "paper_boom_50lb.toml")
    rb = rigid_body_row(scenario.urdf)
    point = pinocchio_arm(scenario, payload_kg, moving_masses=False, payload_offset=[0.0, 0.0, 0.0],
                          payload_inertia=False)
    plant_like = pinocchio_arm(scenario, payload_kg, moving_masses=False)
    dp, dq = point.createData(), plant_like.createData()
    m = Plant(scenario).model
    swing = 0.0
    for q, _ in _random_states(m, np.random.default_rng(3), 100):
        g, mass, _ = _pin_terms(point, dp, q, np.zeros(3))
        g_plant = pin.computeGeneralizedGravity(plant_like, dq, q)
        for joint in (1, 2):
            m0, g0, le2, lg = rigid_body(rb, joint, q)
            g_nominal = g0 + payload_kg * GRAVITY * lg
            assert g_nominal == pytest.approx(g[joint], rel=REL, abs=1e-9)
            assert m0 + payload_kg * le2 == pytest.approx(mass[joint, joint], rel=REL)
            assert abs(g_nominal - g_plant[joint]) <= payload_kg * GRAVITY * 0.06 + 1e-9
        assert coupling_inertia(rb, q, payload_kg) == pytest.approx(mass[1, 2], rel=REL)
        m0, _, le2, _ = rigid_body(rb, 0, q)
        swing = max(swing, abs(m0 + payload_kg * le2 - mass[0, 0]) / mass[0, 0])
    assert swing < 0.10


def _hold_run(*overrides):
    from boomsim.cosim import Simulation
    tight = [f"hydraulics.cylinders.{j}.internal_leakage=0.0" for j in ARM_JOINTS]
    s = load_scenario(SCENARIOS / "valves_closed_hold.toml", [*tight, *NO_PORT_VALVES, "run.duration=3.0",
                                                              *overrides])
    return Simulation(s).run()


def test_shut_valves_balance_gravity_through_the_moment_arm():
    """All cartridges shut, no leakage, a start 0.4 MPa off the balancing head pressure on boom and stick:
    the arm moves, the trapped oil springs back, and once still the cylinder force (P1 - Pt) A1 - (P2 - Pt)
    A2 balances Pinocchio's gravity torque through the moment arm (the controllers' analytic pin geometry),
    tau_g / (dL/dq), within what the seals' friction law gives at the settled velocity (measured: 1e-5 N)."""
    from controllers.arc_kernel import cylinder_length
    from controllers.nominal import cylinder_rows

    base = _hold_run()
    p0 = {j: float(base.column(f"{j}.p_head_Pa")[0]) for j in ("boom", "stick")}
    r = _hold_run(*[f"plant.initial.p_head.{j}={p0[j] + 4e5!r}" for j in ("boom", "stick")])
    s = r.scenario
    pmodel = pinocchio_arm(s, s.arm.payload)
    q_end = np.array([r.column(f"{j}.q_rad")[-1] for j in ARM_JOINTS])
    tau_g = pin.computeGeneralizedGravity(pmodel, pmodel.createData(), q_end)
    ck = cylinder_rows(s.urdf, ARM_JOINTS, s.hydraulics.cylinders)
    pt = s.hydraulics.fluid.tank_pressure
    for i, j in enumerate(ARM_JOINTS):
        cyl = s.hydraulics.cylinders[j]
        assert abs(r.column(f"{j}.v_m_s")[-1]) < 1e-5, j               # settled
        moved = abs(r.column(f"{j}.q_rad")[-1] - r.column(f"{j}.q_rad")[0])
        if j != "swing":
            assert moved > 1e-4, j                                      # the start was off balance
        force = (r.column(f"{j}.p_head_Pa")[-1] - pt) * cyl.head_area - (r.column(f"{j}.p_rod_Pa")[-1] - pt) * cyl.rod_area
        arm = cylinder_length(ck[i], q_end[i])[1]
        # still (|v| < 1e-5 m/s), the seals' friction law gives under 1 N (slope about 6e4 N s/m at rest); the
        # breakaway 150 N would let a misplaced payload (105 N on the boom at 100 lb) through
        assert force == pytest.approx(tau_g[i] / arm, abs=1.0), j
