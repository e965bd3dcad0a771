"""From where is it safe?  Regions of attraction of the paper's controllers (Remark 3) and of the
inner-loop-aware flight controllers (issue 10), estimated by campaigns of independent tasks
(:mod:`thrust_nmpc.campaigns`).

**NMPC-t.**  By recursive feasibility (Theorem 1) its region of attraction is its feasible set
X_N: the states from which the N-step problem (6)-(7) with the terminal constraint x(N) ∈ X_f has
a solution.  Membership of each state is decided by
:class:`~thrust_nmpc.analysis.feasibility.FeasibilityOracle` (a verified plan: feasible; a
reachability proof: infeasible; else unknown), on the prediction model's own state (the
augmented state of the inner-loop-aware model: the attitude, thrust and bias states sit at their
rest value ``model.x_e`` unless a slice varies them).  Estimated by

* 2-D slices on a grid (:func:`slice_campaign`): two states vary, every other state sits at its
  rest value; one task per grid line, solved in order so that each state starts from its
  neighbour's plan and proof;
* bisection along rays x_e + r·d (:func:`ray_campaign`, :func:`bisect_radius`; random directions
  uniform on the unit sphere of chosen states, :func:`random_directions` and
  :func:`embed_directions`): per direction the largest radius with a verified plan (``radius``)
  and the smallest radius found outside (``radius_out``);
* an inner ellipsoid {e_xᵀPe_x <= λ} (X_f's shape on the rays' subspace, λ = κ·δ) fitted to the
  ray radii (:func:`inner_ellipsoid_level`) and verified by sampling (:func:`ellipsoid_campaign`).

**u-NMPC** (and u_loc alone, Scenario 4's controller).  The *empirical* region of attraction is
sampled by closed loops (:func:`closed_loop_slice_campaign`, :func:`closed_loop_ray_campaign`) on
the prediction model itself (:func:`region_plant`: model (1), or the inner-loop model's lags with
the inner loop at rest at t = 0): a state is ``converged`` when the run completes, every applied
input lies in U (4), and over its last ``settle_s`` seconds every state stays within ``tol`` of
x_e.  The *certified* region of a horizon certificate (:func:`certified_set`) is {V_N <= c_ℓ}
(:func:`value_slice_campaign`, :func:`value_ray_campaign`: V_N solved at each point from several
starts, the lowest value kept).

Every table has one row per point: the state coordinates named like the model's states, ``psi``,
a boolean ``feasible`` / ``converged`` / ``certified``, a status and the seconds spent.  What is
proved and what is sampled: ``docs/regions.md``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..campaigns.cache import cached_controller, worker_cached
from ..campaigns.engine import Campaign, Task
from ..errors import ParameterError
from ..nmpc.problem import NMPCProblem
from ..nmpc.dual_separation import ProofCheck
from .feasibility import FeasibilityOracle, terminal_values, verify_plan

#: the slices of the issue (x–y, y–v_y, y–z; other states at rest)
DEFAULT_SLICES = (("y", "vy"), ("x", "y"), ("y", "z"))
#: default half-widths of a slice per state name (positions m, velocities m/s); others ±1
DEFAULT_HALF_WIDTH = {"x": 0.6, "y": 0.6, "z": 0.6, "vx": 1.5, "vy": 1.5, "vz": 1.5}


# ---------------------------------------------------------------- geometry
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
        for n in self.shape:
            if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
                raise ParameterError(f"grid={self.shape!r}: each size must be an integer >= 2")
        for lo, hi in self.ranges:
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ParameterError(f"ranges={self.ranges!r}: each must be finite with lo < hi")
        if not (math.isfinite(self.psi) and -math.pi <= self.psi <= math.pi):
            raise ParameterError(f"psi={self.psi!r} must be a yaw angle in [-π, π] rad")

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
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ParameterError(f"directions={n!r} must be an integer >= 1")
    s = np.ones(nx) if scale is None else np.asarray(scale, float)
    if s.shape != (nx,) or not np.all(s > 0):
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


def _state_columns(names, x) -> dict:
    return {n: float(v) for n, v in zip(names, x)}


# ---------------------------------------------------------------- bisection (every kind of ray)
def bisect_radius(member, r_max: float, tol: float, rel_tol: float = 0.02) -> tuple[float, float, int]:
    """The largest r in [0, r_max] with ``member(r)`` (assuming the region is star-shaped from the
    origin of the ray), bisected until hi − lo <= min(tol, rel_tol·hi) (the relative tolerance
    resolves regions much smaller than ``tol``): (lo, hi, calls); hi = nan when r_max is inside."""
    calls = 1
    if member(r_max):
        return r_max, float("nan"), calls
    lo, hi = 0.0, r_max
    while hi - lo > min(tol, rel_tol * hi) and hi > 1e-12:
        mid = 0.5 * (lo + hi)
        calls += 1
        if member(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi, calls


def _ray_columns(names, d) -> dict:
    return {f"d_{k}": float(v) for k, v in zip(names, d)}


# ---------------------------------------------------------------- NMPC-t: X_N (pure task functions)
def feasibility_line(problem: NMPCProblem, psi: float, points, starts: int = 2) -> list[dict]:
    """Classify the states ``points`` (n, nx) in order, each starting from its neighbour's plan and
    proof: one row per point."""
    oracle = FeasibilityOracle(problem, psi, starts=starts)
    names = problem.model.state_names
    rows = []
    for x in np.asarray(points, float):
        f = oracle.classify(x)
        rows.append({**_state_columns(names, x), "psi": psi, "feasible": f.feasible, "verdict": f.verdict,
                     "status": f.method, "margin": f.margin, "seconds": f.seconds, "reason": f.reason,
                     "in_Xf": bool(terminal_values(problem, x, psi) <= problem.delta),
                     "plan": None if f.inputs is None else np.asarray(f.inputs, float).ravel().tolist(),
                     "h": None if f.h is None else np.asarray(f.h, float).tolist(),
                     "mu": None if f.mu is None else np.asarray(f.mu, float).ravel().tolist(),
                     "proof": None if f.tree is None else f.tree.to_json()})
    return rows


def feasibility_ray(problem: NMPCProblem, psi: float, direction, r_max: float, tol: float, rest=None,
                    index: int = 0) -> dict:
    """Bisection of the radius of X_N along rest + r·direction (a state-space direction, nx) on
    [0, r_max] to ``tol`` (:func:`bisect_radius`)."""
    d = np.asarray(direction, float)
    x_e = problem.model.x_e if rest is None else np.asarray(rest, float)
    oracle = FeasibilityOracle(problem, psi)
    t0 = time.perf_counter()
    seen = {"unknown": 0, "why": ""}

    def member(r):
        f = oracle.classify(x_e + r * d)
        seen["unknown"] += f.verdict == "unknown"
        if not f.feasible:
            seen["why"] = f.verdict
        return f.feasible

    lo, hi, n = bisect_radius(member, r_max, tol)
    return {"ray": int(index), **_ray_columns(problem.model.state_names, d), "psi": psi, "radius": lo,
            "radius_out": hi, "outer_verdict": seen["why"] if lo < r_max else "feasible at r_max", "solves": n,
            "unknown": seen["unknown"], "Xf_radius": terminal_set_radius(problem, d, psi, x_e),
            "seconds": time.perf_counter() - t0}


def feasibility_points(problem: NMPCProblem, psi: float, points, start: int = 0) -> list[dict]:
    """Classify independent states (no hints between them): one row per point."""
    rows = feasibility_line(problem, psi, points)
    for i, r in enumerate(rows):
        r["sample"] = start + i
    return rows


def slice_campaign(problem: NMPCProblem, grid: SliceGrid, name: str | None = None) -> Campaign:
    """X_N on a slice: one task per grid line (:func:`feasibility_line`)."""
    if not problem.terminal:
        raise ParameterError("slice_campaign: X_N is the feasible set of NMPC-t; for u-NMPC use "
                             "closed_loop_slice_campaign or value_slice_campaign")
    m = problem.model
    lines = grid.lines(m.state_names, m.x_e)
    tasks = [Task(f"{grid.label}/line{j:04d}", feasibility_line, (problem, grid.psi, X)) for j, X in enumerate(lines)]
    return Campaign(name or f"roa-{grid.label}", tasks, _spec(problem, grid=grid))


def ray_campaign(problem: NMPCProblem, directions, r_max: float = 2.0, tol: float = 0.01, psi: float = 0.0,
                 name: str = "rays") -> Campaign:
    """X_N along rays (state-space directions (n, nx), e.g. :func:`embed_directions`): one task per
    direction (:func:`feasibility_ray`)."""
    if not (r_max > 0 and tol > 0):
        raise ParameterError(f"r_max={r_max!r} and tol={tol!r} must be > 0")
    D = _check_directions(directions, problem.model.nx)
    for d in D:
        terminal_set_radius(problem, d, psi)
    tasks = [Task(f"ray{i:06d}", feasibility_ray, (problem, psi, d, r_max, tol), {"index": i}) for i, d in enumerate(D)]
    return Campaign(name, tasks, _spec(problem, directions=D, r_max=r_max, tol=tol, psi=psi))


def inner_ellipsoid_level(rays: pd.DataFrame, problem: NMPCProblem) -> float:
    """The largest λ with {e_xᵀPe_x <= λ} (X_f's shape, in the rays' subspace) inside the star of
    the ray radii: δ · min_i (radius_i / Xf_radius_i)² (an estimate from samples;
    :func:`ellipsoid_campaign` verifies it)."""
    r = rays["radius"].to_numpy() / rays["Xf_radius"].to_numpy()
    return float(problem.delta * np.min(r ** 2))


def ray_subspace(problem: NMPCProblem, states, psi: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(E (nx, k), P_S (k, k)): the coordinates of the states ``states`` around x_e (x = x_e + E c)
    and X_f's weight on them, e_xᵀPe_x = cᵀP_S c (the deviation is linear along these states:
    checked, else ParameterError)."""
    names = problem.model.state_names
    idx = [state_index(names, s, "states") for s in states]
    E = np.eye(problem.nx)[:, idx]
    De = np.stack([_deviation_direction(problem, E[:, j], psi) for j in range(len(idx))], axis=1)
    return E, De.T @ problem.P @ De


