"""The registry of solve paths, keyed by (mode, solver).

A backend is an object with ``name``, ``setup_s`` (one-off set-up before the first measurement),
``solve(x, psi, guess=None) -> SolveResult`` (``guess``: an initial (x(0..N), u(0..N-1)) replacing
the warm start, for restarts) and ``reset()`` (drop the warm start); optionally ``prepare(psi=None)
-> float`` (a real-time backend's preparation phase before the next measurement, see
:meth:`~.solver.NMPCSolver.prepare`) and ``realtime = True``; a factory makes it from
``(problem, solver, options)``.  :func:`make_backend` looks up (mode, solver), then (mode, "*").
Built in:

=========================  =========================  ==============================================
mode                       solver                     backend
=========================  =========================  ==============================================
``rebuild``                any ``SolverFactory`` name ``rebuild``: a new Pyomo model every solve
``persistent``             ``cyipopt``                ``pynumero-cyipopt``: NL model written once,
                                                      IPOPT through one cyipopt problem, warm start
``persistent``             ``casadi_ipopt``,          ``casadi-compiled``: converted once to CasADi
                           ``casadi_fatrop``
``persistent``             ``casadi_sqp``             ``casadi-sqp``: the same conversion, SQP with
                                                      HPIPM on the stage-wise QPs, converged
``persistent``             ``casadi_sqp_rti``         ``casadi-sqp-rti``: one real-time SQP
                                                      iteration per step (preparation + feedback)
``persistent``             any other name             ``pyomo-persistent``: one Pyomo model, mutable
                                                      measurement, warm start, ``SolverFactory``
=========================  =========================  ==============================================

A new backend is one module and one :func:`register_backend` call.
"""

from __future__ import annotations

import importlib
from typing import Callable, Protocol

import numpy as np

from ..errors import ParameterError, SolveError
from .problem import NMPCProblem
from .result import SolveResult

MODES = ("rebuild", "persistent")


class Backend(Protocol):
    name: str
    setup_s: float

    def solve(self, x: np.ndarray, psi: float, guess=None) -> SolveResult: ...

    def reset(self) -> None: ...


_BACKENDS: dict[tuple[str, str], str | Callable] = {
    ("rebuild", "*"): "thrust_nmpc.nmpc.backends.rebuild:RebuildBackend",
    ("persistent", "*"): "thrust_nmpc.nmpc.backends.pyomo_persistent:PyomoPersistentBackend",
    ("persistent", "cyipopt"): "thrust_nmpc.nmpc.backends.pynumero:PynumeroBackend",
    ("persistent", "casadi_ipopt"): "thrust_nmpc.nmpc.backends.casadi:CompiledBackend",
    ("persistent", "casadi_fatrop"): "thrust_nmpc.nmpc.backends.casadi:CompiledBackend",
    ("persistent", "casadi_sqp"): "thrust_nmpc.nmpc.backends.casadi_sqp:SqpBackend",
    ("persistent", "casadi_sqp_rti"): "thrust_nmpc.nmpc.backends.casadi_sqp:RtiBackend",
}


def register_backend(mode: str, solver: str, factory: str | Callable, *, replace: bool = False) -> None:
    """Register ``factory(problem, solver, options) -> Backend`` for (mode, solver); ``solver="*"``
    is the fallback of the mode; ``factory`` may be a "module:attribute" string (imported on use)."""
    if mode not in MODES:
        raise ParameterError(f"mode={mode!r} is not one of {MODES}")
    key = (mode, solver)
    if key in _BACKENDS and not replace:
        raise ParameterError(f"a backend is already registered for mode={mode!r}, solver={solver!r} "
                             "(pass replace=True to override it)")
    _BACKENDS[key] = factory


def registered_backends() -> dict[tuple[str, str], str]:
    """(mode, solver) -> factory, for documentation and tests."""
    return {k: (v if isinstance(v, str) else f"{v.__module__}:{v.__qualname__}") for k, v in _BACKENDS.items()}


def _factory(mode: str, solver: str) -> Callable:
    if mode not in MODES:
        raise ParameterError(f"mode={mode!r} is not one of {MODES}")
    entry = _BACKENDS.get((mode, solver), _BACKENDS.get((mode, "*")))
    if entry is None:
        raise ParameterError(f"no backend registered for mode={mode!r}, solver={solver!r}")
    if isinstance(entry, str):
        module, attr = entry.split(":")
        try:
            entry = getattr(importlib.import_module(module), attr)
        except ImportError as exc:             # a solver library that is not installed
            from .solverfactory import HINTS
            raise SolveError(f"solver {solver!r} ({mode} mode) is not available: {exc}. "
                             + HINTS.get(solver, "")) from None
    return entry


def make_backend(problem: NMPCProblem, solver: str, options: dict, mode: str) -> Backend:
    """The backend of (mode, solver) for ``problem``."""
    if not isinstance(solver, str) or not solver:
        raise ParameterError(f"solver={solver!r} must be a solver name (e.g. 'cyipopt')")
    if not isinstance(options, dict):
        raise ParameterError(f"solver_options={options!r} must be a mapping of option names to values")
    return _factory(mode, solver)(problem, solver, dict(options))


def check_solver(solver: str, mode: str) -> None:
    """Refuse a solver name before anything is built: :class:`ParameterError` for a name that no
    registered backend of ``mode`` and no ``SolverFactory`` plugin (nor an NL-solver executable on
    PATH) knows; :class:`SolveError` with the install hint for a known but unavailable one.

    Placeholder, replaced by the registry entries (each backend then says which names it takes and
    how to install them); only the signature and the two error kinds are the contract."""
    import shutil

    if mode not in MODES:
        raise ParameterError(f"mode={mode!r} is not one of {MODES}")
    if not isinstance(solver, str) or not solver.strip():
        raise ParameterError(f"solver={solver!r} must be a solver name (e.g. 'cyipopt')")
    from .solverfactory import HINTS, PLUGINS
    entry = _BACKENDS.get((mode, solver))
    if isinstance(entry, str):                     # a backend of its own: its module must import
        _factory(mode, solver)
        return
    if entry is not None:
        return
    plugin = PLUGINS.get(solver)
    if plugin is not None:
        try:
            importlib.import_module(plugin)
        except ImportError:
            raise SolveError(f"solver {solver!r} ({mode} mode) is not available: " + HINTS.get(solver, "")) from None
    from pyomo.opt.base.solvers import SolverFactory
    if solver not in SolverFactory._cls and shutil.which(solver) is None:
        own = sorted({s for m, s in _BACKENDS if m == mode and s != "*"})
        other = [m for m, s in _BACKENDS if s == solver and m != mode]
        if other:
            raise ParameterError(f"solver={solver!r} runs in {other[0]} mode only (--mode {other[0]}, "
                                 f"mode = \"{other[0]}\" in [settings]), not in {mode} mode")
        raise ParameterError(f"solver={solver!r} is unknown: neither a backend of {mode} mode ({', '.join(own) or 'none'}) "
                             "nor a name of Pyomo's SolverFactory (e.g. cyipopt, ipopt) nor an NL-solver executable on PATH")
    if solver in SolverFactory._cls:
        opt = SolverFactory(solver)
        try:
            ok = bool(opt.available(exception_flag=False))
        except Exception:
            ok = False
        if not ok:
            hint = HINTS.get(solver, "install it so that pyomo.environ.SolverFactory(name).available() is True.")
            raise SolveError(f"solver {solver!r} is not available: {hint}")
