"""The controllers' nominal model of the arm, built from its URDF and the nominal hydraulic parameters.

This is what a control engineer has from drawings and datasheets: link lengths, masses and inertias,
cylinder pin positions, areas and dead volumes, valve sizes. It is *not* the plant: the payload is unknown
(0 nominal, adapted), and a scenario makes the plant's bulk modulus, flow gains and friction differ.

Rigid-body model of the swing-boom-stick arm (the J_c, G_c, l_g, l_e^2 of eq. 1 and [4]), with boom and stick
angles a2 = q2, a3 = q2 + q3 in the vertical plane (q positive up), g = 9.81 m/s^2:

    G2 = g [m_b c_b cos a2 + (m_s + m_t) L_b cos a2 + m_s c_s cos a3 + m_t L_s cos a3]        (payload: + m_L g l_g2)
    G3 = g [m_s c_s cos a3 + m_t L_s cos a3]                                               (+ m_L g L_s cos a3)
    M22 = I_b + m_b c_b^2 + I_s + m_s (L_b^2 + c_s^2 + 2 L_b c_s cos q3) + I_t + m_t d_t^2  (+ m_L d_t^2)
    M33 = I_s + m_s c_s^2 + I_t + m_t L_s^2                                                (+ m_L L_s^2)
    M11 = I_T + m_T c_T^2 + I_b + I_s + sum m r^2 over boom, stick, tip at their horizontal radii r
    d_t^2 = L_b^2 + L_s^2 + 2 L_b L_s cos q3

Only the diagonal of the mass matrix is used (the coupling is left to the robust and adaptive terms).
Cylinder kinematics, exact for the URDF geometry: with a the base pin relative to the joint origin (parent
frame), b the rod pin in the child frame and u the joint axis, L(q) = |R_u(q) b - a| and
dL/dq = ((R b - a) . (u x R b)) / L, the moment arm dx_L/dq of eq. 1.

The URDF is read with MuJoCo's own URDF parser (`MjSpec.from_file`, not compiled, so every link is still a
body with its URDF origin and inertial): the same reading as any URDF tool, without the second of import
time that yourdfpy's trimesh costs every run. `tests/test_model.py` checks the kinematics against yourdfpy.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

GRAVITY = 9.81
CV1, CV2, CV3, CV4, CV5 = range(5)    # the cartridges (Fig. 1): 1 A->T, 2 P->A, 3 A<->B, 4 P->B, 5 B->T

# flat layout of the rigid-body parameters (kernel row "RB")
(RB_MB, RB_CB, RB_IB, RB_LB, RB_MS, RB_CS, RB_IS, RB_LS, RB_MT, RB_MTURRET, RB_CTURRET, RB_ITURRET,
 RB_XB0, RB_IT) = range(14)
RB_SIZE = 14
# per cylinder: a (3), b (3), u (3), closed length, A1, A2, Vd1, Vd2, stroke
(CK_A, CK_B, CK_U) = (0, 3, 6)
(CK_LCLOSED, CK_A1, CK_A2, CK_VD1, CK_VD2, CK_STROKE) = range(9, 15)
CK_SIZE = 15


def _spec(urdf_path: Path) -> mujoco.MjSpec:
    return mujoco.MjSpec.from_file(str(urdf_path))


def _frame(body) -> tuple[np.ndarray, np.ndarray]:
    """A link's origin in its parent link's frame: rotation (3, 3) and translation (3,)."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(body.quat, dtype=float))
    return rot.reshape(3, 3), np.asarray(body.pos, dtype=float)


