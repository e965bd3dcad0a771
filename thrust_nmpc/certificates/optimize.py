"""Continuous optimisation of u-NMPC certificates over (k1, k2, M) — beyond the grid of Remark 6.

Gains are equal on the three axes ((52)-(53)), M has the block form (55) with m1 = 1 (Remark 4:
scaling M scales P and changes nothing), Q = q·Q_base with q fixed at 1 unless ``optimize_q``.
The search uses smooth reparametrisations that keep every iterate admissible:

    k1 = −exp(a),   k2 = −2/Δt + ((Δt/2)k1 + 2/Δt)·σ(b)   ⇒ (26),
    m3 = l,         m2 = l² + exp(2e)                     ⇒ (56),

and Nelder-Mead from the best grid points.  Objectives (``bound``):

* ``paper``    minimise N0 (20) with γ of (43);
* ``lyapunov`` minimise N0 with γ_∞ (see :mod:`.horizon`), then maximise the covered
  sublevel c_ℓ over M;
* ``growth``   find the smallest N with max_{k1,k2} α_N > 0 (finite-horizon growth bounds), then
  maximise c_ℓ over (k1, k2, M) subject to α_N >= ``alpha_min``.

The per-axis 2×2 forms of :mod:`.axis` make each evaluation a few microseconds (the growth bounds
are :func:`.horizon.growth_gammas` on the 2×2 axis blocks); the final design is re-certified with
the general 6×6 code of :mod:`.horizon` (they agree; tested).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from ..checks import integer
from ..errors import ParameterError
from ..model.local_controller import FeedbackGains
from .axis import acl_block, exact_uz, lyapunov_closed_form, q_star_block, r_bar
from .design import ControllerSpec, horizon_bound_array
from .horizon import BOUNDS, DELTA_RULES, HorizonCertificate, alpha_closed_form, growth_gammas, horizon_certificate
from .tuning import FIG2_K1, FIG2_K2, FIG2_M2, FIG2_M3, certificate_closed_form, grid_search


def _sig(z):
    return 1.0 / (1.0 + math.exp(-z))


def _logit(p):
    p = min(max(p, 1e-12), 1 - 1e-12)
    return math.log(p / (1 - p))


@dataclass(frozen=True)
class AxisProblem:
    """Scalar data of a uniform design: Δt, g, λmax(R), U (Prop. 1), ε_c, T_limit, Q_base = q0 I."""

    dt: float
    g: float
    lam_R: float
    U: float
    eps_c: float
    T_limit: float
    q0: float = 1.0

    @classmethod
    def from_spec(cls, spec: ControllerSpec) -> "AxisProblem":
        Q = spec.Q
        if not np.allclose(Q, Q[0, 0] * np.eye(6)) or not np.allclose(spec.U, spec.U[0]):
            raise ParameterError("the optimiser handles Q = q I6 and equal U_x = U_y = U_z only")
        v = spec.vehicle
        return cls(v.dt, v.g, float(np.linalg.eigvalsh(spec.R)[-1]), float(spec.U[0]), v.eps_c, v.T_limit, float(Q[0, 0]))

    # --- per-axis building blocks --------------------------------------------------------------
    def decode(self, z, with_M: bool, with_q: bool):
        a, b = z[0], z[1]
        k1 = -math.exp(a)
        lo, hi = -2 / self.dt, self.dt / 2 * k1
        k2 = lo + (hi - lo) * _sig(b)
        i = 2
        m2, m3 = 1.0, 0.0
        if with_M:
            m3 = z[i]
            m2 = z[i] ** 2 + math.exp(2 * z[i + 1])
            i += 2
        q = self.q0 * (math.exp(z[i]) if with_q else 1.0)
        return k1, k2, m2, m3, q

    def encode(self, k1, k2, m2=1.0, m3=0.0, q=None, with_M=False, with_q=False):
        lo, hi = -2 / self.dt, self.dt / 2 * k1
        z = [math.log(-k1), _logit((k2 - lo) / (hi - lo))]
        if with_M:
            z += [m3, 0.5 * math.log(max(m2 - m3**2, 1e-12))]
        if with_q:
            z += [math.log((q or self.q0) / self.q0)]
        return np.array(z)

    def uz(self, delta_rule: str) -> float:
        """The U_z of Γ (31) under the δ rule: max |u_z| on the exact X_f, or Proposition 1's U."""
        return exact_uz(self.g, self.eps_c, self.T_limit) if delta_rule == "exact" else self.U

    def q_star(self, k1, k2, q, delta_rule: str) -> np.ndarray:
        """x/y-axis block of Q* (40)."""
        return q_star_block(k1, k2, q, r_bar(self.lam_R, self.uz(delta_rule), self.g))

    def growth(self, k1, k2, q, N, delta_rule="exact"):
        """γ_1..γ_N of the growth bound on the axis blocks (the x/y blocks dominate z)."""
        return growth_gammas(acl_block(k1, k2, self.dt), self.q_star(k1, k2, q, delta_rule), q * np.eye(2), N)

    def sublevel(self, k1, k2, m2, m3, q, delta_rule="exact"):
        """c_ℓ = q δ / λmax(P) (the covered sublevel of V_N) for the axis design."""
        p1, p2, p3 = (float(v) for v in lyapunov_closed_form(k1, k2, m2, m3, 1.0, self.dt))
        P = np.array([[p1, p3], [p3, p2]])
        lam = np.linalg.eigvalsh(P)
        if lam[0] <= 0:
            return -math.inf
        if delta_rule == "exact":
            k = np.array([k1, k2])
            w = k @ np.linalg.solve(P, k)
            delta = self.uz("exact") ** 2 / w
        else:
            delta = lam[0] * self.U**2 / (k1**2 + k2**2)
        return q * delta / lam[1]


