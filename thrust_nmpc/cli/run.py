"""``thrust-nmpc run`` (also ``python -m thrust_nmpc.scenarios``): closed loops of scenario files.

    thrust-nmpc run 1 2 3 4 --out out/scenarios  # or: all (Section VI, Table V, Figures 3-6)
    thrust-nmpc run all --mode rebuild           # the paper's way (a new model every step): Table V's times
    thrust-nmpc run 1 --solver cyipopt --solver-option tol=1e-10
    thrust-nmpc run 1 --min-horizon              # Remark 2: smallest feasible N_T
    thrust-nmpc run my_scenario.toml             # any scenario file, or a packaged scenario's name
    thrust-nmpc run experiment --out DIR         # Section VII conditions (Figures 7-9): the flight controllers
    thrust-nmpc run experiment --paper           # + the paper's uncompensated controllers on the same plant
    thrust-nmpc run experiment --sweep           # + robustness sweep
    thrust-nmpc run experiment --plant rotorpy   # on rotorpy's Crazyflie (extra: thrust_nmpc[rotorpy])

**What runs is what the file says**: each scenario file's ``[settings]`` (mode, solver,
solver_options, on_failure, ...; ControllerSettings' defaults where it says nothing: persistent
mode, cyipopt, stop on a failed solve).  ``--mode``, ``--solver``, ``--solver-option`` and
``--on-failure`` override only what they name (``--solver-option`` adds to the file's options; a
``--solver`` other than the file's drops the file's options, with a note).  Every run's settings
are checked before the first run starts (an unknown solver or option: exit 2, naming the file or
the option it came from).

Running scenario 1 also runs its variant with the P and δ printed in Table III
(``scenario1-paper-table.csv``; ``--no-variant``: not).  Writes, in ``--out`` (default
``out/scenarios`` or ``out/experiment``): one CSV per scenario, ``table_v.csv``, ``table_v.md`` and
``fig3.png`` … ``fig6.png`` (experiment: ``experiment_table.*``, ``fig7.png`` … ``fig9.png``, and
with ``--sweep`` ``robustness*.csv/md``).  Exit code 0 when every run completed, 1 when one stopped
(its CSV is still written), 2 on bad input, 130 on Ctrl-C (the runs so far are written, the
interrupted one's CSV ends with a row marked ``interrupted`` holding the state it stopped at).
"""

from __future__ import annotations

import sys

EXIT_OK, EXIT_FAILED = 0, 1


def add_arguments(p: "argparse.ArgumentParser") -> None:
    from .common import add_settings_options, positive_int, text_arg
    p.add_argument("which", nargs="+",
                   help="scenario numbers 1 2 3 4, 'all', 'experiment' (Section VII), a packaged scenario's "
                        "name, or a scenario file")
    p.add_argument("--out", type=text_arg, default=None,
                   help="output folder (default: out/scenarios, or out/experiment)")
    add_settings_options(p)
    p.add_argument("--steps", type=positive_int, default=None,
                   help="number of steps, >= 1 (default: the file's; more than fit in memory: refused)")
    p.add_argument("--min-horizon", action="store_true",
                   help="for NMPC-t scenarios, print the smallest N_T feasible from x0 (Remark 2) and exit")
    p.add_argument("--no-variant", action="store_true", help="do not run scenario 1 with Table III's printed P, δ")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    comp = p.add_mutually_exclusive_group()
    comp.add_argument("--delay-compensation", dest="delay_compensation", action="store_const", const=True,
                      default=None, help="predict through the plant's delayed inputs (delay_steps = the plant's); "
                                         "a note says so when the file's controller already does")
    comp.add_argument("--no-delay-compensation", dest="delay_compensation", action="store_const", const=False,
                      help="solve from the measurement itself (the paper), whatever the file says")
    p.add_argument("--plant", choices=["model", "simulated", "rotorpy", "firmware"], default=None,
                   help="the plant: the nominal model (1), the package's simulated vehicle, rotorpy's Crazyflie "
                        "or the firmware-style one, under the file's delay and noise (default: the file's [plant])")
    p.add_argument("--sweep", action="store_true",
                   help="with 'experiment' only: also run the robustness sweep (attitude lag, thrust mismatch, delay)")
    p.add_argument("--paper", action="store_true",
                   help="with 'experiment' only: also run the paper's uncompensated controllers "
                        "(experiment-*-paper.toml) on the same plant")


