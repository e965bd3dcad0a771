"""The state-space geometry of the region campaigns: state names and indices, 2-D slice grids,
random directions on the sphere of chosen states, and X_f along a direction (its radius, its
weight on a subspace of states: the deviation e_x of the prediction model, checked linear there)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...checks import integer, number, vector
from ...errors import ParameterError
from ...nmpc.problem import NMPCProblem


#: default half-widths of a slice per state name (positions m, velocities m/s); others ±1
DEFAULT_HALF_WIDTH = {"x": 0.6, "y": 0.6, "z": 0.6, "vx": 1.5, "vy": 1.5, "vz": 1.5}


def state_index(names, name: str, what: str = "slice") -> int:
    """Position of the state ``name`` among ``names`` (ParameterError naming ``what``)."""
    names = tuple(names)
    if name not in names:
        raise ParameterError(f"{what}: {name!r} is not a state of the model; states are {', '.join(names)}")
    return names.index(name)


@dataclass(frozen=True)
class SliceGrid:
    """A 2-D grid in the plane of the states ``states`` (names), over ``ranges`` ((lo, hi) each)
    with ``shape`` (n_a, n_b) points, the other states at rest, yaw ``psi``."""

    states: tuple
    ranges: tuple
    shape: tuple
    psi: float = 0.0

    def __post_init__(self):
        if len(self.states) != 2 or self.states[0] == self.states[1]:
            raise ParameterError(f"slice={self.states!r} must name two different states")
        if len(self.shape) != 2:
            raise ParameterError(f"grid={self.shape!r} must be two sizes (n_a, n_b)")
        object.__setattr__(self, "shape", tuple(integer("grid size", n, low=2) for n in self.shape))
        for lo, hi in self.ranges:
            number("range start", lo)
            if not number("range stop", hi) > lo:
                raise ParameterError(f"ranges={self.ranges!r}: each must be finite with lo < hi")
        object.__setattr__(self, "psi", number("psi", self.psi, low=-math.pi, high=math.pi))

    @classmethod
    def around(cls, names, states, shape, half_width: dict | None = None, psi: float = 0.0) -> "SliceGrid":
        """The grid centred on rest with the default (or given) half-widths per state."""
        hw = {**DEFAULT_HALF_WIDTH, **(half_width or {})}
        for s in states:
            state_index(names, s)
        return cls(tuple(states), tuple((-hw.get(s, 1.0), hw.get(s, 1.0)) for s in states), tuple(shape), psi)

    @property
    def label(self) -> str:
        return f"{self.states[0]}-{self.states[1]}"

    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        return tuple(np.linspace(lo, hi, n) for (lo, hi), n in zip(self.ranges, self.shape))

    def lines(self, names, rest) -> list[np.ndarray]:
        """The grid's points line by line: line j holds (n_a, nx) states with the second state at
        its j-th value and the first one increasing."""
        ia, ib = (state_index(names, s) for s in self.states)
        a, b = self.axes()
        out = []
        for bj in b:
            X = np.repeat(np.asarray(rest, float)[None], len(a), axis=0)
            X[:, ia] += a
            X[:, ib] += bj
            out.append(X)
        return out


def random_directions(n: int, nx: int, seed: int = 0, scale=None) -> np.ndarray:
    """``n`` directions uniform on the unit sphere of x/scale (n, nx), unit length in x/scale."""
    n = integer("directions", n, low=1)
    s = np.ones(nx) if scale is None else vector("scale", scale, (nx,))
    if not np.all(s > 0):
        raise ParameterError(f"scale={scale!r} must be {nx} positive numbers")
    d = np.random.default_rng(seed).standard_normal((int(n), nx))
    return d / np.linalg.norm(d, axis=1, keepdims=True) * s


def embed_directions(directions, states, names) -> np.ndarray:
    """Directions (n, k) over the states ``states`` (names) as directions of the whole state
    ``names`` (n, len(names)), zero along the other states."""
    D = np.asarray(directions, float)
    idx = [state_index(names, s, "states") for s in states]
    if D.ndim != 2 or D.shape[1] != len(idx):
        raise ParameterError(f"directions has shape {D.shape}: expected (n, {len(idx)}) for states {list(states)}")
    out = np.zeros((len(D), len(tuple(names))))
    out[:, idx] = D
    return out


def check_directions(directions, nx: int) -> np.ndarray:
    D = np.asarray(directions, float)
    if D.ndim != 2 or D.shape[1] != nx or not np.all(np.isfinite(D)) or np.any(np.linalg.norm(D, axis=1) == 0):
        raise ParameterError(f"directions has shape {D.shape}: expected (n, {nx}) finite non-zero vectors")
    return D


def state_columns(names, x) -> dict:
    return {n: float(v) for n, v in zip(names, x)}


def ray_columns(names, d) -> dict:
    return {f"d_{k}": float(v) for k, v in zip(names, d)}


def deviation_direction(problem: NMPCProblem, d, psi: float) -> np.ndarray:
    """e_x(x_e + d) − e_x(x_e), checked to be linear in d (else ParameterError)."""
    m = problem.model
    x_e = m.x_e
    e0 = m.deviation(x_e, psi)
    De = m.deviation(x_e + d, psi) - e0
    if not np.allclose(m.deviation(x_e + 0.5 * d, psi) - e0, 0.5 * De, atol=1e-9 * (1 + np.abs(De).max())):
        names = [n for n, v in zip(m.state_names, d) if v != 0]
        raise ParameterError(f"states {names}: X_f is not an ellipsoid along them (the deviation of "
                             f"{m.name!r} is not linear there); use the steered states")
    return De


def terminal_set_radius(problem: NMPCProblem, d, psi: float = 0.0, rest=None) -> float:
    """The radius of X_f along x_e + r·d: sqrt(δ / (D dᵀ P D d)) (D d the deviation of d)."""
    De = deviation_direction(problem, np.asarray(d, float), psi)
    return float(math.sqrt(problem.delta / (De @ problem.P @ De)))


def ray_subspace(problem: NMPCProblem, states, psi: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(E (nx, k), P_S (k, k)): the coordinates of the states ``states`` around x_e (x = x_e + E c)
    and X_f's weight on them, e_xᵀPe_x = cᵀP_S c (the deviation is linear along these states:
    checked, else ParameterError)."""
    names = problem.model.state_names
    idx = [state_index(names, s, "states") for s in states]
    E = np.eye(problem.nx)[:, idx]
    De = np.stack([deviation_direction(problem, E[:, j], psi) for j in range(len(idx))], axis=1)
    return E, De.T @ problem.P @ De
