"""Small linear-algebra helpers shared by the certificate code: parsing matrices given in the
paper's compact notation, and checking definiteness with errors that name the parameter."""

from __future__ import annotations

import numpy as np

from .checks import vector
from .errors import ParameterError

N_STATES = 6


def as_finite_array(name: str, value, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """Return ``value`` as a real, finite float array (optionally of ``shape``):
    :func:`thrust_nmpc.checks.vector` (booleans, complex numbers and strings are refused)."""
    return vector(name, value, shape)


def matrix(name: str, value, n: int) -> np.ndarray:
    """Build an ``n x n`` matrix from the paper's compact notations.

    * a scalar ``s``          -> ``s * I_n``;
    * a list of ``n`` numbers -> ``diag(list)``;
    * an ``n x n`` nested list -> the matrix itself;
    * for ``n = 6`` only, a ``2 x 2`` nested list ``[[a, b], [c, d]]`` -> the block matrix
      ``[[a I3, b I3], [c I3, d I3]]`` (the form of P in Tables III and IV and of M in (55)).
    """
    arr = as_finite_array(name, value)
    if arr.ndim == 0:
        return float(arr) * np.eye(n)
    if arr.ndim == 1 and arr.shape == (n,):
        return np.diag(arr)
    if arr.ndim == 2 and arr.shape == (n, n):
        return arr.copy()
    if n == N_STATES and arr.shape == (2, 2):
        return np.kron(arr, np.eye(3))
    hint = " or a 2x2 block list [[a, b], [c, d]] meaning [[a I3, b I3], [c I3, d I3]]" if n == 6 else ""
    raise ParameterError(
        f"{name} has shape {arr.shape}: expected a scalar, a list of {n} diagonal entries, "
        f"an {n}x{n} matrix{hint}"
    )


def vector3(name: str, value) -> np.ndarray:
    """A 3-vector (one entry per axis x, y, z) from a scalar (same on every axis) or a 3-list."""
    arr = as_finite_array(name, value)
    if arr.ndim == 0:
        return np.full(3, float(arr))
    if arr.shape != (3,):
        raise ParameterError(f"{name} has shape {arr.shape}: expected a scalar or 3 values (x, y, z)")
    return arr.copy()


def require_symmetric(name: str, mat: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """Check symmetry and return the symmetrised matrix."""
    scale = max(1.0, float(np.max(np.abs(mat))))
    if np.max(np.abs(mat - mat.T)) > rtol * scale:
        raise ParameterError(f"{name} must be symmetric; max |{name} - {name}^T| = {np.max(np.abs(mat - mat.T)):.3g}")
    return 0.5 * (mat + mat.T)


def require_definite(name: str, mat: np.ndarray, *, semi: bool = False) -> np.ndarray:
    """Check that a symmetric matrix is positive definite (or semi-definite when ``semi``)."""
    mat = require_symmetric(name, mat)
    lam = float(np.linalg.eigvalsh(mat)[0])
    tol = 1e-12 * max(1.0, float(np.max(np.abs(mat))))
    if semi and lam < -tol:
        raise ParameterError(f"{name} must be positive semi-definite: lambda_min({name}) = {lam:.6g} < 0")
    if not semi and lam <= tol:
        raise ParameterError(f"{name} must be positive definite: lambda_min({name}) = {lam:.6g} <= 0")
    return mat


def eig_min(mat: np.ndarray) -> float:
    return float(np.linalg.eigvalsh(mat)[0])


def eig_max(mat: np.ndarray) -> float:
    return float(np.linalg.eigvalsh(mat)[-1])
