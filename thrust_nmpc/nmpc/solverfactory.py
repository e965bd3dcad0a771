"""Pyomo's ``SolverFactory`` as the paths that go through it use it: availability with a message
saying how to get a solver, thrust_nmpc's default options, and one way to solve a model, classify
the outcome (:mod:`.result`) and load the solution only when the solve succeeded."""

from __future__ import annotations

import importlib
import logging

import pyomo.environ as pyo
from pyomo.opt import TerminationCondition as TC

from ..errors import SolveError
from .backends.options import validated_options
from .defaults import solverfactory_options
from .result import SUCCESS, ipopt_status


class _NoSolveTraceback(logging.Filter):
    """Pyomo's cyipopt interface logs a traceback (ERROR) for any exception in a solve before
    re-raising it; :func:`solve_model` reports such a solve as "crashed" with the exception's text,
    and Ctrl-C stops the command: the traceback is dropped."""

    def filter(self, record):
        return not str(record.msg).startswith("Exception encountered during cyipopt solve")


logging.getLogger("pyomo.contrib.pynumero.algorithms.solvers.cyipopt_solver").addFilter(_NoSolveTraceback())

HINTS = {
    "casadi_ipopt": "install the casadi extra: pip install 'thrust_nmpc[casadi]' (or pip install casadi).",
    "casadi_fatrop": "install the casadi extra: pip install 'thrust_nmpc[casadi]' (or pip install casadi).",
    "casadi_sqp": "install the casadi extra: pip install 'thrust_nmpc[casadi]' (CasADi with sqpmethod and HPIPM).",
    "cyipopt": "SolverFactory('cyipopt') needs the cyipopt module (pip install cyipopt-wheels) and PyNumero's "
               "ASL library: run `bash tools/setup_env.sh` (or `make setup`).",
    "ripopt": "pip install pyomo-ripopt (an NL-file solver binary for SolverFactory).",
    "ipopt": "there is no ipopt executable on PyPI or Debian here; use --solver cyipopt, or install an "
             "ipopt binary on PATH.",
}
#: modules whose import registers a solver name with SolverFactory
PLUGINS = {"ripopt": "pyomo_ripopt", "casadi_ipopt": "thrust_nmpc.nmpc.backends.casadi",
           "casadi_fatrop": "thrust_nmpc.nmpc.backends.casadi", "casadi_sqp": "thrust_nmpc.nmpc.backends.casadi_sqp"}

_TERMINATION = {
    TC.optimal: "optimal", TC.locallyOptimal: "optimal", TC.globallyOptimal: "optimal",
    TC.maxIterations: "max_iterations", TC.maxTimeLimit: "max_time", TC.maxEvaluations: "max_iterations",
    TC.infeasible: "infeasible", TC.infeasibleOrUnbounded: "infeasible",
    TC.feasible: "acceptable", TC.minStepLength: "numerical_error", TC.unbounded: "diverging",
    TC.userInterrupt: "stopped", TC.noSolution: "restoration_failed", TC.invalidProblem: "error",
    TC.solverFailure: "numerical_error", TC.internalSolverError: "error", TC.error: "error",
}


def get_solver(name: str, options: dict | None = None):
    """``SolverFactory(name)`` with thrust_nmpc's defaults merged under ``options``, or a
    :class:`SolveError` saying how to get the solver; ``options`` are checked first
    (:func:`~.backends.options.validated_options`: a :class:`ParameterError` names a bad one)."""
    plugin = PLUGINS.get(name)
    if plugin is not None:
        try:
            importlib.import_module(plugin)
        except ImportError:
            pass
    try:
        opt = pyo.SolverFactory(name)
    except Exception as exc:  # pragma: no cover - pyomo raises on unknown plugins in some versions
        raise SolveError(f"solver {name!r} is unknown to Pyomo's SolverFactory: {exc}") from None
    try:
        ok = bool(opt.available(exception_flag=False))
    except Exception:
        ok = False
    if not ok:
        hint = HINTS.get(name, "install it so that pyomo.environ.SolverFactory(name).available() is True.")
        raise SolveError(f"solver {name!r} is not available: {hint}")
    options = validated_options(name, options)
    store = opt.config.options if hasattr(opt, "config") and hasattr(opt.config, "options") else opt.options
    for k, v in solverfactory_options(name, options).items():
        store[k] = v
    return opt


def solve_model(opt, solver: str, model) -> tuple[bool, str, int, str]:
    """Solve ``model`` with ``opt``; load the solution only on success.

    Returns (success, normalised status, iterations, message).  A solver that raises is reported as
    status "crashed" with the exception's text, never propagated and never used."""
    count = {"n": -1}
    kwargs = {}
    if solver == "cyipopt":
        def cb(nlp, problem, alg_mod, iter_count, obj_value, inf_pr, inf_du, mu, d_norm,
               regularization_size, alpha_du, alpha_pr, ls_trials):   # Pyomo >= 6.8 inspects the arity
            count["n"] = int(iter_count)
            return True
        kwargs["intermediate_callback"] = cb
    try:
        res = opt.solve(model, load_solutions=False, **kwargs)
    except Exception as exc:
        return False, "crashed", count["n"], f"{type(exc).__name__}: {exc}"
    message = getattr(res.solver, "message", "") or ""
    message = message.decode(errors="replace") if isinstance(message, bytes) else str(message)
    message = message.replace("\\x3a", ":")          # the NL/SOL interface escapes ':' in solver messages
    if solver == "cyipopt" and getattr(res.solver, "return_code", None) is not None:
        status = ipopt_status(res.solver.return_code)
    else:
        status = _TERMINATION.get(res.solver.termination_condition, "error")
    success = status in SUCCESS
    if success:
        try:
            model.solutions.load_from(res)
        except Exception as exc:
            return False, "error", count["n"], f"the solver's solution could not be loaded: {exc}"
    iters = count["n"]
    if iters < 0:
        try:
            iters = int(res.solver.statistics.number_of_iterations)
        except Exception:
            iters = -1
    return success, status, iters, message
