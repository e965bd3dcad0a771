"""Numerical validation of u-NMPC horizon certificates by solving the u-NMPC (14)-(16).

For a :class:`~thrust_nmpc.horizon.HorizonCertificate` covering {x : V_N(x) <= c_ℓ}, sample
states inside it and on its border (V_N(x) = c_ℓ, found by rescaling a direction), and check

* the relaxed DP inequality  V_N(x⁺) <= V_N(x) − α_N ℓ(x, μ_N(x)),  x⁺ = f(x, μ_N(x));
* the growth bounds  V_k(x) <= γ_k ℓ*(x),  k = 1..N  (ℓ*(x) = xᵀQx).

Margins are divided by ℓ*(x) and reported at their worst.

**Global values by multistart.**  The u-NMPC problem has several local minima (and saddles) where
the state has a symmetry (docs/reproduction.md, "Local minima and saddles": at
x = (0, 0, 0, 0, 0, 1.138) IPOPT from the u_loc rollout stops at 2.19976, the minimum is 2.19076).
The inequalities above are statements about the optimal value function, and a local value that is
too high makes the check unsound where it sits on the left of an inequality: V_N(x) in the relaxed
DP inequality (a too-high V_N(x) would pass it falsely); on the right (V_N(x⁺), V_k(x) in the growth
bounds) it only makes the check conservative (a false failure).  Every value the checks use is
therefore the lowest over the cold start and ``starts`` perturbed starts
(:meth:`~thrust_nmpc.nmpc.solver.NMPCSolver.solve_multistart`), and μ_N(x) is the first input of
that lowest plan; the search for a state on the border V_N = c_ℓ uses single solves (with restarts)
and the chosen state is solved again by multistart.  Multistart is a heuristic, not a proof that a
value is global: the report says at how many sampled states it found a lower value than the single
start (``multistart_lowered``), which shows where the single solve would have been wrong.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..certificates.design import certify
from ..certificates.horizon import HorizonCertificate
from ..checks import integer
from ..checks import seed as check_seed
from ..errors import ParameterError, SolveError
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
    starts: int = 0               # perturbed starts of the multistart besides the cold start
    multistart_lowered: int = 0   # values the multistart found lower than the single start (by > 1e-7)

    @property
    def passed(self) -> bool:
        return self.worst_rdp_margin >= -1e-7 and self.worst_growth_margin >= -1e-7

    def to_dict(self) -> dict:
        return {"n_states": self.n_states, "worst_rdp_margin": self.worst_rdp_margin,
                "worst_rdp_x": self.worst_rdp_x.tolist(), "worst_growth_margin": self.worst_growth_margin,
                "worst_growth_k": self.worst_growth_k, "worst_growth_x": self.worst_growth_x.tolist(),
                "max_level_ratio": self.max_level_ratio, "starts": self.starts,
                "multistart_lowered": self.multistart_lowered, "passed": self.passed}


class _Values:
    """V_k(x) for k = 1..N (one persistent solver per horizon, every solve from a cold or perturbed
    start, never from another state's plan): single solves (with restarts) and the multistart
    lowest value (module doc)."""

    def __init__(self, cert: HorizonCertificate, solver: str, options: dict | None, starts: int = 4):
        spec = cert.spec.replace(scheme="u-nmpc")
        self.spec, self.starts, self.lowered, self.N = spec, starts, 0, cert.N
        self.solver, self.options = solver, dict(options or {})
        self._solvers: dict[int, NMPCSolver] = {}

    def solver_for(self, k: int) -> NMPCSolver:
        """The solver of V_k (built on first use)."""
        if k not in self._solvers:
            if not 1 <= k <= self.N:
                raise ParameterError(f"k={k} must be in 1..{self.N}")
            self._solvers[k] = NMPCSolver(NMPCProblem(certify(self.spec.replace(N=k))), self.solver, self.options,
                                          mode="persistent", restarts=2)
        return self._solvers[k]

    def solve(self, k: int, x, psi: float):
        """One solve from the cold start (restarted from perturbed starts on failure)."""
        sol = self.solver_for(k)
        sol.reset()
        r = sol.solve(x, psi)
        if not r.success:
            raise SolveError(f"V_{k} solve failed at x={np.asarray(x).tolist()}: {r.status}")
        return r

    def value(self, k: int, x, psi: float):
        """The lowest-value solve over the cold start and ``starts`` perturbed starts."""
        best, tries = self.solver_for(k).solve_multistart(x, psi, starts=self.starts)
        if not best.success:
            raise SolveError(f"V_{k} solve failed at x={np.asarray(x).tolist()} from every start: {best.status}")
        if tries[0].success and best.value < tries[0].value - 1e-7:
            self.lowered += 1
        return best


def covers(cert: HorizonCertificate, x0, psi: float = 0.0, solver: str = "cyipopt", starts: int = 4) -> tuple[bool, float]:
    """Is ``x0`` in the certified set {V_N <= c_ℓ}?  Returns (inside, V_N(x0)); V_N(x0) is the
    multistart lowest value (module doc)."""
    spec = cert.spec.replace(scheme="u-nmpc", N=cert.N)
    best, _ = NMPCSolver(NMPCProblem(certify(spec)), solver, mode="persistent").solve_multistart(
        np.asarray(x0, float), psi, starts=starts)
    if not best.success:
        raise SolveError(f"V_N(x0) solve failed from the cold start and {starts} perturbed starts: {best.status}")
    return bool(best.value <= cert.sublevel), float(best.value)


def validate_horizon_certificate(cert: HorizonCertificate, n_states: int = 12, seed: int = 0,
                                 psi: float = 0.0, solver: str = "cyipopt",
                                 solver_options: dict | None = None, starts: int = 4) -> ValidationReport:
    """Sample ``n_states`` states (half on the border V_N = c_ℓ) and check the certificate with the
    multistart values over ``starts`` perturbed starts (module doc; 0: single solves)."""
    starts = integer("starts", starts, low=0)
    n_states = integer("n_states", n_states, low=0)
    seed = check_seed("seed", seed)
    vals = _Values(cert, solver, solver_options, starts)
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
        x = s * d
        rN = vals.value(N, x, psi)                                # the global value (module doc)
        if rN.value > level:                                      # keep only states inside the set
            s *= np.sqrt(level / rN.value) * 0.999
            x = s * d
            rN = vals.value(N, x, psi)
        max_ratio = max(max_ratio, rN.value / level)
        lstar = float(quadratic_form(x, Q))
        u0 = rN.u[0]
        xp = step(x, u0, psi, spec.vehicle)
        Vp = vals.value(N, xp, psi).value
        m = (rN.value - cert.alpha_lp * float(stage_cost(x, u0, Q, R, ue)) - Vp) / lstar
        if m < worst_rdp:
            worst_rdp, worst_rdp_x = m, x.copy()
        for k in range(1, N + 1):
            Vk = rN.value if k == N else vals.value(k, x, psi).value
            mk = (cert.gammas[k - 1] * lstar - Vk) / lstar
            if mk < worst_g:
                worst_g, worst_k, worst_g_x = mk, k, x.copy()
    return ValidationReport(n_states, float(worst_rdp), worst_rdp_x, float(worst_g), worst_k, worst_g_x, float(max_ratio),
                            int(starts), vals.lowered)
