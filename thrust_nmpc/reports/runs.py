"""Runs of scenario files and what they write: each closed loop's CSV, then Table V and Figures 3-6
(Section VI, :func:`run_table_v`) or the experiment table and Figures 7-9 (Section VII in
simulation, :func:`run_experiment`).

The runs are the scenarios as given (their files' ``[settings]``, with whatever the caller
overrode).  Files are written through ``out_file(name) -> Path`` (the command's output folder,
which records what each run wrote).  Progress is logged (logger ``thrust_nmpc.reports.runs``:
INFO, a line per run and, with ``progress``, per step); a design that ``certify`` rejects is run
with a WARNING.  Ctrl-C raises :class:`~thrust_nmpc.errors.RunInterrupted` after writing what
was computed: the finished runs' CSVs and table, and the interrupted run's partial CSV (its last
row marked ``interrupted``, with the state at which it stopped); the runs after it never start.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import pandas as pd

from ..errors import ParameterError, RunInterrupted
from ..simulation.closed_loop import ClosedLoopResult, RunOptions, run_closed_loop
from ..simulation.scenario import Scenario
from .markdown import markdown
from .tables import table_v_markdown, table_v_row

log = logging.getLogger(__name__)

TABLE_V_FILES = ["table_v.csv", "table_v.md"]
FIGURES_3_6 = ["fig3.png", "fig4.png", "fig5.png", "fig6.png"]
EXPERIMENT_FILES = ["experiment_table.csv", "experiment_table.md", "fig7.png", "fig8.png", "fig9.png"]
#: the columns of the experiment table's Markdown (the CSV has every column of a Table V row)
EXPERIMENT_COLUMNS = ["scenario", "convergence_s", "convergence_y_first_s", "paper_convergence_s",
                      "residual_amplitude_m", "final_position_norm", "compute_median_ms", "compute_max_ms",
                      "over_budget_share", "worst_step_ms", "worst_step_k"]

OutFile = Callable[[str], Path]


@dataclass(frozen=True, eq=False)
class NamedRun:
    """One run of a batch: its output name (``<stem>.csv``), the scenario, and the paper's printed
    values of its Table V row (``[paper]`` of its file)."""

    stem: str
    scenario: Scenario
    paper: dict = field(default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.scenario, Scenario):
            raise ParameterError(f"scenario={self.scenario!r} must be a Scenario")


@dataclass(frozen=True, eq=False)
class BatchResult:
    """What a batch computed: the results of the runs in order, the table (one row per finished
    run), and whether every run completed (a stopped run is written too, its row says why)."""

    results: list
    table: pd.DataFrame

    @property
    def completed(self) -> bool:
        return all(r.completed for r in self.results)


def solve_path(sc: Scenario) -> str:
    """How a scenario's controller computes, in words (its progress line)."""
    if sc.scheme == "local":
        return "u_loc (22)"
    st = sc.settings
    return (f"{sc.scheme}, N={sc.horizon}, {st.mode}, {st.solver}"
            + (f", predicting through {st.delay_steps} delayed input(s)" if st.delay_steps else ""))


def run_one(run: NamedRun, out_file: OutFile, steps: int | None = None, progress: bool = False) -> ClosedLoopResult:
    """One closed loop: run it, write ``<stem>.csv`` (also when interrupted: the partial log)."""
    sc = run.scenario
    log.info("running %s [%s] ...", sc.name, solve_path(sc))
    if sc.scheme != "local":
        from .certificate import audit, verdict
        ok, note = verdict(sc.design, audit(sc.design), N=sc.horizon)
        if not ok:
            log.warning("warning: %s: %s", sc.name, note)
    try:
        res = run_closed_loop(sc, options=RunOptions(steps=steps, progress=progress))
    except RunInterrupted as exc:
        if exc.partial is not None:
            exc.partial.to_csv(out_file(f"{run.stem}.csv"))
        raise
    res.to_csv(out_file(f"{run.stem}.csv"))
    return res


