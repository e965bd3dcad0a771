"""Solving an :class:`~thrust_nmpc.nmpc.problem.NMPCProblem` repeatedly from new measurements.

:class:`NMPCSolver` is the object that solves (acados' ``AcadosOcpSolver`` to the problem's
``AcadosOcp``): it validates each measurement — the same checks on every solve path — and hands it
to the backend of (mode, solver) from :mod:`.registry`.  ``setup_s`` is the backend's one-off
set-up, before the first measurement; per-solve times exclude it.  Whether a solve succeeded is the
one rule of :mod:`.result`; callers must not apply the plan of a failed solve (the
:class:`~thrust_nmpc.nmpc.controller.Controller` never does).

**Restarts.**  When a solve fails, up to ``restarts`` further cold solves start from
:func:`~.warmstart.perturbed_start` (the local-controller rollout with a dithered roll and
pitch: a symmetric start can sit on a saddle, see there); the first that succeeds is returned,
its ``iterations`` and times summed over the attempts and its ``message`` saying how many were
needed.  For NMPC-t, a failed solve is first checked against the reachability bound of
:mod:`.reachability`: when it proves the state outside the feasible set, no restart is tried and
the message says so; otherwise the message says that no such proof exists.  With ``restarts = 0``
(the real-time setting of the flight files) the proof decides nothing and is not computed: it
takes 0.6 s or more on the flight model, longer than the 100 ms step in which the failure policy
must act (the message says it was not checked).
:meth:`NMPCSolver.solve_multistart` solves from the cold start and every perturbed start
and keeps the lowest value (the horizon-certificate validation needs the global value).
"""

from __future__ import annotations

from ..checks import integer
from .problem import NMPCProblem, check_measurement
from .reachability import infeasibility_certificate
from .registry import make_backend
from .result import SolveResult
from .settings import ControllerSettings
from .warmstart import cold_start, perturbed_start

__all__ = ["NMPCSolver"]

_DEFAULTS = ControllerSettings()


class NMPCSolver:
    """Solves ``problem`` with the solver named ``solver`` in ``mode`` (:data:`~.registry.MODES`).

    ``solver``, ``options`` and ``mode`` default to those of :class:`~.settings.ControllerSettings`
    (the one source of the defaults: ``cyipopt``, persistent); ``restarts`` to 0 (the bare solver
    does not restart unless asked; a :class:`~.controller.Controller` passes ``settings.restarts``).

    Picklable and deep-copyable: the copy builds its own backend from the same problem, solver,
    options and mode (solver objects hold compiled code and C pointers, which cannot be copied);
    it starts without a warm start (its first solve is a cold start, as after :meth:`reset`).
    """

    def __init__(self, problem: NMPCProblem, solver: str | None = None, options: dict | None = None,
                 mode: str | None = None, restarts: int = 0):
        self.restarts = integer("restarts", restarts, low=0)
        self.problem = problem
        #: the solver's name (a key of :mod:`.registry`, or a ``SolverFactory`` name)
        self.solver_name = _DEFAULTS.solver if solver is None else solver
        self.mode = _DEFAULTS.mode if mode is None else mode
        self.options = dict(_DEFAULTS.solver_options if options is None else options)
        #: the solve path (:class:`~.registry.SolvePath`) of (mode, solver)
        self.backend = make_backend(problem, self.solver_name, self.options, self.mode)

    def __getstate__(self) -> dict:
        return {"problem": self.problem, "solver_name": self.solver_name, "options": self.options,
                "mode": self.mode, "restarts": self.restarts}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["problem"], state["solver_name"], state["options"], state["mode"], state["restarts"])

    @property
    def name(self) -> str:
        """Name of the backend (e.g. ``pynumero-cyipopt``)."""
        return self.backend.name

    @property
    def setup_s(self) -> float:
        return float(self.backend.setup_s)

    def reset(self) -> None:
        """Drop the warm start."""
        self.backend.reset()

    def prepare(self, psi: float | None = None) -> float:
        """The preparation phase of a real-time backend (``casadi_sqp_rti``: shift, linearise and
        set up the next QP), to call after a step while waiting for the next measurement (yaw
        ``psi`` expected, default the last one); returns its wall time.  Other backends have no
        such phase: 0.0."""
        prep = getattr(self.backend, "prepare", None)
        return float(prep(psi)) if prep is not None else 0.0

    def solve(self, x, psi: float = 0.0, guess=None) -> SolveResult:
        """Solve from the measurement (x_k, ψ_k) (warm-started, or from ``guess``), restarting on
        failure (module doc)."""
        x, psi = check_measurement(x, psi, self.problem.nx)
        res = self.backend.solve(x, psi, guess)
        if res.success:
            return res
        attempts, notes = [res], []
        cert = None
        if self.problem.terminal and self.restarts:
            cert = infeasibility_certificate(self.problem, x, psi)
        elif self.problem.terminal:
            notes.append("feasibility not checked (restarts = 0: no proof is computed inside the step)")
        if cert is not None and cert.proven:       # no restart can help
            notes.append(f"the state is outside the feasible set of NMPC-t for N = {self.problem.N} and X_f: "
                         + cert.explain())
        else:
            for a in range(1, self.restarts + 1):
                res = self.backend.solve(x, psi, perturbed_start(self.problem, x, psi, a))
                attempts.append(res)
                if res.success:
                    break
            if len(attempts) > 1:
                notes.append(f"solved after {len(attempts) - 1} restart(s) from perturbed starts" if res.success
                             else f"failed from the warm/cold start and {len(attempts) - 1} perturbed start(s)")
            if cert is not None and not res.success:
                notes.append(f"no proof that the state is outside the feasible set of NMPC-t for N = {self.problem.N} "
                             "(reachability bound inconclusive): a solver failure, or a state near the boundary")
        if len(attempts) == 1 and not notes:
            return res
        message = "; ".join(m for m in [res.message, *notes] if m)
        return SolveResult(res.success, res.status, sum(max(r.iterations, 0) for r in attempts), res.u, res.x,
                           value=res.value, prepare_s=sum(r.prepare_s for r in attempts),
                           solve_s=sum(r.solve_s for r in attempts), message=message)

    def solve_multistart(self, x, psi: float = 0.0, starts: int = 4) -> tuple[SolveResult, list[SolveResult]]:
        """The lowest-value successful solve over the cold start and ``starts`` perturbed starts;
        returns (best, every attempt).  The best is the failed cold solve when none succeeds."""
        x, psi = check_measurement(x, psi, self.problem.nx)
        guesses = [cold_start(self.problem, x, psi)] + [perturbed_start(self.problem, x, psi, a)
                                                       for a in range(1, starts + 1)]
        results = [self.backend.solve(x, psi, g) for g in guesses]
        ok = [r for r in results if r.success]
        return (min(ok, key=lambda r: r.value) if ok else results[0]), results
