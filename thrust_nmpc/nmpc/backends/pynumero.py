"""The persistent solve path: one NL model per run, IPOPT through cyipopt with lean callbacks.

The Pyomo model (:func:`~thrust_nmpc.nmpc.pyomo_model.build_model` with ``yaw_variable=True``)
is written to PyNumero's ASL interface **once**, and one ``cyipopt.Problem`` serves the whole
run.  At each step only numbers change:

* the measurement x_k and the yaw ψ are the right-hand sides of the linear equality
  constraints x[0, j] = x_k,j and ψ = ψ_k, which the constraint callback subtracts (the NL file
  was written with zeros there), so neither the NLP nor its derivatives need rewriting;
* the primal start is the previous optimal plan shifted by one stage (last input repeated,
  last state propagated by the model), the multipliers are shifted the same way;
* the callbacks call the ASL evaluation routines directly into preallocated arrays
  (no sparse-matrix objects, no per-call allocation).

:class:`PynumeroBackend` is the persistent path of ``cyipopt`` (:mod:`..registry`) and gives the
same closed loop as the rebuild path (tested to 1e-6).  IPOPT options: :mod:`..defaults` (warm).
"""

from __future__ import annotations

import ctypes
import time

import cyipopt
import numpy as np
from pyomo.contrib.pynumero.interfaces.pyomo_nlp import PyomoNLP

from ..defaults import IPOPT_COLD, ipopt_options
from ..problem import NMPCProblem
from ..pyomo_model import build_model
from ..result import SUCCESS, SolveResult
from ..warmstart import cold_start, shift_plan, shift_sequence
from .ipopt import ipopt_status


class _Callbacks:
    """cyipopt problem object calling the ASL evaluation routines directly.

    Pyomo's ``AmplInterface`` wrappers check shapes and convert arrays through numpy's ctypes
    ``ndpointer`` on every call; here the same C functions are bound once more with raw pointer
    arguments (a second ``ctypes.CDLL`` handle, so Pyomo's bindings are untouched) and called on
    preallocated output buffers."""

    def __init__(self, asl, n, m, rhs):
        lib = ctypes.CDLL(asl.ASLib._name)
        vp, ci, cd = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
        proto = {
            "eval_f": [vp, vp, ci, ctypes.POINTER(cd)],
            "eval_deriv_f": [vp, vp, vp, ci],
            "eval_g": [vp, vp, ci, vp, ci],
            "eval_jac_g": [vp, vp, ci, vp, ci],
            "eval_hes_lag": [vp, vp, ci, vp, ci, vp, ci, cd],
        }
        self._fn = {}
        for name, args in proto.items():
            f = getattr(lib, f"EXTERNAL_AmplInterface_{name}")
            f.argtypes, f.restype = args, ctypes.c_bool
            self._fn[name] = f
        if asl.interface_version < 1:       # pragma: no cover - very old PyNumero builds
            raise RuntimeError("PyNumero ASL interface too old (no objective factor in eval_hes_lag)")
        self.obj = asl._obj
        self.n, self.m = n, m
        self.grad = np.zeros(n)
        self.g = np.zeros(m)
        self.rhs = rhs
        nj = asl.get_nnz_jac_g()
        nh = asl.get_nnz_hessian_lag()
        self.nj, self.nh = nj, nh
        self.jr, self.jc = np.zeros(nj, np.intc), np.zeros(nj, np.intc)
        asl.struct_jac_g(self.jr, self.jc)
        self.hr, self.hc = np.zeros(nh, np.intc), np.zeros(nh, np.intc)
        asl.struct_hes_lag(self.hr, self.hc)
        self.jr -= 1
        self.jc -= 1
        self.hr -= 1
        self.hc -= 1
        swap = self.hr < self.hc                     # IPOPT wants the lower triangle
        self.hr[swap], self.hc[swap] = self.hc[swap].copy(), self.hr[swap].copy()
        self.jac = np.zeros(nj)
        self.hes = np.zeros(nh)
        self._fval = ctypes.c_double()
        self._pg, self._pgrad = self.g.ctypes.data, self.grad.ctypes.data
        self._pjac, self._phes = self.jac.ctypes.data, self.hes.ctypes.data
        self.iterations = 0

    @staticmethod
    def _ptr(a) -> int:
        if a.dtype != np.float64 or not a.flags.c_contiguous:
            a = np.ascontiguousarray(a, dtype=np.float64)
        return a.ctypes.data

    def _fail(self, what):
        raise cyipopt.CyIpoptEvaluationError(f"ASL evaluation of {what} failed")

    def objective(self, x):
        if not self._fn["eval_f"](self.obj, self._ptr(x), self.n, ctypes.byref(self._fval)):
            self._fail("the objective")
        return self._fval.value

    def gradient(self, x):
        if not self._fn["eval_deriv_f"](self.obj, self._ptr(x), self._pgrad, self.n):
            self._fail("the gradient")
        return self.grad

    def constraints(self, x):
        if not self._fn["eval_g"](self.obj, self._ptr(x), self.n, self._pg, self.m):
            self._fail("the constraints")
        self.g -= self.rhs
        return self.g

    def jacobianstructure(self):
        return self.jr, self.jc

    def jacobian(self, x):
        if not self._fn["eval_jac_g"](self.obj, self._ptr(x), self.n, self._pjac, self.nj):
            self._fail("the Jacobian")
        return self.jac

    def hessianstructure(self):
        return self.hr, self.hc

    def hessian(self, x, lam, obj_factor):
        if not self._fn["eval_hes_lag"](self.obj, self._ptr(x), self.n, self._ptr(lam), self.m, self._phes,
                                        self.nh, float(obj_factor)):
            self._fail("the Hessian")
        return self.hes

    def intermediate(self, alg_mod, iter_count, *args):
        self.iterations = iter_count
        return True


