"""Building the MuJoCo models: the arm from its URDF, and the one-cylinder test bench.

Each cylinder becomes a spatial tendon between two sites (its base and rod-end pins), so MuJoCo gives the
cylinder length (`ten_length`), its rate (`ten_velocity`) and the moment arm dx_L/dq of eq. 1 (the tendon
Jacobian) for free. A tendon actuator with unit gain carries the hydraulic force; the stroke end stops are the
tendon's length limits [closed_length, closed_length + stroke].

Known pitfall handled here: a URDF joint `effort` becomes the joint's `actfrcrange` in MuJoCo, which would
silently clip the tendon actuators' forces; it is switched off (tested).

This module and `cosim` are the only ones that touch raw MuJoCo indices; everything else uses names.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from boomsim.errors import InputError, first_line
from boomsim.hydraulics.cylinder import Cylinder

ARM_JOINTS = ("swing", "boom", "stick")
END_STOP_TIME_CONSTANT = 0.002      # s: the cylinders' end stops (MuJoCo solref of the tendon limits)


@functools.lru_cache(maxsize=1)
def assets_dir() -> Path:
    """The `assets/` folder: inside the installed package, or at the repository root in a checkout."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "assets", here.parent.parent / "assets"):
        if candidate.is_dir():
            return candidate
    raise InputError("assets", f"no assets folder found beside {here}")


@dataclass
class PlantModel:
    """A compiled MuJoCo model with the names boomsim needs.

    cylinders: names in actuation order (== joint names for the arm); joints: the joint driven by each.
    """

    model: mujoco.MjModel
    cylinders: tuple[str, ...]
    joints: tuple[str, ...]
    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    tendon_ids: np.ndarray
    actuator_ids: np.ndarray
    site_ids: np.ndarray                 # (N, 2): base, rod-end site of each cylinder
    urdf_path: Path | None = None
    payload_body: int = -1


def _finish(spec: mujoco.MjSpec, names, joints, cylinders: dict[str, Cylinder], dt: float, where: str,
            urdf_path=None) -> PlantModel:
    for name in names:
        cyl = cylinders[name]
        tendon = spec.add_tendon(name=f"{name}_cyl", limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                                 range=[cyl.closed_length, cyl.closed_length + cyl.stroke])
        # a stiff, critically damped stop (time constant 2 ms or 2 steps): MuJoCo's default 20 ms let the boom
        # overshoot its full stroke by 1.0 mm, push oil back out through valve 2 and lift the supply over its
        # relief (measured); now 0.07 mm and no backflow
        tendon.solref_limit = [max(END_STOP_TIME_CONSTANT, 2.0 * dt), 1.0]
        tendon.solimp_limit = [0.95, 0.99, 0.001, 0.5, 2.0]
        tendon.wrap_site(f"{name}_cyl_base")
        tendon.wrap_site(f"{name}_cyl_rod")
        spec.add_actuator(name=f"{name}_cyl", target=f"{name}_cyl", trntype=mujoco.mjtTrn.mjTRN_TENDON,
                          ctrllimited=mujoco.mjtLimited.mjLIMITED_FALSE)
    spec.option.timestep = dt
    # No contacts are modelled (visual geometry only); end stops are tendon limits.
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    try:
        model = spec.compile()
    except Exception as exc:  # MuJoCo's compiler errors are plain exceptions with a message
        raise InputError(where, f"MuJoCo could not compile the model: {first_line(exc)}") from None
    qpos_adr = np.array([model.jnt_qposadr[model.joint(j).id] for j in joints])
    dof_adr = np.array([model.jnt_dofadr[model.joint(j).id] for j in joints])
    tendon_ids = np.array([model.tendon(f"{n}_cyl").id for n in names])
    actuator_ids = np.array([model.actuator(f"{n}_cyl").id for n in names])
    site_ids = np.array([[model.site(f"{n}_cyl_base").id, model.site(f"{n}_cyl_rod").id] for n in names])
    return PlantModel(model, tuple(names), tuple(joints), qpos_adr, dof_adr, tendon_ids, actuator_ids, site_ids,
                      urdf_path)


