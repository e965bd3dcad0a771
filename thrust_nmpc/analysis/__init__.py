"""Analyses: the numerical validation of horizon certificates
(:mod:`.horizon_validation`), feasibility from a state (:mod:`.feasibility`: Remark 2 and the
classification of states in or outside X_N), and the inner loop identified from a log
(:mod:`.identification`)."""

from .._lazy import lazy_exports

_EXPORTS = {
    "ValidationReport": ".horizon_validation", "covers": ".horizon_validation",
    "validate_horizon_certificate": ".horizon_validation",
    "minimal_feasible_horizon": ".feasibility", "terminal_reachability": ".feasibility",
    "classify_feasibility": ".feasibility", "Feasibility": ".feasibility",
    "identify": ".identification", "fit_first_order": ".identification", "AxisFit": ".identification",
    "step_times": ".identification",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
