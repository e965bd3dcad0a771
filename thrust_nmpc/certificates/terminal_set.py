"""Beyond (34): the largest terminal level δ* for which u_loc (22) stays in U (4) on
X_f = {xᵀPx <= δ} (33) for every yaw ψ, proved; and the U_z that Γ (31) must use on a given X_f.
Used by the horizon certificates (``delta_rule="exact"``).

**The condition.**  With v = Kx (23) and w = v + g e_z the thrust vector: for every ψ,
|θ_loc| <= ε_c and |φ_loc| <= ε_c both reduce to the cone C = {‖(w_x, w_y)‖ <= t w_z}, t = tan ε_c
(θ_loc = atan(w'_x / w_z), sin φ_loc = w'_y / ‖w‖ with w' = w rotated by ψ, and max_ψ |w'_x| =
max_ψ |w'_y| = ‖(w_x, w_y)‖), and T_loc <= T_limit to the ball B = {‖w‖ <= T_limit}; T_loc >= 0
always.  The image of X_f under K is the ellipsoid {vᵀW⁻¹v <= δ}, W = K P⁻¹ Kᵀ, so (E ⊂ S for a
convex S with 0 in its interior iff δ <= min_{∂S} vᵀW⁻¹v)

    δ* = min(δ_C, δ_B),   δ_C = min_{v ∈ ∂C} vᵀW⁻¹v,   δ_B = min_{‖v + g e_z‖ = T_limit} vᵀW⁻¹v.

**The proof** (:func:`admissible_level`).  Both minima are trust-region problems, whose Lagrangian
dual bounds are explicit:

* C is the intersection of the half-spaces {n_cᵀv <= t g}, n_c = (c_1, c_2, −t), over the unit
  vectors c ∈ ℝ², and the largest value of n_cᵀv on the image of X_f is √(δ n_cᵀWn_c) (support
  function).  Hence δ_C = t²g² / F*, F* = max_{‖c‖=1} q(c), q(c) = cᵀA c + 2bᵀc + e with
  A = W_xy (2×2), b = −t (W_xz, W_yz), e = t² W_zz.  For every λ with λI − A ≻ 0 and ‖c‖ = 1,
  q(c) = q(c) − λ(cᵀc − 1) <= max_c [−cᵀ(λI − A)c + 2bᵀc] + e + λ, so

      F* <= F̄(λ) = e + λ + bᵀ(λI − A)⁻¹b   and   δ_C >= t²g² / F̄(λ).

* For every λ with W⁻¹ + λI ≻ 0, adding λ(‖w‖² − T_limit²) = 0 on the sphere (w = v + g e_z,
  c_0 = −g e_z, H = W⁻¹, h = H c_0):

      δ_B >= min_w [(w + c_0)ᵀH(w + c_0) + λ(wᵀw − T_limit²)] = c_0ᵀHc_0 − hᵀ(H + λI)⁻¹h − λT_limit².

Strong duality holds for trust-region problems, so the best λ (found in floating point by a 1-D
search; any λ gives a valid bound) makes both bounds tight.  The bounds themselves are evaluated in
**exact rational arithmetic** (:class:`fractions.Fraction`) from the stored floating-point P, K, g
and T_limit (exact binary numbers): W = K P⁻¹ Kᵀ by exact elimination (whose pivots also prove
P ≻ 0), the definiteness of λI − A and of H + λI by exact leading principal minors, the bound
itself exactly; t is replaced by a lower bound t_lo <= tan ε_c (math.tan, rounded two ulps down:
a narrower cone, contained in the true one), and the final quotient is rounded down to a float.
So ``AdmissibleLevel.delta`` is a proved lower bound of δ*: every x with xᵀPx <= delta has
u_loc(x) ∈ U for every ψ, with no sampling or grid involved.  Its gap to δ* is bounded by
``upper`` (the primal value t²g²/q(c) at the maximising c, and the thrust value at the minimising
sphere point, in floating point: an estimate, not a proof), typically 1e-15 relative.

**The former rule**, a 1441-point azimuth grid refined by a bounded scalar minimiser (and a 361²
grid refined by Nelder-Mead on the sphere), is :func:`gridded_admissible_delta`: an accurate
estimate that is not a proof; :func:`admissible_level` reports it next to the proved level.

For equal gains on the three axes, W = w I3 and the closed form is δ* = min(g sin ε_c,
T_limit − g)² / w (:func:`~thrust_nmpc.certificates.axis.exact_uz`, used by the optimiser)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from ..errors import CertificateError
from ..model.local_controller import FeedbackGains
from ..model.vehicle import Vehicle

__all__ = ["AdmissibleLevel", "admissible_level", "gridded_admissible_delta", "max_abs_uz"]


# ------------------------------------------------------------------ exact rational linear algebra
def _fr(M) -> list:
    """A float array as nested lists of exact Fractions (every float is a binary rational)."""
    a = np.asarray(M, float)
    if a.ndim == 1:
        return [Fraction(float(v)) for v in a]
    return [[Fraction(float(v)) for v in row] for row in a]


def _solve_spd(M: list, B: list) -> list:
    """M⁻¹B for a symmetric M (n×n) and B (n×m), exactly, by Gaussian elimination without pivoting;
    raises :class:`CertificateError` unless every pivot is > 0 (the pivots are the ratios of the
    leading principal minors: all > 0 is Sylvester's criterion, a proof that M ≻ 0)."""
    n, m = len(M), len(B[0])
    A = [list(M[i]) + list(B[i]) for i in range(n)]
    for k in range(n):
        piv = A[k][k]
        if not piv > 0:
            raise CertificateError(f"matrix not positive definite in exact arithmetic (pivot {k}: {float(piv):.3g})")
        for i in range(k + 1, n):
            f = A[i][k] / piv
            if f:
                A[i] = [a - f * b for a, b in zip(A[i], A[k])]
    X = [[Fraction(0)] * m for _ in range(n)]
    for i in range(n - 1, -1, -1):
        for j in range(m):
            s = A[i][n + j] - sum(A[i][k] * X[k][j] for k in range(i + 1, n))
            X[i][j] = s / A[i][i]
    return X


def _is_pd(M: list) -> bool:
    """Exact positive definiteness of a small symmetric rational matrix (Sylvester)."""
    try:
        _solve_spd(M, [[Fraction(0)] for _ in M])
        return True
    except CertificateError:
        return False


def _float_down(x: Fraction) -> float:
    """The largest float <= x."""
    f = float(x)
    return math.nextafter(f, -math.inf) if Fraction(f) > x else f


def _exact_W(P: np.ndarray, K: np.ndarray) -> list:
    """W = K P⁻¹ Kᵀ exactly (P symmetrised exactly; P ≻ 0 proved on the way)."""
    Pf = _fr(P)
    n = len(Pf)
    Ps = [[(Pf[i][j] + Pf[j][i]) / 2 for j in range(n)] for i in range(n)]
    Kf = _fr(K)
    Z = _solve_spd(Ps, [[Kf[j][i] for j in range(len(Kf))] for i in range(n)])      # P⁻¹Kᵀ
    return [[sum(Kf[i][k] * Z[k][j] for k in range(n)) for j in range(len(Kf))] for i in range(len(Kf))]


# ------------------------------------------------------------------ the two trust-region bounds
def _tan_bounds(eps: float) -> tuple[float, float]:
    """(t_lo, t_hi) enclosing tan ε (math.tan is within one ulp; two ulps each way)."""
    t = math.tan(eps)
    lo = math.nextafter(math.nextafter(t, 0.0), 0.0)
    hi = math.nextafter(math.nextafter(t, math.inf), math.inf)
    return lo, hi


def _cone_parts(W: list, t: Fraction) -> tuple[list, list, Fraction]:
    """(A, b, e) of q(c) = cᵀAc + 2bᵀc + e = n_cᵀWn_c, n_c = (c_1, c_2, −t) (module doc)."""
    A = [[W[0][0], W[0][1]], [W[1][0], W[1][1]]]
    b = [-t * W[0][2], -t * W[1][2]]
    return A, b, t * t * W[2][2]


def _cone_lambda(A: np.ndarray, b: np.ndarray) -> float:
    """A λ > λmax(A) near the minimiser of e + λ + bᵀ(λI − A)⁻¹b (floating point; any such λ gives
    a valid bound, this one a tight one)."""
    mu, V = np.linalg.eigh(A)
    beta = V.T @ b
    top = float(mu[-1])
    scale = max(1.0, abs(top), float(np.abs(mu).max()))

    live = beta != 0

    def phi(s):                            # s + Σ β²/(λmax + s − μ) over the terms with β ≠ 0
        return s + float(np.sum(beta[live] ** 2 / (top + s - mu[live])))

    # phi is convex in s > 0; golden-section search on log s over [1e-17, 1e3] × scale
    lo, hi = math.log(1e-17 * scale), math.log(1e3 * scale)
    gr = (math.sqrt(5) - 1) / 2
    a, b_ = lo, hi
    c, d = b_ - gr * (b_ - a), a + gr * (b_ - a)
    fc, fd = phi(math.exp(c)), phi(math.exp(d))
    for _ in range(200):
        if fc <= fd:
            b_, d, fd = d, c, fc
            c = b_ - gr * (b_ - a)
            fc = phi(math.exp(c))
        else:
            a, c, fc = c, d, fd
            d = a + gr * (b_ - a)
            fd = phi(math.exp(d))
    return top + math.exp(0.5 * (a + b_))


def _cone_bound(W: list, t: float) -> tuple[Fraction, Fraction]:
    """(F̄, λ): the proved upper bound F̄(λ) >= max_{‖c‖=1} n_cᵀWn_c, exactly (module doc)."""
    tf = Fraction(t)
    A, b, e = _cone_parts(W, tf)
    An = np.array([[float(v) for v in r] for r in A])
    bn = np.array([float(v) for v in b])
    lam_f = _cone_lambda(An, bn)
    for _ in range(200):
        lam = Fraction(lam_f)
        M = [[lam - A[0][0], -A[0][1]], [-A[1][0], lam - A[1][1]]]
        if _is_pd(M):
            y = _solve_spd(M, [[b[0]], [b[1]]])
            return e + lam + b[0] * y[0][0] + b[1] * y[1][0], lam
        lam_f += max(abs(lam_f), 1e-300) * 1e-15          # λ fell on λmax(A) by rounding: step up
    raise CertificateError("no valid multiplier for the angle-cone bound")   # pragma: no cover


def _ball_lambda(H: np.ndarray, h: np.ndarray, T: float) -> float:
    """The λ > −λmin(H) maximising c_0ᵀHc_0 − hᵀ(H + λI)⁻¹h − λT² (floating point)."""
    eta, V = np.linalg.eigh(H)
    beta = V.T @ h
    hmin = float(eta[0])
    nb = float(np.linalg.norm(beta))

    def slope(lam):                        # derivative: Σ β²/(η + λ)² − T², decreasing in λ
        return float(np.sum(beta**2 / (eta + lam) ** 2)) - T**2

    lo = -hmin
    hi = lo + nb / T * (1 + 1e-12)          # slope(hi) <= 0: Σβ²/(η + λ)² <= ‖β‖²/(λmin + λ)²
    a = lo
    for _ in range(200):                    # bisection on the sign of the slope in (lo, hi]
        mid = 0.5 * (a + hi)
        if mid <= a or mid >= hi:
            break
        a, hi = (mid, hi) if slope(mid) > 0 else (a, mid)
    return hi


def _ball_bound(W: list, g: float, T: float) -> tuple[Fraction, Fraction]:
    """(δ_B lower bound, λ), exactly (module doc)."""
    I3 = [[Fraction(int(i == j)) for j in range(3)] for i in range(3)]
    H = _solve_spd(W, I3)                                           # W⁻¹
    H = [[(H[i][j] + H[j][i]) / 2 for j in range(3)] for i in range(3)]
    gf, Tf = Fraction(g), Fraction(T)
    c0 = [Fraction(0), Fraction(0), -gf]
    h = [sum(H[i][k] * c0[k] for k in range(3)) for i in range(3)]
    c0Hc0 = sum(c0[i] * h[i] for i in range(3))
    lam_f = _ball_lambda(np.array([[float(v) for v in r] for r in H]), np.array([float(v) for v in h]), T)
    for _ in range(200):
        lam = Fraction(lam_f)
        M = [[H[i][j] + (lam if i == j else 0) for j in range(3)] for i in range(3)]
        if _is_pd(M):
            y = _solve_spd(M, [[v] for v in h])
            return c0Hc0 - sum(h[i] * y[i][0] for i in range(3)) - lam * Tf * Tf, lam
        lam_f += max(abs(lam_f), 1e-300) * 1e-15          # H + λI singular by rounding: step up
    raise CertificateError("no valid multiplier for the thrust-ball bound")  # pragma: no cover


def _primal_values(Wn: np.ndarray, g: float, T: float, t: float) -> tuple[float, float]:
    """Floating-point primal values (upper estimates of δ_C and δ_B) at the maximising c and the
    minimising sphere point found from the dual solutions."""
    A, b, e = Wn[:2, :2], -t * Wn[:2, 2], t * t * Wn[2, 2]
    lam = _cone_lambda(A, b)
    try:
        c = np.linalg.solve(lam * np.eye(2) - A, b)
    except np.linalg.LinAlgError:          # pragma: no cover
        c = np.zeros(2)
    if np.linalg.norm(c) < 1e-12 or not np.all(np.isfinite(c)):
        c = np.linalg.eigh(A)[1][:, -1]
    c = c / np.linalg.norm(c)
    a = np.linspace(-np.pi, np.pi, 721)
    C = np.stack([np.cos(a), np.sin(a)], -1)
    q = np.einsum("ni,ij,nj->n", C, A, C) + 2 * C @ b + e
    qc = float(c @ A @ c + 2 * b @ c + e)
    F = max(qc, float(q.max()))
    up_c = t * t * g * g / F
    H = np.linalg.inv(Wn)
    c0 = np.array([0.0, 0.0, -g])
    lamb = _ball_lambda(H, H @ c0, T)
    try:
        w = -np.linalg.solve(H + lamb * np.eye(3), H @ c0)
        w = T * w / np.linalg.norm(w)
        up_b = float((w + c0) @ H @ (w + c0))
    except np.linalg.LinAlgError:          # pragma: no cover
        up_b = math.inf
    for w in (T * np.array([0.0, 0.0, 1.0]), T * np.array([0.0, 0.0, -1.0])):
        up_b = min(up_b, float((w + c0) @ H @ (w + c0)))
    return up_c, up_b


@dataclass(frozen=True, eq=False)
class AdmissibleLevel:
    """The largest level δ* of X_f = {xᵀPx <= δ} on which u_loc ∈ U (4) for every ψ (module doc).

    Attributes
    ----------
    delta : float       proved lower bound of δ* (min of the two below): what certificates use.
    delta_angles, delta_thrust : float   proved lower bounds of δ_C (roll/pitch cone) and δ_B (thrust ball).
    binding : str       "angles" or "thrust": the smaller of the two.
    upper : float       floating-point primal estimate of δ* from above (δ* <= upper up to rounding).
    gridded : float     the former gridded estimate (:func:`gridded_admissible_delta`), NaN if not computed.
    multipliers : (λ_C, λ_B) the dual multipliers of the two bounds (exact rationals, as floats).
    """

    delta: float
    delta_angles: float
    delta_thrust: float
    binding: str
    upper: float
    gridded: float
    multipliers: tuple[float, float]

    @property
    def gap(self) -> float:
        """(upper − delta) / delta: how far the proof can be from δ* (floating-point estimate)."""
        return (self.upper - self.delta) / self.delta

    @property
    def grid_gap(self) -> float:
        """(gridded − delta) / delta: what the proof costs against the gridded estimate."""
        return (self.gridded - self.delta) / self.delta

    def to_dict(self) -> dict:
        return {"delta_proved": self.delta, "delta_angles": self.delta_angles, "delta_thrust": self.delta_thrust,
                "binding": self.binding, "delta_upper_estimate": self.upper, "delta_gridded": self.gridded,
                "gap_to_upper": self.gap, "gap_to_gridded": self.grid_gap if math.isfinite(self.gridded) else None}


def admissible_level(P: np.ndarray, gains: FeedbackGains, vehicle: Vehicle, grid: bool = True) -> AdmissibleLevel:
    """The proved largest admissible level of X_f for (P, gains) on ``vehicle`` (module doc);
    ``grid`` also computes the gridded estimate for comparison."""
    K = gains.K
    W = _exact_W(P, K)
    t_lo, _ = _tan_bounds(vehicle.eps_c)
    g, T = float(vehicle.g), float(vehicle.T_limit)
    Fbar, lam_c = _cone_bound(W, t_lo)
    d_c = _float_down(Fraction(t_lo) ** 2 * Fraction(g) ** 2 / Fbar)
    d_b_fr, lam_b = _ball_bound(W, g, T)
    d_b = _float_down(d_b_fr)
    if not (d_c > 0 and d_b > 0):
        raise CertificateError(f"no positive admissible level: angle bound {d_c:g}, thrust bound {d_b:g}")
    Wn = np.array([[float(v) for v in r] for r in W])
    up_c, up_b = _primal_values(Wn, g, T, math.tan(vehicle.eps_c))
    gridded = gridded_admissible_delta(P, gains, vehicle)[0] if grid else float("nan")
    binding = "angles" if d_c <= d_b else "thrust"
    return AdmissibleLevel(min(d_c, d_b), d_c, d_b, binding, min(up_c, up_b), float(gridded),
                           (float(lam_c), float(lam_b)))


def gridded_admissible_delta(P: np.ndarray, gains: FeedbackGains, vehicle: Vehicle,
                             n_angles: int = 1441) -> tuple[float, str]:
    """The former "exact" rule: δ* estimated on grids refined by local minimisers (not a proof;
    kept to compare with :func:`admissible_level`).  On the cone, for each azimuth a the minimum of
    vᵀW⁻¹v over the generatrix is a 1-D quadratic (closed form); over a, a grid of ``n_angles``
    points refined by a bounded scalar minimiser; on the sphere a 361² grid refined by Nelder-Mead.
    Returns (δ, binding) with binding "angles" or "thrust"."""
    from scipy.optimize import minimize, minimize_scalar

    K = gains.K
    W = K @ np.linalg.solve(P, K.T)
    Wi = np.linalg.inv(0.5 * (W + W.T))
    g, t = vehicle.g, math.tan(vehicle.eps_c)
    c0 = np.array([0.0, 0.0, -g])

    def cone_value(a):
        a = np.atleast_1d(a)
        d = np.stack([np.cos(a), np.sin(a), np.full_like(a, 1 / t)], -1)
        dWd = np.einsum("ni,ij,nj->n", d, Wi, d)
        dWc = d @ Wi @ c0
        r = np.maximum(-dWc / dWd, 0.0)
        v = r[:, None] * d + c0
        return np.einsum("ni,ij,nj->n", v, Wi, v)

    a = np.linspace(-np.pi, np.pi, n_angles)
    vals = cone_value(a)
    i = int(np.argmin(vals))
    h = a[1] - a[0]
    res = minimize_scalar(lambda s: float(cone_value(s)[0]), bounds=(a[i] - h, a[i] + h), method="bounded",
                          options={"xatol": 1e-12})
    d_cone = float(min(res.fun, vals[i]))

    T = vehicle.T_limit

    def sphere_value(angles):
        b, az = np.atleast_1d(angles[0]), np.atleast_1d(angles[1])
        v = c0 + T * np.stack([np.sin(b) * np.cos(az), np.sin(b) * np.sin(az), np.cos(b)], -1)
        return np.einsum("...i,ij,...j->...", v, Wi, v)

    B, AZ = np.meshgrid(np.linspace(0, np.pi, 361), np.linspace(-np.pi, np.pi, 361), indexing="ij")
    sv = sphere_value((B, AZ))
    j = np.unravel_index(int(np.argmin(sv)), sv.shape)
    res2 = minimize(lambda z: float(sphere_value(z)[0]), x0=[B[j], AZ[j]], method="Nelder-Mead",
                    options={"xatol": 1e-12, "fatol": 1e-14})
    d_sphere = float(min(res2.fun, sv[j]))
    return (d_cone, "angles") if d_cone <= d_sphere else (d_sphere, "thrust")


def max_abs_uz(P: np.ndarray, gains: FeedbackGains, delta: float) -> float:
    """max_{xᵀPx <= δ} |u_z(x)| = sqrt(δ K_z P⁻¹ K_zᵀ), the U_z that Γ (31) must use on X_f; rounded
    up by a relative 1e-14 (it enters Γ through (g − U_z)², where a value too small would not bound)."""
    kz = gains.K[2]
    return float(math.sqrt(delta * kz @ np.linalg.solve(P, kz))) * (1 + 1e-14)
