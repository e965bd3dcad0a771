"""Ctrl-C around a C solver that swallows it.

CasADi's IPOPT interface catches the KeyboardInterrupt that Python's SIGINT handler raises during a
solve and ends the solve as "NonIpopt_Exception_Thrown"; its fatrop interface catches it and goes on
iterating.  Either way the interrupt would be lost (a failed step, or none).  Every compiled solve
therefore runs under :func:`interruptible`, which notes a SIGINT and lets the caller raise
:class:`KeyboardInterrupt` (:func:`raise_if_interrupted`) once the solver returns: Ctrl-C stops the
command on these paths as on the others.
"""

from __future__ import annotations

import contextlib
import signal
import threading

import _signal as _csignal

__all__ = ["interruptible", "raise_if_interrupted"]


class _Interrupt:
    """The flag of one :func:`interruptible` block."""
    __slots__ = ("hit",)

    def __init__(self):
        self.hit = False


# signal's own functions without the module's enum conversions (~7 µs a call, a real-time step
# makes three); the same semantics (CPython's C module behind ``signal``)
_getsignal = getattr(_csignal, "getsignal", signal.getsignal)
_setsignal = getattr(_csignal, "signal", signal.signal)
_SIGINT = int(signal.SIGINT)


@contextlib.contextmanager
def interruptible():
    """Run a C solve so that Ctrl-C is not lost (module doc): yields a flag object whose
    ``hit`` is True when SIGINT arrived; the caller raises KeyboardInterrupt after the solve.  Only
    in the main thread and only over a Python-level SIGINT handler (otherwise nothing changes)."""
    flag = _Interrupt()
    prev = _getsignal(_SIGINT) if threading.current_thread() is threading.main_thread() else None
    if not callable(prev):
        yield flag
        return

    def handler(signum, frame):
        flag.hit = True
        prev(signum, frame)

    _setsignal(_SIGINT, handler)
    try:
        yield flag
    finally:
        _setsignal(_SIGINT, prev)


def raise_if_interrupted(flag) -> None:
    if flag.hit:
        raise KeyboardInterrupt("Ctrl-C during a CasADi solve")
