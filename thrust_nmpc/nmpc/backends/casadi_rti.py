"""The real-time iteration (``casadi_sqp_rti``, :class:`RtiBackend`): one SQP iteration per step,
split in two phases (Diehl's RTI scheme):

* *preparation* — :meth:`RtiBackend.prepare`, i.e. ``NMPCSolver.prepare()``, called after a step
  while waiting for the next measurement: shift the last plan and multipliers, linearise the NLP
  there (and the QP data's sensitivities to the parameters (x_k, ψ)), set up the QP;
* *feedback* — :meth:`RtiBackend.solve` when the measurement arrives: the initial-value embedding
  enters the new (x_k, ψ) into the prepared QP through those sensitivities (exact for x_k, which
  enters linearly; first order in ψ), HPIPM solves it, and the full step is the new plan.  When
  ``prepare`` was not called, ``solve`` prepares first (its time is then ``prepare_s``).

The first step (and the first after ``reset``, a failed step, or with a ``guess``) is a converged
SQP solve (:mod:`.casadi_sqp`).  An RTI step is not converged: it reports the status ``"rti"``,
which counts as a success only for this backend (:func:`..result.succeeded` with
``realtime=True``), and only when HPIPM solved its QP; a QP that HPIPM did not solve fails the step
(:func:`~.hpipm.hpipm_status`), and when the plan's NLP infeasibility exceeds ``rti.max_defect``
the step goes on with a converged solve from the RTI plan (a slower step, never an unchecked one).
A persistent path only: an RTI step needs the previous step's plan and multipliers.  The feedback
QP, the fallbacks and what was measured: docs/solvers.md, "The real-time iteration".
"""

from __future__ import annotations

import logging
import time

import numpy as np

from ..problem import NMPCProblem
from ..result import succeeded
from .casadi_nlp import casadi_module
from .casadi_sqp import SqpBackend, qp_options
from .compiled_nlp import NLPSolution
from .fastcall import FastCall
from .hpipm import hpipm_status
from .interruptible import interruptible, raise_if_interrupted
from .kkt import lagrangian
from .sqp_options import CONVEXIFY

__all__ = ["RtiBackend"]

log = logging.getLogger(__name__)


