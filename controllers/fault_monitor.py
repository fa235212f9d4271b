"""The programmable-valve ARC's fault monitor: detection and isolation from the controller's own nominal model.

Residuals. The chamber equations (eq. 2) with the datasheet valves, as `controllers.hydraulic_estimator`
writes them, but with every flow gain at its nominal 1 (the identified gains would absorb a fault: a stuck
cartridge drives its gain to the projection bound within 0.1 s):

    r_head = V1 P1' / beta_0 - (Q2 - Q1 - Q3 - A1 xdot)
    r_rod  = V2 P2' / beta_0 - (Q4 + Q3 - Q5 + A2 xdot)

Q_c the modelled flows of the commanded openings (the estimator's observer: datasheet lag, learnt deadband
shift), everything through the estimator's filter H = w^2 / (s + w)^2 (P' from the filter's state: nothing is
differentiated). A healthy plant leaves what the nominal model misses (flow gains off by tens of per cent,
slower poppets, friction, leakage): r is that fraction of the chamber's modelled flow. Each is normalised by
the chamber's modelled flow plus a floor (`monitor.flow_floor`), low-passed over `monitor.filter_time`; the
alarm is raised when either passes `monitor.threshold` for `monitor.confirm_time`. A chamber below
hydraulic_estimator.P_VALID (it may hold vapour) gives no residual, unless the model has it filling: then
the vapour says the inflow is missing (valve 3 stuck shut as the boom lowers by regeneration). The
encoder's watch raises it too: a reading unchanged while the reference travels `monitor.stale_angle`, with
the residual past half the threshold, raises it at once (`watch_encoder`).

Isolation. Each hypothesis predicts a direction of (r_head, r_rod), in each cartridge's port direction
(Fig. 1: v1 head->tank, v2 supply->head, v3 head->rod, v4 supply->rod, v5 rod->tank):

    cartridge c stuck closed   r = -d_c Q_c       (its modelled flow missing; only while it is commanded)
    cartridge c stuck open     r = +d_c q, q >= 0 along its drop (flow it should not pass, size unknown)
    encoder frozen             r = (-A1, +A2) v   (the piston moves at v the encoder does not see)

d_1 = (-1, 0), d_2 = (1, 0), d_3 = (-1, 1), d_4 = (0, 1), d_5 = (0, -1). Over `monitor.isolation_time` after the
alarm each hypothesis's squared misfit |r - r_hyp|^2 is summed (open and encoder, which fit a free size, pay
OPEN_PENALTY of |r|^2 each sample: with their size free they fit any residual on their direction); the least
sum is the isolated fault, latched for the run. A dead transducer (no plausible reading) and a supply
below `monitor.supply_fraction` of its nominal setting are named directly.

What a fault changes in the controller (the reconfiguration) is `controllers.arc_kernel._reconfigure`'s: the
monitor only names it and says which cartridges may no longer be commanded (the mask).
"""

from __future__ import annotations

import math

from numba import njit

from boomsim.jit_cache import njit_one
from boomsim.layout import Layout
from controllers import hydraulic_estimator as hest

#: what the monitor can name: `ctrl.<joint>.fault_isolated` indexes this (0: nothing isolated)
FAULT_NAMES = ("none",
               *(f"v{c} stuck closed" for c in range(1, 6)), *(f"v{c} stuck open" for c in range(1, 6)),
               "encoder frozen", "head pressure transducer", "rod pressure transducer", "supply",
               "encoder: no reading", "not yet isolated")
F_NONE, F_CLOSED, F_OPEN = 0, 1, 6              # F_CLOSED + c, F_OPEN + c for cartridge c (0-based)
F_ENCODER, F_P_HEAD, F_P_ROD, F_SUPPLY, F_NO_ANGLE, F_UNISOLATED = 11, 12, 13, 14, 15, 16
#: which component each name is (the scenario's fault target it should match: <cylinder>.<this>)
FAULT_TARGETS = ("", "v1", "v2", "v3", "v4", "v5", "v1", "v2", "v3", "v4", "v5", "q", "p_head", "p_rod",
                 "supply", "q", "")
N_HYP = 11                                      # closed 1-5, open 1-5, encoder: the residual hypotheses
OPEN_PENALTY = 0.05                             # per sample, times |r|^2 (module doc)
AMBIGUITY = 10.0                                # a stuck-shut cartridge must fit this much better (`isolate`)
STALE_PRIOR = 2.0                               # ... and any other than the encoder after its watch's alarm
SUPPLY_MOVING = 0.15                            # the supply check's fraction while a joint moves (`step`) ...
SUPPLY_MOVING_TIME = 0.5                        # s: ... and how long it must last

