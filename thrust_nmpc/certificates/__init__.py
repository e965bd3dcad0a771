"""Stability certificates: the design-kind protocol every layer above uses (:mod:`.design_kind`),
Propositions 1-4 and Procedures 1-2 (:mod:`.design`), the terminal set
(:mod:`.ellipsoid`, :mod:`.terminal_set`), the numerical audit (:mod:`.audit`), Section V's tuning
(:mod:`.axis`, :mod:`.tuning`, :mod:`.optimize`) and the u-NMPC horizon certificates by relaxed
dynamic programming (:mod:`.horizon`) with proved lower bounds of the u-NMPC value
(:mod:`.value_bounds`); the inner-loop-aware designs' terminal ingredients and
horizon (:mod:`.flight`) and their audit (:mod:`.flight_audit`).  numpy/scipy only: nothing here
imports Pyomo."""

from .audit import AuditReport, CheckResult, audit_design, audit_margins
from .design import (SCHEMES, ControllerSpec, Design, certify, check_saturation_limits, contraction_rate,
                     design, gamma_matrix, horizon_bound, horizon_bound_array, largest_equal_saturation,
                     lyapunov_P, procedure_1, procedure_2, q_star, saturation_margins, terminal_radius_sq)
from .design_kind import CertifiedDesign, DesignSpec, SublevelCertificate
from .ellipsoid import Ellipsoid
from .flight import FlightDesign, FlightSpec, certify_flight, certify_spec, flight_verdict
from .flight_audit import audit_flight_design
from .horizon import (BOUNDS, DELTA_RULES, HorizonCertificate, LocalIngredients, alpha_closed_form, alpha_lp,
                      growth_gammas, horizon_certificate, local_ingredients, lyapunov_gamma, smallest_horizon)
from .optimize import AxisProblem, OptimizationResult, largest_level, optimize_certificate
from .terminal_set import AdmissibleLevel, admissible_level, gridded_admissible_delta, max_abs_uz
from .tuning import GridResult, certificate_closed_form, gamma2_mesh, grid_search
from .value_bounds import ValueLowerBound, stage_lower_bound, support_min, value_lower_bound

__all__ = [
    "CertifiedDesign", "DesignSpec", "SublevelCertificate",
    "SCHEMES", "ControllerSpec", "Design", "certify", "design", "procedure_1", "procedure_2",
    "saturation_margins", "check_saturation_limits", "largest_equal_saturation", "gamma_matrix",
    "lyapunov_P", "terminal_radius_sq", "contraction_rate", "q_star", "horizon_bound", "horizon_bound_array",
    "Ellipsoid", "AdmissibleLevel", "admissible_level", "gridded_admissible_delta", "max_abs_uz",
    "FlightSpec", "FlightDesign", "certify_flight", "certify_spec", "flight_verdict", "audit_flight_design",
    "AuditReport", "CheckResult", "audit_design", "audit_margins",
    "BOUNDS", "DELTA_RULES", "HorizonCertificate", "LocalIngredients", "horizon_certificate",
    "local_ingredients", "growth_gammas", "lyapunov_gamma", "alpha_lp", "alpha_closed_form",
    "smallest_horizon",
    "GridResult", "grid_search", "certificate_closed_form", "gamma2_mesh",
    "AxisProblem", "OptimizationResult", "optimize_certificate", "largest_level",
    "ValueLowerBound", "value_lower_bound", "stage_lower_bound", "support_min",
]
