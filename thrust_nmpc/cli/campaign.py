"""``thrust-nmpc campaign``: regions of attraction and Monte-Carlo closed loops on Dask.

    thrust-nmpc campaign roa scenario1 --slice y,vy --grid 101x101 --out DIR
    thrust-nmpc campaign roa scenario3 --horizon 12 --slice x,y --grid 21x21 --out DIR   # u-NMPC: closed loops + certified set
    thrust-nmpc campaign roa experiment-nmpc-t --slice y,vy --grid 41x41 --out DIR    # flight NMPC-t: X_N, augmented state
    thrust-nmpc campaign rays scenario1 --directions 1000 --out DIR [--ellipsoid-samples 1000]
    thrust-nmpc campaign montecarlo scenario3 --samples 10000 --out DIR [--seed 0]
    ... [--scheduler tcp://HOST:8786] [--workers N] [--restart] [--retry-errors]

DESIGN is a scenario file (or packaged name: ``1`` … ``4``, ``scenario3``, ``experiment-u-nmpc``)
or a design file.  For NMPC-t the region is X_N (feasibility, :mod:`thrust_nmpc.analysis.regions`)
on the prediction model's state (the inner-loop-aware model's attitude, thrust and bias at rest);
for u-NMPC the empirical region (closed loops on the prediction model itself: ``--steps``,
``--settle``, ``--tol``, ``--solver``) beside the certified set {V_N <= c_ℓ} of a horizon
certificate (``--certificate``; when it certifies the horizon), ``--only`` one of them; for u_loc
(Scenario 4) the empirical region.  Rays span ``--states`` (default the six translational ones).
Each campaign writes into its own folder under ``--out``: its Parquet parts, ``<name>.parquet``
and ``<name>.csv`` (every point), and the figure.  A second run with the same ``--out`` resumes
(finished tasks are not recomputed); ``summary.json`` is strict JSON (null, never NaN).

The closed loops run the file's ``[settings]`` (policy, restarts, delay, ...) in persistent mode;
the solver is ``--solver``, else the file's, else the fastest converged path of the model;
``--solver-option`` and ``--on-failure`` override the file's.  Everything is checked before any
task: the solver and its options, ``--settle`` inside the run (``--steps`` × Δt), sizes against
memory, and ``--scheduler`` (probed: an address where no Dask scheduler answers within 5 s is exit
2).  ``rays --ellipsoid-samples`` reports a verified level only when every one of its samples
passed (``--ellipsoid-rounds``: shrunk and sampled again; ``verified_level`` null if none did).
Exit codes: 0 done, 1 some tasks raised (error rows), 2 bad input, 130 Ctrl-C (what was computed
is kept; the LocalCluster's workers leave Ctrl-C to the command).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from ..errors import ParameterError
from ..checks import cli_type, integer, number
from .common import (EXIT_FAILED, EXIT_OK, OutputDir, add_settings_options, check_settings, check_size, float_in,
                     json_text, positive_float, positive_int, report_stale, seed_arg, setup_logging,
                     settings_overrides, size_arg, text_arg)

#: memory a point of a campaign takes in this process (its row while streamed and consolidated,
#: its task; measured 1-2 kB): more points than fit are refused before any is computed
POINT_BYTES = 4096
#: memory a stage of a prediction horizon takes (the Pyomo and compiled models, measured about
#: 20 kB per stage): horizons that would not fit are refused
STAGE_BYTES = 65536
#: the largest radius a ray is searched to (m or m/s: far beyond any region of this vehicle)
R_MAX_LIMIT = 1e6


def _slice(text: str) -> tuple[str, str]:
    parts = tuple(s.strip() for s in text.split(","))
    if len(parts) != 2 or not all(parts) or parts[0] == parts[1]:
        raise argparse.ArgumentTypeError(f"{text!r} must be two different state names, e.g. y,vy")
    return parts


def _grid(text: str) -> tuple[int, int]:
    parts = text.lower().split("x")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"{text!r} must be NAxNB, e.g. 101x101")
    size = cli_type(integer, low=2)
    try:
        a, b = (size(s) for s in parts)
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"{text!r} must be NAxNB, each an integer >= 2 ({exc})") from None
    try:
        check_size("value", a * b, POINT_BYTES, "grid points")
    except ParameterError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: {str(exc)[len('value: '):]}") from None
    return a, b


def _half_width(text: str) -> tuple[str, float]:
    name, _, v = text.partition("=")
    if not name.strip() or not v.strip():
        raise argparse.ArgumentTypeError(f"{text!r} must be STATE=HALF_WIDTH, e.g. vy=3")
    try:
        w = cli_type(number, low=0.0, low_open=True)(v)
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: the half-width {exc}") from None
    return name.strip(), w


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=text_arg, default=None, help="output folder (default out/campaigns/<command>)")
    p.add_argument("--scheduler", type=text_arg, default=None, metavar="ADDRESS",
                   help="an existing Dask scheduler (e.g. tcp://host:8786; checked first: where no scheduler "
                        "answers within 5 s, exit 2); default: a LocalCluster on this machine")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="LocalCluster worker processes (default: one per core; more than fit in memory: refused)")
    p.add_argument("--restart", action="store_true", help="discard the results of another campaign in the folder")
    p.add_argument("--retry-errors", action="store_true", help="re-run the tasks whose rows are errors")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _closed_loop_args(p) -> None:
    p.add_argument("--steps", type=positive_int, default=100, help="closed-loop steps (default 100 = 10 s)")
    p.add_argument("--settle", type=positive_float, default=1.0,
                   help="converged: every state within --tol of rest over the last SETTLE seconds, at most the "
                        "run's length (default 1)")
    p.add_argument("--tol", type=positive_float, default=0.01, help="see --settle (default 0.01)")
    add_settings_options(p, mode=False, solver_help=SOLVER_HELP)
    p.add_argument("--certificate", choices=("growth", "optimized", "paper"), default="growth",
                   help="u-NMPC: the certified set of the growth bound with the design's gains (growth), with the "
                        "gains and M optimised at the horizon (optimized = tune optimize --bound growth --horizon N), "
                        "or of the paper's bound (paper: c of (43), certified from N_U of (20))")
    p.add_argument("--only", choices=("empirical", "certified"), default=None,
                   help="u-NMPC: compute only the empirical region or only the certified set (default both)")


SOLVER_HELP = ("solve path of the closed loops and of V_N, always in persistent mode (default: the file's "
               "[settings] solver if it names one, else casadi_sqp for the paper's model, casadi_ipopt for the "
               "inner-loop-aware model)")


def _region_args(p, func) -> None:
    """What ``roa`` and ``rays`` share: the design, the horizon, the closed-loop and common options."""
    p.add_argument("design", help="scenario or design file (or packaged name)")
    p.add_argument("--horizon", type=size_arg(STAGE_BYTES, "horizon stages"), default=None,
                   help="horizon N >= 1 (default: the design's)")
    p.add_argument("--psi", type=float_in(-math.pi, math.pi), default=0.0, help="yaw ψ [rad] in [-π, π] (default 0)")
    _closed_loop_args(p)
    _common(p)
    p.set_defaults(func=func)


def add_parser(sub) -> None:
    c = sub.add_parser("campaign", help="regions of attraction and Monte-Carlo campaigns on Dask",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    cs = c.add_subparsers(dest="campaign", required=True)
    r = cs.add_parser("roa", help="a 2-D slice of the region of attraction")
    r.add_argument("--slice", type=_slice, default=("y", "vy"), help="two state names (default y,vy)")
    r.add_argument("--grid", type=_grid, default=(101, 101), help="points per axis, NAxNB (default 101x101)")
    r.add_argument("--half-width", type=_half_width, action="append", default=[], metavar="STATE=W",
                   help="half-width of the slice along a state (default 0.6 for positions, 1.5 for velocities)")
    _region_args(r, run_roa)
    y = cs.add_parser("rays", help="bisection of the region of attraction along random rays")
    y.add_argument("--directions", type=size_arg(POINT_BYTES, "directions"), default=200,
                   help="number of random directions (default 200)")
    y.add_argument("--seed", type=seed_arg, default=0, help="seed of the directions, in [0, 2**63 - 1] (default 0)")
    y.add_argument("--states", type=_names, default=TRANSLATIONAL,
                   help="states the directions span, the others at rest (default x,y,z,vx,vy,vz)")
    y.add_argument("--r-max", type=cli_type(number, low=0.0, high=R_MAX_LIMIT, low_open=True), default=2.0,
                   help=f"largest radius searched, in (0, {R_MAX_LIMIT:g}] (default 2)")
    y.add_argument("--ray-tol", type=positive_float, default=0.01, help="bisection tolerance (default 0.01)")
    y.add_argument("--ellipsoid-samples", type=size_arg(POINT_BYTES, "samples", low=0), default=0,
                   help="NMPC-t: verify the inner ellipsoid fitted to the rays with this many samples (default 0)")
    y.add_argument("--ellipsoid-rounds", type=cli_type(integer, low=1, high=20), default=3,
                   help="NMPC-t: when a sample of the ellipsoid is not verified, sample the ellipsoid shrunk inside "
                        "the failed samples again, up to this many rounds in all (default 3); the level reported "
                        "verified is one whose own samples all passed, or none")
    _region_args(y, run_rays)
    m = cs.add_parser("montecarlo", help="closed loops from random x0, ψ and plant mismatch")
    m.add_argument("design", metavar="SCENARIO", help="scenario file (or packaged name)")
    m.add_argument("--samples", type=size_arg(POINT_BYTES, "samples"), default=1000,
                   help="number of samples (default 1000)")
    m.add_argument("--seed", type=seed_arg, default=0, help="seed, in [0, 2**63 - 1] (default 0)")
    m.add_argument("--steps", type=positive_int, default=None, help="closed-loop steps (default: the scenario's)")
    add_settings_options(m, mode=False, solver_help="solve path of the closed loops, always in persistent mode "
                         "(default: the file's [settings] solver if it names one, else casadi_ipopt: the robust "
                         "path under plant mismatch)")
    _common(m)
    m.set_defaults(func=run_montecarlo)


TRANSLATIONAL = ("x", "y", "z", "vx", "vy", "vz")


def _names(text: str) -> tuple[str, ...]:
    parts = tuple(s.strip() for s in text.split(","))
    if not all(parts) or len(set(parts)) != len(parts):
        raise argparse.ArgumentTypeError(f"{text!r} must be distinct state names separated by commas")
    return parts


# ---------------------------------------------------------------- shared
def _solver(args, design) -> str:
    if args.solver is not None and args.solver != "auto":
        return args.solver
    # auto: the design kind's fastest converged persistent path (casadi_sqp for model (1), closed
    # loops within 2e-8 of IPOPT; casadi_ipopt for the inner-loop model, results/campaigns.md)
    return design.default_solver


def _solve_path(args, sc, source, auto: str):
    """The scenario with the campaign's solve path, checked before any task runs.

    What the file's ``[settings]`` say runs (policy, restarts, delay, estimator, horizon, ...),
    except the mode: a campaign always solves in persistent mode (the same closed loop as rebuild,
    tested to 1e-6; a note says so when the file asks for rebuild).  The solver: ``--solver``, else
    the file's, else ``auto`` (the fastest converged path of the model).  The file's solver options
    go with the file's solver only; ``--solver-option`` adds to them; ``--on-failure`` overrides."""
    from ..io.scenario_files import given_settings
    if sc.scheme == "local":
        return sc
    given = settings_overrides(args)
    file = given_settings(source) if Path(str(source)).suffix else {}
    solver = given.get("solver") or file.get("solver") or auto
    options = dict(sc.settings.solver_options) if solver == sc.settings.solver else {}
    if sc.settings.solver_options and solver != sc.settings.solver:
        print(f"note: {source}: its solver_options {sc.settings.solver_options} are for {sc.settings.solver!r}; "
              f"not passed to {solver}", file=sys.stderr)
    options.update(given.get("solver_options", {}))
    if sc.settings.mode == "rebuild":
        print(f"note: {source} says mode = \"rebuild\"; a campaign solves in persistent mode (the same closed "
              "loops, tested to 1e-6)", file=sys.stderr)
    changes = {"mode": "persistent", "solver": solver, "solver_options": options}
    if "on_failure" in given:
        changes["on_failure"] = given["on_failure"]
    sc = sc.with_settings(**changes)
    check_settings(sc, given, str(source))
    return sc


