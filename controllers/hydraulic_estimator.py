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

Optionally (HP_SHAPE_RATE > 0, `gains.identification_shape_rate`), the shape of the opening curve as well:
one c per cylinder, the same for its five cartridges (one model of valve), in x = s + c (s^2 - s), s the
command past the deadband as a fraction of the stroke (c = 0: the datasheet's linear map; a progressive curve
near the deadband has c > 0). A gain alone cannot describe that curve: it is chased by the operating opening
(on the progressive cartridges of the sweeps the gains ran to both projection bounds). c enters the flows
nonlinearly beside the gains, so it is adapted by a normalised gradient on each equation's a-priori error
with the filtered sensitivities dQ_c/dc (the model flow at "opening" s^2 - s, through H), projected into
[0, SHAPE_MAX].

A chamber below P_VALID (it may hold vapour, eq. 2 fails) contributes nothing, and so does a chamber whose
regressor carries no flow above EXCITATION (1.5 % of a cartridge's rated flow; 3 % already cost valve 4's
gain on the paper cycle, 1.09 -> 1.03 for a true 1.15): holding, the flows are leakage and cartridges just past their deadband, which the datasheet model does
not describe, and without forgetting the RLS would let those samples outweigh the motion's (measured: beta
703 -> 485 MPa over a 600 s hold, true 750). The estimate is projected after each update: beta into its
bounds, each g_c into [G_MIN, G_MAX].
"""

from __future__ import annotations

from numba import njit

from controllers.valve_model import VM_SIZE, model_flow, opening_lag, shaped_opening
from controllers.filters import filter2

N_THETA = 6
P_VALID = 2.0e5                  # Pa abs: below this a chamber may hold air or vapour
FLOW_SCALE = 1.0e-4              # m^3/s: regressors are scaled by this (theta then is O(1))
G_MIN, G_MAX = 0.5, 1.5          # projection of the flow-gain ratios
G_PRIOR = 0.04                   # prior variance of each gain ratio (sd 0.2: cartridge tolerances ~10 %)
EXCITATION = 0.05                # scaled flow (5e-6 m^3/s) below which a chamber's sample is not used

SHAPE_MAX = 0.8                  # projection of the opening curve's shape c (0: the datasheet's linear map)

# ---- parameter block (per joint)
(HP_BNOM, HP_BMIN, HP_BMAX, HP_NOISE, HP_P0, HP_SHAPE_RATE) = range(6)
HP_FIL = 6                       # H: controllers.filters.coefficients
HP_VROWS = HP_FIL + 6            # five nominal cartridge rows (controllers.valve_model, VM_* layout)
HP_SIZE = HP_VROWS + 5 * VM_SIZE
# ---- state block (per joint)
HS_P1, HS_P2 = 0, 2              # filtered pressures (value, rate)
HS_F = 4                         # filtered modelled flows of cartridges 1..5 (value, rate) x 5
HS_V = HS_F + 10                 # filtered piston velocity (value, rate)
HS_X = HS_V + 2                  # poppet observer (command fraction s, unused) x 5
HS_TH = HS_X + 10                # theta / beta_nom: [beta g_1..g_5, beta]
HS_P = HS_TH + N_THETA           # covariance, row-major
HS_C = HS_P + N_THETA * N_THETA  # the opening curve's shape c: x = s + c (s^2 - s)
HS_FC = HS_C + 1                 # filtered flow sensitivities dQ_c/dc of cartridges 1..5 (value, rate) x 5
HS_SIZE = HS_FC + 10


@njit(cache=True)
def reset(hp, st, p1, p2):
    """Start: filters at rest at the measured pressures, valves shut, theta nominal. The covariance is the
    prior "beta unknown (variance P0), each gain near 1 (variance G_PRIOR)": P0 1 1^T + G_PRIOR diag(1,..,1,0)
    in theta = beta [g, 1]. The common part moves every beta g_c with beta, so a cartridge that has not
    carried flow yet keeps g_c = 1 while beta is learnt (with P0 I alone its g_c drifted as 1 / beta_hat)."""
    st[:] = 0.0
    st[HS_P1], st[HS_P2] = p1, p2
    for c in range(N_THETA):
        st[HS_TH + c] = 1.0
    for j in range(N_THETA):
        for k in range(N_THETA):
            st[HS_P + j * N_THETA + k] = hp[HP_P0] + (G_PRIOR if (j == k and j < 5) else 0.0)


@njit(cache=True)
def shape_hat(st):
    """Estimated shape c of the cartridges' opening curve, x = s + c (s^2 - s) (s: the command past the
    deadband as a fraction of the stroke; 0: linear, the datasheet's)."""
    return st[HS_C]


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
    """One recursive-least-squares update of theta with regressor phi and measurement y (both scaled).
    Written with tuples and loops: it runs twice per joint per control sample and must not allocate."""
    pphi = (_p_row_dot(st, 0, phi), _p_row_dot(st, 1, phi), _p_row_dot(st, 2, phi),
            _p_row_dot(st, 3, phi), _p_row_dot(st, 4, phi), _p_row_dot(st, 5, phi))
    denom = hp[HP_NOISE]
    err = y
    for j in range(N_THETA):
        denom += phi[j] * pphi[j]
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
def _shape_step(hp, st, phi, sens, y):
    """One normalised-gradient step of the shape c on the a-priori error of the equation (phi, y), whose
    sensitivity to c is theta . sens (sens: the regressor with each cartridge's flow replaced by dQ_c/dc)."""
    err, psi = y, 0.0
    for j in range(N_THETA):
        err -= phi[j] * st[HS_TH + j]
        psi += sens[j] * st[HS_TH + j]
    st[HS_C] += hp[HP_SHAPE_RATE] * err * psi / (1.0 + psi * psi)


