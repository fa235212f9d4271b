"""The hydraulic network of the arm: N cylinders, each behind its own programmable valve, one shared supply.

Nodes: head of cylinder i = 2i, rod = 2i + 1, supply line = 2N; the tank is a fixed pressure.

Integration (once per MuJoCo step dt). The pressure equations (eq. 2) are stiff: with beta ~ 1e9 Pa over
litre-sized volumes and orifice conductances near zero drop, chamber time constants are well below 1 ms, so an
explicit step at the MuJoCo step would blow up. Each node is advanced by backward Euler of eq. 2 itself,

    dt * sum(Q_in(p_k)) = (V_k - V_{k-1}) + V_k (G(p_k) - G(p_{k-1})) - (void_k - void_{k-1})

with G(p) = p / beta, or with entrained air the fluid's G (`fluid` module doc), i.e. int dp / beta_e(p)

("flow in = volume change + compression", exactly, every step; tested)

with V_k the chamber volume at the present stroke. "Present" matters: the caller must pass lengths from
`mj_step1` (MuJoCo's tendon lengths after a full `mj_step` belong to the start of the step just taken, and
that one-step lag makes a trapped, ringing chamber gain energy: measured, +12% amplitude over 17 cycles on the
bench). All node pressures are solved together by Newton's method (the valve and leakage flows couple
head, rod and supply; the supply couples the cylinders), with a backtracking line search and a projection on
the cavitation floor: a chamber that would fall below the floor is held there and the volume the liquid no
longer fills becomes a vapour void (state `void`), which must be filled again (by inflow or compression)
before the pressure can rise. Voids are counted and reported ("cavitation"); no oil is created. Backward Euler is L-stable, so the step needs
no substeps for the pressures. The mechanical coupling is explicit: the force from p_k acts over the next
MuJoCo step, which with MuJoCo's semi-implicit Euler makes the hydraulic spring a symplectic-Euler
oscillator: no numerical damping (the bench rings with constant amplitude), stable for w_h dt < 2, kept to
w_h dt <= 1 (checked when a model is built).

Energy is accounted per step from the converged pressures (gauge pressures g = p - p_t, as in the paper):
pump energy g_s Q_pump dt, relief loss g_s Q_relief dt, throttling loss dp_v Q_v dt per cartridge, leakage and
void (vacuum) work, friction loss F_f dx and mechanical work F dx on the arm (F and dx from MuJoCo's motion over the
step). The interface is booked at each step's midpoint on both sides: mechanical work 1/2 (F_(k-1) + F_k) dx_k
(what MuJoCo's symplectic Euler gives the arm, summed) and the piston work 1/2 (g_(k-1) + g_k) dV_k. The
compression energy is what eq. 2 itself stores: multiplied by the midpoint pressure, the discrete eq. 2 of a
node gives V_k (g_k^2 - g_(k-1)^2) / (2 beta) per step (E_COMPRESSION). It is not the change of
sum V g^2 / (2 beta) (`stored_energy`) once volumes move: the two differ by g^2 dV / (2 beta), a relative
g / (2 beta) (0.17 % holding 100 lb), the linear model's own, not integration error.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from boomsim.hydraulics.cylinder import (CP_A1, CP_A2, CP_CEXT, CP_CEXT1, CP_CEXT2, CP_CHOSE1, CP_CINT, CP_LCLOSED,
                                         chamber_volumes,
                                         friction_force, port_valve_flow)
from boomsim.jit_cache import njit_one
from boomsim.layout import Layout, document
from boomsim.hydraulics.fluid import FL_BETA, FL_PCAV, FL_PGUARD, FL_PTANK, compliance
from boomsim.hydraulics.spool import BLOCK_SPOOL, SPOOL_COMMAND, SS_SIZE, SV_KIND, SV_SIZE, programmable_row, spool_step
from boomsim.hydraulics.supply import KIND_IDEAL, SP_KIND, SP_LSMARGIN, SP_VOL, pump_flow, relief_flow
from boomsim.hydraulics.valve import (V2, V4, VP_PFF, cartridge_flow, command_opening, command_play,
                                     flow_force_factor, poppet_step)

# The kernel's accumulators and outputs, declared (boomsim.layout): <prefix><NAME> offsets and <prefix>SIZE.
#: per-cylinder energy accumulators, e[i, :] (J unless noted)
ENERGY = Layout("E_", [
    *((f"throttle{k}", 1, "J", f"throttling loss in cartridge {k} (a spool: its edge there)") for k in range(1, 6)),
    ("leak", 1, "J", "leakage loss (internal and external)"), ("friction", 1, "J", "seal friction loss"),
    ("work", 1, "J", "work on the arm (piston force on the mechanism)"),
    ("cavitation", 1, "J", "energy of the vapour/void volume (eq. 2's guard)"),
    ("regen_volume", 1, "m^3", "volume through the cross port (valve 3)"),
    ("cavitation_volume", 1, "m^3", "largest void volume"), ("cavitation_steps", 1, "1", "steps with a void"),
    ("vmin_steps", 1, "1", "steps at the minimum chamber volume"),
    ("piston", 1, "J", "work of the chamber pressures on the piston (sum of (p - p_t) dV)"),
    ("compression", 1, "J", "energy stored by compression"),
    ("port", 1, "J", "loss in the port relief and anti-cavitation valves"),
    ("port_relief_volume", 1, "m^3", "volume out through the port reliefs"),
    ("anticav_volume", 1, "m^3", "volume in through the anti-cavitation valves"),
    ("integration", 1, "J", "backward Euler's own dissipation (energy ledger)"),
])
globals().update(ENERGY.constants())
#: the supply's accumulators, row N of the same array
SUPPLY_ENERGY = Layout("ES_", [
    ("pump", 1, "J", "pump energy at constant pressure, (p_s - p_t) Q_pump"),
    ("ls", 1, "J", "pump energy with load sensing, (p_LS + margin - p_t) Q_valves"),
    ("relief", 1, "J", "relief loss"), ("pump_volume", 1, "m^3", "volume the pump delivered"),
    ("relief_volume", 1, "m^3", "volume through the relief"), ("volume", 1, "m^3", "volume into the valves"),
    ("newton_max", 1, "1", "most Newton iterations in a step"), ("p_max", 1, "Pa", "highest node pressure"),
    ("p_min", 1, "Pa", "lowest node pressure"), ("not_converged", 1, "1", "steps whose Newton did not converge"),
    ("compression", 1, "J", "energy stored by compression in the supply line"),
    ("integration", 1, "J", "backward Euler's own dissipation in the supply line"),
])
globals().update(SUPPLY_ENERGY.constants())
#: per-cylinder outputs of the step, o[i, :]
OUTPUT = Layout("O_", [
    ("force", 1, "N", "cylinder force on the mechanism"), ("x", 1, "m", "piston position"),
    ("v", 1, "m/s", "piston velocity"),
    ("p1", 1, "Pa", "head pressure"), ("p2", 1, "Pa", "rod pressure"),
    *((f"q{k}", 1, "m^3/s", f"flow through cartridge {k} (a spool: its edge there), its port direction positive") for k in range(1, 6)),
    ("qhead", 1, "m^3/s", "flow into the head (eq. 3)"), ("qrod", 1, "m^3/s", "flow out of the rod end"),
    ("friction", 1, "N", "seal friction force"), ("void1", 1, "m^3", "head void volume"),
    ("void2", 1, "m^3", "rod void volume"),
])
globals().update(OUTPUT.constants())
#: the supply's outputs, row N of the same array
SUPPLY_OUTPUT = Layout("OS_", [
    ("ps", 1, "Pa", "supply pressure"), ("qpump", 1, "m^3/s", "pump flow"), ("qrelief", 1, "m^3/s", "relief flow"),
    ("qsupply", 1, "m^3/s", "flow into the valves"), ("pls", 1, "Pa", "load-sensing signal"),
    ("iterations", 1, "1", "Newton iterations of the step"),
])
globals().update(SUPPLY_OUTPUT.constants())
assert ES_SIZE <= E_SIZE and OS_SIZE <= O_SIZE         # the supply's rows share the cylinders' width

STATUS_OK, STATUS_NOT_CONVERGED, STATUS_DIVERGED = 0, 1, 2

_TOL_P = 1e-3        # Pa: Newton stops when no pressure moves by more than this
_MAX_IT = 60


@njit(cache=True, inline="always")
def _hose_capacitance(cyl, j, supply):
    """Node j's hose capacitance [m^3/Pa] (its own, beside the oil's V G(p)): a chamber's from its cylinder
    row, 0 for the supply node."""
    return 0.0 if j == supply else cyl[j // 2, CP_CHOSE1 + j % 2]


@njit(cache=True, inline="always")
def _cartridge_nodes(c, head, rod, supply):
    """Upstream and downstream node of cartridge c (0-based) in Fig. 1's wiring; -1 is the tank."""
    if c == 0:
        return head, -1
    if c == 1:
        return supply, head
    if c == 2:
        return head, rod
    if c == 3:
        return supply, rod
    return rod, -1


