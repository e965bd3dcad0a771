"""Feasibility of the NMPC-t problem from a given state: Remark 2 (Procedure 1, step 6), and the
classification of a state as inside or outside the feasible set X_N (the region of attraction of
NMPC-t by recursive feasibility), telling "infeasible" from "the solver failed".

* :func:`minimal_feasible_horizon` — the smallest N_T for which the NMPC-t problem (6)-(7) from x0
  is solved (the success rule of :mod:`thrust_nmpc.nmpc.result`): Remark 2's procedure;
* :func:`terminal_reachability` — min over admissible inputs of x(N)ᵀPx(N) (the phase-1 problem of
  the terminal constraint (7c), with the state constraints kept): x0 is N-step feasible exactly
  when this minimum is <= δ.  It has no terminal constraint and is well conditioned, so it
  cross-checks the first (the NMPC-t optimum at the smallest feasible horizon has its terminal
  constraint active, and IPOPT then needs hundreds of iterations);
* :func:`classify_feasibility` — ``feasible`` (a plan re-simulated with the model: inputs in U,
  x(N) ∈ X_f), ``infeasible`` (proved by the reachability bound of
  :mod:`thrust_nmpc.nmpc.reachability`, no solver involved), or ``unknown`` (the phase-1 minimum
  found is above δ but it is a local minimum of a non-convex problem, or the solver failed): the
  reason says which.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..nmpc.problem import NMPCProblem, check_measurement
from ..nmpc.reachability import infeasibility_certificate
from ..nmpc.solver import NMPCSolver
from ..nmpc.warmstart import cold_start, perturbed_start
from ..simulation.scenario import Scenario

VERDICTS = ("feasible", "infeasible", "unknown")


def _check_N(name: str, N) -> int:
    if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 1:
        raise ParameterError(f"{name}={N!r} must be an integer >= 1")
    return int(N)


def minimal_feasible_horizon(scenario: Scenario, N_max: int = 50, solver: str = "cyipopt",
                             solver_options: dict | None = None) -> int | None:
    """Procedure 1 step 6 / Remark 2: smallest N_T (1..N_max) for which the first NMPC-t problem
    from ``scenario.x0`` is solved; None if none is."""
    if scenario.design.spec.scheme != "nmpc-t":
        raise ParameterError("minimal_feasible_horizon applies to NMPC-t designs (Remark 2)")
    N_max = _check_N("N_max", N_max)
    for N in range(1, N_max + 1):
        res = NMPCSolver(NMPCProblem(scenario.design, N=N), solver, dict(solver_options or {})).solve(
            scenario.x0, scenario.psi)
        if res.success:
            return N
    return None


def _phase1(problem: NMPCProblem, x0, psi: float, guess):
    """One phase-1 solve from ``guess``: (value of the re-simulated plan or nan, U, status)."""
    import pyomo.environ as pyo

    from ..nmpc.pyomo_model import build_model, plan, warm_start
    from ..nmpc.solverfactory import get_solver, solve_model
    m = build_model(problem, x0, psi)
    warm_start(m, *guess)
    m.terminal.deactivate()
    m.cost.deactivate()
    m.reach = pyo.Objective(expr=m.terminal_value)
    ok, status, _, _ = solve_model(get_solver("cyipopt", {"tol": 1e-10}), "cyipopt", m)
    if not ok:
        return float("nan"), None, status
    _, U = plan(m)
    veh = problem.vehicle
    U = veh.saturate(U)
    X = problem.model.rollout_inputs(x0, U, psi)
    if problem.state_constraints is not None and not problem.state_constraints.contains(X[1:]).all():
        return float("nan"), None, "state_constraints_violated"
    return float(X[-1] @ problem.P @ X[-1]), U, status


def terminal_reachability(design, x0, psi: float, N: int, starts: int = 0) -> tuple[float, np.ndarray]:
    """min_u x(N)ᵀPx(N) s.t. the model from x0 and u(i) ∈ U (4) (from the cold start and
    ``starts`` perturbed starts): (value, the minimising inputs (N, 3)); the value is re-computed
    by simulating the inputs with the model.  NaN when every solve failed."""
    problem = design if isinstance(design, NMPCProblem) else NMPCProblem(design, N=_check_N("N", N))
    if not problem.terminal:
        raise ParameterError("terminal_reachability needs an NMPC-t design (a terminal set X_f)")
    x0, psi = check_measurement(x0, psi, problem.nx)
    best, best_U = float("nan"), np.full((problem.N, 3), np.nan)
    guesses = [cold_start(problem, x0, psi)] + [perturbed_start(problem, x0, psi, a) for a in range(1, starts + 1)]
    for g in guesses:
        v, U, _ = _phase1(problem, x0, psi, g)
        if U is not None and not (v >= best):
            best, best_U = v, U
    return best, best_U


@dataclass(frozen=True, eq=False)
class Feasibility:
    """Whether x0 ∈ X_N (the feasible set of NMPC-t with horizon N and X_f).

    ``verdict`` ∈ {"feasible", "infeasible", "unknown"}; ``reason`` says on what it rests;
    ``margin``: δ − x(N)ᵀPx(N) of the verified plan (feasible), the separation gap of the
    reachability proof (infeasible), or δ − the lowest phase-1 value found (unknown, NaN when no
    solve succeeded); ``inputs``: the verified plan's inputs (feasible) or None; ``seconds``."""

    verdict: str
    reason: str
    margin: float
    inputs: np.ndarray | None
    seconds: float

    @property
    def feasible(self) -> bool:
        return self.verdict == "feasible"


def classify_feasibility(problem: NMPCProblem, x0, psi: float = 0.0, starts: int = 2) -> Feasibility:
    """Classify x0 for the NMPC-t problem ``problem`` (module doc)."""
    if not problem.terminal:
        raise ParameterError("classify_feasibility applies to NMPC-t problems (u-NMPC is feasible everywhere)")
    t0 = time.perf_counter()
    x0, psi = check_measurement(x0, psi, problem.nx)
    cert = infeasibility_certificate(problem, x0, psi)
    if cert is not None and cert.proven:
        return Feasibility("infeasible", "reachability bound: " + cert.explain(), cert.gap, None,
                           time.perf_counter() - t0)
    delta = problem.delta
    best, statuses = float("nan"), []
    guesses = [cold_start(problem, x0, psi)] + [perturbed_start(problem, x0, psi, a) for a in range(1, starts + 1)]
    for g in guesses:
        v, U, status = _phase1(problem, x0, psi, g)
        statuses.append(status)
        if U is not None and v <= delta:
            return Feasibility("feasible", f"plan verified by simulation: x(N)ᵀPx(N) = {v:.6g} <= δ = {delta:.6g}",
                               delta - v, U, time.perf_counter() - t0)
        if U is not None and not (v >= best):
            best = v
    if np.isfinite(best):
        reason = (f"phase-1 minimum found x(N)ᵀPx(N) = {best:.6g} > δ = {delta:.6g} from {len(guesses)} starts "
                  "(a local minimum: likely infeasible, not a proof)")
    else:
        reason = f"the phase-1 solves failed ({', '.join(statuses)})"
    return Feasibility("unknown", reason, delta - best, None, time.perf_counter() - t0)