def _load(args):
    """(scenario, problem or None): the scenario of a scenario file, or one at rest for a design file."""
    from ..io.scenario_files import load_controller_config, load_scenario, scenario_path
    from ..nmpc.problem import NMPCProblem
    from ..simulation.scenario import Scenario
    path = scenario_path(args.design)
    design, settings, constraints = load_controller_config(path)
    try:
        sc, _ = load_scenario(path)
    except ParameterError:                 # a design file: a scenario from rest
        sc = Scenario(design.spec.name, design, [0.0] * 6, settings=settings, state_constraints=constraints)
    horizon = getattr(args, "horizon", None)
    if horizon is not None and sc.scheme != "local":
        sc = sc.with_settings(horizon=horizon)
    sc = _solve_path(args, sc, path, _solver(args, design))
    problem = None if sc.scheme == "local" else NMPCProblem(design, N=sc.horizon, state_constraints=constraints)
    return sc, problem


class _Bar:
    """The progress bar on stderr: redrawn in place on a terminal, else a line every 10 %."""

    def __init__(self, label: str, quiet: bool):
        self.label, self.quiet, self.tty = label, quiet, sys.stderr.isatty()
        self.last, self.last_t = -1, 0.0

    def __call__(self, p) -> None:
        if self.quiet:
            return
        step = int(10 * p.done / max(p.total, 1))
        now = time.monotonic()
        if self.tty and (now - self.last_t > 0.2 or p.done == p.total):
            print(f"\r{self.label}: {p.line()}", end="" if p.done < p.total else "\n", file=sys.stderr, flush=True)
            self.last_t = now
        elif not self.tty and (step != self.last or p.done == p.total):
            print(f"{self.label}: {p.line()}", file=sys.stderr, flush=True)
        self.last = step