# the monitor's settings (header fields of the ARC kernel, set from [control.pv-arc.monitor]; controllers.arc)
PARAMS = Layout("MP_", [
    ("on", 1, "1", "monitor.enabled"), ("threshold", 1, "1", "monitor.threshold"),
    ("floor", 1, "m^3/s", "monitor.flow_floor"), ("tf", 1, "s", "monitor.filter_time"),
    ("confirm", 1, "s", "monitor.confirm_time"), ("iso", 1, "s", "monitor.isolation_time"),
    ("supply", 1, "1", "monitor.supply_fraction"), ("stoperr", 1, "rad", "monitor.stop_error"),
    ("stale", 1, "rad", "monitor.stale_angle"),
])
globals().update(PARAMS.constants())
STATE = Layout("FM_", [
    ("rh", 1, "1", "head residual, normalised, low-passed"), ("rr", 1, "1", "rod residual, same"),
    ("over", 1, "s", "time the residual has been past the threshold without a break"),
    ("low", 1, "s", "time the supply has read low without a break"),
    ("alarm", 1, "1", "1: a fault is detected (latched)"), ("t_alarm", 1, "s", "when"),
    ("cost", N_HYP, "(m^3/s)^2", "each hypothesis's summed misfit since the alarm (scaled flows)"),
    ("code", 1, "1", "the isolated fault (FAULT_NAMES), latched"),
    ("mask", 1, "1", "bit c: cartridge c (0-based) is not to be commanded"),
    ("mode", 1, "1", "the working mode the reconfiguration ran last sample (-1: none yet)"),
    ("saved", 3, "kg, N m, N", "the payload, lumped torque and friction estimates when the residual last crossed "
     "the threshold: a stuck cartridge winds them up until it is isolated, and they are put back then"),
    ("cmd", 1, "1", "bit c: cartridge c carried modelled flow when the residual rose past half the threshold"),
    ("rising", 1, "1", "1: the residual is past half the threshold"),
    ("halt", 1, "1", "1: after a named fault the joint fell monitor.stop_error behind: stopped"),
    ("qlast", 1, "rad", "the encoder's reading when it last changed"),
    ("qdlast", 1, "rad", "the joint's reference then"),
    ("stale", 1, "1", "1: the encoder's reading has not changed while the reference moved (`watch_encoder`)"),
    ("watched", 1, "1", "1: that raised the alarm, before the residual's confirm_time"),
])
globals().update(STATE.constants())


@njit(cache=True)
def reset(fm):
    for k in range(FM_SIZE):
        fm[k] = 0.0
    fm[FM_MODE] = -1.0


@njit(cache=True)
def residuals(he, b0, p1, p2, v1, v2, a1, a2):
    """(r_head, r_rod, q_head, q_rod): the chamber residuals and the modelled flows they are normalised by,
    in the estimator's scaled flow (hydraulic_estimator.FLOW_SCALE), from its filtered state (module doc)."""
    f0, f1, f2, f3, f4 = he[hest.HS_F], he[hest.HS_F + 2], he[hest.HS_F + 4], he[hest.HS_F + 6], he[hest.HS_F + 8]
    fv = he[hest.HS_V]
    scale = 1.0 / (b0 * hest.FLOW_SCALE)
    r_h = v1 * he[hest.HS_P1 + 1] * scale - (f1 - f0 - f2 - a1 * fv)
    r_r = v2 * he[hest.HS_P2 + 1] * scale - (f3 + f2 - f4 + a2 * fv)
    return r_h, r_r, abs(f0) + abs(f1) + abs(f2) + a1 * abs(fv), abs(f2) + abs(f3) + abs(f4) + a2 * abs(fv)


@njit(cache=True)
def _misfits(fm, he, r_h, r_r, w_h, w_r, drops, a1, a2):
    """Add this sample's misfit of every hypothesis to FM_COST (module doc); w_h, w_r: 1 or 0 (a chamber that
    gives no residual). A stuck-shut hypothesis only for a cartridge commanded as the residual rose (FM_CMD)."""
    dh = (-1.0, 1.0, -1.0, 0.0, 0.0)
    dr = (0.0, 0.0, 1.0, 1.0, -1.0)
    rr2 = w_h * r_h * r_h + w_r * r_r * r_r
    for c in range(5):
        q = he[hest.HS_F + 2 * c]
        eh, er = r_h + dh[c] * q, r_r + dr[c] * q                  # stuck closed: the modelled flow missing
        fm[FM_COST + c] += (w_h * eh * eh + w_r * er * er) if (int(fm[FM_CMD]) >> c) & 1 else 1e30
        # stuck open: the best size along the drop's direction
        sgn = 1.0 if drops[c] >= 0.0 else -1.0
        ux, uy = w_h * dh[c] * sgn, w_r * dr[c] * sgn
        nn = ux * ux + uy * uy
        s = max((r_h * ux + r_r * uy) / nn, 0.0) if nn > 0.0 else 0.0
        eh, er = r_h - s * ux, r_r - s * uy
        fm[FM_COST + 5 + c] += w_h * eh * eh + w_r * er * er + OPEN_PENALTY * rr2
    ux, uy = -w_h * a1, w_r * a2                                   # the encoder: a velocity of either sign
    nn = ux * ux + uy * uy
    s = (r_h * ux + r_r * uy) / nn if nn > 0.0 else 0.0
    eh, er = r_h - s * ux, r_r - s * uy
    fm[FM_COST + 10] += w_h * eh * eh + w_r * er * er + OPEN_PENALTY * rr2


