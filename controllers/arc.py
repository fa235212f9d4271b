"""The paper's energy-saving ARC stack on the programmable valve, and its two baselines.

    pv-arc    programmable valve: task-level mode selection, ARC motion control of the working chamber,
              ARC pressure control of the off-side chamber (Yao & DeBoer 2002, sec. 3)
    4way-arc  the same ARC motion controller on a conventional four-way valve (meter-in and meter-out linked,
              no cross port; Yao et al. 2000): the reference for energy savings. It drives the plant's
              four-way spool (`hydraulics.valve_block`, default: the spool) or, on the programmable valve,
              cartridges 2+5 / 4+1 at one opening
    pid       a PID with velocity feed-forward on the same four-way valve (industrial practice)

The scenario's `[task]` table (shared by all three, so one scenario compares them):

    [task]
    trajectory.boom = [ { t0 = 0.5, t1 = 3.5, q = 0.5 },     # quintic move to q [rad] between t0 and t1 [s]
                        { t0 = 5.5, t1 = 8.5, q = -0.2 } ]   # a joint without one holds its initial angle
    passive = ["swing"]                                       # joints left with all valves shut
    period = 20.0                                             # optional: the moves repeat every 20 s

and each controller's own table, all optional:

    [control.pv-arc.gains]    k1 = 15.0 ...                   # see GAINS for names, units and defaults
    [control.pv-arc.modes]    offside_pressure = 5e5 ...      # see MODES
    [control.pv-arc]          adaptation = "prediction"       # payload from the joint dynamics, beta and the
                                                              # flow gains from the pressures (RLS); or
                                                              # "tracking" (the paper's z2 / z3-driven laws)

Gains may also be set per joint: `[control.pv-arc.gains.boom]`. The kernel is `controllers.arc_kernel`; the
design and the derivation of what the paper omits are in `docs/arc-derivation.md`.
"""

from __future__ import annotations

import numpy as np

from boomsim.errors import InputError
from controllers.arc_kernel import (ARC_KERNEL, H_FMON, H_RRES, H_TDP, H_DPOFF, H_DPON, H_DT, H_DWELL, H_FBAND, H_FMARGIN, H_GWMIN, H_KIND, H_N, H_QDZ,
                                    H_POFF,
                                    H_FHOLD, H_HOLD, H_HOLDT, H_HOLDV, H_RORV1, HOLD_FILTER_FREQUENCY, H_PSNOM, H_PTANK, H_RB, H_SIZE, H_TAUREF, H_VON, H_VSET, J_B0, J_BMAX, J_BMIN, J_CK,
                                    J_D0, J_DMAX, J_DMIN, J_EST, J_FEST, J_FIL, J_FOSC, J_OSCBAND, J_OSCMIN, J_OSCMOVE, J_OSCP, J_OSCT, J_OSCW, J_GB, J_GME, J_HE, J_UFG, J_WE, J_WH, J_GD, J_GM, J_GQ, J_INDEX, J_K1, J_K2, J_K3, J_KD,
                                    J_KI, J_KP, J_KS2, J_KS3, J_KV, J_M0, J_MMAX, J_MMIN, J_QMAX, J_QMIN,
                                    J_SPOOL, J_SPOOLDB, J_SPOOLMAX, J_SPOOLO, J_UDB, J_VALVES, J_VALVES_SIZE, J_W23, J_FVB, J_FVR, J_FC, J_FCV, J_GF, J_FCMAX, J_SHU, J_WF, J_WP, J_ZF, KIND_FOUR_WAY,
                                    EST_PREDICTION, EST_TRACKING, KIND_PID, KIND_PV, MODE_NAMES, RB_SIZE, TELEMETRY, T_SIZE, state_size)
from controllers import hydraulic_estimator as hest
from controllers import fault_monitor as fmon
from controllers.filters import coefficients as filter_coefficients
from controllers.base import PlantInfo, SensorReadings
from controllers.nominal import CK_SIZE, cylinder_rows, rigid_body_row, valve_rows
from controllers.task import TASK_FIELDS, number, task_blocks
from controllers.valve_model import IM_SIZE, VM_SIZE, VM_UDB

ARM_JOINTS = ("swing", "boom", "stick")

