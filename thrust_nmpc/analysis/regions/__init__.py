"""From where is it safe?  Regions of attraction of the paper's controllers (Remark 3) and of the
inner-loop-aware flight controllers, estimated by campaigns of independent tasks
(:mod:`thrust_nmpc.campaigns`).

**NMPC-t.**  By recursive feasibility (Theorem 1) its region of attraction is its feasible set
X_N: the states from which the N-step problem (6)-(7) with the terminal constraint x(N) ∈ X_f has
a solution.  Membership of each state is decided by
:class:`~thrust_nmpc.analysis.feasibility.FeasibilityOracle` (a verified plan: feasible; a
reachability proof: infeasible; else unknown), on the prediction model's own state (the
augmented state of the inner-loop-aware model: the attitude, thrust and bias states sit at their
rest value ``model.x_e`` unless a slice varies them).  Estimated by

* 2-D slices on a grid (:func:`slice_campaign`): two states vary, every other state sits at its
  rest value; one task per grid line, solved in order so that each state starts from its
  neighbour's plan and proof;
* bisection along rays x_e + r·d (:func:`ray_campaign`, :func:`bisect_radius`; random directions
  uniform on the unit sphere of chosen states, :func:`random_directions` and
  :func:`embed_directions`): per direction the largest radius with a verified plan (``radius``)
  and the smallest radius found outside (``radius_out``);
* an inner ellipsoid {e_xᵀPe_x <= λ} (X_f's shape on the rays' subspace, λ = κ·δ) fitted to the
  ray radii (:func:`inner_ellipsoid_level`) and verified by sampling (:func:`ellipsoid_campaign`).

**u-NMPC** (and u_loc alone, Scenario 4's controller).  The *empirical* region of attraction is
sampled by closed loops (:func:`closed_loop_slice_campaign`, :func:`closed_loop_ray_campaign`) on
the prediction model itself (:func:`region_plant`: model (1), or the inner-loop model's lags with
the inner loop at rest at t = 0): a state is ``converged`` when the run completes, every applied
input lies in U (4), and over its last ``settle_s`` seconds every state stays within ``tol`` of
x_e.  The *certified* region of a horizon certificate (:func:`certified_set`) is {V_N <= c_ℓ}
(:func:`value_slice_campaign`, :func:`value_ray_campaign`: V_N solved at each point from several
starts, the lowest value kept).

Every table has one row per point: the state coordinates named like the model's states, ``psi``,
a boolean ``feasible`` / ``converged`` / ``certified``, a status and the seconds spent.  What is
proved and what is sampled: ``docs/regions.md``.

Modules, one concept each: :mod:`.geometry` (states, slice grids, directions, X_f along a
direction), :mod:`.bisection` (a radius along a ray), :mod:`.feasible_set` (X_N of NMPC-t and its
cross-check), :mod:`.inner_ellipsoid` (an ellipsoid inside X_N, verified by sampling),
:mod:`.empirical` (closed loops), :mod:`.certified` (the sublevel sets of horizon certificates),
:mod:`.records` (campaign descriptions, area shares).  ``from thrust_nmpc.analysis import
regions`` gives every public name of them.
"""

from ..._lazy import lazy_exports

_EXPORTS = {
    "DEFAULT_HALF_WIDTH": ".geometry", "state_index": ".geometry", "SliceGrid": ".geometry",
    "random_directions": ".geometry", "embed_directions": ".geometry", "check_directions": ".geometry",
    "state_columns": ".geometry", "ray_columns": ".geometry", "deviation_direction": ".geometry",
    "terminal_set_radius": ".geometry", "ray_subspace": ".geometry",
    "bisect_radius": ".bisection",
    "area_fraction": ".records", "campaign_spec": ".records",
    "feasibility_line": ".feasible_set", "feasibility_ray": ".feasible_set", "feasibility_points": ".feasible_set",
    "slice_campaign": ".feasible_set", "ray_campaign": ".feasible_set", "cross_check": ".feasible_set",
    "inner_ellipsoid_level": ".inner_ellipsoid", "ellipsoid_samples": ".inner_ellipsoid",
    "ellipsoid_campaign": ".inner_ellipsoid", "EllipsoidCheck": ".inner_ellipsoid",
    "ellipsoid_check": ".inner_ellipsoid", "verified_level": ".inner_ellipsoid", "shrunk_level": ".inner_ellipsoid",
    "SHRINK": ".inner_ellipsoid",
    "region_plant": ".empirical", "FALLBACK_SOLVER": ".empirical", "closed_loop_point": ".empirical",
    "closed_loop_ray": ".empirical", "closed_loop_points": ".empirical", "closed_loop_slice_campaign": ".empirical",
    "closed_loop_ray_campaign": ".empirical", "check_settle": ".empirical",
    "CertifiedSet": ".certified", "CERTIFICATES": ".certified", "certified_set": ".certified",
    "value_points": ".certified", "value_ray": ".certified", "value_slice_campaign": ".certified",
    "value_ray_campaign": ".certified",
}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
