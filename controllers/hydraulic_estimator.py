"""Online identification of a cylinder's bulk modulus and its five cartridges' flow gains (theta_3 and the
flow-mapping errors Q-tilde of eq. 5), from the chamber pressures, by recursive least squares.

The controller knows each cartridge's datasheet (`controllers.valve_model`: square-root orifice, deadband,
a first-order opening lag at the rated bandwidth), so an opening observer driven by the commanded volts
gives the modelled flows Q_c (nominal gain K_c). The plant's poppets are second order, with their own
orifice law: what that model misses is part of the error the estimate and the robust terms must carry. The plant's flows are
g_c Q_c (g_c the unknown gain ratio, eq. 5's error), and eq. 2 for each chamber reads

    head:  V1 P1' = beta (g2 Q2 - g1 Q1 - g3 Q3 - A1 xdot)
    rod:   V2 P2' = beta (g4 Q4 + g3 Q3 - g5 Q5 + A2 xdot)

linear in theta = beta [g1, g2, g3, g4, g5, 1]. Both sides pass through H = w^2 / (s + w)^2 (P' as s H[P],
from the filter's state: no signal is differentiated), V is taken at the current stroke (it changes by well
under 1% within 1/w). The regressors are nearly collinear in steady motion (Q ~ A xdot): beta is carried by
the compression flow V P' / beta, the small difference, so the gains must be estimated with it. Estimating
beta alone against the nominal flows fails for that reason: the flow error (2.4e-5 m^3/s rms on the paper
cycle) is 14 times the compression flow (1.7e-6), and the estimate ran to its bound (measured).

The opening curve as well, beyond the datasheet (`gains.identification_deadband_variance`,
`gains.identification_shape_variance`; 0 turns either off): one curve per cylinder, the same for its five
cartridges (one model of valve), x = s + c (s^2 - s) with s = (u - u_db - d) / (u_max - u_db - d), where d is the
deadband's shift from the datasheet's u_db and c the curve's shape (c = 0: the datasheet's linear map; a
progressive curve near the deadband has c > 0). A gain alone cannot describe either: it is chased by the operating
opening (on the progressive cartridges of the sweeps the gains ran to both projection bounds). d and c enter the
flows nonlinearly, so they join theta as a recursive Gauss-Newton (prediction-error) step: their regressors are the
prediction's sensitivities to them, sum_c theta_c dQ_c/dp, with dQ_c/dp the model's flow at the opening's
sensitivity (carried through the observer's lag, then through H like the flows), and one covariance couples them
with the gains. Estimated one after the other instead (a normalised gradient on c beside the RLS, this module's
earlier law), the gains and c chased each other. Their priors are 0 (the datasheet) with the variances set; d is
projected into DB_SHIFT_RANGE of the datasheet's deadband, c into [0, SHAPE_MAX]. Measured on the base sweep
(linear cartridges, deadband 0.3-1.0 V, the datasheet's 0.5 V): d within 0.01-0.02 V of the true shift on fast
poppets. Where the curve and a shifted deadband look alike over the openings a run uses, the pair found is
one of several that give the same flows there (progressive cartridges: c 0.6-0.7 and d up to 0.4 V off on
some plants, flows matched).

A chamber below P_VALID (it may hold vapour, eq. 2 fails) contributes nothing, and so does a chamber whose
regressor carries no flow above EXCITATION (1.5 % of a cartridge's rated flow; 3 % already cost valve 4's
gain on the paper cycle, 1.09 -> 1.03 for a true 1.15): holding, the flows are leakage and cartridges just past their deadband, which the datasheet model does
not describe, and without forgetting the RLS would let those samples outweigh the motion's (measured: beta
703 -> 485 MPa over a 600 s hold, true 750). The estimate is projected after each update: beta into its
bounds, each g_c into [G_MIN, G_MAX].
"""

from __future__ import annotations

from numba import njit

from boomsim.jit_cache import njit_one

