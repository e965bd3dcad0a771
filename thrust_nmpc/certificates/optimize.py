"""Continuous optimisation of u-NMPC certificates over (k1, k2, M) — beyond the grid of Remark 6.

Gains are equal on the three axes ((52)-(53)), M has the block form (55) with m1 = 1 (Remark 4:
scaling M scales P and changes nothing), Q = q·Q_base with q fixed at 1 unless ``optimize_q``.
The search uses smooth reparametrisations that keep every iterate admissible:

    k1 = −exp(a),   k2 = −2/Δt + ((Δt/2)k1 + 2/Δt)·σ(b)   ⇒ (26),
    m3 = l,         m2 = l² + exp(2e)                     ⇒ (56),

and Nelder-Mead from the best grid points.  Objectives (``bound``), without a horizon:

* ``paper``    minimise N0 (20) with γ of (43);
* ``lyapunov`` minimise N0 with γ_∞ (see :mod:`.horizon`), then maximise the covered
  sublevel c_ℓ over M;
* ``growth``   find the smallest N with max_{k1,k2} α_N > 0 (finite-horizon growth bounds), then
  maximise c_ℓ at that N.

With a horizon N (``horizon=N``, every bound): the certificate of N with the **largest certified
level** — max c_ℓ (c of (43) for ``paper``) over (k1, k2, M) subject to α_N >= ``alpha_min``
(:func:`largest_level`).  This is the right objective for covering given states: the gains, M and
X_f are proof devices of u-NMPC (it has no terminal ingredients), so V_N does not depend on them,
every certificate at N covers a sublevel set {V_N <= c} of the same function, and the one with the
largest c covers every state that any of them covers.  The maximum is found by a local search from
several starts: it is the best level found, not a proved global maximum over the tunings.

The per-axis 2×2 forms of :mod:`.axis` make each evaluation a few microseconds (the growth bounds
are :func:`.horizon.growth_gammas` on the 2×2 axis blocks); the final design is re-certified with
the general 6×6 code of :mod:`.horizon` (they agree; tested), where the exact X_f level is the
proved one of :mod:`.terminal_set`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from ..checks import integer
from ..errors import ParameterError
from ..model.local_controller import FeedbackGains
from .axis import acl_block, acl_coefficients, eig_2x2, exact_uz, lyapunov_closed_form, q_star_block, r_bar
from .design import ControllerSpec, horizon_bound_array
from .horizon import BOUNDS, DELTA_RULES, HorizonCertificate, alpha_closed_form, horizon_certificate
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
        if not getattr(spec, "paper_bounds", False):
            raise ParameterError(f"the optimiser tunes the gains and M of the paper's designs; {getattr(spec, 'name', spec)!r} "
                                 "is not one (an inner-loop design's certificate: thrust-nmpc tune horizon FILE)")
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
        """γ_1..γ_N of the growth bound on the axis blocks (the x/y blocks dominate z):
        :func:`.horizon.growth_gammas` written out for 2×2 blocks with Q = q I2 (scalar arithmetic;
        the optimiser evaluates it ~10⁴ times; equal to the general code, tested)."""
        a1, a2, a3, a4 = (float(v) for v in acl_coefficients(k1, k2, self.dt))
        s11, s12, s22 = (float(v) for v in self.q_star(k1, k2, q, delta_rule)[[0, 0, 1], [0, 1, 1]])
        m11, m12, m21, m22 = 1.0, 0.0, 0.0, 1.0             # A_clⁱ
        S11 = S12 = S22 = 0.0
        out = np.empty(N)
        for k in range(N):
            t11, t12 = s11 * m11 + s12 * m21, s11 * m12 + s12 * m22
            t21, t22 = s12 * m11 + s22 * m21, s12 * m12 + s22 * m22
            S11 += m11 * t11 + m21 * t21
            S12 += m11 * t12 + m21 * t22
            S22 += m12 * t12 + m22 * t22
            out[k] = (0.5 * (S11 + S22) + math.sqrt(0.25 * (S11 - S22) ** 2 + S12 * S12)) / q
            m11, m12, m21, m22 = a1 * m11 + a2 * m21, a1 * m12 + a2 * m22, a3 * m11 + a4 * m21, a3 * m12 + a4 * m22
        return out

    def lyapunov_gamma(self, k1, k2, q, delta_rule="exact") -> float:
        """γ_∞ = λmax(S)/q, S − A_clᵀSA_cl = Q* on the axis block, by the closed form (58) of P
        (S = s11 P for M = Q*/s11)."""
        s11, s12, s22 = (float(v) for v in self.q_star(k1, k2, q, delta_rule)[[0, 0, 1], [0, 1, 1]])
        p1, p2, p3 = (float(v) for v in lyapunov_closed_form(k1, k2, s22 / s11, s12 / s11, 1.0, self.dt))
        return s11 * float(eig_2x2(p1, p2, p3)[1]) / q

    def sublevel(self, k1, k2, m2, m3, q, delta_rule="exact"):
        """c_ℓ = q δ / λmax(P) (the covered sublevel of V_N) for the axis design (P of (57)-(58),
        its eigenvalues (59))."""
        if not m2 - m3 * m3 > 1e-9 * m2:                   # M (55) numerically singular: no certificate
            return -math.inf
        p1, p2, p3 = (float(v) for v in lyapunov_closed_form(k1, k2, m2, m3, 1.0, self.dt))
        det = p1 * p2 - p3 * p3
        hi = float(eig_2x2(p1, p2, p3)[1])
        if not (det > 1e-12 * p1 * p2 and hi > 0):
            return -math.inf
        lo = det / hi
        if delta_rule == "exact":
            w = (k1 * k1 * p2 - 2 * k1 * k2 * p3 + k2 * k2 * p1) / det                    # kᵀP⁻¹k
            delta = self.uz("exact") ** 2 / w
        else:
            delta = lo * self.U**2 / (k1**2 + k2**2)
        return q * delta / hi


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


def _nm(fun, z0, maxfev: int = 8000):
    return scipy.optimize.minimize(fun, z0, method="Nelder-Mead",
                                   options={"xatol": 1e-9, "fatol": 1e-12, "maxiter": maxfev, "maxfev": maxfev})


def _q_penalty(q_bounds):
    qlo, qhi = q_bounds

    def pen(q):
        if qlo <= q <= qhi:
            return 0.0
        return 1e3 * (math.log(max(q, 1e-9) / qlo) ** 2 if q < qlo else math.log(q / qhi) ** 2)
    return pen


def alpha_and_level(ax: AxisProblem, bound: str, N: int, delta_rule: str = "exact"):
    """(α_N, level) of the axis design (k1, k2, m2, m3, q) under ``bound`` at horizon N, as a
    function: α_N by the closed form (:func:`.horizon.alpha_closed_form`) of the bound's γ_k, the
    level c_ℓ (``growth``, ``lyapunov``: :meth:`AxisProblem.sublevel`) or c of (43) (``paper``)."""

    def f(k1, k2, m2, m3, q):
        if bound == "paper":
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                cf = certificate_closed_form(k1, k2, m2, m3, q1=q, q2=q, lam_max_R=ax.lam_R, U=ax.U, g=ax.g, dt=ax.dt)
            gam, lev = float(cf["gamma"]), float(cf["c"])
            if not (math.isfinite(gam) and gam > 1 and math.isfinite(lev)):
                return -math.inf, -math.inf
            return alpha_closed_form(np.full(N, gam)), lev
        if bound == "lyapunov":
            a = alpha_closed_form(np.full(N, ax.lyapunov_gamma(k1, k2, q, delta_rule)))
        else:
            a = alpha_closed_form(ax.growth(k1, k2, q, N, delta_rule))
        return a, ax.sublevel(k1, k2, m2, m3, q, delta_rule)
    return f


def largest_level(ax: AxisProblem, bound: str, N: int, *, delta_rule: str = "exact", alpha_min: float = 1e-4,
                  optimize_q: bool = False, q_bounds=(1.0, 100.0), starts=(), nev=None):
    """(k1, k2, m2, m3, q) maximising the certified level at horizon N subject to α_N >= alpha_min
    (module doc), by Nelder-Mead on the admissible reparametrisation from ``starts`` (tuples
    (k1, k2, m2, m3, q)) and from the best points of a coarse gain grid.  When no tuning reaches
    α_N >= alpha_min, the tuning with the largest α_N found (its certificate then says NOT
    CERTIFIED)."""
    f = alpha_and_level(ax, bound, N, delta_rule)
    pen = _q_penalty(q_bounds)
    nev = nev if nev is not None else [0]

    def obj(z):
        nev[0] += 1
        k1, k2, m2, m3, q = ax.decode(z, True, optimize_q)
        a, lev = f(k1, k2, m2, m3, q)
        if not math.isfinite(a):
            return 1e12
        return -math.log(max(lev, 1e-300)) + 1e4 * max(0.0, alpha_min - a) + pen(q)

    coarse = [(k1, k2) for k1 in np.geomspace(0.05, 20, 20) for k2 in np.linspace(0.03, 0.97, 20)]
    scored = []
    for a_, b_ in coarse:
        lo = -2 / ax.dt
        k1 = -a_
        k2 = lo + (ax.dt / 2 * k1 - lo) * b_
        al, lev = f(k1, k2, 1.0, 0.0, ax.q0)
        nev[0] += 1
        scored.append((al >= alpha_min, lev if al >= alpha_min else al, k1, k2))
    scored.sort(key=lambda r: (r[0], r[1]), reverse=True)
    cands = list(starts) + [(k1, k2, 1.0, 0.0, ax.q0) for _, _, k1, k2 in scored[:4]]
    if bound != "paper":             # α does not depend on M: start each candidate (gains) at its best M
        gains = list(dict.fromkeys((round(k1, 12), round(k2, 12), q) for k1, k2, _, _, q in cands))
        cands = [(k1, k2, *_best_M(ax, k1, k2, q, delta_rule, nev), q) for k1, k2, q in gains]
    z0s = [ax.encode(k1, k2, m2, m3, q, True, optimize_q) for k1, k2, m2, m3, q in cands]
    z0s.sort(key=obj)
    polished = [_nm(obj, z0, 2000) for z0 in z0s[:3]]                           # the three best starts
    best = min(polished, key=lambda r: r.fun)
    best = min((best, _nm(obj, best.x, 1500)), key=lambda r: r.fun)            # and a restart there
    z = best.x
    # polish on the constraint α_N = alpha_min, where the maximum sits, with SLSQP (smooth there)
    def lev(z):
        nev[0] += 1
        k1, k2, m2, m3, q = ax.decode(z, True, optimize_q)
        a, lv = f(k1, k2, m2, m3, q)
        return a, lv, q

    def neg_log_level(z):
        _, lv, q = lev(z)
        return -math.log(max(lv, 1e-300)) + pen(q)

    try:
        r = scipy.optimize.minimize(neg_log_level, z, method="SLSQP",
                                    constraints=[{"type": "ineq", "fun": lambda z: (lev(z)[0] - alpha_min) * 1e4}],
                                    options={"ftol": 1e-13, "maxiter": 200})
        a_new, _, _ = lev(r.x)
        if np.all(np.isfinite(r.x)) and a_new >= alpha_min and obj(r.x) < obj(z):
            z = r.x
    except (ValueError, OverflowError, np.linalg.LinAlgError):      # pragma: no cover - keep the Nelder-Mead point
        pass
    return ax.decode(z, True, optimize_q)


def optimize_certificate(spec: ControllerSpec, bound: str = "growth", *, horizon: int | None = None,
                         delta_rule: str = "exact", optimize_q: bool = False, q_bounds=(1.0, 100.0),
                         alpha_min: float = 1e-4, N_max: int = 400, restarts: int = 6) -> OptimizationResult:
    """Optimise the certificate ``bound`` for the u-NMPC of ``spec`` (module doc): without
    ``horizon`` the smallest certified horizon, with it the largest certified level at that N."""
    if bound not in BOUNDS:
        raise ParameterError(f"bound={bound!r} is not one of {BOUNDS}")
    if delta_rule not in DELTA_RULES:
        raise ParameterError(f"delta_rule={delta_rule!r} is not one of {DELTA_RULES}")
    if horizon is not None:
        integer("horizon", horizon, low=2)        # relaxed dynamic programming needs N >= 2
    ax = AxisProblem.from_spec(spec)
    nev = [0]
    q_pen = _q_penalty(q_bounds)
    grid = grid_search(FIG2_K1, FIG2_K2, FIG2_M2, FIG2_M3, q1=ax.q0, q2=ax.q0, lam_max_R=ax.lam_R, U=ax.U,
                       g=ax.g, dt=ax.dt)
    gb = grid.best(1)[0]
    starts = [(r["k1"], r["k2"], r["m2"], r["m3"]) for r in grid.best(restarts)]
    rule = "eq34" if bound == "paper" else delta_rule

    def finish(N, k1, k2, m2, m3, q):
        s = _spec_with(spec, k1, k2, m2, m3, q).replace(N=int(N))
        return OptimizationResult(horizon_certificate(s, bound, rule), gb, nev[0])

    if bound == "paper":
        def f(z):
            nev[0] += 1
            k1, k2, m2, m3, q = ax.decode(z, True, optimize_q)
            cf = certificate_closed_form(k1, k2, m2, m3, q1=q, q2=q, lam_max_R=ax.lam_R, U=ax.U, g=ax.g, dt=ax.dt)
            v = float(cf["N0"])
            return (v if math.isfinite(v) else 1e12) + q_pen(q)
        best = min((_nm(f, ax.encode(k1, k2, m2, m3, ax.q0, True, optimize_q)) for k1, k2, m2, m3 in starts),
                   key=lambda r: r.fun)
        k1, k2, m2, m3, q = ax.decode(best.x, True, optimize_q)
        if horizon is None:
            N0 = float(certificate_closed_form(k1, k2, m2, m3, q1=q, q2=q, lam_max_R=ax.lam_R, U=ax.U, g=ax.g,
                                               dt=ax.dt)["N0"])
            return finish(int(math.floor(N0)) + 1, k1, k2, m2, m3, q)
        t = largest_level(ax, bound, int(horizon), delta_rule=rule, alpha_min=alpha_min, optimize_q=optimize_q,
                          q_bounds=q_bounds, starts=[(k1, k2, m2, m3, q)], nev=nev)
        return finish(horizon, *t)

    if bound == "lyapunov":
        def f(z):
            nev[0] += 1
            k1, k2, _, _, q = ax.decode(z, False, optimize_q)
            import scipy.linalg
            S = scipy.linalg.solve_discrete_lyapunov(acl_block(k1, k2, ax.dt).T, ax.q_star(k1, k2, q, delta_rule))
            g_inf = np.linalg.eigvalsh(0.5 * (S + S.T))[-1] / q
            return float(horizon_bound_array(g_inf)) + q_pen(q)
        best = min((_nm(f, ax.encode(k1, k2, q=ax.q0, with_q=optimize_q)) for k1, k2, _, _ in starts),
                   key=lambda r: r.fun)
        k1, k2, _, _, q = ax.decode(best.x, False, optimize_q)
        m2, m3 = _best_M(ax, k1, k2, q, delta_rule, nev)
        if horizon is None:
            return finish(int(math.floor(best.fun)) + 1, k1, k2, m2, m3, q)
        t = largest_level(ax, bound, int(horizon), delta_rule=rule, alpha_min=alpha_min, optimize_q=optimize_q,
                          q_bounds=q_bounds, starts=[(k1, k2, m2, m3, q)], nev=nev)
        return finish(horizon, *t)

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
            r = _nm(lambda z: -alpha_at(z, N), z0)
            if best is None or r.fun < best.fun:
                best = r
        if -best.fun > alpha_min or horizon is not None:
            N_star, z_star = N, best.x
            break
    if N_star is None:
        raise ParameterError(f"no horizon N <= {N_max} certified by the growth bound")
    # stage 2: maximise the covered sublevel subject to α_N >= alpha_min
    k1s, k2s, _, _, qs = ax.decode(z_star, False, optimize_q)
    seeds = [(k1s, k2s, m2, m3, qs) for m2, m3 in [(1.0, 0.0), (2.0, 0.5), (0.5, -0.2), (4.0, 1.0)]]
    k1, k2, m2, m3, q = largest_level(ax, "growth", N_star, delta_rule=delta_rule, alpha_min=alpha_min,
                                      optimize_q=optimize_q, q_bounds=q_bounds, starts=seeds, nev=nev)
    if alpha_closed_form(ax.growth(k1, k2, q, N_star, delta_rule)) < alpha_min:
        k1, k2, q = k1s, k2s, qs
        m2, m3 = _best_M(ax, k1, k2, q, delta_rule, nev)
    return finish(N_star, k1, k2, m2, m3, q)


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
