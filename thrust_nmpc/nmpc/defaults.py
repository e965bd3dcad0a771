"""The one set of solver defaults of the NMPC solve paths (each solver's registry entry,
:class:`~thrust_nmpc.nmpc.registry.SolverBackend`, points at its function below).

Every path solves to the same tolerance (1e-9) with IPOPT's bound relaxation off (so that u stays
in U (4)); the warm-started paths add IPOPT's warm-start options; the compiled CasADi paths pass
the same IPOPT options, and fatrop its own tolerance.  User options are merged over these.

IPOPT's "acceptable" level is tightened (:data:`IPOPT_ACCEPTABLE`): by default it admits a
constraint violation and a complementarity of 1e-2, here 1e-8, with the dual infeasibility at
1e-6 — so that a solve IPOPT ends at "Solved To Acceptable Level" has a plan that satisfies the
dynamics, the input bounds and the terminal constraint to 1e-8 and is optimal to 1e-6, and counts
as a success on every path (:mod:`.result`).  Such ends happen on degenerate steps (inputs at
their bounds with vanishing multipliers), where IPOPT's last digits converge slowly.

The SQP paths (``casadi_sqp``, ``casadi_sqp_rti``) converge to 1e-8 in the primal infeasibility
and the Lagrangian gradient (sqpmethod's own test, absolute, unscaled), with complementarity
checked to 1e-8 by thrust_nmpc, on QPs that HPIPM solves to residuals of 1e-10.  The QP residuals
must be well below the SQP's: its multipliers are the last QP's, so its test cannot pass below
the QP tolerance.  Why these values, and what the others cost: docs/solvers.md ("Tolerances").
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
#: (module doc), at most 50 interior-point iterations per QP, its "robust" mode (why not "speed":
#: docs/solvers.md, "Tolerances")
HPIPM = {"mode": "robust", "iter_max": 50, "res_g_max": 1e-10, "res_b_max": 1e-10, "res_d_max": 1e-10,
         "res_m_max": 1e-10}
#: CasADi's HPIPM interface bounds every variable and replaces infinite bounds of the QP step by
#: ±this (user option ``hpipm.inf``; why not CasADi's 1e8: docs/solvers.md); a step that reaches
#: it, or a multiplier on it, fails the convergence check.
HPIPM_INF = 1e4
#: Hessian of the SQP paths: "exact" (regularised only when a solve fails with it), "convexified"
#: or "gauss-newton" (:mod:`.backends.sqp_options`; user option ``hessian``)
SQP_HESSIAN = "exact"
#: the converged SQP's warm steps by the direct HPIPM SQP (:class:`~.backends.stagewise_sqp.StagewiseSQP`:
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


def ipopt_defaults(mode: str) -> dict:
    """IPOPT's options through cyipopt and CasADi (``cyipopt``, ``casadi_ipopt``): warm-started in
    persistent mode, cold in rebuild mode."""
    return ipopt_options(mode == "persistent")


def ipopt_shell_defaults(mode: str) -> dict:
    """IPOPT's options through its executable (``ipopt``: no ``print_level``/``sb`` through the shell)."""
    return dict(IPOPT)


def fatrop_defaults(mode: str) -> dict:
    """fatrop's options, in the users' names (``fatrop.NAME``)."""
    return {f"fatrop.{k}": v for k, v in FATROP.items()}


def sqp_defaults(mode: str = "persistent") -> dict:
    """The SQP paths' options, in the users' names: sqpmethod's (``sqp.NAME``), HPIPM's
    (``hpipm.NAME``) and thrust_nmpc's own (``hessian``, ``tol_compl``, ``rti.max_defect``,
    ``direct``, ``direct.max_qp``, ``direct.hot_iter_max``)."""
    return {**{f"sqp.{k}": v for k, v in SQP.items()}, **{f"hpipm.{k}": v for k, v in HPIPM.items()},
            "hpipm.inf": HPIPM_INF, "hessian": SQP_HESSIAN, "tol_compl": SQP_COMPLEMENTARITY,
            "rti.max_defect": RTI_MAX_DEFECT, "direct": SQP_DIRECT, "direct.max_qp": SQP_DIRECT_MAX_QP,
            "direct.hot_iter_max": HPIPM_HOT_ITER_MAX}
