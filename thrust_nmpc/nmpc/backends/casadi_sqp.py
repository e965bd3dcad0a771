"""The converged SQP with HPIPM (``casadi_sqp``): :class:`SqpBackend` and its compiled NLP
:class:`CompiledSQP`.

Every step converges.  Warm steps (a start with multipliers: the shift of the last solution) go to
the direct HPIPM SQP (:class:`~.stagewise_sqp.StagewiseSQP`); cold starts (the first step, after
``reset`` or a failure, a restart's guess), and a warm step that the direct SQP does not converge
within ``direct.max_qp`` QPs or whose QP HPIPM does not solve, go to CasADi's ``sqpmethod`` with
CasADi's HPIPM interface, from the same start (its line search globalises what full steps may not).
Option ``direct=False`` gives every step to sqpmethod; the ``"convexified"`` Hessian always uses
it.  The QPs' structure is the problem's (:class:`~.casadi_nlp.CasadiNLP` with ``layout="ocp"``);
a solve counts only when its end point passes the KKT check (:mod:`.kkt`).  Options:
:mod:`.sqp_options`.  The real-time variant: :mod:`.casadi_rti`.  Why an SQP, the Hessians, the
tolerances and what was measured: docs/solvers.md.
"""

from __future__ import annotations

import logging

import numpy as np

from ..defaults import HPIPM_INF
from ..problem import NMPCProblem
from ..result import SUCCESS
from . import hpipm as _hpipm
from .casadi import CompiledBackend
from .casadi_nlp import CasadiNLP, casadi_module
from .compiled_nlp import CompiledNLP, NLPSolution
from .fastcall import FastCall
from .ipopt import status_from_name
from .kkt import kkt_function, lagrangian
from .sqp_options import CONVEXIFY, split_options
from .stagewise_sqp import StagewiseSQP

__all__ = ["CompiledSQP", "SqpBackend", "qp_options", "sqp_status"]

log = logging.getLogger(__name__)


def sqp_status(native) -> str:
    """Normalised status of what the SQP paths report: an HPIPM return code (an int: a QP of the
    direct SQP or of a real-time iteration) or sqpmethod's return-status name (IPOPT's names)."""
    if isinstance(native, (int, np.integer)):
        return _hpipm.hpipm_status(native)
    return status_from_name(str(native))


def qp_options(nlp: CasadiNLP, hpipm: dict) -> dict:
    """CasADi ``conic("hpipm")`` options: the OCP structure of ``nlp`` (module doc) and HPIPM's."""
    hp = dict(hpipm)
    inf = float(hp.pop("inf", HPIPM_INF))
    N, nu = nlp.N, nlp.nu
    return {"N": N, "nx": nlp.stage_nx, "nu": [nu] * N + [0], "ng": nlp.stage_rows, "inf": inf,
            "hpipm": hp, "print_problem": False, "print_time": False, "error_on_fail": False}



