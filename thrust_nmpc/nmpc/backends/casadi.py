"""The compiled CasADi backend (``casadi_ipopt``, ``casadi_fatrop``; the SQP backends of
:mod:`.casadi_sqp` and :mod:`.casadi_rti` are its subclasses): the NMPC problem's Pyomo model built
and converted to CasADi once (:mod:`.casadi_nlp`), solved by IPOPT bundled with CasADi or by fatrop
(which needs the stage-wise structure of the NMPC problems).  Each solve writes the measurement
(x_k, ψ) into the NLP's parameter vector directly (nothing is read from Pyomo on the hot path) and
starts from the shifted previous plan and multipliers (:mod:`..warmstart`); every solve runs under
:func:`~.interruptible.interruptible` (Ctrl-C is not lost in CasADi).  The same solvers through
``SolverFactory`` (rebuild mode): :mod:`.casadi_plugins`.
"""

from __future__ import annotations

import time

import numpy as np
import pyomo.environ as pyo

from ..problem import NMPCProblem
from ..pyomo_model import build_model
from ..result import SolveResult
from ..warmstart import cold_start, shift_plan
from .compiled_nlp import CompiledNLP, NLPSolution
from .interruptible import interruptible, raise_if_interrupted

__all__ = ["CompiledBackend"]


class CompiledBackend:
    """The persistent path of ``casadi_ipopt`` and ``casadi_fatrop`` (module doc); subclasses change
    ``compiled_class`` (:mod:`.casadi_sqp`).  Built by the registry (:func:`~..registry.make_backend`),
    which has checked the solver's availability and the options."""

    name = "casadi-compiled"
    compiled_class = CompiledNLP

    def __init__(self, problem: NMPCProblem, solver: str, options: dict):
        if not solver.startswith("casadi_"):
            raise ValueError(f"CompiledBackend serves casadi_ipopt and casadi_fatrop, not {solver!r}")
        t0 = time.perf_counter()
        self.problem = problem
        self.vehicle = problem.design.spec.vehicle
        self.pyomo_model = build_model(problem, np.zeros(problem.nx), 0.0)
        self.compiled = c = self.compiled_class(self.pyomo_model, solver[len("casadi_"):], dict(options), warm=True)
        nlp = c.nlp
        self._pval = np.array([pyo.value(po) for po in nlp.param_objs], float)
        self._ix0 = np.array([nlp.param_index(self.pyomo_model.x0[j]) for j in range(problem.nx)])
        self._ipsi = nlp.param_index(self.pyomo_model.psi)
        self.reset()
        self.setup_s = time.perf_counter() - t0

    def reset(self) -> None:
        self._X = self._U = self._lam_g = self._lam_x = None

    @property
    def _w(self):
        """The last successful plan (None before the first): the warm start."""
        return None if self._X is None else self.compiled.nlp.pack(self._X, self._U)

    def _shifted(self, psi):
        """The previous solution shifted by one stage (:mod:`..warmstart`): (w, λ_g, λ_x), x(0)
        the shifted plan's (the prediction of the measurement)."""
        nlp = self.compiled.nlp
        Xs, Us = shift_plan(self._X, self._U, psi, self.problem)
        lam_g, lam_x = nlp.shift_duals(self._lam_g, self._lam_x)
        return nlp.pack(Xs, Us), lam_g, lam_x, Xs[0]

    def _start(self, x, psi, guess=None):
        nlp = self.compiled.nlp
        if self._X is None or guess is not None:
            X, U = cold_start(self.problem, x, psi) if guess is None else guess
            X = np.array(X, float)
            X[0] = x
            return nlp.pack(X, U), None, None
        w, lam_g, lam_x, _ = self._shifted(psi)
        if not nlp.eliminated_x0:
            w[nlp.ix[0]] = x
        return w, lam_g, lam_x

    def _parameters(self, x, psi) -> np.ndarray:
        """The NLP parameter vector of the measurement (x_k, ψ)."""
        pval = self._pval
        pval[self._ix0] = x
        pval[self._ipsi] = psi
        return pval

    def _crashed(self, exc, prepare_s, solve_s) -> SolveResult:
        pr = self.problem
        return SolveResult(False, "crashed", -1, np.full((pr.N, pr.model.nu), np.nan),
                           np.full((pr.N + 1, pr.nx), np.nan), prepare_s=prepare_s, solve_s=solve_s,
                           message=f"{type(exc).__name__}: {exc}")

    def _result(self, sol: NLPSolution, x, prepare_s: float, solve_s: float, success=None) -> SolveResult:
        """The :class:`SolveResult` of a solution from the measurement x; a successful one becomes
        the next warm start."""
        ok = sol.ok if success is None else success
        X, U = self.compiled.nlp.unpack(sol.w, x)
        if ok:
            self._X, self._U, self._lam_g, self._lam_x = X, U, sol.lam_g, sol.lam_x
        return SolveResult(ok, sol.status, sol.iterations, U, X, value=sol.f if ok else float("nan"),
                           prepare_s=prepare_s, solve_s=solve_s, message=sol.message)

    def solve(self, x: np.ndarray, psi: float, guess=None) -> SolveResult:
        t0 = time.perf_counter()
        pval = self._parameters(x, psi)
        w0, lg, lx = self._start(x, psi, guess)
        t1 = time.perf_counter()
        try:
            with interruptible() as interrupt:
                sol = self.compiled.solve(w0, pval, lg, lx)
        except Exception as exc:        # a crashed solve is reported, never used
            raise_if_interrupted(interrupt)
            return self._crashed(exc, t1 - t0, time.perf_counter() - t1)
        raise_if_interrupted(interrupt)
        return self._result(sol, x, t1 - t0, time.perf_counter() - t1)


