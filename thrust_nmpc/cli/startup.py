"""Starting a command so that Ctrl-C at any moment is one line and exit code 130: the entry points
import nothing but this module and :mod:`sys` before :func:`start`, which imports the command's
modules (numpy, pandas, Pyomo behind them) inside its guard, parses the arguments and runs the
command under :func:`thrust_nmpc.cli.common.guarded`."""

from __future__ import annotations

import sys
from typing import Callable

EXIT_INTERRUPTED = 130


def interrupted_at_start(prog: str) -> int:
    """The message and exit code of a Ctrl-C before the command started its work."""
    print(f"{prog}: interrupted before the command started; nothing was computed", file=sys.stderr)
    return EXIT_INTERRUPTED


def start(build_parser: Callable, argv: list[str] | None, prog: str, func: Callable | None = None) -> int:
    """Build the parser, parse ``argv`` and run the command (``func``, or the parser's ``func``
    default), every step under a Ctrl-C guard; argparse's own exits (``--help``, exit 2 on a bad
    argument) pass through as SystemExit."""
    try:
        from .common import guarded
        args = build_parser().parse_args(argv)
    except KeyboardInterrupt:              # Ctrl-C while importing the command's modules or parsing
        return interrupted_at_start(prog)
    return guarded(func or args.func, args, argv, prog)
