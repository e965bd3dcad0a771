"""The one set of solver defaults of the NMPC solve paths.

Every path solves to the same tolerance (1e-9) with IPOPT's bound relaxation off (so that u stays
in U (4)); the warm-started paths add IPOPT's warm-start options; the compiled CasADi paths pass
the same IPOPT options, and fatrop its own tolerance.  User options are merged over these.

IPOPT's "acceptable" level is tightened (:data:`IPOPT_ACCEPTABLE`): by default it admits a
constraint violation and a complementarity of 1e-2, here 1e-8, with the dual infeasibility at
1e-6 — so that a solve IPOPT ends at "Solved To Acceptable Level" has a plan that satisfies the
dynamics, the input bounds and the terminal constraint to 1e-8 and is optimal to 1e-6, and counts
as a success on every path (:mod:`.result`).  Such ends happen on degenerate steps (inputs at
their bounds with vanishing multipliers), where IPOPT's last digits converge slowly.

The SQP paths (``casadi_sqp``, ``casadi_sqp_rti``; :mod:`.backends.casadi_sqp`) converge to 1e-8 in
the primal infeasibility and the Lagrangian gradient (sqpmethod's own test, absolute, unscaled),
with complementarity checked to 1e-8 by thrust_nmpc, on QPs that HPIPM solves to residuals of
1e-10.  The QP residuals must be well below the SQP's: its multipliers are the last QP's, so its
test cannot pass below the QP tolerance.  1e-8 keeps the closed loop within 2e-9 of IPOPT's on
Scenarios 1-3 (``results/benchmark.md``) and takes one SQP iteration less than 1e-9 on Scenario 3
(its warm start's gradient error falls 0.2 -> 8e-5 -> 6e-9 -> 7e-12 over the iterations).
"""

from __future__ import annotations

#: IPOPT's acceptable level, tightened (module doc)
IPOPT_ACCEPTABLE = {"acceptable_tol": 1e-6, "acceptable_dual_inf_tol": 1e-6, "acceptable_constr_viol_tol": 1e-8,
                    "acceptable_compl_inf_tol": 1e-8, "acceptable_iter": 15}
#: IPOPT options of every path (rebuild, persistent, compiled)
IPOPT = {"tol": 1e-9, "max_iter": 500, "bound_relax_factor": 0.0, **IPOPT_ACCEPTABLE}
#: IPOPT output off
IPOPT_QUIET = {"print_level": 0, "sb": "yes"}
#: added on warm-started paths (persistent PyNumero/cyipopt and compiled casadi_ipopt)
IPOPT_WARM = {
    "mu_strategy": "adaptive",
    "warm_start_init_point": "yes",
    "warm_start_bound_push": 1e-9,
    "warm_start_bound_frac": 1e-9,
    "warm_start_slack_bound_push": 1e-9,
    "warm_start_slack_bound_frac": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
    "mu_init": 1e-5,
}
#: replaces IPOPT_WARM's entries for the first (cold) solve of a warm-started path
IPOPT_COLD = {"warm_start_init_point": "no", "mu_init": 0.1}
#: fatrop (through CasADi); user options for it are given as ``fatrop.NAME``.  fatrop's own
#: "acceptable" termination (a looser overall tolerance only) is switched off, so that it ends at
#: ``tol`` or fails: the acceptable level of the success rule is IPOPT's tightened one alone.
FATROP = {"tol": 1e-9, "print_level": 0, "acceptable_iter": 10**9}


#: CasADi's sqpmethod on the SQP paths (user options ``sqp.NAME``).  ``min_step_size`` is (almost)
#: off: near the solution of a long horizon (Scenario 2) a full step can be below sqpmethod's
#: default 1e-10 while the gradient test still needs one more iteration; the iteration limit and
#: the convergence check end such solves instead.
SQP = {"max_iter": 50, "tol_pr": 1e-8, "tol_du": 1e-8, "min_step_size": 1e-16, "print_header": False,
       "print_iteration": False, "print_status": False, "print_time": False}
#: HPIPM, the QP solver of the SQP paths (user options ``hpipm.NAME``): residual tolerances 1e-10
#: (module doc), at most 50 interior-point iterations per QP, its "robust" mode.  "speed" (no
#: iterative refinement) takes 20-25 % less time per QP on Scenarios 1-3 with the same closed
#: loops, but on the 7-state test model (tests/test_sqp.py) its QPs with the exact Hessian lead the
#: SQP to another, worse KKT point (V 0.846 instead of IPOPT's 0.827 at the third step): not the
#: default (docs/solvers.md)
HPIPM = {"mode": "robust", "iter_max": 50, "res_g_max": 1e-10, "res_b_max": 1e-10, "res_d_max": 1e-10,
         "res_m_max": 1e-10}
#: CasADi's HPIPM interface bounds every variable and replaces infinite bounds of the QP step by
#: ±this (user option ``hpipm.inf``).  CasADi's default 1e8 makes HPIPM's residuals stall above
#: 1e-10 (it ends at its iteration limit); 1e4 (m, m/s) is never active in a step of these NMPC
#: problems, and a step that reaches it, or a multiplier on it, fails the convergence check.
HPIPM_INF = 1e4
#: Hessian of the SQP paths: "exact" (regularised only when a solve fails with it), "convexified"
#: or "gauss-newton" (:mod:`.backends.casadi_sqp`; user option ``hessian``)
SQP_HESSIAN = "exact"
#: the converged SQP's warm steps by the direct HPIPM SQP (:class:`~.backends.casadi_sqp.StagewiseSQP`:
#: HPIPM called directly, hot-started QPs), sqpmethod for cold starts and when it does not converge
#: (user option ``direct``)
SQP_DIRECT = True
#: QPs the direct HPIPM SQP may take before the step goes to sqpmethod (user option ``direct.max_qp``)
SQP_DIRECT_MAX_QP = 8
#: HPIPM iterations of a hot-started QP before it is solved again from HPIPM's own initial point
#: (user option ``direct.hot_iter_max``)
HPIPM_HOT_ITER_MAX = 10
#: complementarity tolerance of the SQP convergence check (user option ``tol_compl``)
SQP_COMPLEMENTARITY = 1e-8
#: an RTI plan violating the NLP's constraints (the dynamics defect of its linearisation) by more
#: than this fails the step (user option ``rti.max_defect``)
RTI_MAX_DEFECT = 1e-2


def ipopt_options(warm: bool, user: dict | None = None) -> dict:
    """IPOPT options of a path: the defaults, the warm-start ones when ``warm``, then ``user``."""
    return {**IPOPT, **IPOPT_QUIET, **(IPOPT_WARM if warm else {}), **(user or {})}


def solverfactory_options(solver: str, user: dict | None = None) -> dict:
    """Options given to ``SolverFactory(solver)``: IPOPT's defaults for the IPOPT interfaces
    (``ipopt`` has no ``print_level``/``sb`` through the shell), nothing for other solvers."""
    if solver == "cyipopt":
        return ipopt_options(False, user)
    if solver == "ipopt":
        return {**IPOPT, **(user or {})}
    return dict(user or {})
