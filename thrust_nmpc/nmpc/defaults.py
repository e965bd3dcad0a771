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
