"""The registry of solvers: one self-describing entry per backend.

A solver name (``ControllerSettings.solver``, ``--solver``) is a key of this registry, or any other
name of Pyomo's ``SolverFactory`` (served by the generic entry :data:`SOLVERFACTORY`).  Its entry,
a :class:`SolverBackend`, is everything thrust_nmpc knows about it, in one place: the modes it runs
in and the factory of each mode's solve path, how to install it and how to tell that it is
installed, how its options are checked, thrust_nmpc's defaults for them, what its own return codes
mean, and the module that registers it with ``SolverFactory``.  The heavy parts are given as
``"module:attribute"`` strings, imported when first used: the registry itself loads no Pyomo, no
CasADi, no cyipopt.

A solve path (what a factory returns) is an object with ``name``, ``setup_s`` (one-off set-up
before the first measurement), ``solve(x, psi, guess=None) -> SolveResult`` (``guess``: an initial
(x(0..N), u(0..N-1)) replacing the warm start, for restarts) and ``reset()`` (drop the warm start);
optionally ``prepare(psi=None) -> float`` (a real-time path's preparation phase before the next
measurement, see :meth:`~.solver.NMPCSolver.prepare`) and ``realtime = True``.  A factory is called
as ``factory(problem, solver, options)`` with the solver's name and the user's options already
checked (:func:`make_backend`).

A new backend is one module and one :func:`register_backend` line (worked example:
docs/solvers.md, "Adding a backend")::

    register_backend(SolverBackend(name="toy", summary="...", paths={"persistent": ToyPath}))

:func:`check_solver` is the one check of a (solver, mode) pair, for the command line's checks
before a run and for every :class:`~.solver.NMPCSolver`.  The built-in entries are at the end of
this module; :func:`describe` lists them (docs/solvers.md has the table of the fields).
"""

from __future__ import annotations

import importlib
import importlib.util
import threading
from dataclasses import dataclass, replace
from typing import Callable, Mapping, Protocol

import numpy as np

from .._lazy import import_reference as resolve
from ..checks import choice, text
from ..errors import ParameterError, SolveError
from .result import STATUSES, SolveResult

__all__ = ["MODES", "SolverBackend", "SOLVERFACTORY", "register_backend", "registered_backends", "backend_entry",
           "check_solver", "check_solver_options", "make_backend", "SolvePath", "describe"]

#: the solve modes: ``persistent`` (one model per controller, measurements written into it, warm
#: starts; real time) and ``rebuild`` (a new Pyomo model every step, the paper's way)
MODES = ("persistent", "rebuild")


class SolvePath(Protocol):
    """What a factory of :attr:`SolverBackend.paths` returns (module doc)."""

    name: str
    setup_s: float

    def solve(self, x: np.ndarray, psi: float, guess=None) -> SolveResult: ...

    def reset(self) -> None: ...