# one signature: the constant want_jac of its three calls would compile two specialisations (2.7 s cold)
@njit_one("void(float64[::1], int64, float64[:, ::1], float64[:, ::1], float64[:, :, ::1], float64[::1], float64[::1], "
          "float64[::1], float64[::1], float64[::1], float64[::1], float64[::1], float64, float64, float64[::1], "
          "float64[:, ::1], boolean)")
def _assemble(y, n_cyl, xv, cyl, vlv, sup, fl, vol_new, vol_old, p_old, g_old, void_old, dt, p_ls, r, jac, want_jac):
    """Residuals r (m^3/s) of all nodes at pressures y, and their Jacobian when want_jac."""
    pt = fl[FL_PTANK]
    n = 2 * n_cyl + 1
    s = 2 * n_cyl
    if want_jac:
        jac[:, :] = 0.0
    for j in range(n):
        g_new, dg = compliance(fl, y[j])
        c_hose = _hose_capacitance(cyl, j, s)
        r[j] = (vol_new[j] - vol_old[j] + vol_new[j] * (g_new - g_old[j])
                + c_hose * (y[j] - p_old[j]) + void_old[j]) / dt
        if want_jac:
            jac[j, j] = (vol_new[j] * dg + c_hose) / dt
    for i in range(n_cyl):
        h, rd = 2 * i, 2 * i + 1
        # cartridge c: flow from node a to node b (-1 = tank)
        for c in range(5):
            a, b = _cartridge_nodes(c, h, rd, s)
            pa = y[a]
            pb = pt if b < 0 else y[b]
            q, dq = cartridge_flow(vlv[i, c], xv[i, c], pa - pb)
            r[a] += q
            if b >= 0:
                r[b] -= q
            if want_jac:
                jac[a, a] += dq
                if b >= 0:
                    jac[a, b] -= dq
                    jac[b, b] += dq
                    jac[b, a] -= dq
        c_int, c_ext1, c_ext2 = cyl[i, CP_CINT], cyl[i, CP_CEXT] + cyl[i, CP_CEXT1], cyl[i, CP_CEXT] + cyl[i, CP_CEXT2]
        q = c_int * (y[h] - y[rd])
        r[h] += q
        r[rd] -= q
        r[h] += c_ext1 * (y[h] - pt)
        r[rd] += c_ext2 * (y[rd] - pt)
        if want_jac:
            jac[h, h] += c_int + c_ext1
            jac[rd, rd] += c_int + c_ext2
            jac[h, rd] -= c_int
            jac[rd, h] -= c_int
        for j in (h, rd):               # port relief and anti-cavitation check of each chamber
            q, dq = port_valve_flow(cyl[i], y[j], pt)
            r[j] += q
            if want_jac:
                jac[j, j] += dq
    if int(sup[SP_KIND]) != KIND_IDEAL:
        qp, dqp = pump_flow(sup, y[s], p_ls)
        qr, dqr = relief_flow(sup, y[s])
        r[s] += -qp + qr
        if want_jac:
            jac[s, s] += -dqp + dqr