def build_parser(prog: str = "python -m thrust_nmpc.scenarios") -> "argparse.ArgumentParser":
    import argparse
    p = argparse.ArgumentParser(prog=prog, description="Run scenario closed loops (Section VI: Table V, "
                                                       "Figures 3-6; Section VII in simulation: Figures 7-9).")
    add_arguments(p)
    return p


def add_parser(sub) -> None:
    import argparse
    r = sub.add_parser("run", help="run scenario closed loops (Sections VI-VII)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(r)
    r.set_defaults(func=run)


def main(argv: list[str] | None = None) -> int:
    """``python -m thrust_nmpc.scenarios``: the ``run`` command."""
    from .startup import start
    return start(build_parser, argv, "scenarios", run)


# ---------------------------------------------------------------- what runs
def _configure(run, args, given: dict):
    """The run with the command line's choices over its file's: the plant (``--plant``), the
    delay compensation and the controller settings the user gave; notes for what they change
    nothing of."""
    from ..reports.runs import NamedRun
    from .common import apply_overrides
    sc = run.scenario
    notes = []
    if args.plant is not None:
        from ..simulation.plant import plant_of_kind
        sc = sc.replace(plant=plant_of_kind(sc.plant, args.plant, sc.psi))
    if sc.plant is not None and sc.plant.kind == "rotorpy":
        from ..simulation.rotorpy_plant import require_rotorpy
        require_rotorpy()                                 # exit 2 naming the install command
    if args.delay_compensation is not None and sc.scheme != "local":
        d = (sc.plant.delay_steps if sc.plant is not None else 0) if args.delay_compensation else 0
        if d == sc.settings.delay_steps:
            flag = "--delay-compensation" if args.delay_compensation else "--no-delay-compensation"
            why = (f"it already predicts through the plant's {d} delayed input(s)" if d else
                   "its plant has no input delay" if args.delay_compensation else "it already solves from the measurement")
            notes.append(f"note: {sc.name}: {flag} changes nothing ({why})")
        sc = sc.with_settings(delay_steps=d)
    sc, more = apply_overrides(sc, given, run.source)
    return NamedRun(run.stem, sc, run.paper), notes + more


class _Loaded:
    """A scenario file as loaded: its output stem, scenario, paper values and source path."""

    def __init__(self, stem, scenario, paper, source):
        self.stem, self.scenario, self.paper, self.source = stem, scenario, paper, source


def _load(keys) -> list[_Loaded]:
    from ..io.scenario_files import load_scenario, scenario_path
    out = []
    for k in keys:
        path = scenario_path(k)
        sc, paper = load_scenario(path)
        out.append(_Loaded(path.stem, sc, paper, str(path)))
    return out


def _scenario_keys(args) -> list[str]:
    from ..io.scenario_files import NOMINAL, scenario_path
    keys = []
    for k in args.which:
        keys += NOMINAL if k == "all" else [k]
    keys = list(dict.fromkeys(keys))
    if not args.no_variant and any(scenario_path(k).stem == "scenario1" for k in keys):
        i = next(i for i, k in enumerate(keys) if scenario_path(k).stem == "scenario1")
        keys.insert(i + 1, "1-paper-table")
        keys = list(dict.fromkeys(keys))
    return keys


def _check_options(args) -> None:
    """Options that mean nothing for what was asked are refused (never silently ignored)."""
    from ..errors import ParameterError
    experiment = "experiment" in args.which
    if experiment and len(args.which) > 1:
        raise ParameterError("'experiment' runs on its own: thrust-nmpc run experiment")
    for flag, given in (("--sweep", args.sweep), ("--paper", args.paper)):
        if given and not experiment:
            raise ParameterError(f"{flag} applies to 'thrust-nmpc run experiment' only (the Section VII runs), "
                                 f"not to {' '.join(args.which)}")
    if experiment and args.no_variant:
        raise ParameterError("--no-variant applies to scenario 1's runs, not to 'experiment'")
    if experiment and args.min_horizon:
        raise ParameterError("--min-horizon applies to scenario runs (NMPC-t of Section VI), not to 'experiment'")
    if args.min_horizon:
        ignored = [f for f, v in (("--out", args.out), ("--steps", args.steps), ("--plant", args.plant),
                                  ("--on-failure", args.on_failure),
                                  ("--delay-compensation", args.delay_compensation)) if v is not None]
        if ignored:
            raise ParameterError(f"--min-horizon runs no closed loop: {', '.join(ignored)} would change nothing")


def _prepared(loaded, args, given):
    """The runs with the command line's choices, each one's settings checked (before any run)."""
    from .common import check_settings
    runs = []
    for item in loaded:
        named, notes = _configure(item, args, given)
        check_settings(named.scenario, given, item.source)
        for n in notes:
            print(n, file=sys.stderr)
        runs.append(named)
    return runs


# ---------------------------------------------------------------- the command
def run(args) -> int:
    from .common import setup_logging, settings_overrides
    setup_logging(verbose=not args.quiet)
    _check_options(args)
    if args.steps is not None:
        from ..simulation.closed_loop import STEP_BYTES
        from .common import check_size
        check_size("--steps", args.steps, STEP_BYTES, "closed-loop steps")
    given = settings_overrides(args)
    if "experiment" in args.which:
        return _experiment(args, given)
    runs = _prepared(_load(_scenario_keys(args)), args, given)
    if args.min_horizon:
        return _min_horizon(runs)
    from ..errors import RunInterrupted
    from ..reports.runs import FIGURES_3_6, TABLE_V_FILES, run_table_v
    from ..reports.tables import table_v_markdown
    from .common import OutputDir, report_stale
    out = OutputDir(args.out or "out/scenarios", "run " + " ".join(args.which),
                    expect=[f"{r.stem}.csv" for r in runs] + TABLE_V_FILES + FIGURES_3_6)
    try:
        res = run_table_v(runs, out.file, steps=args.steps, progress=not args.quiet)
    except RunInterrupted as exc:
        report_stale(out, "interrupted")
        raise RunInterrupted(f"{exc}; written in {out.path}") from None
    print(table_v_markdown(res.table))
    rc = EXIT_OK if res.completed else EXIT_FAILED
    report_stale(out, "complete" if rc == EXIT_OK else "failed")
    return rc


def _min_horizon(runs) -> int:
    from ..analysis.feasibility import minimal_feasible_horizon
    rc = EXIT_OK
    for r in runs:
        sc = r.scenario
        if sc.scheme != "nmpc-t":
            print(f"{sc.name}: {sc.scheme} has no terminal constraint; Remark 2's horizon applies to NMPC-t only")
            continue
        n = minimal_feasible_horizon(sc, solver=sc.settings.solver, solver_options=sc.settings.solver_options)
        if n is None:
            print(f"{sc.name}: no N_T <= 50 is feasible from x0 = {sc.x0.tolist()} (every first problem failed)")
            rc = EXIT_FAILED
        else:
            print(f"{sc.name}: smallest feasible N_T from x0 = {sc.x0.tolist()} is {n}")
    return rc


def _experiment(args, given) -> int:
    """Section VII in simulation: the flight controllers (and with ``--paper`` the paper's) under
    the plant of their files, then the robustness sweep (``--sweep``) with the same settings."""
    from ..campaigns.sweep import SWEEP_FILES, run_sweep
    from ..errors import RunInterrupted
    from ..io.scenario_files import EXPERIMENT, EXPERIMENT_PAPER
    from ..reports.markdown import markdown
    from ..reports.runs import EXPERIMENT_FILES, experiment_markdown, run_experiment
    from .common import OutputDir, report_stale
    keys = EXPERIMENT + (EXPERIMENT_PAPER if args.paper else [])
    runs = _prepared(_load(keys), args, given)
    out = OutputDir(args.out or "out/experiment", "run experiment",
                    expect=[f"{r.stem}.csv" for r in runs] + EXPERIMENT_FILES + (SWEEP_FILES if args.sweep else []))
    try:
        res = run_experiment(runs, out.file, steps=args.steps, progress=not args.quiet)
        print(experiment_markdown(res.table))
        rc = EXIT_OK if res.completed else EXIT_FAILED
        if args.sweep:
            def progress(p):
                print(f"[sweep {p.done}/{p.total}] {p.line()}", file=sys.stderr, flush=True)

            summary, n_err = run_sweep([r.scenario for r in runs], args.steps or 100, out.path / "robustness-campaign",
                                       out.file, progress=None if args.quiet else progress)
            print(markdown(summary))
            rc = max(rc, EXIT_FAILED if n_err else EXIT_OK)
    except KeyboardInterrupt as exc:
        report_stale(out, "interrupted")
        raise RunInterrupted(f"{str(exc) or 'Ctrl-C'}; what was computed is in {out.path}") from None
    report_stale(out, "complete" if rc == EXIT_OK else "failed")
    return rc


if __name__ == "__main__":
    sys.exit(main())
