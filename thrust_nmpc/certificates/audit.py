"""Numerical audit of a design on the nonlinear model (1)-(3).

Samples the terminal set X_f (33) — interior and boundary — over a grid of yaw angles ψ and
checks, at every sample, the statements the certificates rest on:

(i)   u_loc(x) ∈ U                                  Propositions 1-2 (i)
(ii)  x⁺ᵀ P x⁺ <= ρ xᵀ P x,  x⁺ = f(x, u_loc(x))     (35)
(iii) F(x⁺) − F(x) + ℓ(x, u_loc(x)) <= 0            (13), Assumption 1 (NMPC-t)
(iv)  ℓ(x, u_loc(x)) <= xᵀ Q* x                     (41)

Margins are "how far from failing", positive when the statement holds: (i) is in the input's
units (the smallest distance of T, φ, θ to the bounds of (4)); (ii)-(iv) are divided by ‖x‖²
so that they do not vanish trivially near the origin.  The report gives the worst margin of
each statement, the state and ψ where it occurs.  (iii) is required for NMPC-t only: for a
u-NMPC design (where M ⪰ Q* usually fails) it is reported as information.

The design audited is a :class:`~.design.Design` (named, not imported: the design's own
``audit()`` calls this module).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.costs import quadratic_form, stage_cost, terminal_cost
from ..model.dynamics import step
from ..model.local_controller import u_loc

CHECKS = {
    "input_admissible": "(i) u_loc(x) in U (4)",
    "contraction": "(ii) x+'P x+ <= rho x'P x (35)",
    "decrease": "(iii) F(x+) - F(x) + l(x, u_loc) <= 0 (13)",
    "stage_bound": "(iv) l(x, u_loc(x)) <= x'Q* x (41)",
}


@dataclass(frozen=True, eq=False)
class CheckResult:
    """Worst margin of one audited statement."""

    name: str
    statement: str
    required: bool
    worst_margin: float
    worst_x: np.ndarray
    worst_psi: float

    @property
    def passed(self) -> bool:
        return bool(self.worst_margin >= -1e-9)

    def to_dict(self) -> dict:
        return {"statement": self.statement, "required": self.required,
                "worst_margin": self.worst_margin, "passed": self.passed,
                "worst_x": self.worst_x.tolist(), "worst_psi": self.worst_psi}


@dataclass(frozen=True, eq=False)
class AuditReport:
    """Result of :func:`audit_design`."""

    checks: tuple[CheckResult, ...]
    n_states: int
    n_psi: int

    @property
    def passed(self) -> bool:
        """All required statements hold at every sample."""
        return all(c.passed for c in self.checks if c.required)

    def __getitem__(self, name: str) -> CheckResult:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)

    def to_dict(self) -> dict:
        return {"n_states": self.n_states, "n_psi": self.n_psi, "passed": self.passed,
                **{c.name: c.to_dict() for c in self.checks}}


def audit_margins(design: "Design", x: np.ndarray, psi: np.ndarray) -> dict[str, np.ndarray]:
    """Margins of (i)-(iv) at states ``x`` (n, 6) and yaws ``psi`` (n,); see module doc."""
    spec = design.spec
    veh = spec.vehicle
    u = u_loc(x, spec.gains, psi, veh)
    xp = step(x, u, psi, veh)
    P = design.P
    Vx = terminal_cost(x, P)
    Vp = terminal_cost(xp, P)
    ell = stage_cost(x, u, spec.Q, spec.R, veh.u_e)
    n2 = np.maximum(np.einsum("ni,ni->n", x, x), 1e-300)
    return {
        "input_admissible": np.min(veh.input_margin(u), axis=1),
        "contraction": (design.rho * Vx - Vp) / n2,
        "decrease": -(Vp - Vx + ell) / n2,
        "stage_bound": (quadratic_form(x, design.Q_star) - ell) / n2,
    }


def sample_terminal_set(design: "Design", n_states: int, rng: np.random.Generator) -> np.ndarray:
    """Half of the states on ∂X_f, half inside X_f."""
    E = design.terminal_set
    nb = n_states // 2
    return np.vstack([E.sample_boundary(nb, rng), E.sample_interior(n_states - nb, rng)])


def audit_design(design: "Design", n_states: int = 10_000, n_psi: int = 13, seed: int = 0,
                 psi_grid: np.ndarray | None = None) -> AuditReport:
    """Audit ``design`` at ``n_states`` samples of X_f for each ψ of a grid over [−π, π]."""
    rng = np.random.default_rng(seed)
    x = sample_terminal_set(design, n_states, rng)
    psis = np.linspace(-np.pi, np.pi, n_psi) if psi_grid is None else np.asarray(psi_grid, float)
    X = np.tile(x, (len(psis), 1))
    PSI = np.repeat(psis, len(x))
    margins = audit_margins(design, X, PSI)
    checks = []
    for name, statement in CHECKS.items():
        m = margins[name]
        k = int(np.argmin(m))
        required = name != "decrease" or design.spec.scheme == "nmpc-t"
        checks.append(CheckResult(name, statement, required, float(m[k]), X[k].copy(), float(PSI[k])))
    return AuditReport(tuple(checks), n_states=len(x), n_psi=len(psis))