class RtiBackend(SqpBackend):
    """``casadi_sqp_rti``: one real-time SQP iteration per step (module doc).

    Its feedback QP is the converged path's stage-wise QP whenever that exists (the **direct**
    path): :class:`~.stagewise_sqp.StagewiseSQP`'s QP-data function evaluated at the prepared
    linearisation point, its persistent :class:`~.hpipm.OcpQP` hot-started from the shifted
    multipliers, and the initial-value embedding added to the QP's arrays in place
    (:meth:`~.stagewise_sqp.StagewiseSQP.embedding`).  Without it (``direct=False``, the
    ``"convexified"`` Hessian, an NLP that is not stage-wise, no loadable HPIPM), and for a step
    whose direct QP HPIPM does not solve, the QP goes to CasADi's ``conic("hpipm")`` on the same
    linearisation (with the exact Hessian: once more with the convexified one when that fails).
    The linearisations, the QPs and the plan check are CasADi functions called through
    :class:`~.fastcall.FastCall` buffers that share their arrays, so a step moves no data between
    Python and CasADi but the measurement and the plan."""

    name = "casadi-sqp-rti"
    realtime = True

    def __init__(self, problem: NMPCProblem, solver: str = "casadi_sqp_rti", options: dict | None = None):
        t0 = time.perf_counter()
        super().__init__(problem, "casadi_sqp", options)
        ca = casadi_module()
        c = self.compiled
        nlp = c.nlp
        self.max_defect = float(c.own["rti.max_defect"])
        nw, ng, npar = nlp.w.shape[0], nlp.g.shape[0], nlp.p.shape[0]
        lam_g = ca.SX.sym("lam_g", ng)
        L = lagrangian(nlp, c.hessian if c.hessian == "gauss-newton" else "exact", 1.0, lam_g)
        H, gradL = ca.hessian(L, nlp.w)
        H = ca.project(H, H.sparsity() + ca.Sparsity.diag(nw))   # with its diagonal, as convexify's
        J = ca.jacobian(nlp.g, nlp.w)
        # the CasADi-conic path's linearisation: H, ∇f, J, g and the sensitivities ∂g/∂p,
        # ∂(∇_w L)/∂p (dense, column-major)
        self._lin = FastCall(ca.Function("rti_prepare", [nlp.w, nlp.p, lam_g], [
            H, ca.gradient(nlp.f, nlp.w), J, nlp.g, ca.densify(ca.jacobian(nlp.g, nlp.p)),
            ca.densify(ca.jacobian(gradL, nlp.p))]), rebind=False)
        self._Jp = self._lin.res[4].reshape(npar, ng).T
        self._Hwp = self._lin.res[5].reshape(npar, nw).T
        viol = ca.fmax(ca.mmax(ca.fmax(nlp.lbg - nlp.g, nlp.g - nlp.ubg)), 0) if ng else ca.SX(0)
        self._fg = FastCall(ca.Function("rti_check", [nlp.w, nlp.p], [nlp.f, viol]), rebind=False)   # the plan's value, NLP infeasibility
        self._qp = FastCall(ca.conic("rti_qp", "hpipm", {"h": H.sparsity(), "a": J.sparsity()},
                                     qp_options(nlp, c.hpipm_opts)))
        self._qp.bind_arg(2, self._lin.res[2])          # the QP's constraint matrix is J
        self._qp_wall = 0.0
        self._convexify = None
        if c.hessian != "gauss-newton":
            Hm = ca.MX.sym("H", H.sparsity())
            self._convexify = FastCall(ca.Function("rti_convexify", [Hm], [ca.convexify(Hm, {
                "strategy": CONVEXIFY["convexify_strategy"], "margin": CONVEXIFY["convexify_margin"]})]))
            self._convexify.bind_arg(0, self._lin.res[0])
        self._always_convex = c.hessian == "convexified"
        self._free = np.flatnonzero(~np.isfinite(nlp.lbx) & ~np.isfinite(nlp.ubx))
        # the direct path: the stage-wise QP's fields that the embedding moves, their
        # sensitivities (rows: the field's entries, columns: p) and their values at the prepared point
        self.direct = False
        self._emb = []
        if c.stagewise is not None:
            sw = c.stagewise
            try:
                emb, names = sw.embedding()
            except ValueError as exc:
                log.warning("casadi_sqp_rti: the direct HPIPM QP is not available (%s); CasADi's HPIPM "
                            "interface solves every feedback QP", exc)
            else:
                for i in range(3):                          # (w, p, λ_g): the QP-data function's inputs
                    emb.bind_arg(i, sw.fun.arg[i])
                self._embedding = emb
                self._emb = [(sw.qp.data[f], emb.res[i].reshape(npar, -1).T, np.zeros(sw.qp.data[f].size))
                             for i, f in enumerate(names)]
                self.direct = True
        self.timings: dict = {}
        self.setup_s = time.perf_counter() - t0

    def reset(self) -> None:
        super().reset()
        self._prepared = False
        self._converge_next = False
        self._psi = 0.0

    # ------------------------------------------------------------------ preparation
    def prepare(self, psi: float | None = None) -> float:
        """The preparation phase for the next measurement (module doc): shift, linearise, set up
        the QP at the yaw ``psi`` (default: the last measured one).  Returns its wall time; does
        nothing (0.0) before the first converged solve."""
        t0 = time.perf_counter()
        if self._X is None or self._converge_next:
            self._prepared = False
            return 0.0
        psi = self._psi if psi is None else float(psi)
        w, lam_g, lam_x, x_pred = self._shifted(psi)
        t1 = time.perf_counter()
        pval = self._parameters(x_pred, psi).copy()      # linearised at the predicted measurement
        if self.direct:
            self._prepare_direct(w, pval, lam_g, lam_x)
        else:
            self._prepare_conic(w, pval, lam_g)
        self._w_lin, self._p_lin, self._lam_lin, self._prepared = w, pval, (lam_g, lam_x), True
        t2 = time.perf_counter()
        self.timings = {"prepare: shift (Python)": t1 - t0, "prepare: linearisation (CasADi)": t2 - t1}
        return t2 - t0

    def _prepare_direct(self, w, pval, lam_g, lam_x) -> None:
        """The stage-wise QP at (w, p, λ): its data straight into HPIPM's arrays, the hot start, and
        the embedding's sensitivities (:meth:`~.stagewise_sqp.StagewiseSQP.embedding`)."""
        sw = self.compiled.stagewise
        a = sw.fun.arg
        a[0][:], a[1][:], a[2][:], a[3][:] = w, pval, lam_g, lam_x
        a[3][sw._free] = 0.0                         # no bound, no multiplier
        sw.fun()
        self._embedding()
        for arr, _, base in self._emb:
            base[:] = arr

    def _prepare_conic(self, w, pval, lam_g) -> None:
        """The linearisation of the CasADi-conic path at (w, p, λ_g) and its QP's fixed parts."""
        nlp, lin, qa = self.compiled.nlp, self._lin, self._qp.arg
        lin.arg[0][:], lin.arg[1][:], lin.arg[2][:] = w, pval, lam_g
        lin()
        if self._always_convex:
            self._convexify()
            qa[0][:] = self._convexify.res[0]
        else:
            qa[0][:] = lin.res[0]
        g = lin.res[3]
        self._lba0, self._uba0 = nlp.lbg - g, nlp.ubg - g
        np.subtract(nlp.lbx, w, out=qa[5])
        np.subtract(nlp.ubx, w, out=qa[6])

    # ------------------------------------------------------------------ feedback
    def solve(self, x: np.ndarray, psi: float, guess=None):
        if guess is not None or self._X is None or self._converge_next:
            res = super().solve(x, psi, guess)        # a converged SQP solve (module doc)
            self._converge_next, self._psi, self._prepared = not res.success, psi, False
            return res
        t0 = time.perf_counter()
        prepare_s = self.prepare(psi) if not self._prepared else 0.0
        timings = dict(self.timings) if prepare_s else {}
        self._prepared, self._psi = False, psi
        t1 = time.perf_counter()
        pval = self._parameters(x, psi)
        dp = pval - self._p_lin                  # the initial-value embedding (module doc)
        try:
            with interruptible() as interrupt:
                if self.direct:
                    st, note, w, lam_g, lam_x = self._feedback_direct(dp)
                    if not st["success"]:             # CasADi's HPIPM interface on the same linearisation
                        first = st
                        self._prepare_conic(self._w_lin, self._p_lin, self._lam_lin[0])
                        st, note, w, lam_g, lam_x = self._feedback_conic(dp)
                        note = (f" through CasADi's HPIPM interface{note}; the direct HPIPM QP: status "
                                f"{first['return_status']} after {first['iter_count']} iterations")
                else:
                    st, note, w, lam_g, lam_x = self._feedback_conic(dp)
                t3 = time.perf_counter()
                fg = self._fg
                fg.arg[0][:], fg.arg[1][:] = w, pval
                fg()
        except Exception as exc:        # a crashed solve is reported, never used
            self._converge_next = True
            raise_if_interrupted(interrupt)
            return self._crashed(exc, t1 - t0, time.perf_counter() - t1)
        raise_if_interrupted(interrupt)
        f, defect = float(fg.res[0][0]), float(fg.res[1][0])
        iters = int(st.get("iter_count", -1))
        message = f"RTI: HPIPM status {st.get('return_status')} after {iters} iterations{note}; NLP infeasibility {defect:.2g}"
        if not st.get("success", False):
            status = hpipm_status(st.get("return_status"))
        elif st.get("stand_in", False) or not np.all(np.isfinite(w)):
            status, message = "numerical_error", message + "; the step reached HPIPM's stand-in for an infinite bound"
        else:
            status = "rti"
        sol = NLPSolution(False, status, w, lam_g, lam_x, f, 1, message, st)
        if status == "rti" and defect > self.max_defect:       # the linearisation is off: converge
            with interruptible() as interrupt:
                conv = self.compiled.solve(w, pval, lam_g, lam_x)
            raise_if_interrupted(interrupt)
            sol = conv._replace(iterations=1 + max(conv.iterations, 0),
                                message=message + f" > rti.max_defect = {self.max_defect:g}: converged SQP from "
                                        f"the RTI plan: {conv.message}")
            ok = conv.ok
        else:
            ok = succeeded(status, realtime=True)
        sol = sol._replace(ok=ok)
        self._converge_next = not ok
        t4 = time.perf_counter()
        hp = float(st.get("t_wall_solver", 0.0))
        timings.update({"feedback: QP set-up (Python)": st["setup_s"], "feedback: QP (HPIPM)": hp})
        if "interface_s" in st:
            timings["feedback: QP call overhead (CasADi interface)"] = st["interface_s"]
        timings["feedback: plan check and result"] = t4 - t3
        self.timings = timings
        return self._result(sol, x, t1 - t0, t4 - t1, success=ok)      # t1 - t0: preparation (when here) and set-up

    def _feedback_direct(self, dp: np.ndarray):
        """The direct feedback QP: the embedding added to the prepared stage-wise QP's arrays in
        place, HPIPM hot-started from the prepared point (:meth:`~.stagewise_sqp.StagewiseSQP.solve_qp`), the
        plan (w, λ_g, λ_x) from its solution.  Returns (statistics, note, w, λ_g, λ_x)."""
        t0 = time.perf_counter()
        sw = self.compiled.stagewise
        for arr, S, base in self._emb:
            np.add(base, S @ dp, out=arr)
        sw.hot_start(sw.fun.res[2])
        t1 = time.perf_counter()
        code, n = sw.solve_qp()
        t2 = time.perf_counter()
        w, (lam_g, lam_x) = self._w_lin.copy(), (m.copy() for m in self._lam_lin)
        lam_x[sw._free] = 0.0
        if code == 0:
            sw.read_step(w, lam_g, lam_x)
        st = {"return_status": code, "iter_count": n, "success": code == 0, "t_wall_solver": t2 - t1,
              "setup_s": t1 - t0}
        return st, " (direct, hot-started)", w, lam_g, lam_x

    def _feedback_conic(self, dp: np.ndarray):
        """The feedback QP through CasADi's HPIPM interface on the prepared linearisation (the
        embedding through ∂g/∂p and ∂(∇_w L)/∂p).  Returns (statistics, note, w, λ_g, λ_x)."""
        t0 = time.perf_counter()
        corr = self._Jp @ dp
        qa = self._qp.arg
        np.subtract(self._lba0, corr, out=qa[3])
        np.subtract(self._uba0, corr, out=qa[4])
        np.add(self._lin.res[1], self._Hwp @ dp, out=qa[1])
        t1 = time.perf_counter()
        st, note = self._solve_qp()
        t2 = time.perf_counter()
        qr = self._qp.res                    # x cost lam_a lam_x
        dw = qr[0]
        st["stand_in"] = bool(self._free.size and np.max(np.abs(dw[self._free])) >= 0.5 * self.compiled.inf)
        st["setup_s"] = t1 - t0
        st["interface_s"] = t2 - t1 - float(st.get("t_wall_solver", 0.0))
        return st, note, self._w_lin + dw, qr[2].copy(), qr[3].copy()

    def _qp_stats(self) -> dict:
        """The QP's statistics, its wall time per call (CasADi accumulates it over buffer calls)."""
        st = self._qp.stats()
        total = float(st.get("t_wall_solver", 0.0))
        st["t_wall_solver"], self._qp_wall = total - self._qp_wall, total
        return st

    def _solve_qp(self):
        """HPIPM on the prepared QP; with the exact Hessian, a QP that HPIPM does not solve is
        solved once more with the convexified Hessian."""
        self._qp()
        st = self._qp_stats()
        if st.get("success", False) or self._convexify is None or self._always_convex:
            return st, ""
        first = st.get("return_status")
        self._convexify()
        self._qp.arg[0][:] = self._convexify.res[0]
        self._qp()
        return self._qp_stats(), f" (with the convexified Hessian; exact: HPIPM status {first})"


