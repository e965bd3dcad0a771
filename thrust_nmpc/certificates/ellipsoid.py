"""Ellipsoids {x : xᵀ P x <= level}, the shape of the terminal set X_f (33)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..checks import number
from ..linalg import require_definite


@dataclass(frozen=True, eq=False)
class Ellipsoid:
    """E = {x ∈ Rⁿ : xᵀ P x <= level} with P positive definite and level > 0."""

    P: np.ndarray
    level: float

    def __post_init__(self):
        P = require_definite("P", np.asarray(self.P, dtype=float))
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "level", number("level", self.level, low=0.0, low_open=True))

    @property
    def dim(self) -> int:
        return self.P.shape[0]

    def value(self, x) -> np.ndarray:
        """xᵀ P x, vectorised over leading dimensions."""
        x = np.asarray(x, dtype=float)
        return np.einsum("...i,ij,...j->...", x, self.P, x)

    def contains(self, x, tol: float = 0.0) -> np.ndarray:
        """Boolean mask xᵀPx <= level (1 + tol)."""
        return self.value(x) <= self.level * (1 + tol)

    def _transform(self) -> np.ndarray:
        """T with E = {T s : ‖s‖ <= 1}: T = sqrt(level) L⁻ᵀ, P = L Lᵀ."""
        L = np.linalg.cholesky(self.P)
        return np.sqrt(self.level) * np.linalg.inv(L).T

    def sample_boundary(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` points on ∂E (uniform directions in the whitened coordinates)."""
        s = rng.standard_normal((n, self.dim))
        s /= np.linalg.norm(s, axis=1, keepdims=True)
        return s @ self._transform().T

    def sample_interior(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` points uniformly distributed in E."""
        s = rng.standard_normal((n, self.dim))
        s /= np.linalg.norm(s, axis=1, keepdims=True)
        s *= rng.random((n, 1)) ** (1.0 / self.dim)
        return s @ self._transform().T

    def slice_2d(self, i: int, j: int, n: int = 200) -> np.ndarray:
        """Boundary of the slice of E in the (x_i, x_j) plane, other coordinates 0: (n, 2)."""
        Ps = self.P[np.ix_([i, j], [i, j])]
        L = np.linalg.cholesky(Ps)
        t = np.linspace(0, 2 * np.pi, n)
        circle = np.stack([np.cos(t), np.sin(t)], axis=1)
        return np.sqrt(self.level) * circle @ np.linalg.inv(L)

    def support(self, h) -> np.ndarray:
        """max_{x ∈ E} hᵀx = sqrt(level · hᵀ P⁻¹ h), for rows of ``h``."""
        h = np.atleast_2d(np.asarray(h, dtype=float))
        Pinv = np.linalg.inv(self.P)
        return np.sqrt(self.level * np.einsum("ij,jk,ik->i", h, Pinv, h))

    def semi_axes(self) -> np.ndarray:
        """Semi-axis lengths sqrt(level/λ_i(P)), largest first."""
        return np.sqrt(self.level / np.linalg.eigvalsh(self.P))
