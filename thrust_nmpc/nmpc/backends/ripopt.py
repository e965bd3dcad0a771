"""What thrust_nmpc knows about ripopt (``pyomo-ripopt``, an NL-file solver for ``SolverFactory``):
the check of user options against the option list that ``ripopt --help`` prints (ripopt itself
ignores an unknown option with a warning and goes on)."""

from __future__ import annotations

import re
import subprocess

from ...errors import ParameterError
from .options import scalar_option

__all__ = ["check_options"]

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


def check_options(options: dict) -> dict:
    """``options`` checked against the names and types of ``ripopt --help``."""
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
        value = scalar_option(name, value, "ripopt")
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
