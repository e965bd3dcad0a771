"""Numerical validation of u-NMPC horizon certificates by solving the u-NMPC (14)-(16).

For a :class:`~thrust_nmpc.horizon.HorizonCertificate` covering {x : V_N(x) <= c_ℓ}, sample
states inside it and on its border (V_N(x) = c_ℓ, found by rescaling a direction), and check

* the relaxed DP inequality  V_N(x⁺) <= V_N(x) − α_N ℓ(x, μ_N(x)),  x⁺ = f(x, μ_N(x));
* the growth bounds  V_k(x) <= γ_k ℓ*(x),  k = 1..N  (ℓ*(x) = xᵀQx).

Margins are divided by ℓ*(x) and reported at their worst.  Values V_k come from IPOPT (local
optima), as in the closed loop itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..certificates.design import certify
from ..certificates.horizon import HorizonCertificate
from ..errors import SolveError
from ..model.costs import quadratic_form, stage_cost
from ..model.dynamics import step
from ..nmpc.problem import NMPCProblem
from ..nmpc.solver import NMPCSolver


@dataclass(frozen=True, eq=False)
class ValidationReport:
    n_states: int
    worst_rdp_margin: float
    worst_rdp_x: np.ndarray
    worst_growth_margin: float
    worst_growth_k: int
    worst_growth_x: np.ndarray
    max_level_ratio: float        # max V_N(x)/c_ℓ over the samples (<= 1: all inside)

    @property
    def passed(self) -> bool:
        return self.worst_rdp_margin >= -1e-7 and self.worst_growth_margin >= -1e-7

    def to_dict(self) -> dict:
        return {"n_states": self.n_states, "worst_rdp_margin": self.worst_rdp_margin,
                "worst_rdp_x": self.worst_rdp_x.tolist(), "worst_growth_margin": self.worst_growth_margin,
                "worst_growth_k": self.worst_growth_k, "worst_growth_x": self.worst_growth_x.tolist(),
                "max_level_ratio": self.max_level_ratio, "passed": self.passed}


class _Values:
    """V_k(x) for k = 1..N through Pyomo + IPOPT (one solver object per horizon)."""

    def __init__(self, cert: HorizonCertificate, solver: str, options: dict | None):
        spec = cert.spec.replace(scheme="u-nmpc")
        self.spec = spec
        self.solvers = {k: NMPCSolver(NMPCProblem(certify(spec.replace(N=k))), solver, dict(options or {}))
                        for k in range(1, cert.N + 1)}

    def solve(self, k: int, x, psi: float):
        r = self.solvers[k].solve(x, psi)
        if not r.success:
            raise SolveError(f"V_{k} solve failed at x={np.asarray(x).tolist()}: {r.status}")
        return r


def covers(cert: HorizonCertificate, x0, psi: float = 0.0, solver: str = "cyipopt") -> tuple[bool, float]:
    """Is ``x0`` in the certified set {V_N <= c_ℓ}?  Returns (inside, V_N(x0))."""
    spec = cert.spec.replace(scheme="u-nmpc", N=cert.N)
    r = NMPCSolver(NMPCProblem(certify(spec)), solver).solve(np.asarray(x0, float), psi)
    if not r.success:
        raise SolveError(f"V_N(x0) solve failed: {r.status}")
    return bool(r.value <= cert.sublevel), float(r.value)


def validate_horizon_certificate(cert: HorizonCertificate, n_states: int = 12, seed: int = 0,
                                 psi: float = 0.0, solver: str = "cyipopt",
                                 solver_options: dict | None = None) -> ValidationReport:
    """Sample ``n_states`` states (half on the border V_N = c_ℓ) and check the certificate."""
    vals = _Values(cert, solver, solver_options)
    spec, N, level = vals.spec, cert.N, cert.sublevel
    Q, R, ue = spec.Q, spec.R, spec.vehicle.u_e
    L = np.linalg.cholesky(Q)
    rng = np.random.default_rng(seed)
    worst_rdp, worst_rdp_x = np.inf, np.zeros(6)
    worst_g, worst_k, worst_g_x = np.inf, 0, np.zeros(6)
    max_ratio = 0.0
    for n in range(n_states):
        d = rng.standard_normal(6)
        d = np.linalg.solve(L.T, d / np.linalg.norm(d))          # dᵀQd = 1
        target = level if n % 2 == 0 else level * rng.uniform(0.05, 0.9)
        s = np.sqrt(target)                                       # V_N >= ℓ* = s², so start inside
        for _ in range(30):
            rN = vals.solve(N, s * d, psi)
            ratio = rN.value / target
            if 0.995 <= ratio <= 1.0:
                break
            s *= min(1.5, max(0.5, 0.999 / np.sqrt(ratio)))
        if rN.value > level:                                      # keep only states inside the set
            s *= np.sqrt(level / rN.value) * 0.999
            rN = vals.solve(N, s * d, psi)
        x = s * d
        max_ratio = max(max_ratio, rN.value / level)
        lstar = float(quadratic_form(x, Q))
        u0 = rN.u[0]
        xp = step(x, u0, psi, spec.vehicle)
        Vp = vals.solve(N, xp, psi).value
        m = (rN.value - cert.alpha_lp * float(stage_cost(x, u0, Q, R, ue)) - Vp) / lstar
        if m < worst_rdp:
            worst_rdp, worst_rdp_x = m, x.copy()
        for k in range(1, N + 1):
            Vk = rN.value if k == N else vals.solve(k, x, psi).value
            mk = (cert.gammas[k - 1] * lstar - Vk) / lstar
            if mk < worst_g:
                worst_g, worst_k, worst_g_x = mk, k, x.copy()
    return ValidationReport(n_states, float(worst_rdp), worst_rdp_x, float(worst_g), worst_k, worst_g_x, float(max_ratio))
