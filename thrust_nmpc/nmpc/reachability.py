"""A proof that the NMPC-t problem (6)-(7) is infeasible from a state: a reachability bound.

**The paper's model** (1)-(3): x⁺ = A x + B a with the acceleration a = a_ψ(u) ∈ 𝒜_ψ =
{T d(φ, θ, ψ) − g e_z : 0 <= T <= T_limit, |φ|, |θ| <= ε_c}, d = R(φ, θ, ψ) e_z the thrust
direction (3).  The states reachable from x0 in N steps are A^N x0 + Σ_{i<N} A^{N−1−i} B a_i with
a_i ∈ 𝒜_ψ; x0 is infeasible for NMPC-t (horizon N, X_f = {xᵀPx <= δ}) as soon as their convex hull
misses X_f.  Both are convex, so they are disjoint exactly when some direction h separates them:

    hᵀA^N x0 + Σ_{i<N} σ(B_iᵀh)  >  max_{x ∈ X_f} hᵀx = sqrt(δ hᵀP⁻¹h),    B_i = A^{N−1−i} B,

with σ(w) = min_{a ∈ 𝒜_ψ} wᵀa = min(0, T_limit·m(w)) − g w_z and m(w) = min_{|φ|,|θ|<=ε_c} wᵀd.
m(w) is evaluated on a grid of (φ, θ) with spacings s_φ, s_θ and lowered by ‖w‖(s_φ + s_θ)/2
(|∂d/∂φ|, |∂d/∂θ| <= 1 and every point of the box is within s_φ/2, s_θ/2 of a grid point), so the
left side is a lower bound and a positive gap is a proof (up to floating point) that involves no
NLP solver.

**The inner-loop-aware model** (:mod:`.inner_loop_model`) has the same structure one
level down (:func:`affine_structure`): one sample is affine in the state, the set-points s and the
accelerations a_ψ(y_n) at its quadrature nodes,

    x⁺ = A x + B s + Σ_n W_n a_ψ(y_n),     y_n = (T, φ, θ)(t_n) = Mx_n x + Ms_n s,

and every inner-loop output y_n is a convex combination of the lag states of x0 and of k·s
(first-order lags, s ∈ U), so it lies in the box Y = hull(y(0), k·U) (computed as the union of
the exact interval boxes of the outputs over the horizon, :meth:`SeparationBound.output_box`,
which equals it for first-order lags and stays valid for responses that overshoot).  Relaxing each set-point s_i
to U and each node acceleration to 𝒜_ψ(Y) independently gives a convex superset of the reachable
x(N), and the same separation proves infeasibility:

    hᵀA^N x0 + Σ_i min_{s ∈ U} hᵀG_i s + Σ_{i,n} σ_Y(H_{i,n}ᵀh) > max_{X_f} hᵀx,

G_i = A^{N−1−i} B, H_{i,n} = A^{N−1−i} W_n, σ_Y as σ with T ∈ [T_lo, T_hi] and the angle box of Y.
The bias d of an offset-free model is constant along the prediction (d⁺ = d) and X_f is measured
from the target x_s(d0) of x0's bias in the yaw frame (e = D_ψ(x − x_s), D_ψ the rotation of the
(p, v) pairs), so h acts on the steered states only and max_{X_f} hᵀx = hᵀx_s +
sqrt(δ hᵀ(D_ψᵀ P D_ψ)⁻¹h).  The relaxation forgets that a node's acceleration and the set-points
are tied, so the bound is weaker than for model (1) near the boundary of X_N; it stays a proof.
:mod:`.dual_separation` keeps that coupling (Lagrange multipliers of y_n = Mx_n x + Ms_n s over
the unrolled horizon) and bisects the set-point box where even that is not enough.

:func:`infeasibility_certificate` searches h from the direction of P·(A^N x0 − x_s) and the
coordinate directions, refined by Nelder-Mead on the sphere.  A non-positive gap proves nothing.
The yaw is the problem's ψ (held over the horizon, Section II-A).  State constraints (21) only
shrink the feasible set, so the proof holds with them too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.dynamics import acceleration_array, input_matrix, state_matrix
from .inner_loop_model import InnerLoopModel
from .lifted_prediction import horizon_structure_of
from .prediction import TranslationalModel

GRID = 81


@dataclass(frozen=True, eq=False)
class InfeasibilityCertificate:
    """Result of :func:`infeasibility_certificate`: ``proven`` when ``gap`` > 0; ``h`` the
    separating direction (on the steered states); ``N`` the horizon."""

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
    """Thrust directions d(φ, θ, ψ) on an n×n grid of the angle box |φ|, |θ| <= eps (3, n²), and
    its spacing."""
    D, s_phi, _ = thrust_directions_box((-eps, eps), (-eps, eps), psi, n)
    return D, s_phi


def thrust_directions_box(phi_range, theta_range, psi: float, n: int = GRID) -> tuple[np.ndarray, float, float]:
    """Thrust directions d(φ, θ, ψ) on an n×n grid of the box ``phi_range`` × ``theta_range``
    (3, n²), and the spacings (s_φ, s_θ)."""
    a = np.linspace(*phi_range, n)
    b = np.linspace(*theta_range, n)
    phi, theta = np.meshgrid(a, b, indexing="ij")
    phi, theta = phi.ravel(), theta.ravel()
    c, s = math.cos(psi), math.sin(psi)
    d = np.stack([np.cos(phi) * np.sin(theta) * c + np.sin(phi) * s,
                  np.cos(phi) * np.sin(theta) * s - np.sin(phi) * c,
                  np.cos(phi) * np.cos(theta)])
    return d, float(a[1] - a[0]), float(b[1] - b[0])


@dataclass(frozen=True, eq=False)
class AffineStructure:
    """One sample of a prediction model as x⁺ = A x + B s + Σ_n W_n a_ψ(y_n), y_n = Mx_n x + Ms_n s
    (module doc): ``A`` (nx, nx), ``B`` (nx, 3), ``W`` (M, nx, 3), ``Mx`` (M, 3, nx), ``Ms``
    (M, 3, 3); ``nz`` the steered states (the first nz; the others are constant along the
    prediction); ``lag_index`` the state index of each output channel's lag (T, φ, θ), or -1;
    ``gains`` k of the channels (y = k s at steady state)."""

    A: np.ndarray
    B: np.ndarray
    W: np.ndarray
    Mx: np.ndarray
    Ms: np.ndarray
    nz: int
    lag_index: tuple
    gains: np.ndarray

    def step(self, x, s, psi: float, g: float) -> np.ndarray:
        """x⁺ from the matrices, batched (x (B, nx), s (B, 3)): the model's step in matrix form
        (equal to it to rounding, tested), several times faster for a batch of the inner-loop model."""
        Y = np.einsum("nij,bj->bni", self.Mx, x) + np.einsum("nij,bj->bni", self.Ms, s)
        a = acceleration_array(Y, psi, g)
        return x @ self.A.T + s @ self.B.T + np.einsum("nij,bnj->bi", self.W, a)

    @property
    def direct(self) -> bool:
        """The outputs are the inputs themselves (model (1)): y = s, no set-point term."""
        return len(self.W) == 1 and not self.Mx.any() and np.array_equal(self.Ms[0], np.eye(3)) and not self.B.any()


def affine_structure(model) -> AffineStructure | None:
    """The :class:`AffineStructure` of the paper's model (1) and of the inner-loop-aware model
    (from its own step, :func:`~thrust_nmpc.model.inner_loop.step_from_accelerations` and
    :func:`~thrust_nmpc.model.inner_loop.node_outputs`, which are linear in (x, s, a)); None for
    another model."""
    if isinstance(model, TranslationalModel):
        dt = model.vehicle.dt
        return AffineStructure(state_matrix(dt), np.zeros((6, 3)), input_matrix(dt)[None], np.zeros((1, 3, 6)),
                               np.eye(3)[None], 6, (-1, -1, -1), np.ones(3))
    if isinstance(model, InnerLoopModel):
        from ..model.inner_loop import node_outputs, step_from_accelerations
        lay, loop, disc = model.layout, model.loop, model.disc
        nx, M = model.nx, len(disc.t)
        nb = nx + 3 + 3 * M
        E = np.eye(nb)
        x, s = list(E[:nx]), list(E[nx:nx + 3])
        acc = [tuple(E[nx + 3 + 3 * n + q] for q in range(3)) for n in range(M)]
        L = np.stack(np.broadcast_arrays(*[np.asarray(t, float) + np.zeros(nb)
                                           for t in step_from_accelerations(x, s, acc, loop, lay, disc)]))
        Y = [np.stack([np.asarray(t, float) + np.zeros(nb) for t in y]) for y in node_outputs(x, s, loop, lay, disc)]
        W = np.stack([L[:, nx + 3 + 3 * n: nx + 6 + 3 * n] for n in range(M)])
        Mx = np.stack([y[:, :nx] for y in Y])
        Ms = np.stack([y[:, nx:nx + 3] for y in Y])
        lag = (lay.i_thrust if lay.thrust else -1, 6, 7)
        return AffineStructure(L[:, :nx], L[:, nx:nx + 3], W, Mx, Ms, lay.nz, lag, loop.gains)
    return None


class SeparationBound:
    """The lower bound of the module doc for one problem and yaw ψ, its matrices computed once:
    :meth:`gap` (x0, h) is the bound's left side minus max_{X_f} hᵀx for the unit vector along h
    (on the steered states); a positive value proves x0 outside X_N.  Cheap (one (K, 3) × (3, n²)
    product, K = N × nodes), so that a campaign can try the direction that proved a neighbouring
    state first.  Raises ValueError for a model without an :func:`affine_structure`."""

    def __init__(self, problem, psi: float = 0.0, grid: int = GRID):
        st = affine_structure(problem.model)
        if st is None:
            raise ValueError(f"no reachability bound for the prediction model {problem.model.name!r}")
        veh, model = problem.vehicle, problem.model
        self.st, self.model, self.psi = st, model, float(psi)
        N, nz = problem.N, st.nz
        self.N, self.nz = N, nz
        A = st.A
        G, H = [], []
        Ai = np.eye(A.shape[0])
        for i in range(N - 1, -1, -1):          # A^{N-1-i} B and A^{N-1-i} W_n
            G.append((Ai @ st.B)[:nz])
            H.append(np.einsum("ij,njk->nik", Ai, st.W)[:, :nz])
            Ai = A @ Ai
        self.AN = Ai
        self.Gs = np.stack(G[::-1])                        # (N, nz, 3)
        self.Hs = np.concatenate(H[::-1])                  # (N·M, nz, 3), stage-major
        self.Bs = self.Hs if st.direct else None           # model (1): x(N) = A^N x0 + Σ Bs_i a_ψ(u_i)
        self.lo, self.hi = veh.u_lower, veh.u_upper
        self.g, self.delta = veh.g, problem.delta
        # X_f in state coordinates (steered block, the bias fixed): e_z = D (z − z_s)
        xe = model.x_e
        e0 = model.deviation(xe, psi)[:nz]
        D = np.stack([model.deviation(xe + np.eye(len(xe))[j], psi)[:nz] - e0 for j in range(nz)], axis=1)
        P = problem.P
        if nz < len(xe) and np.abs(P[:nz, nz:]).max() > 0:
            raise ValueError("the terminal weight couples the steered states with the constant ones")
        self.P = D.T @ P[:nz, :nz] @ D
        self.Pinv = np.linalg.inv(self.P)
        self._grids: dict = {}
        self.grid = int(grid)
        self._hs = None

    # ------------------------------------------------------------------ pieces
    def center(self, x0) -> np.ndarray:
        """x_s: the centre of X_f for the (constant) bias of x0 (x_e for model (1))."""
        target = getattr(self.model, "target", None)
        x_s = target(x0, self.psi)[0] if target is not None else self.model.x_e
        return np.asarray(x_s, float)[:self.nz]

    def output_box(self, x0) -> tuple[np.ndarray, np.ndarray]:
        """The box Y of the inner-loop outputs (T, φ, θ) reachable from x0: the union over the
        horizon's nodes of the exact interval boxes of the outputs' affine maps of (x0, s_0..s_{N−1})
        (:meth:`~.lifted_prediction.HorizonStructure.output_boxes`).  For first-order lags it is
        hull(y(0), k·U) (module doc); it stays valid when a response overshoots (second-order
        channels, impulse responses of either sign)."""
        if self._hs is None:
            self._hs = horizon_structure_of(self.st, self.N, self.lo, self.hi)
            if self._hs is None:
                raise ValueError("the prediction model's outputs depend on its accelerations: no output box")
        ylo, yhi = self._hs.output_boxes(np.asarray(x0, float))
        return ylo.min(axis=0), yhi.max(axis=0)

    def _directions(self, lo, hi):
        key = tuple(np.round(np.r_[lo[1:], hi[1:]], 12))
        if key not in self._grids:
            D, sp, stt = thrust_directions_box((lo[1], hi[1]), (lo[2], hi[2]), self.psi, self.grid)
            self._grids[key] = (D, 0.5 * (sp + stt))
        return self._grids[key]

    def normal(self, x, x0) -> np.ndarray:
        """P_x (x − x_s) on the steered states: the outward normal of X_f's level set through x."""
        return self.P @ (np.asarray(x, float)[:self.nz] - self.center(x0))

    def free(self, x0) -> np.ndarray:
        """A^N x0 on the steered states (the bias' drift included)."""
        return (self.AN @ np.asarray(x0, float))[:self.nz]

    def gap(self, x0, h) -> float:
        h = np.asarray(h, float)
        n = np.linalg.norm(h)
        if not n > 0:
            return -np.inf
        h = h / n
        x0 = np.asarray(x0, float)
        lo, hi = self.output_box(x0)
        D, s = self._directions(lo, hi)
        W = self.Hs.transpose(0, 2, 1) @ h                  # (K, 3): w = H_kᵀ h
        WD, r = W @ D, np.linalg.norm(W, axis=1) * s
        m = WD.min(axis=1) - r                              # <= min over the angle box of wᵀd
        m_lo = m if lo[0] >= 0 else WD.max(axis=1) + r      # (a negative thrust in x0's lag state)
        sigma = np.minimum(lo[0] * m_lo, hi[0] * m) - self.g * W[:, 2]
        total = h @ self.free(x0) + sigma.sum()
        if self.Bs is None:                                 # the set-points' own (linear) terms
            V = self.Gs.transpose(0, 2, 1) @ h
            total += np.minimum(V * self.lo, V * self.hi).sum()
        return float(total - h @ self.center(x0) - math.sqrt(self.delta * h @ self.Pinv @ h))

    def certificate(self, x0, starts=(), maxiter: int = 3000) -> InfeasibilityCertificate:
        """Search h from ``starts`` (extra directions tried first), the direction of
        P·(A^N x0 − x_s) and the coordinate directions, refined by Nelder-Mead on the sphere
        (``maxiter``)."""
        from scipy.optimize import minimize

        x0 = np.asarray(x0, float)
        free = self.free(x0) - self.center(x0)
        best_h, best = None, -np.inf
        for h0 in [*starts, self.P @ free, free, *np.eye(self.nz), *(-np.eye(self.nz))]:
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
    problem is not NMPC-t or its model has no :func:`affine_structure`."""
    if not problem.terminal or affine_structure(problem.model) is None:
        return None
    return SeparationBound(problem, psi).certificate(x0)
