"""``thrust-nmpc identify LOG.csv``: fit the inner loop (roll, pitch, thrust) from a flight log.

    thrust-nmpc identify flight.csv                       # every axis the log has
    thrust-nmpc identify flight.csv --axes roll pitch --out inner_loop.toml
    thrust-nmpc identify out/experiment/experiment-u-nmpc.csv   # a closed-loop log (--plant rotorpy)

The log (CSV) needs a time column ``t`` [s], uniformly sampled, and per axis a command and a
measured column: ``phi_cmd``/``phi_meas``, ``theta_cmd``/``theta_meas`` [rad; degrees work too: τ and K do
not depend on the unit, the residual is printed in the log's], ``T_cmd``/``T_meas`` [m/s²: thrust per mass]; a closed-loop log of the package
works as it is (``phi``/``phi_true``, ...).  Each axis is fitted by least squares as the first-order
response τ ẏ = −y + K u(t − L) (``thrust_nmpc/analysis/identification.py``), once with a dead time
L (up to ``--max-delay``) and once without; the command prints τ, K, L, R² and the residual of
both, and a TOML snippet (table ``[inner_loop]``, keys ``tau_roll``, ``gain_roll``, ``tau_pitch``,
``gain_pitch``, ``tau_thrust``, ``gain_thrust``, from the fit without dead time) to paste into a
vehicle or scenario file; ``--out FILE`` also writes the snippet there.  Exit code 0 when every
fit explains the log (R² >= ``--min-r2``), 1 when one does not, 2 on a bad log (missing columns,
too short, NaN, irregular time: the message names it).

``--thrust [proportional|affine|quadratic]`` fits the ``[crazyflie]`` thrust map (T [m/s²] of the
16-bit thrust command) instead, from a log of ``thrust-nmpc fly`` (``SCENARIO-samples.csv``: every
sample, with ``thrust_cmd``, ``az_g``, ``phi``, ``theta``, ``vbat``; ``thrust_nmpc/analysis/thrust_map.py``)
and prints a ``[crazyflie]`` snippet to paste into the vehicle file.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict
from pathlib import Path

from ..errors import ParameterError
from .common import EXIT_FAILED, EXIT_OK, finite_float, output_file

AXIS_NAMES = ("roll", "pitch", "thrust")


def add_parser(sub) -> None:
    p = sub.add_parser("identify", help="fit the inner loop's time constants and gains from a log",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", help="CSV log with t and, per axis, command and measured columns")
    p.add_argument("--axes", nargs="+", choices=AXIS_NAMES, default=None,
                   help="axes to fit (default: every axis whose columns the log has and whose command changes)")
    p.add_argument("--max-delay", type=finite_float, default=0.1, metavar="SECONDS",
                   help="largest dead time L fitted [s] (default 0.1)")
    p.add_argument("--min-r2", type=finite_float, default=0.9,
                   help="exit 1 when a fit without dead time explains less than this (default 0.9)")
    p.add_argument("--out", default=None, help="also write the TOML snippet to this file")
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
        print(json.dumps({k: v for k, v in asdict(fit).items()}, indent=1))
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


def run(args) -> int:
    if args.thrust:
        return _thrust(args, _read(args.log))
    from ..analysis.identification import identify, log_axes, toml_snippet
    if args.max_delay < 0:
        raise ParameterError(f"--max-delay {args.max_delay:g} must be >= 0")
    df = _read(args.log)
    with_delay = identify(df, axes=args.axes, delay=True, max_delay_s=args.max_delay)
    plain = identify(df, axes=args.axes, delay=False)
    skipped = [a for a in log_axes(df) if a not in plain]
    if skipped:
        print(f"note: axis {', '.join(skipped)} skipped: its command never changes in the log", file=sys.stderr)
    snippet = toml_snippet(plain, source=Path(args.log).name, dead_time=with_delay)
    if args.out:
        out = output_file(args.out)
        out.write_text(snippet)
    if args.json:
        print(json.dumps({"without_dead_time": {a: asdict(f) for a, f in plain.items()},
                          "with_dead_time": {a: asdict(f) for a, f in with_delay.items()}}, indent=1))
    else:
        any_fit = next(iter(plain.values()))
        print(f"{args.log}: {any_fit.samples} samples every {any_fit.sample_s:g} s; first-order fits "
              "tau y' = -y + K u(t - L) (residual in the log's unit: rad or deg, m/s² for thrust)")
        print(f"{'axis':7s} {'fit':14s} {'tau [s]':>8s} {'gain K':>8s} {'L [s]':>7s} {'R²':>7s}  {'RMS residual':>12s}  columns")
        for axis in plain:
            for label, f in (("no dead time", plain[axis]), ("dead time", with_delay[axis])):
                print(f"{axis:7s} {label:14s} {f.tau:8.4f} {f.gain:8.4f} {f.delay:7.4f} {f.r2:7.4f}  "
                      f"{f.rmse:12.3g}  {f.command} -> {f.response}")
        print()
        print(snippet, end="")
        if args.out:
            print(f"(snippet written to {args.out})", file=sys.stderr)
    poor = [a for a, f in plain.items() if not (math.isfinite(f.r2) and f.r2 >= args.min_r2)]
    if poor:
        print(f"warning: the first-order model explains less than R² = {args.min_r2:g} of axis "
              f"{', '.join(poor)}: check the log (excitation, units, columns) before using the fit", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK
