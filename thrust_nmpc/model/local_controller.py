"""The feedback-linearisation controller u_loc (22)-(23), its gain condition (26) and the
closed-loop matrix A_cl of (24).

Virtual inputs (23): u_q = K1_q q + K2_q v_q, q ∈ {x, y, z}.  Law (22):

    T_loc = sqrt(u_x² + u_y² + (u_z + g)²)                                    (22a)
    φ_loc = arcsin((u_x sψ − u_y cψ) / T_loc)                                 (22b)
    θ_loc = arctan((u_x cψ + u_y sψ) / (u_z + g))                             (22c)

With these, a_ψ(u_loc(x)) = [u_x, u_y, u_z] exactly (for u_z + g > 0), so
f(x, u_loc(x)) = (A + B K) x = A_cl x with K = [K1 K2] and, from (1)-(3),

    A_cl = [[I3 + Δt²/2 K1,  Δt I3 + Δt²/2 K2],
            [Δt K1,          I3 + Δt K2     ]].

This is (54) of the paper; (25) prints Δt/2 where Δt²/2 is meant (docs/reproduction.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .dynamics import input_matrix, state_matrix
from ..errors import ParameterError
from ..linalg import vector3
from .vehicle import Vehicle


@dataclass(frozen=True, eq=False)
class FeedbackGains:
    """Gains K1_q, K2_q (q = x, y, z) of the virtual inputs (23).

    Parameters
    ----------
    K1, K2 : array (3,)
        Position and velocity gains per axis (a scalar is broadcast to the three axes).
    """

    K1: np.ndarray
    K2: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "K1", vector3("K1", self.K1))
        object.__setattr__(self, "K2", vector3("K2", self.K2))
        self.K1.setflags(write=False)
        self.K2.setflags(write=False)

    @classmethod
    def uniform(cls, k1: float, k2: float) -> "FeedbackGains":
        """Equal gains on the three axes, (52)-(53)."""
        return cls(np.full(3, float(k1)), np.full(3, float(k2)))

    @property
    def K(self) -> np.ndarray:
        """K = [diag(K1) diag(K2)] (3 x 6), so that [u_x, u_y, u_z] = K x."""
        return np.hstack([np.diag(self.K1), np.diag(self.K2)])

    def check(self, dt: float) -> None:
        """Raise :class:`ParameterError` unless (26) holds on every axis:
        −2/Δt < K2_q < (Δt/2) K1_q < 0 (necessary and sufficient for A_cl to be Schur)."""
        for i, q in enumerate("xyz"):
            k1, k2 = float(self.K1[i]), float(self.K2[i])
            bound = dt / 2 * k1
            if not (-2 / dt < k2 < bound < 0):
                broken = []
                if not k1 < 0:
                    broken.append(f"K1_{q}={k1:g} must be < 0")
                if not k2 > -2 / dt:
                    broken.append(f"K2_{q}={k2:g} must be > -2/Δt = {-2 / dt:g}")
                if not k2 < bound:
                    broken.append(f"K2_{q}={k2:g} must be < (Δt/2)K1_{q} = {bound:g}")
                raise ParameterError(
                    f"gains (K1_{q}, K2_{q}) = ({k1:g}, {k2:g}) violate (26): need "
                    f"-2/Δt < K2 < (Δt/2)K1 < 0 with Δt={dt:g}; " + "; ".join(broken)
                )


def closed_loop_matrix(gains: FeedbackGains, dt: float) -> np.ndarray:
    """A_cl = A + B K of (24), derived from (1)-(3); equals (54) for equal gains."""
    return state_matrix(dt) + input_matrix(dt) @ gains.K


def virtual_inputs(x, gains: FeedbackGains) -> np.ndarray:
    """[u_x, u_y, u_z] of (23), vectorised: (..., 6) -> (..., 3)."""
    x = np.asarray(x, dtype=float)
    return gains.K1 * x[..., :3] + gains.K2 * x[..., 3:]


def feedback_law_terms(ux, uy, uz, psi, g: float, sqrt: Callable = np.sqrt, asin: Callable = np.arcsin,
                       atan: Callable = np.arctan, sin: Callable = np.sin, cos: Callable = np.cos):
    """(T, φ, θ) of (22) from the virtual inputs (u_x, u_y, u_z): the single definition, written
    against the elementary functions so that numpy (:func:`feedback_law`) and Pyomo (the
    offset-free target of :mod:`thrust_nmpc.nmpc.inner_loop_model`) share it.  a_ψ(T, φ, θ) of (3)
    equals (u_x, u_y, u_z) for u_z + g > 0."""
    c, s = cos(psi), sin(psi)
    T = sqrt(ux**2 + uy**2 + (uz + g) ** 2)
    phi = asin((ux * s - uy * c) / T)
    theta = atan((ux * c + uy * s) / (uz + g))
    return T, phi, theta


def _clipped_arcsin(z):
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.arcsin(np.clip(z, -1.0, 1.0))


def _clipped_asin(z: float) -> float:
    return math.asin(min(1.0, max(-1.0, z)))


def feedback_law(v, psi, g: float) -> np.ndarray:
    """The map (22) from virtual inputs v = [u_x, u_y, u_z] (..., 3) to u = [T, φ, θ] (..., 3)."""
    v = np.asarray(v, dtype=float)
    if v.shape == (3,) and np.ndim(psi) == 0:        # one input: Python's math (dynamics.step's reason)
        ux, uy, uz = (float(c) for c in v)
        if uz + g != 0.0 and math.isfinite(ux + uy + uz + float(psi)):
            return np.array(feedback_law_terms(ux, uy, uz, float(psi), g, sqrt=math.sqrt, asin=_clipped_asin,
                                               atan=math.atan, sin=math.sin, cos=math.cos))
    with np.errstate(invalid="ignore", divide="ignore"):
        T, phi, theta = feedback_law_terms(v[..., 0], v[..., 1], v[..., 2], np.asarray(psi, dtype=float), g,
                                           asin=_clipped_arcsin)
    return np.stack(np.broadcast_arrays(T, phi, theta), axis=-1)


def u_loc(x, gains: FeedbackGains, psi, vehicle: Vehicle) -> np.ndarray:
    """u_loc(x) of (22)-(23), vectorised over leading dimensions of ``x`` and ``psi``."""
    return feedback_law(virtual_inputs(x, gains), psi, vehicle.g)
