"""From where is it safe?  Regions of attraction of the paper's controllers (Remark 3), estimated
by campaigns of independent tasks (:mod:`thrust_nmpc.campaigns`).

**NMPC-t.**  By recursive feasibility (Theorem 1) its region of attraction is its feasible set
X_N: the states from which the N-step problem (6)-(7) with the terminal constraint x(N) ∈ X_f has
a solution.  Membership of each state is decided by
:class:`~thrust_nmpc.analysis.feasibility.FeasibilityOracle` (a verified plan: feasible; a
reachability proof: infeasible; else unknown).  Estimated by

* 2-D slices on a grid (:func:`slice_campaign`): two states vary, every other state sits at its
  rest value (``model.x_e``: 0 for the paper's model; the attitude at its set-point for augmented
  models); one task per grid line, solved in order so that each state starts from its
  neighbour's plan and proof;
* bisection along rays x_e + r·d (:func:`ray_campaign`, random directions uniform on the unit
  sphere of the coordinates divided by ``scale``): per direction the largest radius with a
  verified plan (``radius``) and the smallest radius found outside (``radius_out``);
* an inner ellipsoid {xᵀPx <= λ} (X_f's shape, λ = κ·δ) fitted to the ray radii
  (:func:`inner_ellipsoid_level`) and verified by sampling (:func:`ellipsoid_campaign`).

**u-NMPC** (and u_loc alone, Scenario 4's controller).  The *empirical* region of attraction is
sampled by closed loops (:func:`closed_loop_slice_campaign`, :func:`closed_loop_ray_campaign`):
a state is ``converged`` when the run completes, every applied input lies in U (4), and over its
last ``settle_s`` seconds every state stays within ``tol`` of x_e.  The *certified* region of a
horizon certificate (:mod:`thrust_nmpc.certificates.horizon`) is {V_N <= c_ℓ}
(:func:`value_slice_campaign`, :func:`value_ray_campaign`: V_N solved at each point).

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

from ..campaigns.engine import Campaign, Task
from ..errors import ParameterError
from ..nmpc.problem import NMPCProblem
from ..nmpc.reachability import SeparationBound
from .feasibility import FeasibilityOracle, verify_plan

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


def _state_columns(names, x) -> dict:
    return {n: float(v) for n, v in zip(names, x)}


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
                     "in_Xf": bool(x @ problem.P @ x <= problem.delta),
                     "plan": None if f.inputs is None else np.asarray(f.inputs, float).ravel().tolist(),
                     "h": None if f.h is None else np.asarray(f.h, float).tolist()})
    return rows


def feasibility_ray(problem: NMPCProblem, psi: float, direction, r_max: float, tol: float, rest=None,
                    index: int = 0) -> dict:
    """Bisection of the radius of X_N along rest + r·direction on [0, r_max] to ``tol``."""
    d = np.asarray(direction, float)
    x_e = problem.model.x_e if rest is None else np.asarray(rest, float)
    oracle = FeasibilityOracle(problem, psi)
    t0 = time.perf_counter()
    n, unknown = 0, 0

    def member(r):
        nonlocal n, unknown
        n += 1
        f = oracle.classify(x_e + r * d)
        unknown += f.verdict == "unknown"
        return f

    lo, hi, why = 0.0, r_max, ""
    f = member(r_max)
    if f.feasible:
        lo, why = r_max, "feasible at r_max"
    else:
        why = f.verdict
        while hi - lo > tol:
            mid = 0.5 * (lo + hi)
            f = member(mid)
            if f.feasible:
                lo = mid
            else:
                hi, why = mid, f.verdict
    names = problem.model.state_names
    return {"ray": int(index), **{f"d_{k}": float(v) for k, v in zip(names, d)}, "psi": psi, "radius": lo,
            "radius_out": hi if lo < r_max else float("nan"), "outer_verdict": why, "solves": n,
            "unknown": unknown, "Xf_radius": float(math.sqrt(problem.delta / (d @ problem.P @ d))),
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
    """X_N along rays: one task per direction (:func:`feasibility_ray`)."""
    if not (r_max > 0 and tol > 0):
        raise ParameterError(f"r_max={r_max!r} and tol={tol!r} must be > 0")
    D = np.asarray(directions, float)
    tasks = [Task(f"ray{i:06d}", feasibility_ray, (problem, psi, d, r_max, tol), {"index": i}) for i, d in enumerate(D)]
    return Campaign(name, tasks, _spec(problem, directions=D, r_max=r_max, tol=tol, psi=psi))


def inner_ellipsoid_level(rays: pd.DataFrame, P, names) -> float:
    """The largest λ with {xᵀPx <= λ} inside the star of the ray radii: min_i radius_i² d_iᵀPd_i
    (an estimate from samples; :func:`ellipsoid_campaign` verifies it)."""
    D = rays[[f"d_{n}" for n in names]].to_numpy()
    r = rays["radius"].to_numpy()
    return float(np.min(r ** 2 * np.einsum("ij,jk,ik->i", D, P, D)))


def ellipsoid_samples(P, level: float, n: int, seed: int = 0, rest=None) -> np.ndarray:
    """``n`` states in {xᵀPx <= level} (around ``rest``): half on its boundary, half uniform inside."""
    from ..certificates.ellipsoid import Ellipsoid
    E = Ellipsoid(np.asarray(P, float), level)
    rng = np.random.default_rng(seed)
    X = np.concatenate([E.sample_boundary(n - n // 2, rng), E.sample_interior(n // 2, rng)])
    return X + (0 if rest is None else np.asarray(rest, float))


def ellipsoid_campaign(problem: NMPCProblem, level: float, samples: int = 1000, seed: int = 0, psi: float = 0.0,
                       batch: int = 50, name: str = "ellipsoid") -> Campaign:
    """Verify {xᵀPx <= level} ⊆ X_N by sampling (:func:`ellipsoid_samples`), ``batch`` states per task."""
    X = ellipsoid_samples(problem.P, level, samples, seed, problem.model.x_e)
    tasks = [Task(f"batch{k:05d}", feasibility_points, (problem, psi, X[k:k + batch]), {"start": k})
             for k in range(0, len(X), batch)]
    return Campaign(name, tasks, _spec(problem, level=level, samples=samples, seed=seed, psi=psi))


def verified_level(samples: pd.DataFrame, P, names, level: float) -> float:
    """The level below which every sampled state was verified feasible: ``level``, or the smallest
    xᵀPx of a sample that was not."""
    X = samples[list(names)].to_numpy()
    bad = ~samples["feasible"].to_numpy(bool)
    if not bad.any():
        return float(level)
    return float(np.min(np.einsum("ij,jk,ik->i", X[bad], P, X[bad])))


# ---------------------------------------------------------------- closed loops (u-NMPC, u_loc)
def closed_loop_point(scenario, x0, psi: float, steps: int, settle_s: float = 1.0, tol: float = 0.01,
                      index: int = 0) -> dict:
    """One closed loop from (x0, ψ): did it converge (module doc)?"""
    from ..simulation.closed_loop import STATE_COLUMNS, RunOptions, run_closed_loop
    from ..simulation.metrics import convergence_time
    t0 = time.perf_counter()
    x0 = np.asarray(x0, float)
    r = run_closed_loop(scenario.replace(x0=x0, psi=float(psi)), options=RunOptions(steps=steps))
    veh = scenario.design.spec.vehicle
    inputs_ok = bool(len(r.inputs)) and bool(veh.contains_input(r.inputs, tol=1e-9).all())
    n = max(2, int(round(settle_s / veh.dt)))
    tail = r.states[-n:]
    dist = float(np.max(np.abs(tail))) if np.all(np.isfinite(tail)) else float("inf")
    ok = r.completed and inputs_ok and dist <= tol
    return {"point": int(index), **_state_columns(STATE_COLUMNS, x0), "psi": float(psi), "converged": bool(ok),
            "status": "completed" if r.completed else f"stopped: {r.stopped}", "inputs_in_U": inputs_ok,
            "final_distance": dist, "convergence_s": convergence_time(r) if r.completed else float("nan"),
            "seconds": time.perf_counter() - t0}


def closed_loop_ray(scenario, direction, r_max: float, tol: float, steps: int, psi: float = 0.0, index: int = 0,
                    settle_s: float = 1.0, conv_tol: float = 0.01) -> dict:
    """Bisection of the empirical region of attraction along r·direction (closed loops)."""
    d = np.asarray(direction, float)
    t0 = time.perf_counter()
    n = 0

    def ok(r):
        nonlocal n
        n += 1
        return closed_loop_point(scenario, r * d, psi, steps, settle_s, conv_tol)["converged"]

    lo, hi = 0.0, r_max
    if ok(r_max):
        lo = r_max
    else:
        while hi - lo > tol:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    from ..simulation.closed_loop import STATE_COLUMNS
    return {"ray": int(index), **{f"d_{k}": float(v) for k, v in zip(STATE_COLUMNS, d)},
            "psi": psi, "radius": lo, "radius_out": hi if lo < r_max else float("nan"), "runs": n,
            "seconds": time.perf_counter() - t0}


def closed_loop_slice_campaign(scenario, grid: SliceGrid, steps: int = 100, name: str | None = None,
                               settle_s: float = 1.0, tol: float = 0.01) -> Campaign:
    """The empirical region of attraction on a slice: one closed loop per grid point."""
    from ..simulation.closed_loop import STATE_COLUMNS
    pts = np.concatenate(grid.lines(STATE_COLUMNS, np.zeros(6)))
    tasks = [Task(f"{grid.label}/p{i:06d}", closed_loop_point, (scenario, x, grid.psi, steps, settle_s, tol),
                  {"index": i}) for i, x in enumerate(pts)]
    return Campaign(name or f"roa-cl-{grid.label}", tasks,
                    _spec(scenario.design, scenario=scenario.name, controller=scenario.controller,
                          horizon=scenario.horizon, grid=grid, steps=steps, settle_s=settle_s, tol=tol))


def closed_loop_ray_campaign(scenario, directions, r_max: float = 2.0, tol: float = 0.01, steps: int = 100,
                             psi: float = 0.0, name: str = "rays-cl") -> Campaign:
    D = np.asarray(directions, float)
    tasks = [Task(f"ray{i:06d}", closed_loop_ray, (scenario, d, r_max, tol, steps, psi), {"index": i})
             for i, d in enumerate(D)]
    return Campaign(name, tasks, _spec(scenario.design, scenario=scenario.name, controller=scenario.controller,
                                       horizon=scenario.horizon, directions=D, r_max=r_max, tol=tol, steps=steps))


# ---------------------------------------------------------------- u-NMPC: the certified set {V_N <= c_ℓ}
_SOLVERS: dict = {}


def _value_solver(problem: NMPCProblem, solver: str):
    """One compiled solver per (problem, solver) in each worker process (building it is the slow
    part; the solves themselves are independent of what was solved before: every solve gets its
    own guess)."""
    import pickle
    key = (pickle.dumps((problem.design.P, problem.design.spec, problem.N)), solver)
    if key not in _SOLVERS:
        from ..nmpc.solver import NMPCSolver
        mode = "persistent" if solver.startswith("casadi_") or solver == "cyipopt" else "rebuild"
        _SOLVERS.clear()
        _SOLVERS[key] = NMPCSolver(problem, solver, {}, mode, restarts=2)
    return _SOLVERS[key]


def value_points(problem: NMPCProblem, psi: float, points, level: float, solver: str = "casadi_ipopt") -> list[dict]:
    """V_N at each state (u-NMPC, from the cold start) and whether V_N <= ``level`` (c_ℓ)."""
    s = _value_solver(problem, solver)
    names = problem.model.state_names
    rows = []
    for x in np.asarray(points, float):
        t0 = time.perf_counter()
        from ..nmpc.warmstart import cold_start
        r = s.solve(x, psi, cold_start(problem, x, psi))
        rows.append({**_state_columns(names, x), "psi": psi, "certified": bool(r.success and r.value <= level),
                     "V": r.value, "level": level, "status": r.status, "seconds": time.perf_counter() - t0})
    return rows


def value_slice_campaign(problem: NMPCProblem, grid: SliceGrid, level: float, solver: str = "casadi_ipopt",
                         name: str | None = None) -> Campaign:
    m = problem.model
    tasks = [Task(f"{grid.label}/line{j:04d}", value_points, (problem, grid.psi, X, level, solver))
             for j, X in enumerate(grid.lines(m.state_names, m.x_e))]
    return Campaign(name or f"certified-{grid.label}", tasks, _spec(problem, grid=grid, level=level))


def value_ray(problem: NMPCProblem, psi: float, direction, level: float, r_max: float, tol: float,
              solver: str = "casadi_ipopt", index: int = 0) -> dict:
    """Bisection of the radius of {V_N <= level} along x_e + r·direction."""
    d = np.asarray(direction, float)
    x_e = problem.model.x_e
    t0 = time.perf_counter()

    def inside(r):
        return value_points(problem, psi, [x_e + r * d], level, solver)[0]["certified"]

    lo, hi = 0.0, r_max
    if inside(r_max):
        lo = r_max
    else:
        while hi - lo > tol:
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if inside(mid) else (lo, mid)
    return {"ray": int(index), **{f"d_{k}": float(v) for k, v in zip(problem.model.state_names, d)}, "psi": psi,
            "radius": lo, "level": level, "seconds": time.perf_counter() - t0}


def value_ray_campaign(problem: NMPCProblem, directions, level: float, r_max: float = 2.0, tol: float = 0.005,
                       psi: float = 0.0, solver: str = "casadi_ipopt", name: str = "rays-certified") -> Campaign:
    D = np.asarray(directions, float)
    tasks = [Task(f"ray{i:06d}", value_ray, (problem, psi, d, level, r_max, tol, solver), {"index": i})
             for i, d in enumerate(D)]
    return Campaign(name, tasks, _spec(problem, directions=D, level=level, r_max=r_max, tol=tol))


# ---------------------------------------------------------------- cross-check and summaries
def cross_check(table: pd.DataFrame, problem: NMPCProblem, grid: SliceGrid | None = None) -> dict:
    """Re-verify every point of an X_N table independently of the oracle: a ``feasible`` row's
    plan re-simulated (inputs in U, x(N) ∈ X_f); an ``infeasible`` row's proof re-evaluated
    (the separation gap of its direction h > 0); an ``unknown`` row near the boundary (with a
    ``grid``: within two grid cells of a feasible point).  Returns the counts; ``passed`` when
    every point is accounted for."""
    names = problem.model.state_names
    X = table[list(names)].to_numpy(float)
    out = {"points": len(table), "feasible": 0, "feasible_verified": 0, "infeasible": 0, "infeasible_proved": 0,
           "unknown": 0, "unknown_near_boundary": 0, "errors": int((table.get("error", pd.Series([""])) != "").sum())}
    bounds: dict = {}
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
            b = bounds.setdefault(psi, SeparationBound(problem, psi))
            out["infeasible_proved"] += b.gap(X[i], np.asarray(row.h, float)) > 0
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
