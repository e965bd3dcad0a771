"""The NMPC layer: the problem description (:mod:`.problem`) apart from the objects that solve it
(:mod:`.solver`; the solvers of :mod:`.registry`, one self-describing entry each, and their solve
paths in :mod:`.backends`), the Pyomo model factory (:mod:`.pyomo_model`), one result type and
success rule (:mod:`.result`), one set of solver defaults (:mod:`.defaults`), one warm-start shift
(:mod:`.warmstart`), and the :class:`Controller` of a user's loop.

Names are imported lazily: Pyomo is loaded when a solver is built, not by ``import``.  The
``SolverFactory`` plugins ``casadi_ipopt``, ``casadi_fatrop`` and ``casadi_sqp`` are registered with
Pyomo when the registry first needs one (or by ``import thrust_nmpc.nmpc.backends.casadi_plugins``)."""

from .._lazy import lazy_exports

_EXPORTS = {
    "Controller": ".controller", "StepInfo": ".controller",
    "ControllerSettings": ".settings", "settings_from_dict": ".settings", "LAWS": ".settings", "POLICIES": ".settings",
    "NMPCProblem": ".problem", "StateConstraints": ".problem", "check_terminal_set_in": ".problem",
    "model_for_design": ".problem", "DESIGNS": ".problem",
    "PredictionModel": ".prediction", "TranslationalModel": ".prediction", "InnerLoopModel": ".inner_loop_model",
    "StateEstimator": ".estimator", "estimator_settings": ".estimator", "ESTIMATOR_DEFAULTS": ".estimator",
    "check_measurement": ".problem",
    "build_model": ".pyomo_model", "set_measurement": ".pyomo_model", "plan": ".pyomo_model",
    "warm_start": ".pyomo_model",
    "NMPCSolver": ".solver", "SolveResult": ".result", "STATUSES": ".result",
    "MODES": ".registry", "make_backend": ".registry", "register_backend": ".registry",
    "registered_backends": ".registry", "SolverBackend": ".registry", "check_solver": ".registry",
    "backend_entry": ".registry", "check_solver_options": ".registry",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
