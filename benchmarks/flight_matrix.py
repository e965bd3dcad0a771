"""The flight robustness matrix: one pair of flight controller files on a family of vehicles they
were not tuned on (thrust_nmpc/campaigns/flight_matrix.py has the cells, the metrics and the
targets; docs/flight-robustness.md explains how to read it).

    .venv/bin/python benchmarks/flight_matrix.py --family all --out results          # the report
    .venv/bin/python benchmarks/flight_matrix.py --family own --quick                # a few cells, a look
    .venv/bin/python benchmarks/flight_matrix.py --family rotorpy --controllers my-nmpc-t.toml my-u-nmpc.toml
    .venv/bin/python benchmarks/flight_matrix.py --family own --only "2nd order"     # some cells

Each (cell, controller file) is one task of the campaign engine (Dask LocalCluster, ``--workers``,
or ``--scheduler tcp://...``); finished tasks stream into ``--store`` (default
``out/flight-matrix-store/<family>``) and a second call resumes there (``--restart`` discards it).
The computing times per step are measured with every worker busy: compare them with ``--workers
1`` on a quiet machine before trusting the worst one.

Writes ``<out>/flight-robustness.md`` (summary per controller, heat map, identified inner loops,
every run) and ``<out>/flight-robustness/`` (``matrix.csv``, ``summary.csv``, ``heatmap.png``;
``heatmap-<family>.png`` per family with ``--family all``).  Default ``--out out``.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import pandas as pd

from thrust_nmpc.campaigns import run_campaign
from thrust_nmpc.campaigns.flight_matrix import CONTROLLER_FILES, TARGETS, matrix_campaign, summary
from thrust_nmpc.checks import cli_type, integer
from thrust_nmpc.errors import ParameterError, RunInterrupted
from thrust_nmpc.reports.robustness import heatmap, matrix_markdown

QUICK = ("nominal", "τ = 0.25", "ζ 0.5, 63 % 0.20", "tau_m × 2", "brushless", "firmware-style Crazyflie")


def _identified_table(df: pd.DataFrame) -> pd.DataFrame:
    """One row per (cell, controller) with identify-then-fly: the fitted and the measured times."""
    cols = [c for c in df.columns if c.startswith("id_")]
    if not cols:
        return pd.DataFrame()
    g = df[(df["variant"] == "identified") & df[cols[0]].notna()]
    keep = ["cell", "controller", "t63_roll_s", "t63_thrust_s"] + cols
    t = g[[c for c in keep if c in g.columns]].drop_duplicates(["cell", "controller"]).copy()
    if {"id_roll_tau", "t63_roll_s"} <= set(t.columns):           # the criterion: within 20 % of the 63 % time
        t["roll τ / measured 63 % − 1"] = t["id_roll_tau"] / t["t63_roll_s"] - 1.0
    if {"id_thrust_tau", "t63_thrust_s"} <= set(t.columns):
        t["thrust τ / measured 63 % − 1"] = t["id_thrust_tau"] / t["t63_thrust_s"] - 1.0
    return t.rename(columns={c: c[3:] for c in cols})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--family", choices=["own", "rotorpy", "firmware", "all"], default="all")
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLER_FILES), metavar="FILE",
                    help="controller (scenario) files, flown on every cell (default: the nominal Crazyflie pair "
                         "experiment-nmpc-t, experiment-u-nmpc)")
    ap.add_argument("--identify", choices=["rotorpy", "own", "firmware", "all", "none"], default="rotorpy",
                    help="families where identify-then-fly adds the identified pair (default rotorpy)")
    ap.add_argument("--only", default=None, help="keep the cells whose label or key contains this text")
    ap.add_argument("--quick", action="store_true", help=f"only the cells {', '.join(QUICK)}")
    ap.add_argument("--steps", type=cli_type(integer, "--steps", low=10), default=80, help="steps per run (80 = 8 s)")
    ap.add_argument("--out", default="out", help="folder of flight-robustness.md (default out)")
    ap.add_argument("--store", default=None, help="campaign folder (default out/flight-matrix-store/<family>)")
    ap.add_argument("--workers", type=cli_type(integer, "--workers", low=1), default=None,
                    help="local worker processes (default: one per core)")
    ap.add_argument("--scheduler", default=None, help="a running Dask scheduler (tcp://host:port)")
    ap.add_argument("--restart", action="store_true", help="discard the store's earlier results")
    ap.add_argument("--no-figures", action="store_true")
    ap.add_argument("--from-csv", default=None, metavar="MATRIX_CSV",
                    help="rebuild the report from a matrix.csv of an earlier run (no closed loop is flown)")
    args = ap.parse_args(argv)
    store = Path(args.store or os.path.join("out", "flight-matrix-store", args.family + ("-quick" if args.quick else "")))
    out = Path(args.out)
    try:
        camp = matrix_campaign(args.family, args.controllers, args.steps, args.identify, args.only)
        if args.quick:
            keep = [t for t in camp.tasks if any(q in t.args[0].label for q in QUICK)]
            camp = type(camp)(camp.name, keep, {**camp.spec, "quick": True, "cells": sorted({t.args[0].key for t in keep})})
    except ParameterError as exc:
        print(f"flight_matrix: error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    if args.from_csv:
        try:
            df = pd.read_csv(args.from_csv)
        except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
            print(f"flight_matrix: error: --from-csv {args.from_csv}: {exc}", file=sys.stderr)
            return 2
        return _report(df, args, out, f"Rebuilt from {args.from_csv}")

    def progress(p):
        print(f"\r{p.line()}", end="", file=sys.stderr, flush=True)
    try:
        res = run_campaign(camp, store, workers=args.workers, scheduler=args.scheduler, restart=args.restart,
                           progress=progress, flush_every=1)
    except RunInterrupted as exc:
        print(f"\ninterrupted: {exc} (run again to resume)", file=sys.stderr)
        return 130
    except ParameterError as exc:
        print(f"flight_matrix: error: {exc}", file=sys.stderr)
        return 2
    print(file=sys.stderr)
    df = res.table
    errors = df[df["error"].astype(str) != ""] if "error" in df.columns else df.iloc[:0]
    for _, r in errors.iterrows():
        print(f"task {r['task']} failed: {r['error']}", file=sys.stderr)
    df = df[df["error"].astype(str) == ""].reset_index(drop=True) if "error" in df.columns else df
    if not len(df):
        print("flight_matrix: no run completed", file=sys.stderr)
        return 1
    return _report(df, args, out, f"{res.workers} worker(s) on {platform.processor() or platform.machine()} "
                   f"({os.cpu_count()} cores), load average {os.getloadavg()[0]:.1f} at the end; "
                   f"{time.perf_counter() - t0:.0f} s ({res.computed} tasks computed, {res.reused} reused)")


def _report(df: pd.DataFrame, args, out: Path, how: str) -> int:
    """Write the report of the runs ``df`` (module doc)."""
    folder = out / "flight-robustness"
    folder.mkdir(parents=True, exist_ok=True)
    df.to_csv(folder / "matrix.csv", index=False)
    s = summary(df)
    s.to_csv(folder / "summary.csv", index=False)
    figures = []
    if not args.no_figures:
        fams = list(dict.fromkeys(df["family"]))
        for fam in fams:
            name = "heatmap.png" if len(fams) == 1 else f"heatmap-{fam}.png"
            heatmap(df[df["family"] == fam], folder / name, TARGETS, title=f"Flight robustness matrix: family {fam}")
            figures.append(f"flight-robustness/{name}")
    controllers = list(dict.fromkeys(df["controller_file"].astype(str))) if "controller_file" in df.columns \
        else args.controllers
    head = (f"# Flight robustness matrix\n\nRegenerate with `.venv/bin/python benchmarks/flight_matrix.py "
            f"--family {args.family} --identify {args.identify} --out {args.out}{' --quick' if args.quick else ''}`.  "
            f"Controllers: {', '.join(f'`{c}`' for c in controllers)}; {args.steps} steps, one-step delay, the files' "
            f"x0.  {how}.  Computing times are contended when several workers share the cores.\n")
    text = matrix_markdown(df, s, TARGETS, head=head, figure=None, identified=_identified_table(df))
    if figures:
        text = text.replace("## Summary per controller\n", "".join(f"![heat map]({f})\n\n" for f in figures)
                            + "## Summary per controller\n", 1)
    (out / "flight-robustness.md").write_text(text)
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(s.to_string(index=False))
    print(f"report: {out / 'flight-robustness.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
