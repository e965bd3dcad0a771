"""``thrust-nmpc run`` (also ``python -m thrust_nmpc.scenarios``): closed loops of scenario files.

    thrust-nmpc run 1 2 3 4 --out results       # or: all (Section VI, Table V, Figures 3-6)
    thrust-nmpc run 1 --mode persistent --solver cyipopt --solver-option tol=1e-10
    thrust-nmpc run 1 --min-horizon             # Remark 2: smallest feasible N_T
    thrust-nmpc run my_scenario.toml            # any scenario file, or a packaged scenario's name
    thrust-nmpc run experiment --out DIR        # Section VII conditions (Figures 7-9): the flight controllers
    thrust-nmpc run experiment --paper          # + the paper's uncompensated controllers on the same plant
    thrust-nmpc run experiment --sweep          # + robustness sweep
    thrust-nmpc run experiment --plant rotorpy  # on rotorpy's Crazyflie (extra: thrust_nmpc[rotorpy])

Running scenario 1 also runs its variant with the P and δ printed in Table III
(``scenario1-paper-table.csv``).  Writes, in ``--out`` (default ``out/scenarios`` or
``out/experiment``): one CSV per scenario, ``table_v.csv``, ``table_v.md`` and ``fig3.png`` …
``fig6.png`` (experiment: ``experiment_table.*``, ``fig7.png`` … ``fig9.png``, and with
``--sweep`` ``robustness*.csv/md``).  Exit code 0 when every run completed, 1 when one stopped
(its CSV is still written), 2 on bad input, 130 on Ctrl-C (the runs so far are written, the
interrupted one marked ``interrupted``).  The default mode is ``rebuild``, the paper's (a new model
every step), to compare computing times with Table V; ``--mode persistent`` is the real-time one.
"""

from __future__ import annotations

import argparse
import logging
import sys

import pandas as pd

from ..errors import ParameterError, RunInterrupted
from .common import (EXIT_FAILED, EXIT_OK, OutputDir, guarded, positive_int, report_stale, setup_logging,
                     solver_options)

log = logging.getLogger(__name__)

POLICY_ALIASES = {"stop": "raise", "raise": "raise", "local": "local", "shift": "shift"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("which", nargs="+",
                   help="scenario numbers 1 2 3 4, 'all', 'experiment' (Section VII), a packaged scenario's "
                        "name, or a scenario file")
    p.add_argument("--out", default=None, help="output folder (default: out/scenarios, or out/experiment)")
    p.add_argument("--mode", choices=["rebuild", "persistent"], default="rebuild",
                   help="rebuild the Pyomo model each step (the paper; default) or update one warm-started model")
    p.add_argument("--solver", default="cyipopt", help="solver name for pyomo SolverFactory or a registered "
                                                        "backend (default cyipopt)")
    p.add_argument("--solver-option", action="append", default=[], metavar="KEY=VALUE",
                   help="solver option, repeatable (e.g. --solver-option tol=1e-10)")
    p.add_argument("--steps", type=positive_int, default=None, help="number of steps (default: the file's)")
    p.add_argument("--on-failure", choices=sorted(POLICY_ALIASES), default="stop",
                   help="when a solve fails: stop the run (= raise, default), apply u_loc inside X_f "
                        "(local), or the next input of the last plan (shift)")
    p.add_argument("--min-horizon", action="store_true",
                   help="for NMPC-t scenarios, print the smallest N_T feasible from x0 (Remark 2) and exit")
    p.add_argument("--no-variant", action="store_true", help="do not run scenario 1 with Table III's printed P, δ")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    comp = p.add_mutually_exclusive_group()
    comp.add_argument("--delay-compensation", dest="delay_compensation", action="store_const", const=True,
                      default=None, help="predict through the delayed inputs (the plant's delay)")
    comp.add_argument("--no-delay-compensation", dest="delay_compensation", action="store_const", const=False,
                      help="solve from the measurement itself (the paper), whatever the file says")
    p.add_argument("--plant", choices=["model", "simulated", "rotorpy", "firmware"], default=None,
                   help="the plant: the nominal model (1), the package's simulated vehicle, rotorpy's Crazyflie "
                        "or the firmware-style one, under the file's delay and noise (default: the file's [plant])")
    p.add_argument("--sweep", action="store_true",
                   help="experiment: also run the robustness sweep (attitude lag, thrust mismatch, delay)")
    p.add_argument("--paper", action="store_true",
                   help="experiment: also run the paper's uncompensated controllers (experiment-*-paper.toml) "
                        "on the same plant")


def build_parser(prog: str = "python -m thrust_nmpc.scenarios") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description="Run scenario closed loops (Section VI: Table V, "
                                                       "Figures 3-6; Section VII in simulation: Figures 7-9).")
    add_arguments(p)
    return p