def _run(campaign, folder: Path, args, label: str):
    from ..campaigns.engine import run_campaign
    res = run_campaign(campaign, folder, scheduler=args.scheduler, workers=args.workers, csv=True,
                       progress=_Bar(label, args.quiet), retry_errors=args.retry_errors, restart=args.restart)
    print(f"{label}: {res.computed} computed, {res.reused} reused, {res.errors} error row(s), "
          f"{res.wall_s:.1f} s on {res.workers or '?'} worker(s) -> {folder / (campaign.name + '.csv')}", file=sys.stderr)
    return res


def _finish(out: OutputDir, summary: dict, errors: int) -> int:
    text = json_text(summary)                      # strict JSON: a NaN is null
    out.file("summary.json").write_text(text)
    print(text)
    status = EXIT_OK if not errors else EXIT_FAILED
    report_stale(out, "complete" if status == EXIT_OK else "failed")
    return status


def _certified(args, sc, summary: dict):
    """The certified set of a u-NMPC scenario at its horizon (summary keys), or None."""
    from ..analysis.regions.certified import certified_set
    if sc.horizon < 2:
        summary["note"] = "N < 2: no relaxed-DP certificate"
        return None
    cs = certified_set(sc.design, sc.horizon, args.certificate)
    summary.update(certificate=cs.source, certificate_alpha=cs.alpha, certificate_N_min=cs.N_min,
                   certificate_level=cs.level)
    if not cs.certified:
        summary["note"] = f"the certificate does not certify N = {sc.horizon} (alpha = {cs.alpha:.3g} <= 0): no certified set"
    return cs