from controllers.valve_model import VM_LAG, VM_SIZE, model_flow, opening_command_slope_db, opening_lag, shaped_opening
from controllers.filters import filter2

N_LIN = 6                        # the parameters the chamber equations are linear in: beta [g_1..g_5, 1]
N_THETA = 8                      # and the curve's (Gauss-Newton): the deadband's shift [V] and the shape c
TH_SHIFT, TH_SHAPE = N_LIN, N_LIN + 1
P_VALID = 2.0e5                  # Pa abs: below this a chamber may hold air or vapour
FLOW_SCALE = 1.0e-4              # m^3/s: regressors are scaled by this (theta then is O(1))
G_MIN, G_MAX = 0.5, 1.5          # projection of the flow-gain ratios
G_PRIOR = 0.04                   # prior variance of each gain ratio (sd 0.2: cartridge tolerances ~10 %)
EXCITATION = 0.05                # scaled flow (5e-6 m^3/s) below which a chamber's sample is not used

SHAPE_MAX = 0.8                  # projection of the opening curve's shape c (0: the datasheet's linear map)
DB_SHIFT_RANGE = (-0.6, 1.2)     # projection of the deadband's shift, as fractions of the datasheet's deadband

# ---- parameter block (per joint)
(HP_BNOM, HP_BMIN, HP_BMAX, HP_NOISE, HP_P0, HP_DB_P0, HP_DB_MIN, HP_DB_MAX, HP_C_P0) = range(9)
HP_FIL = 9                       # H: controllers.filters.coefficients
HP_VROWS = HP_FIL + 6            # five nominal cartridge rows (controllers.valve_model, VM_* layout)
HP_SIZE = HP_VROWS + 5 * VM_SIZE
# ---- state block (per joint)
HS_P1, HS_P2 = 0, 2              # filtered pressures (value, rate)
HS_F = 4                         # filtered modelled flows of cartridges 1..5 (value, rate) x 5
HS_V = HS_F + 10                 # filtered piston velocity (value, rate)
HS_X = HS_V + 2                  # poppet observer (command fraction s, unused) x 5
HS_TH = HS_X + 10                # theta / beta_nom: [beta g_1..g_5, beta]
HS_P = HS_TH + N_THETA           # covariance, row-major
HS_FC = HS_P + N_THETA * N_THETA # filtered flow sensitivities dQ_c/dc of cartridges 1..5 (value, rate) x 5
HS_FD = HS_FC + 10               # filtered flow sensitivities dQ_c/d(shift) (value, rate) x 5
HS_XD = HS_FD + 10               # the observer's opening sensitivities dx_c/d(shift) [1/V] x 5
HS_SIZE = HS_XD + 5


@njit(cache=True)
def reset(hp, st, p1, p2):
    """Start: filters at rest at the measured pressures, valves shut, theta nominal. The covariance is the
    prior "beta unknown (variance P0), each gain near 1 (variance G_PRIOR)": P0 1 1^T + G_PRIOR diag(1,..,1,0)
    in theta = beta [g, 1]. The common part moves every beta g_c with beta, so a cartridge that has not
    carried flow yet keeps g_c = 1 while beta is learnt (with P0 I alone its g_c drifted as 1 / beta_hat)."""
    st[:] = 0.0
    st[HS_P1], st[HS_P2] = p1, p2
    for c in range(N_LIN):
        st[HS_TH + c] = 1.0
    for j in range(N_LIN):
        for k in range(N_LIN):
            st[HS_P + j * N_THETA + k] = hp[HP_P0] + (G_PRIOR if (j == k and j < 5) else 0.0)
    # the shift (0 V) and the shape (0) start at the datasheet's, with their own variances (0: not learnt)
    st[HS_P + TH_SHIFT * N_THETA + TH_SHIFT] = hp[HP_DB_P0]
    st[HS_P + TH_SHAPE * N_THETA + TH_SHAPE] = hp[HP_C_P0]


