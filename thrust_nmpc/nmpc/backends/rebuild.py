"""The ``rebuild`` path (the paper's): a new Pyomo model at every solve, handed to any
``SolverFactory`` solver.  Its timings are the ones to compare with the paper's Table V."""

from __future__ import annotations

import time

import numpy as np
import pyomo.environ as pyo

from ..problem import NMPCProblem
from ..pyomo_model import build_model, plan, warm_start
from ..result import SolveResult
from ..solverfactory import get_solver, solve_model


class RebuildBackend:
    """Build, solve, read; nothing is kept between solves."""

    name = "rebuild"

    def __init__(self, problem: NMPCProblem, solver: str, options: dict):
        self.problem, self.solver_name = problem, solver
        self.opt = get_solver(solver, options, mode="rebuild")
        self.setup_s = 0.0

    def reset(self) -> None:
        """Nothing to drop: every solve starts cold."""

    def solve(self, x: np.ndarray, psi: float, guess=None) -> SolveResult:
        t0 = time.perf_counter()
        m = build_model(self.problem, x, psi)
        if guess is not None:
            warm_start(m, *guess)
        t1 = time.perf_counter()
        ok, status, iters, msg = solve_model(self.opt, self.solver_name, m)
        t2 = time.perf_counter()
        return result_from_model(m, self.problem, ok, status, iters, msg, t1 - t0, t2 - t1)


def result_from_model(m, problem: NMPCProblem, ok: bool, status: str, iters: int, msg: str,
                      prepare_s: float, solve_s: float) -> SolveResult:
    """The :class:`SolveResult` of a Pyomo model after :func:`~..solverfactory.solve_model`."""
    xs, us = plan(m)
    value = float(pyo.value(m.cost)) if ok else float("nan")
    return SolveResult(ok, status, iters, us, xs, value=value, prepare_s=prepare_s, solve_s=solve_s, message=msg)
