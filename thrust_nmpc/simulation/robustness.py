"""Robustness sweep (Section VII conditions): how much attitude lag, thrust mismatch and input
delay each controller still stabilizes from its x0 with inputs inside (4).

One mismatch at a time, the others at zero (the nominal plant otherwise).  A run *stabilizes* as
:func:`.metrics.assess` says: it completes, every applied input lies in U (4), and over its last
2 s the vehicle has settled (a constant offset is allowed: thrust mismatch without integral action
leaves one, reported as ``offset_m``).  The sweep reports, per axis, the largest grid value such
that it and every smaller value stabilize, and the residual motion at each point
(``amplitude_m``), which shows limit cycles (e.g. the one-step delay without compensation).  On the
delay axis the controller is run both as the paper's (uncompensated) and predicting through its
own queued outputs (``delay_steps`` equal to the plant's: "compensated").

The points are independent: :func:`sweep_campaign` makes them a campaign
(:mod:`thrust_nmpc.campaigns`, one :func:`sweep_point` task per point) that ``thrust-nmpc run
experiment --sweep`` runs on Dask; :func:`robustness_sweep` runs them here, one after the other.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .closed_loop import RunOptions, run_closed_loop
from .metrics import assess
from .plant import PlantSettings
from .scenario import Scenario

DEFAULT_GRID = {
    "tau_roll_pitch": [0.0, 0.02, 0.05, 0.08, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5],
    "gain_thrust_low": [1.0, 0.95, 0.9, 0.85, 0.8, 0.7, 0.6, 0.5],
    "gain_thrust_high": [1.0, 1.05, 1.1, 1.2, 1.3, 1.5, 1.7, 2.0],
    "delay_steps": [0, 1, 2, 3, 4, 5],
}


def _axis_settings(axis: str, v) -> PlantSettings:
    """The plant of one point: ``tau_roll_pitch`` sets both time constants, ``gain_thrust_low`` /
    ``_high`` the thrust gain, any other axis the PlantSettings field of its name."""
    if axis == "tau_roll_pitch":
        return PlantSettings(tau_roll=float(v), tau_pitch=float(v))
    field = "gain_thrust" if axis.startswith("gain_thrust") else axis
    return PlantSettings(**{field: (int(v) if field == "delay_steps" else float(v))})


def sweep_points(grid: dict | None = None, delay_compensation_too: bool = True) -> list[tuple[str, object, PlantSettings, bool]]:
    """The sweep's points: (axis label, value, plant settings, compensated)."""
    grid = grid or DEFAULT_GRID
    points = []
    for axis, values in grid.items():
        variants = [False, True] if (axis == "delay_steps" and delay_compensation_too) else [False]
        for comp in variants:
            for v in values:
                ps = _axis_settings(axis, v)
                points.append((axis + (" (compensated)" if comp else ""), v, ps, comp))
    return points


def sweep_point(scenario: Scenario, axis: str, value, plant: PlantSettings, compensated: bool, steps: int) -> dict:
    """One point of the sweep: a closed loop on ``plant`` and its assessment (a pure function; the
    controller is compiled once per process, :func:`~thrust_nmpc.campaigns.cache.cached_controller`)."""
    from ..campaigns.cache import cached_controller
    sc = scenario.with_settings(delay_steps=plant.delay_steps if compensated else 0)
    r = run_closed_loop(sc, options=RunOptions(plant=plant, steps=steps), controller=cached_controller(sc))
    return {"controller": scenario.name, "axis": axis, "value": value, **assess(r, scenario.design.spec.vehicle)}


def sweep_campaign(scenarios, steps: int = 100, grid: dict | None = None, delay_compensation_too: bool = True,
                   name: str = "robustness"):
    """The sweep of every scenario of ``scenarios`` as a campaign of :func:`sweep_point` tasks."""
    from ..campaigns.engine import Campaign, Task
    tasks, spec = [], {"steps": steps, "grid": grid or DEFAULT_GRID, "scenarios": []}
    for sc in scenarios:
        spec["scenarios"].append({"name": sc.name, "controller": sc.controller, "horizon": sc.horizon,
                                  "settings": repr(sc.settings), "x0": sc.x0.tolist()})
        for axis, v, ps, comp in sweep_points(grid, delay_compensation_too):
            tasks.append(Task(f"{sc.name}/{axis}/{v}", sweep_point, (sc, axis, v, ps, comp, steps)))
    return Campaign(name, tasks, spec)


def summarise_sweep(points: pd.DataFrame) -> pd.DataFrame:
    """Per (controller, axis): the largest value such that it and every smaller value stabilize."""
    summary = []
    for (name, axis), g in points.groupby(["controller", "axis"], sort=False):
        ok = g["stabilized"].to_numpy()
        n_ok = int(np.argmin(ok)) if not ok.all() else len(ok)
        summary.append({"controller": name, "axis": axis,
                        "largest_stabilized": g["value"].iloc[n_ok - 1] if n_ok else np.nan,
                        "first_failing": g["value"].iloc[n_ok] if n_ok < len(ok) else np.nan,
                        "amplitude_at_first_failing_m": g["amplitude_m"].iloc[n_ok] if n_ok < len(ok) else np.nan})
    return pd.DataFrame(summary)


def robustness_sweep(scenario: Scenario, grid: dict | None = None, steps: int = 100,
                     delay_compensation_too: bool = True) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Run the sweep with ``scenario``'s controller settings; returns (every point, the summary)."""
    rows = [sweep_point(scenario, axis, v, ps, comp, steps)
            for axis, v, ps, comp in sweep_points(grid, delay_compensation_too)]
    points = pd.DataFrame(rows)
    return points, summarise_sweep(points)
