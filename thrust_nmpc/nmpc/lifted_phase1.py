"""The phase-1 problem of the terminal constraint (7c), min over plans of e(N)ᵀP e(N), solved on the
lifted prediction of :mod:`~thrust_nmpc.nmpc.dual_separation` by a bounded Gauss-Newton method
with its exact Jacobian.  numpy and scipy only.

With the plan z ∈ S = U^N (4), x(N) = Φ x0 + Γ z + Σ_k Λ_k a_ψ(y_k), y_k = Ψ_k x0 + L_k z
(:class:`~thrust_nmpc.nmpc.dual_separation.HorizonStructure`), the residual

    r(z) = Rᵀ (x(N) − x_s),    P = R Rᵀ,    ‖r‖² = e(N)ᵀ P e(N),
    ∂r/∂z = Rᵀ (Γ + Σ_k Λ_k J_a(y_k) L_k),   J_a = [d, T ∂d/∂φ, T ∂d/∂θ]   (a_ψ = T d(φ, θ, ψ) − g e_z (3)),

is minimised over the box S by scipy's trust-region-reflective least squares.  Why not the
single shooting of :class:`~thrust_nmpc.analysis.feasibility.FeasibilityOracle` alone: from far
states its L-BFGS-B on central differences stops (80 iterations) well above the minimum on the
ill-conditioned inner-loop problem (e.g. 1.8 δ where IPOPT and this find 0.4 δ), so feasible
states stay *unknown*.  The plan found is a candidate only: the oracle re-simulates it with the
model (:func:`~thrust_nmpc.analysis.feasibility.verify_plan`) before calling a state feasible.
State constraints (21) are not in this problem (the oracle does not use it when there are any).
"""

from __future__ import annotations

import math

import numpy as np

from ..model.dynamics import acceleration_array
from .dual_separation import HorizonStructure

__all__ = ["acceleration_jacobian", "LiftedPhase1"]


def acceleration_jacobian(Y, psi: float) -> np.ndarray:
    """∂a_ψ/∂(T, φ, θ) of (3) at the outputs Y (..., 3): (..., 3, 3)."""
    Y = np.asarray(Y, float)
    T, ph, th = Y[..., 0], Y[..., 1], Y[..., 2]
    c, s = math.cos(psi), math.sin(psi)
    cf, sf, ct, st = np.cos(ph), np.sin(ph), np.cos(th), np.sin(th)
    d = np.stack([cf * st * c + sf * s, cf * st * s - sf * c, cf * ct], -1)
    d_phi = np.stack([-sf * st * c + cf * s, -sf * st * s - cf * c, -sf * ct], -1)
    d_th = np.stack([cf * ct * c, cf * ct * s, -cf * st], -1)
    return np.stack([d, T[..., None] * d_phi, T[..., None] * d_th], -1)


class LiftedPhase1:
    """min_z e(N)ᵀP e(N) on the lifted prediction (module doc) for one structure, terminal weight
    ``P`` (steered states, state coordinates) and yaw."""

    def __init__(self, hs: HorizonStructure, P, psi: float, g: float):
        self.hs, self.psi, self.g = hs, float(psi), float(g)
        self.R = np.linalg.cholesky(0.5 * (np.asarray(P, float) + np.asarray(P, float).T))

    def residual(self, x0, centre, z) -> np.ndarray:
        hs = self.hs
        Y = hs.outputs(x0, z)
        return self.R.T @ (hs.terminal(x0, z, acceleration_array(Y, self.psi, self.g)) - centre)

    def jacobian(self, x0, centre, z) -> np.ndarray:
        hs = self.hs
        Ja = acceleration_jacobian(hs.outputs(x0, z), self.psi)                 # (K, 3, 3)
        J = hs.Gam + np.einsum("kij,kjl,klm->im", hs.Lam, Ja, hs.L)
        return self.R.T @ J

    def solve(self, x0, centre, z0, max_nfev: int = 200) -> tuple[float, np.ndarray]:
        """(e(N)ᵀPe(N) of the lifted prediction at the minimiser found, the plan (N, 3)) from z0."""
        from scipy.optimize import least_squares
        hs = self.hs
        x0 = np.asarray(x0, float)
        z0 = np.clip(np.ravel(z0), hs.lo, hs.hi)
        # strictly inside the box for the reflective method
        z0 = np.clip(z0, hs.lo + 1e-9 * (hs.hi - hs.lo), hs.hi - 1e-9 * (hs.hi - hs.lo))
        res = least_squares(lambda z: self.residual(x0, centre, z), z0, jac=lambda z: self.jacobian(x0, centre, z),
                            bounds=(hs.lo, hs.hi), method="trf", x_scale="jac", max_nfev=max_nfev,
                            ftol=1e-12, xtol=1e-12, gtol=1e-12)
        z = np.clip(res.x, hs.lo, hs.hi)
        r = self.residual(x0, centre, z)
        return float(r @ r), z.reshape(hs.N, 3)
