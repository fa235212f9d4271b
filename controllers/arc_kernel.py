"""Compiled core of the ARC controllers and the PID baseline (one kernel, three kinds).

Per joint and per sample (dt = the control period), in this order; the derivation is in
`docs/arc-derivation.md`:

1. reference q_d, qdot_d, qddot_d: quintic point-to-point segments;
2. velocity from the encoder: a second-order state-variable filter (w_f, zeta_f) on the measured angle;
3. kind PV (programmable valve):
   a. task level (sec. 3.1): the working mode from the desired cylinder velocity, the sign of the model's
      load force along the reference (resistive / overrunning) and, for regeneration, the chamber pressure
      difference; hysteresis on all three and a minimum dwell; bumpless: the new off-side pressure reference
      starts from the measured pressure. Beyond the paper's six modes, a light resistive extension regenerates
      (M_ERR, modes.regeneration_resistive_fraction); a retraction regenerates only a load above
      modes.force_margin, and a regeneration that ended forced is not retried until the reference rests;
   b. ARC motion, step 1 (eqs. 21-28): force command F_d = P_Lda + P_Lds (eq. 24) with adaptation of the
      payload m_L (one estimate shared by the joints) and a lumped torque T_n per joint (theta_1, theta_2 of
      eq. 19, as mass and torque; T_n's rate per unit inertia), projection;
   c. ARC motion, step 2 (eqs. 29-36): flow into the working chamber so that F tracks F_d, with beta_e
      (theta_3) and the cartridges' flow gains identified from the pressures (controllers.hydraulic_estimator)
      or, with adaptation = "tracking", the paper's gradient law, by projection; the feedback terms on the
      nominal beta, lowered at rest by the ripple detector (`_detune`);
   d. ARC pressure control of the off-side chamber (eqs. 6-18): model compensation (11), robust feedback
      (12, 15), adaptation of theta_Q (18) with projection;
   e. pressure-compensated inverse valve mappings: chamber flows -> the mode's cartridges -> volts;
   kind FOUR_WAY: steps b-c with a four-way valve (meter-in and meter-out linked, no cross port), as in
   Yao et al. 2000: one spool command u, on the plant's four-way spool (its datasheet overlap jumped) or
   on cartridges 2+5 (u > 0) or 4+1 (u < 0) at the same opening (`_four_way`);
   kind PID: u = Kp e + Ki int(e) + Kd edot + Kv qdot_d on the same linked cartridges.
   Every kind: a joint in position with its reference at rest holds with its valves shut (`_hold`).

All parameters arrive in one flat float64 array (layout below), the state in another; nothing here can see
the plant.
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray, njit

from controllers.valve_model import (IM_SIZE, VM_K, VM_UDB, VM_UMAX, flow_to_volts, inverse_row, model_flow,
                                    spool_volts)
from controllers import hydraulic_estimator as hest
from controllers import fault_monitor as fmon
from controllers.filters import filter2
from controllers.base import Kernel
from boomsim.jit_cache import njit_one
from boomsim.layout import Layout, document
from controllers.nominal import (CK_A, CK_A1, CK_A2, CK_B, CK_LCLOSED, CK_SIZE, CK_STROKE, CK_U, CK_VD1, CK_VD2,
                                 CV1, CV2, CV3, CV4, CV5, GRAVITY,
                                 RB_CB, RB_CS, RB_CTURRET, RB_IB, RB_IS, RB_ITURRET, RB_LB, RB_LS, RB_MB, RB_MS,
                                 RB_IT, RB_MT, RB_MTURRET, RB_SIZE, RB_XB0)

KIND_PV, KIND_FOUR_WAY, KIND_PID = 0, 1, 2
#: the paper's six (sec. 3.1), the baselines' one, and beyond the paper: a light resistive extension by
#: regeneration (extend overrunning regeneration's valves under a resistive load; modes.regeneration_resistive_fraction)
#: and, after a fault (`_reconfigure`), an extension with both chambers joined through valve 3 and fed through
#: valve 4 (no valve 2)
MODE_NAMES = ("extend_resistive", "extend_overrunning", "extend_overrunning_regeneration", "retract_resistive",
              "retract_overrunning", "retract_overrunning_regeneration", "four_way", "extend_resistive_regeneration",
              "extend_differential")
(M_ER, M_EO, M_EOR, M_RR, M_RO, M_ROR, M_FOURWAY, M_ERR, M_DIFF) = range(9)

MAX_SEG = 16
EST_TRACKING, EST_PREDICTION = 0, 1         # payload law: the paper's (z2-driven, eq. 26) or prediction error
PHI_NORM = 20.0                             # m^2/s^2: regressor scale of the normalised prediction-error law
RIPPLE_AVERAGE_TIME = 0.03                  # s: mean-square window of the ripple detector (~3 periods at 15 Hz)
#: rad/s: the hold decides on the position error through a critically damped low-pass at this corner, so that
#: a joint vibrating about its reference (a 13-17 Hz cycle attenuated ~90 times) can still enter it
HOLD_FILTER_FREQUENCY = 10.0
#: retract overrunning regeneration: the share of valve 3's modelled full-open flow it is given before valve 1
#: takes the rest (a light load lowers at a small cross-port drop, where valve 3 alone saturated)
ROR_VALVE3_SHARE = 0.9

# The kernel's arrays, declared (boomsim.layout): each line generates the constant <prefix><NAME> (its offset),
# and <prefix>SIZE. The units and meanings of the gains are those of controllers.arc.GAINS and MODES.
HEADER = Layout("H_", [
    ("n", 1, "1", "number of joint blocks"), ("kind", 1, "1", "KIND_PV, KIND_FOUR_WAY or KIND_PID"),
    ("dt", 1, "s", "control period"), ("ptank", 1, "Pa", "tank pressure (nominal)"),
    ("psnom", 1, "Pa", "the supply's set pressure (nominal): what the valve maps use when its transducer reads "
     "nothing plausible"),
    ("poff", 1, "Pa", "modes.offside_pressure"), ("tauref", 1, "s", "modes.offside_time_constant"),
    ("dwell", 1, "s", "modes.dwell"), ("von", 1, "m/s", "modes.velocity_threshold"),
    ("fband", 1, "N", "modes.force_band"), ("dpon", 1, "Pa", "modes.regen_on"),
    ("dpoff", 1, "Pa", "modes.regen_off"), ("gwmin", 1, "Pa", "modes.working_pressure_min"),
    ("qdz", 1, "m^3/s", "modes.flow_deadzone"), ("fmargin", 1, "N", "modes.force_margin"),
    ("vset", 1, "m^3/s", "modes.reverse_flow_threshold"), ("hold", 1, "rad", "modes.hold_band"),
    ("holdv", 1, "rad/s", "modes.hold_speed"), ("holdt", 1, "s", "modes.hold_settle_time"),
    ("rorv1", 1, "1", "modes.regeneration_excess_valve1"),
    ("rres", 1, "1", "modes.regeneration_resistive_fraction"), ("tdp", 1, "s", "modes.regen_exit_time"),
    ("fhold", 6, "-", "the hold's error filter (HOLD_FILTER_FREQUENCY), exact discretisation as J_FIL"),
    ("rb", RB_SIZE, "-", "the nominal rigid body (controllers.nominal, RB_*)"),
    ("fmon", fmon.MP_SIZE, "-", "the fault monitor's settings (controllers.fault_monitor, MP_*)"),
])
globals().update(HEADER.constants())
JOINT = Layout("J_", [
    ("index", 1, "1", "the joint: 0 swing, 1 boom, 2 stick"), ("active", 1, "1", "0: passive (valves shut)"),
    ("k1", 1, "1/s", "gains.k1"), ("k2", 1, "1/s", "gains.k2"), ("ks2", 1, "1/s", "gains.ks2"),
    ("k3", 1, "1/s", "gains.k3"), ("ks3", 1, "1/s", "gains.ks3"), ("w23", 1, "kg^2 m^2/s^2", "gains.w23"),
    ("gm", 1, "kg s^2/m^2", "gains.gamma_payload"), ("gd", 1, "1/s^2", "gains.gamma_torque"),
    ("gb", 1, "1/m^4", "gains.gamma_beta"), ("gq", 1, "m^6/(s^2 Pa)", "gains.gamma_q"),
    ("mmin", 1, "kg", "gains.payload_min"), ("mmax", 1, "kg", "gains.payload_max"),
    ("dmin", 1, "N m", "gains.torque_min"), ("dmax", 1, "N m", "gains.torque_max"),
    ("bmin", 1, "Pa", "gains.beta_min"), ("bmax", 1, "Pa", "gains.beta_max"),
    ("qmin", 1, "m^3/s", "gains.q_min"), ("qmax", 1, "m^3/s", "gains.q_max"),
    ("wp", 1, "rad/s", "gains.pressure_bandwidth"), ("wf", 1, "rad/s", "gains.filter_frequency"),
    ("zf", 1, "1", "gains.filter_damping"), ("m0", 1, "kg", "gains.payload_initial"),
    ("d0", 1, "N m", "gains.torque_initial"), ("b0", 1, "Pa", "the nominal bulk modulus"),
    ("kp", 1, "1/rad", "gains.kp"), ("ki", 1, "1/(rad s)", "gains.ki"), ("kd", 1, "s/rad", "gains.kd"),
    ("kv", 1, "s/rad", "gains.kv"), ("udb", 1, "1", "gains.spool_deadband"),
    ("nseg", 1, "1", "number of trajectory segments"), ("est", 1, "1", "EST_TRACKING or EST_PREDICTION"),
    ("we", 1, "rad/s", "gains.estimator_frequency"), ("gme", 1, "kg/(N m s)", "gains.gamma_payload_prediction"),
    ("ufg", 1, "1", "gains.use_flow_gains"), ("wh", 1, "rad/s", "gains.identification_frequency"),
    ("oscp", 1, "Pa", "gains.oscillation_pressure"), ("oscw", 1, "rad/s", "gains.oscillation_frequency"),
    ("osct", 1, "s", "gains.detune_time"), ("oscmin", 1, "1", "gains.detune_min"),
    ("oscband", 1, "rad", "gains.detune_band"), ("oscmove", 1, "1", "gains.detune_motion_min"),
    ("fvb", 1, "1", "gains.flow_velocity_blend"), ("fvr", 1, "1", "gains.flow_velocity_ratio"),
    ("fc", 1, "N", "gains.coulomb_friction"), ("fcv", 1, "m/s", "gains.coulomb_friction_velocity"),
    ("gf", 1, "1/s^2", "gains.gamma_coulomb"), ("fcmax", 1, "N", "gains.coulomb_friction_max"),
    ("shu", 1, "1", "gains.identification_shape_use"),
    ("fil", 6, "-", "encoder filter, exact discretisation: Ad (2x2, row-major), Bd (2)"),
    ("fest", 6, "-", "the payload estimator's regressor filter, same form"),
    ("fosc", 6, "-", "the ripple detector's filter, same form"),
    ("he", hest.HP_SIZE, "-", "the hydraulic estimator's block (controllers.hydraulic_estimator, HP_*)"),
    ("ck", CK_SIZE, "-", "cylinder kinematics (controllers.nominal, CK_*)"),
    ("valves", 5 * IM_SIZE, "-", "per cartridge an inverse-map row (valve_model.IM_SIZE wide, VM_*); a spool: "
     "its edges in their places"),
    ("spool", 1, "1", "1: the valve block is a four-way spool (4way-arc, pid), 0: the cartridges"),
    ("spoolo", 1, "1", "the spool's datasheet overlap (fraction of the stroke)"),
    ("spooldb", 1, "V", "the spool's command deadband"), ("spoolmax", 1, "V", "its full-stroke command"),
    ("seg", 3 * MAX_SEG, "s, s, rad", "trajectory segments (t0, t1, q1) x MAX_SEG"),
    ("period", 1, "s", "the segments repeat with this period (0: once)"),
])
globals().update(JOINT.constants())
STATE = Layout("S_", [
    ("init", 1, "1", "1 once the joint has started"),
    ("qf", 2, "rad, rad/s", "encoder filter: angle, velocity (S_QDF = S_QF + 1)"),
    ("m", 1, "kg", "payload estimate (shared by the joints)"), ("d", 1, "N m", "lumped torque estimate T_n"),
    ("fc", 1, "N", "the seals' Coulomb friction estimate (A_f)"), ("b", 1, "Pa", "bulk modulus estimate"), ("qh", 1, "m^3/s", "theta_Q of the head (eq. 18)"),
    ("qr", 1, "m^3/s", "theta_Q of the rod"), ("mode", 1, "1", "working mode (M_*)"),
    ("tsw", 1, "s", "time of the last switch"), ("pref", 1, "Pa", "off-side pressure reference"),
    ("dir", 1, "1", "+1 extend, -1 retract"), ("cls", 1, "1", "+1 resistive, -1 overrunning"),
    ("regen", 1, "1", "1: regenerating"), ("switches", 1, "1", "mode switches so far"),
    ("int", 1, "rad s", "PID integrator"),
    ("q0", 1, "rad", "the angle the run started at"),
    ("eq", 2, "rad, rad/s", "payload estimator filter of q (S_EQD = S_EQ + 1)"),
    ("eu", 2, "N m, N m/s", "of r F - G0 (S_EUD)"), ("eg", 2, "N m/kg, (N m/kg)/s", "of g lg (S_EGD)"),
    ("lam", 1, "1", "loop-gain scale (_detune)"),
    ("rlp", 2, "Pa, Pa/s", "ripple detector low-pass (S_RLPD = S_RLP + 1)"),
    ("rms", 1, "Pa^2", "ripple mean square"), ("hold", 1, "1", "1: in the in-position hold"),
    ("zf", 2, "rad, rad/s", "the hold's low-passed position error (S_ZFD = S_ZF + 1)"),
    ("dpf", 1, "Pa", "P1 - P2 low-passed over modes.regen_exit_time (regeneration's exits)"),
    ("tmove", 1, "s", "the last time the reference was at rest (its motion's start)"),
    ("trest", 1, "s", "the last time the reference moved (its rest's start)"),
    ("zhold", 1, "rad", "the low-passed error a settled hold was entered at (0: about the reference)"),
    ("noregen", 1, "1", "1: a regeneration of this motion ended forced, or a light resistive one ended; not "
     "retried until the reference rests"),
    ("he", hest.HS_SIZE, "-", "the hydraulic estimator's state (controllers.hydraulic_estimator, HS_*)"),
    ("fm", fmon.FM_SIZE, "-", "the fault monitor's state (controllers.fault_monitor, FM_*)"),
])
globals().update(STATE.constants())
#: after the joint blocks: the sample's working arrays (written before read at every sample, never carried
#: from one to the next), so that controller_step allocates nothing (an allocation each cost ~40 ns)
WORK = Layout("W_", [
    ("edges", 5, "1", "a four-way command's edge openings, for the estimator (_four_way)"),
    ("valves", 5 * IM_SIZE, "-", "the joint's inverse-map rows with the identified gains and deadband"),
])
globals().update(WORK.constants())


def state_size(n: int) -> int:
    """Length of the kernel's state array for n joints: n joint blocks, the work block, and three angle
    vectors of n (the configurations the force command is evaluated at: q +- h qdot, q on the reference)."""
    return n * S_SIZE + W_SIZE + 3 * n


S_QDF, S_EQD, S_EUD, S_EGD, S_RLPD, S_ZFD = S_QF + 1, S_EQ + 1, S_EU + 1, S_EG + 1, S_RLP + 1, S_ZF + 1   # rates
TELE = Layout("T_", [
    ("q_ref_rad", 1, "rad", "reference angle"), ("mode", 1, "1", "working mode (M_*)"),
    ("payload_hat_kg", 1, "kg", "payload estimate"), ("torque_hat_Nm", 1, "N m", "lumped torque estimate"),
    ("coulomb_friction_hat_N", 1, "N", "the seals' Coulomb friction estimate"),
    ("beta_hat_Pa", 1, "Pa", "bulk modulus estimate"), ("force_cmd_N", 1, "N", "force command F_d"),
    ("force_N", 1, "N", "measured force P1 A1 - P2 A2"), ("p_offside_ref_Pa", 1, "Pa", "off-side reference"),
    *((f"flow_gain_v{k}", 1, "1", f"valve {k}'s identified flow gain (plant / nominal)") for k in range(1, 6)),
    ("loop_gain_scale", 1, "1", "lambda of _detune"), ("holding", 1, "1", "1: in the in-position hold"),
    ("deadband_shift_V", 1, "V", "the cartridges' identified deadband shift from the datasheet's"),
    ("opening_shape", 1, "1", "the cartridges' identified opening-curve shape c"),
    ("sensor_lost", 1, "1", "1: a reading the joint's laws need is gone: a controlled stop, every valve shut"),
    ("residual_head", 1, "1", "fault monitor: the head's flow residual, fraction of its modelled flow"),
    ("residual_rod", 1, "1", "fault monitor: the rod's"),
    ("fault_alarm", 1, "1", "fault monitor: 1 once a fault is detected"),
    ("fault_isolated", 1, "1", "fault monitor: the fault it named (controllers.fault_monitor.FAULT_NAMES)"),
    ("valves_unavailable", 1, "1", "fault monitor: bit c-1 set: cartridge c is no longer commanded"),
    ("fault_stop", 1, "1", "1: no route for the motion without the faulty part: a controlled stop, valves shut"),
])
globals().update(TELE.constants())
TELEMETRY = TELE.names()                    # the per-joint telemetry names, in the kernel's order


@njit(cache=True)
def cylinder_length(ck, q):
    """(L, dL/dq): pin-to-pin length and moment arm of a cylinder at joint angle q (controllers.nominal)."""
    c, s = math.cos(q), math.sin(q)
    ux, uy, uz = ck[CK_U], ck[CK_U + 1], ck[CK_U + 2]
    bx, by, bz = ck[CK_B], ck[CK_B + 1], ck[CK_B + 2]
    ub = ux * bx + uy * by + uz * bz
    cx, cy, cz = uy * bz - uz * by, uz * bx - ux * bz, ux * by - uy * bx          # u x b
    rx = bx * c + cx * s + ux * ub * (1.0 - c)
    ry = by * c + cy * s + uy * ub * (1.0 - c)
    rz = bz * c + cz * s + uz * ub * (1.0 - c)
    dx, dy, dz = rx - ck[CK_A], ry - ck[CK_A + 1], rz - ck[CK_A + 2]
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    tx, ty, tz = uy * rz - uz * ry, uz * rx - ux * rz, ux * ry - uy * rx          # u x R b
    return length, (dx * tx + dy * ty + dz * tz) / length


@njit(cache=True)
def rigid_body(rb, joint, q):
    """(M0, G0, le2, lg) of joint 0 swing / 1 boom / 2 stick at configuration q (controllers.nominal)."""
    a2, a3 = q[1], q[1] + q[2]
    c2, c3 = math.cos(a2), math.cos(a3)
    mb, cb, lb, ms, cs, ls, mt = rb[RB_MB], rb[RB_CB], rb[RB_LB], rb[RB_MS], rb[RB_CS], rb[RB_LS], rb[RB_MT]
    if joint == 1:
        dt2 = lb * lb + ls * ls + 2.0 * lb * ls * math.cos(q[2])
        m0 = rb[RB_IB] + mb * cb * cb + rb[RB_IS] + ms * (lb * lb + cs * cs + 2.0 * lb * cs * math.cos(q[2])) \
            + rb[RB_IT] + mt * dt2
        g0 = GRAVITY * (mb * cb * c2 + (ms + mt) * lb * c2 + ms * cs * c3 + mt * ls * c3)
        return m0, g0, dt2, lb * c2 + ls * c3
    if joint == 2:
        return (rb[RB_IS] + ms * cs * cs + rb[RB_IT] + mt * ls * ls, GRAVITY * (ms * cs + mt * ls) * c3, ls * ls,
                ls * c3)
    x0 = rb[RB_XB0]
    r_b, r_s, r_t = x0 + cb * c2, x0 + lb * c2 + cs * c3, x0 + lb * c2 + ls * c3
    m0 = rb[RB_ITURRET] + rb[RB_MTURRET] * rb[RB_CTURRET] ** 2 + rb[RB_IB] + rb[RB_IS] + mb * r_b * r_b \
        + ms * r_s * r_s + mt * r_t * r_t
    return m0, 0.0, r_t * r_t, 0.0


@njit(cache=True)
def coupling_inertia(rb, q, m_payload):
    """M23 = M32 of the boom-stick pair (stick absolute angle a3 = q2 + q3), payload included."""
    lb, cs, ls = rb[RB_LB], rb[RB_CS], rb[RB_LS]
    c3 = math.cos(q[2])
    return (rb[RB_IS] + rb[RB_IT] + rb[RB_MS] * (cs * cs + lb * cs * c3)
            + (rb[RB_MT] + m_payload) * (ls * ls + lb * ls * c3))


@njit(cache=True)
def reference(jp, q0, t):
    """Quintic point-to-point segments (t0, t1, q1), starting from q0: (q_d, qdot_d, qddot_d). With a period
    P > 0 the segments repeat at t = P, 2P, ..., each repetition starting where the last segment ended (the
    reference stays continuous whether or not the cycle returns to q0)."""
    q_start = q0
    n = int(jp[J_NSEG])
    period = jp[J_PERIOD]
    if period > 0.0 and n > 0 and t >= period:
        q_start = jp[J_SEG + 3 * (n - 1) + 2]
        t = t - period * math.floor(t / period)
    for k in range(n):
        t0, t1, q1 = jp[J_SEG + 3 * k], jp[J_SEG + 3 * k + 1], jp[J_SEG + 3 * k + 2]
        if t < t0:
            return q_start, 0.0, 0.0
        if t < t1:
            T = t1 - t0
            s = (t - t0) / T
            h = q1 - q_start
            return (q_start + h * s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s),
                    h / T * 30.0 * s * s * (1.0 - s) ** 2,
                    h / (T * T) * 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s))
        q_start = q1
    return q_start, 0.0, 0.0


@njit(cache=True)
def force_command(jp, rb, joint, q, qdot, t, q0, m_hat, d_hat, ck, qddot_other, fc_hat):
    """ARC step 1 (eqs. 22-24): cylinder force command F_d [N], and z2, phi (payload regressor), M_hat.
    qddot_other: reference acceleration of the boom-stick partner joint (inertial coupling feed-forward)."""
    qd, qd_dot, qd_ddot = reference(jp, q0, t)
    qi = q[joint]
    z1 = qi - qd
    qr_dot = qd_dot - jp[J_K1] * z1
    qr_ddot = qd_ddot - jp[J_K1] * (qdot - qd_dot)
    z2 = qdot - qr_dot
    m0, g0, le2, lg = rigid_body(rb, joint, q)
    m_hat_total = m0 + m_hat * le2
    g_hat = g0 + m_hat * GRAVITY * lg
    _, r = cylinder_length(ck, qi)
    # P_Lda + P_Lds1 + P_Lds2 (gains in 1/s, scaled by the inertia so one set suits every joint)
    tau = m_hat_total * (qr_ddot - (jp[J_K2] + jp[J_KS2]) * z2) + g_hat - d_hat
    if joint == 1 or joint == 2:
        tau += coupling_inertia(rb, q, m_hat) * qddot_other
    # the seals' Coulomb friction along the reference's direction (A_f S_f of Yao, Bu, Reedy and Chiu 2000, the
    # paper's ARC with friction modelled; S_f = tanh, smooth; fc_hat adapted): at each reversal it flips, which
    # T_n cannot follow (it integrates; a light stick started its lowering 0.01-0.02 rad behind, measured)
    f_friction = fc_hat * math.tanh(r * qd_dot / jp[J_FCV]) if fc_hat > 0.0 else 0.0
    return tau / r + f_friction, z2, le2 * qr_ddot + GRAVITY * lg, m_hat_total


@njit(cache=True)
def _orifice_gain(vp, dp):
    """Modelled flow of a fully open cartridge at drop dp, i.e. d(flow)/d(opening); 0 if dp <= 0."""
    if dp <= 0.0:
        return 0.0
    return model_flow(vp, 1.0, dp)


@njit(cache=True)
def _select_mode(hp, st, t, v_des, f_des, p1, p2, first, light=False):
    """Task level (module doc, 3a). Returns the mode and whether it changed. `light`: a resistive extension
    regeneration can carry (head pressure it needs within modes.regeneration_resistive_fraction of the supply)."""
    dir_ = st[S_DIR]
    cls = st[S_CLS]                         # +1 resistive, -1 overrunning
    moving = abs(v_des) > hp[H_VON]
    if moving:
        dir_ = 1.0 if v_des > 0.0 else -1.0
    if moving or first:
        # a held joint keeps its working chamber through a load reversal: the off-side set-point rises to
        # keep authority instead (swapping chambers around zero force costs a transient). A new direction is a
        # fresh decision (no band): the class of the old motion says nothing about the new one
        power = f_des * dir_
        band = 0.0 if (first or dir_ != st[S_DIR]) else hp[H_FBAND]
        if power > band:
            cls = 1.0
        elif power < -band:
            cls = -1.0
    dp = (p2 - p1) if dir_ > 0.0 else (p1 - p2)
    # retracting, regeneration is left on the drop low-passed over regen_exit_time (entered on the drop itself):
    # on poppets near 10 Hz the lowering starts with a 20 Hz ring whose dips touched zero for a few ms, and the
    # joint left regeneration and came back 0.15 s later (3 of the base sweep's 200 plants, 3-6 switches a
    # move, measured). The rod is vented there, so a dip only lets valve 3 feed the head from it. Extending,
    # a reversed drop runs head oil into the working rod, so ERR leaves on the raw drop once the dwell since its
    # last switch has passed (filtered there as well, the three-joint sweep's swing error rose from 0.020 to
    # 0.033 rad at the 95th percentile, measured before the blended flow term; 0.030 -> 0.044 worst after it).
    # Within the dwell: entering regeneration rings the chambers (valve 3 opens between them), and the nominal
    # three-joint swing's drop touched zero 80 ms after entering ERR, which ended regeneration for the motion
    # (forced, final: 5541 -> 6575 J once the flow term changed, measured). In EOR throughout: the rod carries
    # the overrunning load, so a dip is a ring, as in a retraction; on 10-15 Hz poppets the stick left EOR
    # 0.15-0.3 s into its lowering and lowered in EO on the pump, which the swing then lacked (three-joint
    # sweep, swing's 95th percentile 0.011 -> 0.0080 rad)
    a = 1.0 - math.exp(-hp[H_DT] / hp[H_TDP]) if (hp[H_TDP] > 0.0 and hp[H_DT] > 0.0) else 1.0
    st[S_DPF] = (p1 - p2) if first else st[S_DPF] + a * ((p1 - p2) - st[S_DPF])
    raw_exit = dir_ > 0.0 and t - st[S_TSW] >= hp[H_DWELL] and st[S_MODE] != M_EOR
    dp_exit = dp if raw_exit else (-st[S_DPF] if dir_ > 0.0 else st[S_DPF])
    regen = st[S_REGEN]
    # an overrunning load regenerates; beyond the paper, so does a light resistive extension (valve 3 carries
    # the rod's outflow into the head, the pump only the area difference; the head then sits at F / (A1 - A2)),
    # on the same exit rules, entered only at its start (below). Leaving it (the load grew past the limit) is
    # final for the motion, as a forced exit is: a heavy swing on slow poppets rang across the limit and went
    # ER -> ERR -> ER -> ERR at the dwell rate (three-joint sweep: 6 swings above two switches a move, at most 5,
    # -> 4, at most 3; measured)
    if not moving:
        st[S_NOREGEN] = 0.0
        st[S_TMOVE] = t
    if st[S_NOREGEN] > 0.0 and st[S_REGEN] == 0.0:
        regen = 0.0
    elif cls < 0.0 or (light and dir_ > 0.0):
        if moving:                          # at rest, first: no regeneration (the next motion's direction is unknown)
            # retracting, the vented rod pushes nothing: regeneration is entered only on a load the head can
            # carry with room for the feedback force (force_margin)
            can = dir_ > 0.0 or f_des > hp[H_FMARGIN]
            stay = regen > 0.0 and dp_exit > hp[H_DPOFF]
            if cls > 0.0:
                # a light resistive extension regenerates from its start, on `light` alone (the drop is what the
                # hold left; the head's set-point makes the next), and is not entered later in the motion.
                # Entered on the drop, heavy swings on slow poppets started in ER, entered ERR after the dwell
                # and rang out of it: 3 switches a move on 4 / 8 / 6 swings of the three-joint draws (seeds
                # 2026 / 7 / 11) -> 0, CP energy at the 95th percentile 6624 -> 6564 J; a 40 kg stick entered
                # it mid-lowering and left it forced 31 ms later (4 switches). Mid-motion on the drop's sign
                # alone, 84 sticks made more than two (measured)
                start = (dp > hp[H_DPON]) if first else t - st[S_TMOVE] <= hp[H_DWELL]   # first: the drop
                regen = 1.0 if ((start and st[S_NOREGEN] == 0.0) or stay) else 0.0
            else:
                regen = 1.0 if ((dp > hp[H_DPON] and can) or stay) else 0.0
        elif regen > 0.0 and dp_exit <= 0.0:
            regen = 0.0
            if cls < 0.0:
                cls = 1.0 if f_des * dir_ > 0.0 else -1.0
    else:
        regen = 0.0
    if dir_ > 0.0:
        mode = (M_ERR if cls > 0.0 else M_EOR) if regen > 0.0 else (M_ER if cls > 0.0 else M_EO)
    else:
        mode = M_RR if cls > 0.0 else (M_ROR if regen > 0.0 else M_RO)
    current = int(st[S_MODE])
    if (mode == M_ERR and current == M_EOR) or (mode == M_EOR and current == M_ERR):
        mode = current                      # the same valves: a load crossing zero while regenerating is no switch
    forced = (current == M_EOR or current == M_ERR or current == M_ROR) and dp_exit <= 0.0   # regeneration impossible
    if first or (mode != current and (t - st[S_TSW] >= hp[H_DWELL] or forced)):
        if (forced or current == M_ERR) and regen == 0.0:
            st[S_NOREGEN] = 1.0
        st[S_DIR], st[S_CLS], st[S_REGEN] = dir_, cls, regen
        if mode != current or first:
            st[S_MODE] = mode
            st[S_TSW] = t
            if regen > 0.0:
                st[S_DPF] = p1 - p2          # regeneration entered on the drop itself: the exit filter starts there
            if not first:
                st[S_SWITCHES] += 1.0
            return mode, True
    return current, False


@njit(cache=True)
def _partner(params, state, n, joint):
    """Block index of the other joint of the boom-stick pair if it is controlled here and started, else -1
    (a passive partner has its valves shut and moves with this joint)."""
    want = 2 if joint == 1 else (1 if joint == 2 else -1)
    for k in range(n):
        jk = params[H_SIZE + k * J_SIZE:H_SIZE + (k + 1) * J_SIZE]
        if int(jk[J_INDEX]) == want and jk[J_ACTIVE] != 0.0 and state[k * S_SIZE + S_INIT] != 0.0:
            return k
    return -1


@njit(cache=True)
def _partner_acceleration(params, state, n, joint, t):
    """Reference acceleration of the other joint of the boom-stick pair (0 without one)."""
    k = _partner(params, state, n, joint)
    if k < 0:
        return 0.0
    return reference(params[H_SIZE + k * J_SIZE:H_SIZE + (k + 1) * J_SIZE], state[k * S_SIZE + S_Q0], t)[2]


#: Pa: a pressure reading beyond +-this (or not a number) is no reading: past any transducer's range here. Not
#: 0: a noisy reading of a chamber near vacuum may fall below zero (measured on the uncertainty sweeps)
P_PLAUSIBLE_MAX = 1.0e8
#: a reconfigured motion is tried only if the pressure it needs is below this fraction of the measured supply
FEASIBLE_SUPPLY = 0.9
#: a named supply fault below this fraction of its nominal setting (above tank) stops every joint
SUPPLY_LOST = 0.25


@njit(cache=True, inline="always")
def _plausible(p):
    return -P_PLAUSIBLE_MAX <= p <= P_PLAUSIBLE_MAX          # False for NaN


@njit(cache=True)
def _report_sensor_lost(te):
    """A joint's telemetry while a reading its laws need is gone: the flag, and NaN for what is not computed
    (the reference and the hold flag are the caller's)."""
    for k in range(T_SIZE):
        if k != T_Q_REF_RAD and k != T_HOLDING:
            te[k] = np.nan
    te[T_SENSOR_LOST] = 1.0


@njit(cache=True)
def _reconfigure(fm, mode, p_diff, ps):
    """After a cartridge is found stuck shut or stuck open (the monitor's mask: either way it no longer does
    what it is commanded to): the mode among those that do not use it
    and can still make the motion, or -1 (none: a controlled stop). `p_diff`: the pressure an extension needs
    with both chambers joined, F / (A1 - A2); entered below FEASIBLE_SUPPLY of the supply, left above it.
    Sec. 3.1's valve sets: ER / EO use 2 and 5, EOR / ERR 3 (rod -> head) and 2, RR / RO 4 and 1, ROR 3 and 5
    (1 for an excess). Extending without 2 or without 5: the chambers joined through 3 and fed through 4
    (M_DIFF, `_differential`); EOR / ERR without 5 would run the rod's outflow into the head under the
    off-side loop, which on a rod pressurised by the stuck valve drained both chambers through valve 1 and let
    the boom fall (measured: 0.85 rad)."""
    if fm[fmon.FM_MASK] == 0.0:
        return mode
    m1, m2, m3 = fmon.masked(fm, CV1), fmon.masked(fm, CV2), fmon.masked(fm, CV3)
    m4, m5 = fmon.masked(fm, CV4), fmon.masked(fm, CV5)
    if mode == M_ER or mode == M_EO or mode == M_EOR or mode == M_ERR or mode == M_DIFF:
        if m3:                              # no cross port: the paper's two-valve extension or nothing
            if m2 or m5:
                return -1
            return M_EO if mode == M_EO or mode == M_EOR else M_ER
        if m2 or m5:                        # the head fed from the rod through 3, the rod through 4
            limit = ps if fm[fmon.FM_MODE] == M_DIFF else FEASIBLE_SUPPLY * ps
            return M_DIFF if (not m4 and p_diff < limit) else -1
        return mode
    if m1:                                  # the head drained through 3 into the vented rod
        if m3 or m5 or mode == M_RR:
            return -1
        return M_ROR
    if m4:
        if mode == M_RR:
            return -1
        if mode == M_RO:
            return -1 if (m3 or m5) else M_ROR
        return mode
    if (m3 or m5) and mode == M_ROR:
        return M_RO
    return mode


# one signature: its constant flags' call sites would compile a specialisation each (cold start)
@njit_one("void(" + ", ".join(["float64[::1]"] * 4 + ["float64"] * 9) + ", boolean)")
def _monitor(hp, mp, jp, st, p1, p2, ps, pt, v1, v2, a1, a2, t, moving):
    """The fault monitor's sample (controllers.fault_monitor), after the estimator's: it reads its filters.
    The adaptive estimates a stuck cartridge wound up between the residual's crossing and the isolation (the
    lumped torque ran to its bound within 0.1 s, and the load force it implies ruled out every route) are
    put back as they were at the crossing."""
    mon = st[S_FM:S_FM + fmon.FM_SIZE]
    over, mask = mon[fmon.FM_OVER], mon[fmon.FM_MASK]
    fmon.step(mp, mon, st[S_HE:S_HE + hest.HS_SIZE], jp[J_B0], p1, p2, ps, pt,
              hp[H_PSNOM], v1, v2, a1, a2, hp[H_DT], t, 1.0 if moving else 0.0)
    if over == 0.0 and mon[fmon.FM_OVER] > 0.0:
        mon[fmon.FM_SAVED], mon[fmon.FM_SAVED + 1], mon[fmon.FM_SAVED + 2] = st[S_M], st[S_D], st[S_FC]
    if mon[fmon.FM_MASK] != mask:
        st[S_M], st[S_D], st[S_FC] = mon[fmon.FM_SAVED], mon[fmon.FM_SAVED + 1], mon[fmon.FM_SAVED + 2]


@njit(cache=True)
def _differential(jp, vp, st, fm, volts, i, p1, p2, ps, pt, v1, v2, a1, a2, xdot_flow, fdot_target, beta, qdz):
    """Extension with both chambers joined (M_DIFF, beyond the paper: valve 2 stuck shut): valve 3 fully open,
    so P1 ~ P2 = P and F = (P - P_t)(A1 - A2); eq. 2 of the joined volume, (V1 + V2) P' / beta = Q - (A1 - A2)
    xdot, gives the net flow for the force rate of ARC step 2 (eqs. 29-34), in through valve 4 (supply -> rod)
    and out through valve 5 (or valve 1 if 5 is out too)."""
    area = a1 - a2
    q_net = area * xdot_flow + (v1 + v2) * fdot_target / (beta * area)
    volts[i, CV3] = inverse_row(vp, CV3)[VM_UMAX]
    if q_net > 0.0:
        volts[i, CV4] = flow_to_volts(inverse_row(vp, CV4), q_net, ps - p2, qdz, 0.0)
    elif not fmon.masked(fm, CV5):
        volts[i, CV5] = flow_to_volts(inverse_row(vp, CV5), -q_net, p2 - pt, qdz, 0.0)
    else:
        volts[i, CV1] = flow_to_volts(inverse_row(vp, CV1), -q_net, p1 - pt, qdz, 0.0)


# one signature: its constant flags' call sites would compile a specialisation each (cold start)
@njit_one("void(float64[::1], float64[::1], boolean)")
def _report_monitor(te, fm, stop):
    te[T_RESIDUAL_HEAD], te[T_RESIDUAL_ROD] = fm[fmon.FM_RH], fm[fmon.FM_RR]
    te[T_FAULT_ALARM], te[T_FAULT_ISOLATED] = fm[fmon.FM_ALARM], fm[fmon.FM_CODE]
    te[T_VALVES_UNAVAILABLE], te[T_FAULT_STOP] = fm[fmon.FM_MASK], 1.0 if stop else 0.0


@njit(cache=True)
def controller_step(t, sensors, state, params, volts, tele):
    hp = params[:H_SIZE]
    rb = params[H_RB:H_RB + RB_SIZE]
    n = int(hp[H_N])
    kind = int(hp[H_KIND])
    dt = hp[H_DT]
    pt = hp[H_PTANK]
    q = sensors[:n]
    ps = sensors[3 * n]
    supply_dead = not _plausible(ps)
    if supply_dead:
        ps = hp[H_PSNOM]             # a dead supply transducer: the pump's datasheet setting instead
    mp = hp[H_FMON:H_FMON + fmon.MP_SIZE]
    monitor = kind == KIND_PV and mp[fmon.MP_ON] != 0.0
    any_moving = False                   # the monitor's supply check: is any motion demanded of the pump?
    if monitor:
        for i in range(n):
            jp = params[H_SIZE + i * J_SIZE:H_SIZE + (i + 1) * J_SIZE]
            if jp[J_ACTIVE] != 0.0 and state[i * S_SIZE + S_INIT] != 0.0:
                any_moving = any_moving or reference(jp, state[i * S_SIZE + S_Q0], t)[1] != 0.0
    angles_ok = True
    for i in range(n):
        angles_ok = angles_ok and math.isfinite(q[i])
    dm_payload, m_lo, m_hi, m_shared_at = 0.0, -np.inf, np.inf, -1
    work = state[n * S_SIZE:]
    edges = work[W_EDGES:W_EDGES + 5]    # a four-way command's edge openings, for the estimator (_four_way)
    for c in range(5):
        edges[c] = 0.0
    qp = work[W_SIZE:W_SIZE + n]
    qm = work[W_SIZE + n:W_SIZE + 2 * n]
    q_on_ref = work[W_SIZE + 2 * n:W_SIZE + 3 * n]
    for i in range(n):
        jp = params[H_SIZE + i * J_SIZE:H_SIZE + (i + 1) * J_SIZE]
        st = state[i * S_SIZE:(i + 1) * S_SIZE]
        te = tele[i * T_SIZE:(i + 1) * T_SIZE]
        ck = jp[J_CK:J_CK + CK_SIZE]
        joint = int(jp[J_INDEX])
        p1, p2 = sensors[n + i], sensors[2 * n + i]
        for c in range(5):
            volts[i, c] = 0.0
        # a reading a law needs is gone (a dead transducer, a lost encoder: docs/controllers.md, "When a sensor
        # fails"). Without a chamber pressure the joint degrades to the PID law on the same valves (it needs
        # only the angles); without an angle, or from the first sample, a controlled stop: every cartridge shut
        # (they hold the load). No law or filter is fed the missing value; the ARC resumes when it is back
        pressures_lost = kind != KIND_PID and not (_plausible(p1) and _plausible(p2))
        mon = st[S_FM:S_FM + fmon.FM_SIZE]
        if monitor and jp[J_ACTIVE] != 0.0:
            # a dead transducer is named at once (no plausible reading); the first sample starts the monitor
            if st[S_INIT] == 0.0:
                fmon.reset(mon)
            if not angles_ok:
                fmon.name_fault(mon, fmon.F_NO_ANGLE, t)
            elif pressures_lost:
                fmon.name_fault(mon, fmon.F_P_HEAD if not _plausible(p1) else fmon.F_P_ROD, t)
            elif supply_dead:
                fmon.name_fault(mon, fmon.F_SUPPLY, t)
        if jp[J_ACTIVE] != 0.0 and (not angles_ok or (pressures_lost and st[S_INIT] == 0.0)):
            _report_sensor_lost(te)
            if st[S_INIT] != 0.0:
                te[T_Q_REF_RAD] = reference(jp, st[S_Q0], t)[0]
                te[T_MODE] = st[S_MODE] if kind == KIND_PV else M_FOURWAY
            te[T_HOLDING] = 1.0
            if monitor:
                _report_monitor(te, mon, True)
            continue
        first = st[S_INIT] == 0.0
        if first:
            st[S_INIT], st[S_QF], st[S_QDF], st[S_Q0] = 1.0, q[i], 0.0, q[i]
            st[S_M], st[S_D], st[S_B], st[S_FC] = jp[J_M0], jp[J_D0], jp[J_B0], jp[J_FC]
            st[S_QH], st[S_QR], st[S_INT] = 0.0, 0.0, 0.0
            st[S_DIR], st[S_CLS], st[S_REGEN], st[S_MODE], st[S_TSW] = 1.0, 1.0, 0.0, -1.0, t
            st[S_TMOVE], st[S_TREST] = t, t
            st[S_LAM], st[S_RLP], st[S_RLPD], st[S_RMS], st[S_HOLD] = 1.0, 0.0, 0.0, 0.0, 0.0
            st[S_ZF], st[S_ZFD], st[S_ZHOLD] = 0.0, 0.0, 0.0
            hest.reset(jp[J_HE:J_HE + hest.HP_SIZE], st[S_HE:S_HE + hest.HS_SIZE], p1, p2)
        # 2. velocity: state-variable filter on the encoder, discretised exactly (zero-order hold on q), so
        # that it stays stable for any w_f dt (explicit Euler diverges past w_f dt ~ 1: 500 rad/s at 500 Hz)
        filter2(jp[J_FIL:J_FIL + 6], st, S_QF, q[i])
        qdot = st[S_QDF]
        a1, a2 = ck[CK_A1], ck[CK_A2]
        length, r = cylinder_length(ck, q[i])
        x = length - ck[CK_LCLOSED]
        v1 = ck[CK_VD1] + a1 * x
        v2 = ck[CK_VD2] + a2 * (ck[CK_STROKE] - x)
        xdot = r * qdot
        vp = jp[J_VALVES:J_VALVES + 5 * IM_SIZE]
        te[T_SENSOR_LOST] = 0.0
        if jp[J_ACTIVE] == 0.0:              # passive: valves shut, nothing to track
            for k in range(T_SIZE):
                te[k] = np.nan
            continue
        qd, qd_dot, _ = reference(jp, st[S_Q0], t)
        te[T_Q_REF_RAD] = qd
        if monitor:
            fmon.watch_encoder(mp, mon, q[i], qd, ps, pt, hp[H_PSNOM])
        filter2(hp[H_FHOLD:H_FHOLD + 6], st, S_ZF, q[i] - qd)
        holding = _hold(hp, jp, st, q[i] - qd, qd_dot, t) and not first   # first: the mode is chosen
        te[T_HOLDING] = 1.0 if holding else 0.0
        if kind == KIND_PID or pressures_lost:
            if pressures_lost:               # the ARC's estimates are not updated meanwhile
                _report_sensor_lost(te)
                if monitor:
                    _report_monitor(te, mon, False)
            if holding:                      # in position: valves shut, the integrator kept
                te[T_MODE] = M_FOURWAY
                continue
            e = qd - q[i]
            u = jp[J_KP] * e + jp[J_KI] * st[S_INT] + jp[J_KD] * (qd_dot - qdot) + jp[J_KV] * qd_dot
            if -1.0 < u < 1.0:
                st[S_INT] += dt * e                                  # anti-windup: integrate unsaturated only
            _four_way(jp, vp, volts, edges, i, min(max(u, -1.0), 1.0) * (1.0 if r > 0.0 else -1.0))
            te[T_MODE] = M_FOURWAY
            continue
        if jp[J_EST] == EST_PREDICTION and jp[J_UFG] != 0.0:
            # the ARC's inverse maps use the identified flow gains (the paper's Q-tilde, eq. 5, made known) and
            # the identified deadband (its shift stays 0 with gains.identification_deadband_variance = 0)
            vp_own = work[W_VALVES:W_VALVES + 5 * IM_SIZE]
            for k in range(5 * IM_SIZE):     # element by element: an array assignment compiles numba's
                vp_own[k] = vp[k]            # shape-mismatch error path (2.4 s of a cold start, measured)
            vp = vp_own
            he = st[S_HE:S_HE + hest.HS_SIZE]
            shift = hest.deadband_shift_hat(he)
            for c in range(5):
                vp[IM_SIZE * c + VM_K] *= hest.gain_hat(he, c)
                vp[IM_SIZE * c + VM_UDB] += shift
        # 3b. ARC step 1
        qdd_other = _partner_acceleration(params, state, n, joint, t)
        f_d, z2, phi_m, m_tot = force_command(jp, rb, joint, q, qdot, t, st[S_Q0], st[S_M], st[S_D], ck, qdd_other,
                                              st[S_FC])
        force = (p1 - pt) * a1 - (p2 - pt) * a2
        m0, g0, le2, lg = rigid_body(rb, joint, q)
        # one payload, one estimate: every joint's law moves it (applied after the loop). The boom's gravity
        # regressor is strong where the stick's is near zero (stick near vertical)
        if jp[J_EST] == EST_PREDICTION:
            dm_payload += dt * _prediction_error_step(jp, rb, params, state, sensors, n, i, joint, q, r * force,
                                                      m0, g0, le2, lg, first)
        else:
            dm_payload -= dt * jp[J_GM] * phi_m * z2
        m_lo, m_hi = max(m_lo, jp[J_MMIN]), min(m_hi, jp[J_MMAX])
        if m_shared_at < 0:
            m_shared_at = i
        # a controlled stop the monitor's fault forces whatever the motion: no angle to control (the encoder), or
        # no supply to move with (the valves that shut hold the load)
        # ... or after a named fault the joint fell too far behind its reference to trust the route found
        # (not for a cartridge stuck open: it goes on passing flow with the others shut)
        if monitor and mon[fmon.FM_CODE] != fmon.F_NONE and mon[fmon.FM_CODE] != fmon.F_UNISOLATED and not (
                fmon.F_OPEN <= mon[fmon.FM_CODE] < fmon.F_OPEN + 5):
            if abs(q[i] - qd) > mp[fmon.MP_STOPERR]:
                mon[fmon.FM_HALT] = 1.0
            elif abs(q[i] - qd) < 0.5 * mp[fmon.MP_STOPERR]:
                mon[fmon.FM_HALT] = 0.0
        stop = monitor and (mon[fmon.FM_CODE] == fmon.F_ENCODER or mon[fmon.FM_HALT] != 0.0 or (
            mon[fmon.FM_CODE] == fmon.F_SUPPLY and ps < pt + SUPPLY_LOST * (hp[H_PSNOM] - pt)))
        if holding or stop:
            # in position: valves shut (they hold the load), the payload law goes on (a still arm is a clean
            # static measurement), T_n is frozen (z2 is noise), the estimator's valve observer sees them shut
            # bumpless resumption: the off-side reference restarts from the measured pressure, as at a switch
            _report(te, jp, vp, st, st[S_B], f_d, force, st[S_LAM])
            te[T_MODE] = st[S_MODE] if kind == KIND_PV else M_FOURWAY
            _shut(hp, mp, jp, st, volts[i], p1, p2, ps, pt, v1, v2, a1, a2, xdot, t, monitor, any_moving)
            te[T_P_OFFSIDE_REF_PA] = st[S_PREF] if kind == KIND_PV else np.nan
            if monitor:
                _report_monitor(te, mon, stop)
            continue
        # T_n's rate per unit inertia, as k2's (docs/arc-derivation.md sec. 2): with a fixed N m/rad rate the loop
        # z2 -> T_n had its corner at sqrt(gamma / M), 38 rad/s at damping 0.33 on an empty stick (M 6.9 kg m^2)
        # against 13 rad/s on the boom, and the light stick oscillated at 5 Hz until the shared pump ran dry
        # (not while a fault stops the joint: it cannot follow, and T_n would wind up to its bound)
        if not (monitor and mon[fmon.FM_MODE] < 0.0 and mon[fmon.FM_ALARM] != 0.0):
            st[S_D] = min(max(st[S_D] + dt * jp[J_GD] * m_tot * z2, jp[J_DMIN]), jp[J_DMAX])
        if jp[J_GF] > 0.0:
            # A_f on its regressor S_f (Yao, Bu, Reedy and Chiu 2000), at T_n's rate per unit inertia: F_d holds
            # F_c S_f, so dF_d/dF_c = S_f, and the law is T_n's mapped through 1/r (docs/arc-derivation.md sec. 2)
            s_f = math.tanh(r * qd_dot / jp[J_FCV])
            st[S_FC] = min(max(st[S_FC] - dt * jp[J_GF] * m_tot * z2 * s_f / r, 0.0), jp[J_FCMAX])
        z3 = force - f_d
        lam = _detune(jp, st, z3 / a1, first, dt)
        if abs(q[i] - qd) > jp[J_OSCBAND]:
            lam = 1.0                        # pushed out of position: full gains
        elif qd_dot != 0.0:
            # moving: no lower than detune_motion_min (tracking needs gain); lowering by regeneration full gains,
            # since the pump delivers nothing there whatever the loop does
            lam = max(lam, jp[J_OSCMOVE]) if (kind != KIND_PV or st[S_MODE] != M_ROR) else 1.0
        # 3c. step 2: dF_d/dt along the calculable dynamics (finite difference of F_d itself, not of signals)
        qddot_c = (r * force - (g0 + st[S_M] * GRAVITY * lg) + st[S_D]) / m_tot
        h = 1e-4
        for k in range(n):          # every joint moves along its estimated velocity (the boom moves the stick's load)
            vk = qdot if k == i else state[k * S_SIZE + S_QDF]
            qp[k] = q[k] + h * vk
            qm[k] = q[k] - h * vk
        fp = force_command(jp, rb, joint, qp, qdot + h * qddot_c, t + h, st[S_Q0], st[S_M], st[S_D], ck,
                           qdd_other, st[S_FC])[0]
        fm = force_command(jp, rb, joint, qm, qdot - h * qddot_c, t - h, st[S_Q0], st[S_M], st[S_D], ck,
                           qdd_other, st[S_FC])[0]
        fdot_c = (fp - fm) / (2.0 * h)
        fdot_model = fdot_c - jp[J_W23] * r / m_tot * z2
        fdot_fb = -lam * (jp[J_K3] + jp[J_KS3]) * z3
        beta = st[S_B]
        # the feedback terms are turned into flow with the nominal beta, the model terms with beta_hat: the
        # loop gain is then k3 beta / beta_nom whatever the estimate does (unmodelled valve lag biases it low,
        # which raised the gain, then the limit cycle biased it further: a Rohrs-type loop, measured)
        fdot_target = fdot_model + fdot_fb * beta / jp[J_B0]
        _report(te, jp, vp, st, beta, f_d, force, lam)
        te[T_MODE] = 0.0
        # the velocity in the working flow A xdot (docs/arc-derivation.md sec. 3, beyond the paper; pv-arc and the
        # four-way ARC alike): a share flow_velocity_blend of the measured, the rest the reference velocity
        # qr_dot of eq. 22. With the measured velocity alone a relative flow error eps of the valves becomes an
        # acceleration error eps rho (k2 + ks2) xdot, rho = omega_h^2 / ((k3 + ks3)(k2 + ks2)), ~4-8 on the
        # stick: a light stick on progressive cartridges went stop-and-go at 3 Hz and its lurches drained the
        # shared pump. The unmatched share acts as a hydraulic spring on the tracking error; on a heavy joint
        # (rho ~0.7) with poppets slow enough to have lowered its gains it rang at 5 Hz, so there the measured
        # velocity is kept
        c_x = a1 * a1 / v1 + a2 * a2 / v2                   # K_h / beta: the chambers' stiffness on the piston
        share = jp[J_FVB]
        if st[S_LAM] < 1.0:                                 # gains lowered: only a joint with rho above the ratio
            rho = beta * c_x * r * r / (m_tot * (jp[J_K3] + jp[J_KS3]) * (jp[J_K2] + jp[J_KS2]))
            if rho <= jp[J_FVR]:
                share = 1.0
        xdot_flow = share * xdot + (1.0 - share) * r * (qd_dot - jp[J_K1] * (q[i] - qd))
        if kind == KIND_FOUR_WAY:
            # F' = beta [u g(sign u) - (A1^2/V1 + A2^2/V2) xdot]; solve for u, adapt beta on psi = F'/beta
            need = fdot_target / beta + c_x * xdot_flow
            if need >= 0.0:
                g = (a1 / v1 * _orifice_gain(inverse_row(vp, CV2), ps - p1)
                     + a2 / v2 * _orifice_gain(inverse_row(vp, CV5), p2 - pt))
            else:
                g = (a1 / v1 * _orifice_gain(inverse_row(vp, CV1), p1 - pt)
                     + a2 / v2 * _orifice_gain(inverse_row(vp, CV4), ps - p2))
            u = need / g if g > 0.0 else 0.0
            u = min(max(u, -1.0), 1.0)
            psi = u * g - c_x * xdot
            _four_way(jp, vp, volts, edges, i, u)
            if jp[J_EST] == EST_PREDICTION:
                _identify(jp, st, edges, p1, p2, ps, pt, v1, v2, a1, a2, xdot, qd_dot != 0.0)
            else:
                _tracking_beta(jp, st, beta, psi, z3, dt)
            te[T_MODE] = M_FOURWAY
            continue
        # 3a. task level: the mode, from the load force the model predicts along the reference (F_d at z1 = z2
        # = 0). Not F_d itself: its feedback terms answer the transient a switch causes, and near zero load the
        # selector then switches back at the dwell rate (a limit cycle through the mode logic)
        _, r_d = cylinder_length(ck, qd)
        for k in range(n):
            q_on_ref[k] = q[k]
        q_on_ref[i] = qd
        f_load = force_command(jp, rb, joint, q_on_ref, qd_dot, t, st[S_Q0], st[S_M], st[S_D], ck, qdd_other,
                               st[S_FC])[0]
        # the rod working: the force the head must carry with the rod g_wmin above tank (p_need, below), or, in
        # an extension by regeneration, g_wmin above the head (P1 A1 - P2 A2 = F): P_regen
        f_rod = f_load + hp[H_FMARGIN] + a2 * hp[H_GWMIN]
        p_regen = pt + f_rod / (a1 - a2)
        light = p_regen < pt + hp[H_RRES] * (ps - pt) * (1.0 if st[S_REGEN] > 0.0 else 0.8)
        mode, switched = _select_mode(hp, st, t, r_d * qd_dot, f_load, p1, p2, first, light)
        if monitor and mon[fmon.FM_MASK] != 0.0:
            # a cartridge is stuck shut: a route around it, or a controlled stop (_reconfigure)
            # feasible on the static load the model predicts (gravity with the payload estimate, no T_n: the
            # fault winds it up while the joint cannot follow), with the feedback's margin
            f_static = (g0 + st[S_M] * GRAVITY * lg) / r + hp[H_FMARGIN]
            mode = _reconfigure(mon, mode, pt + f_static / (a1 - a2), ps)
            if mode < 0:
                mon[fmon.FM_MODE] = -1.0
                te[T_MODE] = st[S_MODE]
                _shut(hp, mp, jp, st, volts[i], p1, p2, ps, pt, v1, v2, a1, a2, xdot, t, monitor, any_moving)
                te[T_P_OFFSIDE_REF_PA] = np.nan
                _report_monitor(te, mon, True)
                continue
            switched = switched or mode != mon[fmon.FM_MODE]
        if monitor:
            mon[fmon.FM_MODE] = mode
        head_works = mode == M_ER or mode == M_RO or mode == M_ROR
        if switched:
            st[S_PREF] = p2 if head_works else p1                    # bumpless: start from the measured pressure
        # off-side reference: the lowest pressure that keeps the working chamber >= g_wmin above tank for the
        # commanded force (never below the set-point), approached with a first-order lag (bumpless)
        if head_works:
            p_need = pt + (a1 * hp[H_GWMIN] - f_load + hp[H_FMARGIN]) / a2
        else:
            p_need = pt + f_rod / a1
            if mode == M_EOR or mode == M_ERR:
                p_need = max(p_need, p_regen)      # the rod above the head: the cross flow keeps its direction
        pref_dot = (max(hp[H_POFF], p_need) - st[S_PREF]) / hp[H_TAUREF]
        st[S_PREF] += dt * pref_dot
        te[T_MODE], te[T_P_OFFSIDE_REF_PA] = mode, st[S_PREF]
        if mode == M_DIFF:
            _differential(jp, vp, st, mon, volts, i, p1, p2, ps, pt, v1, v2, a1, a2, xdot_flow, fdot_target, beta,
                          hp[H_QDZ])
            te[T_P_OFFSIDE_REF_PA] = np.nan
            _identify(jp, st, volts[i], p1, p2, ps, pt, v1, v2, a1, a2, xdot, qd_dot != 0.0)
            _monitor(hp, mp, jp, st, p1, p2, ps, pt, v1, v2, a1, a2, t, any_moving)
            _report_monitor(te, mon, False)
            continue
        # working chamber flow (step 2) and off-side flow (pressure ARC, eqs. 10-12)
        if head_works:
            q_head = a1 * xdot_flow + v1 * (fdot_target + a2 * pref_dot) / (a1 * beta)
            psi = a1 * (q_head - a1 * xdot) / v1
            e_p = p2 - st[S_PREF]
            kp = lam * v2 * jp[J_WP] / jp[J_B0]
            q_rod = -a2 * xdot + v2 * pref_dot / beta - st[S_QR] - kp * e_p
            # in retract-overrunning regeneration valve 5 vents the rod: nothing regulates p2, so theta_Q
            # (eq. 18) is held; integrating p2 - P_ref there wound it to its bound in every paper run, and
            # on the next cycles the rod sat 114 kPa above its reference (measured)
            if mode != M_ROR:
                st[S_QR] = min(max(st[S_QR] + dt * jp[J_GQ] * e_p / v2, jp[J_QMIN]), jp[J_QMAX])
        else:
            q_rod = -a2 * xdot_flow + v2 * (a1 * pref_dot - fdot_target) / (a2 * beta)
            psi = -a2 * (q_rod + a2 * xdot) / v2
            e_p = p1 - st[S_PREF]
            kp = lam * v1 * jp[J_WP] / jp[J_B0]
            # extending by regeneration the rod's outflow feeds the head through valve 3: one cross flow, so the
            # head's term takes the rod's velocity. With the measured one here the mismatch (1 - share) A1 (r qr_dot
            # - xdot) fell to valves 2 and 1, and the modes tour's stick rang at 12 Hz while it let itself down,
            # shaking the held boom to 0.0047 rad (0.0012 with one velocity, measured)
            xdot_head = xdot_flow if (mode == M_EOR or mode == M_ERR) else xdot
            q_head = a1 * xdot_head + v1 * pref_dot / beta - st[S_QH] - kp * e_p
            st[S_QH] = min(max(st[S_QH] + dt * jp[J_GQ] * e_p / v1, jp[J_QMIN]), jp[J_QMAX])
        # 3e. chamber flows -> cartridges of the mode -> volts (valve c's flow is positive in its port direction)
        qdz = hp[H_QDZ]
        # a share (gains.identification_shape_use) of the identified opening curve, only in motion: its slope near
        # closure, 1 / (1 - c), raises the small-signal loop gain (at rest: a hold that cycles), and in full it made
        # every mode switch ring (controllers.arc, measured). Gated on the ripple detector instead, the switch-off
        # mid-motion was itself a bump in the force
        shaped = jp[J_EST] == EST_PREDICTION and qd_dot != 0.0
        shape = jp[J_SHU] * hest.shape_hat(st[S_HE:S_HE + hest.HS_SIZE]) if shaped else 0.0
        if mode == M_EOR or mode == M_ERR:
            q_rh = max(-q_rod, 0.0)                                   # rod -> head through valve 3
            # rod -> head (an opening is direction-free)
            volts[i, CV3] = flow_to_volts(inverse_row(vp, CV3), q_rh, p2 - p1, qdz, shape)
            if q_rod > 0.0:
                volts[i, CV4] = flow_to_volts(inverse_row(vp, CV4), q_rod, ps - p2, qdz, shape)
            rest = q_head - q_rh
            volts[i, CV2] = flow_to_volts(inverse_row(vp, CV2), rest, ps - p1, qdz, shape)
            volts[i, CV1] = flow_to_volts(inverse_row(vp, CV1), -rest, p1 - pt, qdz, shape)
        elif mode == M_ROR:
            q_out = max(-q_head, 0.0)
            # the paper drains the head's excess over the rod's fill through valve 1 (rorv1); by default it goes
            # through valve 3 and out of the vented rod: one cartridge at a larger opening, farther from its
            # deadband than two small ones (controllers.arc.MODES: measured on the sweeps)
            if monitor and fmon.masked(mon, CV1):
                q3 = q_out                  # valve 1 stuck shut: all of it through valve 3 (_reconfigure)
            elif hp[H_RORV1] != 0.0:
                q3 = min(q_out, 1.2 * a2 * abs(xdot))
            else:       # valve 1 takes only what valve 3 cannot pass (its model's full-open flow, with headroom)
                q3 = min(q_out, ROR_VALVE3_SHARE * _orifice_gain(inverse_row(vp, CV3), p1 - p2))
            volts[i, CV3] = flow_to_volts(inverse_row(vp, CV3), q3, p1 - p2, qdz, shape)
            volts[i, CV1] = flow_to_volts(inverse_row(vp, CV1), q_out - q3, p1 - pt, qdz, shape)
            volts[i, CV2] = flow_to_volts(inverse_row(vp, CV2), q_head, ps - p1, qdz, shape)
            volts[i, CV5] = inverse_row(vp, CV5)[VM_UMAX]                    # valve 5 fully open (anti-cavitation)
        else:
            # sec. 3.1: extending, valve 2 feeds the head and valve 5 drains the rod; retracting, valve 4 feeds
            # the rod and valve 1 drains the head; "the remaining three valves are closed". Here the other two
            # take a reversed chamber flow only past H_VSET (large: the paper's sets; 0: by flow sign)
            extend = mode == M_ER or mode == M_EO
            qdz_ext = qdz if extend else max(qdz, hp[H_VSET])      # the mode's own two cartridges: qdz
            qdz_ret = qdz if not extend else max(qdz, hp[H_VSET])  # the other two: only past the threshold
            volts[i, CV2] = flow_to_volts(inverse_row(vp, CV2), q_head, ps - p1, qdz_ext, shape)
            volts[i, CV5] = flow_to_volts(inverse_row(vp, CV5), -q_rod, p2 - pt, qdz_ext, shape)
            volts[i, CV1] = flow_to_volts(inverse_row(vp, CV1), -q_head, p1 - pt, qdz_ret, shape)
            volts[i, CV4] = flow_to_volts(inverse_row(vp, CV4), q_rod, ps - p2, qdz_ret, shape)
        if monitor and mon[fmon.FM_MASK] != 0.0:
            for c in range(5):
                if fmon.masked(mon, c):
                    volts[i, c] = 0.0
        if jp[J_EST] == EST_PREDICTION:
            _identify(jp, st, volts[i], p1, p2, ps, pt, v1, v2, a1, a2, xdot, qd_dot != 0.0)
            if monitor:
                _monitor(hp, mp, jp, st, p1, p2, ps, pt, v1, v2, a1, a2, t, any_moving)
                _report_monitor(te, mon, False)
        else:
            # the tracking law only while the working flow is realisable: well above the dead zone and no
            # cartridge saturated (flow the valves cannot deliver would read as a softer fluid)
            q_work = q_head if head_works else q_rod
            saturated = False
            for c in range(5):
                if c != CV5 or mode != M_ROR:
                    saturated = saturated or volts[i, c] >= vp[IM_SIZE * c + VM_UMAX]
            if abs(q_work) > 3.0 * qdz and not saturated:
                _tracking_beta(jp, st, beta, psi, z3, dt)
    _update_payload(params, state, n, m_shared_at, dm_payload, m_lo, m_hi)


@njit(cache=True)
def _report(te, jp, vp, st, beta, f_d, force, lam):
    """The telemetry every ARC sample reports: estimates, force command and force, the flow gains the
    inverse maps use (nominal: 1) and the loop-gain scale (mode and off-side reference: the caller)."""
    te[T_PAYLOAD_HAT_KG], te[T_TORQUE_HAT_NM], te[T_BETA_HAT_PA] = st[S_M], st[S_D], beta
    te[T_COULOMB_FRICTION_HAT_N] = st[S_FC]
    te[T_FORCE_CMD_N], te[T_FORCE_N] = f_d, force
    for c in range(5):
        k_nominal = jp[J_VALVES + IM_SIZE * c + VM_K]         # 0: none there (a spool's cross port)
        te[T_FLOW_GAIN_V1 + c] = vp[IM_SIZE * c + VM_K] / k_nominal if k_nominal > 0.0 else np.nan
    te[T_LOOP_GAIN_SCALE] = lam
    te[T_DEADBAND_SHIFT_V] = hest.deadband_shift_hat(st[S_HE:S_HE + hest.HS_SIZE])
    te[T_OPENING_SHAPE] = hest.shape_hat(st[S_HE:S_HE + hest.HS_SIZE])


@njit(cache=True)
def _hold(hp, jp, st, z1, qd_dot, t):
    """In-position hold (load holding, as a mobile machine's valves do with the lever at neutral): with the
    reference at rest, a joint whose low-passed error (HOLD_FILTER_FREQUENCY) is within half of `hold_band`
    and changes slower than `hold_speed` has all its cartridges shut, and leaves the hold when that error
    passes `hold_band` (the error itself five times that: a push) or the reference moves. A shut valve holds
    the load with no supply flow; tracking at rest instead keeps every cartridge at the edge of its deadband,
    where any loop with too little margin for the real poppets cycles (measured: 800 W).

    On a joint whose loop gains the ripple detector has taken to their floor (`_detune`: poppets too slow for
    even those), the band widens to `detune_band`: such a joint hunts about its reference (2 Hz, +-9 mrad,
    35-170 W on the slowest poppets of the uncertainty sweep, measured) and would never come within half of
    `hold_band`; it holds a few mrad off instead. So does a joint the reference has left at rest for longer
    than `hold_settle_time` (stiff seals creep to the reference by stick-slip, a ripple too small for the
    detector: a stick at 2.4 times the datasheet's friction on 13 Hz poppets drew 34 W at rest, measured);
    that hold is left when the error moves `hold_band` from where it was held (a push), not `detune_band`."""
    band = hp[H_HOLD]
    if qd_dot != 0.0:
        st[S_TREST] = t
    entry = band
    if band > 0.0 and jp[J_OSCP] > 0.0 and st[S_LAM] <= jp[J_OSCMIN]:
        band = max(band, jp[J_OSCBAND])
        entry = band
    elif band > 0.0 and hp[H_HOLDT] > 0.0 and t - st[S_TREST] > hp[H_HOLDT]:
        entry = max(band, jp[J_OSCBAND])
    if band <= 0.0 or qd_dot != 0.0:
        st[S_HOLD] = 0.0
    elif st[S_HOLD] != 0.0:
        if abs(st[S_ZF] - st[S_ZHOLD]) > band or abs(z1 - st[S_ZHOLD]) > 5.0 * band:
            st[S_HOLD] = 0.0
    elif abs(st[S_ZF]) < 0.5 * entry and abs(st[S_ZFD]) < hp[H_HOLDV]:
        st[S_HOLD] = 1.0
        # held where it stands only when the wider entry let it in; else about the reference, as always
        st[S_ZHOLD] = st[S_ZF] if abs(st[S_ZF]) >= 0.5 * band else 0.0
    return st[S_HOLD] != 0.0


@njit(cache=True)
def _detune(jp, st, ripple_now, first, dt):
    """The loop-gain scale lambda (0 < lambda_min <= lambda <= 1) of the force and off-side pressure feedback.

    Those loops are integrators closed through the poppets: for a response w_n^2 / (s^2 + 2 zeta w_n s + w_n^2)
    the Routh bound is k < 2 zeta w_n (k: the loop's gain in 1/s). The defaults keep it for the datasheet
    valve (25 Hz, zeta 0.8: 251 1/s) but not for a poppet a third as fast, which the controller cannot know
    beforehand; past the bound the loop settles into a limit cycle near w_n (measured: 16 Hz, +-2 MPa,
    ~800 W at rest). The ripple of the force error above `oscillation_frequency` (as pressure on the head
    area, RMS over RIPPLE_AVERAGE_TIME) reveals it; while it exceeds `oscillation_pressure`, lambda falls
    with time constant `detune_time`. It never rises again in a run: a gain that once cycled stays lowered.
    The caller uses it in position (within `detune_band`), and while the reference moves no lower than
    `detune_motion_min`."""
    if jp[J_OSCP] <= 0.0:
        return 1.0
    if first:
        st[S_RLP], st[S_RLPD] = ripple_now, 0.0
    filter2(jp[J_FOSC:J_FOSC + 6], st, S_RLP, ripple_now)
    hf = ripple_now - st[S_RLP]                          # what the low-pass leaves: the ripple
    a = math.exp(-dt / RIPPLE_AVERAGE_TIME)
    st[S_RMS] = a * st[S_RMS] + (1.0 - a) * hf * hf
    if st[S_RMS] > jp[J_OSCP] * jp[J_OSCP]:
        st[S_LAM] = max(st[S_LAM] * math.exp(-dt / jp[J_OSCT]), jp[J_OSCMIN])
    return st[S_LAM]


@njit(cache=True)
def _filtered_acceleration(we, st, q_now):
    """s^2 H(s) q of the estimator's filter H = we^2 / (s + we)^2, from its state."""
    return we * we * (q_now - st[S_EQ]) - 2.0 * we * st[S_EQD]


@njit(cache=True)
def _prediction_error_step(jp, rb, params, state, sensors, n, i, joint, q, torque, m0, g0, le2, lg, first):
    """Payload rate [kg/s] from the prediction error of the joint's own dynamics (indirect estimation;
    docs/arc-derivation.md sec. 2). Both sides of M qddot + G = r F + T, filtered by H = we^2 / (s + we)^2:

        H[rF - G0] - M0 H[qddot] - M23_0 H[qddot_p] = m (le2 H[qddot] + H[g lg] + m23_1 H[qddot_p])

    (p: the boom-stick partner; m0, g0, le2, lg: `rigid_body` at q), normalised gradient on the error eps = left - m_hat (right's regressor).
    No torque term: on boom sweeps g lg hardly varies, so a constant torque and the payload are nearly
    collinear and such a term took most of the load (45 kg read as 8 kg, measured)."""
    st = state[i * S_SIZE:(i + 1) * S_SIZE]
    fe = jp[J_FEST:J_FEST + 6]
    if first:                               # start the filters in steady state: no start-up transient
        st[S_EQ], st[S_EQD], st[S_EU], st[S_EUD], st[S_EG], st[S_EGD] = \
            q[i], 0.0, torque - g0, 0.0, GRAVITY * lg, 0.0
    filter2(fe, st, S_EQ, q[i])
    filter2(fe, st, S_EU, torque - g0)
    filter2(fe, st, S_EG, GRAVITY * lg)
    we = jp[J_WE]
    qdd = _filtered_acceleration(we, st, q[i])
    y = st[S_EU] - m0 * qdd
    phi = le2 * qdd + st[S_EG]
    k = _partner(params, state, n, joint)
    if k >= 0:
        qdd_p = _filtered_acceleration(we, state[k * S_SIZE:(k + 1) * S_SIZE], sensors[k])
        m23_0 = coupling_inertia(rb, q, 0.0)
        y -= m23_0 * qdd_p
        phi += (coupling_inertia(rb, q, 1.0) - m23_0) * qdd_p
    eps = y - phi * st[S_M]
    norm = 1.0 + phi * phi / (PHI_NORM * PHI_NORM)
    return jp[J_GME] * phi * eps / norm


@njit(cache=True)
def _tracking_beta(jp, st, beta, psi, z3, dt):
    """The paper's gradient law for theta_3: beta_hat' = Proj(gamma_b psi z3) (docs/arc-derivation.md sec. 3)."""
    st[S_B] = min(max(beta + dt * jp[J_GB] * psi * z3, jp[J_BMIN]), jp[J_BMAX])


@njit_one("void(float64[::1], float64[::1], float64[::1], " + ", ".join(["float64"] * 9) + ", boolean)")   # one: see filters.filter2
def _identify(jp, st, volts_i, p1, p2, ps, pt, v1, v2, a1, a2, xdot, learn):
    """beta_e (theta_3) and the cartridges' flow gains from the chamber pressures (hydraulic_estimator).
    `learn` only while the reference moves: at rest the valves work at the edge of their deadband (settling,
    small corrections out of the hold), where the datasheet model is least true (measured: each correction
    out of a hold moved beta_hat by ~1.5 %)."""
    he = st[S_HE:S_HE + hest.HS_SIZE]
    hest.step(jp[J_HE:J_HE + hest.HP_SIZE], he, volts_i, p1, p2, ps, pt, v1, v2, a1, a2, xdot, learn)
    st[S_B] = hest.beta_hat(jp[J_HE:J_HE + hest.HP_SIZE], he)


# one signature: see _monitor
@njit_one("void(" + ", ".join(["float64[::1]"] * 5 + ["float64"] * 10) + ", boolean, boolean)")
def _shut(hp, mp, jp, st, volts_i, p1, p2, ps, pt, v1, v2, a1, a2, xdot, t, monitor, moving):
    """Every cartridge of the joint shut (an in-position hold, a controlled stop): the off-side reference
    restarts from the measured pressure when control resumes (bumpless, as at a switch), the estimator's
    valve observer sees them shut, the monitor goes on."""
    mode = int(st[S_MODE])
    st[S_PREF] = p2 if (mode == M_ER or mode == M_RO or mode == M_ROR) else p1
    for c in range(5):
        volts_i[c] = 0.0
    if jp[J_EST] == EST_PREDICTION:
        _identify(jp, st, volts_i, p1, p2, ps, pt, v1, v2, a1, a2, xdot, False)
        if monitor:
            _monitor(hp, mp, jp, st, p1, p2, ps, pt, v1, v2, a1, a2, t, moving)


@njit_one("void(float64[::1], float64[::1], int64, int64, float64, float64, float64)")   # one: see filters.filter2
def _update_payload(params, state, n, at, dm, m_lo, m_hi):
    """The shared payload estimate after this sample's adaptation (26) with projection onto the tightest bounds
    of the joints that adapt it; `at` is the first such joint (-1: none adapted)."""
    if at < 0:
        return
    m_new = min(max(state[at * S_SIZE + S_M] + dm, m_lo), m_hi)
    for k in range(n):
        jk = params[H_SIZE + k * J_SIZE:H_SIZE + (k + 1) * J_SIZE]
        if jk[J_ACTIVE] != 0.0:
            state[k * S_SIZE + S_M] = m_new


@njit(cache=True, inline="always")
def _spool_volts(row, x):
    """The command that opens a cartridge to x (0-1) past its deadband (the linked pairs' static map)."""
    return row[VM_UDB] + x * (row[VM_UMAX] - row[VM_UDB])


@njit(cache=True)
def _four_way(jp, vp, volts, edges, i, u):
    """Four-way valve command u (-1..1): u > 0 opens P->A and B->T, u < 0 P->B and A->T, both at opening |u|
    (meter-in and meter-out linked). On a spool (J_SPOOL) its signed command, in column 0; on the cartridges
    2+5 or 4+1 (`_linked_pair`). `edges` gets the modelled opening command of each edge in the cartridges'
    places (a spool's rows take openings as commands, valve_model.spool_edge_rows; the cartridges' their volts)."""
    if jp[J_SPOOL] == 0.0:
        _linked_pair(vp, volts, i, u, jp[J_UDB])
        for c in range(5):       # element by element: a slice assignment compiles a shape check
            edges[c] = volts[i, c]
        return
    edges[:] = 0.0
    x = min(abs(u), 1.0)
    if x <= jp[J_UDB]:
        return
    volts[i, 0] = spool_volts(x, u > 0.0, jp[J_SPOOLO], jp[J_SPOOLDB], jp[J_SPOOLMAX])
    if u > 0.0:
        edges[CV2], edges[CV5] = x, x
    else:
        edges[CV4], edges[CV1] = x, x


@njit(cache=True)
def _linked_pair(vp, volts, i, u, u_deadband):
    """Four-way valve on the cartridges: u > 0 opens 2 (P->A) and 5 (B->T), u < 0 opens 4 (P->B) and 1 (A->T),
    both at opening |u| (mechanically linked meter-in and meter-out)."""
    x = abs(u)
    if x <= u_deadband:
        return
    if u > 0.0:
        volts[i, CV2] = _spool_volts(inverse_row(vp, CV2), x)
        volts[i, CV5] = _spool_volts(inverse_row(vp, CV5), x)
    else:
        volts[i, CV4] = _spool_volts(inverse_row(vp, CV4), x)
        volts[i, CV1] = _spool_volts(inverse_row(vp, CV1), x)


def _arc_kernel(t, sensors, ns, state, nst, params, npar, volts, nv, tele, nt):
    controller_step(t, carray(sensors, (ns,)), carray(state, (nst,)), carray(params, (npar,)),
                    carray(volts, (nv // 5, 5)), carray(tele, (nt,)))


# compiled when a run first uses it; with a cold cache, in a second process while this one compiles the
# estimator's and the monitor's steps meanwhile (4 s of the kernel's chain: the two processes' shares were
# then about even, measured; `boomsim.jit_cache.compile_ahead`)
ARC_KERNEL = Kernel(source=_arc_kernel, meanwhile=(hest.step, fmon.step))


def layout_doc() -> str:
    """controllers/KERNEL_LAYOUT.md: the kernel's declared arrays."""
    return document("The ARC kernel's arrays", [
        "Generated from the declarations in `controllers/arc_kernel.py`; a test checks it is current. To",
        "rewrite it: `python -c \"from controllers.arc_kernel import layout_doc; "
        "open('controllers/KERNEL_LAYOUT.md', 'w').write(layout_doc())\"`.",
        "Offsets within each array; the parameter array is the header, then one joint block per joint; the",
        "state and telemetry arrays are one block per joint (the state then has a work block)."], (
        ("Parameter header (H_)", HEADER), ("Joint parameter block (J_)", JOINT), ("Joint state block (S_)", STATE),
        ("Work block (W_): after the joint state blocks, then three angle vectors of n joints (`state_size`)",
         WORK), ("Joint telemetry (T_): the `ctrl.<joint>.*` signals", TELE)))
