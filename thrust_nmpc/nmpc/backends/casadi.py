"""A compiled backend: the Pyomo model converted once into a CasADi NLP, solved by IPOPT bundled
with CasADi (``casadi_ipopt``) or by fatrop (``casadi_fatrop``, which needs the stage-wise structure
of the NMPC formulations).

Two ways in:

* :class:`CompiledBackend`, registered for ``(mode="persistent", solver="casadi_ipopt" |
  "casadi_fatrop")``: the model is built and converted once, each solve writes the measurement
  (x_k, ψ) into the NLP parameter vector directly (nothing is read from Pyomo on the hot path) and
  starts from the shifted previous plan and multipliers (:mod:`..warmstart`);
* the ``SolverFactory`` plugins ``casadi_ipopt`` and ``casadi_fatrop`` (registered when this module
  is imported, which :mod:`thrust_nmpc.nmpc` does): ``SolverFactory("casadi_ipopt").solve(model)``
  converts the model (a small cache keeps the last two conversions, so that memory stays bounded
  when every solve brings a new model, as in rebuild mode), starts from the model's current
  variable values, and returns Pyomo results that carry the solution, so that both
  ``load_solutions=True`` and ``solve(load_solutions=False)`` + ``model.solutions.load_from(res)``
  work as for Pyomo's own solvers.

Install with ``pip install thrust_nmpc[casadi]`` (or ``pip install casadi``); casadi itself is
imported only when a model is converted.  Options are checked when the backend or the plugin's
conversion is built (:mod:`.options`).

**Ctrl-C.**  CasADi's IPOPT interface catches the KeyboardInterrupt that Python's SIGINT handler
raises during a solve and ends the solve as "NonIpopt_Exception_Thrown"; its fatrop interface
catches it and goes on iterating.  Either way the interrupt would be lost (a failed step, or none).
Each solve here therefore runs under :func:`_interruptible`, which notes a SIGINT and raises
KeyboardInterrupt once CasADi returns: Ctrl-C stops the command on these paths as on the others.

The expression conversion walks the Pyomo expression tree (the same idea as the Pyomo-to-CasADi
visitor of ``pyomo.dae.simulator``): variables and mutable parameters become SX symbols, unary
functions map to their CasADi counterparts, every other node applies its own operation.
"""

from __future__ import annotations

import contextlib
import importlib.util
import signal
import threading
import time
from collections import OrderedDict

import numpy as np
import pyomo.environ as pyo
from pyomo.core.base.label import NumericLabeler
from pyomo.core.base.symbol_map import SymbolMap
from pyomo.core.expr.numvalue import native_numeric_types
from pyomo.core.expr.visitor import ExpressionValueVisitor
from pyomo.opt import Solution, SolverFactory, SolverResults, SolverStatus, TerminationCondition

from ..defaults import FATROP, ipopt_options
from ..problem import NMPCProblem
from ..pyomo_model import build_model
from ..result import SUCCESS, SolveResult, fatrop_status, status_from_name
from ..warmstart import cold_start, shift_plan, shift_sequence
from .options import validated_options

_CASADI = importlib.util.find_spec("casadi") is not None
ca = None


def _casadi():
    """Import casadi on first use (optional dependency)."""
    global ca
    if ca is None:
        if not _CASADI:
            raise ImportError("casadi is not installed: pip install 'thrust_nmpc[casadi]'")
        import casadi
        ca = casadi
    return ca


@contextlib.contextmanager
def _interruptible():
    """Run a CasADi solve so that Ctrl-C is not lost (module doc): yields a flag object whose
    ``hit`` is True when SIGINT arrived; the caller raises KeyboardInterrupt after the solve.  Only
    in the main thread and only over a Python-level SIGINT handler (otherwise nothing changes)."""
    flag = type("Interrupt", (), {"hit": False})()
    prev = signal.getsignal(signal.SIGINT) if threading.current_thread() is threading.main_thread() else None
    if not callable(prev):
        yield flag
        return

    def handler(signum, frame):
        flag.hit = True
        prev(signum, frame)

    signal.signal(signal.SIGINT, handler)
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, prev)