def _inertial_frame_at_origin(body) -> None:
    """Put an added body's centre of mass and principal axes at its own frame.

    MuJoCo's compiler, given `mass` and `inertia` with `explicitinertial` but no `ipos`, copies the body's
    `pos` (its offset in the parent) into `ipos` as well, so the centre of mass would sit at twice the
    offset: set both explicitly whenever an inertia is set."""
    body.ipos = [0.0, 0.0, 0.0]
    body.iquat = [1.0, 0.0, 0.0, 0.0]
    body.explicitinertial = True


@functools.lru_cache(maxsize=8)
def _parsed_urdf(path: str, mtime_ns: int, size: int) -> mujoco.MjSpec:
    """The URDF parsed once per file version (`build_arm` edits a copy)."""
    return mujoco.MjSpec.from_file(path)


def build_arm(urdf_path: Path, cylinders: dict[str, Cylinder], payload_kg: float, dt: float,
              links: dict | None = None) -> PlantModel:
    """The three-DOF arm from its URDF with cylinders as tendons and the payload at the stick tip.

    links: {link name: `scenario.LinkChange`}, the plant's mass, inertia and centre of mass against the
    URDF's (the controllers keep the URDF). Each cylinder's `moving_mass` (piston and rod) rides on its rod-end
    pin as a point mass: the rod's own rotation about the pin is neglected (an estimate, assets README).

    The URDF must have revolute joints swing, boom and stick, a link `payload_mount`, and for each joint two
    fixed marker links `<joint>_cyl_base` and `<joint>_cyl_rod` at the cylinder pins.
    """
    urdf_path = Path(urdf_path)
    where = f"urdf {urdf_path.name}"
    if not urdf_path.is_file():
        raise InputError("plant.urdf", f"file not found: {urdf_path}")
    try:
        stat = urdf_path.stat()
        spec = _parsed_urdf(str(urdf_path), stat.st_mtime_ns, stat.st_size).copy()
    except Exception as exc:
        raise InputError(where, f"not a loadable URDF: {first_line(exc)}") from None
    body_names = {b.name for b in spec.bodies}
    for joint in ARM_JOINTS:
        j = spec.joint(joint)
        if j is None:
            raise InputError(where, f"missing revolute joint {joint!r}; required joints: {', '.join(ARM_JOINTS)}")
        j.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE       # see module doc: would clip the cylinders
        for end in ("base", "rod"):
            marker = f"{joint}_cyl_{end}"
            if marker not in body_names:
                raise InputError(where, f"missing cylinder attachment link {marker!r}")
            spec.body(marker).add_site(name=marker, size=[0.02, 0.02, 0.02])
    if "payload_mount" not in body_names:
        raise InputError(where, "missing link 'payload_mount'")
    for name, change in (links or {}).items():
        if name not in body_names:
            raise InputError(f"plant.links.{name}", f"no link {name!r} in {urdf_path.name}")
        body = spec.body(name)
        body.mass = body.mass * change.mass_scale
        inertia = np.array(body.fullinertia if np.all(np.isfinite(body.fullinertia)) else
                           [*body.inertia, 0.0, 0.0, 0.0])
        body.fullinertia = inertia * change.inertia_scale
        body.ipos = np.array(body.ipos) + [change.com_offset_x, change.com_offset_y, change.com_offset_z]
        body.explicitinertial = True
    for joint in ARM_JOINTS:
        m_rod = cylinders[joint].moving_mass
        if m_rod > 0.0:
            rod = spec.body(f"{joint}_cyl_rod").add_body(name=f"{joint}_cyl_moving_mass")
            rod.mass = m_rod
            rod.inertia = [1e-6 * m_rod] * 3
            _inertial_frame_at_origin(rod)
    # Dumbbell payload: a point-like mass (10 cm sphere inertia) on the mount; mass 0 is left out.
    if payload_kg > 0.0:
        body = spec.body("payload_mount").add_body(name="payload", pos=[0.0, 0.0, -0.06])
        body.mass = payload_kg
        body.inertia = [0.4 * payload_kg * 0.05 ** 2] * 3
        _inertial_frame_at_origin(body)
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.06, 0, 0], rgba=[0.2, 0.2, 0.25, 1.0])
    pm = _finish(spec, ARM_JOINTS, ARM_JOINTS, cylinders, dt, where, urdf_path)
    pm.payload_body = pm.model.body("payload").id if payload_kg > 0.0 else -1
    return pm