def _inertial(body) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass [kg], centre of mass in the link frame [m], inertia about it [kg m^2] (URDF <inertial>)."""
    ixx, iyy, izz, ixy, ixz, iyz = np.asarray(body.fullinertia, dtype=float)
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    return float(body.mass), np.asarray(body.ipos, dtype=float), inertia


def rigid_body_row(urdf_path: Path) -> np.ndarray:
    """Nominal link parameters of the swing-boom-stick arm from its URDF (module doc)."""
    spec = _spec(urdf_path)
    m_b, c_b, i_b = _inertial(spec.body("boom"))
    m_s, c_s, i_s = _inertial(spec.body("stick"))
    m_t, _, i_t = _inertial(spec.body("payload_mount"))
    m_T, c_T, i_T = _inertial(spec.body("turret"))
    row = np.zeros(RB_SIZE)
    row[RB_MB], row[RB_CB], row[RB_IB] = m_b, c_b[0], i_b[1, 1]
    row[RB_LB] = _frame(spec.body("stick"))[1][0]
    row[RB_MS], row[RB_CS], row[RB_IS] = m_s, c_s[0], i_s[1, 1]
    row[RB_LS] = _frame(spec.body("payload_mount"))[1][0]
    row[RB_MT], row[RB_IT] = m_t, i_t[1, 1]
    row[RB_MTURRET], row[RB_CTURRET], row[RB_ITURRET] = m_T, float(np.hypot(c_T[0], c_T[1])), i_T[2, 2]
    row[RB_XB0] = _frame(spec.body("boom"))[1][0]
    return row


def cylinder_rows(urdf_path: Path, joint_names, cylinders) -> np.ndarray:
    """Per cylinder: pins and axis (module doc) and the nominal cylinder data (areas, dead volumes, stroke).

    The pins are the links `<joint>_cyl_base` (on the joint's parent) and `<joint>_cyl_rod` (on its child)."""
    spec = _spec(urdf_path)
    rows = np.zeros((len(joint_names), CK_SIZE))
    for i, name in enumerate(joint_names):
        joint = spec.joint(name)
        rot, origin = _frame(joint.parent)             # the joint's child link, in the parent's frame
        base_pin = _frame(spec.body(f"{name}_cyl_base"))[1]
        rod_pin = _frame(spec.body(f"{name}_cyl_rod"))[1]
        # the base pin sits on the joint's parent: express it relative to the joint origin, in the joint frame
        rows[i, CK_A:CK_A + 3] = rot.T @ (base_pin - origin)
        rows[i, CK_B:CK_B + 3] = rod_pin
        axis = np.asarray(joint.axis, dtype=float)
        rows[i, CK_U:CK_U + 3] = axis / np.linalg.norm(axis)
        c = cylinders[name]
        vd1, vd2 = c.total_dead_volumes
        rows[i, CK_LCLOSED], rows[i, CK_A1], rows[i, CK_A2] = c.closed_length, c.head_area, c.rod_area
        rows[i, CK_VD1], rows[i, CK_VD2], rows[i, CK_STROKE] = vd1, vd2, c.stroke
    return rows


def valve_rows(nominal, joint: str, control_dt: float, valve_block: str = "programmable") -> np.ndarray:
    """(5, VM_SIZE) model rows (`controllers.valve_model`) of one joint's valve block from its datasheet: the
    cartridges CV1..CV5, or a four-way spool's edges in their places (`valve_model.spool_edge_rows`)."""
    from controllers.valve_model import spool_edge_rows, valve_row
    if valve_block == "four_way_spool":
        return np.array(spool_edge_rows(nominal.spool, control_dt))
    return np.array([valve_row(v, control_dt) for v in nominal.valves[joint]])


def inverse_map_rows(nominal, joint: str, control_dt: float, valve_block: str = "programmable") -> np.ndarray:
    """(5, IM_SIZE) rows of the pressure-compensated inverse valve maps (`valve_model.flow_to_volts`) of one
    joint's valve block (`valve_rows`): K [m^3/(s Pa^0.5)], DP_REG [Pa], deadband [V], command_max [V]."""
    from controllers.valve_model import IM_SIZE
    return valve_rows(nominal, joint, control_dt, valve_block)[:, :IM_SIZE].copy()
