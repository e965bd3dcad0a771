"""Proved lower bounds of the u-NMPC value V_N(x0) (14)-(16) of the paper's model (1)-(3), by
Lagrangian duality: with them a state is proved to lie **outside** a certified set {V_N <= c}
(the plan of a solve proves it inside: :mod:`thrust_nmpc.analysis.covering`).  numpy only.

**The bound.**  Write (1) as x_{k+1} = A x_k + B a_ψ(u_k) (3).  For any multipliers
λ_1, ..., λ_{N−1} ∈ ℝ⁶ (λ_N = 0), weak duality gives V_N(x0) >= D(λ) with

    D(λ) = x0ᵀQx0 + λ_1ᵀA x0 + Σ_{k=1}^{N−1} min_x [xᵀQx + c_kᵀx] + Σ_{k=1}^{N−1} σ(Bᵀλ_k),
    c_k = Aᵀλ_{k+1} − λ_k,   min_x [xᵀQx + cᵀx] = −¼ cᵀQ⁻¹c,
    σ(w) = min_{u ∈ U} [(u − u_e)ᵀR(u − u_e) + wᵀ a_ψ(u)]

(the Lagrangian of (14)-(16) minimised over free x_1..x_{N−1} and u_0..u_{N−2} ∈ U; x_N does not
enter the cost and the last input's minimum is 0, at u_e).  Each σ(w) is bounded from below, with
no grid, by the larger of two bounds (:func:`stage_lower_bound`):

* **without R** (R ⪰ 0): σ(w) >= σ_0(w) = min_{u ∈ U} wᵀa_ψ(u), in closed form: with
  w' = (w_x cψ + w_y sψ, −w_x sψ + w_y cψ), wᵀa_ψ(u) = T s(φ, θ) − g w_z,
  s = cφ (w'_x sθ + w_z cθ) − w'_y sφ; cφ > 0 on U, so the minimum over θ comes first
  (s_θ = min_{|θ|<=ε_c} w_z cθ + w'_x sθ), then over φ (m = min_{|φ|<=ε_c} s_θ cφ − w'_y sφ), and
  σ_0 = −g w_z + T_limit min(0, m); each minimum of A cos t + B sin t over |t| <= ε_c is
  −√(A² + B²) when A < 0 and |atan(B/A)| <= ε_c, else A cos ε_c − |B| sin ε_c (:func:`support_min`);
* **with R**, by Taylor's theorem at any ū ∈ U on a box B ⊂ U: if ∇²f ⪰ μI on B, where
  f(u) = (u − u_e)ᵀR(u − u_e) + wᵀa_ψ(u), then min_B f >= f(ū) + min_{u ∈ B} [∇f(ū)ᵀ(u − ū) +
  ½μ‖u − ū‖²] (separable over the box: closed form, for μ of either sign).  μ is a Gershgorin
  bound of the interval Hessian of f over B (interval arithmetic on the closed-form second
  derivatives of wᵀa_ψ, :func:`_hessian_intervals`).  B is the slab of thrusts |T − T̄| <= ρ (all
  angles), ρ chosen so that on U ∖ B, f >= σ_0(w) + λmin(R)(T − g)² >= f(ū); so
  σ(w) >= min(Taylor bound on B, σ_0(w) + λmin(R) d²), d the least |T − g| on U ∖ B.  Tight where
  μ > 0 and ū minimises f (the inputs of an unsaturated stage: there ‖w‖ is small and 2R
  dominates the curvature of wᵀa_ψ).

The multipliers are the costates of a plan (λ_k = 2Qx_k + Aᵀλ_{k+1}: the Lagrangian's stationarity
in x_k, which R does not enter) and ū_k its inputs; at a KKT point of (14)-(16) whose inputs
minimise each stage's f (the minimum principle) D(λ) equals the plan's value.  Any plan gives a
valid bound; a good one a tight bound (0.3 % below V_5 at Section VI's x0).  Rounding: D is
evaluated in float64 and the bound returned is D − ``allowance``, allowance =
1e-12·cond(Q)·Σ|terms| — far above the rounding of the few dozen operations of each term (each
~1e-16 relative), so the returned value is a proved lower bound of V_N(x0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..checks import integer, vector
from ..errors import ParameterError
from ..model.dynamics import input_matrix, simulate, state_matrix
from ..model.local_controller import FeedbackGains
from ..model.vehicle import Vehicle

__all__ = ["ValueLowerBound", "support_min", "stage_lower_bound", "value_lower_bound"]


def _interval_min(A, B, eps: float):
    """(min, argmin) of A cos t + B sin t over |t| <= eps < π/2, vectorised (module doc)."""
    A, B = np.asarray(A, float), np.asarray(B, float)
    ends = A * math.cos(eps) - np.abs(B) * math.sin(eps)
    t_end = np.where(B > 0, -eps, eps)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_in = np.arctan(B / A)
    inner = (A < 0) & (np.abs(t_in) <= eps)
    return np.where(inner, -np.hypot(A, B), ends), np.where(inner, t_in, t_end)


def _rotated(w, psi: float):
    c, s = math.cos(psi), math.sin(psi)
    return w[..., 0] * c + w[..., 1] * s, -w[..., 0] * s + w[..., 1] * c, w[..., 2]


def support_min(w, psi: float, vehicle: Vehicle):
    """σ_0(w) = min_{u ∈ U} wᵀ a_ψ(u) (3)-(4) and a minimising u, vectorised over w (..., 3)."""
    wx, wy, wz = _rotated(np.asarray(w, float), psi)
    eps = vehicle.eps_c
    s_min, theta = _interval_min(wz, wx, eps)
    m, phi = _interval_min(s_min, -wy, eps)
    T = np.where(m < 0, vehicle.T_limit, 0.0)
    return -vehicle.g * wz + T * np.minimum(m, 0.0), np.stack([T, phi, theta], -1)


def _imul(a, b):
    """Interval product of (lo, hi) pairs (arrays)."""
    c = np.stack([a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]])
    return c.min(0), c.max(0)


def _iadd(a, b):
    return a[0] + b[0], a[1] + b[1]


def _ineg(a):
    return -a[1], -a[0]


def _isin(lo, hi):
    """sin over [lo, hi] ⊂ [−π/2, π/2] (monotone)."""
    return np.sin(lo), np.sin(hi)


def _icos(lo, hi):
    """cos over [lo, hi] ⊂ [−π/2, π/2]."""
    c1, c2 = np.cos(lo), np.cos(hi)
    return np.minimum(c1, c2), np.where((lo <= 0) & (hi >= 0), 1.0, np.maximum(c1, c2))


def _hessian_intervals(w, box, psi: float):
    """Entrywise intervals (lo, hi) (k, 3, 3) of ∇²_u (wᵀa_ψ(u)) over the boxes ``box`` =
    (T, φ, θ) intervals, each (lo, hi) arrays (k,), by interval arithmetic on
    wᵀa_ψ = T s − g w_z:  ∂²/∂T² = 0, ∂²/∂T∂φ = s_φ = −sφ p − w'_y cφ, ∂²/∂T∂θ = cφ p',
    ∂²/∂φ² = −T s, ∂²/∂φ∂θ = −T sφ p', ∂²/∂θ² = −T cφ p, with p = w'_x sθ + w_z cθ,
    p' = w'_x cθ − w_z sθ, s = cφ p − w'_y sφ; widened by a relative 1e-12 (rounding)."""
    wx, wy, wz = _rotated(w, psi)
    (T0, T1), (f0, f1), (t0, t1) = box
    sf, cf, st, ct = _isin(f0, f1), _icos(f0, f1), _isin(t0, t1), _icos(t0, t1)
    T = (T0, T1)
    sc = lambda c, iv: (np.minimum(c * iv[0], c * iv[1]), np.maximum(c * iv[0], c * iv[1]))  # noqa: E731
    p = _iadd(sc(wx, st), sc(wz, ct))
    dp = _iadd(sc(wx, ct), _ineg(sc(wz, st)))
    s_ = _iadd(_imul(cf, p), _ineg(sc(wy, sf)))
    H = {(0, 0): (np.zeros_like(T0), np.zeros_like(T0)),
         (0, 1): _iadd(_ineg(_imul(sf, p)), _ineg(sc(wy, cf))),
         (0, 2): _imul(cf, dp),
         (1, 1): _ineg(_imul(T, s_)),
         (1, 2): _ineg(_imul(T, _imul(sf, dp))),
         (2, 2): _ineg(_imul(T, _imul(cf, p)))}
    k = len(T0)
    lo, hi = np.empty((k, 3, 3)), np.empty((k, 3, 3))
    for (i, j), (a, b) in H.items():
        pad = 1e-12 * (np.abs(a) + np.abs(b)) + 1e-300
        lo[:, i, j] = lo[:, j, i] = a - pad
        hi[:, i, j] = hi[:, j, i] = b + pad
    return lo, hi


