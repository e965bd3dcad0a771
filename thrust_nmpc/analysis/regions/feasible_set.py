"""X_N, the feasible set of NMPC-t (its region of attraction by recursive feasibility, Theorem 1),
state by state: the pure task functions (a grid line, a ray, independent points), the campaigns
made of them, and the cross-check that re-verifies every row independently of the oracle.

Membership of each state is decided by
:class:`~thrust_nmpc.analysis.feasibility.FeasibilityOracle` (a verified plan: feasible; a
reachability proof: infeasible; else unknown), on the prediction model's own state."""

from __future__ import annotations

import time

import numpy as np
import pandas as pd

from ...campaigns.engine import Campaign, Task
from ...checks import number
from ...errors import ParameterError
from ...nmpc.problem import NMPCProblem
from ...nmpc.dual_separation import ProofCheck
from ..feasibility import FeasibilityOracle, terminal_values, verify_plan
from .bisection import bisect_radius
from .geometry import SliceGrid, check_directions, ray_columns, state_columns, state_index, terminal_set_radius
from .records import campaign_spec


def feasibility_line(problem: NMPCProblem, psi: float, points, starts: int = 2) -> list[dict]:
    """Classify the states ``points`` (n, nx) in order, each starting from its neighbour's plan and
    proof: one row per point."""
    oracle = FeasibilityOracle(problem, psi, starts=starts)
    names = problem.model.state_names
    rows = []
    for x in np.asarray(points, float):
        f = oracle.classify(x)
        rows.append({**state_columns(names, x), "psi": psi, "feasible": f.feasible, "verdict": f.verdict,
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
    return {"ray": int(index), **ray_columns(problem.model.state_names, d), "psi": psi, "radius": lo,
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
    return Campaign(name or f"roa-{grid.label}", tasks, campaign_spec(problem, grid=grid))


def ray_campaign(problem: NMPCProblem, directions, r_max: float = 2.0, tol: float = 0.01, psi: float = 0.0,
                 name: str = "rays") -> Campaign:
    """X_N along rays (state-space directions (n, nx), e.g. :func:`embed_directions`): one task per
    direction (:func:`feasibility_ray`)."""
    r_max = number("r_max", r_max, low=0.0, low_open=True)
    tol = number("tol", tol, low=0.0, low_open=True)
    D = check_directions(directions, problem.model.nx)
    for d in D:
        terminal_set_radius(problem, d, psi)
    tasks = [Task(f"ray{i:06d}", feasibility_ray, (problem, psi, d, r_max, tol), {"index": i}) for i, d in enumerate(D)]
    return Campaign(name, tasks, campaign_spec(problem, directions=D, r_max=r_max, tol=tol, psi=psi))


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