def add_parser(sub) -> None:
    r = sub.add_parser("run", help="run scenario closed loops (Sections VI-VII)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(r)
    r.set_defaults(func=run)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return guarded(run, args, argv, "scenarios")


# ---------------------------------------------------------------- the runs
def _configure(sc, args):
    """The scenario with the command line's controller settings."""
    changes = dict(mode=args.mode, solver=args.solver, solver_options=solver_options(args.solver_option),
                   on_failure=POLICY_ALIASES[args.on_failure])
    if getattr(args, "plant", None) is not None:
        from ..simulation.plant import plant_of_kind
        sc = sc.replace(plant=plant_of_kind(sc.plant, args.plant, sc.psi))
    if sc.plant is not None and sc.plant.kind == "rotorpy":
        from ..simulation.rotorpy_plant import require_rotorpy
        require_rotorpy()                                 # exit 2 naming the install command
    if args.delay_compensation is not None:
        changes["delay_steps"] = (sc.plant.delay_steps if sc.plant is not None else 0) if args.delay_compensation else 0
    return sc.with_settings(**changes)


def _runs(args):
    from ..io.scenarios import NOMINAL, load_scenario, scenario_path
    keys = []
    for k in args.which:
        keys += NOMINAL if k == "all" else [k]
    keys = list(dict.fromkeys(keys))
    runs = []
    for k in keys:
        path = scenario_path(k)
        sc, paper = load_scenario(path)
        stem = path.stem
        runs.append((stem, sc, paper))
        if stem == "scenario1" and not args.no_variant:
            v = scenario_path("1-paper-table")
            runs.append((v.stem, *load_scenario(v)))
    return runs


def run(args) -> int:
    setup_logging(verbose=not args.quiet)
    if "experiment" in args.which:
        if len(args.which) > 1:
            raise ParameterError("'experiment' runs on its own: thrust-nmpc run experiment")
        return _experiment(args)
    runs = [(stem, _configure(sc, args), paper) for stem, sc, paper in _runs(args)]
    _check_solver_options(sc for _, sc, _ in runs)
    if args.min_horizon:
        from ..analysis.feasibility import minimal_feasible_horizon
        rc = EXIT_OK
        for _, sc, _ in runs:
            if sc.controller != "nmpc-t":
                print(f"{sc.name}: {sc.controller} has no terminal constraint; Remark 2's horizon applies to NMPC-t only")
                continue
            n = minimal_feasible_horizon(sc, solver=sc.settings.solver, solver_options=sc.settings.solver_options)
            if n is None:
                print(f"{sc.name}: no N_T <= 50 is feasible from x0 = {sc.x0.tolist()} (every first problem failed)")
                rc = EXIT_FAILED
            else:
                print(f"{sc.name}: smallest feasible N_T from x0 = {sc.x0.tolist()} is {n}")
        return rc
    out = OutputDir(args.out or "out/scenarios", "run " + " ".join(args.which),
                    expect=[f"{stem}.csv" for stem, _, _ in runs] + TABLE_V_FILES + FIGURES_3_6)
    results, rows, rc = [], [], EXIT_OK
    try:
        for stem, sc, paper in runs:
            res = _one(sc, paper, out, f"{stem}.csv", args, rows)
            results.append(res)
            if not res.completed:
                rc = EXIT_FAILED
        _write_table(out, rows)
        _figures([sc for _, sc, _ in runs], results, out)
    except KeyboardInterrupt as exc:       # Ctrl-C (RunInterrupted inside a run): keep what was computed
        _write_table(out, rows)
        report_stale(out, "interrupted")
        raise RunInterrupted(f"{str(exc) or 'Ctrl-C'}; {len(rows)} finished run(s) in {out.path}"
                             + (" (table_v.csv)" if rows else "")) from None
    from ..reports.tables import table_v_markdown
    print(table_v_markdown(pd.DataFrame(rows)))
    report_stale(out, "complete" if rc == EXIT_OK else "failed")
    return rc


def _check_solver_options(scenarios) -> None:
    """The solver options of every run, checked before the first one (exit 2 naming a bad option)."""
    from ..nmpc.backends.options import validated_options
    for sc in scenarios:
        if sc.controller != "local":
            validated_options(sc.settings.solver, sc.settings.solver_options)


TABLE_V_FILES = ["table_v.csv", "table_v.md"]
FIGURES_3_6 = ["fig3.png", "fig4.png", "fig5.png", "fig6.png"]
EXPERIMENT_FILES = ["experiment_table.csv", "experiment_table.md", "fig7.png", "fig8.png", "fig9.png"]
SWEEP_FILES = ["robustness_points.csv", "robustness.csv", "robustness.md"]


def _one(sc, paper, out, csv_name, args, rows, steps=None):
    """One closed loop: run, write its CSV (also when interrupted: the partial log, marked), add
    its Table V row."""
    from ..reports.tables import table_v_row
    from ..simulation.closed_loop import RunOptions, run_closed_loop
    how = "u_loc (22)" if sc.controller == "local" else (
        f"{sc.controller}, N={sc.horizon}, {sc.settings.mode}, {sc.settings.solver}"
        + (f", predicting through {sc.settings.delay_steps} delayed input(s)" if sc.settings.delay_steps else ""))
    print(f"running {sc.name} [{how}] ...", file=sys.stderr, flush=True)
    if sc.controller != "local":
        from ..reports.certificate import audit, verdict
        ok, note = verdict(sc.design, audit(sc.design), N=sc.horizon)
        if not ok:
            print(f"  warning: {sc.name}: {note}", file=sys.stderr)
    opts = RunOptions(steps=steps if steps is not None else args.steps, progress=not args.quiet)
    try:
        res = run_closed_loop(sc, options=opts)
    except RunInterrupted as exc:
        part = exc.partial
        if part is not None:
            k = int(part.log["k"].max()) + 1 if len(part.log) else 0        # the step Ctrl-C stopped
            mark = {"k": k, "t": k * sc.design.spec.vehicle.dt, "action": "interrupted", "status": "interrupted"}
            log_ = pd.concat([part.log, pd.DataFrame([mark])], ignore_index=True)
            log_.to_csv(out.file(csv_name), index=False)
        raise
    csv = out.file(csv_name)
    res.to_csv(csv)
    row = table_v_row(res, sc, paper)
    rows.append(row)
    print(f"  -> {csv}: convergence {row['convergence_s']:.1f} s (paper {row['paper_convergence_s']}), "
          f"mean {row['compute_mean_ms']:.1f} ms per step" + ("" if res.completed else f"; STOPPED: {res.stopped}"),
          file=sys.stderr)
    return res


def _write_table(out, rows, name="table_v"):
    from ..reports.tables import table_v_markdown
    if not rows:
        return
    table = pd.DataFrame(rows)
    table.to_csv(out.file(f"{name}.csv"), index=False)
    out.file(f"{name}.md").write_text(table_v_markdown(table))


def _figures(scenarios, results, out) -> None:
    from ..reports import figures
    if not results:
        return
    veh = scenarios[0].design.spec.vehicle
    X_f = next((sc.design.terminal_set for sc in scenarios if sc.controller == "nmpc-t"), None)
    figures.fig3_phase(results, X_f, out.file("fig3.png"))
    figures.fig4_positions(results, out.file("fig4.png"))
    figures.fig5_inputs(results, veh, out.file("fig5.png"))
    mpc = [r for r in results if r.controller != "local"]
    if mpc:
        figures.fig6_compute(mpc, veh.dt, out.file("fig6.png"))


def _experiment(args) -> int:
    """Section VII in simulation: the flight controllers (and with ``--paper`` the paper's) under
    the plant of their files."""
    from ..io.scenarios import EXPERIMENT, EXPERIMENT_PAPER, load_scenario, scenario_path
    from ..reports import figures
    from ..reports.markdown import markdown
    keys = EXPERIMENT + (EXPERIMENT_PAPER if args.paper else [])
    loaded = [(key, *load_scenario(scenario_path(key))) for key in keys]
    loaded = [(key, _configure(sc, args), paper) for key, sc, paper in loaded]
    _check_solver_options(sc for _, sc, _ in loaded)
    out = OutputDir(args.out or "out/experiment", "run experiment",
                    expect=[f"{key}.csv" for key in keys] + EXPERIMENT_FILES + (SWEEP_FILES if args.sweep else []))
    rows, results, rc = [], [], EXIT_OK
    scenarios = [sc for _, sc, _ in loaded]
    try:
        for key, sc, paper in loaded:
            res = _one(sc, paper, out, f"{key}.csv", args, rows)
            rows[-1]["delay_steps"] = sc.plant.delay_steps if sc.plant is not None else 0
            rows[-1]["delay_compensation"] = sc.settings.delay_steps > 0
            rows[-1]["plant"] = "model" if sc.plant is None else sc.plant.kind
            results.append(res)
            rc = rc or (EXIT_OK if res.completed else EXIT_FAILED)
        table = pd.DataFrame(rows)
        table.to_csv(out.file("experiment_table.csv"), index=False)
        cols = ["scenario", "convergence_s", "convergence_y_first_s", "paper_convergence_s", "residual_amplitude_m",
                "final_position_norm", "compute_median_ms", "compute_max_ms", "over_budget_share", "worst_step_ms",
                "worst_step_k"]
        out.file("experiment_table.md").write_text(markdown(table[cols]))
        veh = scenarios[0].design.spec.vehicle
        figures.fig4_positions(results, out.file("fig7.png"), title="Fig. 7 (simulated experiment): x, y, z")
        figures.fig5_inputs(results, veh, out.file("fig8.png"), horizon_s=results[0].log["t"].max(),
                            title="Fig. 8 (simulated experiment): inputs with the bounds of (4)")
        figures.fig6_compute(results, veh.dt, out.file("fig9.png"),
                             title="Fig. 9 (simulated experiment): computing time per step")
        print(markdown(table[cols]))
        if args.sweep:
            rc = max(rc, _sweep(args, scenarios, out))
    except KeyboardInterrupt as exc:
        if len(rows) < len(loaded):
            _write_table(out, rows, "experiment_table")
        report_stale(out, "interrupted")
        raise RunInterrupted(f"{str(exc) or 'Ctrl-C'}; what was computed is in {out.path}") from None
    report_stale(out, "complete" if rc == EXIT_OK else "failed")
    return rc


def _sweep(args, scenarios, out) -> int:
    """The robustness sweep with the command line's settings (mode, solver, options, policy, steps)
    as a campaign on a local Dask cluster (:func:`~thrust_nmpc.simulation.robustness.sweep_campaign`;
    its parts in ``robustness-campaign/``, so an interrupted sweep resumes), a progress line per
    point; on Ctrl-C the points so far are written, marked interrupted.  Exit 1 if a point raised."""
    from ..campaigns.engine import run_campaign
    from ..campaigns.store import META_COLUMNS
    from ..reports.markdown import markdown
    from ..simulation.robustness import summarise_sweep, sweep_campaign
    campaign = sweep_campaign(scenarios, args.steps or 100)

    def progress(p):
        print(f"[sweep {p.done}/{p.total}] {p.line()}", file=sys.stderr, flush=True)

    def points_of(table):
        errors = table[table["error"] != ""]
        for _, r in errors.iterrows():
            print(f"  sweep point {r['task']} raised: {r['error']}", file=sys.stderr)
        return table[table["error"] == ""].drop(columns=[c for c in META_COLUMNS if c in table]), len(errors)

    try:
        res = run_campaign(campaign, out.path / "robustness-campaign", progress=None if args.quiet else progress,
                           restart=True)
    except KeyboardInterrupt as exc:        # Ctrl-C: the finished points, never the interrupted one
        partial = getattr(exc, "partial", None)
        if partial is not None:
            pts, _ = points_of(partial.table)
            pts["interrupted_sweep"] = True
            pts.to_csv(out.file("robustness_points.csv"), index=False)
        raise
    points, n_err = points_of(res.table)
    points.to_csv(out.file("robustness_points.csv"), index=False)
    summary = summarise_sweep(points)
    summary.to_csv(out.file("robustness.csv"), index=False)
    out.file("robustness.md").write_text(markdown(summary))
    print(markdown(summary))
    return EXIT_FAILED if n_err else EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
