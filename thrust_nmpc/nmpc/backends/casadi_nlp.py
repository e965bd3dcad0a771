"""The conversion of a Pyomo model into a CasADi NLP, the one every compiled path uses
(``casadi_ipopt``, ``casadi_fatrop``, ``casadi_sqp``, ``casadi_sqp_rti``).

:class:`CasadiNLP` walks the Pyomo expression tree (the same idea as the Pyomo-to-CasADi visitor of
``pyomo.dae.simulator``): variables and mutable parameters become SX symbols, unary functions map
to their CasADi counterparts, every other node applies its own operation.  For thrust_nmpc's NMPC
models it orders the variables and the constraint rows stage-wise, in fatrop's layout or in
HPIPM's OCP layout (x(0) eliminated); see the class.  casadi itself is imported on first use
(:func:`casadi_module`; an optional dependency: ``pip install 'thrust_nmpc[casadi]'``).
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pyomo.environ as pyo
from pyomo.core.expr.numvalue import native_numeric_types
from pyomo.core.expr.numeric_expr import AbsExpression, UnaryFunctionExpression

from ..warmstart import shift_sequence

__all__ = ["CasadiNLP", "LAYOUTS", "casadi_module", "CASADI_INSTALLED"]

#: casadi can be imported (nothing is imported to find out)
CASADI_INSTALLED = importlib.util.find_spec("casadi") is not None
ca = None


def casadi_module():
    """The casadi module, imported on first use (optional dependency)."""
    global ca
    if ca is None:
        if not CASADI_INSTALLED:
            raise ImportError("casadi is not installed: pip install 'thrust_nmpc[casadi]'")
        import casadi
        ca = casadi
    return ca


class _ToCasadi:
    """Pyomo expression -> CasADi SX, each node converted once.

    A recursive walk with a memo on the node: the named expressions and the subtrees a model
    shares (the rotation terms of every stage) are converted once instead of once per use.  The
    memo keeps each node alive, so an id is never reused by another node while it is in use.
    """

    def __init__(self, symbols: dict, params: dict):
        self.symbols, self.params, self.memo = symbols, params, {}

    def __call__(self, node):
        if node.__class__ in native_numeric_types:
            return node
        k = id(node)
        hit = self.memo.get(k)
        if hit is not None:
            return hit[1]
        if node.is_expression_type():
            if node.is_named_expression_type():
                r = self(node.expr)
            else:
                r = self._apply(node, [self(a) for a in node.args])
        elif node.is_variable_type():
            r = self.symbols[k]
        elif node.is_parameter_type() and node.parent_component().mutable:
            if k not in self.params:
                self.params[k] = (node, ca.SX.sym(f"p{len(self.params)}"))
            r = self.params[k][1]
        else:
            r = pyo.value(node)
        self.memo[k] = (node, r)
        return r

    @staticmethod
    def _apply(node, values):
        if isinstance(node, AbsExpression):
            return ca.fabs(values[0])
        if isinstance(node, UnaryFunctionExpression):
            return getattr(ca, node.getname())(values[0])
        return node._apply_operation(values)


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

    def __init__(self, pyomo_model, layout: str = "fatrop"):
        casadi_module()
        if layout not in LAYOUTS:
            raise ValueError(f"layout={layout!r} is not one of {LAYOUTS}")
        self.pyomo_model, self.layout = pyomo_model, layout
        model = pyomo_model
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
        cx = _ToCasadi(symbols, params)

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
        """Constraint rows of a staged Pyomo ``model`` and their tags, in ``layout`` (class doc)."""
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


