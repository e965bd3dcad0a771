"""A proof that the NMPC-t problem (6)-(7) is infeasible from a state: a reachability bound.

For the paper's model (1)-(3), x⁺ = A x + B a with the acceleration a = a_ψ(u) ∈ 𝒜_ψ =
{T d(φ, θ, ψ) − g e_z : 0 <= T <= T_limit, |φ|, |θ| <= ε_c}, d = R(φ, θ, ψ) e_z the thrust
direction (3).  The states reachable from x0 in N steps are A^N x0 + Σ_{i<N} A^{N−1−i} B a_i with
a_i ∈ 𝒜_ψ; x0 is infeasible for NMPC-t (horizon N, X_f = {xᵀPx <= δ}) as soon as their convex hull
misses X_f.  Both are convex, so they are disjoint exactly when some direction h separates them:

    hᵀA^N x0 + Σ_{i<N} σ(B_iᵀh)  >  max_{x ∈ X_f} hᵀx = sqrt(δ hᵀP⁻¹h),    B_i = A^{N−1−i} B,

with σ(w) = min_{a ∈ 𝒜_ψ} wᵀa = min(0, T_limit·m(w)) − g w_z and m(w) = min_{|φ|,|θ|<=ε_c} wᵀd.
m(w) is evaluated on a grid of (φ, θ) with spacing s and lowered by ‖w‖·s (wᵀd is ‖w‖√2-Lipschitz
in (φ, θ) and every point of the box is within s/√2 of a grid point), so the left side is a lower
bound and a positive gap is a proof (up to floating point) that involves no NLP solver.
:func:`infeasibility_certificate` searches h from the direction of P·(A^N x0 + drift) and the
coordinate directions, refined by Nelder-Mead on the sphere.  A non-positive gap proves nothing.
The yaw is the problem's ψ (held over the horizon, Section II-A).  State constraints (21) only
shrink the feasible set, so the proof holds with them too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.dynamics import input_matrix, state_matrix
from .prediction import TranslationalModel

GRID = 81


@dataclass(frozen=True, eq=False)
class InfeasibilityCertificate:
    """Result of :func:`infeasibility_certificate`: ``proven`` when ``gap`` > 0; ``h`` the
    separating direction; ``N`` the horizon."""

    proven: bool
    gap: float
    h: np.ndarray
    N: int

    def explain(self) -> str:
        if not self.proven:
            return f"no reachability proof for N = {self.N} (best separation gap {self.gap:.3g} <= 0)"
        return (f"no input sequence in U reaches X_f in N = {self.N} steps: the convex hull of the "
                f"reachable states is separated from X_f by a hyperplane (gap {self.gap:.3g} > 0)")


def thrust_directions(eps: float, psi: float, n: int = GRID) -> tuple[np.ndarray, float]:
    """Thrust directions d(φ, θ, ψ) on an n×n grid of the angle box (3, n²), and its spacing."""
    a = np.linspace(-eps, eps, n)
    phi, theta = np.meshgrid(a, a, indexing="ij")
    phi, theta = phi.ravel(), theta.ravel()
    c, s = math.cos(psi), math.sin(psi)
    d = np.stack([np.cos(phi) * np.sin(theta) * c + np.sin(phi) * s,
                  np.cos(phi) * np.sin(theta) * s - np.sin(phi) * c,
                  np.cos(phi) * np.cos(theta)])
    return d, float(a[1] - a[0])


def stage_matrices(N: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """A^N and the stack of B_i = A^{N−1−i} B, i = 0..N−1 (N, 6, 3)."""
    A, B = state_matrix(dt), input_matrix(dt)
    Bs = np.empty((N, 6, 3))
    Ai = np.eye(6)
    for i in range(N - 1, -1, -1):
        Bs[i] = Ai @ B
        Ai = A @ Ai
    return Ai, Bs


class SeparationBound:
    """The lower bound of the module doc for one problem and yaw ψ, its matrices computed once:
    :meth:`gap` (x0, h) is hᵀA^N x0 + Σ σ(B_iᵀh) − sqrt(δ hᵀP⁻¹h) for the unit vector along h; a
    positive value proves x0 outside X_N.  Cheap (one (N, 3) × (3, n²) product), so that a
    campaign can try the direction that proved a neighbouring state first."""

    def __init__(self, problem, psi: float = 0.0):
        veh = problem.vehicle
        self.AN, self.Bs = stage_matrices(problem.N, veh.dt)
        self.D, self.s = thrust_directions(veh.eps_c, psi)
        self.P = problem.P
        self.Pinv = np.linalg.inv(problem.P)
        self.delta, self.T, self.g, self.N = problem.delta, veh.T_limit, veh.g, problem.N

    def gap(self, x0, h) -> float:
        h = np.asarray(h, float)
        n = np.linalg.norm(h)
        if not n > 0:
            return -np.inf
        h = h / n
        W = self.Bs.transpose(0, 2, 1) @ h                  # (N, 3): w_i = B_iᵀ h
        m = (W @ self.D).min(axis=1) - np.linalg.norm(W, axis=1) * self.s
        sigma = np.minimum(0.0, self.T * m) - self.g * W[:, 2]
        return float(h @ (self.AN @ x0) + sigma.sum() - math.sqrt(self.delta * h @ self.Pinv @ h))

    def certificate(self, x0, starts=(), maxiter: int = 3000) -> InfeasibilityCertificate:
        """Search h from ``starts`` (extra directions tried first), the direction of P·A^N x0 and
        the coordinate directions, refined by Nelder-Mead on the sphere (``maxiter``)."""
        from scipy.optimize import minimize

        x0 = np.asarray(x0, float)
        free = self.AN @ x0
        best_h, best = None, -np.inf
        for h0 in [*starts, self.P @ free, free, *np.eye(6), *(-np.eye(6))]:
            h0 = np.asarray(h0, float)
            if np.linalg.norm(h0) > 0:
                v = self.gap(x0, h0)
                if v > best:
                    best, best_h = v, h0 / np.linalg.norm(h0)
            if best > 1e-9:                       # proved: no need to refine
                return InfeasibilityCertificate(True, float(best), best_h, self.N)
        res = minimize(lambda h: -self.gap(x0, h), best_h, method="Nelder-Mead",
                       options={"xatol": 1e-9, "fatol": 1e-12, "maxiter": maxiter})
        if -res.fun > best:
            best, best_h = -res.fun, res.x / np.linalg.norm(res.x)
        return InfeasibilityCertificate(bool(best > 1e-9), float(best), best_h, self.N)


def infeasibility_certificate(problem, x0, psi: float = 0.0) -> InfeasibilityCertificate | None:
    """Search a hyperplane separating the reachable states from X_f (module doc); None when the
    problem is not NMPC-t on the paper's model (the bound is written for (1)-(3))."""
    if not problem.terminal or not isinstance(problem.model, TranslationalModel):
        return None
    return SeparationBound(problem, psi).certificate(x0)