#: name: (kernel index, unit, default, lo, hi, meaning)
GAINS = {
    "k1": (J_K1, "1/s", 15.0, 0.0, 1e3, "position error -> reference velocity (eq. 22)"),
    "k2": (J_K2, "1/s", 15.0, 0.0, 1e3, "velocity error feedback, per unit inertia (P_Lds1, eq. 24)"),
    "ks2": (J_KS2, "1/s", 10.0, 0.0, 1e3, "robust term P_Lds2 (eq. 25), per unit inertia"),
    # 100 (was 60): the stick's force loop at near-zero load needs the authority. With beta identified (no
    # longer overestimated by a third) 150 put the boom's hold into a 25 Hz limit cycle of valves 1 and 2
    # (+240 J per hold, measured)
    "k3": (J_K3, "1/s", 100.0, 0.0, 1e4, "force error feedback (Q_2Lds1, eq. 34)"),
    "ks3": (J_KS3, "1/s", 20.0, 0.0, 1e4, "robust term Q_2Lds2 (eq. 36)"),
    # the ripple detector that lowers the force and off-side loop gains on a poppet slower than the datasheet
    # (arc_kernel._detune)
    "oscillation_pressure": (J_OSCP, "Pa", 5.0e5, 0.0, 1e8,
                             "force-error ripple (RMS, on the head area) that lowers the loop gains; 0: never"),
    "oscillation_frequency": (J_OSCW, "rad/s", 50.0, 1.0, 1e4, "ripple detector: high-pass corner"),
    "detune_time": (J_OSCT, "s", 0.1, 1e-3, 1e3, "time constant of the gain reduction while rippling"),
    "detune_min": (J_OSCMIN, "1", 0.25, 0.01, 1.0, "least loop-gain scale"),
    # 0.01 rad: with the gains left low, a stick whose pump had sagged fell 0.33 rad at rest (measured)
    "detune_band": (J_OSCBAND, "rad", 0.01, 0.0, 10.0, "farther than this from its reference a joint has full gains"),
    # 0.7 (was 1): the detuned gains carry into motion, except while lowering by regeneration (no pump flow to
    # save there; the kernel keeps full gains). Measured on the sweeps (README), pv/PID energy at the 95th
    # percentile 0.77 -> 0.71 base, 0.80 -> 0.70 extended (LS 0.55 -> 0.48, 0.60 -> 0.49), error p95 0.0039 ->
    # 0.0036 and 0.0069 -> 0.0052 rad, worst 0.0074 -> 0.0068 and 0.0190 -> 0.0190; the three-joint set's median
    # errors up by 0-17 %. Without the regeneration exception the extended worst was 0.0356 rad
    "detune_motion_min": (J_OSCMOVE, "1", 0.7, 0.0, 1.0, "least loop-gain scale while the reference moves "
                                                           "(lowering by regeneration: 1)"),
    # the velocity in the working chamber's flow A xdot (docs/arc-derivation.md sec. 3; the four-way ARC's (A1^2/V1 +
    # A2^2/V2) xdot alike: on its spool base set 0.0081 / 0.037 -> 0.0083 / 0.017 rad). Measured (pv-arc,
    # 200 plants each, 95th percentile / worst error): three-joint sweep 1 (the paper's) 0.014 / 0.030 swing,
    # 0.024 / 0.044 boom, 0.026 / 0.044 stick rad, 8 plants above 30 W at rest; 0.7 0.011 / 0.030, 0.0083 /
    # 0.045, 0.013 / 0.019, 2 plants; 0.5 0.012 / 0.035, 0.0057 / 0.049, 0.012 / 0.024, 2 plants. Extended set
    # 1: 0.0047 / 0.0156, pv / PID 0.70 (CP), 0.49 (LS); 0.7: 0.0042 / 0.0126, 0.70, 0.49. Blended on every
    # joint whatever its ripple (ratio 0), 0.7 took the extended set's LS ratio to 0.52 (a 42 kg boom on 12.6 Hz
    # poppets rang at 5 Hz, LS 0.61 -> 0.77 of the PID's), 0.5 to 0.55
    "flow_velocity_blend": (J_FVB, "1", 0.7, 0.0, 1.0,
                            "pv-arc and 4way-arc: share of the measured velocity in the working chamber's flow "
                            "A xdot; the rest is the reference velocity qr_dot (eq. 22). 1: the paper's"),
    # rho ~4-8 on the stick, 0.6-1.3 on swing and boom (the paper cycles, the three-joint scenario)
    "flow_velocity_ratio": (J_FVR, "1", 1.0, 0.0, 1e6,
                            "pv-arc and 4way-arc: a joint whose rho = omega_h^2 / ((k3 + ks3)(k2 + ks2)) exceeds "
                            "this blends even after a ripple lowered its gains (others then keep the measured "
                            "velocity); 0: always"),
    "w23": (J_W23, "kg^2 m^2/s^2", 0.0, 0.0, 1e9, "backstepping cross-term weight w2/w3 (eq. 33)"),
    "gamma_payload": (J_GM, "kg s^2/m^2", 50.0, 0.0, 1e6, "tracking law: adaptation rate of the payload"),
    # per unit inertia (was 1e4 N m/rad: ~80 1/s^2 on the boom, 1450 on an empty stick). Measured on the design
    # sweeps (pv-arc, median / 95th / worst boom error): 60 base 0.0020/0.0046/0.0074, extended 0.0031/0.0065/
    # 0.0150; 100 0.0018/0.0041/0.0067, 0.0026/0.0053/0.0141; 150 0.0015/0.0035/0.0067, 0.0022/0.0047/0.0156;
    # 250 0.0013/0.0031/0.0073, 0.0017/0.0054/0.0289 (a light boom's lowering rings)
    "gamma_torque": (J_GD, "1/s^2", 150.0, 0.0, 1e6, "adaptation rate of the lumped torque T_n, per unit inertia"),
    # tracking law only, off by default: against the nominal flows (+-15 % off) psi z3 drives beta_hat to a
    # projection bound with either sign (measured); the prediction law identifies beta with the flow gains
    "gamma_beta": (J_GB, "1/m^4", 0.0, 0.0, 1e14, "tracking law: adaptation rate of beta_e (theta_3)"),
    "identification_frequency": (J_WH, "rad/s", 100.0, 1.0, 1e3,
                                 "prediction law: corner of the filter H on pressures and modelled flows"),
    "identification_noise": (J_HE + hest.HP_NOISE, "1", 1.0e-2, 1e-12, 1e6,
                             "prediction law: RLS measurement variance (scaled units, module doc)"),
    "identification_covariance": (J_HE + hest.HP_P0, "1", 1.0, 0.0, 1e6,
                                  "prediction law: prior variance of beta / beta_nom (gains: sd 0.2 about 1)"),
    # the opening curve, identified (controllers.hydraulic_estimator). Three-joint sweep, pv-arc, 200 plants,
    # error at the 95th percentile / worst, swing / boom / stick [rad], measured: datasheet curve 0.0080 /
    # 0.0083 / 0.012, 0.030 / 0.045 / 0.020, 3 plants above 30 W at rest; deadband and shape identified, shape
    # used in full 0.0053 / 0.0048 / 0.0092, 0.017 / 0.009 / 0.017, but CP energy over the PID's at the 95th
    # percentile 1.07 -> 1.22 there and 0.70 -> 0.77 on the base set (the compensated slope near closure,
    # 1 / (1 - c), makes each mode switch ring: the swing left regeneration); at half 0.0056 / 0.0047 / 0.011,
    # 0.012 / 0.014 / 0.017, CP 1.04, base 0.71. The deadband alone: 0.0092 / 0.0099 / 0.016, 0.020 / 0.037 /
    # 0.049 (a progressive curve is not a deadband). The curve used only while no ripple had lowered the gains
    # (the earlier gate; no Coulomb term): 0.011 / 0.010 / 0.017, the switch-off mid-motion a bump
    "identification_deadband_variance": (J_HE + hest.HP_DB_P0, "V^2", 0.04, 0.0, 100.0,
                                         "prediction law, pv-arc: prior variance of the cartridges' common deadband "
                                         "shift from the datasheet's, identified with the flow gains and used by "
                                         "the inverse maps (0: the datasheet's deadband)"),
    "identification_shape_variance": (J_HE + hest.HP_C_P0, "1", 0.1, 0.0, 100.0,
                                      "prediction law, pv-arc: prior variance of the cartridges' opening-curve "
                                      "shape c, x = s + c (s^2 - s), identified with the flow gains (0: linear)"),
    "identification_shape_use": (J_SHU, "1", 0.5, 0.0, 1.0,
                                 "share of the identified shape c the inverse maps compensate while the "
                                 "reference moves (at rest: none)"),
    # 150 N: 0.75 bar on the 2 in bore, a cylinder datasheet's order of breakaway pressure (the plant's seals vary
    # x0.5-3 on the sweeps). Three-joint sweep with the identified curve, 0 -> 150 N: 95th percentile / worst
    # swing 0.0060 / 0.012 -> 0.0056 / 0.012, boom 0.0045 / 0.016 -> 0.0047 / 0.014, stick 0.011 / 0.021 ->
    # 0.011 / 0.017 rad (measured). Without the curve the light sticks began their lowering 0.013-0.02 rad
    # behind (friction removed from the plant: 0.005-0.014)
    "coulomb_friction": (J_FC, "N", 150.0, 0.0, 1e5, "the cylinder seals' Coulomb friction the force command adds "
                         "along the reference velocity, where its adaptation starts (0 with gamma_coulomb 0: "
                         "none, the paper's; the rest is in T_n)"),
    # 150 1/s^2, T_n's rate: three-joint sweep (pv-arc, 200 plants, 95th percentile / worst error, swing / boom /
    # stick [rad]) 0 (F_c fixed) 0.0056 / 0.0047 / 0.011, 0.012 / 0.014 / 0.017, one plant 40 W at rest; 100
    # 0.0051 / 0.0044 / 0.0099, 0.024 / 0.016 / 0.022; 150 0.0048 / 0.0042 / 0.0091, 0.011 / 0.0090 / 0.014, at
    # most 17 W; 200 0.0051 / 0.0047 / 0.0092, 0.022 / 0.012 / 0.019; 400 0.0047 / 0.0037 / 0.0079, 0.027 / 0.013
    # / 0.013 (measured). Floored at coulomb_friction instead of 0: boom worst 0.030
    "gamma_coulomb": (J_GF, "1/s^2", 150.0, 0.0, 1e6, "adaptation rate of the Coulomb friction estimate, per "
                      "unit inertia, as gamma_torque (0: fixed at coulomb_friction)"),
    "coulomb_friction_max": (J_FCMAX, "N", 1000.0, 0.0, 1e5, "projection bound of the Coulomb friction estimate"),
    "coulomb_friction_velocity": (J_FCV, "m/s", 5.0e-3, 1e-5, 1.0, "cylinder speed of the smooth sign's knee"),
    "use_flow_gains": (J_UFG, "1", 1.0, 0.0, 1.0,
                       "prediction law: 1 = inverse valve maps use the identified flow gains and deadband, "
                       "0 = nominal"),
    "gamma_q": (J_GQ, "m^6/(s^2 Pa)", 3.0e-14, 0.0, 1e-9, "adaptation rate of theta_Q (eq. 18)"),
    "payload_min": (J_MMIN, "kg", 0.0, 0.0, 1e3, "projection bounds of the payload estimate"),
    "payload_max": (J_MMAX, "kg", 60.0, 0.0, 1e3, ""),
    "torque_min": (J_DMIN, "N m", -500.0, -1e5, 0.0, "projection bounds of the lumped torque"),
    "torque_max": (J_DMAX, "N m", 500.0, 0.0, 1e5, ""),
    "beta_min": (J_BMIN, "Pa", 3.0e8, 1e6, 1e11, "projection bounds of beta_e"),
    "beta_max": (J_BMAX, "Pa", 2.0e9, 1e6, 1e11, ""),
    "q_min": (J_QMIN, "m^3/s", -3.0e-5, -1e-2, 0.0, "projection bounds of theta_Q"),
    "q_max": (J_QMAX, "m^3/s", 3.0e-5, 0.0, 1e-2, ""),
    # 250 rad/s: a held joint whose load reverses gets its force from the off-side pressure, so that loop must
    # keep up (40 rad/s let the stick swing to 0.030 rad in the three-joint run, 250 gives 0.023; 400 overshoots)
    "pressure_bandwidth": (J_WP, "rad/s", 250.0, 0.0, 1e4, "off-side pressure loop bandwidth (k_p = V w / beta)"),
    # 500 (was 125): at 125 rad/s the velocity estimate lags the stick's ~30 Hz hydraulic mode, and the flow
    # compensation A xdot then pumps it (a 30 Hz, +-700 N force limit cycle, measured); 300-500 both suppress it
    "filter_frequency": (J_WF, "rad/s", 500.0, 1.0, 1e4, "encoder differentiation filter natural frequency"),
    "filter_damping": (J_ZF, "1", 0.8, 0.1, 5.0, "encoder differentiation filter damping"),
    "estimator_frequency": (J_WE, "rad/s", 20.0, 1.0, 1e3,
                            "prediction-error law: corner of the regressor filter H = w^2/(s + w)^2"),
    "gamma_payload_prediction": (J_GME, "kg/(N m s)", 0.1, 0.0, 1e3,
                                 "prediction-error law: payload rate per unit regressor and error"),
    "payload_initial": (J_M0, "kg", 0.0, 0.0, 1e3, "initial payload estimate (nominal: none)"),
    "torque_initial": (J_D0, "N m", 0.0, -1e5, 1e5, "initial lumped torque estimate"),
    # PID defaults: grid search on the 50 lb paper scenario (best max error; kd > 0 only added noise)
    "kp": (J_KP, "1/rad", 6.5, 0.0, 1e4, "PID: proportional gain (spool fraction per rad)"),
    "ki": (J_KI, "1/(rad s)", 30.0, 0.0, 1e5, "PID: integral gain"),
    "kd": (J_KD, "s/rad", 0.0, 0.0, 1e3, "PID: derivative gain"),
    "kv": (J_KV, "s/rad", 0.9, 0.0, 1e3, "PID: velocity feed-forward"),
    "spool_deadband": (J_UDB, "1", 0.0, 0.0, 0.5,
                       "four-way command |u| (fraction of the opening) below which the valve is left shut"),
}
#: mode selector and off-side settings: name: (header index, unit, default, lo, hi, meaning)
MODES = {
    "offside_pressure": (H_POFF, "Pa", 5.0e5, 1.0e4, 1e7,
                         "off-side pressure set-point, absolute: low for energy, above tank for meter-out"),
    "offside_time_constant": (H_TAUREF, "s", 0.01, 1e-3, 10.0, "bumpless approach of the off-side reference"),
    "dwell": (H_DWELL, "s", 0.15, 0.0, 10.0, "minimum time between mode switches"),
    "velocity_threshold": (H_VON, "m/s", 2.0e-3, 0.0, 1.0, "desired cylinder speed that sets the direction"),
    "force_band": (H_FBAND, "N", 1000.0, 0.0, 1e5, "hysteresis on the load sign (resistive / overrunning)"),
    "flow_deadzone": (H_QDZ, "m^3/s", 1.0e-5, 0.0, 1e-3,
                      "flow commands below this (3% of rated) close the cartridge: no limit cycle at hold"),
    "working_pressure_min": (H_GWMIN, "Pa", 3.0e5, 0.0, 1e7,
                             "least working-chamber pressure above tank the off-side set-point keeps"),
    "force_margin": (H_FMARGIN, "N", 1000.0, 0.0, 1e5,
                     "feedback force the off-side set-point leaves room for, beyond the model's load force"),
    "regen_on": (H_DPON, "Pa", 3.0e5, 0.0, 1e7, "pressure difference that enables regeneration"),
    # 0 (was 1 bar): on plants whose cartridges lose opening to flow forces the cross-port drop dipped below
    # 1 bar mid-lowering, and the selector left regeneration and came back 0.15 s later (3 switches a move on
    # 15 of the extended sweep's 200 plants, 2 with 0; energy and error unchanged, measured). Regeneration
    # still ends at once when the drop reverses (the forced exit)
    "regen_off": (H_DPOFF, "Pa", 0.0, 0.0, 1e7, "pressure difference below which regeneration ends while moving"),
    "regen_exit_time": (H_TDP, "s", 0.02, 0.0, 1.0, "retracting, in EOR, and in ERR within the dwell after a "
                                                    "switch, regeneration ends on the pressure difference "
                                                    "low-passed over this (entry, and ERR after the dwell: on the "
                                                    "difference itself; 0: unfiltered)"),
    "reverse_flow_threshold": (H_VSET, "m^3/s", 0.0, 0.0, 1.0,
                               "a chamber flow against the mode's direction opens the other two metering "
                               "cartridges only above this (sec. 3.1 closes them: large; 0: by flow sign)"),
    "hold_band": (H_HOLD, "rad", 2.0e-3, 0.0, 1.0,
                  "reference at rest: valves shut while the low-passed error is within half of this, control "
                  "resumes past it (0: never hold; a joint whose loop gains reached detune_min: detune_band)"),
    "hold_speed": (H_HOLDV, "rad/s", 0.02, 0.0, 10.0, "a joint enters the hold only slower than this"),
    # 0.5 s: a stick with seals 2.4 times the datasheet's on 13 Hz poppets crept to its reference by stick-slip
    # for 0.8 s after each move (34 W at rest, three-joint sweep, seed 7); three-joint draws seeds 2026 / 7 / 11,
    # pv-arc, most power at rest 0 s (never) 19 / 34 / 11 W, 0.3 s 14 / 20 / 9.9 W (the design draw's stick
    # 0.0091 -> 0.0095 rad at the 95th percentile, seed 11's swing worst 0.014 -> 0.017), 0.5 s 17 / 25 / 9.9 W,
    # errors within 0.0005 rad of 0 s's; the boom sweeps unchanged (measured)
    "hold_settle_time": (H_HOLDT, "s", 0.5, 0.0, 1e3, "a joint the reference has left at rest longer than this "
                         "holds within detune_band (0: never)"),
    # 0: the head's whole outflow through valve 3 (valve 1 only past its capacity), the excess over the rod's fill
    # out through the vented rod (valve 5). The paper's split (1: the excess through valve 1) runs both cartridges
    # at small openings near their deadbands: on the extended sweep the lowering's error was 0.0072 / 0.0174 /
    # 0.0275 rad (median / 95th / worst) against 0.0028 / 0.0072 / 0.0190 with 0, energy unchanged (measured)
    "regeneration_excess_valve1": (H_RORV1, "1", 0.0, 0.0, 1.0,
                                   "retract overrunning regeneration: 1 drains the head's excess over the rod's "
                                   "fill through valve 1 (the paper), 0 through valve 3 and the vented rod "
                                   "(valve 1 only past valve 3's capacity)"),
    # 0.5: on the three-joint sweep (pv-arc) the stick's error 0.0117 / 0.049 / 0.106 rad (median / 95th / worst)
    # -> 0.0089 / 0.031 / 0.058, the swing's 95th 0.020 -> 0.020, CP energy median 6513 -> 5554 J, LS 2204 -> 2354
    # J (the head sits higher), plants above 30 W at rest 12 -> 8; 0.3: stick worst 0.141; 0.7: swing worst 0.064.
    # The boom sweeps never use it (the boom's raise needs more), same numbers (measured)
    "regeneration_resistive_fraction": (H_RRES, "1", 0.5, 0.0, 1.0,
                                        "beyond the paper: a resistive extension regenerates while the head "
                                        "pressure it needs, F / (A1 - A2), is below this fraction of the supply "
                                        "(0: never, the paper's six modes)"),
}