def ellipsoid_samples(P, level: float, n: int, seed: int = 0, rest=None, E=None) -> np.ndarray:
    """``n`` states in {cᵀPc <= level}, x = rest + E c (E = I by default): half on its boundary,
    half uniform inside."""
    from ..certificates.ellipsoid import Ellipsoid
    Ell = Ellipsoid(np.asarray(P, float), level)
    rng = np.random.default_rng(seed)
    C = np.concatenate([Ell.sample_boundary(n - n // 2, rng), Ell.sample_interior(n // 2, rng)])
    X = C if E is None else C @ np.asarray(E, float).T
    return X + (0 if rest is None else np.asarray(rest, float))


def ellipsoid_campaign(problem: NMPCProblem, level: float, samples: int = 1000, seed: int = 0, psi: float = 0.0,
                       batch: int = 50, name: str = "ellipsoid", states=None) -> Campaign:
    """Verify {e_xᵀPe_x <= level} ⊆ X_N on the subspace of ``states`` (default all; other states
    at x_e) by sampling (:func:`ellipsoid_samples`), ``batch`` states per task."""
    states = tuple(problem.model.state_names if states is None else states)
    E, P_S = ray_subspace(problem, states, psi)
    X = ellipsoid_samples(P_S, level, samples, seed, problem.model.x_e, E)
    tasks = [Task(f"batch{k:05d}", feasibility_points, (problem, psi, X[k:k + batch]), {"start": k})
             for k in range(0, len(X), batch)]
    return Campaign(name, tasks, _spec(problem, level=level, samples=samples, seed=seed, psi=psi, states=list(states)))


def verified_level(samples: pd.DataFrame, problem: NMPCProblem, level: float) -> float:
    """The level below which every sampled state was verified feasible: ``level``, or the smallest
    e_xᵀPe_x of a sample that was not."""
    X = samples[list(problem.model.state_names)].to_numpy()
    bad = ~samples["feasible"].to_numpy(bool)
    if not bad.any():
        return float(level)
    psi = samples["psi"].to_numpy(float)[bad]
    return float(np.min([terminal_values(problem, x, p) for x, p in zip(X[bad], psi)]))


def _deviation_direction(problem: NMPCProblem, d, psi: float) -> np.ndarray:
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
    De = _deviation_direction(problem, np.asarray(d, float), psi)
    return float(math.sqrt(problem.delta / (De @ problem.P @ De)))


# ---------------------------------------------------------------- closed loops (u-NMPC, u_loc)
def region_plant(scenario, psi: float):
    """The plant of the empirical regions: the prediction model itself (no mismatch, exact
    measurements, constant yaw ψ), with the scenario's input delay.  None (the nominal model (1))
    for the paper's designs without delay; for an inner-loop-aware design, the simulated vehicle
    with the design's own lags and gains, its inner loop at rest (hover, level) at t = 0 — the
    augmented state "attitude at rest"."""
    from ..certificates.flight import FlightDesign
    from ..simulation.plant import PlantSettings
    delay = scenario.settings.delay_steps
    if isinstance(scenario.design, FlightDesign):
        L = scenario.design.spec.loop
        tau_T = L.tau_thrust if scenario.design.spec.layout.thrust else 0.0
        return PlantSettings.from_inner_loop(L, tau_thrust=tau_T, delay_steps=delay, yaw0=float(psi))
    return PlantSettings(delay_steps=delay, yaw0=float(psi)) if delay else None


#: the solve path a closed loop falls back to when a faster one fails (the region is the controller's,
#: not the solver's: casadi_sqp stops far from hover where IPOPT still solves, results/campaigns.md)
FALLBACK_SOLVER = "casadi_ipopt"


def closed_loop_point(scenario, x0, psi: float, steps: int, settle_s: float = 1.0, tol: float = 0.01,
                      index: int = 0) -> dict:
    """One closed loop from (x0, ψ) on :func:`region_plant`: did it converge within ``steps``
    (module doc)?  The run ends as soon as it has settled (``RunOptions.settle``).  A run that a
    failed solve stops is repeated with :data:`FALLBACK_SOLVER` (``backend`` says which ran)."""
    from ..simulation.closed_loop import STATE_COLUMNS, RunOptions, run_closed_loop
    from ..simulation.metrics import convergence_time
    t0 = time.perf_counter()
    x0 = np.asarray(x0, float)
    sc = scenario.replace(x0=x0, psi=float(psi))
    opts = RunOptions(steps=steps, plant=region_plant(sc, psi), settle=(tol, settle_s))
    fast = sc.controller != "local" and sc.settings.solver != FALLBACK_SOLVER
    # the fast path without restarts: where it fails, the fallback (with the scenario's restarts) decides
    first_sc = sc.with_settings(restarts=0) if fast else sc
    r = run_closed_loop(first_sc, options=opts, controller=cached_controller(first_sc))
    first = "" if r.completed else r.stopped
    if not r.completed and fast:
        sc = sc.with_settings(solver=FALLBACK_SOLVER, solver_options={})     # another solver: its own defaults
        r = run_closed_loop(sc, options=opts, controller=cached_controller(sc))
    veh = scenario.design.spec.vehicle
    inputs_ok = bool(len(r.inputs)) and bool(veh.contains_input(r.inputs, tol=1e-9).all())
    n = max(2, int(round(settle_s / veh.dt)))
    tail = r.states[-n:]
    dist = float(np.max(np.abs(tail))) if np.all(np.isfinite(tail)) else float("inf")
    ok = r.completed and inputs_ok and dist <= tol
    return {"point": int(index), **_state_columns(STATE_COLUMNS, x0), "psi": float(psi), "converged": bool(ok),
            "status": "completed" if r.completed else f"stopped: {r.stopped}", "inputs_in_U": inputs_ok,
            "final_distance": dist, "convergence_s": convergence_time(r) if r.completed else float("nan"),
            "simulated_s": float(r.log["t"].iloc[-1]), "backend": r.backend, "first_failure": first,
            "seconds": time.perf_counter() - t0}


def closed_loop_ray(scenario, direction, r_max: float, tol: float, steps: int, psi: float = 0.0, index: int = 0,
                    settle_s: float = 1.0, conv_tol: float = 0.01) -> dict:
    """Bisection of the empirical region of attraction along r·direction (closed loops; a
    direction of the plant's state [x, y, z, vx, vy, vz])."""
    from ..simulation.closed_loop import STATE_COLUMNS
    d = np.asarray(direction, float)
    t0 = time.perf_counter()
    lo, hi, n = bisect_radius(lambda r: closed_loop_point(scenario, r * d, psi, steps, settle_s, conv_tol)["converged"],
                              r_max, tol)
    return {"ray": int(index), **_ray_columns(STATE_COLUMNS, d), "psi": psi, "radius": lo, "radius_out": hi,
            "runs": n, "seconds": time.perf_counter() - t0}


def _closed_loop_grid(grid: SliceGrid):
    from ..simulation.closed_loop import STATE_COLUMNS
    for s in grid.states:
        if s not in STATE_COLUMNS:
            raise ParameterError(f"slice {grid.label}: closed loops start from the plant's state "
                                 f"({', '.join(STATE_COLUMNS)}) with the attitude at rest; {s!r} is not one of them")
    return np.concatenate(grid.lines(STATE_COLUMNS, np.zeros(6)))


def _scenario_spec(scenario, **extra) -> dict:
    return _spec(scenario.design, scenario=scenario.name, controller=scenario.controller, horizon=scenario.horizon,
                 solver=scenario.settings.solver if scenario.controller != "local" else "",
                 delay_steps=scenario.settings.delay_steps, **extra)


def closed_loop_slice_campaign(scenario, grid: SliceGrid, steps: int = 100, name: str | None = None,
                               settle_s: float = 1.0, tol: float = 0.01, batch: int = 1) -> Campaign:
    """The empirical region of attraction on a slice of the plant's state: one closed loop per grid
    point (``batch`` points per task)."""
    pts = _closed_loop_grid(grid)
    tasks = [Task(f"{grid.label}/p{i:06d}", closed_loop_points, (scenario, pts[i:i + batch], grid.psi, steps,
                                                                  settle_s, tol), {"start": i})
             for i in range(0, len(pts), batch)]
    return Campaign(name or f"roa-cl-{grid.label}", tasks,
                    _scenario_spec(scenario, grid=grid, steps=steps, settle_s=settle_s, tol=tol))


def closed_loop_points(scenario, points, psi: float, steps: int, settle_s: float = 1.0, tol: float = 0.01,
                       start: int = 0) -> list[dict]:
    """:func:`closed_loop_point` for consecutive points (indices from ``start``)."""
    return [closed_loop_point(scenario, x, psi, steps, settle_s, tol, start + i) for i, x in enumerate(points)]


def closed_loop_ray_campaign(scenario, directions, r_max: float = 2.0, tol: float = 0.01, steps: int = 100,
                             psi: float = 0.0, name: str = "rays-cl", settle_s: float = 1.0,
                             conv_tol: float = 0.01) -> Campaign:
    """The empirical region of attraction along rays (directions of the plant's state, (n, 6))."""
    D = _check_directions(directions, 6)
    tasks = [Task(f"ray{i:06d}", closed_loop_ray, (scenario, d, r_max, tol, steps, psi),
                  {"index": i, "settle_s": settle_s, "conv_tol": conv_tol}) for i, d in enumerate(D)]
    return Campaign(name, tasks, _scenario_spec(scenario, directions=D, r_max=r_max, tol=tol, steps=steps,
                                                settle_s=settle_s, conv_tol=conv_tol))


# ---------------------------------------------------------------- u-NMPC: the certified set {V_N <= c_ℓ}
@dataclass(frozen=True)
class CertifiedSet:
    """The set {V_N <= ``level``} a u-NMPC horizon certificate covers at horizon ``N`` (``level``
    None: α_N <= 0, the certificate does not certify N); ``alpha`` = α_N, ``N_min`` the smallest
    certified horizon of that certificate, ``source`` what it is."""

    N: int
    level: float | None
    alpha: float
    N_min: int | None
    source: str

    @property
    def certified(self) -> bool:
        return self.level is not None


CERTIFICATES = ("growth", "optimized", "paper")


def certified_set(design, N: int, certificate: str = "growth") -> CertifiedSet:
    """The certified set of the u-NMPC of ``design`` at horizon N.  For the paper's designs
    (:mod:`thrust_nmpc.certificates.horizon`): ``growth`` — the growth bound with the design's own
    gains and M; ``optimized`` — the growth bound with the gains and M that maximise c_ℓ at N
    (``thrust-nmpc tune optimize --bound growth --horizon N``, :func:`~thrust_nmpc.certificates.
    optimize.optimize_certificate`); ``paper`` — the paper's bound (43)-(49), c of (43), N_U of (20).
    V_N itself does not depend on them (u-NMPC has no terminal
    ingredients), so both sets are sublevel sets of the same function.  For an inner-loop-aware
    design: its relaxed-DP certificate (:mod:`thrust_nmpc.certificates.flight`)."""
    from ..certificates.flight import FlightDesign
    from ..certificates.horizon import alpha_lp, horizon_certificate
    if certificate not in CERTIFICATES:
        raise ParameterError(f"certificate={certificate!r} is not one of {CERTIFICATES}")
    if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 2:
        raise ParameterError(f"N={N!r} must be an integer >= 2 (relaxed dynamic programming)")
    if isinstance(design, FlightDesign):
        alpha = alpha_lp(design.gammas[:N]) if N <= len(design.gammas) else float("nan")
        return CertifiedSet(int(N), design.sublevel if alpha > 0 else None, float(alpha), design.N_min,
                            "relaxed DP around the LQR (certificates/flight.py)")
    spec = design.spec.replace(scheme="u-nmpc")
    if certificate in ("growth", "paper"):
        c = horizon_certificate(spec, certificate, N=int(N))
        src = (f"{certificate} bound, the design's gains (k1 = {float(spec.gains.K1[0]):.4g}, "
               f"k2 = {float(spec.gains.K2[0]):.4g})")
    else:
        from ..certificates.optimize import optimize_certificate
        c = optimize_certificate(spec, "growth", horizon=int(N)).certificate
        src = (f"growth bound, optimised at N = {N} (k1 = {float(c.spec.gains.K1[0]):.4g}, "
               f"k2 = {float(c.spec.gains.K2[0]):.4g}, tune optimize --bound growth --horizon {N})")
    return CertifiedSet(int(N), c.sublevel if c.certified else None, float(c.alpha), c.N_min, src)


def _value_solver(problem: NMPCProblem, solver: str):
    """One compiled solver per (problem, solver) in each worker process (building it is the slow
    part; every solve of :func:`value_points` starts from its own guesses)."""
    from ..nmpc.solver import NMPCSolver
    mode = "persistent" if solver.startswith("casadi_") or solver == "cyipopt" else "rebuild"
    return worker_cached("value-solver", (problem, solver), lambda: NMPCSolver(problem, solver, {}, mode))


def value_points(problem: NMPCProblem, psi: float, points, level: float, solver: str = "casadi_sqp",
                 starts: int = 4) -> list[dict]:
    """V_N at each state (u-NMPC), the lowest value over the cold start and ``starts`` perturbed
    starts (:meth:`~thrust_nmpc.nmpc.solver.NMPCSolver.solve_multistart`: a symmetric KKT point
    can be a saddle), and whether V_N <= ``level`` (c_ℓ)."""
    s = _value_solver(problem, solver)
    names = problem.model.state_names
    rows = []
    for x in np.asarray(points, float):
        t0 = time.perf_counter()
        best, every = s.solve_multistart(x, psi, starts)
        cold = every[0]
        rows.append({**_state_columns(names, x), "psi": psi, "certified": bool(best.success and best.value <= level),
                     "V": best.value if best.success else float("nan"), "level": level, "status": best.status,
                     "V_cold": cold.value if cold.success else float("nan"),
                     "starts_ok": sum(r.success for r in every), "seconds": time.perf_counter() - t0})
    return rows


def value_slice_campaign(problem: NMPCProblem, grid: SliceGrid, level: float, solver: str = "casadi_sqp",
                         name: str | None = None, starts: int = 4) -> Campaign:
    """{V_N <= level} on a slice: one task per grid line (:func:`value_points`)."""
    m = problem.model
    tasks = [Task(f"{grid.label}/line{j:04d}", value_points, (problem, grid.psi, X, level, solver, starts))
             for j, X in enumerate(grid.lines(m.state_names, m.x_e))]
    return Campaign(name or f"certified-{grid.label}", tasks, _spec(problem, grid=grid, level=level, solver=solver,
                                                                     starts=starts))


def value_ray(problem: NMPCProblem, psi: float, direction, level: float, r_max: float, tol: float,
              solver: str = "casadi_sqp", index: int = 0, starts: int = 4) -> dict:
    """Bisection of the radius of {V_N <= level} along x_e + r·direction (:func:`bisect_radius`:
    sets far smaller than ``tol`` are resolved to 2 %)."""
    d = np.asarray(direction, float)
    x_e = problem.model.x_e
    t0 = time.perf_counter()
    lo, hi, n = bisect_radius(
        lambda r: value_points(problem, psi, [x_e + r * d], level, solver, starts)[0]["certified"], r_max, tol)
    return {"ray": int(index), **_ray_columns(problem.model.state_names, d), "psi": psi, "radius": lo,
            "radius_out": hi, "level": level, "solves": n, "seconds": time.perf_counter() - t0}


def value_ray_campaign(problem: NMPCProblem, directions, level: float, r_max: float = 2.0, tol: float = 0.005,
                       psi: float = 0.0, solver: str = "casadi_sqp", name: str = "rays-certified",
                       starts: int = 4) -> Campaign:
    """{V_N <= level} along rays (state-space directions (n, nx))."""
    D = _check_directions(directions, problem.model.nx)
    tasks = [Task(f"ray{i:06d}", value_ray, (problem, psi, d, level, r_max, tol, solver), {"index": i, "starts": starts})
             for i, d in enumerate(D)]
    return Campaign(name, tasks, _spec(problem, directions=D, level=level, r_max=r_max, tol=tol, solver=solver,
                                       starts=starts))


def _check_directions(directions, nx: int) -> np.ndarray:
    D = np.asarray(directions, float)
    if D.ndim != 2 or D.shape[1] != nx or not np.all(np.isfinite(D)) or np.any(np.linalg.norm(D, axis=1) == 0):
        raise ParameterError(f"directions has shape {D.shape}: expected (n, {nx}) finite non-zero vectors")
    return D


# ---------------------------------------------------------------- cross-check and summaries
def cross_check(table: pd.DataFrame, problem: NMPCProblem, grid: SliceGrid | None = None) -> dict:
    """Re-verify every point of an X_N table independently of the oracle: a ``feasible`` row's
    plan re-simulated (inputs in U, x(N) ∈ X_f); an ``infeasible`` row's proof re-evaluated
    (the gap of its direction h — with its multipliers μ for a dual separation proof — > 0); an ``unknown`` row near the boundary (with a
    ``grid``: within two grid cells of a feasible point).  Returns the counts; ``passed`` when
    every point is accounted for."""
    names = problem.model.state_names
    X = table[list(names)].to_numpy(float)
    out = {"points": len(table), "feasible": 0, "feasible_verified": 0, "infeasible": 0, "infeasible_proved": 0,
           "unknown": 0, "unknown_near_boundary": 0, "errors": int((table.get("error", pd.Series([""])) != "").sum())}
    proofs = ProofCheck(problem)
    for i, row in enumerate(table.itertuples(index=False)):
        v = getattr(row, "verdict", None)
        if not isinstance(v, str):
            continue
        out[v] += 1
        psi = float(row.psi)
        if v == "feasible":
            U = np.asarray(row.plan, float).reshape(problem.N, problem.model.nu)
            out["feasible_verified"] += verify_plan(problem, X[i], psi, U)[0]
        elif v == "infeasible":
            mu, tree = getattr(row, "mu", None), getattr(row, "proof", None)
            tree = tree if isinstance(tree, str) and tree else None          # (NaN in a table read back)
            out["infeasible_proved"] += proofs.gap(X[i], psi, None if tree else np.asarray(row.h, float),
                                                   None if mu is None or np.ndim(mu) == 0 else mu, tree) > 0
    if grid is not None and out["unknown"]:
        ia, ib = (state_index(names, s) for s in grid.states)
        a, b = grid.axes()
        da, db = a[1] - a[0], b[1] - b[0]
        F = X[table["verdict"].to_numpy() == "feasible"][:, [ia, ib]]
        for x in X[table["verdict"].to_numpy() == "unknown"][:, [ia, ib]]:
            near = len(F) and np.any((np.abs(F[:, 0] - x[0]) <= 2 * da + 1e-12) & (np.abs(F[:, 1] - x[1]) <= 2 * db + 1e-12))
            out["unknown_near_boundary"] += bool(near)
    out["passed"] = bool(out["feasible_verified"] == out["feasible"] and out["infeasible_proved"] == out["infeasible"]
                         and (grid is None or out["unknown_near_boundary"] == out["unknown"]) and not out["errors"])
    return out


def area_fraction(table: pd.DataFrame, column: str) -> float:
    """Share of the grid points where ``column`` is True."""
    return float(table[column].astype(bool).mean()) if len(table) else float("nan")


def _spec(design_or_problem, **extra) -> dict:
    """The JSON description of a campaign (enters its fingerprint)."""
    p = design_or_problem
    design = p.design if isinstance(p, NMPCProblem) else p
    out = {"design": design.spec.name, "scheme": design.spec.scheme, "P": np.round(design.P, 12).tolist(),
           "delta": design.delta, "Q": design.spec.Q.tolist(), "R": design.spec.R.tolist()}
    if isinstance(p, NMPCProblem):
        out.update(N=p.N, model=p.model.name, states=list(p.model.state_names))
    for k, v in extra.items():
        out[k] = (np.round(v, 12).tolist() if isinstance(v, np.ndarray) else
                  {"states": v.states, "ranges": v.ranges, "shape": v.shape, "psi": v.psi} if isinstance(v, SliceGrid)
                  else v)
    return out