@dataclass(frozen=True, eq=False)
class OptimizationResult:
    """Best design found: its certificate and, for comparison, the grid's best."""

    certificate: HorizonCertificate
    grid_best: dict
    evaluations: int

    def to_dict(self) -> dict:
        return {**self.certificate.to_dict(), "grid_best": self.grid_best, "evaluations": self.evaluations}


def _spec_with(spec: ControllerSpec, k1, k2, m2, m3, q) -> ControllerSpec:
    return spec.replace(gains=FeedbackGains.uniform(k1, k2), M=[[1.0, m3], [m3, m2]],
                        Q=q * np.eye(6), scheme="u-nmpc")


def optimize_certificate(spec: ControllerSpec, bound: str = "growth", *, horizon: int | None = None,
                         delta_rule: str = "exact", optimize_q: bool = False, q_bounds=(1.0, 100.0),
                         alpha_min: float = 1e-4, N_max: int = 400, restarts: int = 6) -> OptimizationResult:
    """Optimise the certificate ``bound`` for the u-NMPC of ``spec`` (module doc)."""
    if bound not in BOUNDS:
        raise ParameterError(f"bound={bound!r} is not one of {BOUNDS}")
    if delta_rule not in DELTA_RULES:
        raise ParameterError(f"delta_rule={delta_rule!r} is not one of {DELTA_RULES}")
    if horizon is not None:
        integer("horizon", horizon, low=2)        # relaxed dynamic programming needs N >= 2
    ax = AxisProblem.from_spec(spec)
    nev = [0]
    qlo, qhi = q_bounds

    def q_pen(q):
        return 0.0 if qlo <= q <= qhi else 1e3 * (math.log(max(q, 1e-9) / qlo) ** 2 if q < qlo else math.log(q / qhi) ** 2)

    grid = grid_search(FIG2_K1, FIG2_K2, FIG2_M2, FIG2_M3, q1=ax.q0, q2=ax.q0, lam_max_R=ax.lam_R, U=ax.U,
                       g=ax.g, dt=ax.dt)
    gb = grid.best(1)[0]
    starts = [(r["k1"], r["k2"], r["m2"], r["m3"]) for r in grid.best(restarts)]

    def nm(fun, z0):
        return scipy.optimize.minimize(fun, z0, method="Nelder-Mead",
                                       options={"xatol": 1e-9, "fatol": 1e-12, "maxiter": 4000, "maxfev": 8000})

    if bound == "paper":
        def f(z):
            nev[0] += 1
            k1, k2, m2, m3, q = ax.decode(z, True, optimize_q)
            cf = certificate_closed_form(k1, k2, m2, m3, q1=q, q2=q, lam_max_R=ax.lam_R, U=ax.U, g=ax.g, dt=ax.dt)
            v = float(cf["N0"])
            return (v if math.isfinite(v) else 1e12) + q_pen(q)
        best = min((nm(f, ax.encode(k1, k2, m2, m3, ax.q0, True, optimize_q)) for k1, k2, m2, m3 in starts),
                   key=lambda r: r.fun)
        k1, k2, m2, m3, q = ax.decode(best.x, True, optimize_q)
        N0 = float(certificate_closed_form(k1, k2, m2, m3, q1=q, q2=q, lam_max_R=ax.lam_R, U=ax.U, g=ax.g,
                                           dt=ax.dt)["N0"])
        s = _spec_with(spec, k1, k2, m2, m3, q).replace(N=int(math.floor(N0)) + 1 if horizon is None else int(horizon))
        return OptimizationResult(horizon_certificate(s, "paper"), gb, nev[0])

    if bound == "lyapunov":
        def f(z):
            nev[0] += 1
            k1, k2, _, _, q = ax.decode(z, False, optimize_q)
            import scipy.linalg
            S = scipy.linalg.solve_discrete_lyapunov(acl_block(k1, k2, ax.dt).T, ax.q_star(k1, k2, q, delta_rule))
            g_inf = np.linalg.eigvalsh(0.5 * (S + S.T))[-1] / q
            return float(horizon_bound_array(g_inf)) + q_pen(q)
        best = min((nm(f, ax.encode(k1, k2, q=ax.q0, with_q=optimize_q)) for k1, k2, _, _ in starts),
                   key=lambda r: r.fun)
        k1, k2, _, _, q = ax.decode(best.x, False, optimize_q)
        N = int(math.floor(best.fun)) + 1 if horizon is None else int(horizon)
        m2, m3 = _best_M(ax, k1, k2, q, delta_rule, nev)
        s = _spec_with(spec, k1, k2, m2, m3, q).replace(N=N)
        return OptimizationResult(horizon_certificate(s, "lyapunov", delta_rule), gb, nev[0])

    # growth: stage 1, the smallest horizon with a positive α over the gains
    def alpha_at(z, N):
        nev[0] += 1
        k1, k2, _, _, q = ax.decode(z, False, optimize_q)
        a = alpha_closed_form(ax.growth(k1, k2, q, N, delta_rule))
        return a - q_pen(q)

    coarse = [(k1, k2) for k1 in np.geomspace(0.05, 20, 25) for k2 in np.linspace(0.02, 0.98, 25)]
    N_star, z_star = None, None
    for N in range(2, N_max + 1):
        if horizon is not None and N < horizon:
            continue
        cands = sorted(((alpha_at(np.r_[math.log(a), _logit(b)] if not optimize_q else np.r_[math.log(a), _logit(b), 0.0], N),
                         a, b) for a, b in coarse), reverse=True)[:restarts]
        best = None
        for _, a, b in cands:
            z0 = np.r_[math.log(a), _logit(b)] if not optimize_q else np.r_[math.log(a), _logit(b), 0.0]
            r = nm(lambda z: -alpha_at(z, N), z0)
            if best is None or r.fun < best.fun:
                best = r
        if -best.fun > alpha_min or horizon is not None:
            N_star, z_star = N, best.x
            break
    if N_star is None:
        raise ParameterError(f"no horizon N <= {N_max} certified by the growth bound")
    # stage 2: maximise the covered sublevel subject to α_N >= alpha_min
    k1s, k2s, _, _, qs = ax.decode(z_star, False, optimize_q)

    def g2(z):
        nev[0] += 1
        k1, k2, m2, m3, q = ax.decode(z, True, optimize_q)
        a = alpha_closed_form(ax.growth(k1, k2, q, N_star, delta_rule))
        lev = ax.sublevel(k1, k2, m2, m3, q, delta_rule)
        return -math.log(max(lev, 1e-300)) + 1e4 * max(0.0, alpha_min - a) + q_pen(q)

    z0s = [ax.encode(k1s, k2s, 1.0, 0.0, qs, True, optimize_q)]
    z0s += [ax.encode(k1s, k2s, m2, m3, qs, True, optimize_q) for m2, m3 in [(2.0, 0.5), (0.5, -0.2), (4.0, 1.0)]]
    best = min((nm(g2, z0) for z0 in z0s), key=lambda r: r.fun)
    k1, k2, m2, m3, q = ax.decode(best.x, True, optimize_q)
    if alpha_closed_form(ax.growth(k1, k2, q, N_star, delta_rule)) < alpha_min:
        k1, k2, q = k1s, k2s, qs
        m2, m3 = _best_M(ax, k1, k2, q, delta_rule, nev)
    s = _spec_with(spec, k1, k2, m2, m3, q).replace(N=N_star)
    return OptimizationResult(horizon_certificate(s, "growth", delta_rule), gb, nev[0])


def _best_M(ax: AxisProblem, k1, k2, q, delta_rule, nev) -> tuple[float, float]:
    """(m2, m3) maximising the covered sublevel c_ℓ for fixed gains."""
    def f(z):
        nev[0] += 1
        m3, m2 = z[0], z[0] ** 2 + math.exp(2 * z[1])
        return -math.log(max(ax.sublevel(k1, k2, m2, m3, q, delta_rule), 1e-300))
    best = min((scipy.optimize.minimize(f, np.array(z0), method="Nelder-Mead", options={"xatol": 1e-10, "fatol": 1e-13})
                for z0 in ([0.0, 0.0], [0.5, 0.5], [-0.5, 0.0], [1.0, 1.0])), key=lambda r: r.fun)
    m3 = float(best.x[0])
    return float(m3**2 + math.exp(2 * best.x[1])), m3
