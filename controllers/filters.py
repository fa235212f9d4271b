"""The second-order filter every estimate here uses: x'' = w^2 (u - x) - 2 zeta w x' (unit DC gain), its
exact zero-order-hold discretisation at the control period, and one compiled step of it.

Used for the encoder's velocity (controllers.arc_kernel, step 2), the payload estimator's regressors
(docs/arc-derivation.md sec. 2) and the hydraulic estimator's (controllers.hydraulic_estimator). Exact
discretisation keeps it stable at any w dt (explicit Euler diverges past w dt ~ 1).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from boomsim.jit_cache import njit_one


def coefficients(w: float, zeta: float, dt: float) -> np.ndarray:
    """(Ad row-major, Bd) of the filter with corner w [rad/s] and damping zeta over a step dt [s]:
    [x, x']_{k+1} = Ad [x, x']_k + Bd u_k."""
    a = np.array([[0.0, 1.0, 0.0], [-w * w, -2.0 * zeta * w, w * w], [0.0, 0.0, 0.0]])
    e = expm(a * dt)                    # augmented matrix: the last column is Bd
    return np.array([e[0, 0], e[0, 1], e[1, 0], e[1, 1], e[0, 2], e[1, 2]])


# one signature: called with constant offsets, numba would compile one specialisation per offset (10 on the
# paper run, 2.9 s of a cold start, measured with numba's compile events)
@njit_one("void(float64[::1], float64[::1], int64, float64)")
def filter2(fa, st, at, u):
    """One step of the filter with coefficients fa (`coefficients`) on the state st[at], st[at + 1]
    (value, rate), driven by u."""
    x, v = st[at], st[at + 1]
    x, v = fa[0] * x + fa[1] * v + fa[4] * u, fa[2] * x + fa[3] * v + fa[5] * u
    # a state decaying towards 0 (a shut valve's flow) would reach subnormal numbers, and so would the
    # RLS products of such regressors; that arithmetic runs ~100x slower (measured: the controller's cost
    # x4). Flush far above that: 1e-30 is nothing in any unit used here (scaled flows are O(1))
    st[at] = x if abs(x) > 1e-30 else 0.0
    st[at + 1] = v if abs(v) > 1e-30 else 0.0