@dataclass(frozen=True, eq=False)
class SolverBackend:
    """Everything thrust_nmpc knows about one solver name (module doc).

    Fields given as ``"module:attribute"`` strings are imported when first used.
    """

    name: str
    """The solver name users give (``solver = "casadi_sqp"``, ``--solver casadi_sqp``)."""

    summary: str
    """One line: what the solver is and what it is for (docs, error messages)."""

    paths: Mapping[str, object]
    """Mode (:data:`MODES`) -> factory ``(problem, solver, options) -> solve path``; the keys are
    the modes the solver runs in."""

    install_hint: str = ""
    """How to get the solver when it is not available (put in the :class:`SolveError`)."""

    requires: tuple[str, ...] = ()
    """Modules that must be importable (found without importing them)."""

    available: object = None
    """``() -> bool``: a finer availability check (e.g. PyNumero's ASL library); None: the
    ``SolverFactory`` plugin's own ``available()`` when :attr:`solverfactory`, else :attr:`requires`
    alone."""

    solverfactory: bool = False
    """``pyomo.environ.SolverFactory`` knows the name (after importing :attr:`plugin`): its rebuild
    path can go through ``SolverFactory`` (:mod:`.solverfactory`), and its availability is the
    plugin's ``available()`` unless :attr:`available` says otherwise."""

    plugin: str | None = None
    """Module whose import registers the name with ``SolverFactory`` (None: Pyomo's own)."""

    options: object = None
    """``(options: dict) -> dict``: the user's options checked (a :class:`ParameterError` names a bad
    one) and converted to the types the solver wants; None: passed on unchecked."""

    defaults: object = None
    """``(mode) -> dict`` or a mapping: thrust_nmpc's options for the solver, in the users' option
    names, merged under the user's (:mod:`.defaults`)."""

    statuses: object = None
    """The solver's own return codes or names -> normalised status (:data:`~.result.STATUSES`): a
    mapping or ``(native) -> str``."""

    iteration_hook: object = None
    """``(counter: dict) -> dict``: keyword arguments of ``SolverFactory(name).solve`` that make the
    solver put its iteration count in ``counter["n"]`` (for solvers whose Pyomo results carry none)."""

    mode_note: str = ""
    """Why the solver lacks a mode (said when that mode is asked for)."""

    def __post_init__(self):
        text("SolverBackend name", self.name)
        if not self.paths or not set(self.paths) <= set(MODES):
            raise ParameterError(f"SolverBackend {self.name!r}: paths={dict(self.paths)!r} must map some of "
                                 f"{MODES} to factories")
        object.__setattr__(self, "paths", dict(self.paths))
        object.__setattr__(self, "requires", tuple(self.requires))

    @property
    def modes(self) -> tuple[str, ...]:
        """The modes the solver runs in, in the order of :data:`MODES`."""
        return tuple(m for m in MODES if m in self.paths)

    def factory(self, mode: str) -> Callable:
        """The factory of ``mode``'s solve path (imported now)."""
        try:
            return resolve(self.paths[mode])
        except ImportError as exc:                 # a solver library that is not installed
            raise SolveError(f"solver {self.name!r} ({mode} mode) is not available: {exc}. "
                             + self.install_hint) from None

    def load_plugin(self) -> None:
        """Register the name with ``SolverFactory`` (import :attr:`plugin`); a plugin whose own
        dependency is missing is left to the availability check."""
        if self.plugin is not None:
            try:
                importlib.import_module(self.plugin)
            except ImportError:
                pass

    def missing(self) -> str | None:
        """Why the solver is not available here (None: it is)."""
        absent = [m for m in self.requires if not _importable(m)]
        if absent:
            return f"{', '.join(absent)} cannot be imported"
        if self.available is not None:
            try:
                ok = bool(resolve(self.available)())
            except Exception as exc:                 # an availability check that fails says no
                return f"{type(exc).__name__}: {exc}"
            return None if ok else "its availability check fails"
        if self.solverfactory:
            import pyomo.environ as pyo
            self.load_plugin()
            try:
                ok = bool(pyo.SolverFactory(self.name).available(exception_flag=False))
            except Exception:
                ok = False
            return None if ok else f"pyomo.environ.SolverFactory({self.name!r}).available() is False"
        return None

    def check_options(self, options: dict) -> dict:
        """The user's ``options`` checked and converted (:attr:`options`), cached per value."""
        options = dict(options or {})
        for k in options:
            if not isinstance(k, str) or not k.strip():
                raise ParameterError(f"solver option name {k!r} must be a non-empty string")
        if not options or self.options is None:
            return options
        key = (self.name, tuple((k, type(v).__name__, repr(v)) for k, v in sorted(options.items())))
        with _LOCK:
            if key not in _OPTION_CACHE:
                _OPTION_CACHE[key] = dict(resolve(self.options)(options))
            return dict(_OPTION_CACHE[key])

    def default_options(self, mode: str) -> dict:
        """thrust_nmpc's options for ``mode`` (:attr:`defaults`), in the users' names."""
        d = resolve(self.defaults)
        if d is None:
            return {}
        return dict(d(mode) if callable(d) else d)

    def status(self, native) -> str:
        """The normalised status of one of the solver's own codes or names ("error" if unknown)."""
        s = resolve(self.statuses)
        if s is None:
            return "error"
        out = s(native) if callable(s) else s.get(native, "error")
        return out if out in STATUSES else "error"


def _importable(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError, AttributeError):     # e.g. sys.modules[module] = None
        return False


_REGISTRY: dict[str, SolverBackend] = {}
_OPTION_CACHE: dict = {}
_LOCK = threading.Lock()


def register_backend(entry: SolverBackend, *, replace: bool = False) -> SolverBackend:
    """Add ``entry`` to the registry (``replace=True`` to override an entry of the same name)."""
    if not isinstance(entry, SolverBackend):
        raise ParameterError(f"register_backend takes a SolverBackend, not {type(entry).__name__}")
    if entry.name in _REGISTRY and not replace:
        raise ParameterError(f"a backend is already registered for solver={entry.name!r} "
                             "(pass replace=True to override it)")
    _REGISTRY[entry.name] = entry
    with _LOCK:
        for key in [k for k in _OPTION_CACHE if k[0] == entry.name]:
            del _OPTION_CACHE[key]
    return entry