@njit(cache=True)
def isolate(fm):
    """The hypothesis (0-4 closed, 5-9 open, 10 encoder) the summed misfits pick. A stuck-shut cartridge is
    named only if it fits AMBIGUITY times better than every free-size hypothesis: a cartridge stuck open and
    the one commanded against it being stuck shut give the same residual while the controller holds that
    correction (valve 2 stuck mid-extension: valve 1 shut fit 2.5, valve 2 open 7.7; a valve 2 truly stuck
    shut fits 0.3-1.0 against 145-157 for its nearest other, measured), and naming the open one keeps the
    cartridge that drains its flow in use, where masking that one left no way to drain valve 2's flow. The encoder's
    hypothesis then against the winner on the misfit alone: its direction, (-A1, A2), is near valve 3's,
    (-1, 1), and with the factor a stick's valve 3 stuck shut was named a frozen encoder (measured); unless
    the encoder's watch raised the alarm: a reading that stopped changing is evidence of its own, and the
    encoder is named unless another fits STALE_PRIOR times better (lowering by regeneration, the rod vented,
    the head's residual alone fits valve 2 stuck open exactly as well: measured, a tie)."""
    closed, k_closed, other, k_other = math.inf, 0, math.inf, 5
    for k in range(10):
        c = fm[FM_COST + k]
        if k < 5 and c < closed:
            closed, k_closed = c, k
        elif k >= 5 and c < other:
            other, k_other = c, k
    k_best = k_closed if AMBIGUITY * closed < other else k_other
    prior = STALE_PRIOR if fm[FM_WATCHED] != 0.0 else 1.0
    return 10 if fm[FM_COST + 10] < prior * fm[FM_COST + k_best] else k_best


# one signature (filters.filter2)
@njit_one("void(float64[::1], float64[::1], " + ", ".join(["float64"] * 5) + ")")
def watch_encoder(mp, fm, q, qd, ps, pt, psnom):
    """The encoder's plausibility, each sample before `step`: FM_STALE is 1 while its reading has not changed
    by one count as the joint's reference travelled `monitor.stale_angle` (an encoder that holds its last
    count, or a joint that does not move), with the supply above `monitor.supply_fraction` of its setting
    (below it nothing moves the joint: the supply check's to name). `step` raises the alarm on it as soon as
    the residual passes half its threshold (the pressures say something is wrong), not after confirm_time:
    a frozen encoder mid-extension leaves the law blind to the motion, and by the residuals' own alarm (0.13 s
    after the fault) it had driven the boom to 1.4 rad/s; its stop drifted 0.057 rad (measured). A reading
    that changes after an alarm, whichever raised it, rules the encoder out of the isolation: it is counting
    (a boom stalled by valve 3 stuck shut mid-lowering, its residual on the encoder's direction, was named a
    frozen encoder while its reading moved: measured)."""
    if mp[MP_ON] == 0.0 or mp[MP_STALE] <= 0.0:
        return
    if q != fm[FM_QLAST]:
        fm[FM_QLAST], fm[FM_QDLAST], fm[FM_STALE] = q, qd, 0.0
        if fm[FM_CODE] == F_UNISOLATED:
            fm[FM_COST + 10] = 1e30
    elif abs(qd - fm[FM_QDLAST]) > mp[MP_STALE] and ps >= pt + mp[MP_SUPPLY] * (psnom - pt):
        fm[FM_STALE] = 1.0


# one signature: each constant code's call site would compile a specialisation (cold start)
@njit_one("void(float64[::1], int64, float64)")
def name_fault(fm, code, t):
    """Raise the alarm (if not yet) and latch `code` as the isolated fault (if none yet); a cartridge's fault
    masks it."""
    if fm[FM_ALARM] == 0.0:
        fm[FM_ALARM], fm[FM_T_ALARM] = 1.0, t
    if fm[FM_CODE] == F_NONE or fm[FM_CODE] == F_UNISOLATED:
        fm[FM_CODE] = code
        if F_CLOSED <= code < F_OPEN + 5:
            c = (code - F_CLOSED) % 5
            fm[FM_MASK] = float(int(fm[FM_MASK]) | (1 << c))