def _row(res: ClosedLoopResult, run: NamedRun) -> dict:
    row = table_v_row(res, run.scenario, run.paper)
    log.log(logging.INFO if res.completed else logging.WARNING,    # a stopped run is said even with --quiet
            "  -> %s.csv: convergence %.1f s (paper %s), mean %.1f ms per step%s", run.stem, row["convergence_s"],
            row["paper_convergence_s"], row["compute_mean_ms"], "" if res.completed else f"; STOPPED: {res.stopped}")
    return row


def _write_table(out_file: OutFile, rows: list[dict], name: str, columns: list[str] | None = None) -> pd.DataFrame:
    table = pd.DataFrame(rows)
    if rows:
        table.to_csv(out_file(f"{name}.csv"), index=False)
        out_file(f"{name}.md").write_text(table_v_markdown(table) if columns is None else markdown(table[columns]))
    return table


def _batch(runs, out_file: OutFile, steps, progress, row_of, table_name: str, columns=None):
    """Run ``runs`` in order; on Ctrl-C write the finished rows' table and re-raise."""
    results, rows = [], []
    try:
        for run in runs:
            res = run_one(run, out_file, steps, progress)
            results.append(res)
            rows.append(row_of(res, run))
    except KeyboardInterrupt as exc:
        table = _write_table(out_file, rows, table_name, columns)
        msg = f"{str(exc) or 'Ctrl-C'}; {len(rows)} finished run(s)" + (f" ({table_name}.csv)" if rows else "")
        raise RunInterrupted(msg, BatchResult(results, table)) from None
    return results, rows


def run_table_v(runs: list[NamedRun], out_file: OutFile, steps: int | None = None,
                progress: bool = False) -> BatchResult:
    """Section VI: every run's CSV, ``table_v.csv`` / ``table_v.md`` (ours beside the paper's)
    and Figures 3-6 (X_f of the first NMPC-t run in Figure 3)."""
    results, rows = _batch(runs, out_file, steps, progress, _row, "table_v")
    table = _write_table(out_file, rows, "table_v")
    if results:
        from . import figures
        veh = runs[0].scenario.design.spec.vehicle
        X_f = next((r.scenario.design.terminal_set for r in runs if r.scenario.scheme == "nmpc-t"), None)
        figures.fig3_phase(results, X_f, out_file("fig3.png"))
        figures.fig4_positions(results, out_file("fig4.png"))
        figures.fig5_inputs(results, veh, out_file("fig5.png"))
        mpc = [r for r in results if r.controller != "local"]
        if mpc:
            figures.fig6_compute(mpc, veh.dt, out_file("fig6.png"))
    return BatchResult(results, table)


def _experiment_row(res: ClosedLoopResult, run: NamedRun) -> dict:
    sc = run.scenario
    row = _row(res, run)
    row["delay_steps"] = sc.plant.delay_steps if sc.plant is not None else 0
    row["delay_compensation"] = sc.settings.delay_steps > 0
    row["plant"] = "model" if sc.plant is None else sc.plant.kind
    return row


def run_experiment(runs: list[NamedRun], out_file: OutFile, steps: int | None = None,
                   progress: bool = False) -> BatchResult:
    """Section VII in simulation: every run's CSV, ``experiment_table.csv`` / ``.md`` (each row
    with its plant, delay and delay compensation) and Figures 7-9."""
    results, rows = _batch(runs, out_file, steps, progress, _experiment_row, "experiment_table", EXPERIMENT_COLUMNS)
    table = _write_table(out_file, rows, "experiment_table", EXPERIMENT_COLUMNS)
    if results:
        from . import figures
        veh = runs[0].scenario.design.spec.vehicle
        figures.fig4_positions(results, out_file("fig7.png"), title="Fig. 7 (simulated experiment): x, y, z")
        figures.fig5_inputs(results, veh, out_file("fig8.png"), horizon_s=results[0].log["t"].max(),
                            title="Fig. 8 (simulated experiment): inputs with the bounds of (4)")
        figures.fig6_compute(results, veh.dt, out_file("fig9.png"),
                             title="Fig. 9 (simulated experiment): computing time per step")
    return BatchResult(results, table)


def experiment_markdown(table: pd.DataFrame) -> str:
    """The experiment table as printed and written (``experiment_table.md``)."""
    return markdown(table[EXPERIMENT_COLUMNS])