class CompiledSQP(CompiledNLP):
    """sqpmethod + HPIPM on a :class:`CasadiNLP` in the OCP layout, and the direct HPIPM SQP for
    warm steps (module doc)."""

    layout = "ocp"

    def make_solver(self, plugin: str, options: dict, warm: bool):
        ca = casadi_module()
        nlp = self.nlp
        if not nlp.staged:
            raise ValueError("casadi_sqp needs a thrust_nmpc NMPC model (stage-wise x, u)")
        sqp, hp, own = split_options(options)
        self.sqp_opts, self.hpipm_opts, self.own = sqp, hp, own
        self.tol_pr, self.tol_compl = float(sqp["tol_pr"]), float(own["tol_compl"])
        self.inf = float(hp.get("inf", HPIPM_INF))
        self.hessian = own["hessian"]
        self._convexified = None
        self._kkt = kkt_function(nlp, self.inf)
        self.stagewise = None
        if own["direct"] and self.hessian != "convexified" and _hpipm.available():
            try:
                self.stagewise = StagewiseSQP(nlp, self.hessian, hp, self.tol_pr, float(sqp["tol_du"]),
                                              self.tol_compl, own["direct.max_qp"], own["direct.hot_iter_max"])
            except (ValueError, RuntimeError, OSError) as exc:      # not stage-wise, another HPIPM build
                log.warning("casadi_sqp: the direct HPIPM SQP is not available (%s); sqpmethod solves every step",
                            exc)
        opts = self._sqp_options(self.hessian)
        return ca.nlpsol("S", "sqpmethod", nlp.nlp_dict(), opts)

    def ready(self) -> None:
        self._checks = {id(self.call): self._checker(self.call)}

    def _checker(self, call: FastCall) -> FastCall:
        """The KKT check reading a solver's output buffers (x, g, λ_g, λ_x) directly."""
        k = FastCall(self._kkt, rebind=False)
        for i, j in enumerate((0, 2, 4, 3)):          # nlpsol outputs: x f g lam_x lam_g lam_p
            k.bind_arg(i, call.res[j])
        return k

    def _sqp_options(self, hessian: str) -> dict:
        ca = casadi_module()
        nlp = self.nlp
        opts = {**self.sqp_opts, "qpsol": "hpipm", "qpsol_options": qp_options(nlp, self.hpipm_opts),
                "error_on_fail": False}
        if hessian == "convexified":
            opts.update(CONVEXIFY)
        elif hessian == "gauss-newton":
            lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", nlp.g.shape[0])
            H = ca.hessian(lagrangian(nlp, hessian, lam_f, lam_g), nlp.w)[0]
            opts["hess_lag"] = ca.Function("nlp_hess_l", [nlp.w, nlp.p, lam_f, lam_g], [H],
                                           ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
        return opts

    @property
    def convexified(self) -> FastCall:
        """The SQP with the convexified Hessian (the exact Hessian's fallback), built on first use."""
        if self._convexified is None:
            ca = casadi_module()
            S = ca.nlpsol("S_convexified", "sqpmethod", self.nlp.nlp_dict(), self._sqp_options("convexified"))
            self._convexified = FastCall(S)
            self._checks[id(self._convexified)] = self._checker(self._convexified)
            a, nlp = self._convexified.arg, self.nlp
            a[2][:], a[3][:], a[4][:], a[5][:] = nlp.lbx, nlp.ubx, nlp.lbg, nlp.ubg
        return self._convexified

    def _run(self, call: FastCall, w0, pval, lam_g0, lam_x0) -> NLPSolution:
        try:
            st, w, f, _, lam_x, lam_g = self.run(call, w0, pval, lam_g0, lam_x0)
        except RuntimeError as exc:          # e.g. a function evaluation that fails
            return NLPSolution(False, "numerical_error", w0, lam_g0, lam_x0, float("nan"), -1,
                               "sqpmethod: " + str(exc).strip().splitlines()[-1], {})
        name = str(st.get("return_status", ""))
        status = status_from_name(name, bool(st.get("success", False)))
        sol = NLPSolution(status in SUCCESS, status, w, lam_g, lam_x, f, int(st.get("iter_count", -1)), name, st)
        if sol.ok:
            check = self._checks[id(call)]
            check()
            pr, co = float(check.res[0][0]), float(check.res[1][0])
            if pr > self.tol_pr or co > self.tol_compl:
                sol = sol._replace(ok=False, status="numerical_error",
                                   message=f"{name}, but the KKT check failed: primal infeasibility {pr:.2g} "
                                           f"(tol {self.tol_pr:g}), complementarity {co:.2g} (tol {self.tol_compl:g})")
        return sol

    def solve(self, w0, pval, lam_g0=None, lam_x0=None) -> NLPSolution:
        """A warm start (multipliers given) goes to the direct HPIPM SQP first; a cold start, and a
        warm one that it does not converge, to sqpmethod (module doc)."""
        direct = None
        if self.stagewise is not None and lam_g0 is not None:
            direct = self.stagewise.solve(w0, pval, lam_g0, lam_x0)
            if direct.ok:
                return direct
        sol = self._sqpmethod(w0, pval, lam_g0, lam_x0)
        if direct is None:
            return sol
        return sol._replace(iterations=direct.iterations + max(sol.iterations, 0),
                            message=f"{direct.message}; sqpmethod from the same start: {sol.message}")

    def _sqpmethod(self, w0, pval, lam_g0=None, lam_x0=None) -> NLPSolution:
        sol = self._run(self.call, w0, pval, lam_g0, lam_x0)
        if sol.ok or self.hessian != "exact":
            return sol
        second = self._run(self.convexified, w0, pval, lam_g0, lam_x0)
        return second._replace(iterations=max(sol.iterations, 0) + max(second.iterations, 0),
                               message=f"exact-Hessian SQP failed ({sol.status}: {sol.message}); "
                                       f"convexified Hessian: {second.message}")


class SqpBackend(CompiledBackend):
    """``casadi_sqp``'s persistent path: the converged SQP (module doc)."""

    name = "casadi-sqp"
    compiled_class = CompiledSQP

    def __init__(self, problem: NMPCProblem, solver: str = "casadi_sqp", options: dict | None = None):
        super().__init__(problem, "casadi_sqp", dict(options or {}))


