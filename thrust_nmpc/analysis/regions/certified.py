"""The certified region of u-NMPC: the sublevel set {V_N <= c_ℓ} a horizon certificate covers
(:func:`certified_set`), V_N solved at each point from several starts (the lowest value kept: a
symmetric KKT point can be a saddle), on a slice or bisected along rays."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ...campaigns.cache import worker_cached
from ...campaigns.engine import Campaign, Task
from ...checks import integer
from ...errors import ParameterError
from ...nmpc.problem import NMPCProblem
from .bisection import bisect_radius
from .geometry import SliceGrid, check_directions, ray_columns, state_columns
from .records import campaign_spec


@dataclass(frozen=True)
class CertifiedSet:
    """The set {V_N <= ``level``} a u-NMPC horizon certificate covers at horizon ``N`` (``level``
    None: α_N <= 0, the certificate does not certify N); ``alpha`` = α_N, ``N_min`` the smallest
    certified horizon of that certificate, ``source`` what it is."""

    N: int
    level: float | None
    alpha: float
    N_min: int | None
    source: str

    @property
    def certified(self) -> bool:
        return self.level is not None


CERTIFICATES = ("growth", "optimized", "paper")


def certified_set(design, N: int, certificate: str = "growth") -> CertifiedSet:
    """The certified set of the u-NMPC of ``design`` at horizon N.  For the paper's designs
    (:mod:`thrust_nmpc.certificates.horizon`): ``growth`` — the growth bound with the design's own
    gains and M; ``optimized`` — the growth bound with the gains and M that maximise c_ℓ at N
    (``thrust-nmpc tune optimize --bound growth --horizon N``, :func:`~thrust_nmpc.certificates.
    optimize.optimize_certificate`); ``paper`` — the paper's bound (43)-(49), c of (43), N_U of (20).
    V_N itself does not depend on them (u-NMPC has no terminal
    ingredients), so both sets are sublevel sets of the same function.  For an inner-loop-aware
    design: its relaxed-DP certificate (:mod:`thrust_nmpc.certificates.flight`)."""
    from ...certificates.horizon import horizon_certificate
    if certificate not in CERTIFICATES:
        raise ParameterError(f"certificate={certificate!r} is not one of {CERTIFICATES}")
    N = integer("N", N, low=2)                 # relaxed dynamic programming needs N >= 2
    if design.carries_horizon_certificate:
        c = design.horizon_certificate(int(N))
        return CertifiedSet(c.N, c.level, c.alpha, c.N_min, c.source)
    spec = design.spec.replace(scheme="u-nmpc")
    if certificate in ("growth", "paper"):
        c = horizon_certificate(spec, certificate, N=int(N))
        src = (f"{certificate} bound, the design's gains (k1 = {float(spec.gains.K1[0]):.4g}, "
               f"k2 = {float(spec.gains.K2[0]):.4g})")
    else:
        from ...certificates.optimize import optimize_certificate
        c = optimize_certificate(spec, "growth", horizon=int(N)).certificate
        src = (f"growth bound, optimised at N = {N} (k1 = {float(c.spec.gains.K1[0]):.4g}, "
               f"k2 = {float(c.spec.gains.K2[0]):.4g}, tune optimize --bound growth --horizon {N})")
    return CertifiedSet(int(N), c.sublevel if c.certified else None, float(c.alpha), c.N_min, src)


def _value_solver(problem: NMPCProblem, solver: str):
    """One compiled solver per (problem, solver) in each worker process (building it is the slow
    part; every solve of :func:`value_points` starts from its own guesses)."""
    from ...nmpc.solver import NMPCSolver
    return worker_cached("value-solver", (problem, solver), lambda: NMPCSolver(problem, solver, {}))


def value_points(problem: NMPCProblem, psi: float, points, level: float, solver: str = "casadi_sqp",
                 starts: int = 4) -> list[dict]:
    """V_N at each state (u-NMPC), the lowest value over the cold start and ``starts`` perturbed
    starts (:meth:`~thrust_nmpc.nmpc.solver.NMPCSolver.solve_multistart`: a symmetric KKT point
    can be a saddle), and whether V_N <= ``level`` (c_ℓ)."""
    s = _value_solver(problem, solver)
    names = problem.model.state_names
    rows = []
    for x in np.asarray(points, float):
        t0 = time.perf_counter()
        best, every = s.solve_multistart(x, psi, starts)
        cold = every[0]
        rows.append({**state_columns(names, x), "psi": psi, "certified": bool(best.success and best.value <= level),
                     "V": best.value if best.success else float("nan"), "level": level, "status": best.status,
                     "V_cold": cold.value if cold.success else float("nan"),
                     "starts_ok": sum(r.success for r in every), "seconds": time.perf_counter() - t0})
    return rows


def value_slice_campaign(problem: NMPCProblem, grid: SliceGrid, level: float, solver: str = "casadi_sqp",
                         name: str | None = None, starts: int = 4) -> Campaign:
    """{V_N <= level} on a slice: one task per grid line (:func:`value_points`)."""
    m = problem.model
    tasks = [Task(f"{grid.label}/line{j:04d}", value_points, (problem, grid.psi, X, level, solver, starts))
             for j, X in enumerate(grid.lines(m.state_names, m.x_e))]
    return Campaign(name or f"certified-{grid.label}", tasks, campaign_spec(problem, grid=grid, level=level, solver=solver,
                                                                     starts=starts))


def value_ray(problem: NMPCProblem, psi: float, direction, level: float, r_max: float, tol: float,
              solver: str = "casadi_sqp", index: int = 0, starts: int = 4) -> dict:
    """Bisection of the radius of {V_N <= level} along x_e + r·direction (:func:`bisect_radius`:
    sets far smaller than ``tol`` are resolved to 2 %)."""
    d = np.asarray(direction, float)
    x_e = problem.model.x_e
    t0 = time.perf_counter()
    lo, hi, n = bisect_radius(
        lambda r: value_points(problem, psi, [x_e + r * d], level, solver, starts)[0]["certified"], r_max, tol)
    return {"ray": int(index), **ray_columns(problem.model.state_names, d), "psi": psi, "radius": lo,
            "radius_out": hi, "level": level, "solves": n, "seconds": time.perf_counter() - t0}


def value_ray_campaign(problem: NMPCProblem, directions, level: float, r_max: float = 2.0, tol: float = 0.005,
                       psi: float = 0.0, solver: str = "casadi_sqp", name: str = "rays-certified",
                       starts: int = 4) -> Campaign:
    """{V_N <= level} along rays (state-space directions (n, nx))."""
    D = check_directions(directions, problem.model.nx)
    tasks = [Task(f"ray{i:06d}", value_ray, (problem, psi, d, level, r_max, tol, solver), {"index": i, "starts": starts})
             for i, d in enumerate(D)]
    return Campaign(name, tasks, campaign_spec(problem, directions=D, level=level, r_max=r_max, tol=tol, solver=solver,
                                       starts=starts))
