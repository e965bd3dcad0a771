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

The conversion (:class:`CasadiNLP`) is the one every compiled path uses, also the SQP paths of
:mod:`.casadi_sqp` (``casadi_sqp``, ``casadi_sqp_rti``), which only order the constraint rows in
HPIPM's stage-wise form and build another solver on it (:class:`CompiledNLP` and
:class:`CompiledBackend` are their base classes).  It walks the Pyomo expression tree (the same
idea as the Pyomo-to-CasADi visitor of ``pyomo.dae.simulator``): variables and mutable parameters
become SX symbols, unary functions map to their CasADi counterparts, every other node applies its
own operation.
"""

from __future__ import annotations

import contextlib
import importlib.util
import signal
import _signal as _csignal
import threading
import time
from collections import OrderedDict, namedtuple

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


class _Interrupt:
    """The flag of one :func:`_interruptible` block."""
    __slots__ = ("hit",)

    def __init__(self):
        self.hit = False


# signal's own functions without the module's enum conversions (~7 µs a call, a real-time step
# makes three); the same semantics (CPython's C module behind ``signal``)
_getsignal = getattr(_csignal, "getsignal", signal.getsignal)
_setsignal = getattr(_csignal, "signal", signal.signal)
_SIGINT = int(signal.SIGINT)


@contextlib.contextmanager
def _interruptible():
    """Run a CasADi solve so that Ctrl-C is not lost (module doc): yields a flag object whose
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


#: constraint-row layouts of a staged model (:class:`CasadiNLP`)
LAYOUTS = ("fatrop", "ocp")