# one signature (filters.filter2)
@njit_one("void(float64[::1], float64[::1], float64[::1], " + ", ".join(["float64"] * 13) + ")")
def step(mp, fm, he, b0, p1, p2, ps, pt, psnom, v1, v2, a1, a2, dt, t, moving):
    """One control sample of the monitor on joint state `fm` (STATE) after the estimator's step, pressures
    plausible. `moving`: 1 while any joint's reference moves."""
    if mp[MP_ON] == 0.0:
        return
    # the supply: a pressure-compensated pump below a fraction of its setting with no motion demanded of it
    # (for confirm_time), or near tank for SUPPLY_MOVING_TIME while one is. While the joints move a flow-limited
    # pump sags: to 37 % of its setting for 0.24 s, and to 7 % for 0.1 s, on the three-joint sweep (measured),
    # which is no fault
    fraction = mp[MP_SUPPLY] if moving == 0.0 else SUPPLY_MOVING
    confirm = mp[MP_CONFIRM] if moving == 0.0 else SUPPLY_MOVING_TIME
    if ps < pt + fraction * (psnom - pt):
        fm[FM_LOW] += dt
        if fm[FM_LOW] >= confirm and fm[FM_CODE] == F_NONE:
            name_fault(fm, F_SUPPLY, t)
    else:
        fm[FM_LOW] = 0.0
    if fm[FM_CODE] != F_NONE and fm[FM_CODE] != F_UNISOLATED:
        return                                                     # one fault at a time: it is named
    r_h, r_r, q_h, q_r = residuals(he, b0, p1, p2, v1, v2, a1, a2)
    floor = mp[MP_FLOOR] / hest.FLOW_SCALE
    # a chamber below P_VALID may hold vapour (eq. 2 fails there) and gives no residual, unless the model has
    # it filling (r < 0: more inflow than the chamber took): vapour then says that inflow is missing
    w_h = 1.0 if p1 > hest.P_VALID or r_h < 0.0 else 0.0
    w_r = 1.0 if p2 > hest.P_VALID or r_r < 0.0 else 0.0
    a = 1.0 - math.exp(-dt / mp[MP_TF])
    fm[FM_RH] += a * (w_h * r_h / (q_h + floor) - fm[FM_RH])
    fm[FM_RR] += a * (w_r * r_r / (q_r + floor) - fm[FM_RR])
    level = max(abs(fm[FM_RH]), abs(fm[FM_RR]))
    if level > mp[MP_THRESHOLD]:
        fm[FM_OVER] += dt
    else:
        fm[FM_OVER] = 0.0
    if fm[FM_ALARM] == 0.0:
        # which cartridges were commanded as the residual began to rise: only those can be stuck shut (a shut
        # one that was never asked for flow shows nothing)
        if level > 0.5 * mp[MP_THRESHOLD] and fm[FM_RISING] == 0.0:
            fm[FM_RISING] = 1.0
            bits = 0
            for c in range(5):
                if abs(he[hest.HS_F + 2 * c]) > 0.25 * floor:
                    bits |= 1 << c
            fm[FM_CMD] = bits
        elif level <= 0.5 * mp[MP_THRESHOLD]:
            fm[FM_RISING] = 0.0
        watched = fm[FM_STALE] != 0.0 and fm[FM_RISING] != 0.0         # the encoder's watch (`watch_encoder`)
        confirmed = fm[FM_OVER] >= mp[MP_CONFIRM]
        if not confirmed and not watched:
            return
        fm[FM_ALARM], fm[FM_T_ALARM], fm[FM_CODE] = 1.0, t, F_UNISOLATED
        fm[FM_WATCHED] = 0.0 if confirmed else 1.0
        for k in range(N_HYP):
            fm[FM_COST + k] = 0.0
    drops = (p1 - pt, ps - p1, p1 - p2, ps - p2, p2 - pt)
    _misfits(fm, he, r_h, r_r, w_h, w_r, drops, a1, a2)
    if t - fm[FM_T_ALARM] >= mp[MP_ISO]:
        fm[FM_CODE] = F_NONE
        name_fault(fm, F_CLOSED + isolate(fm), t)


# one signature: each constant cartridge's call site would compile a specialisation (cold start)
@njit_one("boolean(float64[::1], int64)")
def masked(fm, c):
    """True if cartridge c (0-based) is not to be commanded."""
    return (int(fm[FM_MASK]) >> c) & 1 == 1
