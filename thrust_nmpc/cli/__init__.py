"""The ``thrust-nmpc`` command: one argparse tree.

Subcommands: ``certify FILE`` (Propositions 1-4 and the numerical audit of a design),
``tune grid|tables|optimize|horizon`` (Section V and the horizon certificates), ``run`` (closed
loops of scenario files; ``python -m thrust_nmpc.scenarios`` is the same command), ``identify
LOG.csv`` (the inner loop's time constants and gains from a log), ``campaign roa|rays|montecarlo``
(regions of attraction and Monte-Carlo campaigns on Dask), ``fly SCENARIO --uri URI|--sim rotorpy``
(fly a controller on a Crazyflie from this computer, or on the simulated one).
Exit codes: 0 success, 1 a certificate or run failed, 2 bad input, 130 interrupted.

Importing this package loads nothing but :mod:`sys` and :mod:`.startup`: the subcommands (and
numpy, pandas, Pyomo behind them) are imported inside :func:`main`, where a Ctrl-C during those
imports is the same one-line exit 130 as a Ctrl-C during the work.
"""

from __future__ import annotations

import sys

from .startup import start


def build_parser():
    import argparse

    from . import campaign, certify, fly, identify, run, tune
    p = argparse.ArgumentParser(prog="thrust-nmpc", description="Certify NMPC designs (Propositions 1-4), tune "
                                "u-NMPC horizon certificates (Section V) and run the scenarios (Sections VI-VII) "
                                "of Nguyen, Prodan and Lefèvre.")
    sub = p.add_subparsers(dest="command", required=True)
    certify.add_parser(sub)
    tune.add_parser(sub)
    run.add_parser(sub)
    identify.add_parser(sub)
    campaign.add_parser(sub)
    fly.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    return start(build_parser, argv, "thrust-nmpc")


if __name__ == "__main__":
    sys.exit(main())