@njit(cache=True)
def shape_hat(st):
    """Estimated shape c of the cartridges' opening curve, x = s + c (s^2 - s) (s: the command past the
    deadband as a fraction of the stroke; 0: linear, the datasheet's)."""
    return st[HS_TH + TH_SHAPE]


@njit(cache=True)
def deadband_shift_hat(st):
    """Estimated shift [V] of the cartridges' command deadband from the datasheet's (0: the datasheet's)."""
    return st[HS_TH + TH_SHIFT]


@njit(cache=True)
def beta_hat(hp, st):
    """Estimated bulk modulus [Pa]."""
    return hp[HP_BNOM] * st[HS_TH + 5]


@njit(cache=True)
def gain_hat(st, c):
    """Estimated flow-gain ratio of cartridge c (0-based): plant flow / nominal flow."""
    return st[HS_TH + c] / st[HS_TH + 5]


@njit(cache=True, inline="always")
def _p_row_dot(st, j, phi):
    """(P phi)_j, P the covariance stored row-major in st."""
    acc = 0.0
    for k in range(N_THETA):
        acc += st[HS_P + j * N_THETA + k] * phi[k]
    return acc


@njit(cache=True)
def _rls(hp, st, phi, y):
    """One recursive-least-squares update of theta with regressor phi and measurement y (both scaled): the
    first N_LIN entries of phi are the linear regressors, the rest the prediction's sensitivities to the curve's
    parameters (a Gauss-Newton step in them: the prediction already holds them, in the observer's flows).
    Written with tuples and loops: it runs twice per joint per control sample and must not allocate."""
    pphi = (_p_row_dot(st, 0, phi), _p_row_dot(st, 1, phi), _p_row_dot(st, 2, phi),
            _p_row_dot(st, 3, phi), _p_row_dot(st, 4, phi), _p_row_dot(st, 5, phi), _p_row_dot(st, 6, phi),
            _p_row_dot(st, 7, phi))
    denom = hp[HP_NOISE]
    err = y
    for j in range(N_THETA):
        denom += phi[j] * pphi[j]
    for j in range(N_LIN):
        err -= phi[j] * st[HS_TH + j]
    inv = 1.0 / denom
    for j in range(N_THETA):
        kj = pphi[j] * inv
        st[HS_TH + j] += kj * err
        for k in range(j, N_THETA):              # P stays symmetric: update one triangle, mirror it
            d = kj * pphi[k]
            st[HS_P + j * N_THETA + k] -= d
            if k != j:
                st[HS_P + k * N_THETA + j] -= d


@njit(cache=True)
def _project(hp, st):
    b = min(max(st[HS_TH + 5], hp[HP_BMIN] / hp[HP_BNOM]), hp[HP_BMAX] / hp[HP_BNOM])
    for c in range(5):
        g = min(max(st[HS_TH + c] / st[HS_TH + 5], G_MIN), G_MAX) if st[HS_TH + 5] > 0.0 else 1.0
        st[HS_TH + c] = g * b
    st[HS_TH + 5] = b
    st[HS_TH + TH_SHIFT] = min(max(st[HS_TH + TH_SHIFT], hp[HP_DB_MIN]), hp[HP_DB_MAX])
    st[HS_TH + TH_SHAPE] = min(max(st[HS_TH + TH_SHAPE], 0.0), SHAPE_MAX)


