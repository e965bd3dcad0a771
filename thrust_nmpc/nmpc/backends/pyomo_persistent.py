"""The generic ``persistent`` path for any ``SolverFactory`` solver without a dedicated backend:
one Pyomo model per run, its mutable x0 and ψ updated and its variables warm-started from the
shifted previous plan (:mod:`..warmstart`) before each solve."""

from __future__ import annotations

import time

import numpy as np

from ..problem import NMPCProblem
from ..pyomo_model import build_model, set_measurement, warm_start
from ..result import SolveResult
from ..solverfactory import get_solver, solve_model
from ..warmstart import cold_start, shift_plan
from .rebuild import result_from_model


class PyomoPersistentBackend:
    name = "pyomo-persistent"

    def __init__(self, problem: NMPCProblem, solver: str, options: dict):
        t0 = time.perf_counter()
        self.problem, self.solver_name = problem, solver
        self.opt = get_solver(solver, options, mode="persistent")
        self.pyomo_model = build_model(problem, np.zeros(problem.nx), 0.0)
        self._last: SolveResult | None = None
        self.setup_s = time.perf_counter() - t0

    def reset(self) -> None:
        self._last = None

    def solve(self, x: np.ndarray, psi: float, guess=None) -> SolveResult:
        t0 = time.perf_counter()
        m = self.pyomo_model
        set_measurement(m, x, psi)
        if guess is not None:
            xs, us = guess
        elif self._last is not None:
            xs, us = shift_plan(self._last.x, self._last.u, psi, self.problem)
        else:
            xs, us = cold_start(self.problem, x, psi)
        xs = np.array(xs, float)
        xs[0] = x
        warm_start(m, xs, us)
        t1 = time.perf_counter()
        ok, status, iters, msg = solve_model(self.opt, self.solver_name, m)
        t2 = time.perf_counter()
        out = result_from_model(m, self.problem, ok, status, iters, msg, t1 - t0, t2 - t1)
        if ok:
            self._last = out
        return out
