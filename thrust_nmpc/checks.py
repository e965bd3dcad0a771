"""One place for the checks every layer makes of a value it is given: "an integer", "a finite
number in a range", "true or false", "one of", "a real finite vector of a shape", "a seed", "a
request that fits in memory".  The library (settings, designs, plants, controllers), the TOML
readers and the command line's argparse types all call these, so that a value is accepted or
refused in the same words wherever it enters.

Every check returns the value in its canonical type (``int``, ``float``, ``bool``, a float
``ndarray``) or raises :class:`~thrust_nmpc.errors.ParameterError` whose message names the
parameter, the value and the condition it broke.  What counts:

* **integers** are ``int`` or ``numpy.integer`` — never ``bool`` (``True`` is not 1 here), never a
  float, even a whole one (a TOML ``steps = 60.0`` is refused; the command line's
  :func:`cli_type` reads text, where ``1e11`` is not an integer either);
* **numbers** are ``int``, ``float`` or their numpy kinds — never ``bool``, ``complex`` or ``str``;
  finite unless ``finite=False``;
* **vectors** are real: a complex array (whose imaginary part would be dropped), a boolean array,
  strings or ragged lists are refused;
* **sizes**: :func:`memory_request` refuses a request whose arrays would not fit in the memory this
  process may use (``ulimit -v`` and the machine's available memory), naming the bytes it would
  need, so that a huge grid fails fast with exit 2 instead of being killed by the kernel.
"""

from __future__ import annotations

import argparse
import math
import os
import resource
from typing import Callable, Iterable

import numpy as np

from .errors import ParameterError

__all__ = ["integer", "number", "flag", "choice", "text", "vector", "seed", "memory_request",
           "usable_memory", "format_bytes", "cli_type", "SEED_MAX"]

#: the largest seed accepted (numpy's generators take any int >= 0; 2**63 - 1 keeps seeds portable
#: to the int64 columns of Parquet and pandas)
SEED_MAX = 2**63 - 1


def _bounds_text(low, high, low_open: bool, high_open: bool) -> str:
    parts = []
    if low is not None:
        parts.append(f"{'>' if low_open else '>='} {low:g}" if isinstance(low, float) else
                     f"{'>' if low_open else '>='} {low}")
    if high is not None:
        parts.append(f"{'<' if high_open else '<='} {high:g}" if isinstance(high, float) else
                     f"{'<' if high_open else '<='} {high}")
    return " and ".join(parts)


def _in_range(name: str, v, what: str, low, high, low_open: bool, high_open: bool):
    bad = ((low is not None and (v <= low if low_open else v < low))
           or (high is not None and (v >= high if high_open else v > high)))
    if bad:
        raise ParameterError(f"{name}={v!r} must be {what} {_bounds_text(low, high, low_open, high_open)}")
    return v


def integer(name: str, value, *, low: int | None = None, high: int | None = None) -> int:
    """``value`` as an ``int`` in [low, high] (either bound optional); bool and floats are refused."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ParameterError(f"{name}={value!r} must be an integer"
                             + (f" {_bounds_text(low, high, False, False)}" if low is not None or high is not None else ""))
    return _in_range(name, int(value), "an integer", low, high, False, False)


def number(name: str, value, *, low: float | None = None, high: float | None = None, low_open: bool = False,
           high_open: bool = False, finite: bool = True) -> float:
    """``value`` as a ``float`` in the range given (``low_open``: strictly above ``low``); bool,
    complex and strings are refused; NaN always, ±inf unless ``finite=False``."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    if not ok:
        raise ParameterError(f"{name}={value!r} must be a real number"
                             + (f" {_bounds_text(low, high, low_open, high_open)}" if low is not None or high is not None else ""))
    try:
        v = float(value)
    except OverflowError:                      # an int too large for a float
        raise ParameterError(f"{name}={value!r} is too large to be a number here") from None
    if math.isnan(v) or (finite and math.isinf(v)):
        raise ParameterError(f"{name}={value!r} must be a finite number")
    return _in_range(name, v, "a number", low, high, low_open, high_open)