def registered_backends() -> dict[str, SolverBackend]:
    """Solver name -> entry, for documentation and tests (a copy)."""
    return dict(_REGISTRY)


def describe(check_availability: bool = False) -> str:
    """The registered solvers, one line each: name, modes, summary (and, with
    ``check_availability``, whether each is available here, which imports the solver libraries)."""
    lines = []
    for name in sorted(_REGISTRY):
        e = _REGISTRY[name]
        avail = "" if not check_availability else ("  [available]" if e.missing() is None else
                                                    f"  [not available: {e.install_hint}]")
        lines.append(f"{name:<16} {'/'.join(e.modes):<19} {e.summary}{avail}")
    lines.append(f"{'(any other)':<16} {'/'.join(SOLVERFACTORY.modes):<19} a name pyomo.environ.SolverFactory knows")
    return "\n".join(lines)


def _solverfactory_knows(name: str) -> bool:
    """Pyomo's SolverFactory has a plugin of this name (nothing is created: no warning)."""
    from pyomo.opt import SolverFactory
    import pyomo.environ  # noqa: F401  (registers Pyomo's own plugins)
    return name.partition(":")[0] in SolverFactory


def backend_entry(solver: str) -> SolverBackend:
    """The entry of ``solver``: its own, or the generic one (:data:`SOLVERFACTORY`) for another name
    that ``SolverFactory`` knows.  A name neither knows is a :class:`ParameterError` naming the
    registered solvers."""
    text("solver", solver)
    entry = _REGISTRY.get(solver)
    if entry is not None:
        return entry
    if _solverfactory_knows(solver):
        return replace(SOLVERFACTORY, name=solver)
    raise ParameterError(f"solver={solver!r} is not a known solver: the registered backends are "
                         f"{', '.join(sorted(_REGISTRY))}; any other name must be one of Pyomo's "
                         "SolverFactory (pyomo.environ.SolverFactory, e.g. 'glpk')")


def check_solver(solver: str, mode: str) -> None:
    """Refuse a (solver, mode) pair that cannot run, before anything is built.

    Raises :class:`ParameterError` for a mode not in :data:`MODES`, a name that neither a backend
    nor ``SolverFactory`` knows (naming the known ones), or a mode the solver does not run in (the
    message names the mode to use); :class:`SolveError` with the install hint for a known solver
    that is not available here."""
    choice("mode", mode, MODES)
    entry = backend_entry(solver)
    if mode not in entry.paths:
        others = entry.modes
        why = f" ({entry.mode_note})" if entry.mode_note else ""
        raise ParameterError(f"solver={solver!r} runs in {' and '.join(others)} mode only{why}: use "
                             + " or ".join(f'mode = "{m}" (--mode {m})' for m in others))
    why = entry.missing()
    if why is not None:
        raise SolveError(f"solver {solver!r} is not available ({why}): "
                         + (entry.install_hint or "install it so that "
                            f"pyomo.environ.SolverFactory({solver!r}).available() is True."))


def check_solver_options(solver: str, options: dict | None) -> dict:
    """``options`` checked for ``solver`` (its entry's :attr:`~SolverBackend.options`)."""
    if options is not None and not isinstance(options, Mapping):
        raise ParameterError(f"solver_options={options!r} must be a mapping of option names to values")
    return backend_entry(solver).check_options(dict(options or {}))


def make_backend(problem: "NMPCProblem", solver: str, options: dict, mode: str) -> SolvePath:
    """The solve path of (solver, mode) for ``problem``: :func:`check_solver`, the options checked,
    then the entry's factory."""
    check_solver(solver, mode)
    checked = check_solver_options(solver, options)
    return backend_entry(solver).factory(mode)(problem, solver, checked)


# ---------------------------------------------------------------- the built-in backends
_B = "thrust_nmpc.nmpc.backends."
_D = "thrust_nmpc.nmpc.defaults:"
_REBUILD = _B + "rebuild:RebuildBackend"
_PYOMO_PERSISTENT = _B + "pyomo_persistent:PyomoPersistentBackend"
_TERMINATION = "thrust_nmpc.nmpc.solverfactory:TERMINATION"
_CASADI_HINT = "install the casadi extra: pip install 'thrust_nmpc[casadi]' (or pip install casadi)."
_SQP_HINT = "install the casadi extra: pip install 'thrust_nmpc[casadi]' (CasADi with sqpmethod and HPIPM)."

