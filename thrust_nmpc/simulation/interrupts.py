"""Ctrl-C that is never lost.

Python raises KeyboardInterrupt wherever the main thread is when SIGINT arrives.  Two places drop
it: a weakref callback or ``__del__`` (Pyomo's model building runs many; the interrupt is printed as
"Exception ignored in ..." and the program goes on), and the compiled CasADi solvers, which catch
it (:mod:`thrust_nmpc.nmpc.backends.casadi`).  While a command runs, :func:`watching` installs a
SIGINT handler that raises KeyboardInterrupt as Python's does *and* records the request; long loops
call :func:`check` at safe points (every closed-loop step), which raises KeyboardInterrupt when a
request was recorded but its exception was lost (and keeps Python from printing the lost one's
traceback: the request is handled at the next safe point).  Whoever handles a KeyboardInterrupt calls
:func:`clear` (the closed loop does, when it turns it into
:class:`~thrust_nmpc.errors.RunInterrupted`), so that one Ctrl-C raises once.

Outside :func:`watching` (a user's own program) nothing changes: :func:`check` only sees requests
recorded by the handler.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading

_pending = False


def _handler(signum, frame):
    global _pending
    _pending = True
    raise KeyboardInterrupt


@contextlib.contextmanager
def watching():
    """Record Ctrl-C while the block runs (main thread, over Python's default SIGINT handler;
    otherwise the block runs unchanged)."""
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield
        return
    prev = signal.signal(signal.SIGINT, _handler)
    prev_hook = sys.unraisablehook
    sys.unraisablehook = _unraisable(prev_hook)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, prev)
        sys.unraisablehook = prev_hook
        clear()


def _unraisable(prev_hook):
    """An unraisable-exception hook that keeps quiet about a recorded Ctrl-C lost in a ``__del__``
    or weakref callback (Python would print "Exception ignored in ..." with its traceback):
    :func:`check` raises it at the next safe point.  Everything else goes to ``prev_hook``."""
    def hook(unraisable):
        if isinstance(unraisable.exc_value, KeyboardInterrupt) and _pending:
            return
        prev_hook(unraisable)
    return hook


def requested() -> bool:
    """A Ctrl-C was recorded and not yet handled."""
    return _pending


def check() -> None:
    """Raise KeyboardInterrupt when a recorded Ctrl-C was not handled (its exception was lost)."""
    global _pending
    if _pending:
        _pending = False
        raise KeyboardInterrupt("Ctrl-C")


def clear() -> None:
    """The recorded Ctrl-C has been handled."""
    global _pending
    _pending = False