def _raise_if_interrupted(flag) -> None:
    if flag.hit:
        raise KeyboardInterrupt("Ctrl-C during a CasADi solve")


class _ToCasadi(ExpressionValueVisitor):
    def __init__(self, symbols: dict, params: dict):
        self.symbols, self.params = symbols, params

    def visit(self, node, values):
        from pyomo.core.expr.numeric_expr import AbsExpression, UnaryFunctionExpression
        if isinstance(node, AbsExpression):
            return ca.fabs(values[0])
        if isinstance(node, UnaryFunctionExpression):
            return getattr(ca, node.getname())(values[0])
        return node._apply_operation(values)

    def visiting_potential_leaf(self, node):
        if node.__class__ in native_numeric_types:
            return True, node
        if node.is_expression_type():
            return False, None
        if node.is_variable_type():
            return True, self.symbols[id(node)]
        if node.is_parameter_type() and node.parent_component().mutable:
            k = id(node)
            if k not in self.params:
                self.params[k] = (node, ca.SX.sym(f"p{len(self.params)}"))
            return True, self.params[k][1]
        return True, pyo.value(node)


def solver_options(plugin: str, options: dict, warm: bool) -> dict:
    """nlpsol options: IPOPT's (:mod:`..defaults`) or fatrop's (user options named ``fatrop.NAME``)."""
    opts = {"print_time": False}
    if plugin == "ipopt":
        opts["ipopt"] = ipopt_options(warm, {k: v for k, v in options.items() if not k.startswith("fatrop.")})
    else:
        opts["fatrop"] = {**FATROP, **{k[7:]: v for k, v in options.items() if k.startswith("fatrop.")}}
    return opts


