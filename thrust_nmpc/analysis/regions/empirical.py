"""The empirical region of attraction of u-NMPC (and of u_loc alone, Scenario 4's controller):
closed loops on the prediction model itself (:func:`region_plant`), one per point or bisected
along rays.  A state is ``converged`` when the run completes, every applied input lies in U (4),
and over its last ``settle_s`` seconds every state stays within ``tol`` of x_e."""

from __future__ import annotations

import time

import numpy as np

from ...campaigns.cache import cached_controller
from ...campaigns.engine import Campaign, Task
from ...checks import integer, number
from ...errors import ParameterError
from .bisection import bisect_radius
from .geometry import SliceGrid, check_directions, ray_columns, state_columns
from .records import campaign_spec


def region_plant(scenario, psi: float):
    """The plant of the empirical regions: the prediction model itself (no mismatch, exact
    measurements, constant yaw ψ), with the scenario's input delay.  None (the nominal model (1))
    for the paper's designs without delay; for an inner-loop-aware design, the simulated vehicle
    with the design's own lags and gains, its inner loop at rest (hover, level) at t = 0 — the
    augmented state "attitude at rest"."""
    from ...simulation.plant import PlantSettings
    delay = scenario.settings.delay_steps
    L = scenario.design.inner_loop
    if L is not None:
        tau_T = L.tau_thrust if L.thrust_state else 0.0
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
    from ...simulation.closed_loop import STATE_COLUMNS, RunOptions, run_closed_loop
    from ...simulation.metrics import convergence_time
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
    return {"point": int(index), **state_columns(STATE_COLUMNS, x0), "psi": float(psi), "converged": bool(ok),
            "status": "completed" if r.completed else f"stopped: {r.stopped}", "inputs_in_U": inputs_ok,
            "final_distance": dist, "convergence_s": convergence_time(r) if r.completed else float("nan"),
            "simulated_s": float(r.log["t"].iloc[-1]), "backend": r.backend, "first_failure": first,
            "seconds": time.perf_counter() - t0}


def closed_loop_ray(scenario, direction, r_max: float, tol: float, steps: int, psi: float = 0.0, index: int = 0,
                    settle_s: float = 1.0, conv_tol: float = 0.01) -> dict:
    """Bisection of the empirical region of attraction along r·direction (closed loops; a
    direction of the plant's state [x, y, z, vx, vy, vz])."""
    from ...simulation.closed_loop import STATE_COLUMNS
    d = np.asarray(direction, float)
    t0 = time.perf_counter()
    lo, hi, n = bisect_radius(lambda r: closed_loop_point(scenario, r * d, psi, steps, settle_s, conv_tol)["converged"],
                              r_max, tol)
    return {"ray": int(index), **ray_columns(STATE_COLUMNS, d), "psi": psi, "radius": lo, "radius_out": hi,
            "runs": n, "seconds": time.perf_counter() - t0}


def _closed_loop_grid(grid: SliceGrid):
    from ...simulation.closed_loop import STATE_COLUMNS
    for s in grid.states:
        if s not in STATE_COLUMNS:
            raise ParameterError(f"slice {grid.label}: closed loops start from the plant's state "
                                 f"({', '.join(STATE_COLUMNS)}) with the attitude at rest; {s!r} is not one of them")
    return np.concatenate(grid.lines(STATE_COLUMNS, np.zeros(6)))


def _scenario_spec(scenario, **extra) -> dict:
    return campaign_spec(scenario.design, scenario=scenario.name, controller=scenario.controller, horizon=scenario.horizon,
                 solver=scenario.settings.solver if scenario.controller != "local" else "",
                 delay_steps=scenario.settings.delay_steps, **extra)


def check_settle(steps: int, settle_s: float, dt: float, tol: float | None = None) -> None:
    """A run of ``steps`` steps of ``dt`` can only count as converged when the settling window
    ``settle_s`` fits in it: a longer window (no run could ever converge) is refused."""
    steps = integer("steps", steps, low=1)
    settle_s = number("settle_s", settle_s, low=0.0, low_open=True)
    if tol is not None:
        number("tol", tol, low=0.0, low_open=True)
    if settle_s > steps * dt + 1e-12:
        raise ParameterError(f"settle_s={settle_s:g} s is longer than the simulated run (steps={steps} × "
                             f"Δt {dt:g} s = {steps * dt:g} s): no run could count as converged")


def closed_loop_slice_campaign(scenario, grid: SliceGrid, steps: int = 100, name: str | None = None,
                               settle_s: float = 1.0, tol: float = 0.01, batch: int = 1) -> Campaign:
    """The empirical region of attraction on a slice of the plant's state: one closed loop per grid
    point (``batch`` points per task)."""
    check_settle(steps, settle_s, scenario.design.spec.vehicle.dt, tol)
    batch = integer("batch", batch, low=1)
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
    check_settle(steps, settle_s, scenario.design.spec.vehicle.dt, conv_tol)
    r_max = number("r_max", r_max, low=0.0, low_open=True)
    tol = number("tol", tol, low=0.0, low_open=True)
    D = check_directions(directions, 6)
    tasks = [Task(f"ray{i:06d}", closed_loop_ray, (scenario, d, r_max, tol, steps, psi),
                  {"index": i, "settle_s": settle_s, "conv_tol": conv_tol}) for i, d in enumerate(D)]
    return Campaign(name, tasks, _scenario_spec(scenario, directions=D, r_max=r_max, tol=tol, steps=steps,
                                                settle_s=settle_s, conv_tol=conv_tol))
