"""Per-axis closed forms of Section V: with equal gains on the three axes ((52)-(53)) and M of
the block form (55), every 6×6 matrix of Sections III-IV is a 2×2 block ⊗ I3.  Written once here,
used by the grid search (:mod:`.tuning`) and the optimiser (:mod:`.optimize`); tested against the
general 6×6 code of :mod:`.design`.

* A_cl (54) = [[a1, a2], [a3, a4]] ⊗ I3:  a1 = 1 + Δt²k1/2,  a2 = Δt(1 + Δt k2/2),  a3 = Δt k1,
  a4 = 1 + Δt k2  (:func:`acl_coefficients`, :func:`acl_block`);
* P (57) = [[p1, p3], [p3, p2]] ⊗ I3 from the 3×3 linear system (58).  As printed, (58)
  multiplies its matrix by [p1, p2, p3]ᵀ, but the columns of that matrix are ordered
  (p1, p3, p2); :func:`lyapunov_closed_form` uses the consistent ordering (docs/reproduction.md);
* λmin/max of a symmetric 2×2 block (59) (:func:`eig_2x2`);
* r̄ (61), the x/y-axis block of Q* (40) (:func:`q_star_block`) and its λmax (60), the bounds (62)
  on γ1 and γ1* (63);
* for the exact X_f level of :mod:`.terminal_set` with equal gains, the binding virtual input
  U_z* = min(g sin ε_c, T_limit − g) (:func:`exact_uz`).
"""

from __future__ import annotations

import math

import numpy as np


def acl_coefficients(k1, k2, dt: float):
    """(a1, a2, a3, a4) of A_cl (54)."""
    k1, k2 = np.asarray(k1, float), np.asarray(k2, float)
    return 1 + dt**2 / 2 * k1, dt * (1 + dt / 2 * k2), dt * k1, 1 + dt * k2


def gains_admissible(k1, k2, dt: float) -> np.ndarray:
    """Mask of (26): −2/Δt < k2 < (Δt/2) k1 < 0."""
    k1, k2 = np.asarray(k1, float), np.asarray(k2, float)
    return (-2 / dt < k2) & (k2 < dt / 2 * k1) & (k1 < 0)


def lyapunov_closed_form(k1, k2, m2, m3, m1=1.0, dt: float = 0.1):
    """(p1, p2, p3) of (57) solving A_clᵀPA_cl = P − M (32) per axis, by (58) with its columns
    in the order (p1, p3, p2) (the printed vector [p1, p2, p3] is a typo).  Vectorised; the
    3×3 matrix of (58) depends on (k1, k2) only, so it is inverted once per gain pair."""
    a1, a2, a3, a4 = acl_coefficients(k1, k2, dt)
    # unknowns ordered (p1, p3, p2), rows = equations for m1, m2, m3  -- (58)
    G = np.stack([
        np.stack(np.broadcast_arrays(1 - a1**2, -2 * a1 * a3, -(a3**2)), -1),
        np.stack(np.broadcast_arrays(-(a2**2), -2 * a2 * a4, 1 - a4**2), -1),
        np.stack(np.broadcast_arrays(-a1 * a2, 1 - a1 * a4 - a2 * a3, -a3 * a4), -1),
    ], -2)
    Gi = np.linalg.inv(G)
    m1, m2, m3 = (np.asarray(v, float) for v in (m1, m2, m3))
    p1 = Gi[..., 0, 0] * m1 + Gi[..., 0, 1] * m2 + Gi[..., 0, 2] * m3
    p3 = Gi[..., 1, 0] * m1 + Gi[..., 1, 1] * m2 + Gi[..., 1, 2] * m3
    p2 = Gi[..., 2, 0] * m1 + Gi[..., 2, 1] * m2 + Gi[..., 2, 2] * m3
    return p1, p2, p3


def eig_2x2(p1, p2, p3):
    """(λmin, λmax) of [[p1, p3], [p3, p2]]: (59)."""
    root = np.sqrt((p1 - p2) ** 2 + 4 * p3**2)
    return 0.5 * (p1 + p2 - root), 0.5 * (p1 + p2 + root)


def r_bar(lam_max_R: float, U_z: float, g: float) -> float:
    """r̄ of (61): λmax(R)(1 + 2/(g − U_z)²)."""
    return lam_max_R * (1 + 2 / (g - U_z) ** 2)


def lambda_max_q_star(q1, q2, k1, k2, rbar):
    """λmax(Q*) of (60) (the x and y axes, which carry Γ, dominate the z axis)."""
    k1, k2 = np.asarray(k1, float), np.asarray(k2, float)
    return 0.5 * (q1 + q2 + rbar * (k1**2 + k2**2)
                  + np.sqrt((q1 - q2 + rbar * (k1**2 - k2**2)) ** 2 + 4 * rbar**2 * k1**2 * k2**2))


def gamma1_bounds(q1, q2, k1, k2, rbar):
    """Lower and upper bounds (62) on γ1.  The inequality printed under (60) bounds the square
    root of (60), not λmax(Q*) itself (docs/reproduction.md)."""
    k1, k2 = np.asarray(k1, float), np.asarray(k2, float)
    qmin = np.minimum(q1, q2)
    lo = (q1 + q2 + rbar * (k1 + k2) ** 2) / (2 * qmin)
    up = (q1 + q2 + rbar * (k1**2 + k2**2) + np.sqrt(2 * (q1 - q2) ** 2 + 2 * rbar**2 * (k1**4 + k2**4))) / (2 * qmin)
    return lo, up


def gamma1_star(q, k1, k2, rbar):
    """γ1* of (63), q1 = q2 = q: 1 + r̄(k1² + k2²)/q."""
    return 1 + rbar * (np.asarray(k1, float) ** 2 + np.asarray(k2, float) ** 2) / q


def acl_block(k1: float, k2: float, dt: float) -> np.ndarray:
    """The 2×2 axis block [[a1, a2], [a3, a4]] of A_cl (54)."""
    a1, a2, a3, a4 = (float(v) for v in acl_coefficients(k1, k2, dt))
    return np.array([[a1, a2], [a3, a4]])


def q_star_block(k1: float, k2: float, q: float, rbar: float) -> np.ndarray:
    """The x/y-axis 2×2 block of Q* (40) for Q = q I6: q I2 + r̄ [k1, k2]ᵀ[k1, k2] (its λmax is (60))."""
    k = np.array([k1, k2], float)
    return q * np.eye(2) + rbar * np.outer(k, k)


def exact_uz(g: float, eps_c: float, T_limit: float) -> float:
    """max |u_z| over the largest admissible X_f with equal gains: the virtual input where the angle
    cone (g sin ε_c) or the thrust ball (T_limit − g) is reached first."""
    return min(g * math.sin(eps_c), T_limit - g)