def _certified_folder(args, sc) -> str:
    return "certified" if sc.design.carries_horizon_certificate else f"certified-{args.certificate}"


def _prepare(args, *checks):
    """(scenario, problem or None, state names) of the command, each (flag, names) of ``checks``
    checked against the model's state names."""
    from ..analysis.regions.geometry import state_index
    setup_logging(verbose=not args.quiet)
    _check_common(args)
    sc, problem = _load(args)
    settle, steps = getattr(args, "settle", None), getattr(args, "steps", None)
    if settle is not None and sc.scheme != "nmpc-t" and args.only != "certified":
        dt = sc.design.spec.vehicle.dt
        if settle > steps * dt + 1e-12:
            raise ParameterError(f"--settle {settle:g} s is longer than the closed loops (--steps {steps} × "
                                 f"Δt {dt:g} s = {steps * dt:g} s): no run could count as converged")
    names = problem.model.state_names if problem is not None else TRANSLATIONAL
    for flag, values in checks:
        for s in values:
            state_index(names, s, flag)
    return sc, problem, names


def _check_common(args) -> None:
    """What the arguments must satisfy before anything is loaded: closed loops and LocalCluster
    workers that fit in memory, a Dask scheduler that answers at ``--scheduler``."""
    if getattr(args, "steps", None) is not None:
        from ..simulation.closed_loop import STEP_BYTES
        check_size("--steps", args.steps, STEP_BYTES, "closed-loop steps")
    if args.workers is not None and args.scheduler is None:
        from ..campaigns.engine import WORKER_BYTES
        check_size("--workers", args.workers, WORKER_BYTES, "worker processes")
    if args.scheduler is not None:            # before any output folder is made
        from ..campaigns.engine import probe_scheduler
        try:
            probe_scheduler(args.scheduler)
        except ParameterError as exc:
            raise ParameterError(f"--scheduler: {exc}") from None


