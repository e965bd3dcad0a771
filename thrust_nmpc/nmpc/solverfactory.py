"""Pyomo's ``SolverFactory`` as the paths that go through it use it (rebuild mode, the generic
persistent path): one way to get a solver — its registry entry's plugin loaded, availability
checked with the entry's install hint, the user's options checked and merged over thrust_nmpc's
defaults (:mod:`.registry`) — and one way to solve a model, classify the outcome (:mod:`.result`)
and load the solution only when the solve succeeded."""

from __future__ import annotations

import logging

import pyomo.environ as pyo
from pyomo.opt import TerminationCondition as TC

from .._lazy import import_reference
from .registry import backend_entry, check_solver
from .result import SUCCESS


class _NoSolveTraceback(logging.Filter):
    """Pyomo's cyipopt interface logs a traceback (ERROR) for any exception in a solve before
    re-raising it; :func:`solve_model` reports such a solve as "crashed" with the exception's text,
    and Ctrl-C stops the command: the traceback is dropped."""

    def filter(self, record):
        return not str(record.msg).startswith("Exception encountered during cyipopt solve")


logging.getLogger("pyomo.contrib.pynumero.algorithms.solvers.cyipopt_solver").addFilter(_NoSolveTraceback())

#: Pyomo's TerminationCondition -> normalised status (the status map of the solvers without their
#: own: :data:`~.registry.SOLVERFACTORY`)
TERMINATION = {
    TC.optimal: "optimal", TC.locallyOptimal: "optimal", TC.globallyOptimal: "optimal",
    TC.maxIterations: "max_iterations", TC.maxTimeLimit: "max_time", TC.maxEvaluations: "max_iterations",
    TC.infeasible: "infeasible", TC.infeasibleOrUnbounded: "infeasible",
    TC.feasible: "acceptable", TC.minStepLength: "numerical_error", TC.unbounded: "diverging",
    TC.userInterrupt: "stopped", TC.noSolution: "restoration_failed", TC.invalidProblem: "error",
    TC.solverFailure: "numerical_error", TC.internalSolverError: "error", TC.error: "error",
}


def cyipopt_iterations(counter: dict) -> dict:
    """The ``solve`` keyword of Pyomo's cyipopt interface that counts IPOPT's iterations into
    ``counter["n"]`` (its results carry no iteration count)."""
    def cb(nlp, problem, alg_mod, iter_count, obj_value, inf_pr, inf_du, mu, d_norm,
           regularization_size, alpha_du, alpha_pr, ls_trials):   # Pyomo >= 6.8 inspects the arity
        counter["n"] = int(iter_count)
        return True
    return {"intermediate_callback": cb}


def get_solver(name: str, options: dict | None = None, mode: str = "rebuild"):
    """``SolverFactory(name)`` for a path of ``mode``, with thrust_nmpc's defaults merged under
    ``options``, or a :class:`SolveError` saying how to get the solver; ``options`` are checked first
    (a :class:`ParameterError` names a bad one).  Everything comes from the solver's registry entry
    (:func:`~.registry.backend_entry`)."""
    check_solver(name, mode)
    entry = backend_entry(name)
    entry.load_plugin()
    opt = pyo.SolverFactory(name)
    user = entry.check_options(options or {})
    store = opt.config.options if hasattr(opt, "config") and hasattr(opt.config, "options") else opt.options
    for k, v in {**entry.default_options(mode), **user}.items():
        store[k] = v
    return opt


def solve_model(opt, solver: str, model) -> tuple[bool, str, int, str]:
    """Solve ``model`` with ``opt``; load the solution only on success.

    Returns (success, normalised status, iterations, message).  A solver that raises is reported as
    status "crashed" with the exception's text, never propagated and never used."""
    count = {"n": -1}
    entry = backend_entry(solver)
    kwargs = import_reference(entry.iteration_hook)(count) if entry.iteration_hook is not None else {}
    try:
        res = opt.solve(model, load_solutions=False, **kwargs)
    except Exception as exc:
        return False, "crashed", count["n"], f"{type(exc).__name__}: {exc}"
    message = getattr(res.solver, "message", "") or ""
    message = message.decode(errors="replace") if isinstance(message, bytes) else str(message)
    message = message.replace("\\x3a", ":")          # the NL/SOL interface escapes ':' in solver messages
    # the solver's own return code, when its Pyomo interface gives one (cyipopt: IPOPT's), read with
    # the solver's own status map; otherwise Pyomo's termination condition
    code = getattr(res.solver, "return_code", None)
    own = entry.statuses is not None and import_reference(entry.statuses) is not TERMINATION
    if own and isinstance(code, int) and not isinstance(code, bool):
        status = entry.status(code)
    else:
        status = TERMINATION.get(res.solver.termination_condition, "error")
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
