"""Solver options checked before a run: a mistyped or unknown option is a
:class:`~thrust_nmpc.errors.ParameterError` naming it, raised when the backend is built (before the
first measurement), never a traceback or a "solve failed" at k = 0.

:func:`validated_options` checks the user's options (not thrust_nmpc's defaults, :mod:`..defaults`)
for the solver that will receive them, and returns them as that solver wants their types:

* **IPOPT** (``cyipopt``, ``ipopt``, ``casadi_ipopt``): every option is set on a throwaway
  ``cyipopt.Problem`` (one variable, no constraint), so that IPOPT itself checks the name, the type
  and the range or the list of valid settings; its own words (printed on its console, captured
  here) are put in the message.  A whole number given to a real-valued option (``tol=1``) is passed
  as a float, a whole-valued float given to an integer option (``max_iter=1e3``) as an int.  For
  ``casadi_ipopt`` the options are also given to a tiny CasADi NLP (CasADi's IPOPT build checks
  them when the solver is created).
* **fatrop** (``casadi_fatrop``): options are written ``fatrop.NAME``; each is tried on a tiny
  CasADi fatrop problem, because CasADi checks fatrop's option names and types only when the solver
  is called.  fatrop does not check ranges (``fatrop.tol=-1`` makes every solve fail, reported as
  such).
* **ripopt**: names and types against the option list that ``ripopt --help`` prints (ripopt
  itself ignores an unknown option with a warning and goes on).
* any other ``SolverFactory`` solver: not checked (there is no general way to ask one).

An option that is meant for another solver — ``fatrop.NAME`` given to an IPOPT solver, a name
without the ``fatrop.`` prefix given to fatrop — is an error too: it would otherwise be silently
ignored.  Results are cached per (solver, options), so a check costs a dictionary look-up after the
first time.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import re
import subprocess
import sys
import tempfile
import threading

from ...errors import ParameterError

IPOPT_SOLVERS = ("cyipopt", "ipopt", "casadi_ipopt")
FATROP_PREFIX = "fatrop."
_CACHE: dict = {}
_LOCK = threading.Lock()


def validated_options(solver: str, options: dict | None) -> dict:
    """``options`` checked for ``solver`` and converted to the types it wants (module doc)."""
    options = dict(options or {})
    for k in options:
        if not isinstance(k, str) or not k.strip():
            raise ParameterError(f"solver option name {k!r} must be a non-empty string")
    if not options:
        return {}
    try:
        key = (solver, tuple((k, type(v).__name__, repr(v)) for k, v in sorted(options.items())))
        hash(key)
    except TypeError:                         # pragma: no cover - repr is always hashable
        key = None
    with _LOCK:
        if key is not None and key in _CACHE:
            return dict(_CACHE[key])
        if solver in IPOPT_SOLVERS:
            out = _check_ipopt(solver, options)
        elif solver == "casadi_fatrop":
            out = _check_fatrop(options)
        elif solver == "ripopt":
            out = _check_ripopt(options)
        else:
            out = options
        if key is not None:
            _CACHE[key] = dict(out)
    return dict(out)


def _scalar(name: str, value, solver: str):
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise ParameterError(f"solver option {name}={value!r}: {solver} takes a number or a string, "
                             f"not a {type(value).__name__}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ParameterError(f"solver option {name}={value!r} must be finite")
    return value


# ---------------------------------------------------------------- IPOPT
@contextlib.contextmanager
def _captured_stdout():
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


class _Tiny:
    """min x² (the throwaway problem options are set on)."""

    def objective(self, x):
        return float(x[0] ** 2)

    def gradient(self, x):
        return 2 * x


def _ipopt_words(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return ("; ".join(lines))[:500]


def _check_ipopt(solver: str, options: dict) -> dict:
    try:
        import cyipopt
    except ImportError:                      # pragma: no cover - the availability check says how to get it
        return options

    out = {}
    for name, value in options.items():
        if name.startswith(FATROP_PREFIX):
            raise ParameterError(f"solver option {name!r} is a fatrop option ({FATROP_PREFIX}NAME), but the solver "
                                 f"is {solver!r} (IPOPT): give IPOPT's option name, or --solver casadi_fatrop")
        value = _scalar(name, value, solver)
        candidates = [value]
        if isinstance(value, int):
            candidates.append(float(value))               # tol=1: a Number option given a whole number
        elif isinstance(value, float) and value.is_integer():
            candidates.append(int(value))                 # max_iter=1e3
        words = ""
        for cand in candidates:
            prob = cyipopt.Problem(n=1, m=0, problem_obj=_Tiny(), lb=[-1e20], ub=[1e20], cl=[], cu=[])
            try:
                with _captured_stdout() as text:
                    prob.add_option(name, cand)
            except TypeError:
                words = _ipopt_words(text[0] if text else "") or words
                continue
            out[name] = cand
            break
        else:
            raise ParameterError(f"solver option {name}={value!r} is rejected by IPOPT"
                                 + (f": {words}" if words else ""))
    if solver == "casadi_ipopt":
        _casadi_probe("ipopt", out)
    return out


# ---------------------------------------------------------------- CasADi (casadi_ipopt, fatrop)
def _casadi_error(exc: Exception) -> str:
    lines = [re.sub(r"^\S*casadi/\S+:\d+: ", "", ln.strip()) for ln in str(exc).splitlines() if ln.strip()]
    keep = [ln for ln in lines if any(w in ln.lower() for w in ("option", "mismatch", "assertion"))
            and not ln.startswith("Error ")]
    return " ".join(keep or lines[-1:] or [type(exc).__name__])


def _casadi_probe(plugin: str, options: dict, call: bool = False) -> None:
    """Create (and for fatrop call) a tiny CasADi NLP with ``options``; raise a ParameterError
    naming the first option CasADi rejects."""
    try:
        import casadi as ca
    except ImportError:                      # the availability check says how to get it
        return
    x = ca.SX.sym("x", 2)
    nlp = {"x": x, "f": ca.sumsqr(x - 1), "g": x[0] + x[1]}

    def attempt(opts):
        base = {"print_level": 0, "sb": "yes"} if plugin == "ipopt" else {"print_level": 0}
        extra = {} if plugin == "ipopt" else {"structure_detection": "none", "debug": False}
        with _captured_stdout():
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
            shown = name if plugin == "ipopt" else FATROP_PREFIX + name
            raise ParameterError(f"solver option {shown}={value!r} is rejected by CasADi's {plugin}: "
                                 f"{_casadi_error(exc)}") from None
    raise ParameterError(f"solver options {options!r} are rejected by CasADi's {plugin}: {_casadi_error(first)}")


def _check_fatrop(options: dict) -> dict:
    plain = {}
    for name, value in options.items():
        if not name.startswith(FATROP_PREFIX) or len(name) == len(FATROP_PREFIX):
            raise ParameterError(f"solver option {name!r} is not a fatrop option: with casadi_fatrop, options are "
                                 f"written {FATROP_PREFIX}NAME (e.g. {FATROP_PREFIX}tol=1e-10)")
        plain[name[len(FATROP_PREFIX):]] = _scalar(name, value, "fatrop")
    for name, value in plain.items():
        if isinstance(value, float) and not value.is_integer():
            try:                                   # does fatrop want an integer here?
                _casadi_probe("fatrop", {name: "?"}, call=True)
            except ParameterError as exc:
                if "is_int()" in str(exc):
                    raise ParameterError(f"solver option {FATROP_PREFIX}{name}={value!r} must be an integer") from None
    _casadi_probe("fatrop", plain, call=True)
    return {FATROP_PREFIX + k: v for k, v in plain.items()}


# ---------------------------------------------------------------- ripopt
_RIPOPT_TYPES: dict | None = None
_BOOLS = {"yes", "no", "true", "false", "on", "off", "1", "0"}


def _ripopt_types() -> dict:
    """Option name -> type (float, int, str, bool), read from ``ripopt --help``."""
    global _RIPOPT_TYPES
    if _RIPOPT_TYPES is None:
        try:
            import pyomo_ripopt  # noqa: F401  (registers ripopt with SolverFactory)
            import pyomo.environ as pyo
            exe = pyo.SolverFactory("ripopt").executable()
            text = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=30).stdout
        except Exception:                    # not installed: get_solver says so
            text = ""
        _RIPOPT_TYPES = dict(re.findall(r"^\s+(\w+)=<(float|int|str|bool)>", text, flags=re.M))
    return _RIPOPT_TYPES


def _check_ripopt(options: dict) -> dict:
    types = _ripopt_types()
    if not types:                                  # pragma: no cover - a ripopt without --help
        return options
    out = {}
    for name, value in options.items():
        if name not in types:
            close = [n for n in types if n.startswith(name[:4])][:6]
            raise ParameterError(f"solver option {name!r} is not a ripopt option"
                                 + (f" (similar: {', '.join(close)})" if close else "") + "; see `ripopt --help`")
        t = types[name]
        if t == "bool":
            if isinstance(value, bool):
                value = "yes" if value else "no"
            if str(value).lower() not in _BOOLS:
                raise ParameterError(f"solver option {name}={value!r} must be yes or no")
            out[name] = value
            continue
        value = _scalar(name, value, "ripopt")
        if t == "int" and isinstance(value, float) and value.is_integer():
            value = int(value)
        if t == "float" and isinstance(value, (int, float)):
            out[name] = value
        elif t == "int" and isinstance(value, int):
            out[name] = value
        elif t == "str" and isinstance(value, str):
            out[name] = value
        else:
            want = {"float": "a number", "int": "an integer", "str": "a string"}[t]
            raise ParameterError(f"solver option {name}={value!r} must be {want} (ripopt)")
    return out
