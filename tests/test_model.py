"""The arm asset and model building: kinematics, tendons as cylinders, no silent force clipping."""

import mujoco
import numpy as np
import pytest
import yourdfpy

from boomsim.cosim import Plant
from boomsim.model import ARM_JOINTS, tendon_jacobian, assets_dir
from boomsim.errors import InputError
from boomsim.scenario import load_scenario

from conftest import SCENARIOS


@pytest.fixture(scope="module")
def plant():
    return Plant(load_scenario(SCENARIOS / "open_loop_boom_raise_lower.toml"))


def test_yourdfpy_kinematics_match_mujoco_sites(plant):
    urdf = yourdfpy.URDF.load(str(assets_dir() / "purdue_arm" / "purdue_arm.urdf"), load_meshes=False,
                              build_collision_scene_graph=False)
    m, d = plant.model, plant.data
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = {j: rng.uniform(*m.jnt_range[m.joint(j).id]) for j in ARM_JOINTS}
        urdf.update_cfg(q)
        for j, adr in zip(ARM_JOINTS, plant.pm.qpos_adr):
            d.qpos[adr] = q[j]
        mujoco.mj_forward(m, d)
        for j in ARM_JOINTS:
            for end in ("base", "rod"):
                name = f"{j}_cyl_{end}"
                expected = urdf.get_transform(name, "base_link")[:3, 3]
                np.testing.assert_allclose(d.site(name).xpos, expected, atol=1e-12)


def test_tendon_moment_is_the_stroke_derivative_and_forces_are_not_clipped(plant):
    m, d = plant.model, plant.data
    d.qpos[:] = [0.1, 0.2, -1.5]
    mujoco.mj_forward(m, d)
    jac = tendon_jacobian(m, d)
    h = 1e-6
    for i, j in enumerate(ARM_JOINTS):
        dof = plant.pm.dof_adr[i]
        d.qpos[dof] += h
        mujoco.mj_forward(m, d)
        up = d.ten_length[i]
        d.qpos[dof] -= 2 * h
        mujoco.mj_forward(m, d)
        down = d.ten_length[i]
        d.qpos[dof] += h
        assert jac[i, dof] == pytest.approx((up - down) / (2 * h), rel=1e-6)
    # 60 kN is far above the URDF's 4000 "effort": MuJoCo must pass it unclipped
    d.ctrl[:] = [6e4, -6e4, 6e4]
    mujoco.mj_forward(m, d)
    np.testing.assert_array_equal(d.actuator_force, d.ctrl)
    np.testing.assert_allclose(d.qfrc_actuator, jac.T @ d.ctrl, rtol=1e-12)


def test_cylinder_end_stops_engage_inside_the_joint_limits(plant):
    """Each cylinder's stroke, not the URDF joint limit, bounds the joint."""
    m, d = plant.model, plant.data
    for i, j in enumerate(ARM_JOINTS):
        cyl = plant.scenario.hydraulics.cylinders[j]
        lengths = []
        for q in m.jnt_range[m.joint(j).id]:
            d.qpos[:] = [0.0, 0.0, -1.6]
            d.qpos[plant.pm.qpos_adr[i]] = q
            mujoco.mj_forward(m, d)
            lengths.append(d.ten_length[i])
        assert min(lengths) < cyl.closed_length and max(lengths) > cyl.closed_length + cyl.stroke, j


def test_mass_check_reports_too_coarse_a_step():
    from boomsim.errors import InputError
    with pytest.raises(InputError, match="run.dt"):
        Plant(load_scenario(SCENARIOS / "bench_natural_frequency.toml", ["run.dt=0.01", "run.control_rate=100.0",
                                                                          "run.record_rate=100.0"]))


def test_the_step_size_is_checked_over_the_whole_workspace():
    """The effective mass a cylinder drives varies over the workspace (measured: swing 1121 kg at the paper's
    start pose, 643 kg at its least; boom 1866 / 1057 kg): a step the start pose allows can be unstable
    elsewhere. 5.5 ms passes the start pose (the stick's bound there is 5.67 ms) and is refused."""
    from boomsim.cosim import Simulation
    from boomsim.errors import InputError
    from boomsim.model import effective_masses, least_effective_masses
    from boomsim.scenario import load_scenario
    from conftest import SCENARIOS

    paper = SCENARIOS / "paper_boom_50lb.toml"
    sim = Simulation(load_scenario(paper))
    start = effective_masses(sim.plant.pm, sim.plant.data)
    least = least_effective_masses(sim.plant.pm, sim.plant.data, sim.scenario.hydraulics.cylinders)
    assert np.all(least <= start) and least[0] < 0.7 * start[0] and least[1] < 0.7 * start[1]
    with pytest.raises(InputError, match="run.dt.*least over the workspace"):
        Simulation(load_scenario(paper, ["run.dt=0.0055", f"run.control_rate={1 / 0.0055!r}"]))
    Simulation(load_scenario(paper, ["run.dt=0.005", "run.control_rate=200.0"]))      # 5 ms is within it


