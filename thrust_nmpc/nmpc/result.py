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
solver's own words are kept in ``message``.  Each solver's own codes or names map onto them in the
``statuses`` of its registry entry (:class:`~thrust_nmpc.nmpc.registry.SolverBackend`; e.g.
:data:`~thrust_nmpc.nmpc.backends.ipopt.RETURN_CODES`).
"""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass

import numpy as np

#: statuses that count as a successful solve (module doc)
SUCCESS = ("optimal", "acceptable")
#: the status of a real-time iteration: a success only on a real-time backend (module doc)
RTI = "rti"
#: normalised statuses
STATUSES = ("optimal", "acceptable", "infeasible", "max_iterations", "max_time", "diverging",
            "restoration_failed", "numerical_error", "invalid_option", "stopped", "error", "crashed",
            "not_available", RTI)


def succeeded(status: str, realtime: bool = False) -> bool:
    """The success rule (module doc): ``status`` in :data:`SUCCESS`, or — on a real-time backend
    only — the RTI status."""
    return status in SUCCESS or (realtime and status == RTI)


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
    u, x : arrays (N, nu), (N+1, nx)
        The plan u*(·|k), x*(·|k); meaningful only when ``success``.
    value : float
        V_N(x_k), the objective (NaN unless ``success``); keyword-only, as the fields below.
    prepare_s : float
        Wall time spent before the solver call: building the model (rebuild mode), or writing the
        measurement and the warm start into a persistent model.
    solve_s : float
        Wall time of the solver call.
    message : str
        The solver's own words.

    The terminal cost F(x*(N|k)) (9) is not a field: it is the problem's
    (:meth:`~thrust_nmpc.nmpc.problem.NMPCProblem.terminal_value`), of the prediction model's
    deviation, computed by the :class:`~thrust_nmpc.nmpc.controller.Controller` for its
    :class:`~thrust_nmpc.nmpc.controller.StepInfo`.
    """

    success: bool
    status: str
    iterations: int
    u: np.ndarray
    x: np.ndarray
    _: KW_ONLY
    value: float = float("nan")
    prepare_s: float = 0.0
    solve_s: float = 0.0
    message: str = ""

    def failed(self, status: str, message: str) -> "SolveResult":
        """A copy marked as failed (e.g. the input lies outside U by more than the tolerance)."""
        return SolveResult(False, status, self.iterations, self.u, self.x, prepare_s=self.prepare_s,
                           solve_s=self.solve_s, message=message)