def _gershgorin_min(lo, hi):
    """A lower bound of λmin over every symmetric matrix with entries in [lo, hi] (k, 3, 3)."""
    off = np.maximum(np.abs(lo), np.abs(hi))
    idx = np.arange(lo.shape[1])
    off[:, idx, idx] = 0.0
    return (lo[:, idx, idx] - off.sum(axis=2)).min(axis=1)


def _box_quadratic_min(grad, mu, dlo, dhi):
    """min over d ∈ [dlo, dhi] of gradᵀd + ½ μ ‖d‖² (separable; μ per row, any sign)."""
    M = mu[:, None]
    q = lambda d: grad * d + 0.5 * M * d * d           # noqa: E731
    best = np.minimum(q(dlo), q(dhi))
    with np.errstate(divide="ignore", invalid="ignore"):
        d_in = np.clip(-grad / M, dlo, dhi)
    best = np.where(M > 0, np.minimum(best, q(d_in)), best)
    return best.sum(axis=1)


def _stage_f(u, w, R, vehicle: Vehicle, psi: float):
    """f(u) = (u − u_e)ᵀR(u − u_e) + wᵀa_ψ(u) and ∇f(u), vectorised over stages (rows)."""
    wx, wy, wz = _rotated(w, psi)
    T, ph, th = u[:, 0], u[:, 1], u[:, 2]
    p = wx * np.sin(th) + wz * np.cos(th)
    dp = wx * np.cos(th) - wz * np.sin(th)
    s = np.cos(ph) * p - wy * np.sin(ph)
    s_phi = -np.sin(ph) * p - wy * np.cos(ph)
    s_th = np.cos(ph) * dp
    du = u - vehicle.u_e
    f = np.einsum("ki,ij,kj->k", du, R, du) + T * s - vehicle.g * wz
    grad = 2 * du @ R.T + np.stack([s, T * s_phi, T * s_th], -1)
    return f, grad


