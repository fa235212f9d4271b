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
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yourdfpy

GRAVITY = 9.81

# flat layout of the rigid-body parameters (kernel row "RB")
(RB_MB, RB_CB, RB_IB, RB_LB, RB_MS, RB_CS, RB_IS, RB_LS, RB_MT, RB_MTURRET, RB_CTURRET, RB_ITURRET,
 RB_XB0, RB_IT) = range(14)
RB_SIZE = 14
# per cylinder: a (3), b (3), u (3), closed length, A1, A2, Vd1, Vd2, stroke
(CK_A, CK_B, CK_U) = (0, 3, 6)
(CK_LCLOSED, CK_A1, CK_A2, CK_VD1, CK_VD2, CK_STROKE) = range(9, 15)
CK_SIZE = 15


def _float(x, default=0.0) -> float:
    return float(x) if x is not None else default


def rigid_body_row(urdf_path: Path) -> np.ndarray:
    """Nominal link parameters of the swing-boom-stick arm from its URDF (module doc)."""
    robot = yourdfpy.URDF.load(str(urdf_path), load_meshes=False, build_collision_scene_graph=False)
    links = robot.link_map
    joints = robot.joint_map

    def inertial(name):
        inert = links[name].inertial
        return (_float(inert.mass), np.asarray(inert.origin)[:3, 3] if inert.origin is not None else np.zeros(3),
                np.asarray(inert.inertia))

    m_b, c_b, i_b = inertial("boom")
    m_s, c_s, i_s = inertial("stick")
    m_t, _, i_t = inertial("payload_mount")
    m_T, c_T, i_T = inertial("turret")
    row = np.zeros(RB_SIZE)
    row[RB_MB], row[RB_CB], row[RB_IB] = m_b, c_b[0], i_b[1, 1]
    row[RB_LB] = np.asarray(joints["stick"].origin)[0, 3]
    row[RB_MS], row[RB_CS], row[RB_IS] = m_s, c_s[0], i_s[1, 1]
    row[RB_LS] = np.asarray(joints["payload_mount_joint"].origin)[0, 3]
    row[RB_MT], row[RB_IT] = m_t, i_t[1, 1]
    row[RB_MTURRET], row[RB_CTURRET], row[RB_ITURRET] = m_T, float(np.hypot(c_T[0], c_T[1])), i_T[2, 2]
    row[RB_XB0] = np.asarray(joints["boom"].origin)[0, 3]
    return row


def cylinder_rows(urdf_path: Path, joint_names, cylinders) -> np.ndarray:
    """Per cylinder: pins and axis (module doc) and the nominal cylinder data (areas, dead volumes, stroke)."""
    robot = yourdfpy.URDF.load(str(urdf_path), load_meshes=False, build_collision_scene_graph=False)
    jm = robot.joint_map
    rows = np.zeros((len(joint_names), CK_SIZE))
    for i, name in enumerate(joint_names):
        joint = jm[name]
        origin = np.asarray(joint.origin)
        base_pin = np.asarray(jm[f"{name}_cyl_base_joint"].origin)[:3, 3]
        rod_pin = np.asarray(jm[f"{name}_cyl_rod_joint"].origin)[:3, 3]
        # the base pin sits on the joint's parent: express it relative to the joint origin, in the joint frame
        a = origin[:3, :3].T @ (base_pin - origin[:3, 3])
        rows[i, CK_A:CK_A + 3] = a
        rows[i, CK_B:CK_B + 3] = rod_pin
        rows[i, CK_U:CK_U + 3] = np.asarray(joint.axis) / np.linalg.norm(joint.axis)
        c = cylinders[name]
        vd1, vd2 = c.total_dead_volumes
        rows[i, CK_LCLOSED], rows[i, CK_A1], rows[i, CK_A2] = c.closed_length, c.head_area, c.rod_area
        rows[i, CK_VD1], rows[i, CK_VD2], rows[i, CK_STROKE] = vd1, vd2, c.stroke
    return rows