def build_bench(cylinder: Cylinder, mass: float, viscous_friction: float, x0: float, dt: float) -> PlantModel:
    """One cylinder pushing a 1-D mass [kg] on a slide joint with viscous friction [N s/m], no gravity.

    The slide coordinate is the stroke offset from x0 [m]: cylinder length = closed_length + x0 + q.
    """
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.option.gravity = [0.0, 0.0, 0.0]
    world = spec.worldbody
    world.add_site(name="bench_cyl_base", pos=[0.0, 0.0, 0.0], size=[0.02, 0, 0])
    carriage = world.add_body(name="mass", pos=[cylinder.closed_length + x0, 0.0, 0.0])
    carriage.add_joint(name="bench", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1.0, 0.0, 0.0],
                       damping=[viscous_friction, 0.0, 0.0])
    carriage.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, 0.05, 0.05], mass=mass)
    carriage.add_site(name="bench_cyl_rod", size=[0.02, 0, 0])
    return _finish(spec, ("bench",), ("bench",), {"bench": cylinder}, dt, "bench")


def tendon_jacobian(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Dense (ntendon, nv) tendon Jacobian d(length)/dq at the state of the last mj_forward (MuJoCo stores it
    sparse); its rows are the cylinders' moment arms dx_L/dq of eq. 1."""
    jac = np.zeros((model.ntendon, model.nv))
    mujoco.mju_sparse2dense(jac, data.ten_J, model.ten_J_rownnz, model.ten_J_rowadr, model.ten_J_colind)
    return jac


def effective_masses(pm: PlantModel, data: mujoco.MjData) -> np.ndarray:
    """Mass [kg] each cylinder sees at the current pose: 1 / (J M^-1 J^T), J the tendon Jacobian."""
    m = pm.model
    mujoco.mj_forward(m, data)
    jac = np.ascontiguousarray(tendon_jacobian(m, data)[pm.tendon_ids])
    minv_jt = np.zeros_like(jac)
    mujoco.mj_solveM(m, data, minv_jt, jac)             # every cylinder's M^-1 J^T in one call
    return 1.0 / np.einsum("ij,ij->i", jac, minv_jt)


def least_effective_masses(pm: PlantModel, data: mujoco.MjData, cylinders: dict[str, Cylinder],
                           points: int = 5) -> np.ndarray:
    """The least mass [kg] each cylinder sees over the workspace: `effective_masses` at the current pose and
    on a grid of `points` angles per limited joint across the range its own cylinder's stroke allows (found
    by a scan of that joint alone; 9 points per joint find the same least masses within 1.5 %). Measured on
    the Purdue arm: the boom cylinder's mass is 1866 kg at the paper's start pose and 1057 kg at its least,
    the swing's 1121 and 643 kg, so a step checked at the start pose alone can be unstable elsewhere. Uses
    its own MjData (about 3 ms)."""
    import itertools

    m = pm.model
    least = effective_masses(pm, data)
    scratch = mujoco.MjData(m)
    grids = []
    for i, (j, adr) in enumerate(zip(pm.joints, pm.qpos_adr)):
        jid = m.joint(j).id
        if not m.jnt_limited[jid]:
            grids.append([data.qpos[adr]])
            continue
        cyl = cylinders[pm.cylinders[i]]
        scan = np.linspace(*m.jnt_range[jid], 41)
        inside = []
        for q in scan:                                       # this joint alone moves its own cylinder
            scratch.qpos[:] = data.qpos
            scratch.qpos[adr] = q
            mujoco.mj_kinematics(m, scratch)
            mujoco.mj_tendon(m, scratch)
            if cyl.closed_length <= scratch.ten_length[pm.tendon_ids[i]] <= cyl.closed_length + cyl.stroke:
                inside.append(q)
        grids.append(np.linspace(min(inside), max(inside), points) if inside else [data.qpos[adr]])
    for pose in itertools.product(*grids):
        scratch.qpos[:] = data.qpos
        for adr, q in zip(pm.qpos_adr, pose):
            scratch.qpos[adr] = q
        least = np.minimum(least, effective_masses(pm, scratch))
    return least


_LEAST_MASSES: dict[bytes, np.ndarray] = {}


def _least_masses_cached(pm: PlantModel, data: mujoco.MjData, cylinders: dict[str, Cylinder],
                         without_payload: bool = False) -> np.ndarray:
    """`least_effective_masses`, remembered by what it depends on (the bodies' inertial data, the joints'
    ranges, the pose and the cylinders' strokes): a sweep builds the same plant once per controller.

    without_payload: of the same arm with the payload's mass and inertia set to zero, a lower bound on every
    cylinder's least mass whatever the payload (the joint-space inertia grows with a body's mass, so
    J M^-1 J^T shrinks), shared by every payload of a sweep."""
    m = pm.model
    body_mass, body_inertia = m.body_mass.copy(), m.body_inertia.copy()
    zeroed = without_payload and pm.payload_body >= 0
    if zeroed:
        body_mass[pm.payload_body] = 0.0
        body_inertia[pm.payload_body] = 0.0
    key = b"".join(np.ascontiguousarray(a, dtype=float).tobytes() for a in (
        body_mass, body_inertia, m.body_ipos, m.body_iquat, m.body_pos, m.body_quat, m.jnt_range,
        m.site_pos, data.qpos, [[cylinders[c].closed_length, cylinders[c].stroke] for c in pm.cylinders]))
    if key not in _LEAST_MASSES:
        if zeroed:
            m = copy.copy(m)
            m.body_mass[:], m.body_inertia[:] = body_mass, body_inertia
            pm = dataclasses.replace(pm, model=m)
        if len(_LEAST_MASSES) > 256:
            _LEAST_MASSES.clear()
        _LEAST_MASSES[key] = least_effective_masses(pm, data, cylinders)
    return _LEAST_MASSES[key].copy()


def check_step_size(pm: PlantModel, data: mujoco.MjData, cylinders: dict[str, Cylinder], bulk_modulus: float,
                    dt: float) -> None:
    """Reject a plant step too coarse for the explicit hydraulic-mechanical coupling (see network doc).

    The hydraulic natural frequency w_h (Merritt) is taken at its worst: over the stroke (either end) and
    over the workspace (the least effective mass, `least_effective_masses`), and the friction slope at its
    steepest (zero velocity); both must satisfy w_h dt <= 1 and c dt / M <= 1.
    """
    # the bound holds for every payload, so a sweep over payloads computes it once; only a step it rejects
    # is checked again with this payload's own masses (w_h and the friction's c / M both fall as M grows)
    for exact in (False, True):
        error = _step_size_error(pm, _least_masses_cached(pm, data, cylinders, without_payload=not exact),
                                 cylinders, bulk_modulus, dt)
        if error is None:
            return
    raise error


def _step_size_error(pm: PlantModel, masses: np.ndarray, cylinders: dict[str, Cylinder], bulk_modulus: float,
                     dt: float) -> InputError | None:
    for name, mass in zip(pm.cylinders, masses):
        cyl = cylinders[name]
        w_h = max(cyl.natural_frequency(0.0, mass, bulk_modulus), cyl.natural_frequency(cyl.stroke, mass, bulk_modulus))
        if w_h * dt > 1.0:
            return InputError("run.dt", f"got {dt:g} s; allowed: <= {1.0 / w_h:.3g} s for the {name} cylinder "
                              f"(hydraulic natural frequency {w_h:.4g} rad/s with {mass:.4g} kg, its least over the "
                              "workspace)")
        slope = cyl.viscous_friction + cyl.coulomb_friction / (0.1 * cyl.breakaway_velocity) + \
            2.331643981597124 * (cyl.breakaway_friction - cyl.coulomb_friction) / (math.sqrt(2) * cyl.breakaway_velocity)
        if slope * dt / mass > 1.0:
            return InputError("run.dt", f"got {dt:g} s; allowed: <= {mass / slope:.3g} s for the {name} cylinder's "
                              f"friction (slope {slope:.4g} N s/m on {mass:.4g} kg, its least over the workspace)")
    return None
