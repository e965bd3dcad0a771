"""Horizon certificates for u-NMPC (14)-(17) by relaxed dynamic programming (Grüne, SIAM J.
Control Optim. 48 (2009), "Analysis and design of unconstrained nonlinear MPC schemes for finite
and infinite dimensional systems", Sections 4-5).

Let ℓ*(x) = min_u ℓ(x, u) = xᵀQx (u = u_e ∈ U).  If V_k(x) <= γ_k ℓ*(x) (k = 1..N) at every point
of the optimal open-loop trajectories, then V_N(x⁺) <= V_N(x) − α_N ℓ(x, μ_N(x)), with α_N the
value of the linear program :func:`alpha_lp`; its closed form (:func:`alpha_closed_form`)

    α_N = 1 − (γ_N − 1) Π_{i=2..N} (γ_i − 1) / (Π_{i=2..N} γ_i − Π_{i=2..N} (γ_i − 1))

agrees with it for the γ_k used here (checked at run time: ``HorizonCertificate.alpha_lp`` and
``alpha_closed``).  For constant γ_k ≡ γ, α_N > 0 ⇔ N > 2 + ln(γ−1)/(ln γ − ln(γ−1)), which is
the paper's (20).

Three bounds γ_k, all proved on the terminal set X_f = {xᵀPx <= δ} of Proposition 2, where u_loc
is admissible and f(x, u_loc(x)) = A_cl x exactly, so the u_loc trajectory is feasible and
V_k(x) <= Σ_{i<k} ℓ(A_clⁱx, u_loc(A_clⁱx)) <= Σ_{i<k} xᵀ(A_clⁱ)ᵀQ*A_clⁱx  by (41):

* ``paper``    γ_k ≡ γ of (43) (the chain (44)-(49));
* ``lyapunov`` γ_k ≡ λmax(Q^-1/2 S_∞ Q^-1/2), S_∞ = Σ_i (A_clⁱ)ᵀQ*A_clⁱ (solves A_clᵀSA_cl − S + Q* = 0);
* ``growth``   γ_k = λmax(Q^-1/2 S_k Q^-1/2), S_k = Σ_{i<k} (A_clⁱ)ᵀQ*A_clⁱ  (finite-horizon).

Set covered (``growth`` and ``lyapunov``): the sublevel set {x : V_N(x) <= c_ℓ} with
c_ℓ = δ / λmax(Q^-1/2 P Q^-1/2).  Chain: on the optimal trajectory from such x, for n < N,
x*(n)ᵀQx*(n) <= ℓ(x*(n), u*(n)) <= V_N(x) <= c_ℓ, hence x*(n)ᵀPx*(n) <= δ, so every point where
the LP uses a bound lies in X_f; and V_N(x⁺) <= V_N(x) keeps the set invariant.  For Q = qI,
c_ℓ = c of (43).  The paper's Theorem 2 claims the larger set {V_N <= cγ} through the argument of
its reference [16], which is not re-derived here.

δ is (34) (``delta_rule="eq34"``) or the largest admissible δ (``"exact"``): the proved lower
bound of :func:`~thrust_nmpc.certificates.terminal_set.admissible_level` (trust-region duals
evaluated in exact rational arithmetic; within 1e-15 of the true level), so no certificate here
rests on a grid; with it, Γ (31) and Q* (40) use U_z = max_{X_f} |u_z| (rounded up) in place of
Proposition 1's U_z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from ..errors import CertificateError, ParameterError
from ..linalg import eig_max
from .design import ControllerSpec, certify, gamma_matrix, horizon_bound, lyapunov_P, q_star
from .terminal_set import AdmissibleLevel, admissible_level, max_abs_uz

BOUNDS = ("paper", "lyapunov", "growth")
DELTA_RULES = ("exact", "eq34")


def _whiten(Q: np.ndarray) -> np.ndarray:
    return np.linalg.inv(np.linalg.cholesky(Q))


def growth_gammas(A_cl: np.ndarray, Q_star: np.ndarray, Q: np.ndarray, N: int) -> np.ndarray:
    """γ_1..γ_N with γ_k = λmax(Q^-1/2 S_k Q^-1/2), S_k = Σ_{i<k} (A_clⁱ)ᵀ Q* A_clⁱ."""
    Li = _whiten(Q)
    S = np.zeros_like(Q_star)
    Ai = np.eye(A_cl.shape[0])
    out = np.empty(N)
    for k in range(N):
        S = S + Ai.T @ Q_star @ Ai
        Ai = A_cl @ Ai
        out[k] = eig_max(Li @ S @ Li.T)
    return out


def lyapunov_gamma(A_cl: np.ndarray, Q_star: np.ndarray, Q: np.ndarray) -> float:
    """γ_∞ = λmax(Q^-1/2 S_∞ Q^-1/2), S_∞ the solution of A_clᵀ S A_cl − S + Q* = 0."""
    Li = _whiten(Q)
    return eig_max(Li @ lyapunov_P(A_cl, Q_star) @ Li.T)


def alpha_closed_form(gammas) -> float:
    """Closed-form α_N for linear bounds B_k(r) = γ_k r, k = 1..N (module doc)."""
    g = np.asarray(gammas, float)
    N = len(g)
    if N < 2:
        raise ParameterError("the relaxed-DP analysis needs N >= 2")
    gi = g[1:N]
    # products in log space: γ_i can be large and N long
    log_p = np.sum(np.log(gi))
    with np.errstate(divide="ignore"):
        log_q = np.sum(np.log(np.maximum(gi - 1, 0.0)))
    ratio = math.exp(log_q - log_p)                # Π(γ_i − 1)/Π γ_i  in [0, 1)
    if ratio >= 1:
        return -math.inf
    return 1 - (g[N - 1] - 1) * ratio / (1 - ratio)


def alpha_lp(gammas) -> float:
    """α_N from Grüne's linear program (2009, Sect. 5) with B_k(r) = γ_k r:

        min_{λ_0..λ_{N-1}, ν}  Σ_n λ_n − ν   s.t.  λ_0 = 1,  λ_n >= 0,
        Σ_{n=k}^{N-1} λ_n <= γ_{N-k} λ_k               k = 0..N−2,
        ν <= Σ_{n=0}^{j-1} λ_{n+1} + γ_{N-j} λ_{j+1}    j = 0..N−2.

    (λ_n: the stage costs along the optimal trajectory, normalised; ν: V_N at the successor.)"""
    g = np.asarray(gammas, float)
    N = len(g)
    if N < 2:
        raise ParameterError("the relaxed-DP analysis needs N >= 2")
    c = np.r_[np.ones(N), -1.0]
    rows = []
    for k in range(N - 1):
        r = np.zeros(N + 1)
        r[k:N] = 1.0
        r[k] -= g[N - k - 1]
        rows.append(r)
    for j in range(N - 1):
        r = np.zeros(N + 1)
        r[N] = 1.0
        r[1:j + 1] -= 1.0
        r[j + 1] -= g[N - j - 1]
        rows.append(r)
    A_eq = np.zeros((1, N + 1))
    A_eq[0, 0] = 1.0
    res = scipy.optimize.linprog(c, A_ub=np.array(rows), b_ub=np.zeros(len(rows)), A_eq=A_eq, b_eq=[1.0],
                                 bounds=[(0, None)] * (N + 1), method="highs")
    if res.status != 0:
        raise CertificateError(f"relaxed-DP linear program failed: {res.message}")
    return float(res.fun)


def smallest_horizon(gammas_of_N, N_max: int = 5000) -> int | None:
    """Smallest N in 2..N_max with α_N > 0 (closed form), ``gammas_of_N(N)`` giving γ_1..γ_N."""
    for N in range(2, N_max + 1):
        if alpha_closed_form(gammas_of_N(N)) > 0:
            return N
    return None


@dataclass(frozen=True, eq=False)
class LocalIngredients:
    """X_f, Γ and Q* of a spec under a δ rule (the inputs of every horizon bound); ``level`` the
    proved admissible level with its gridded estimate (``delta_rule="exact"``; None for eq34)."""

    P: np.ndarray
    delta: float
    delta_rule: str
    U_z: float
    Gamma: np.ndarray
    Q_star: np.ndarray
    A_cl: np.ndarray
    sublevel: float     # c_ℓ = δ / λmax(Q^-1/2 P Q^-1/2): the covered set is {V_N <= c_ℓ}
    level: AdmissibleLevel | None = None


def local_ingredients(spec: ControllerSpec, delta_rule: str = "exact", grid: bool = False) -> LocalIngredients:
    """The ingredients of the horizon bounds; ``grid`` also computes the gridded estimate of the
    exact level (for reports: :func:`~.terminal_set.admissible_level`)."""
    d = certify(spec)
    level = None
    if delta_rule == "eq34":
        delta, Uz, Gamma, Qs = d.delta, float(spec.U[2]), d.Gamma, d.Q_star
    elif delta_rule == "exact":
        level = admissible_level(d.P, spec.gains, spec.vehicle, grid=grid)
        delta = level.delta
        Uz = max_abs_uz(d.P, spec.gains, delta)
        if not Uz < spec.vehicle.g:
            raise CertificateError(f"max |u_z| on X_f = {Uz:g} is not < g; Γ (31) undefined")
        Gamma = gamma_matrix(spec.gains, Uz, spec.vehicle.g)
        Qs = q_star(spec.Q, spec.R, spec.gains, Gamma)
    else:
        raise ParameterError(f"delta_rule={delta_rule!r} is not one of {DELTA_RULES}")
    Li = _whiten(spec.Q)
    sublevel = delta / eig_max(Li @ d.P @ Li.T)
    return LocalIngredients(d.P, float(delta), delta_rule, Uz, Gamma, Qs, d.A_cl, float(sublevel), level)


@dataclass(frozen=True, eq=False)
class HorizonCertificate:
    """A u-NMPC stability certificate (module doc for the chain of inequalities).

    Attributes: ``bound``; ``N`` the horizon examined; ``N_min`` the smallest horizon this bound
    certifies; ``gammas`` γ_1..γ_N; ``alpha_lp`` and ``alpha_closed`` α_N by the LP and the closed
    form; ``sublevel`` c_ℓ: the certificate covers the sublevel set {V_N <= c_ℓ} (for ``paper``,
    c of (43)); ``delta``, ``delta_rule``; ``spec``; ``N0`` (paper bound: (20)) and ``gamma``
    (constant bounds); ``level`` (``delta_rule="exact"``): the proved level δ = ``level.delta`` of
    :func:`~.terminal_set.admissible_level` with its gridded estimate ``level.gridded``."""

    bound: str
    spec: ControllerSpec
    N: int
    N_min: int | None
    gammas: np.ndarray
    alpha_lp: float
    alpha_closed: float
    sublevel: float
    delta: float
    delta_rule: str
    N0: float | None = None
    gamma: float | None = None
    level: AdmissibleLevel | None = None    # the proved exact X_f level with its gridded estimate ("exact")

    @property
    def alpha(self) -> float:
        return self.alpha_lp

    @property
    def certified(self) -> bool:
        """α_N > 0 at the spec's horizon."""
        return self.alpha_lp > 0

    def to_dict(self) -> dict:
        s = self.spec
        M = s.M
        out = {"bound": self.bound, "N": self.N, "N_min": self.N_min, "alpha": self.alpha_lp,
               "alpha_closed_form": self.alpha_closed, "sublevel": self.sublevel, "delta": self.delta,
               "delta_rule": self.delta_rule, "k1": float(s.gains.K1[0]), "k2": float(s.gains.K2[0]),
               "M": [[float(M[0, 0]), float(M[0, 3])], [float(M[3, 0]), float(M[3, 3])]],
               "Q_scale": float(s.Q[0, 0]), "gammas": self.gammas.tolist()}
        if self.N0 is not None:
            out["N0"] = self.N0
        if self.gamma is not None:
            out["gamma"] = self.gamma
        if self.level is not None:
            out["delta_gridded"] = self.level.gridded
            out["delta_gap_to_gridded"] = self.level.grid_gap
        return out