class PynumeroBackend:
    """Persistent warm-started solver of an :class:`NMPCProblem` (module doc)."""

    name = "pynumero-cyipopt"

    def __init__(self, problem: NMPCProblem, solver: str = "cyipopt", options: dict | None = None):
        self.problem = problem
        self.options = ipopt_options(True, options)
        d = problem.design
        self.vehicle = d.spec.vehicle
        N = problem.N
        t0 = time.perf_counter()
        nx, nu = problem.nx, problem.model.nu
        m = build_model(problem, np.zeros(nx), 0.0, yaw_variable=True)
        self.pyomo_model = m
        nlp = PyomoNLP(m)
        self.nlp = nlp
        asl = nlp._asl
        self.n, self.m = nlp.n_primals(), nlp.n_constraints()
        xl, xu = np.zeros(self.n), np.zeros(self.n)
        gl, gu = np.zeros(self.m), np.zeros(self.m)
        asl.get_x_lower_bounds(xl)
        asl.get_x_upper_bounds(xu)
        asl.get_g_lower_bounds(gl)
        asl.get_g_upper_bounds(gu)
        self.xl, self.xu = xl, xu
        rhs = np.zeros(self.m)
        eq = gl == gu
        rhs[eq] = gl[eq]
        self.gl, self.gu = gl - rhs, gu - rhs
        self.cb = _Callbacks(asl, self.n, self.m, rhs)
        order = {id(v): k for k, v in enumerate(nlp.get_pyomo_variables())}
        self.ix = np.array([[order[id(m.x[i, j])] for j in range(nx)] for i in range(N + 1)])
        self.iu = np.array([[order[id(m.u[i, l])] for l in range(nu)] for i in range(N)])
        self.ipsi = order[id(m.psi)]
        cons = nlp.get_pyomo_constraints()
        corder = {id(c): k for k, c in enumerate(cons)}
        self.iinit = np.array([corder[id(m.initial[j])] for j in range(nx)])
        self.iyaw = corder[id(m.yaw)]
        self.idyn = np.array([[corder[id(m.dynamics[i, j])] for j in range(nx)] for i in range(N)])
        self.x_start = nlp.init_primals().copy()
        self.prob = cyipopt.Problem(n=self.n, m=self.m, problem_obj=self.cb, lb=xl, ub=xu, cl=self.gl, cu=self.gu)
        for k, v in self.options.items():
            self.prob.add_option(k, v)
        self.reset()
        #: one-off set-up time (model, NL interface, index maps), before the first measurement
        self.setup_s = time.perf_counter() - t0

    def reset(self) -> None:
        """Drop the warm start: the next solve starts cold."""
        self.lam, self.zl, self.zu = None, None, None
        self.last_x = None
        self._cold_options_set = False

    def _shift(self, x_k, psi):
        """Primal and dual start: the previous plan and multipliers shifted by one stage
        (:mod:`..warmstart`); the costate of stage 1 becomes that of the initial constraint."""
        z = self.last_x.copy()
        Xs, Us = shift_plan(z[self.ix], z[self.iu], psi, self.problem)
        z[self.ix] = Xs
        z[self.iu] = Us
        z[self.ix[0]] = x_k
        z[self.ipsi] = psi
        lam = self.lam.copy()
        lam[self.iinit] = self.lam[self.idyn[0]]
        lam[self.idyn] = shift_sequence(self.lam[self.idyn])
        zl, zu = self.zl.copy(), self.zu.copy()
        zl[self.iu] = shift_sequence(self.zl[self.iu])
        zu[self.iu] = shift_sequence(self.zu[self.iu])
        return z, lam, zl, zu

    def _set_cold(self, cold: bool) -> None:
        """Switch IPOPT between its cold-start options (first solve) and the warm-start ones."""
        if cold == self._cold_options_set:
            return
        for k, v in IPOPT_COLD.items():
            self.prob.add_option(k, v if cold else self.options[k])
        self._cold_options_set = cold

    def solve(self, x, psi: float = 0.0, guess=None) -> SolveResult:
        t0 = time.perf_counter()
        x = np.asarray(x, float)
        rhs = self.cb.rhs
        rhs[self.iinit] = x
        rhs[self.iyaw] = psi
        warm = self.last_x is not None and guess is None
        if warm:
            z0, lam0, zl0, zu0 = self._shift(x, psi)
        else:
            z0 = self.x_start.copy()
            X0, U0 = cold_start(self.problem, x, psi) if guess is None else guess
            z0[self.ix], z0[self.iu] = X0, U0
            z0[self.ix[0]] = x
            z0[self.ipsi] = psi
        self._set_cold(not warm)
        prob = self.prob
        self.cb.iterations = 0
        t1 = time.perf_counter()
        try:
            if warm:
                sol, info = prob.solve(z0, lagrange=lam0, zl=zl0, zu=zu0)
            else:
                sol, info = prob.solve(z0)
        except Exception as exc:       # a crashed solve is reported, never used
            t2 = time.perf_counter()
            pr = self.problem
            return SolveResult(False, "crashed", int(self.cb.iterations), np.full((pr.N, pr.model.nu), np.nan),
                               np.full((pr.N + 1, pr.nx), np.nan), prepare_s=t1 - t0, solve_s=t2 - t1,
                               message=f"{type(exc).__name__}: {exc}")
        t2 = time.perf_counter()
        status = ipopt_status(info["status"])
        success = status in SUCCESS
        X, U = sol[self.ix], sol[self.iu]
        if success:
            self.last_x, self.lam = sol.copy(), np.asarray(info["mult_g"]).copy()
            self.zl, self.zu = np.asarray(info["mult_x_L"]).copy(), np.asarray(info["mult_x_U"]).copy()
        msg = info["status_msg"]
        msg = msg.decode() if isinstance(msg, bytes) else str(msg)
        return SolveResult(success, status, int(self.cb.iterations), U, X,
                           value=float(info["obj_val"]) if success else float("nan"), prepare_s=t1 - t0,
                           solve_s=t2 - t1, message=msg)