def _x0(sc, problem, names) -> "list[float]":
    import numpy as np
    full = np.array(problem.model.x_e if problem is not None else np.zeros(6), float)
    full[:6] = sc.x0
    return full


# ---------------------------------------------------------------- roa
def run_roa(args) -> int:
    from ..analysis.regions import certified as CERT, empirical as EMP, feasible_set as XN, geometry as G
    from ..analysis.regions import records as REC
    from ..reports.region_figures import slice_figure
    hw = dict(args.half_width)
    sc, problem, names = _prepare(args, ("--slice", args.slice), ("--half-width", hw))
    grid = G.SliceGrid.around(names, args.slice, args.grid, hw, args.psi)
    out = OutputDir(args.out or f"out/campaigns/roa-{grid.label}", "campaign roa " + args.design)
    full = _x0(sc, problem, names)
    x0 = [float(full[G.state_index(names, s)]) for s in grid.states]
    summary = {"design": sc.design.spec.name, "controller": sc.scheme, "N": sc.horizon, "slice": grid.label,
               "grid": list(grid.shape), "ranges": grid.ranges, "psi": grid.psi,
               "solver": sc.settings.solver if sc.scheme != "local" else "u_loc"}
    errors, regions = 0, []
    try:
        if sc.scheme == "nmpc-t":
            res = _run(XN.slice_campaign(problem, grid), out.path / "X_N", args, "X_N")
            t = res.table
            chk = XN.cross_check(t, problem, grid)
            errors += res.errors
            summary.update(X_N_share=REC.area_fraction(t, "feasible"), X_f_share=REC.area_fraction(t, "in_Xf"),
                           wall_s=res.wall_s, cross_check=chk)
            regions = [("$X_N$ (feasible, verified)", t, "feasible"), ("$X_f$", t, "in_Xf")]
        else:
            if args.only != "certified":
                res = _run(EMP.closed_loop_slice_campaign(sc, grid, args.steps, settle_s=args.settle, tol=args.tol),
                           out.path / "empirical", args, "closed loops")
                errors += res.errors
                regions.append(("empirical region (closed loops)", res.table, "converged"))
                summary.update(empirical_share=REC.area_fraction(res.table, "converged"), wall_s=res.wall_s,
                               steps=args.steps)
            if problem is not None and args.only != "empirical":
                cs = _certified(args, sc, summary)
                if cs is not None and cs.certified:
                    cres = _run(CERT.value_slice_campaign(problem, grid, cs.level, sc.settings.solver),
                                out.path / _certified_folder(args, sc), args, "certified set")
                    errors += cres.errors
                    regions.append(("certified $\\{V_N \\leq c_\\ell\\}$", cres.table, "certified"))
                    summary["certified_share"] = REC.area_fraction(cres.table, "certified")
                    if "empirical_share" in summary and summary["empirical_share"] > 0:
                        summary["certified_over_empirical_area"] = summary["certified_share"] / summary["empirical_share"]
                else:
                    summary["certified_share"] = 0.0
    except KeyboardInterrupt:
        report_stale(out, "interrupted")
        raise
    fig = out.file(f"{grid.label}.png")
    slice_figure(grid, fig, regions, x0, f"{sc.name} ({sc.scheme}, N = {sc.horizon}): {grid.label} slice")
    return _finish(out, summary, errors)


