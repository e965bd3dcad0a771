"""The ``SolverFactory`` plugins of the compiled CasADi paths: ``casadi_ipopt``, ``casadi_fatrop``
and ``casadi_sqp`` (the converged SQP; its real-time variant needs the previous step's state, which
a one-shot ``solve(model)`` does not have).  Importing this module registers them; the registry
does it (the ``plugin`` of their :class:`~thrust_nmpc.nmpc.registry.SolverBackend`) before
``SolverFactory`` is asked for one of them.

``SolverFactory("casadi_ipopt").solve(model)`` converts the model (a small cache keeps the last two
conversions, so that memory stays bounded when every solve brings a new model, as in rebuild
mode), starts from the model's current variable values, and returns Pyomo results that carry the
solution, so that both ``load_solutions=True`` and ``solve(load_solutions=False)`` +
``model.solutions.load_from(res)`` work as for Pyomo's own solvers.  Options: IPOPT's names,
``fatrop.NAME`` for fatrop, the SQP's for ``casadi_sqp`` (docs/solvers.md); they are checked when a
model is converted (:mod:`.options`).
"""

from __future__ import annotations

import time
from collections import OrderedDict

import numpy as np
from pyomo.core.base.label import NumericLabeler
from pyomo.core.base.symbol_map import SymbolMap
from pyomo.opt import Solution, SolverFactory, SolverResults, SolverStatus, TerminationCondition

from .casadi_nlp import CASADI_INSTALLED, casadi_module
from .casadi_sqp import CompiledSQP
from .compiled_nlp import CompiledNLP
from .interruptible import interruptible, raise_if_interrupted
from .options import validated_options

__all__ = ["CasadiSolver", "CasadiIpopt", "CasadiFatrop", "CasadiSqp"]


class CasadiSolver:
    """A Pyomo solver plugin on a compiled NLP (module doc); subclasses set ``plugin`` and
    ``compiled_class``."""

    plugin = "ipopt"
    compiled_class = CompiledNLP
    CACHE_SIZE = 2

    def __init__(self, **kwds):
        self.options = dict(kwds.get("options", {}))
        self._cache: OrderedDict = OrderedDict()

    def available(self, exception_flag: bool = False) -> bool:
        if not CASADI_INSTALLED and exception_flag:
            raise RuntimeError("casadi is not installed: pip install 'thrust_nmpc[casadi]'")
        return CASADI_INSTALLED and casadi_module().has_nlpsol(self.plugin)

    def license_is_valid(self) -> bool:
        return True

    def version(self):
        return tuple(int(x) for x in casadi_module().__version__.split(".")[:3]) if CASADI_INSTALLED else None

    def compiled(self, model) -> CompiledNLP:
        """The conversion of the Pyomo ``model`` (cached: the last ``CACHE_SIZE`` models)."""
        key = id(model)
        c = self._cache.get(key)
        if c is None or c.pyomo_model is not model:
            c = self.compiled_class(model, self.plugin, validated_options(f"casadi_{self.plugin}", self.options))
            self._cache[key] = c
            while len(self._cache) > self.CACHE_SIZE:
                self._cache.popitem(last=False)
        self._cache.move_to_end(key)
        return c

    def solve(self, model, load_solutions: bool = True, tee: bool = False, **kwds):
        c = self.compiled(model)
        w0, pval = c.nlp.model_values()
        t0 = time.perf_counter()
        try:
            with interruptible() as interrupt:
                sol = c.solve(w0, pval)
            ok, status, w, fval, iters, message = sol.ok, sol.status, sol.w, sol.f, sol.iterations, sol.message
        except Exception as exc:
            ok, status, w, fval, iters, message = False, "crashed", w0, float("nan"), -1, f"{type(exc).__name__}: {exc}"
        raise_if_interrupted(interrupt)
        wall = time.perf_counter() - t0
        res = SolverResults()
        res.solver.name = f"casadi_{self.plugin}"
        res.solver.wallclock_time = wall
        res.solver.message = message
        TC = TerminationCondition       # the inverse of solverfactory's map: the same status on both paths
        tc = {"optimal": TC.optimal, "acceptable": TC.feasible, "infeasible": TC.infeasible,
              "max_iterations": TC.maxIterations, "max_time": TC.maxTimeLimit, "diverging": TC.unbounded,
              "restoration_failed": TC.noSolution, "numerical_error": TC.solverFailure, "stopped": TC.userInterrupt,
              "invalid_option": TC.invalidProblem}.get(status, TC.error)
        res.solver.termination_condition = tc
        res.solver.status = SolverStatus.ok if ok else SolverStatus.warning
        res.problem.upper_bound = fval
        res.solver.statistics.number_of_iterations = iters
        if ok:
            pairs = list(zip(c.nlp.vars, w))
            if c.nlp.eliminated_x0:          # x(0) is the parameters' (CasadiNLP, layout "ocp")
                pairs += list(zip(c.nlp.x0_vars, np.array(c.nlp.x0_of_p(pval)).ravel()))
            if load_solutions:
                for v, val in pairs:
                    v.set_value(float(val), skip_validation=True)
            else:
                sm, labeler, soln = SymbolMap(), NumericLabeler("x"), Solution()
                soln.variable.update((sm.getSymbol(v, labeler), {"Value": float(val)}) for v, val in pairs)
                model.solutions.add_symbol_map(sm)
                res._smap_id = id(sm)
                res.solution.insert(soln)
        return res


@SolverFactory.register("casadi_ipopt", doc="IPOPT bundled with CasADi, on the model compiled once to CasADi")
class CasadiIpopt(CasadiSolver):
    plugin = "ipopt"


@SolverFactory.register("casadi_fatrop", doc="fatrop (CasADi), on the NMPC model compiled once to CasADi")
class CasadiFatrop(CasadiSolver):
    plugin = "fatrop"


@SolverFactory.register("casadi_sqp", doc="CasADi sqpmethod with HPIPM on the NMPC model compiled once to CasADi")
class CasadiSqp(CasadiSolver):
    """``SolverFactory("casadi_sqp")``: the converged SQP (options as for the backend)."""

    plugin = "sqp"
    compiled_class = CompiledSQP

    def available(self, exception_flag: bool = False) -> bool:
        if not CASADI_INSTALLED:
            return super().available(exception_flag)
        ca = casadi_module()
        return ca.has_nlpsol("sqpmethod") and ca.has_conic("hpipm")


def sqp_available() -> bool:
    """CasADi has sqpmethod and HPIPM (the SQP paths, also the real-time one)."""
    return CasadiSqp().available()