def horizon_certificate(spec: ControllerSpec, bound: str = "growth", delta_rule: str = "exact",
                        N: int | None = None) -> HorizonCertificate:
    """Certificate of ``bound`` for ``spec`` at horizon ``N`` (default ``spec.N``)."""
    if bound not in BOUNDS:
        raise ParameterError(f"bound={bound!r} is not one of {BOUNDS}")
    if not getattr(spec, "paper_bounds", False):
        raise ParameterError(f"{getattr(spec, 'name', spec)!r} is not one of the paper's designs: the bounds here need "
                             "u_loc (22); an inner-loop design's certificate is computed by thrust-nmpc certify FILE "
                             "(and tune horizon FILE --cover)")
    N = spec.N if N is None else int(N)
    if N < 2:
        raise ParameterError(f"N={N} must be >= 2 for the relaxed-DP analysis")
    if bound == "paper":
        d = certify(spec)
        gam = np.full(N, d.gamma)
        return HorizonCertificate("paper", spec, N, d.N_min, gam, alpha_lp(gam), alpha_closed_form(gam),
                                  d.c, d.delta, "eq34", N0=d.N0, gamma=d.gamma)
    ing = local_ingredients(spec, delta_rule, grid=True)
    if bound == "lyapunov":
        g_inf = lyapunov_gamma(ing.A_cl, ing.Q_star, spec.Q)
        gam = np.full(N, g_inf)
        N0 = horizon_bound(g_inf)
        return HorizonCertificate("lyapunov", spec, N, int(math.floor(N0)) + 1, gam, alpha_lp(gam),
                                  alpha_closed_form(gam), ing.sublevel, ing.delta, delta_rule, N0=N0, gamma=g_inf,
                                  level=ing.level)
    N_probe = max(N, 2)
    g_all = growth_gammas(ing.A_cl, ing.Q_star, spec.Q, max(N_probe, 400))
    N_min = smallest_horizon(lambda n: g_all[:n], N_max=len(g_all))
    gam = g_all[:N]
    return HorizonCertificate("growth", spec, N, N_min, gam, alpha_lp(gam), alpha_closed_form(gam),
                              ing.sublevel, ing.delta, delta_rule, level=ing.level)