#: the fault monitor's settings (controllers.fault_monitor; pv-arc with adaptation = "prediction" only: it reads
#: the hydraulic estimator's filters): name: (offset in its block, unit, default, lo, hi, meaning)
MONITOR = {
    "enabled": (fmon.MP_ON, "1", 1.0, 0.0, 1.0, "1: detect, isolate and work around faults; 0: off"),
    # 0.65: the largest residual of the fault-free uncertainty sweeps (pv-arc, 600 plants, flow_floor 6e-5) was
    # 0.39 / 0.50 / 0.52 (base, extended, three joints), at the first motion's start (deadband not yet learnt);
    # a cartridge stuck shut reads -0.8 to -0.9 (measured)
    "threshold": (fmon.MP_THRESHOLD, "1", 0.65, 0.0, 100.0,
                  "a chamber's flow residual, as a fraction of its modelled flow, that raises the alarm"),
    # 6e-5 (was 3e-5): at 3e-5 the first motion's small openings read up to -0.58 on the extended sweep and 6
    # of its 200 plants alarmed (measured)
    "flow_floor": (fmon.MP_FLOOR, "m^3/s", 6.0e-5, 1e-7, 1e-2,
                   "added to the modelled flow the residual is divided by (20 % of a cartridge's rated flow)"),
    "filter_time": (fmon.MP_TF, "s", 0.02, 1e-3, 10.0, "low-pass of the normalised residuals"),
    "confirm_time": (fmon.MP_CONFIRM, "s", 0.05, 0.0, 10.0, "a residual (or a low supply) this long raises the alarm"),
    "isolation_time": (fmon.MP_ISO, "s", 0.05, 1e-3, 10.0, "the misfits are summed this long after the alarm"),
    "supply_fraction": (fmon.MP_SUPPLY, "1", 0.6, 0.0, 1.0,
                        "a supply below this fraction of its nominal setting (above tank) is a supply fault"),
    # a frozen encoder on a lowering by regeneration (the rod vented: the head's residual alone) reads exactly
    # as valve 3 stuck shut, and the boom was driven 0.69 rad past its reference (measured); a named fault
    # that leaves the joint this far behind stops it instead
    "stop_error": (fmon.MP_STOPERR, "rad", 0.15, 0.0, 10.0,
                   "after a fault is named, a joint this far from its reference is stopped (valves shut) until "
                   "the reference comes back within half of it"),
    "stale_angle": (fmon.MP_STALE, "rad", 0.01, 0.0, 1.0,
                    "an encoder reading unchanged while the reference travels this far raises the alarm (0: off)"),
}