# one signature: a constant `learn` would compile a second specialisation (2.3 s of a cold start)
@njit_one("void(float64[::1], float64[::1], float64[::1], " + ", ".join(["float64"] * 9) + ", boolean)")
def step(hp, st, volts_i, p1, p2, ps, pt, v1, v2, a1, a2, xdot, learn):
    """One control sample: modelled flows from the observer, filters, two RLS updates (head, rod; only with
    `learn`), projection, then the observer advanced over the next period with the commands volts_i just set."""
    vr = hp[HP_VROWS:HP_VROWS + 5 * VM_SIZE]
    fa = hp[HP_FIL:HP_FIL + 6]
    drops = (p1 - pt, ps - p1, p1 - p2, ps - p2, p2 - pt)          # Fig. 1: each cartridge's port drop
    shaped = hp[HP_C_P0] > 0.0                                      # else c stays 0 and needs no sensitivities
    shifted = hp[HP_DB_P0] > 0.0                                    # likewise the deadband's shift
    th = HS_TH
    shape = st[th + TH_SHAPE]
    for c in range(5):
        row = vr[c * VM_SIZE:(c + 1) * VM_SIZE]
        sc = st[HS_X + 2 * c]
        q = model_flow(row, shaped_opening(sc, shape), drops[c])
        filter2(fa, st, HS_F + 2 * c, q / FLOW_SCALE)
        if shaped:      # dQ_c/dc: the model's flow is linear in the opening, dx/dc = s^2 - s
            filter2(fa, st, HS_FC + 2 * c, model_flow(row, sc * sc - sc, drops[c]) / FLOW_SCALE)
        if shifted:     # dQ_c/dd = Q_c(dx/ds ds/dd)
            slope = 1.0 + shape * (2.0 * sc - 1.0)
            filter2(fa, st, HS_FD + 2 * c, model_flow(row, slope * st[HS_XD + c], drops[c]) / FLOW_SCALE)
    filter2(fa, st, HS_P1, p1)
    filter2(fa, st, HS_P2, p2)
    filter2(fa, st, HS_V, xdot / FLOW_SCALE)
    f0, f1, f2, f3, f4 = st[HS_F], st[HS_F + 2], st[HS_F + 4], st[HS_F + 6], st[HS_F + 8]
    fv = st[HS_V]
    scale = 1.0 / (hp[HP_BNOM] * FLOW_SCALE)
    s0, s1, s2, s3, s4 = st[HS_FC], st[HS_FC + 2], st[HS_FC + 4], st[HS_FC + 6], st[HS_FC + 8]
    d0, d1, d2, d3, d4 = st[HS_FD], st[HS_FD + 2], st[HS_FD + 4], st[HS_FD + 6], st[HS_FD + 8]
    g0, g1, g2, g3, g4 = st[th], st[th + 1], st[th + 2], st[th + 3], st[th + 4]
    # each chamber: RLS on the linear parameters and Gauss-Newton on the curve's, whose regressors are the
    # prediction's sensitivities (each cartridge's flow derivative weighted by its theta)
    if learn and p1 > P_VALID and max(abs(f0), abs(f1), abs(f2), abs(a1 * fv)) > EXCITATION:
        _rls(hp, st, (-f0, f1, -f2, 0.0, 0.0, -a1 * fv, -d0 * g0 + d1 * g1 - d2 * g2, -s0 * g0 + s1 * g1 - s2 * g2),
             v1 * st[HS_P1 + 1] * scale)
    if learn and p2 > P_VALID and max(abs(f2), abs(f3), abs(f4), abs(a2 * fv)) > EXCITATION:
        _rls(hp, st, (0.0, 0.0, f2, f3, -f4, a2 * fv, d2 * g2 + d3 * g3 - d4 * g4, s2 * g2 + s3 * g3 - s4 * g4),
             v2 * st[HS_P2 + 1] * scale)
    _project(hp, st)
    shift = st[th + TH_SHIFT]
    for c in range(5):
        row = vr[c * VM_SIZE:(c + 1) * VM_SIZE]
        if shifted:     # the sensitivity through the same lag: d/dd of x+ = x_cmd + a (x - x_cmd)
            a = row[VM_LAG]
            st[HS_XD + c] = opening_command_slope_db(row, volts_i[c], shift) * (1.0 - a) + a * st[HS_XD + c]
        st[HS_X + 2 * c] = opening_lag(row, volts_i[c], st[HS_X + 2 * c], shift)
