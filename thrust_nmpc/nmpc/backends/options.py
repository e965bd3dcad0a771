"""The pieces every check of user solver options shares, and :func:`validated_options`.

Solver options are checked before a run: a mistyped or unknown option is a
:class:`~thrust_nmpc.errors.ParameterError` naming it, raised when the solver is built (before the
first measurement), never a traceback or a "solve failed" at k = 0.  Each backend of the registry
says how its options are checked (the ``options`` field of its
:class:`~thrust_nmpc.nmpc.registry.SolverBackend`): by the solver itself where it can be asked
(:mod:`.ipopt`, :mod:`.fatrop`, :mod:`.ripopt`, :mod:`.sqp_options`); a ``SolverFactory`` solver
the registry does not describe is not checked (there is no general way to ask one).  Integers are
range-checked against the C type the solver stores them in (:data:`C_INT`, :data:`INT64`).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import re
import sys
import tempfile

import numpy as np

from ...checks import number
from ...errors import ParameterError

__all__ = ["validated_options", "scalar_option", "captured_stdout", "casadi_probe", "C_INT", "INT64",
           "FATROP_PREFIX"]

#: the range of a C ``int`` (IPOPT's, fatrop's and HPIPM's integer options)
C_INT = (-(2**31), 2**31 - 1)
#: the range of CasADi's ``casadi_int`` (int64: sqpmethod's integer options)
INT64 = (-(2**63), 2**63 - 1)
#: the prefix of fatrop's options in ``solver_options``
FATROP_PREFIX = "fatrop."


def validated_options(solver: str, options: dict | None) -> dict:
    """``options`` checked for ``solver`` and converted to the types it wants: the check of the
    solver's registry entry (:func:`thrust_nmpc.nmpc.registry.check_solver_options`)."""
    from ..registry import check_solver_options
    return check_solver_options(solver, options)


def scalar_option(name: str, value, solver: str):
    """``value`` if it is a string or a real finite number (:func:`~thrust_nmpc.checks.number`; not a
    bool, a list, a complex, ...), as given."""
    if isinstance(value, str):
        return value
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ParameterError(f"solver option {name}={value!r}: {solver} takes a number or a string, "
                             f"not a {type(value).__name__}")
    number(f"solver option {name}", value)
    return value


@contextlib.contextmanager
def captured_stdout():
    """What C code prints on file descriptor 1 inside the block (IPOPT's console journal); a list
    that holds the text after the block.  Without a usable descriptor 1 nothing is captured."""
    text: list[str] = []
    libc = ctypes.CDLL(None)
    try:
        sys.stdout.flush()
    except Exception:       # pragma: no cover - a closed sys.stdout
        pass
    try:
        saved = os.dup(1)
    except OSError:         # pragma: no cover - no descriptor 1
        yield text
        return
    with tempfile.TemporaryFile() as tmp:
        libc.fflush(None)
        os.dup2(tmp.fileno(), 1)
        try:
            yield text
        finally:
            libc.fflush(None)
            os.dup2(saved, 1)
            os.close(saved)
            tmp.seek(0)
            text.append(tmp.read().decode(errors="replace"))


# ---------------------------------------------------------------- a tiny CasADi NLP
def casadi_error(exc: Exception) -> str:
    """The lines of a CasADi error that say what is wrong with an option."""
    lines = [re.sub(r"^\S*casadi/\S+:\d+: ", "", ln.strip()) for ln in str(exc).splitlines() if ln.strip()]
    keep = [ln for ln in lines if any(w in ln.lower() for w in ("option", "mismatch", "assertion"))
            and not ln.startswith("Error ")]
    return " ".join(keep or lines[-1:] or [type(exc).__name__])


def casadi_probe(plugin: str, options: dict, call: bool = False, prefix: str = "") -> None:
    """Create (and with ``call`` evaluate) a tiny CasADi NLP with the ``plugin``'s ``options``
    (``ipopt``, ``fatrop``); raise a ParameterError naming the first option CasADi rejects
    (written ``prefix + NAME`` in the message)."""
    try:
        import casadi as ca
    except ImportError:                      # the availability check says how to get it
        return
    x = ca.SX.sym("x", 2)
    nlp = {"x": x, "f": ca.sumsqr(x - 1), "g": x[0] + x[1]}

    def attempt(opts):
        base = {"print_level": 0, "sb": "yes"} if plugin == "ipopt" else {"print_level": 0}
        extra = {} if plugin == "ipopt" else {"structure_detection": "none", "debug": False}
        with captured_stdout():
            S = ca.nlpsol("probe", plugin, nlp, {plugin: {**base, **opts}, "print_time": False, **extra})
            if call:
                S(x0=[0.0, 0.0], lbg=0.0, ubg=2.0)

    try:
        attempt(options)
        return
    except RuntimeError as exc:
        first = exc
    for name, value in options.items():
        try:
            attempt({name: value})
        except RuntimeError as exc:
            raise ParameterError(f"solver option {prefix}{name}={value!r} is rejected by CasADi's {plugin}: "
                                 f"{casadi_error(exc)}") from None
    raise ParameterError(f"solver options {options!r} are rejected by CasADi's {plugin}: {casadi_error(first)}")