def stage_lower_bound(w, u_bar, R, vehicle: Vehicle, psi: float = 0.0) -> np.ndarray:
    """Proved lower bounds of σ(w) = min_{u ∈ U} (u − u_e)ᵀR(u − u_e) + wᵀa_ψ(u) for rows of ``w``
    (k, 3), the Taylor bound taken at ``u_bar`` (k, 3) (projected onto U): the larger of the two
    bounds of the module doc, the Taylor bound on a thrust slab B = {|T − T̄| <= ρ} ∩ U (all of
    the angles), with σ_0(w) + λmin(R) d² bounding f on U ∖ B (d >= ρ − |T̄ − g|: the distance of
    the thrust from g there)."""
    w = np.atleast_2d(np.asarray(w, float))
    lo, hi = vehicle.u_lower, vehicle.u_upper
    ub = np.clip(np.atleast_2d(np.asarray(u_bar, float)), lo, hi)
    s0, _ = support_min(w, psi, vehicle)
    r_min = float(np.linalg.eigvalsh(0.5 * (R + R.T))[0])
    if not r_min > 0:
        return s0
    f, grad = _stage_f(ub, w, R, vehicle, psi)
    g = vehicle.g
    # slab half-width: outside it, f >= σ_0 + r_min (ρ − |T̄ − g|)² >= f(ū)
    need = np.sqrt(np.maximum(f - s0, 0.0) / r_min) * (1 + 1e-9) + 1e-12
    rho = need + np.abs(ub[:, 0] - g)
    T_lo, T_hi = np.maximum(lo[0], ub[:, 0] - rho), np.minimum(hi[0], ub[:, 0] + rho)
    k = len(w)
    box = ((T_lo, T_hi), (np.full(k, lo[1]), np.full(k, hi[1])), (np.full(k, lo[2]), np.full(k, hi[2])))
    Hlo, Hhi = _hessian_intervals(w, box, psi)
    Rm = 0.5 * (R + R.T)
    mu = _gershgorin_min(Hlo + 2 * Rm, Hhi + 2 * Rm)
    dlo = np.stack([T_lo, box[1][0], box[2][0]], -1) - ub
    dhi = np.stack([T_hi, box[1][1], box[2][1]], -1) - ub
    inside = f + _box_quadratic_min(grad, mu, dlo, dhi)
    outside_exists = (T_lo > lo[0]) | (T_hi < hi[0])
    d_out = np.where(outside_exists, rho - np.abs(ub[:, 0] - g), np.inf)
    outside = s0 + r_min * np.maximum(d_out, 0.0) ** 2
    return np.maximum(s0, np.minimum(inside, outside))


