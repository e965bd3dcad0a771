"""Analyses: the numerical validation of horizon certificates
(:mod:`.horizon_validation`), the smallest horizon whose certified set provably contains given
states (:mod:`.covering`), feasibility from a state (:mod:`.feasibility`: Remark 2 and the
classification of states in or outside X_N), regions of attraction as campaigns (:mod:`.regions`:
X_N, the certified sets of u-NMPC, the empirical regions of closed loops), and the inner loop
identified from a log (:mod:`.identification`)."""

from .._lazy import lazy_exports

_EXPORTS = {
    "ValidationReport": ".horizon_validation", "covers": ".horizon_validation",
    "validate_horizon_certificate": ".horizon_validation",
    "covering_horizon": ".covering", "certificate_family": ".covering", "CertificateFamily": ".covering",
    "CoverResult": ".covering", "ValueEnclosure": ".covering", "value_enclosure": ".covering",
    "plan_cost": ".covering",
    "minimal_feasible_horizon": ".feasibility", "terminal_reachability": ".feasibility",
    "classify_feasibility": ".feasibility", "Feasibility": ".feasibility",
    "FeasibilityOracle": ".feasibility", "terminal_values": ".feasibility",
    "SliceGrid": ".regions", "slice_campaign": ".regions", "ray_campaign": ".regions",
    "ellipsoid_campaign": ".regions", "closed_loop_slice_campaign": ".regions",
    "closed_loop_ray_campaign": ".regions", "value_slice_campaign": ".regions", "value_ray_campaign": ".regions",
    "certified_set": ".regions", "CertifiedSet": ".regions", "region_plant": ".regions",
    "cross_check": ".regions", "random_directions": ".regions", "embed_directions": ".regions",
    "identify": ".identification", "fit_first_order": ".identification", "AxisFit": ".identification",
    "step_times": ".identification", "identify_log": ".identification", "fit_second_order": ".identification",
    "IdentificationReport": ".identification", "write_identified": ".identification",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
