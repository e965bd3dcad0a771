"""Feasibility of the NMPC-t problem from a given state: Remark 2 (Procedure 1, step 6).

Two questions, two problems:

* :func:`minimal_feasible_horizon` — the smallest N_T for which the NMPC-t problem (6)-(7) from x0
  is solved (the success rule of :mod:`thrust_nmpc.nmpc.result`): Remark 2's procedure;
* :func:`terminal_reachability` — min over admissible inputs of x(N)ᵀPx(N) (the phase-1 problem
  of the terminal constraint (7c)): x0 is N-step feasible exactly when this minimum is <= δ.  It
  has no terminal constraint and is well conditioned, so it cross-checks the first (the NMPC-t
  optimum at the smallest feasible horizon has its terminal constraint active, and IPOPT then needs
  hundreds of iterations).  The minimum is a local one (the problem is non-convex): a value <= δ
  proves feasibility (the plan is re-checked), a value > δ does not prove infeasibility.
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from ..model.dynamics import simulate
from ..nmpc.problem import NMPCProblem
from ..nmpc.solver import NMPCSolver
from ..simulation.scenario import Scenario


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


def terminal_reachability(design, x0, psi: float, N: int) -> tuple[float, np.ndarray]:
    """min_u x(N)ᵀPx(N) s.t. (1) from x0 and u(i) ∈ U (4): (value, the minimising inputs (N, 3)).
    The value is re-computed by simulating the inputs with the model (1)."""
    import pyomo.environ as pyo

    from ..nmpc.pyomo_model import build_model, plan
    from ..nmpc.solverfactory import get_solver, solve_model
    N = _check_N("N", N)
    m = build_model(NMPCProblem(design, N=N), np.asarray(x0, float), float(psi))
    if hasattr(m, "terminal"):
        m.terminal.deactivate()
        m.cost.deactivate()
        m.reach = pyo.Objective(expr=m.terminal_value)
    else:
        raise ParameterError("terminal_reachability needs an NMPC-t design (a terminal set X_f)")
    ok, status, _, msg = solve_model(get_solver("cyipopt", {"tol": 1e-10}), "cyipopt", m)
    if not ok:
        return float("nan"), np.full((N, 3), np.nan)
    _, U = plan(m)
    U = design.spec.vehicle.saturate(U)
    xN = simulate(x0, U, psi, design.spec.vehicle)[-1]
    return float(xN @ design.P @ xN), U
