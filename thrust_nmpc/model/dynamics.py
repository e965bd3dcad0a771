"""Discrete translational dynamics (1)-(3) of a thrust-propelled vehicle.

    x_{k+1} = f(x_k, u_k) = A x_k + h_ψ(u_k),                                  (1)
    A = [[I3, Δt I3], [0, I3]],                                                (2)
    h_ψ(u) = B a_ψ(u),  B = [[Δt²/2 I3], [Δt I3]],                             (3)
    a_ψ(u) = [T(cφ sθ cψ + sφ sψ),  T(cφ sθ sψ − sφ cψ),  −g + T cφ cθ],

with x = [x, y, z, v_x, v_y, v_z] and u = [T, φ, θ].  The acceleration a_ψ is written once,
in :func:`acceleration`, against a pair of ``sin``/``cos`` functions: numpy's for the plant
(vectorised over any leading batch shape), Pyomo's for the NMPC formulations, and Python's
``math`` for one state and one input (:func:`step`: the warm-start shift and the plants call it once
a sample, where numpy's per-call overhead on 0-d arrays cost ~50 µs a step).  A and B are built once
per Δt (read-only, cached).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Callable

import numpy as np

from .vehicle import Vehicle


@lru_cache(maxsize=32)
def _matrices(dt: float) -> tuple[np.ndarray, np.ndarray]:
    A = np.eye(6)
    A[:3, 3:] = dt * np.eye(3)
    B = np.vstack([0.5 * dt**2 * np.eye(3), dt * np.eye(3)])
    A.setflags(write=False)
    B.setflags(write=False)
    return A, B


def state_matrix(dt: float) -> np.ndarray:
    """A of (2) (read-only; built once per Δt)."""
    return _matrices(float(dt))[0]


def input_matrix(dt: float) -> np.ndarray:
    """B of (3): h_ψ(u) = B a_ψ(u) (read-only; built once per Δt)."""
    return _matrices(float(dt))[1]


def acceleration(T, phi, theta, psi, g: float, sin: Callable = np.sin, cos: Callable = np.cos):
    """a_ψ(u) of (3): the acceleration produced by thrust T and attitude (φ, θ, ψ).

    The single definition used by both the numpy plant (``sin=np.sin``) and the Pyomo
    formulations (``sin=pyomo.environ.sin``).  Returns the tuple (a_x, a_y, a_z).
    """
    cphi, sphi = cos(phi), sin(phi)
    cth, sth = cos(theta), sin(theta)
    cpsi, spsi = cos(psi), sin(psi)
    ax = T * (cphi * sth * cpsi + sphi * spsi)
    ay = T * (cphi * sth * spsi - sphi * cpsi)
    az = -g + T * cphi * cth
    return ax, ay, az


def acceleration_array(u, psi, g: float) -> np.ndarray:
    """Vectorised a_ψ(u): ``u`` (..., 3), ``psi`` scalar or broadcastable to u[..., 0]."""
    u = np.asarray(u, dtype=float)
    ax, ay, az = acceleration(u[..., 0], u[..., 1], u[..., 2], np.asarray(psi, dtype=float), g)
    return np.stack(np.broadcast_arrays(ax, ay, az), axis=-1)


def h(u, psi, vehicle: Vehicle) -> np.ndarray:
    """h_ψ(u) of (3), vectorised: (..., 3) -> (..., 6)."""
    return acceleration_array(u, psi, vehicle.g) @ input_matrix(vehicle.dt).T


def step(x, u, psi, vehicle: Vehicle) -> np.ndarray:
    """One step of (1): x⁺ = A x + h_ψ(u), vectorised over leading dimensions."""
    x = np.asarray(x, dtype=float)
    A, B = _matrices(float(vehicle.dt))
    if x.shape == (6,) and np.ndim(psi) == 0 and np.shape(u) == (3,):     # one state: a_ψ with math
        T, phi, theta = (float(v) for v in u)
        a = np.array(acceleration(T, phi, theta, float(psi), vehicle.g, sin=math.sin, cos=math.cos))
        return A @ x + B @ a
    return x @ A.T + h(u, psi, vehicle)


def simulate(x0, inputs, psi, vehicle: Vehicle) -> np.ndarray:
    """Trajectory of (1) from ``x0`` under the input sequence ``inputs`` (N, 3): returns (N+1, 6)."""
    inputs = np.asarray(inputs, dtype=float)
    xs = np.empty((inputs.shape[0] + 1, 6))
    xs[0] = x0
    for k, u in enumerate(inputs):
        xs[k + 1] = step(xs[k], u, psi, vehicle)
    return xs