@njit(cache=True)
def _project(hp, st):
    b = min(max(st[HS_TH + 5], hp[HP_BMIN] / hp[HP_BNOM]), hp[HP_BMAX] / hp[HP_BNOM])
    for c in range(5):
        g = min(max(st[HS_TH + c] / st[HS_TH + 5], G_MIN), G_MAX) if st[HS_TH + 5] > 0.0 else 1.0
        st[HS_TH + c] = g * b
    st[HS_TH + 5] = b


@njit(cache=True)
def step(hp, st, volts_i, p1, p2, ps, pt, v1, v2, a1, a2, xdot, learn=True):
    """One control sample: modelled flows from the observer, filters, two RLS updates (head, rod; only with
    `learn`), projection, then the observer advanced over the next period with the commands volts_i just set."""
    vr = hp[HP_VROWS:HP_VROWS + 5 * VM_SIZE]
    fa = hp[HP_FIL:HP_FIL + 6]
    drops = (p1 - pt, ps - p1, p1 - p2, ps - p2, p2 - pt)          # Fig. 1: each cartridge's port drop
    shaped = hp[HP_SHAPE_RATE] > 0.0                                # else c stays 0 and needs no sensitivities
    for c in range(5):
        row = vr[c * VM_SIZE:(c + 1) * VM_SIZE]
        sc = st[HS_X + 2 * c]
        q = model_flow(row, shaped_opening(sc, st[HS_C]), drops[c])
        filter2(fa, st, HS_F + 2 * c, q / FLOW_SCALE)
        if shaped:
            filter2(fa, st, HS_FC + 2 * c, model_flow(row, sc * sc - sc, drops[c]) / FLOW_SCALE)
    filter2(fa, st, HS_P1, p1)
    filter2(fa, st, HS_P2, p2)
    filter2(fa, st, HS_V, xdot / FLOW_SCALE)
    f0, f1, f2, f3, f4 = st[HS_F], st[HS_F + 2], st[HS_F + 4], st[HS_F + 6], st[HS_F + 8]
    fv = st[HS_V]
    scale = 1.0 / (hp[HP_BNOM] * FLOW_SCALE)
    s0, s1, s2, s3, s4 = st[HS_FC], st[HS_FC + 2], st[HS_FC + 4], st[HS_FC + 6], st[HS_FC + 8]
    # each chamber: the shape by normalised gradient on the a-priori error (if learnt), then the gains by RLS
    if learn and p1 > P_VALID and max(abs(f0), abs(f1), abs(f2), abs(a1 * fv)) > EXCITATION:
        phi, y = (-f0, f1, -f2, 0.0, 0.0, -a1 * fv), v1 * st[HS_P1 + 1] * scale
        if shaped:
            _shape_step(hp, st, phi, (-s0, s1, -s2, 0.0, 0.0, 0.0), y)
        _rls(hp, st, phi, y)
    if learn and p2 > P_VALID and max(abs(f2), abs(f3), abs(f4), abs(a2 * fv)) > EXCITATION:
        phi, y = (0.0, 0.0, f2, f3, -f4, a2 * fv), v2 * st[HS_P2 + 1] * scale
        if shaped:
            _shape_step(hp, st, phi, (0.0, 0.0, s2, s3, -s4, 0.0), y)
        _rls(hp, st, phi, y)
    st[HS_C] = min(max(st[HS_C], 0.0), SHAPE_MAX)
    _project(hp, st)
    for c in range(5):
        row = vr[c * VM_SIZE:(c + 1) * VM_SIZE]
        st[HS_X + 2 * c] = opening_lag(row, volts_i[c], st[HS_X + 2 * c])
