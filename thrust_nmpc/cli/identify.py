"""``thrust-nmpc identify LOG.csv``: fit the inner loop (roll, pitch, thrust) from a flight log, and
write the files to fly with it.

    thrust-nmpc identify flight.csv                       # every axis the log has
    thrust-nmpc identify flight.csv --axes roll pitch --out inner_loop.toml
    thrust-nmpc identify out/run/experiment-nmpc-t.csv --write out/identified   # vehicle + controller files
    thrust-nmpc run out/identified/experiment-nmpc-t.toml --mode persistent      # ... and fly them

The log (CSV) needs a time column ``t`` [s], uniformly sampled, and per axis a command and a
measured column: ``phi_cmd``/``phi_meas``, ``theta_cmd``/``theta_meas`` [rad; degrees work too: τ and K do
not depend on the unit, the residual is printed in the log's], ``T_cmd``/``T_meas`` [m/s²: thrust per mass]; a closed-loop log of the package
works as it is (``phi``/``phi_true``, ...: row k holds the response at t_k, before row k's command
acts; a log whose response is one row late is detected and shifted, with a note).  Each axis is
fitted by least squares as the first-order response τ ẏ = −y + K u(t − L), with and without the
dead time L (up to ``--max-delay``), and as the second-order response ÿ + 2ζω ẏ + ω² y = ω² K u(t − L)
(``thrust_nmpc/analysis/identification.py``); the command prints every fit, which order the log
supports (information criterion, stated in the output) and a TOML snippet (table ``[inner_loop]``,
the keys of the vehicle files: ``tau_roll``, ``gain_roll``, ..., ``order = 2`` with ``omega_roll``,
``zeta_roll``, ... when the log supports it and the prediction model accepts it) to paste into a
vehicle file; ``--out FILE`` also writes the snippet there.  ``--write DIR`` writes a ready vehicle
file (``DIR/vehicle.toml``: the controllers' vehicle with the identified ``[inner_loop]``) and one
controller file per ``--scenario`` (default the nominal Crazyflie pair, ``experiment-nmpc-t`` and
``experiment-u-nmpc``) that flies with it; each is loaded back (certified) before the command
returns.

Exit code 0 when every fit explains the log (R² >= ``--min-r2``); 1 when one does not, or when an
axis is refused (a fit that cannot be an inner loop: a time constant longer than the log, a gain
that is not positive or far from 1 — the note names it; with ``--axes`` a refused axis is an error
instead); 2 on a bad log (missing columns, too short, blank cells, irregular time) or when no axis
can be identified: the message names it.

``--thrust [proportional|affine|quadratic]`` fits the ``[crazyflie]`` thrust map (T [m/s²] of the
16-bit thrust command) instead, from a log of ``thrust-nmpc fly`` (``SCENARIO-samples.csv``: every
sample, with ``thrust_cmd``, ``az_g``, ``phi``, ``theta``, ``vbat``; ``thrust_nmpc/analysis/thrust_map.py``)
and prints a ``[crazyflie]`` snippet to paste into the vehicle file.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import asdict
from pathlib import Path

from ..checks import cli_type, number
from ..errors import ParameterError
from .common import EXIT_FAILED, EXIT_OK, json_text, output_file

AXIS_NAMES = ("roll", "pitch", "thrust")
DEFAULT_SCENARIOS = ("experiment-nmpc-t", "experiment-u-nmpc")


def add_parser(sub) -> None:
    p = sub.add_parser("identify", help="fit the inner loop's time constants and gains from a log; write the files to fly with it",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", help="CSV log with t and, per axis, command and measured columns")
    p.add_argument("--axes", nargs="+", choices=AXIS_NAMES, default=None,
                   help="axes to fit (default: every axis whose columns the log has and whose command changes)")
    p.add_argument("--max-delay", type=cli_type(number, "--max-delay", low=0.0), default=0.1, metavar="SECONDS",
                   help="largest dead time L fitted [s] (default 0.1)")
    p.add_argument("--order", choices=["auto", "1", "2"], default="auto",
                   help="model order of the roll/pitch snippet: auto (the one the log supports, default), 1 or 2")
    p.add_argument("--min-r2", type=cli_type(number, "--min-r2", high=1.0), default=0.9,
                   help="an axis no fit explains this much of is not written, and the exit code is 1 (default 0.9)")
    p.add_argument("--out", default=None, help="also write the TOML snippet to this file")
    p.add_argument("--write", default=None, metavar="DIR",
                   help="write DIR/vehicle.toml and one controller file per --scenario, ready to fly")
    p.add_argument("--scenario", nargs="+", default=list(DEFAULT_SCENARIOS), metavar="FILE",
                   help="controller (scenario) files to re-target with --write (default: experiment-nmpc-t "
                        "experiment-u-nmpc)")
    p.add_argument("--disturbance-std", type=cli_type(number, "--disturbance-std", low=0.0, low_open=True),
                   default=None, metavar="S",
                   help="bias level (estimator.disturbance_std) of the files --write writes, where theirs is lower "
                        "(default: identification.IDENTIFIED_DISTURBANCE_STD; the nominal files' slow bias guards "
                        "against an unknown inner loop, docs/flight-robustness.md §7-8)")
    p.add_argument("--vehicle", default=None,
                   help="vehicle file the written vehicle starts from (default: the scenarios' vehicle)")
    p.add_argument("--json", action="store_true", help="print the fits as JSON instead of text")
    p.add_argument("--thrust", nargs="?", const="proportional", default=None,
                   choices=["proportional", "affine", "quadratic"],
                   help="fit the [crazyflie] thrust map T <- 16-bit command instead, from a log of thrust-nmpc fly "
                        "(thrust_nmpc/analysis/thrust_map.py; default model proportional, the battery-compensated "
                        "firmware's)")
    p.set_defaults(func=run)


def _read(path: str):
    import pandas as pd
    p = Path(path)
    if not p.is_file():
        raise ParameterError(f"LOG {path}: no such file")
    try:
        return pd.read_csv(p)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ParameterError(f"LOG {path}: not a readable CSV table ({exc})") from None


def _thrust(args, df) -> int:
    from ..analysis.thrust_map import fit_thrust_map
    fit = fit_thrust_map(df, args.thrust)
    snippet = fit.toml(Path(args.log).name)
    if args.out:
        output_file(args.out).write_text(snippet)
    if args.json:
        print(json_text(asdict(fit)))
    else:
        names = ("c0", "c1", "c2")
        print(f"{args.log}: {fit.samples} samples, thrust map T = " + " + ".join(
            f"{n} c^{i}" for i, n in enumerate(names[:len(fit.coefficients)])) + " (c = command / 65535)")
        for n, v, e in zip(names, fit.coefficients, fit.std_errors):
            print(f"  {n} = {v:.5g} ± {e:.2g} m/s²")
        print(f"  hover (T = 9.81) at command {fit.hover_command}; RMS residual {fit.rms:.3g} m/s²")
        print()
        print(snippet, end="")
    return EXIT_OK


def _print_fits(path: str, report) -> None:
    print(f"{path}: {report.samples} samples every {report.sample_s:g} s; fits of tau y' = -y + K u(t - L) (order 1) "
          "and y'' + 2 zeta omega y' + omega² y = omega² K u(t - L) (order 2); residual in the log's unit")
    print(f"{'axis':7s} {'fit':20s} {'tau [s]':>8s} {'omega':>8s} {'zeta':>6s} {'gain K':>8s} {'L [s]':>7s} "
          f"{'63 % [s]':>8s} {'R²':>7s} {'RMS':>9s}  columns")
    for axis, r in report.axes.items():
        for label, f in (("order 1", r.first), ("order 1 + dead time", r.first_delay),
                         ("order 2", r.second), ("order 2 + dead time", r.second_delay)):
            tau = f"{f.tau:8.4f}" if f.order == 1 else f"{'':8s}"
            w = f"{f.omega:8.2f}" if f.order == 2 else f"{'':8s}"
            z = f"{f.zeta:6.3f}" if f.order == 2 else f"{'':6s}"
            print(f"{axis:7s} {label:20s} {tau} {w} {z} {f.gain:8.4f} {f.delay:7.4f} {f.t63:8.4f} {f.r2:7.4f} "
                  f"{f.rmse:9.3g}  {f.command} -> {f.response}")
        print(f"{'':7s} supported: {r.reason}")
    print()


def run(args) -> int:
    if args.thrust:
        return _thrust(args, _read(args.log))
    from ..analysis.identification import identify_log, log_axes, write_identified
    df = _read(args.log)
    report = identify_log(df, axes=args.axes, max_delay_s=args.max_delay, order=args.order)
    skipped = [a for a in log_axes(df) if a not in report.axes]
    if skipped:
        print(f"note: axis {', '.join(skipped)} skipped: its command never changes in the log", file=sys.stderr)
    for n in report.notes:
        print(f"note: {n}", file=sys.stderr)
    snippet = report.snippet(source=Path(args.log).name, min_r2=args.min_r2)
    if args.out:
        output_file(args.out).write_text(snippet)
    written = None
    if args.write:
        written = write_identified(report, args.write, scenarios=args.scenario, vehicle=args.vehicle,
                                   source=Path(args.log).name, min_r2=args.min_r2,
                                   **({} if args.disturbance_std is None else {"disturbance_std": args.disturbance_std}))
    values, _ = report.inner_loop(min_r2=args.min_r2)
    if args.json:
        print(json_text({"sample_s": report.sample_s, "samples": report.samples, "notes": list(report.notes),
                          "inner_loop": values, "written": written,
                          "axes": {a: {"order": r.order, "reason": r.reason, "first": asdict(r.first),
                                       "first_delay": asdict(r.first_delay), "second": asdict(r.second),
                                       "second_delay": asdict(r.second_delay)} for a, r in report.axes.items()}}))
    else:
        _print_fits(args.log, report)
        print(snippet, end="")
        if args.out:
            print(f"(snippet written to {args.out})", file=sys.stderr)
        if written:
            print(f"\nwritten: {written['vehicle']}")
            for s in written["scenarios"]:
                n, k = written["horizons"].get(s), written["kappas"].get(s)
                said = ", ".join([*([f"horizon N = {n}"] if n else []), *([f"κ = {k:g}"] if k else [])])
                print(f"written: {s}{f' ({said} for the identified model)' if said else ''}    "
                      f"fly it: thrust-nmpc run {s} --mode persistent")
    poor = [a for a, r in report.axes.items() if not any(
        math.isfinite(f.r2) and f.r2 >= args.min_r2 for f in (r.first, r.first_delay, r.second, r.second_delay))]
    if poor:
        print(f"warning: the fitted model explains less than R² = {args.min_r2:g} of axis "
              f"{', '.join(poor)}: check the log (excitation, units, columns) before using the fit", file=sys.stderr)
    if report.refused:
        print(f"warning: axis {', '.join(report.refused)} refused (see the note): not fitted, not written", file=sys.stderr)
    return EXIT_FAILED if poor or report.refused else EXIT_OK
