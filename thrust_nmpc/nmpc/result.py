"""The one result type of an NMPC solve, and the one rule that says whether a solve succeeded.

**Success rule (every solve path alike).**  A solve succeeds when its normalised status is in
:data:`SUCCESS`: ``optimal`` — the solver converged to the tolerance it was asked for (IPOPT
``Solve_Succeeded``, status 0, through cyipopt, Pyomo's ``SolverFactory`` or CasADi; fatrop's own
success; Pyomo's ``optimal``/``locallyOptimal``/``globallyOptimal`` for other ``SolverFactory``
solvers) — or ``acceptable``: IPOPT's ``Solved_To_Acceptable_Level`` under thrust_nmpc's tightened
acceptable level (:data:`~thrust_nmpc.nmpc.defaults.IPOPT_ACCEPTABLE`: constraints and
complementarity to 1e-8, dual infeasibility to 1e-6), which Pyomo's ``SolverFactory('cyipopt')``
calls "feasible" and CasADi a success — the same on every path.  Everything else is a failure that
the failure policy of :class:`~thrust_nmpc.nmpc.controller.Controller` handles; the plan of a failed
solve is never applied.

Statuses are normalised names (:data:`STATUSES`) so that logs and tables compare across paths; the
solver's own words are kept in ``message``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: statuses that count as a successful solve (module doc)
SUCCESS = ("optimal", "acceptable")
#: the status of a real-time iteration: a success only on a real-time backend (module doc)
RTI = "rti"
#: normalised statuses
STATUSES = ("optimal", "acceptable", "infeasible", "max_iterations", "max_time", "diverging",
            "restoration_failed", "numerical_error", "invalid_option", "stopped", "error", "crashed",
            "not_available", RTI)

#: IPOPT's ApplicationReturnStatus codes -> normalised status
IPOPT_CODES = {
    0: "optimal", 1: "acceptable", 2: "infeasible", 3: "numerical_error", 4: "diverging", 5: "stopped",
    6: "acceptable", -1: "max_iterations", -2: "restoration_failed", -3: "numerical_error",
    -4: "max_time", -5: "max_time", -10: "error", -11: "error", -12: "invalid_option",
    -13: "numerical_error", -100: "error", -101: "error", -102: "error", -199: "error",
}

#: IPOPT's return-status names (as CasADi reports them) -> normalised status
IPOPT_NAMES = {
    "Solve_Succeeded": "optimal", "Solved_To_Acceptable_Level": "acceptable",
    "Infeasible_Problem_Detected": "infeasible", "Search_Direction_Becomes_Too_Small": "numerical_error",
    "Diverging_Iterates": "diverging", "User_Requested_Stop": "stopped", "Feasible_Point_Found": "acceptable",
    "Maximum_Iterations_Exceeded": "max_iterations", "Restoration_Failed": "restoration_failed",
    "Error_In_Step_Computation": "numerical_error", "Maximum_CpuTime_Exceeded": "max_time",
    "Maximum_WallTime_Exceeded": "max_time", "Not_Enough_Degrees_Of_Freedom": "error",
    "Invalid_Problem_Definition": "error", "Invalid_Option": "invalid_option",
    "Invalid_Number_Detected": "numerical_error", "Unrecoverable_Exception": "error",
    "NonIpopt_Exception_Thrown": "error", "Insufficient_Memory": "error", "Internal_Error": "error",
}


#: HPIPM's return codes (d_ocp_qp_ipm_solve) -> normalised status
HPIPM_CODES = {0: "optimal", 1: "max_iterations", 2: "numerical_error", 3: "numerical_error"}


def succeeded(status: str, realtime: bool = False) -> bool:
    """The success rule (module doc): ``status`` in :data:`SUCCESS`, or — on a real-time backend
    only — the RTI status."""
    return status in SUCCESS or (realtime and status == RTI)


def hpipm_status(code) -> str:
    """Normalised status of an HPIPM return code (2: minimum step length, 3: NaN in the iterates)."""
    try:
        return HPIPM_CODES.get(int(code), "error")
    except (TypeError, ValueError):
        return "error"


#: fatrop's IpSolverReturnFlag (its C++ ``enum class``, in order) -> (name, normalised status).  fatrop's
#: own acceptable point is not the success rule's acceptable level (IPOPT's, tightened): a failure.
FATROP_CODES = {
    0: ("Success", "optimal"), 1: ("MaxIterExceeded", "max_iterations"), 2: ("StopAtTinyStep", "numerical_error"),
    3: ("StopAtAcceptablePoint", "error"), 4: ("LocalInfeasibility", "infeasible"),
    5: ("FeasiblePointFound", "restoration_failed"), 6: ("DivergingIterates", "diverging"),
    7: ("ErrorInStepComputation", "numerical_error"), 8: ("InvalidOption", "invalid_option"),
    9: ("InternalError", "error"), 10: ("Unknown", "error"),
}


def fatrop_status(code) -> tuple[str, str]:
    """(fatrop's name of its return flag, normalised status); an unknown flag is an error."""
    try:
        return FATROP_CODES[int(code)]
    except (KeyError, TypeError, ValueError):
        return (f"return flag {code!r}", "error")


def ipopt_status(code: int) -> str:
    """Normalised status of an IPOPT return code."""
    return IPOPT_CODES.get(int(code), "error")


def status_from_name(name: str, success_flag: bool | None = None) -> str:
    """Normalised status of a solver's return-status name (IPOPT names, fatrop's, CasADi's).
    Unknown names count as "optimal" only when ``success_flag`` is True."""
    if name in IPOPT_NAMES:
        return IPOPT_NAMES[name]
    low = name.lower()
    if "acceptable" in low:
        return "acceptable"
    if "infeasib" in low:
        return "infeasible"
    if "max" in low and "iter" in low:
        return "max_iterations"
    if success_flag:
        return "optimal"
    return "error"


@dataclass(frozen=True, eq=False)
class SolveResult:
    """Outcome of one NMPC solve.

    Attributes
    ----------
    success : bool
        The success rule of this module (status in :data:`SUCCESS`).
    status : str
        Normalised status (:data:`STATUSES`).
    iterations : int
        Solver iterations (-1 when the solver does not say).
    u, x : arrays (N, 3), (N+1, 6)
        The plan u*(·|k), x*(·|k); meaningful only when ``success``.
    value : float
        V_N(x_k), the objective (NaN unless ``success``).
    terminal_value : float
        x*(N|k)ᵀ P x*(N|k) for NMPC-t (NaN otherwise).
    prepare_s : float
        Wall time spent before the solver call: building the model (rebuild mode), or writing the
        measurement and the warm start into a persistent model.
    solve_s : float
        Wall time of the solver call.
    message : str
        The solver's own words.
    """

    success: bool
    status: str
    iterations: int
    u: np.ndarray
    x: np.ndarray
    value: float
    terminal_value: float
    prepare_s: float
    solve_s: float
    message: str = ""

    def failed(self, status: str, message: str) -> "SolveResult":
        """A copy marked as failed (e.g. the input lies outside U by more than the tolerance)."""
        return SolveResult(False, status, self.iterations, self.u, self.x, float("nan"), float("nan"),
                           self.prepare_s, self.solve_s, message)