class CasadiNLP:
    """The CasADi NLP of one Pyomo model: the one conversion every compiled path uses.

    ``w`` (SX, the variables), ``p`` (SX, the mutable parameters, in the order of ``param_objs``),
    ``f``, ``g`` (SX), bounds ``lbg, ubg, lbx, ubx`` and ``eq`` (equality rows).

    For thrust_nmpc's NMPC models (``staged``: ``m.x``, ``m.u``, ``m.initial``, ``m.dynamics``;
    any state dimension), variables are ordered stage-wise [x(0), u(0), x(1), ..., x(N)]
    (``ix``, ``iu`` index the states and inputs in ``w``; :meth:`pack`/:meth:`unpack` convert
    plans) and each constraint row carries a tag (kind, stage, index), kind one of ``initial``,
    ``dynamics``, ``state`` (21), ``path`` (the prediction model's stage-wise rows on (x(k), u(k)),
    :meth:`~..prediction.PredictionModel.pyomo_path_constraints`), ``terminal`` (7c), ``other``.
    The layouts:

    * ``"fatrop"``: rows [initial, dynamics(0) + path(0) + state(1), ..., dynamics(N-1) +
      path(N-1) + state(N), terminal, other] — what fatrop's structure detection reads (it takes a
      path row of stage k after the gap rows of stage k);
    * ``"ocp"``: HPIPM's OCP form.  x(0) is eliminated: the initial constraint x(0) = x_k (7c)
      gives x(0) as an expression of the parameters, substituted everywhere, so the variables
      are [u(0), x(1), u(1), ..., x(N)] (stage 0 has no state, ``stage_nx[0] = 0``) and the
      measurement reaches the QPs through the first gap's right-hand side.  Rows: each stage's gap
      rows x(k+1) − F(x(k), u(k)) followed by its constraints on (x(k), u(k)) alone — the state
      constraints (21) of x(k) and the model's path rows of stage k, and for the last stage those
      of x(N) and the terminal constraint (7c).  ``stage_rows[k]`` is the number of such rows of stage k (HPIPM's ``ng``).  Every
      constraint must belong to a stage.  (Eliminating x(0) instead of keeping it with equality
      rows takes 25-40 % off an SQP step: fewer variables, no equality rows in the interior-point
      QPs.)
    """

    def __init__(self, model, layout: str = "fatrop"):
        _casadi()
        if layout not in LAYOUTS:
            raise ValueError(f"layout={layout!r} is not one of {LAYOUTS}")
        self.model, self.layout = model, layout
        self.staged = all(hasattr(model, c) for c in ("x", "u", "Iu", "J", "L", "initial", "dynamics"))
        self.eliminated_x0 = False
        if self.staged:
            N, nx, nu = len(model.Iu), len(model.J), len(model.L)
            self.N, self.nx, self.nu = N, nx, nu
            order = []
            for i in range(N + 1):
                order += [model.x[i, j] for j in range(nx)]
                if i < N:
                    order += [model.u[i, l] for l in range(nu)]
            st = nx + nu
            self.ix = np.array([[i * st + j for j in range(nx)] for i in range(N + 1)])
            self.iu = np.array([[i * st + nx + l for l in range(nu)] for i in range(N)])
            cons, self.tags = self._staged_rows(model, layout)
        else:
            if layout == "ocp":
                raise ValueError("the OCP layout needs a thrust_nmpc NMPC model (stage-wise x, u)")
            order = list(model.component_data_objects(pyo.Var, active=True, descend_into=True))
            cons = list(model.component_data_objects(pyo.Constraint, active=True))
            self.tags = [("other", -1, k) for k in range(len(cons))]
        self.vars = order
        syms = [ca.SX.sym(f"w{k}") for k in range(len(order))]
        symbols = {id(v): s for v, s in zip(order, syms)}
        params: dict = {}
        conv = _ToCasadi(symbols, params)

        def cx(expr):
            return conv.dfs_postorder_stack(expr) if not isinstance(expr, (int, float)) else expr

        obj = next(model.component_data_objects(pyo.Objective, active=True))
        f = cx(obj.expr)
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
        self.cons, self.eq = cons, eq
        self.lbg, self.ubg = np.array(lbg), np.array(ubg)
        self.lbx = np.array([-np.inf if v.lb is None else v.lb for v in order], float)
        self.ubx = np.array([np.inf if v.ub is None else v.ub for v in order], float)
        plist = list(params.values())
        self.param_objs = [po for po, _ in plist]
        self.p = ca.vertcat(*[s for _, s in plist]) if plist else ca.SX(0, 1)
        gv, wv = ca.vertcat(*g), ca.vertcat(*syms)
        if layout == "ocp":
            f, gv, wv = self._eliminate_x0(f, gv, syms)
        if hasattr(ca, "cse"):                    # common subexpressions (e.g. cos ψ in every stage)
            f, gv = ca.cse(f), ca.cse(gv)
        self.w, self.f, self.g = wv, f, gv
        if self.staged:
            pos = {t: k for k, t in enumerate(self.tags)}
            self._lam_src = np.array([pos.get(self._shift_source(t), k) for k, t in enumerate(self.tags)], int)

    def _eliminate_x0(self, f, g, syms):
        """Substitute x(0) by the parameter expression the initial constraint gives (class doc)."""
        init = self.rows("initial")
        x0 = [syms[k] for k in self.ix[0]]
        rhs = []
        for j, r in enumerate(init):
            gj = g[int(r)]
            rest = ca.substitute(gj, x0[j], ca.SX(0))
            if ca.depends_on(rest, ca.vertcat(*syms)) or not ca.is_equal(ca.simplify(gj - rest), x0[j]):
                raise ValueError(f"initial constraint {self.cons[int(r)].name} is not x(0)_j = (parameters)")
            rhs.append(-rest)
        rhs = ca.vertcat(*rhs)
        self.x0_of_p = ca.Function("x0_of_p", [self.p], [rhs])
        self.x0_vars = [self.vars[k] for k in self.ix[0]]
        keep = np.setdiff1d(np.arange(len(syms)), self.ix[0])
        rows = np.setdiff1d(np.arange(g.shape[0]), init)
        X0 = ca.vertcat(*x0)
        f = ca.substitute(f, X0, rhs)
        g = ca.substitute(g[rows.tolist()], X0, rhs)
        self.vars = [self.vars[k] for k in keep]
        self.lbx, self.ubx = self.lbx[keep], self.ubx[keep]
        self.lbg, self.ubg = self.lbg[rows], self.ubg[rows]
        self.cons = [self.cons[k] for k in rows]
        self.eq = [self.eq[k] for k in rows]
        self.tags = [self.tags[k] for k in rows]
        N, nx, nu = self.N, self.nx, self.nu
        st = nx + nu
        self.iu = np.array([[i * st + l for l in range(nu)] for i in range(N)])
        self.ix = np.array([[(i - 1) * st + nu + j for j in range(nx)] for i in range(1, N + 1)])
        self.eliminated_x0 = True
        return f, g, ca.vertcat(*[syms[k] for k in keep])

    @property
    def stage_nx(self) -> list[int]:
        """States of each stage 0..N (HPIPM's ``nx``): 0 for stage 0 when x(0) is eliminated."""
        return ([0] if self.eliminated_x0 else [self.nx]) + [self.nx] * self.N

    def pack(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """The variable vector of a plan (x(0..N), u(0..N-1)) (x(0) dropped when eliminated)."""
        w = np.empty(len(self.vars))
        w[self.ix] = X[1:] if self.eliminated_x0 else X
        w[self.iu] = U
        return w

    def unpack(self, w: np.ndarray, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x(0..N), u(0..N-1)) of a variable vector; ``x0`` is x(0) when it is eliminated."""
        if self.eliminated_x0:
            X = np.empty((self.N + 1, self.nx))
            X[0] = x0
            X[1:] = w[self.ix]
        else:
            X = w[self.ix]
        return X, w[self.iu]

    @staticmethod
    def _staged_rows(model, layout):
        """Constraint rows of a staged model and their tags, in ``layout`` (class doc)."""
        N, nx = len(model.Iu), len(model.J)
        rows_of = {"state": {}, "path": {}}      # (21) on x(k), k >= 1; the model's path rows on (x(k), u(k))
        for comp, by_stage in rows_of.items():
            if hasattr(model, comp):
                for (k, r), c in getattr(model, comp).items():
                    by_stage.setdefault(k, []).append(((comp, k, r), c))
        initial = [(("initial", 0, j), model.initial[j]) for j in range(nx)]
        dyn = lambda i: [(("dynamics", i, j), model.dynamics[i, j]) for j in range(nx)]  # noqa: E731
        st = lambda k: rows_of["state"].get(k, [])  # noqa: E731
        path = lambda k: rows_of["path"].get(k, [])  # noqa: E731
        term = [(("terminal", N, 0), model.terminal)] if hasattr(model, "terminal") else []
        if layout == "fatrop":                   # a path row of stage i after the gap rows of stage i
            rows = initial + [row for i in range(N) for row in dyn(i) + path(i) + st(i + 1)] + term
        else:
            rows = (dyn(0) + initial + path(0) + [row for i in range(1, N) for row in dyn(i) + st(i) + path(i)]
                    + st(N) + term)
        known = {id(c) for _, c in rows}
        other = [c for c in model.component_data_objects(pyo.Constraint, active=True) if id(c) not in known]
        if other and layout == "ocp":
            raise ValueError("the OCP layout places every constraint in a stage; "
                             f"{[c.name for c in other][:5]} belong to none")
        rows += [(("other", -1, k), c) for k, c in enumerate(other)]
        return [c for _, c in rows], [t for t, _ in rows]

    def _shift_source(self, tag):
        """The row whose multiplier a row takes in the one-stage shift (:meth:`shift_duals`)."""
        kind, k, j = tag
        if kind == "initial":
            return ("dynamics", 0, j)
        if kind == "dynamics":
            return ("dynamics", min(k + 1, self.N - 1), j)
        if kind == "state":
            return ("state", min(k + 1, self.N), j)
        if kind == "path":
            return ("path", min(k + 1, self.N - 1), j)
        return tag

    @property
    def stage_rows(self) -> list[int]:
        """Constraint rows of each stage 0..N other than the dynamics (HPIPM's ``ng``)."""
        ng = [0] * (self.N + 1)
        for kind, k, _ in self.tags:
            if kind != "dynamics":
                ng[k] += 1
        return ng

    def rows(self, kind: str) -> np.ndarray:
        """Positions of the rows of one kind."""
        return np.array([k for k, t in enumerate(self.tags) if t[0] == kind], int)

    def nlp_dict(self) -> dict:
        return {"x": self.w, "p": self.p, "f": self.f, "g": self.g}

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
        the costate of the first dynamics block becomes that of the initial constraint, the others
        (dynamics, state constraints, bounds) move one stage forward, the last repeated."""
        lam_x = lam_x.copy()
        lam_x[self.ix] = shift_sequence(lam_x[self.ix])
        lam_x[self.iu] = shift_sequence(lam_x[self.iu])
        return lam_g[self._lam_src], lam_x


#: one solve of a compiled NLP: success (the rule of :mod:`..result`), normalised status, the
#: primal-dual solution, the objective, the iterations and the solver's words
NLPSolution = namedtuple("NLPSolution", "ok status w lam_g lam_x f iterations message stats")


class FastCall:
    """A CasADi Function evaluated through its buffer (``Function.buffer``): numpy arrays are bound
    once to its inputs and outputs (nonzeros, CasADi's column-major order), and a call converts
    nothing.  Converting numpy arrays to CasADi matrices and back costs tens of microseconds per
    argument, more than a warm-started SQP step's own arithmetic.

    ``arg[i]``, ``res[i]`` are the bound arrays (write inputs in place: ``fc.arg[0][:] = x``);
    :meth:`bind_arg` shares another array (e.g. an output of another FastCall) as input i.  Before
    each evaluation of a solver (``rebind``, the default) the outputs are zeroed and bound again:
    CasADi's HPIPM interface (3.8) adds parts of its solution into the output buffers instead of
    writing them, and leaves the buffer's output pointers unusable after a call (a second
    evaluation would write nothing).  A plain SX function writes every output nonzero and keeps
    its pointers: ``rebind=False`` skips that work (3-4 µs an output, measured)."""

    def __init__(self, f, rebind: bool = True):
        self.f, self.rebind = f, rebind
        self.buf, self._eval = f.buffer()
        self.arg = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self.res = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        for i, a in enumerate(self.arg):
            self.buf.set_arg(i, memoryview(a))
        self._views = [memoryview(r) for r in self.res]
        for i, v in enumerate(self._views):
            self.buf.set_res(i, v)

    def bind_arg(self, i: int, array: np.ndarray) -> None:
        if array.dtype != np.float64 or not array.flags.c_contiguous or array.size != self.f.nnz_in(i):
            raise ValueError(f"input {i} of {self.f.name()} needs {self.f.nnz_in(i)} contiguous float64 values")
        self.arg[i] = array
        self.buf.set_arg(i, memoryview(array))

    def __call__(self) -> int:
        """Evaluate; returns the function's return code (0: evaluated)."""
        buf = self.buf
        if self.rebind:
            for i, r in enumerate(self.res):
                r.fill(0.0)
                buf.set_res(i, self._views[i])
        self._eval()
        return buf.ret()

    def stats(self) -> dict:
        return self.buf.stats()


class CompiledNLP:
    """A :class:`CasadiNLP` and the CasADi solver of one plugin (``ipopt``, ``fatrop``), called
    through a :class:`FastCall`; subclasses (:mod:`.casadi_sqp`) change ``layout`` and
    :meth:`make_solver`."""

    layout = "fatrop"

    def __init__(self, model, plugin: str, options: dict, warm: bool = False):
        t0 = time.perf_counter()
        self.nlp = nlp = CasadiNLP(model, self.layout)
        if plugin == "fatrop" and not nlp.staged:
            raise ValueError("casadi_fatrop needs a thrust_nmpc NMPC model (stage-wise x, u)")
        self.model, self.plugin = model, plugin
        self.solver = self.make_solver(plugin, dict(options), warm)
        self._checks = None
        self.call = FastCall(self.solver)
        a = self.call.arg                 # nlpsol inputs: x0 p lbx ubx lbg ubg lam_x0 lam_g0
        a[2][:], a[3][:], a[4][:], a[5][:] = nlp.lbx, nlp.ubx, nlp.lbg, nlp.ubg
        self.ready()
        self.compile_s = time.perf_counter() - t0

    def _finite_at(self, w, pval) -> bool:
        """The objective is finite at (w, p) (CasADi's own evaluation of the NLP's f: a NaN or inf in
        w reaches it, as it sums squares of every state and input; one call, a few % of a solve)."""
        if self._checks is None:
            self._checks = self.solver.get_function("nlp_f")
        return bool(np.isfinite(float(self._checks(w, pval))))

    def ready(self) -> None:
        """Hook after the solver's FastCall exists (subclasses bind checks to its outputs)."""

    def make_solver(self, plugin: str, options: dict, warm: bool):
        nlp = self.nlp
        opts = solver_options(plugin, options, warm)
        if plugin == "fatrop":
            opts.update({"structure_detection": "auto", "equality": nlp.eq, "debug": False})
        return ca.nlpsol("S", plugin, nlp.nlp_dict(), opts)

    def run(self, call: FastCall, w0, pval, lam_g0=None, lam_x0=None):
        """Evaluate an nlpsol's FastCall from (w0, pval, multipliers); returns (stats, w, f, g,
        lam_x, lam_g), the arrays copied out of the buffers."""
        a = call.arg
        a[0][:], a[1][:] = w0, pval
        if lam_g0 is None:
            a[6].fill(0.0)
            a[7].fill(0.0)
        else:
            a[6][:], a[7][:] = lam_x0, lam_g0
        call()
        r = call.res                       # nlpsol outputs: x f g lam_x lam_g lam_p
        return call.stats(), r[0].copy(), float(r[1][0]), r[2].copy(), r[3].copy(), r[4].copy()

    def solve(self, w0, pval, lam_g0=None, lam_x0=None) -> NLPSolution:
        """One solve from the start ``w0`` (and multipliers) with parameters ``pval`` (ordered as
        ``nlp.param_objs``)."""
        if self.plugin == "fatrop" and not self._finite_at(w0, pval):
            # fatrop does not stop on a NaN or inf at its start (it loops in its first iteration): not called
            return NLPSolution(False, "numerical_error", np.asarray(w0, float), np.zeros(len(self.nlp.lbg)),
                               np.zeros(len(w0)), float("nan"), 0,
                               "the NLP functions are not finite at the start point (fatrop not called)", {})
        st, w, f, _, lam_x, lam_g = self.run(self.call, w0, pval, lam_g0, lam_x0)
        name = str(st.get("return_status", ""))
        if self.plugin == "fatrop" and name.lstrip("-").isdigit():      # fatrop reports its flag as a number
            word, status = fatrop_status(name)
            name = f"fatrop: {word} ({name})"
        else:
            status = status_from_name(name, bool(st.get("success", False)))
        return NLPSolution(status in SUCCESS, status, w, lam_g, lam_x, f, int(st.get("iter_count", -1)), name, st)


class CompiledBackend:
    """Registry backend (module doc); subclasses change ``compiled_class`` (:mod:`.casadi_sqp`)."""

    name = "casadi-compiled"
    compiled_class = CompiledNLP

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
        self.compiled = c = self.compiled_class(self.model, solver[len("casadi_"):], dict(options), warm=True)
        nlp = c.nlp
        self._pval = np.array([pyo.value(po) for po in nlp.param_objs], float)
        self._ix0 = np.array([nlp.param_index(self.model.x0[j]) for j in range(problem.nx)])
        self._ipsi = nlp.param_index(self.model.psi)
        self.P = problem.design.P
        self.reset()
        self.setup_s = time.perf_counter() - t0

    def reset(self) -> None:
        self._X = self._U = self._lam_g = self._lam_x = None

    @property
    def _w(self):
        """The last successful plan (None before the first): the warm start."""
        return None if self._X is None else self.compiled.nlp.pack(self._X, self._U)

    def _shifted(self, psi):
        """The previous solution shifted by one stage (:mod:`..warmstart`): (w, λ_g, λ_x), x(0)
        the shifted plan's (the prediction of the measurement)."""
        nlp = self.compiled.nlp
        Xs, Us = shift_plan(self._X, self._U, psi, self.problem)
        lam_g, lam_x = nlp.shift_duals(self._lam_g, self._lam_x)
        return nlp.pack(Xs, Us), lam_g, lam_x, Xs[0]

    def _start(self, x, psi, guess=None):
        nlp = self.compiled.nlp
        if self._X is None or guess is not None:
            X, U = cold_start(self.problem, x, psi) if guess is None else guess
            X = np.array(X, float)
            X[0] = x
            return nlp.pack(X, U), None, None
        w, lam_g, lam_x, _ = self._shifted(psi)
        if not nlp.eliminated_x0:
            w[nlp.ix[0]] = x
        return w, lam_g, lam_x

    def _parameters(self, x, psi) -> np.ndarray:
        """The NLP parameter vector of the measurement (x_k, ψ)."""
        pval = self._pval
        pval[self._ix0] = x
        pval[self._ipsi] = psi
        return pval

    def _crashed(self, exc, prepare_s, solve_s) -> SolveResult:
        pr = self.problem
        return SolveResult(False, "crashed", -1, np.full((pr.N, pr.model.nu), np.nan),
                           np.full((pr.N + 1, pr.nx), np.nan), float("nan"), float("nan"),
                           prepare_s, solve_s, f"{type(exc).__name__}: {exc}")

    def _result(self, sol: NLPSolution, x, prepare_s: float, solve_s: float, success=None) -> SolveResult:
        """The :class:`SolveResult` of a solution from the measurement x; a successful one becomes
        the next warm start."""
        ok = sol.ok if success is None else success
        X, U = self.compiled.nlp.unpack(sol.w, x)
        if ok:
            self._X, self._U, self._lam_g, self._lam_x = X, U, sol.lam_g, sol.lam_x
        term = float(X[-1] @ self.P @ X[-1]) if (ok and self.problem.terminal) else float("nan")
        return SolveResult(ok, sol.status, sol.iterations, U, X, sol.f if ok else float("nan"), term,
                           prepare_s, solve_s, sol.message)

    def solve(self, x: np.ndarray, psi: float, guess=None) -> SolveResult:
        t0 = time.perf_counter()
        pval = self._parameters(x, psi)
        w0, lg, lx = self._start(x, psi, guess)
        t1 = time.perf_counter()
        try:
            with _interruptible() as interrupt:
                sol = self.compiled.solve(w0, pval, lg, lx)
        except Exception as exc:        # a crashed solve is reported, never used
            _raise_if_interrupted(interrupt)
            return self._crashed(exc, t1 - t0, time.perf_counter() - t1)
        _raise_if_interrupted(interrupt)
        return self._result(sol, x, t1 - t0, time.perf_counter() - t1)


class CasadiSolver:
    """Pyomo solver plugin (module doc).  Options: IPOPT option names, or ``fatrop.NAME`` for fatrop."""

    plugin = "ipopt"
    compiled_class = CompiledNLP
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

    def compiled(self, model) -> CompiledNLP:
        """The conversion of ``model`` (cached: the last ``CACHE_SIZE`` models)."""
        key = id(model)
        c = self._cache.get(key)
        if c is None or c.model is not model:
            c = self.compiled_class(model, self.plugin, validated_options(f"casadi_{self.plugin}", self.options))
            self._cache[key] = c
            while len(self._cache) > self.CACHE_SIZE:
                self._cache.popitem(last=False)
        self._cache.move_to_end(key)
        return c

    def solve(self, model, load_solutions: bool = True, tee: bool = False, **kwds):
        c = self.compiled(model)
        w0, pval = c.nlp.model_values()
        t0 = time.perf_counter()
        try:
            with _interruptible() as interrupt:
                sol = c.solve(w0, pval)
            ok, status, w, fval, iters, message = sol.ok, sol.status, sol.w, sol.f, sol.iterations, sol.message
        except Exception as exc:
            ok, status, w, fval, iters, message = False, "crashed", w0, float("nan"), -1, f"{type(exc).__name__}: {exc}"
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
        res.solver.statistics.number_of_iterations = iters
        if ok:
            pairs = list(zip(c.nlp.vars, w))
            if c.nlp.eliminated_x0:          # x(0) is the parameters' (CasadiNLP, layout "ocp")
                pairs += list(zip(c.nlp.x0_vars, np.array(c.nlp.x0_of_p(pval)).ravel()))
            if load_solutions:
                for v, val in pairs:
                    v.set_value(float(val), skip_validation=True)
            else:
                sm, labeler, soln = SymbolMap(), NumericLabeler("x"), Solution()
                soln.variable.update((sm.getSymbol(v, labeler), {"Value": float(val)}) for v, val in pairs)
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
