"""The prediction of an affine-plus-nonlinear model unrolled over the horizon (the *lifted
prediction* of ``docs/regions.md``): from one sample x⁺ = A x + B s + Σ_n W_n a_ψ(y_n),
y_n = Mx_n x + Ms_n s (:class:`~thrust_nmpc.nmpc.reachability.AffineStructure`),

    x(N)_z = Φ x0 + Γ z + Σ_k Λ_k a_k,    y_k = Ψ_k x0 + L_k z,

z = (s_0, …, s_{N−1}) the set-points and k the N·M quadrature nodes, exact (no output may feel a
node acceleration: checked).  Nothing assumes first-order lags — the rows of L_k are the
impulse-response sums of each channel, of either sign for an overshooting response; dead times
and the previous set-point are more linear states.  numpy only; used by the plain reachability
bound (:mod:`.reachability`, its output boxes), the dual separation (:mod:`.dual_separation`) and
the lifted phase 1 (:mod:`.lifted_phase1`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["HorizonStructure", "horizon_structure_of"]


@dataclass(frozen=True, eq=False)
class HorizonStructure:
    """The prediction unrolled over N stages (module doc), on the steered states:
    x(N)_z = ``Phi`` x0 + ``Gam`` z + Σ_k ``Lam``[k] a_k, y_k = ``Psi``[k] x0 + ``L``[k] z; z ∈ [``lo``, ``hi``]
    (3N, stage-major); ``stage``[k] the stage of node k.  Shapes: Phi (nz, nx), Gam (nz, 3N),
    Lam (K, nz, 3), Psi (K, 3, nx), L (K, 3, 3N)."""

    N: int
    nz: int
    Phi: np.ndarray
    Gam: np.ndarray
    Lam: np.ndarray
    Psi: np.ndarray
    L: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    stage: np.ndarray

    @property
    def K(self) -> int:
        return len(self.Lam)

    def output_boxes(self, x0, box=None) -> tuple[np.ndarray, np.ndarray]:
        """The exact interval boxes Y_k (K, 3) of the node outputs reachable from x0 over S (or
        over the sub-box ``box`` = (lo, hi) of S), widened by a relative 1e-12 (module doc)."""
        lo, hi = (self.lo, self.hi) if box is None else box
        c0 = 0.5 * (lo + hi)
        r0 = 0.5 * (hi - lo)
        c = self.Psi @ np.asarray(x0, float) + self.L @ c0
        rad = np.abs(self.L) @ r0
        pad = 1e-12 * (np.abs(c) + rad) + 1e-300
        return c - rad - pad, c + rad + pad

    def terminal(self, x0, Z, A) -> np.ndarray:
        """x(N)_z for the set-points Z (3N,) and node accelerations A (K, 3) (a check of the map)."""
        return self.Phi @ np.asarray(x0, float) + self.Gam @ np.ravel(Z) + np.einsum("kij,kj->i", self.Lam, A)

    def outputs(self, x0, Z) -> np.ndarray:
        """y_k (K, 3) for the set-points Z (3N,)."""
        return self.Psi @ np.asarray(x0, float) + self.L @ np.ravel(Z)


def horizon_structure_of(st, N: int, lo, hi) -> HorizonStructure | None:
    """:func:`~.dual_separation.horizon_structure` from one sample's :class:`~.reachability.AffineStructure` (any
    linear inner loop, e.g. a hand-built second-order one); None when an output depends on a node
    acceleration."""
    A, B, W, Mx, Ms, nz = st.A, st.B, st.W, st.Mx, st.Ms, st.nz
    nx, M = A.shape[0], len(W)
    K, nzv = N * M, 3 * N
    Phi, G, Lm = np.eye(nx), np.zeros((nx, nzv)), np.zeros((nx, 3 * K))
    Psi, L, stage = [], [], []
    for i in range(N):
        for n in range(M):
            if np.any(Mx[n] @ Lm != 0.0):               # exact: the outputs must not feel a
                return None
            Psi.append(Mx[n] @ Phi)
            Lk = Mx[n] @ G
            Lk[:, 3 * i:3 * i + 3] += Ms[n]
            L.append(Lk)
            stage.append(i)
        Phi, G, Lm = A @ Phi, A @ G, A @ Lm
        G[:, 3 * i:3 * i + 3] += B
        for n in range(M):
            Lm[:, 3 * (i * M + n):3 * (i * M + n) + 3] += W[n]
    Lam = np.stack([Lm[:nz, 3 * k:3 * k + 3] for k in range(K)])
    lo, hi = np.tile(np.asarray(lo, float), N), np.tile(np.asarray(hi, float), N)
    return HorizonStructure(N, nz, Phi[:nz], G[:nz], Lam, np.stack(Psi), np.stack(L), lo, hi, np.array(stage))