@njit(cache=True, inline="always")
def _solve_star(jac, rhs, n_cyl, d):
    """Solve jac d = rhs for the network's star-shaped Jacobian: a 2x2 block per cylinder (head, rod),
    coupled to the others only through the supply node (last row/column). Block elimination onto the
    supply node: O(N) instead of a dense factorisation."""
    s = 2 * n_cyl
    schur = jac[s, s]
    rs = rhs[s]
    for i in range(n_cyl):
        h, r = 2 * i, 2 * i + 1
        b00, b01, b10, b11 = jac[h, h], jac[h, r], jac[r, h], jac[r, r]
        det = b00 * b11 - b01 * b10
        # u = B^-1 rhs_i, w = B^-1 c_i (kept in d[h], d[r] and locals)
        u0 = (b11 * rhs[h] - b01 * rhs[r]) / det
        u1 = (b00 * rhs[r] - b10 * rhs[h]) / det
        w0 = (b11 * jac[h, s] - b01 * jac[r, s]) / det
        w1 = (b00 * jac[r, s] - b10 * jac[h, s]) / det
        d[h], d[r] = u0, u1
        schur -= jac[s, h] * w0 + jac[s, r] * w1
        rs -= jac[s, h] * u0 + jac[s, r] * u1
        # stash w for the back substitution
        jac[h, h], jac[r, r] = w0, w1
    d[s] = rs / schur
    for i in range(n_cyl):
        h, r = 2 * i, 2 * i + 1
        d[h] -= jac[h, h] * d[s]
        d[r] -= jac[r, r] * d[s]


