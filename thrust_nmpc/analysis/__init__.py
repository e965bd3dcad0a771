"""Analyses that solve NMPC problems: the numerical validation of horizon certificates
(:mod:`.horizon_validation`) and feasibility from a state (:mod:`.feasibility`: Remark 2 and the
classification of states in or outside X_N)."""

from .._lazy import lazy_exports

_EXPORTS = {
    "ValidationReport": ".horizon_validation", "covers": ".horizon_validation",
    "validate_horizon_certificate": ".horizon_validation",
    "minimal_feasible_horizon": ".feasibility", "terminal_reachability": ".feasibility",
    "classify_feasibility": ".feasibility", "Feasibility": ".feasibility",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
