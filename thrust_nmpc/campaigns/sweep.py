"""The robustness sweep (:mod:`thrust_nmpc.simulation.robustness`) as a campaign: one task per
point, each compiling its controller once per worker process, and the files it writes.

``thrust-nmpc run experiment --sweep`` runs :func:`run_sweep` on a LocalCluster; its parts go to
``robustness-campaign/`` under the output folder, so an interrupted sweep resumes where it stopped.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Callable

import pandas as pd

from ..simulation import robustness
from . import engine
from .cache import cached_controller
from .engine import Campaign, Progress, Task
from .store import META_COLUMNS

log = logging.getLogger(__name__)

SWEEP_FILES = ["robustness_points.csv", "robustness.csv", "robustness.md"]


def sweep_task(scenario, axis: str, value, plant, compensated: bool, steps: int) -> dict:
    """One point of the sweep on a worker: :func:`~thrust_nmpc.simulation.robustness.sweep_point`
    with the worker's cached controller of that point's settings."""
    controller = cached_controller(robustness.point_scenario(scenario, plant, compensated))
    return robustness.sweep_point(scenario, axis, value, plant, compensated, steps, controller=controller)


def sweep_campaign(scenarios, steps: int = 100, grid: dict | None = None, delay_compensation_too: bool = True,
                   name: str = "robustness") -> Campaign:
    """The sweep of every scenario of ``scenarios`` as a campaign of :func:`sweep_task` tasks."""
    tasks, spec = [], {"steps": steps, "grid": grid or robustness.DEFAULT_GRID, "scenarios": []}
    for sc in scenarios:
        spec["scenarios"].append({"name": sc.name, "controller": sc.scheme, "horizon": sc.horizon,
                                  "settings": repr(sc.settings), "x0": sc.x0.tolist()})
        for axis, v, ps, comp in robustness.sweep_points(grid, delay_compensation_too):
            tasks.append(Task(f"{sc.name}/{axis}/{v}", sweep_task, (sc, axis, v, ps, comp, steps)))
    return Campaign(name, tasks, spec)


def _points(table: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(the points that ran, the error rows)."""
    errors = table[table["error"] != ""]
    ok = table[table["error"] == ""].drop(columns=[c for c in META_COLUMNS if c in table])
    return ok, errors


def run_sweep(scenarios, steps: int, folder: Path, out_file: Callable[[str], Path],
              progress: Callable[[Progress], None] | None = None, **campaign_kw) -> tuple[pd.DataFrame, int]:
    """Run the sweep of ``scenarios`` (their settings as given) into ``folder`` and write
    ``robustness_points.csv``, ``robustness.csv`` and ``robustness.md`` through ``out_file``;
    returns (the summary, the number of points that raised).  On Ctrl-C the finished points are
    written (``interrupted_sweep`` = True), never the interrupted one, and no summary."""
    from ..reports.markdown import markdown
    campaign = sweep_campaign(scenarios, steps)
    try:
        res = engine.run_campaign(campaign, folder, progress=progress, restart=True, **campaign_kw)
    except KeyboardInterrupt as exc:
        partial = getattr(exc, "partial", None)
        if partial is not None:
            pts, _ = _points(partial.table)
            pts["interrupted_sweep"] = True
            pts.to_csv(out_file("robustness_points.csv"), index=False)
        raise
    points, errors = _points(res.table)
    for _, r in errors.iterrows():
        log.warning("sweep point %s raised: %s", r["task"], r["error"])
    points.to_csv(out_file("robustness_points.csv"), index=False)
    summary = robustness.summarise_sweep(points)
    summary.to_csv(out_file("robustness.csv"), index=False)
    out_file("robustness.md").write_text(markdown(summary))
    return summary, len(errors)