# ---------------------------------------------------------------- rays
def run_rays(args) -> int:
    import numpy as np

    from ..analysis.regions import certified as CERT, empirical as EMP, feasible_set as XN, geometry as G
    from ..analysis.regions import inner_ellipsoid as ELL
    from ..reports.region_figures import ray_figure
    sc, problem, names = _prepare(args, ("--states", args.states))
    base = G.random_directions(args.directions, len(args.states), args.seed)
    out = OutputDir(args.out or "out/campaigns/rays", "campaign rays " + args.design)
    summary = {"design": sc.design.spec.name, "controller": sc.scheme, "N": sc.horizon,
               "directions": args.directions, "states": list(args.states), "seed": args.seed, "r_max": args.r_max,
               "tol": args.ray_tol, "solver": sc.settings.solver if sc.scheme != "local" else "u_loc"}
    errors, series = 0, []
    try:
        if sc.scheme == "nmpc-t":
            D = G.embed_directions(base, args.states, names)
            res = _run(XN.ray_campaign(problem, D, args.r_max, args.ray_tol, args.psi), out.path / "X_N", args, "rays")
            errors += res.errors
            t = res.table
            series = [("$X_N$", t["radius"].to_numpy()), ("$X_f$", t["Xf_radius"].to_numpy())]
            level = ELL.inner_ellipsoid_level(t, problem)
            summary.update(radius_median=float(t["radius"].median()), radius_min=float(t["radius"].min()),
                           Xf_radius_median=float(t["Xf_radius"].median()), inner_level=level,
                           inner_level_over_delta=level / problem.delta, wall_s=res.wall_s,
                           unknown_solves=int(t["unknown"].sum()))
            if args.ellipsoid_samples > 0:
                rounds, n_err = _ellipsoid_rounds(args, problem, level, out, ELL)
                errors += n_err
                verified = next((r for r in rounds if r["verified"]), None)
                summary.update(ellipsoid_samples=args.ellipsoid_samples, ellipsoid_rounds=rounds,
                               ellipsoid_feasible_share=rounds[0]["feasible"] / rounds[0]["samples"],
                               inner_level_verified=rounds[0]["verified"],
                               verified_level=None if verified is None else verified["level"],
                               verified_level_over_delta=None if verified is None else verified["level"] / problem.delta)
                if verified is None:
                    summary["note"] = (f"no level verified in {len(rounds)} round(s): every sampled ellipsoid had a "
                                       "sample proved infeasible or not decided")
        else:
            from ..simulation.closed_loop import STATE_COLUMNS
            empirical = None
            if args.only != "certified":
                for s in args.states:
                    G.state_index(STATE_COLUMNS, s, "--states (closed loops start from the plant's state)")
                res = _run(EMP.closed_loop_ray_campaign(sc, G.embed_directions(base, args.states, STATE_COLUMNS),
                                                      args.r_max, args.ray_tol, args.steps, args.psi,
                                                      settle_s=args.settle, conv_tol=args.tol),
                           out.path / "empirical", args, "closed-loop rays")
                errors += res.errors
                empirical = res.table["radius"].to_numpy()
                series.append(("empirical", empirical))
                summary.update(empirical_radius_median=float(np.median(empirical)),
                               empirical_radius_min=float(np.min(empirical)), wall_s=res.wall_s, steps=args.steps)
            if problem is not None and args.only != "empirical":
                cs = _certified(args, sc, summary)
                if cs is not None and cs.certified:
                    c = _run(CERT.value_ray_campaign(problem, G.embed_directions(base, args.states, names), cs.level,
                                                  args.r_max, args.ray_tol, args.psi, sc.settings.solver),
                             out.path / _certified_folder(args, sc), args, "certified rays")
                    errors += c.errors
                    cert = c.table["radius"].to_numpy()
                    series.append(("certified", cert))
                    summary.update(certified_radius_median=float(np.median(cert)),
                                   certified_radius_min=float(np.min(cert)))
                    if empirical is not None:
                        summary.update(_ratio_summary(cert, empirical))
    except KeyboardInterrupt:
        report_stale(out, "interrupted")
        raise
    if series:
        ray_figure(out.file("rays.png"), series, f"{sc.name} ({sc.scheme}, N = {sc.horizon}): radius per direction")
    return _finish(out, summary, errors)