@dataclass(frozen=True, eq=False)
class ValueLowerBound:
    """A proved V_N(x0) >= ``value`` (module doc): ``dual`` = D(λ) as evaluated, ``allowance`` the
    rounding allowance subtracted, ``multipliers`` λ_1..λ_{N−1} (N−1, 6)."""

    value: float
    N: int
    dual: float
    allowance: float
    multipliers: np.ndarray

    def to_dict(self) -> dict:
        return {"lower_bound": self.value, "N": self.N, "dual_value": self.dual, "allowance": self.allowance}


def value_lower_bound(x0, N: int, Q, R, vehicle: Vehicle, psi: float = 0.0, plan_u=None,
                      gains: FeedbackGains | None = None) -> ValueLowerBound:
    """A proved lower bound of V_N(x0) of (14)-(16) on model (1)-(3) at yaw ψ (module doc), from
    the multipliers and inputs of the plan ``plan_u`` (N, 3) — e.g. the inputs of a u-NMPC solve;
    without one, the rollout of u_loc with ``gains`` (projected onto U) is the plan."""
    x0 = vector("x0", x0, (6,))
    N = integer("N", N, low=1)
    Q = vector("Q", Q, (6, 6))
    R = vector("R", R, (3, 3))
    Q, R = 0.5 * (Q + Q.T), 0.5 * (R + R.T)
    if not np.all(np.linalg.eigvalsh(Q) > 0):
        raise ParameterError("Q must be positive definite")
    if not np.all(np.linalg.eigvalsh(R) >= 0):
        raise ParameterError("R must be positive semi-definite")
    first = float(x0 @ Q @ x0)
    if N == 1:                                  # V_1(x0) = x0ᵀQx0 (u = u_e ∈ U)
        return ValueLowerBound(first * (1 - 1e-15), 1, first, first * 1e-15, np.zeros((0, 6)))
    if plan_u is None:
        if gains is None:
            raise ParameterError("value_lower_bound needs plan_u (N, 3) or the gains of u_loc for a plan")
        from ..model.local_controller import u_loc
        x, U = x0, []
        for _ in range(N):
            u = vehicle.saturate(u_loc(x, gains, psi, vehicle))
            U.append(u)
            x = simulate(x, u[None], psi, vehicle)[-1]
        plan_u = np.array(U)
    U = vehicle.saturate(vector("plan_u", plan_u))
    if U.ndim != 2 or U.shape[1] != 3 or U.shape[0] < N:
        raise ParameterError(f"plan_u has shape {U.shape}; expected ({N}, 3)")
    A, B = state_matrix(vehicle.dt), input_matrix(vehicle.dt)
    X = simulate(x0, U[:N], psi, vehicle)
    lam = np.zeros((N - 1, 6))
    nxt = np.zeros(6)
    for k in range(N - 1, 0, -1):               # costates: λ_k = 2Q x_k + Aᵀ λ_{k+1}
        nxt = 2 * Q @ X[k] + A.T @ nxt
        lam[k - 1] = nxt
    nxt_lam = np.vstack([lam[1:], np.zeros((1, 6))])
    C = nxt_lam @ A - lam
    quad = -0.25 * np.einsum("ki,ki->k", C, np.linalg.solve(Q, C.T).T)
    sig = stage_lower_bound(lam @ B, U[:N - 1], R, vehicle, psi)
    lin = float(lam[0] @ (A @ x0))
    D = first + lin + float(quad.sum()) + float(sig.sum())
    mag = abs(first) + abs(lin) + float(np.abs(quad).sum()) + float(np.abs(sig).sum())
    allowance = 1e-12 * float(np.linalg.cond(Q)) * mag
    if D - allowance < first * (1 - 1e-12):          # λ = 0 gives D = x0ᵀQx0: never return less
        return ValueLowerBound(first * (1 - 1e-12), N, first, first * 1e-12, np.zeros_like(lam))
    return ValueLowerBound(D - allowance, N, D, allowance, lam)