class _Compiled:
    """The CasADi NLP of one Pyomo model.

    For thrust_nmpc's NMPC models (``staged``), variables are ordered stage-wise
    [x(0), u(0), x(1), u(1), ..., x(N)] and constraints [initial, dynamics(0) (+ state constraints
    of x(1)), ..., dynamics(N-1) (+ those of x(N)), terminal], the structure fatrop detects."""

    def __init__(self, model, plugin: str, options: dict, warm: bool = False):
        _casadi()
        t0 = time.perf_counter()
        self.model = model
        staged = all(hasattr(model, c) for c in ("x", "u", "Iu", "J", "L", "initial", "dynamics"))
        if staged:
            N, nx, nu = len(model.Iu), len(model.J), len(model.L)
            order = []
            for i in range(N + 1):
                order += [model.x[i, j] for j in range(nx)]
                if i < N:
                    order += [model.u[i, l] for l in range(nu)]
        else:
            if plugin == "fatrop":
                raise ValueError("casadi_fatrop needs a thrust_nmpc NMPC model (stage-wise x, u)")
            order = list(model.component_data_objects(pyo.Var, active=True, descend_into=True))
        self.vars, self.staged = order, staged
        syms = [ca.SX.sym(f"w{k}") for k in range(len(order))]
        self.symbols = {id(v): s for v, s in zip(order, syms)}
        self.params: dict = {}
        conv = _ToCasadi(self.symbols, self.params)

        def cx(expr):
            return conv.dfs_postorder_stack(expr) if not isinstance(expr, (int, float)) else expr

        obj = next(model.component_data_objects(pyo.Objective, active=True))
        f = cx(obj.expr)
        cons, self.g_block = [], None
        if staged:
            cons += [model.initial[j] for j in range(nx)]
            rows = nx
            for i in range(N):
                stage = [model.dynamics[i, j] for j in range(nx)]
                if hasattr(model, "state"):
                    stage += [c for (k, r), c in model.state.items() if k == i + 1]
                rows = len(stage)
                cons += stage
            self.g_block = rows                  # constraints per stage after the initial ones
            if hasattr(model, "terminal"):
                cons.append(model.terminal)
            known = {id(c) for c in cons}
            cons += [c for c in model.component_data_objects(pyo.Constraint, active=True) if id(c) not in known]
        else:
            cons = list(model.component_data_objects(pyo.Constraint, active=True))
        g, lbg, ubg, eq = [], [], [], []
        for c in cons:
            body = cx(c.body)
            lo, up = c.lower, c.upper
            if c.equality:
                g.append(body - cx(up)); lbg.append(0.0); ubg.append(0.0); eq.append(True)
            elif lo is not None and up is not None:
                g.append(body - cx(lo)); lbg.append(0.0); ubg.append(float(pyo.value(up) - pyo.value(lo))); eq.append(False)
            elif up is not None:
                g.append(body - cx(up)); lbg.append(-np.inf); ubg.append(0.0); eq.append(False)
            else:
                g.append(body - cx(lo)); lbg.append(0.0); ubg.append(np.inf); eq.append(False)
        self.cons = cons
        self.lbg, self.ubg = np.array(lbg), np.array(ubg)
        self.lbx = np.array([-np.inf if v.lb is None else v.lb for v in order], float)
        self.ubx = np.array([np.inf if v.ub is None else v.ub for v in order], float)
        plist = list(self.params.values())
        self.param_objs = [po for po, _ in plist]
        p = ca.vertcat(*[s for _, s in plist]) if plist else ca.SX(0, 1)
        gv = ca.vertcat(*g)
        if hasattr(ca, "cse"):                    # common subexpressions (e.g. cos ψ in every stage)
            f, gv = ca.cse(f), ca.cse(gv)
        nlp = {"x": ca.vertcat(*syms), "p": p, "f": f, "g": gv}
        opts = solver_options(plugin, options, warm)
        if plugin == "fatrop":
            opts.update({"structure_detection": "auto", "equality": eq, "debug": False})
        self.solver = ca.nlpsol("S", plugin, nlp, opts)
        self.plugin = plugin
        self._checks = None
        self.compile_s = time.perf_counter() - t0
        if staged:
            st = nx + nu
            self.nx, self.nu = nx, nu
            self.ix = np.array([[i * st + j for j in range(nx)] for i in range(N + 1)])
            self.iu = np.array([[i * st + nx + l for l in range(nu)] for i in range(N)])

    def _finite_at(self, w, pval) -> bool:
        """The objective is finite at (w, p) (CasADi's own evaluation of the NLP's f: a NaN or inf in
        w reaches it, as it sums squares of every state and input; one call, a few % of a solve)."""
        if self._checks is None:
            self._checks = self.solver.get_function("nlp_f")
        return bool(np.isfinite(float(self._checks(w, pval))))

    def param_index(self, param) -> int:
        """Position of a Pyomo mutable parameter in the NLP parameter vector."""
        for k, po in enumerate(self.param_objs):
            if po is param:
                return k
        raise KeyError(param.name)

    def model_values(self) -> tuple[np.ndarray, np.ndarray]:
        """Current variable values (the start) and parameter values of the Pyomo model."""
        w0 = np.array([v.value if v.value is not None else 0.0 for v in self.vars], float)
        pval = np.array([pyo.value(po) for po in self.param_objs], float)
        return w0, pval

    def shift_duals(self, lam_g: np.ndarray, lam_x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Multipliers of a staged model shifted by one stage (:func:`..warmstart.shift_sequence`):
        the costate of the first dynamics block becomes that of the initial constraint."""
        lam_g, lam_x = lam_g.copy(), lam_x.copy()
        N, r, nx = len(self.iu), self.g_block, self.nx
        blocks = lam_g[nx:nx + N * r].reshape(N, r)
        lam_g[:nx] = blocks[0, :nx]
        lam_g[nx:nx + N * r] = shift_sequence(blocks).ravel()
        lam_x[self.ix] = shift_sequence(lam_x[self.ix])
        lam_x[self.iu] = shift_sequence(lam_x[self.iu])
        return lam_g, lam_x

    def solve(self, w0, pval, lam_g0=None, lam_x0=None):
        """One solve from the start ``w0`` (and multipliers) with parameters ``pval`` (ordered as
        ``param_objs``).  Returns (success, normalised status, w, lam_g, lam_x, f, stats)."""
        if self.plugin == "fatrop" and not self._finite_at(w0, pval):
            # fatrop does not stop on a NaN or inf at its start (it loops in its first iteration): not called
            return (False, "numerical_error", np.asarray(w0, float), np.zeros(len(self.lbg)), np.zeros(len(w0)),
                    float("nan"), {"return_status": "the NLP functions are not finite at the start point "
                                                    "(fatrop not called)", "iter_count": 0})
        args = dict(x0=w0, p=pval, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        if lam_g0 is not None:
            args["lam_g0"], args["lam_x0"] = lam_g0, lam_x0
        r = self.solver(**args)
        st = self.solver.stats()
        name = str(st.get("return_status", ""))
        if self.plugin == "fatrop" and name.lstrip("-").isdigit():      # fatrop reports its flag as a number
            word, status = fatrop_status(name)
            st = {**st, "return_status": f"fatrop: {word} ({name})"}
        else:
            status = status_from_name(name, bool(st.get("success", False)))
        ok = status in SUCCESS
        return (ok, status, np.array(r["x"]).ravel(), np.array(r["lam_g"]).ravel(),
                np.array(r["lam_x"]).ravel(), float(r["f"]), st)


class CompiledBackend:
    """Registry backend (module doc)."""

    name = "casadi-compiled"

    def __init__(self, problem: NMPCProblem, solver: str, options: dict):
        if not solver.startswith("casadi_"):
            raise ValueError(f"CompiledBackend serves casadi_ipopt and casadi_fatrop, not {solver!r}")
        from ..solverfactory import get_solver
        get_solver(solver)                  # availability, with the usual message
        options = validated_options(solver, options)
        t0 = time.perf_counter()
        self.problem = problem
        self.vehicle = problem.design.spec.vehicle
        self.model = build_model(problem, np.zeros(problem.nx), 0.0)
        self.compiled = c = _Compiled(self.model, solver[len("casadi_"):], dict(options), warm=True)
        self._pval = np.array([pyo.value(po) for po in c.param_objs], float)
        self._ix0 = np.array([c.param_index(self.model.x0[j]) for j in range(problem.nx)])
        self._ipsi = c.param_index(self.model.psi)
        self.P = problem.design.P
        self.reset()
        self.setup_s = time.perf_counter() - t0

    def reset(self) -> None:
        self._w = self._lam_g = self._lam_x = None

    def _start(self, x, psi, guess=None):
        c = self.compiled
        if self._w is None or guess is not None:
            w = np.empty(len(c.vars))
            X0, U0 = cold_start(self.problem, x, psi) if guess is None else guess
            w[c.ix], w[c.iu] = X0, U0
            w[c.ix[0]] = x
            return w, None, None
        w = self._w.copy()
        Xs, Us = shift_plan(w[c.ix], w[c.iu], psi, self.problem)
        w[c.ix], w[c.iu] = Xs, Us
        w[c.ix[0]] = x
        lam_g, lam_x = c.shift_duals(self._lam_g, self._lam_x)
        return w, lam_g, lam_x

    def solve(self, x: np.ndarray, psi: float, guess=None) -> SolveResult:
        t0 = time.perf_counter()
        c = self.compiled
        pval = self._pval
        pval[self._ix0] = x
        pval[self._ipsi] = psi
        w0, lg, lx = self._start(x, psi, guess)
        t1 = time.perf_counter()
        try:
            with _interruptible() as interrupt:
                ok, status, w, lam_g, lam_x, fval, st = c.solve(w0, pval, lg, lx)
        except Exception as exc:        # a crashed solve is reported, never used
            _raise_if_interrupted(interrupt)
            t2 = time.perf_counter()
            pr = self.problem
            return SolveResult(False, "crashed", -1, np.full((pr.N, pr.model.nu), np.nan),
                               np.full((pr.N + 1, pr.nx), np.nan), float("nan"), float("nan"),
                               t1 - t0, t2 - t1, f"{type(exc).__name__}: {exc}")
        _raise_if_interrupted(interrupt)
        t2 = time.perf_counter()
        if ok:
            self._w, self._lam_g, self._lam_x = w, lam_g, lam_x
        X, U = w[c.ix], w[c.iu]
        term = float(X[-1] @ self.P @ X[-1]) if (ok and self.problem.terminal) else float("nan")
        return SolveResult(ok, status, int(st.get("iter_count", -1)), U, X, fval if ok else float("nan"), term,
                           t1 - t0, t2 - t1, str(st.get("return_status", "")))


class CasadiSolver:
    """Pyomo solver plugin (module doc).  Options: IPOPT option names, or ``fatrop.NAME`` for fatrop."""

    plugin = "ipopt"
    CACHE_SIZE = 2

    def __init__(self, **kwds):
        self.options = dict(kwds.get("options", {}))
        self._cache: OrderedDict = OrderedDict()

    def available(self, exception_flag: bool = False) -> bool:
        if not _CASADI and exception_flag:
            raise RuntimeError("casadi is not installed: pip install 'thrust_nmpc[casadi]'")
        return _CASADI and _casadi().has_nlpsol(self.plugin)

    def license_is_valid(self) -> bool:
        return True

    def version(self):
        return tuple(int(x) for x in _casadi().__version__.split(".")[:3]) if _CASADI else None

    def compiled(self, model) -> _Compiled:
        """The conversion of ``model`` (cached: the last ``CACHE_SIZE`` models)."""
        key = id(model)
        c = self._cache.get(key)
        if c is None or c.model is not model:
            c = _Compiled(model, self.plugin, validated_options(f"casadi_{self.plugin}", self.options))
            self._cache[key] = c
            while len(self._cache) > self.CACHE_SIZE:
                self._cache.popitem(last=False)
        self._cache.move_to_end(key)
        return c

    def solve(self, model, load_solutions: bool = True, tee: bool = False, **kwds):
        c = self.compiled(model)
        w0, pval = c.model_values()
        t0 = time.perf_counter()
        try:
            with _interruptible() as interrupt:
                ok, status, w, _, _, fval, st = c.solve(w0, pval)
            message = str(st.get("return_status", ""))
        except Exception as exc:
            ok, status, w, fval, st, message = False, "crashed", w0, float("nan"), {}, f"{type(exc).__name__}: {exc}"
        _raise_if_interrupted(interrupt)
        wall = time.perf_counter() - t0
        res = SolverResults()
        res.solver.name = f"casadi_{self.plugin}"
        res.solver.wallclock_time = wall
        res.solver.message = message
        TC = TerminationCondition       # the inverse of solverfactory's map: the same status on both paths
        tc = {"optimal": TC.optimal, "acceptable": TC.feasible, "infeasible": TC.infeasible,
              "max_iterations": TC.maxIterations, "max_time": TC.maxTimeLimit, "diverging": TC.unbounded,
              "restoration_failed": TC.noSolution, "numerical_error": TC.solverFailure, "stopped": TC.userInterrupt,
              "invalid_option": TC.invalidProblem}.get(status, TC.error)
        res.solver.termination_condition = tc
        res.solver.status = SolverStatus.ok if ok else SolverStatus.warning
        res.problem.upper_bound = fval
        res.solver.statistics.number_of_iterations = int(st.get("iter_count", -1))
        if ok:
            if load_solutions:
                for v, val in zip(c.vars, w):
                    v.set_value(float(val), skip_validation=True)
            else:
                sm, labeler, soln = SymbolMap(), NumericLabeler("x"), Solution()
                soln.variable.update((sm.getSymbol(v, labeler), {"Value": float(val)}) for v, val in zip(c.vars, w))
                model.solutions.add_symbol_map(sm)
                res._smap_id = id(sm)
                res.solution.insert(soln)
        return res


@SolverFactory.register("casadi_ipopt", doc="IPOPT bundled with CasADi, on the model compiled once to CasADi")
class CasadiIpopt(CasadiSolver):
    plugin = "ipopt"


@SolverFactory.register("casadi_fatrop", doc="fatrop (CasADi), on the NMPC model compiled once to CasADi")
class CasadiFatrop(CasadiSolver):
    plugin = "fatrop"