def _ellipsoid_rounds(args, problem, level: float, out, ELL) -> tuple[list[dict], int]:
    """Sample the inner ellipsoid at ``level``; while a sample is not verified feasible, sample
    the ellipsoid shrunk inside the failed samples (:func:`~thrust_nmpc.analysis.regions.
    inner_ellipsoid.shrunk_level`), up to ``--ellipsoid-rounds`` rounds.  Each round's check
    (samples, feasible, proved infeasible, unknown, errors, verified) is reported."""
    rounds, errors = [], 0
    for i in range(args.ellipsoid_rounds):
        folder = out.path / ("ellipsoid" if i == 0 else f"ellipsoid-round{i + 1}")
        e = _run(ELL.ellipsoid_campaign(problem, level, args.ellipsoid_samples, args.seed, args.psi,
                                        states=args.states), folder, args,
                 "inner ellipsoid" + ("" if i == 0 else f" (round {i + 1})"))
        errors += e.errors
        check = ELL.ellipsoid_check(e.table, problem, level)
        rounds.append({**check.to_dict(), "level_over_delta": level / problem.delta})
        if check.verified:
            break
        level = ELL.shrunk_level(check)
    return rounds, errors


def _ratio_summary(certified, empirical) -> dict:
    """Per direction certified / empirical radius: median, min, max (finite ratios only)."""
    import numpy as np
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.asarray(certified, float) / np.asarray(empirical, float)
    r = r[np.isfinite(r)]
    if not len(r):
        return {}
    return {"certified_over_empirical_median": float(np.median(r)), "certified_over_empirical_min": float(np.min(r)),
            "certified_over_empirical_max": float(np.max(r))}


# ---------------------------------------------------------------- montecarlo
def run_montecarlo(args) -> int:
    from ..campaigns.montecarlo import montecarlo_campaign
    from ..io.scenario_files import load_scenario, scenario_path
    setup_logging(verbose=not args.quiet)
    _check_common(args)
    path = scenario_path(args.design)
    sc, _ = load_scenario(path)
    sc = _solve_path(args, sc, path, "casadi_ipopt")            # plant mismatch: the robust path
    out = OutputDir(args.out or "out/campaigns/montecarlo", "campaign montecarlo " + args.design)
    try:
        res = _run(montecarlo_campaign(sc, args.samples, args.seed, args.steps), out.path / "montecarlo", args,
                   "montecarlo")
    except KeyboardInterrupt:
        report_stale(out, "interrupted")
        raise
    t = res.table
    ok = t[t["error"] == ""] if "error" in t else t
    summary = {"scenario": sc.name, "samples": args.samples, "seed": args.seed, "solver": sc.settings.solver,
               "converged_share": float(ok["converged"].astype(bool).mean()) if "converged" in ok and len(ok) else None,
               "median_convergence_s": float(ok["convergence_s"].median()) if "convergence_s" in ok and len(ok) else None,
               "wall_s": res.wall_s, "errors": res.errors}
    return _finish(out, summary, res.errors)
