"""Solving an :class:`~thrust_nmpc.nmpc.problem.NMPCProblem` repeatedly from new measurements.

:class:`NMPCSolver` is the object that solves (acados' ``AcadosOcpSolver`` to the problem's
``AcadosOcp``): it validates each measurement — the same checks on every solve path — and hands it
to the backend of (mode, solver) from :mod:`.registry`.  ``setup_s`` is the backend's one-off
set-up, before the first measurement; per-solve times exclude it.  Whether a solve succeeded is the
one rule of :mod:`.result`; callers must not apply the plan of a failed solve (the
:class:`~thrust_nmpc.nmpc.controller.Controller` never does).
"""

from __future__ import annotations

from .problem import NMPCProblem, check_measurement
from .registry import MODES, make_backend
from .result import SolveResult

__all__ = ["NMPCSolver", "MODES"]


class NMPCSolver:
    """Solves ``problem`` with ``solver`` in ``mode`` ("rebuild" or "persistent")."""

    def __init__(self, problem: NMPCProblem, solver: str = "cyipopt", options: dict | None = None,
                 mode: str = "rebuild"):
        self.problem, self.solver, self.mode = problem, solver, mode
        self.backend = make_backend(problem, solver, dict(options or {}), mode)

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

    def solve(self, x, psi: float = 0.0) -> SolveResult:
        """Solve from the measurement (x_k, ψ_k)."""
        x, psi = check_measurement(x, psi, 6)
        return self.backend.solve(x, psi)
