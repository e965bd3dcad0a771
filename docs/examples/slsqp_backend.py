"""A new solver backend in one module: SciPy's SLSQP on the NMPC problem, by single shooting.

The worked example of docs/solvers.md ("Adding a backend"), run by tests/test_registry.py.  The
decision variables are the inputs u(0..N-1); the states are the prediction model's rollout from
the measurement, so the dynamics hold exactly and SLSQP sees the input bounds U (4) and, for
NMPC-t, the terminal constraint (7c) e(x(N))ᵀ P e(x(N)) <= δ (33).  Its warm start is the
project's shift (the previous plan shifted by one stage, completed by the local controller).

    import slsqp_backend            # registers solver "slsqp"
    ctrl = Controller(design, ControllerSettings(solver="slsqp"))

Not a fast path (finite-difference gradients, a Python rollout per evaluation): an example of the
registry's interface, usable for small horizons.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.optimize

from thrust_nmpc.checks import integer, number
from thrust_nmpc.errors import ParameterError
from thrust_nmpc.model.costs import stage_cost
from thrust_nmpc.nmpc.registry import SolverBackend, register_backend
from thrust_nmpc.nmpc.result import SolveResult
from thrust_nmpc.nmpc.warmstart import cold_start, shift_plan

#: SLSQP's exit modes -> thrust_nmpc's normalised statuses (thrust_nmpc.nmpc.result.STATUSES)
STATUSES = {0: "optimal", 4: "infeasible", 8: "numerical_error", 9: "max_iterations"}
#: thrust_nmpc's options for SLSQP (the user's are merged over them)
DEFAULTS = {"maxiter": 200, "ftol": 1e-12}


def check_options(options: dict) -> dict:
    """SLSQP's options: ``maxiter`` (an integer >= 1) and ``ftol`` (a number > 0)."""
    out = {}
    for name, value in options.items():
        if name == "maxiter":
            out[name] = integer("solver option maxiter", value, low=1)
        elif name == "ftol":
            out[name] = number("solver option ftol", value, low=0.0, low_open=True)
        else:
            raise ParameterError(f"solver option {name!r} is not an SLSQP option: use maxiter or ftol")
    return out


class SlsqpPath:
    """The persistent solve path: ``name``, ``setup_s``, ``solve(x, psi, guess)``, ``reset()``."""

    name = "scipy-slsqp"

    def __init__(self, problem, solver: str, options: dict):
        self.problem, self.options = problem, {**DEFAULTS, **options}
        self.setup_s = 0.0
        veh = problem.vehicle
        self.bounds = [(lo, up) for _ in range(problem.N) for lo, up in zip(veh.u_lower, veh.u_upper)]
        self.reset()

    def reset(self) -> None:
        self._plan = None                          # the last converged plan: the warm start

    def _rollout(self, U, x, psi):
        return self.problem.model.rollout_inputs(x, U.reshape(-1, 3), psi)

    def _cost(self, U, x, psi):
        pr, m = self.problem, self.problem.model
        X, U = self._rollout(U, x, psi), U.reshape(-1, 3)
        ref = np.zeros(m.nu)
        J = sum(stage_cost(m.deviation(X[i], psi), m.input_deviation(X[i], U[i], psi), pr.Q, pr.R, ref)
                for i in range(pr.N))
        return float(J) + (pr.terminal_value(X[-1], psi) if pr.terminal else 0.0)

    def solve(self, x, psi, guess=None) -> SolveResult:
        t0 = time.perf_counter()
        pr = self.problem
        if guess is not None:
            U0 = guess[1]
        elif self._plan is not None:
            U0 = shift_plan(*self._plan, psi, pr)[1]
        else:
            U0 = cold_start(pr, x, psi)[1]
        cons = []
        if pr.terminal:                            # (7c): δ − F(x(N)) >= 0
            def margin(U):
                return pr.delta - pr.terminal_value(self._rollout(U, x, psi)[-1], psi)
            cons.append({"type": "ineq", "fun": margin})
        t1 = time.perf_counter()
        res = scipy.optimize.minimize(self._cost, np.ravel(U0), args=(x, psi), method="SLSQP", bounds=self.bounds,
                                      constraints=cons, options=self.options)
        t2 = time.perf_counter()
        status = STATUSES.get(int(res.status), "error")
        U = res.x.reshape(-1, 3)
        X = self._rollout(res.x, x, psi)
        ok = status == "optimal"
        if ok:
            self._plan = (X, U)
        return SolveResult(ok, status, int(res.nit), U, X, value=float(res.fun) if ok else float("nan"),
                           prepare_s=t1 - t0, solve_s=t2 - t1, message=str(res.message))


# the one registration line
ENTRY = register_backend(SolverBackend(
    name="slsqp", summary="SciPy's SLSQP by single shooting (a worked example)", paths={"persistent": SlsqpPath},
    requires=("scipy",), install_hint="pip install scipy", options=check_options, defaults=DEFAULTS,
    statuses=STATUSES))