def flag(name: str, value) -> bool:
    """``value`` as a ``bool``; only ``True``/``False`` (TOML ``true``/``false``) count."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ParameterError(f"{name}={value!r} must be true or false")


def choice(name: str, value, options: Iterable) -> str:
    """``value`` if it is one of ``options`` (compared as given; a non-string is refused)."""
    options = tuple(options)
    if isinstance(value, str) and value in options:
        return value
    raise ParameterError(f"{name}={value!r} is not one of {options}")


def text(name: str, value, *, empty: bool = False) -> str:
    """``value`` as a string (non-empty unless ``empty``; surrounding blanks do not count)."""
    if not isinstance(value, str) or (not empty and not value.strip()):
        raise ParameterError(f"{name}={value!r} must be a {'' if empty else 'non-empty '}string")
    return value


def vector(name: str, value, shape: tuple[int, ...] | None = None, *, finite: bool = True) -> np.ndarray:
    """``value`` as a real float array (of ``shape`` when given): complex, boolean, string and object
    arrays are refused (a complex state's imaginary part would otherwise be dropped silently)."""
    if isinstance(value, (str, bytes, bool, np.bool_)):
        raise ParameterError(f"{name}={value!r} must be real numbers, not {type(value).__name__}")
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}={value!r} is not an array of numbers") from None
    if raw.dtype.kind not in "iuf":
        kinds = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "strings", "O": "objects or a ragged list"}
        raise ParameterError(f"{name}={value!r} must be real numbers, not {kinds.get(raw.dtype.kind, raw.dtype)}")
    arr = raw.astype(float)
    if shape is not None and arr.shape != tuple(shape):
        raise ParameterError(f"{name} has shape {arr.shape}, expected {tuple(shape)}")
    if finite and not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name}={arr.tolist()} has non-finite entries (nan or inf)")
    return arr


def seed(name: str, value) -> int:
    """A random seed: an integer in [0, 2**63 − 1]."""
    return integer(name, value, low=0, high=SEED_MAX)


# ---------------------------------------------------------------------------- sizes
def usable_memory() -> int:
    """Bytes this process may still allocate: the smaller of the address-space limit
    (``ulimit -v``, minus what is mapped now) and the machine's available memory
    (``MemAvailable`` of /proc/meminfo; the physical pages where that is unknown)."""
    limits = []
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft not in (resource.RLIM_INFINITY, -1):
        used = 0
        try:
            with open("/proc/self/statm") as f:
                used = int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
        except (OSError, ValueError, IndexError):
            pass
        limits.append(max(0, soft - used))
    avail = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = None
    if avail is not None:
        limits.append(avail)
    return min(limits) if limits else 2**62


def format_bytes(n: float) -> str:
    """``n`` bytes in B, KiB, ..., TiB, EiB (3 significant digits)."""
    n = float(n)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.3g} PiB"                      # pragma: no cover


def memory_request(name: str, count, bytes_each: float, *, share: float = 0.5,
                   what: str = "items") -> int:
    """Refuse a request of ``count`` items of ``bytes_each`` bytes when it would need more than
    ``share`` of :func:`usable_memory`; the message names the request, the bytes it needs and the
    bytes available.  Returns ``count`` as an int (``count`` may be a Python int of any size)."""
    n = integer(name, count, low=0)
    need = n * float(bytes_each)
    avail = usable_memory()
    if need > share * avail:
        raise ParameterError(f"{name}: {n:,} {what} would need about {format_bytes(need)} of memory; "
                             f"this process may use {format_bytes(avail)} (at most {share:.0%} of it is allowed "
                             "for one request): ask for fewer")
    return n


# ---------------------------------------------------------------------------- the command line
def _parse_text(kind: Callable, text_value: str):
    if kind is integer or kind is seed or kind is memory_request:
        try:
            return int(text_value.strip().replace("_", ""), 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text_value!r} is not an integer") from None
    if kind is number:
        try:
            v = float(text_value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text_value!r} is not a number") from None
        return v
    return text_value


def cli_type(check: Callable, name: str | None = None, **bounds) -> Callable[[str], object]:
    """An argparse ``type=`` from a check: parses the text (integers in base 10: ``1e11`` is not an
    integer) and runs ``check(name, value, **bounds)``; a :class:`ParameterError` becomes argparse's
    error (exit code 2, the message naming the value and the condition)."""

    def parse(text_value: str):
        value = _parse_text(check, text_value)
        try:
            return check(name or "value", value, **bounds)
        except ParameterError as exc:
            msg = str(exc)
            if name is None and msg.startswith("value="):
                msg = msg[len("value="):]
            raise argparse.ArgumentTypeError(msg) from None

    parse.__name__ = getattr(check, "__name__", "value")     # argparse names the type in its message
    return parse
