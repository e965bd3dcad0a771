"""Vehicle parameters (g, sampling time, the input set (4)) and the equilibrium (5).

A vehicle is data: ``models/<name>.toml`` holds it, :func:`thrust_nmpc.io.load_vehicle` reads it
into the frozen :class:`Vehicle`.  Units: SI, angles in degrees in the file and radians in the object.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..checks import number
from ..errors import ParameterError


@dataclass(frozen=True)
class Vehicle:
    """Parameters of the translational model (1)-(4).

    Attributes
    ----------
    g : float
        Gravitational acceleration [m/s^2], in (3).
    dt : float
        Sampling time Δt [s] of the discretisation (1)-(3).
    T_limit : float
        Upper bound of the normalised thrust T (thrust / mass) [m/s^2] in (4); must exceed ``g``.
    eps_c : float
        Bound ε_c on |φ| and |θ| [rad] in (4), in (0, π/2).
    name : str
        Human-readable name.
    """

    g: float = 9.81
    dt: float = 0.1
    T_limit: float = 2 * 9.81
    eps_c: float = math.radians(10.0)
    name: str = "vehicle"

    def __post_init__(self):
        for field in ("g", "dt", "T_limit", "eps_c"):
            object.__setattr__(self, field, number(field, getattr(self, field)))
        if self.g <= 0:
            raise ParameterError(f"g={self.g} violates g > 0")
        if self.dt <= 0:
            raise ParameterError(f"dt={self.dt} violates Δt > 0")
        if not self.T_limit > self.g:
            raise ParameterError(f"T_limit={self.T_limit} violates T_limit > g = {self.g} (Section II-A)")
        if not 0 < self.eps_c < math.pi / 2:
            raise ParameterError(f"eps_c={self.eps_c} rad violates (4): need 0 < ε_c < π/2")

    # ---- the input set (4) and the equilibrium (5) -------------------------------------------
    @property
    def u_lower(self) -> np.ndarray:
        """Lower bounds of u = [T, φ, θ] in (4)."""
        return _bounds(self.T_limit, self.eps_c)[0].copy()

    @property
    def u_upper(self) -> np.ndarray:
        """Upper bounds of u = [T, φ, θ] in (4)."""
        return _bounds(self.T_limit, self.eps_c)[1].copy()

    @property
    def u_e(self) -> np.ndarray:
        """Equilibrium input u_e = [g, 0, 0] of (5)."""
        return np.array([self.g, 0.0, 0.0])

    @property
    def x_e(self) -> np.ndarray:
        """Equilibrium state x_e = 0 of (5)."""
        return np.zeros(6)

    def input_margin(self, u) -> np.ndarray:
        """Signed distance of inputs ``u`` (..., 3) to the boundary of U (4), per input.

        Returns an array (..., 3): ``min(T, T_limit - T)``, ``ε_c - |φ|``, ``ε_c - |θ|``;
        u ∈ U exactly when every entry is >= 0.
        """
        u = np.asarray(u, dtype=float)
        out = np.empty(np.broadcast_shapes(u.shape[:-1] + (3,), (3,)))
        np.minimum(u[..., 0], self.T_limit - u[..., 0], out=out[..., 0])
        np.subtract(self.eps_c, np.abs(u[..., 1:3]), out=out[..., 1:3])
        return out

    def contains_input(self, u, tol: float = 0.0) -> np.ndarray:
        """Boolean mask: u ∈ U (4), up to ``tol``."""
        return np.all(self.input_margin(u) >= -tol, axis=-1)

    def saturate(self, u) -> np.ndarray:
        """Project u onto the box U (4)."""
        lo, up = _bounds(self.T_limit, self.eps_c)
        return np.minimum(np.maximum(np.asarray(u, dtype=float), lo), up)

    def to_dict(self) -> dict:
        return {"name": self.name, "g": self.g, "dt": self.dt, "T_limit": self.T_limit,
                "eps_c_deg": math.degrees(self.eps_c)}


@lru_cache(maxsize=64)
def _bounds(T_limit: float, eps_c: float) -> tuple[np.ndarray, np.ndarray]:
    """(u_lower, u_upper) of (4), read-only, built once per (T_limit, ε_c) (for :meth:`Vehicle.saturate`)."""
    lo, up = np.array([0.0, -eps_c, -eps_c]), np.array([T_limit, eps_c, eps_c])
    lo.setflags(write=False)
    up.setflags(write=False)
    return lo, up