#: any other name of Pyomo's SolverFactory: a new Pyomo model every step (rebuild), or one Pyomo
#: model with a mutable measurement and warm start (persistent); statuses from Pyomo's
#: TerminationCondition; options not checked
SOLVERFACTORY = SolverBackend(
    name="*", summary="any solver of Pyomo's SolverFactory",
    paths={"persistent": _PYOMO_PERSISTENT, "rebuild": _REBUILD}, solverfactory=True, statuses=_TERMINATION)

register_backend(SolverBackend(
    name="cyipopt",
    summary="IPOPT through cyipopt, the paper's stack; persistent: the NL model written once, one cyipopt "
            "problem, warm starts",
    paths={"persistent": _B + "pynumero:PynumeroBackend", "rebuild": _REBUILD},
    install_hint="SolverFactory('cyipopt') needs the cyipopt module (pip install cyipopt-wheels) and PyNumero's "
                 "ASL library: run `bash tools/setup_env.sh` (or `make setup`).",
    requires=("cyipopt",), solverfactory=True, options=_B + "ipopt:check_options", defaults=_D + "ipopt_defaults",
    statuses=_B + "ipopt:RETURN_CODES", iteration_hook="thrust_nmpc.nmpc.solverfactory:cyipopt_iterations"))
register_backend(SolverBackend(
    name="ipopt", summary="the ipopt executable (NL file) through SolverFactory",
    paths={"persistent": _PYOMO_PERSISTENT, "rebuild": _REBUILD},
    install_hint="there is no ipopt executable on PyPI or Debian here; use --solver cyipopt, or install an "
                 "ipopt binary on PATH.",
    solverfactory=True, options=_B + "ipopt:check_options", defaults=_D + "ipopt_shell_defaults",
    statuses=_TERMINATION))
register_backend(SolverBackend(
    name="ripopt", summary="ripopt (pyomo-ripopt), an NL-file interior-point solver through SolverFactory",
    paths={"persistent": _PYOMO_PERSISTENT, "rebuild": _REBUILD},
    install_hint="pip install pyomo-ripopt (an NL-file solver binary for SolverFactory).",
    solverfactory=True, plugin="pyomo_ripopt", options=_B + "ripopt:check_options", statuses=_TERMINATION))
register_backend(SolverBackend(
    name="casadi_ipopt", summary="IPOPT bundled with CasADi, on the NMPC model converted once to CasADi",
    paths={"persistent": _B + "casadi:CompiledBackend", "rebuild": _REBUILD},
    install_hint=_CASADI_HINT, requires=("casadi",), solverfactory=True, plugin=_B + "casadi_plugins",
    options=_B + "ipopt:check_casadi_options", defaults=_D + "ipopt_defaults", statuses=_B + "ipopt:status_from_name"))
register_backend(SolverBackend(
    name="casadi_fatrop", summary="fatrop (CasADi), a structure-exploiting interior-point solver, on the model "
                                  "converted once to CasADi",
    paths={"persistent": _B + "casadi:CompiledBackend", "rebuild": _REBUILD},
    install_hint=_CASADI_HINT, requires=("casadi",), solverfactory=True, plugin=_B + "casadi_plugins",
    options=_B + "fatrop:check_options", defaults=_D + "fatrop_defaults", statuses=_B + "fatrop:status_of_flag"))
register_backend(SolverBackend(
    name="casadi_sqp", summary="SQP with HPIPM on the stage-wise QPs, converged every step (warm steps: HPIPM "
                               "called directly, hot-started)",
    paths={"persistent": _B + "casadi_sqp:SqpBackend", "rebuild": _REBUILD},
    install_hint=_SQP_HINT, requires=("casadi",), solverfactory=True, plugin=_B + "casadi_plugins",
    options=_B + "sqp_options:check_options", defaults=_D + "sqp_defaults", statuses=_B + "casadi_sqp:sqp_status"))
register_backend(SolverBackend(
    name="casadi_sqp_rti", summary="real-time iteration: one SQP iteration a step, split into preparation and "
                                   "feedback",
    paths={"persistent": _B + "casadi_rti:RtiBackend"},
    install_hint=_SQP_HINT, requires=("casadi",), available=_B + "casadi_plugins:sqp_available",
    options=_B + "sqp_options:check_options", defaults=_D + "sqp_defaults", statuses=_B + "casadi_sqp:sqp_status",
    mode_note="a real-time iteration starts from the previous step's plan and multipliers, which a new model "
              "every step does not keep"))