def test_link_changes_and_cylinder_masses_make_the_plant_differ_from_the_urdf():
    """[plant.links.<link>] scales a link's mass and inertia and moves its centre of mass; each cylinder's
    moving mass rides on its rod pin. The gravity torque on the boom changes by what statics says, and the
    controllers' model (read from the URDF) does not change."""
    import mujoco

    from boomsim.cosim import Simulation
    from controllers.nominal import rigid_body_row

    paper = SCENARIOS / "paper_boom_50lb.toml"
    base = Simulation(load_scenario(paper))
    changed = Simulation(load_scenario(paper, ["plant.links.boom.mass_scale=1.2", "plant.links.boom.inertia_scale=1.5",
                                               "plant.links.stick.com_offset_x=0.05"]))
    m0, m1 = base.plant.model, changed.plant.model
    boom, stick = m0.body("boom").id, m0.body("stick").id
    assert m1.body_mass[boom] == pytest.approx(1.2 * m0.body_mass[boom])
    assert np.allclose(m1.body_inertia[boom], 1.5 * m0.body_inertia[boom])
    assert m1.body_ipos[stick][0] == pytest.approx(m0.body_ipos[stick][0] + 0.05)
    # the cylinders' moving masses (3.9 + 3.7 + 4.1 kg, assets README) are in the plant, not in the URDF
    urdf_only = mujoco.MjSpec.from_file(str(base.scenario.urdf)).compile()
    assert mujoco.mj_getTotalmass(m0) - mujoco.mj_getTotalmass(urdf_only) == pytest.approx(22.68 + 11.7)
    # statics: the boom joint's gravity torque a . (r x m g z) about its axis a grows by 0.2 m_boom g for the
    # boom's centre of mass and by m_stick g for the stick's shifted one
    d0, d1 = base.plant.data, changed.plant.data
    mujoco.mj_forward(m0, d0)
    mujoco.mj_forward(m1, d1)
    j = m0.joint("boom")
    axis, anchor, z = d0.xaxis[j.id], d0.xanchor[j.id], np.array([0.0, 0.0, 1.0])
    lever = lambda r: float(np.dot(axis, np.cross(r, z)))  # noqa: E731
    expected = 9.81 * (0.2 * m0.body_mass[boom] * lever(d0.xipos[boom] - anchor)
                       + m0.body_mass[stick] * lever(d1.xipos[stick] - d0.xipos[stick]))
    dof = m0.jnt_dofadr[j.id]
    assert d1.qfrc_bias[dof] - d0.qfrc_bias[dof] == pytest.approx(expected, rel=1e-6)
    assert np.array_equal(rigid_body_row(base.scenario.urdf), rigid_body_row(changed.scenario.urdf))


@pytest.mark.parametrize("override, field", [
    ("plant.links.bucket.mass_scale=1.2", "plant.links.bucket"),
    ("plant.links.boom.mass_scale=0.0", "plant.links.boom.mass_scale"),
    ("plant.links.boom.colour=1.0", "plant.links.boom.colour"),
    ("plant.links.boom=3.0", "plant.links.boom"),
    ("hydraulics.cylinders.boom.moving_mass=-1.0", "hydraulics.cylinders.boom.moving_mass"),
])
def test_bad_link_changes_name_the_field(override, field):
    with pytest.raises(InputError) as err:
        load_scenario(SCENARIOS / "paper_boom_50lb.toml", [override])
    assert field in str(err.value)


def test_the_payload_free_bound_only_shortcuts_the_step_check():
    """check_step_size first tries the least masses of the arm without its payload (a lower bound for any
    payload, shared by a sweep's payloads); a step that bound refuses is checked again with the payload's own
    masses. So a step between the two limits passes, and one past the payload's own limit is refused."""
    from boomsim.cosim import Simulation
    from boomsim.errors import InputError
    from boomsim.model import _least_masses_cached, _step_size_error
    from boomsim.scenario import load_scenario
    from conftest import SCENARIOS

    paper = SCENARIOS / "paper_boom_50lb.toml"
    sim = Simulation(load_scenario(paper))
    pm, data, cyl = sim.plant.pm, sim.plant.data, sim.scenario.hydraulics.cylinders
    beta = sim.scenario.hydraulics.fluid.bulk_modulus
    bound = _least_masses_cached(pm, data, cyl, without_payload=True)
    exact = _least_masses_cached(pm, data, cyl)
    assert np.all(bound <= exact) and np.all(bound[1:] < 0.95 * exact[1:])     # the payload loads boom and stick

    def limit(masses):                      # the largest step _step_size_error accepts, by bisection
        lo, hi = 1e-5, 0.1
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if _step_size_error(pm, masses, cyl, beta, mid) is None else (lo, mid)
        return lo

    dt_bound, dt_exact = limit(bound), limit(exact)
    assert dt_bound < 0.99 * dt_exact
    between = 0.5 * (dt_bound + dt_exact)
    Simulation(load_scenario(paper, [f"run.dt={between!r}", f"run.control_rate={1 / between!r}"]))
    past = 1.01 * dt_exact
    with pytest.raises(InputError, match="run.dt"):
        Simulation(load_scenario(paper, [f"run.dt={past!r}", f"run.control_rate={1 / past!r}"]))