@njit(cache=True)
def hydraulic_step(dt, lengths, velocities, volts, p, vol, void, xv, xvd, uplay, spool, mech, xforced, cyl, vlv, blk,
                   sup, fl, e, o, work, jac, force_out):
    """Advance the network by one plant step dt [s] (module doc). Returns a STATUS_* code.

    lengths, velocities: (N,) cylinder pin-to-pin length [m] and its rate [m/s], from MuJoCo's tendons.
    volts: (N, 5) cartridge commands [V], held over the step (a four-way spool block: its signed command in
    column SPOOL_COMMAND, `spool` module doc).
    State, updated in place: p (2N+1,) node pressures [Pa], vol (2N+1,) node volumes at the last step [m^3],
    void (2N+1,) vapour void volume of each node [m^3] (module doc),
    xv, xvd (N, 5) poppet openings [1] and rates [1/s] (a spool block: its edges' openings in the cartridges'
    places), uplay (N, 5) the command after each cartridge's play [V], spool (N, SS_SIZE) a spool block's state,
    mech (N, 3) = last stroke [m], last net force [N],
    last friction force [N]; xforced (N, 5) an opening each cartridge (or spool edge) is held at whatever its
    command, a stuck fault's (`boomsim.faults`; < 0: none).
    Parameters: cyl (N, CP_SIZE), vlv (N, 5, VP_SIZE), blk (N, SV_SIZE) the valve block, sup (SP_SIZE,),
    fl (FL_SIZE,).
    Outputs: e (N+1, E_SIZE) accumulated energies, o (N+1, O_SIZE) this step's signals, force_out (N,) [N].
    Scratch (no allocation per step): work (9, 2N+1), jac (2N+1, 2N+1).
    """
    n_cyl = lengths.shape[0]
    n = 2 * n_cyl + 1
    s = 2 * n_cyl
    beta, pt, pcav = fl[FL_BETA], fl[FL_PTANK], fl[FL_PCAV]
    ideal = int(sup[SP_KIND]) == KIND_IDEAL

    # load-sensing signal: highest chamber pressure fed from the supply at the previous step
    p_ls = pt
    for i in range(n_cyl):
        if xv[i, V2] > 0.0:
            p_ls = max(p_ls, p[2 * i])
        if xv[i, V4] > 0.0:
            p_ls = max(p_ls, p[2 * i + 1])

    for i in range(n_cyl):
        if blk[i, SV_KIND] == BLOCK_SPOOL:
            spool_step(blk[i], volts[i, SPOOL_COMMAND], spool[i], xv[i])
            continue
        for c in range(5):
            row = vlv[i, c]
            u = command_play(row, volts[i, c], uplay[i, c])
            uplay[i, c] = u
            x_cmd = command_opening(row, u)
            if row[VP_PFF] > 0.0:           # flow forces from the drop at the start of the step
                a, b = _cartridge_nodes(c, 2 * i, 2 * i + 1, s)
                x_cmd *= flow_force_factor(row, abs(p[a] - (pt if b < 0 else p[b])))
            xv[i, c], xvd[i, c] = poppet_step(row, x_cmd, xv[i, c], xvd[i, c])
    for i in range(n_cyl):
        for c in range(5):
            if xforced[i, c] >= 0.0:         # stuck: the poppet (or the spool's edge) goes nowhere
                xv[i, c], xvd[i, c] = xforced[i, c], 0.0

    vol_new, r, r_try, y, y_try, scale, rhs, d = work[0], work[1], work[2], work[3], work[4], work[5], work[6], work[7]
    g_old = work[8]                  # G(p) at the step's start: the same for every Newton iteration
    for j in range(n):
        g_old[j] = compliance(fl, p[j])[0]
    for i in range(n_cyl):
        x = lengths[i] - cyl[i, CP_LCLOSED]
        v1, v2, clamped = chamber_volumes(cyl[i], x)
        vol_new[2 * i], vol_new[2 * i + 1] = v1, v2
        if clamped:
            e[i, E_VMIN_STEPS] += 1.0
    vol_new[s] = sup[SP_VOL]

    for j in range(n):              # element by element: numba's slice assignment compiles a shape check
        y[j] = p[j]
    for j in range(n):
        scale[j] = beta * dt / vol_new[j]
    status = STATUS_NOT_CONVERGED
    it = 0
    while it < _MAX_IT:
        it += 1
        _assemble(y, n_cyl, xv, cyl, vlv, sup, fl, vol_new, vol, p, g_old, void, dt, p_ls, r, jac, True)
        merit0 = 0.0
        for j in range(n):
            if (ideal and j == s) or (j != s and y[j] <= pcav and r[j] > 0.0):   # held: d_j = 0
                jac[j, :] = 0.0
                jac[j, j] = 1.0
                rhs[j] = 0.0
            else:
                rhs[j] = -r[j]
                merit0 += (r[j] * scale[j]) ** 2
        _solve_star(jac, rhs, n_cyl, d)
        dmax = 0.0
        for j in range(n):
            dmax = max(dmax, abs(d[j]))
        if not math.isfinite(dmax):
            status = STATUS_DIVERGED
            break
        if dmax < _TOL_P:
            status = STATUS_OK
            break
        alpha = 1.0
        while True:
            for j in range(n):
                y_try[j] = max(y[j] + alpha * d[j], pcav) if j != s else y[j] + alpha * d[j]
            _assemble(y_try, n_cyl, xv, cyl, vlv, sup, fl, vol_new, vol, p, g_old, void, dt, p_ls, r_try, jac, False)
            merit = 0.0
            for j in range(n):
                if rhs[j] != 0.0 and not (j != s and y_try[j] <= pcav and r_try[j] > 0.0):
                    merit += (r_try[j] * scale[j]) ** 2
            if merit <= (1.0 - 1e-4 * alpha) * merit0 or alpha < 1e-4:
                break
            alpha *= 0.5
        for j in range(n):
            y[j] = y_try[j]

    # converged pressures: final flows, outputs, energy
    _assemble(y, n_cyl, xv, cyl, vlv, sup, fl, vol_new, vol, p, g_old, void, dt, p_ls, r, jac, False)
    p_ls_now = 0.0
    q_supply = 0.0
    for i in range(n_cyl):
        h, rd = 2 * i, 2 * i + 1
        p1, p2, ps = y[h], y[rd], y[s]
        for c in range(5):
            a, b = _cartridge_nodes(c, h, rd, s)
            pa = y[a]
            pb = pt if b < 0 else y[b]
            q, _ = cartridge_flow(vlv[i, c], xv[i, c], pa - pb)
            o[i, O_Q1 + c] = q
            e[i, E_THROTTLE1 + c] += q * (pa - pb) * dt
        q_int = cyl[i, CP_CINT] * (p1 - p2)
        e[i, E_LEAK] += (q_int * (p1 - p2) + (cyl[i, CP_CEXT] + cyl[i, CP_CEXT1]) * (p1 - pt) ** 2
                         + (cyl[i, CP_CEXT] + cyl[i, CP_CEXT2]) * (p2 - pt) ** 2) * dt
        e[i, E_REGEN_VOLUME] += abs(o[i, O_Q3]) * dt
        for j in (h, rd):
            q, _ = port_valve_flow(cyl[i], y[j], pt)
            e[i, E_PORT] += (y[j] - pt) * q * dt            # >= 0 both ways: out above tank, in below it
            if q > 0.0:
                e[i, E_PORT_RELIEF_VOLUME] += q * dt
            else:
                e[i, E_ANTICAV_VOLUME] -= q * dt
        for k in range(2):
            j = h + k
            v_void = dt * r[j] if (y[j] <= pcav and r[j] > 0.0) else 0.0
            o[i, O_VOID1 + k] = v_void
            if v_void > 0.0:
                e[i, E_CAVITATION_VOLUME] = max(e[i, E_CAVITATION_VOLUME], v_void)
                e[i, E_CAVITATION_STEPS] += 1.0
        q_supply += o[i, O_Q2] + o[i, O_Q4]
        if xv[i, V2] > 0.0:
            p_ls_now = max(p_ls_now, p1)
        if xv[i, V4] > 0.0:
            p_ls_now = max(p_ls_now, p2)

        # mechanics: the new force, and the work over the last step booked at the step's midpoint,
        # 1/2 (F_(k-1) + F_k) dx_k. MuJoCo's symplectic Euler changes kinetic energy by F_(k-1) (dx_(k-1) +
        # dx_k) / 2 per step, whose sum is this one up to the ends; booking F_(k-1) dx_k instead left the
        # lossless bench -11.8 % out of balance after 0.5 s while its amplitude stayed constant
        x = lengths[i] - cyl[i, CP_LCLOSED]
        dx = x - mech[i, 0]
        f_fric = friction_force(cyl[i], velocities[i])
        f_net = (p1 - pt) * cyl[i, CP_A1] - (p2 - pt) * cyl[i, CP_A2] - f_fric
        e[i, E_WORK] += 0.5 * (mech[i, 1] + f_net) * dx
        e[i, E_FRICTION] += 0.5 * (mech[i, 2] + f_fric) * dx
        mech[i, 0], mech[i, 1], mech[i, 2] = x, f_net, f_fric
        force_out[i] = f_net
        o[i, O_FORCE], o[i, O_X], o[i, O_V], o[i, O_P1], o[i, O_P2] = f_net, x, velocities[i], p1, p2
        o[i, O_QHEAD] = o[i, O_Q2] - o[i, O_Q1] - o[i, O_Q3]          # Q_1 of eq. 3
        o[i, O_QROD] = -o[i, O_Q3] - o[i, O_Q4] + o[i, O_Q5]          # Q_2 of eq. 3
        o[i, O_FRICTION] = f_fric

    ps = y[s]
    if ideal:
        qp, qr = q_supply, 0.0
    else:
        qp = pump_flow(sup, ps, p_ls)[0]
        qr = relief_flow(sup, ps)[0]
    e[n_cyl, ES_PUMP] += (ps - pt) * qp * dt
    e[n_cyl, ES_RELIEF] += (ps - pt) * qr * dt
    e[n_cyl, ES_PUMP_VOLUME] += qp * dt
    e[n_cyl, ES_RELIEF_VOLUME] += qr * dt
    e[n_cyl, ES_VOLUME] += q_supply * dt
    if q_supply > 0.0 and p_ls_now > 0.0:
        e[n_cyl, ES_LS] += (p_ls_now + sup[SP_LSMARGIN] - pt) * q_supply * dt
    e[n_cyl, ES_NEWTON_MAX] = max(e[n_cyl, ES_NEWTON_MAX], float(it))
    o[n_cyl, OS_PS], o[n_cyl, OS_QPUMP], o[n_cyl, OS_QRELIEF] = ps, qp, qr
    o[n_cyl, OS_QSUPPLY], o[n_cyl, OS_PLS], o[n_cyl, OS_ITERATIONS] = q_supply, p_ls_now, float(it)

    if status == STATUS_NOT_CONVERGED:
        e[n_cyl, ES_NOT_CONVERGED] += 1.0
    for j in range(n):
        if not math.isfinite(y[j]) or y[j] > fl[FL_PGUARD]:
            status = STATUS_DIVERGED
        if j != s or not ideal:
            e[n_cyl, ES_P_MAX] = max(e[n_cyl, ES_P_MAX], y[j])
            e[n_cyl, ES_P_MIN] = min(e[n_cyl, ES_P_MIN], y[j])
    for j in range(n):
        void_new = dt * r[j] if (j != s and y[j] <= pcav and r[j] > 0.0) else 0.0
        # compression at the step's midpoint pressure: g_mid V dG (= V (g_k^2 - g_(k-1)^2) / (2 beta) without air)
        dp = y[j] - p[j]
        c_hose = _hose_capacitance(cyl, j, s)
        # the stored volume change of the node: the fluid's V dG and the hoses' swelling C dp
        d_g = compliance(fl, y[j])[0] - g_old[j] + c_hose * dp / vol_new[j]
        compression = vol_new[j] * (0.5 * (y[j] + p[j]) - pt) * d_g
        # backward Euler's own dissipation: the flows act at the step's end pressure g_k, the piston and the
        # compression are booked at its midpoint; the node's eq. 2 times (g_k - g_mid) = dp / 2 is what
        # that leaves, 1/2 dp (dV + V dG) (module doc)
        integration = 0.5 * dp * (vol_new[j] - vol[j] + vol_new[j] * d_g)
        if j == s:
            e[n_cyl, ES_COMPRESSION] += compression
            e[n_cyl, ES_INTEGRATION] += integration
        else:
            e[j // 2, E_COMPRESSION] += compression
            e[j // 2, E_INTEGRATION] += integration
            # work done on the piston, at the step's midpoint like the mechanical side: 1/2 (g_(k-1) + g_k) dV_k
            e[j // 2, E_PISTON] += (0.5 * (p[j] + y[j]) - pt) * (vol_new[j] - vol[j])
            # -g dvoid: work of a void growing against (or collapsing under) the chamber pressure
            e[j // 2, E_CAVITATION] -= (y[j] - pt) * (void_new - void[j])
        void[j] = void_new
    for j in range(n):
        p[j] = y[j]
        vol[j] = vol_new[j]
    return status


def stored_energy(p: np.ndarray, vol: np.ndarray, bulk_modulus: float, tank_pressure: float) -> float:
    """Compression energy [J] stored in all nodes: sum V g^2 / (2 beta), g = p - p_t."""
    g = p - tank_pressure
    return float(np.sum(vol * g * g) / (2.0 * bulk_modulus))


class HydraulicNetwork:
    """N cylinders behind programmable valves on one supply: parameters, explicit state, one step method.

    Inputs per step: cylinder lengths and rates (from MuJoCo tendons) and the (N, 5) cartridge commands [V].
    Outputs: rod forces (N,) [N] and the signals in `outputs` (rows per cylinder, O_* columns; supply row N).
    State (all numpy arrays, inspectable, copyable): `p`, `vol`, `void`, `x_valve`, `xdot_valve`, `u_play`, `spool`,
    `mech`; accumulated
    energies in `energy` (E_* columns).
    """

    def __init__(self, cylinders, valves, supply, fluid, dt: float, spools=None):
        """cylinders: list of N `Cylinder`; valves: list of N lists of five `CartridgeValve`; supply: `Supply`;
        fluid: `Fluid`; dt: plant step [s]; spools: None, or a list of N entries, each a `FourWaySpool` that
        replaces that cylinder's cartridges or None (its programmable valve)."""
        self.n = len(cylinders)
        self.cylinders, self.valves, self.supply, self.fluid, self.dt = cylinders, valves, supply, fluid, dt
        self.spools = list(spools) if spools is not None else [None] * self.n
        self.cyl = np.array([c.kernel_row() for c in cylinders])
        self.vlv = np.array([[v.kernel_row(dt, fluid.density, fluid.kinematic_viscosity, fluid.critical_reynolds)
                              for v in row] if sp is None else
                             sp.edge_rows(fluid.density, fluid.kinematic_viscosity, fluid.critical_reynolds)
                             for row, sp in zip(valves, self.spools)])
        self.blk = np.array([programmable_row() if sp is None else sp.kernel_row(dt) for sp in self.spools])
        self.sup = supply.kernel_row()
        self.fl = fluid.kernel_row()
        n_nodes = 2 * self.n + 1
        self.p = np.full(n_nodes, fluid.tank_pressure)
        self.vol = np.zeros(n_nodes)
        self.void = np.zeros(n_nodes)
        self.x_valve = np.zeros((self.n, 5))
        self.xdot_valve = np.zeros((self.n, 5))
        self.u_play = np.zeros((self.n, 5))
        self.spool = np.zeros((self.n, SS_SIZE))
        self.mech = np.zeros((self.n, 3))
        self.x_forced = np.full((self.n, 5), -1.0)
        self.energy = np.zeros((self.n + 1, E_SIZE))
        self.outputs = np.zeros((self.n + 1, O_SIZE))
        self.force = np.zeros(self.n)
        self._work = np.zeros((9, n_nodes))
        self._jac = np.zeros((n_nodes, n_nodes))

    def reset(self, lengths, p_head, p_rod, p_supply=None) -> None:
        """Set the initial state: cylinder lengths [m], chamber pressures [Pa], supply pressure [Pa]."""
        lengths = np.asarray(lengths, dtype=float)
        for i, c in enumerate(self.cylinders):
            x = lengths[i] - c.closed_length
            self.vol[2 * i], self.vol[2 * i + 1] = c.volumes(x)
            self.p[2 * i], self.p[2 * i + 1] = p_head[i], p_rod[i]
            self.mech[i] = (x, 0.0, 0.0)
        self.vol[2 * self.n] = self.supply.volume
        self.p[2 * self.n] = self.supply.pressure if p_supply is None else p_supply
        self.void[:] = 0.0
        self.x_valve[:] = 0.0
        self.xdot_valve[:] = 0.0
        self.u_play[:] = 0.0
        self.spool[:] = 0.0
        self.energy[:] = 0.0
        self.energy[self.n, ES_P_MAX] = -np.inf
        self.energy[self.n, ES_P_MIN] = np.inf

    def step(self, lengths, velocities, volts, force_out=None) -> int:
        """One plant step (see `hydraulic_step`); returns a STATUS_* code. Forces go to `force_out`
        (e.g. MuJoCo's `data.ctrl`) or, by default, to `self.force`."""
        return hydraulic_step(self.dt, lengths, velocities, volts, *self.kernel_args(),
                              self.force if force_out is None else force_out)

    def kernel_args(self):
        """(state..., parameters..., outputs) in `hydraulic_step`'s order after the inputs: the lean fast
        path for a loop that calls the compiled step directly."""
        return (self.p, self.vol, self.void, self.x_valve, self.xdot_valve, self.u_play, self.spool, self.mech,
                self.x_forced, self.cyl, self.vlv, self.blk, self.sup, self.fl, self.energy, self.outputs, self._work,
                self._jac)

    def stored_energy(self) -> float:
        return stored_energy(self.p, self.vol, self.fluid.bulk_modulus, self.fluid.tank_pressure)


def layout_doc() -> str:
    """src/boomsim/hydraulics/KERNEL_LAYOUT.md: the hydraulic kernel's declared rows and accumulators."""
    from boomsim.hydraulics.cylinder import CYLINDER_ROW
    from boomsim.hydraulics.fluid import FLUID_ROW
    from boomsim.hydraulics.supply import SUPPLY_ROW
    from boomsim.hydraulics.spool import SPOOL_ROW, SPOOL_STATE
    from boomsim.hydraulics.valve import VALVE_ROW
    return document("The hydraulic kernel's arrays", [
        "Generated from the declarations in `src/boomsim/hydraulics/` (boomsim.layout); a test checks it is",
        "current. To rewrite it: `python -c \"from boomsim.hydraulics.network import layout_doc; "
        "open('src/boomsim/hydraulics/KERNEL_LAYOUT.md', 'w').write(layout_doc())\"`.",
        "Parameter rows: one per cartridge (5 per cylinder: a spool's edges in their places), per valve block",
        "and per cylinder, one fluid and one supply row. The",
        "energy and output arrays have one row per cylinder and the supply's in row N, with its own layout."], (
        ("Cartridge row (VP_, valve.py)", VALVE_ROW), ("Valve-block row (SV_, spool.py)", SPOOL_ROW),
        ("Spool state (SS_, spool.py)", SPOOL_STATE), ("Cylinder row (CP_, cylinder.py)", CYLINDER_ROW),
        ("Fluid row (FL_, fluid.py)", FLUID_ROW), ("Supply row (SP_, supply.py)", SUPPLY_ROW),
        ("Energy accumulators per cylinder (E_)", ENERGY), ("Energy accumulators of the supply (ES_)", SUPPLY_ENERGY),
        ("Step outputs per cylinder (O_)", OUTPUT), ("Step outputs of the supply (OS_)", SUPPLY_OUTPUT)))
