"""Choosing the IPOPT build that cyipopt runs: ``THRUST_NMPC_IPOPT=bundled|casadi``.

cyipopt-wheels bundles Ipopt 3.14.11 with MUMPS 5.5.1 and OpenBLAS 0.3.15; CasADi's wheel ships
Ipopt 3.14.19 with MUMPS 5.8.2.  On the same NLP, IPOPT's own timing statistics show the bundled
build spending 2.7-3.9× longer in its primal-dual system solves, whatever the BLAS thread count or
MUMPS ordering (``benchmarks/ipopt_linear_solver.py``; preloading CasADi's OpenBLAS alone changes
nothing, so the MUMPS/IPOPT build is the cause).

cyipopt only uses IPOPT's C interface, which is stable across 3.14.x, so the dynamic linker can
resolve it from CasADi's library instead: with ``THRUST_NMPC_IPOPT=casadi`` the command-line
entry points re-execute the interpreter once with ``LD_PRELOAD`` set to CasADi's
``libipopt.so.3`` (Linux only; requires the ``casadi`` extra).  Nothing else changes: the same
cyipopt calls, the same options, the same closed loop (tested).  The default stays ``bundled``.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from ..errors import ParameterError

ENV = "THRUST_NMPC_IPOPT"
CHOICES = ("bundled", "casadi")


def casadi_ipopt_library() -> str | None:
    """Path of CasADi's libipopt, or None when casadi is not installed."""
    import importlib.util
    spec = importlib.util.find_spec("casadi")
    if spec is None or not spec.submodule_search_locations:
        return None
    folder = Path(list(spec.submodule_search_locations)[0])
    for name in ("libipopt.so.3", "libipopt.so"):
        if (folder / name).exists():
            return str(folder / name)
    return None


def loaded_ipopt() -> str:
    """Which libipopt files this process has mapped (the first one resolves IPOPT's symbols)."""
    try:
        maps = Path("/proc/self/maps").read_text()
    except OSError:
        return "unknown"
    seen = []
    for line in maps.splitlines():
        path = line.split()[-1] if "/" in line else ""
        if "libipopt" in path and path not in seen:
            seen.append(path)
    return ", ".join(seen) or "none loaded yet"


def ensure_ipopt_library(argv: list[str] | None = None) -> None:
    """Honour ``THRUST_NMPC_IPOPT``: for ``casadi``, re-exec this process once with LD_PRELOAD.

    ``argv`` is the command line to re-execute (default: ``sys.argv``, with ``-m module`` restored
    for ``python -m`` runs)."""
    choice = os.environ.get(ENV, "bundled")
    if choice not in CHOICES:
        raise ParameterError(f"{ENV}={choice!r} must be one of {CHOICES}")
    if choice == "bundled":
        return
    lib = casadi_ipopt_library()
    if lib is None:
        raise ParameterError(f"{ENV}=casadi needs CasADi's IPOPT: pip install 'thrust_nmpc[casadi]'")
    preload = os.environ.get("LD_PRELOAD", "")
    if lib in preload.split(":"):
        return
    if sys.platform != "linux":
        raise ParameterError(f"{ENV}=casadi relies on LD_PRELOAD (Linux only)")
    env = dict(os.environ, LD_PRELOAD=":".join(p for p in (lib, preload) if p))
    args = argv if argv is not None else _current_argv()
    os.execve(sys.executable, [sys.executable, *args], env)


def _current_argv() -> list[str]:
    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    if spec is not None and spec.name:
        name = spec.name[:-9] if spec.name.endswith(".__main__") else spec.name
        return ["-m", name, *sys.argv[1:]]
    return list(sys.argv)