def _table(params: dict, key: str, where: str) -> dict:
    value = params.get(key, {})
    if not isinstance(value, dict):
        raise InputError(f"{where}.{key}", f"expected a table, got {value!r}")
    return value


class ArcController:
    """Programmable-valve ARC (module doc). Subclasses change `kind` and `name`."""

    name = "pv-arc"
    kind = KIND_PV
    produces = TELEMETRY
    uses_task = True
    task_fields = TASK_FIELDS
    mode_names = MODE_NAMES            # telemetry `<joint>.mode` indexes this
    valve_blocks = ("programmable",)   # the five cartridges of Fig. 1, each commanded on its own

    def __init__(self, params: dict, info: PlantInfo):
        where = f"control.{self.name}"
        params = dict(params)
        if info.urdf is None:
            raise InputError("control.controller", f"{self.name} drives the arm; a bench scenario has no joints")
        allowed = {*self.task_fields, "gains", "modes", "adaptation", *(("monitor",) if self.kind == KIND_PV else ())}
        for key in params:
            if key not in allowed:
                raise InputError(f"{where}.{key}", f"unknown field; allowed fields: {', '.join(sorted(allowed))}")
        n = len(info.cylinders)
        nominal = info.nominal
        block = getattr(info, "valve_block", "programmable")
        if block not in self.valve_blocks:
            raise InputError("hydraulics.valve_block", f"got {block!r}; {self.name!r} drives: "
                             f"{', '.join(self.valve_blocks)}")
        header = np.zeros(H_SIZE)
        header[H_N], header[H_KIND], header[H_DT] = n, self.kind, info.control_dt
        header[H_PTANK] = nominal.fluid.tank_pressure
        header[H_PSNOM] = nominal.supply.pressure
        modes = _table(params, "modes", where)
        for key in modes:
            if key not in MODES:
                raise InputError(f"{where}.modes.{key}", f"unknown field; allowed: {', '.join(MODES)}")
        for key, (idx, unit, default, lo, hi, _) in MODES.items():
            header[idx] = number(modes.get(key, default), lo, hi, f"{where}.modes.{key}", unit)
        header[H_RB:H_RB + RB_SIZE] = rigid_body_row(info.urdf)
        monitor = _table(params, "monitor", where)
        for key in monitor:
            if key not in MONITOR:
                raise InputError(f"{where}.monitor.{key}", f"unknown field; allowed: {', '.join(MONITOR)}")
        for key, (idx, unit, default, lo, hi, _) in MONITOR.items():
            header[H_FMON + idx] = number(monitor.get(key, default), lo, hi, f"{where}.monitor.{key}", unit)
        header[H_FHOLD:H_FHOLD + 6] = filter_coefficients(HOLD_FILTER_FREQUENCY, 1.0, info.control_dt)
        ck = cylinder_rows(info.urdf, info.cylinders, nominal.cylinders)
        task, passive = task_blocks({k: params[k] for k in TASK_FIELDS if k in params}, info.cylinders)
        gains = _table(params, "gains", where)
        for joint in info.cylinders:
            if joint in gains and not isinstance(gains[joint], dict):
                raise InputError(f"{where}.gains.{joint}", f"got {gains[joint]!r}; allowed: a table of gains for "
                                 f"the {joint} joint, e.g. [{where}.gains.{joint}] k1 = 15.0")
        laws = {"tracking": EST_TRACKING, "prediction": EST_PREDICTION}
        law = params.get("adaptation", "prediction")
        if not isinstance(law, str) or law not in laws:
            raise InputError(f"{where}.adaptation", f"got {law!r}; allowed: {', '.join(laws)}")
        if law != "prediction" or self.kind != KIND_PV:
            header[H_FMON + fmon.MP_ON] = 0.0         # the monitor reads the hydraulic estimator's filters
        blocks = []
        for i, joint in enumerate(info.cylinders):
            jp = task[i].copy()                      # the trajectory, passive flag and period
            jp[J_INDEX] = ARM_JOINTS.index(joint)
            jp[J_B0] = nominal.fluid.bulk_modulus
            per_joint = gains.get(joint, {})
            for key in gains:
                if key not in GAINS and key not in info.cylinders:
                    raise InputError(f"{where}.gains.{key}", f"unknown gain; allowed: {', '.join(GAINS)}")
            for key in per_joint:
                if key not in GAINS:
                    raise InputError(f"{where}.gains.{joint}.{key}", f"unknown gain; allowed: {', '.join(GAINS)}")
            for key, (idx, unit, default, lo, hi, _) in GAINS.items():
                value = per_joint.get(key, gains.get(key, default))
                field = f"{where}.gains.{joint}.{key}" if key in per_joint else f"{where}.gains.{key}"
                jp[idx] = number(value, lo, hi, field, unit)
            jp[J_FIL:J_FIL + 6] = filter_coefficients(jp[J_WF], jp[J_ZF], info.control_dt)
            jp[J_FEST:J_FEST + 6] = filter_coefficients(jp[J_WE], 1.0, info.control_dt)
            jp[J_FOSC:J_FOSC + 6] = filter_coefficients(jp[J_OSCW], 0.7, info.control_dt)
            jp[J_EST] = laws[law]
            # the hydraulic estimator's block
            jp[J_HE + hest.HP_FIL:J_HE + hest.HP_FIL + 6] = filter_coefficients(jp[J_WH], 1.0, info.control_dt)
            jp[J_HE + hest.HP_BNOM] = nominal.fluid.bulk_modulus
            if self.kind != KIND_PV:        # the linked pairs and the spool keep the datasheet's linear map
                jp[J_HE + hest.HP_DB_P0] = 0.0
                jp[J_HE + hest.HP_C_P0] = 0.0
            jp[J_HE + hest.HP_BMIN], jp[J_HE + hest.HP_BMAX] = jp[J_BMIN], jp[J_BMAX]
            jp[J_CK:J_CK + CK_SIZE] = ck[i]
            rows = valve_rows(nominal, joint, info.control_dt, block)
            jp[J_VALVES:J_VALVES + J_VALVES_SIZE] = rows[:, :IM_SIZE].ravel()
            jp[J_HE + hest.HP_VROWS:J_HE + hest.HP_VROWS + 5 * VM_SIZE] = rows.ravel()
            u_db = float(np.min(rows[:, VM_UDB]))
            jp[J_HE + hest.HP_DB_MIN] = hest.DB_SHIFT_RANGE[0] * u_db
            jp[J_HE + hest.HP_DB_MAX] = hest.DB_SHIFT_RANGE[1] * u_db
            if block == "four_way_spool":
                sp = nominal.spool
                jp[J_SPOOL], jp[J_SPOOLO], jp[J_SPOOLDB], jp[J_SPOOLMAX] = (1.0, sp.overlap, sp.deadband,
                                                                            sp.command_max)
            blocks.append(jp)
        self.kernel_params = np.concatenate([header] + blocks)
        self.kernel_state = np.zeros(state_size(n))
        self.kernel = ARC_KERNEL
        self.telemetry_names = tuple(f"{j}.{t}" for j in info.cylinders for t in TELEMETRY)   # the kernel's layout
        # what this kind actually produces, for the recording's panels (passive joints: none); the rest is NaN
        monitored = header[H_FMON + fmon.MP_ON] != 0.0
        self.telemetry_shown = tuple(f"{j}.{t}" for j in info.cylinders if j not in passive for t in TELEMETRY
                                     if t in self.produces and (monitored or t not in MONITOR_TELEMETRY))
        self._tele = np.zeros(n * T_SIZE)
        self.fault_names = fmon.FAULT_NAMES if monitored else None         # ctrl.<joint>.fault_isolated
        self.fault_targets = fmon.FAULT_TARGETS if monitored else None

    def reset(self, info: PlantInfo) -> None:
        self.kernel_state[:] = 0.0

    def step(self, t: float, sensors: SensorReadings, volts: np.ndarray) -> None:
        self.kernel(t, sensors.values, self.kernel_state, self.kernel_params, volts, self._tele)

    def telemetry(self, out: np.ndarray) -> None:
        out[:] = self._tele


MONITOR_TELEMETRY = ("residual_head", "residual_rod", "fault_alarm", "fault_isolated", "valves_unavailable",
                     "fault_stop")


class FourWayArc(ArcController):
    name = "4way-arc"
    kind = KIND_FOUR_WAY
    # a real four-way spool first; on the cartridges, pairs 2+5 / 4+1 at one opening emulate one
    valve_blocks = ("four_way_spool", "programmable")
    # one mode, no off-side loop, the datasheet's linear spool
    produces = tuple(t for t in TELEMETRY if t not in ("mode", "p_offside_ref_Pa", "deadband_shift_V", "opening_shape",
                                                      *MONITOR_TELEMETRY))


class Pid(ArcController):
    name = "pid"
    kind = KIND_PID
    valve_blocks = ("four_way_spool", "programmable")
    produces = ("q_ref_rad", "holding")


__all__ = ["ArcController", "FourWayArc", "Pid", "GAINS", "MODES", "MONITOR", "MODE_NAMES"]
