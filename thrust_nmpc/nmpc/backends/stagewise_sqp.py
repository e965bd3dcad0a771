"""The direct HPIPM SQP (:class:`StagewiseSQP`): the converged SQP's warm steps without CasADi's
sqpmethod — full Newton steps whose stage-wise QPs HPIPM solves directly (:mod:`.hpipm`: its
workspace created once, only the real bounds, hot-started from the current multipliers), converged
when the KKT check (:mod:`.kkt`) passes.  Why and how: docs/solvers.md, "The direct HPIPM SQP"."""

from __future__ import annotations

import time

import numpy as np

from ..defaults import HPIPM_INF
from . import hpipm as _hpipm
from .casadi_nlp import CasadiNLP, casadi_module
from .compiled_nlp import NLPSolution
from .fastcall import FastCall
from .kkt import kkt_function, lagrangian

__all__ = ["StagewiseSQP"]


class StagewiseSQP:
    """The converged SQP's warm steps without sqpmethod: full Newton steps whose QPs HPIPM solves
    directly (:class:`~.hpipm.OcpQP`: workspace created once, only the real bounds, hot-started
    from the current multipliers), converged when the KKT check passes — stationarity
    ‖∇f + Jᵀλ_g + λ_x‖∞ ≤ ``sqp.tol_du``, primal infeasibility ≤ ``sqp.tol_pr``, complementarity
    ≤ ``tol_compl`` (:func:`kkt_function`), with the last QP's multipliers: sqpmethod's test and
    thrust_nmpc's check together, evaluated before every QP, so a start that passes it costs no QP
    (docs/solvers.md).

    One CasADi function evaluates, at (w, p, λ_g, λ_x), that check, the objective, the QP in
    HPIPM's stage-wise form (its blocks written straight into the arrays HPIPM reads; blocks that
    are constant, e.g. A of (2) and the state block Q of (8), computed once) and the hot start (the
    slacks of every bound and row at the current point, the multipliers split by side).  A QP that
    the hot start does not solve within ``hot_iter_max`` iterations is solved again from HPIPM's own
    initial point.  Raises ``ValueError`` when the NLP is not stage-wise (a row or a Hessian entry
    coupling two stages)."""

    FIELDS = ("A", "B", "b", "Q", "S", "R", "q", "r", "lbx", "ubx", "lbu", "ubu", "C", "D", "lg", "ug")

    def __init__(self, nlp: CasadiNLP, hessian: str, hpipm: dict, tol_pr: float, tol_du: float,
                 tol_compl: float, max_qp: int, hot_iter_max: int):
        ca = casadi_module()
        if hessian not in ("exact", "gauss-newton"):
            raise ValueError(f"the direct HPIPM SQP has no {hessian!r} Hessian")
        self.tol = (float(tol_pr), float(tol_du), float(tol_compl))
        self.max_qp, self.hot_iter_max = int(max_qp), int(hot_iter_max)
        N = nlp.N
        w, g, p = nlp.w, nlp.g, nlp.p
        nw, ng = w.shape[0], g.shape[0]
        lam_g, lam_x = ca.SX.sym("lam_g", ng), ca.SX.sym("lam_x", nw)
        L = lagrangian(nlp, hessian, 1.0, lam_g)
        H, gradL = ca.hessian(L, w)
        J = ca.jacobian(g, w)
        gf = ca.gradient(nlp.f, w)
        self._sym = (w, p, lam_g, ca.gradient(L, w))  # for the RTI's embedding (the Hessian's Lagrangian)
        if hessian == "gauss-newton":
            gradL = gf + ca.mtimes(J.T, lam_g)
        # stages: u(k) for k < N, x(k) for k >= 1 (x(0) eliminated); gap rows of k; rows of stage k
        iu = [[int(i) for i in nlp.iu[k]] for k in range(N)] + [[]]
        ix = [[]] + [[int(i) for i in nlp.ix[k - 1]] for k in range(1, N + 1)]
        gap = [[r for r, t in enumerate(nlp.tags) if t[0] == "dynamics" and t[1] == k] for k in range(N)]
        rows = [[r for r, t in enumerate(nlp.tags) if t[0] != "dynamics" and t[1] == k] for k in range(N + 1)]
        self._check_stagewise(H, J, iu, ix, gap, rows)
        lbx, ubx, lbg, ubg = nlp.lbx, nlp.ubx, nlp.lbg, nlp.ubg
        fin = np.isfinite
        idxbu = [[i for i, v in enumerate(iu[k]) if fin(lbx[v]) or fin(ubx[v])] for k in range(N + 1)]
        idxbx = [[i for i, v in enumerate(ix[k]) if fin(lbx[v]) or fin(ubx[v])] for k in range(N + 1)]
        bvar = [[iu[k][i] for i in idxbu[k]] + [ix[k][i] for i in idxbx[k]] for k in range(N + 1)]
        dims = _hpipm.OcpDims(tuple(len(i) for i in ix), tuple(len(i) for i in iu), tuple(map(tuple, idxbx)),
                              tuple(map(tuple, idxbu)), tuple(len(r) for r in rows))
        block = lambda M, r, c: ca.vec(ca.densify(M[r, c])) if r and c else ca.SX(0, 1)  # noqa: E731
        # per variable and per row: the QP's bounds (0 on an absent side, which HPIPM's mask drops),
        # and the hot start's slacks at ux = 0 (1 on an absent side) and multipliers by side
        dm = lambda a: ca.DM(np.asarray(a, float))  # noqa: E731
        fl_w, fu_w, fl_g, fu_g = fin(lbx), fin(ubx), fin(lbg), fin(ubg)
        lb_w, ub_w = dm(fl_w) * (dm(np.where(fl_w, lbx, 0)) - w), dm(fu_w) * (dm(np.where(fu_w, ubx, 0)) - w)
        lb_g, ub_g = dm(fl_g) * (dm(np.where(fl_g, lbg, 0)) - g), dm(fu_g) * (dm(np.where(fu_g, ubg, 0)) - g)
        slack = ca.vertcat(dm(~fl_w) - lb_w, dm(~fl_g) - lb_g, ub_w + dm(~fu_w), ub_g + dm(~fu_g))
        sides = ca.vertcat(ca.fmax(-lam_x, 0), ca.fmax(-lam_g, 0), ca.fmax(lam_x, 0), ca.fmax(lam_g, 0))
        pick = lambda e, idx: e[idx] if idx else ca.SX(0, 1)  # noqa: E731
        parts = {f: [] for f in self.FIELDS}
        bu = [iu[k][i] for k in range(N + 1) for i in idxbu[k]]
        bx = [ix[k][i] for k in range(N + 1) for i in idxbx[k]]
        allrows = [r for rs in rows for r in rs]
        parts.update({"lbu": [pick(lb_w, bu)], "ubu": [pick(ub_w, bu)], "lbx": [pick(lb_w, bx)],
                      "ubx": [pick(ub_w, bx)], "lg": [pick(lb_g, allrows)], "ug": [pick(ub_g, allrows)]})
        scale, hot_idx = [], []
        for k in range(N + 1):
            if k < N:
                I1 = J[gap[k], ix[k + 1]]
                if ca.depends_on(I1, ca.vertcat(w, p)):
                    raise ValueError(f"the gap rows of stage {k} are not x(k+1) - F(x(k), u(k))")
                I1 = np.array(ca.evalf(ca.densify(I1)))
                sk = np.diag(I1)
                if not (np.array_equal(I1, np.diag(sk)) and np.all(np.abs(sk) == 1)):
                    raise ValueError(f"the gap rows of stage {k} are not x(k+1) - F(x(k), u(k))")
                Jk = ca.diag(ca.DM(-1.0 / sk)) @ J[gap[k], :]
                parts["A"].append(block(Jk, list(range(len(gap[k]))), ix[k]))
                parts["B"].append(block(Jk, list(range(len(gap[k]))), iu[k]))
                parts["b"].append(ca.densify(ca.DM(-1.0 / sk) * g[gap[k]]))
                scale.append(-sk)
            parts["Q"].append(block(H, ix[k], ix[k]))
            parts["S"].append(block(H, iu[k], ix[k]))
            parts["R"].append(block(H, iu[k], iu[k]))
            parts["q"].append(ca.densify(gf[ix[k]]) if ix[k] else ca.SX(0, 1))
            parts["r"].append(ca.densify(gf[iu[k]]) if iu[k] else ca.SX(0, 1))
            parts["C"].append(block(J, rows[k], ix[k]))
            parts["D"].append(block(J, rows[k], iu[k]))
            # HPIPM's layout of stage k's slacks and multipliers: [lb | lg | ub | ug], bounds u then x
            b, r = bvar[k], [nw + i for i in rows[k]]
            hot_idx += b + r + [nw + ng + j for j in b] + [nw + ng + i for i in r]
        t0_lam0 = (pick(slack, hot_idx), pick(sides, hot_idx))
        pr, co = kkt_function(nlp, HPIPM_INF, free_multipliers=False)(w, g, lam_g, lam_x)
        kkt = ca.vertcat(pr, ca.norm_inf(gradL + lam_x), co)
        varying, const = [], {}
        self._exprs = {f: ca.vertcat(*parts[f]) for f in self.FIELDS}
        self._grad_rows = {"q": [i for k in range(N + 1) for i in ix[k]], "r": [i for k in range(N + 1) for i in iu[k]]}
        self._embedding = None
        for f in self.FIELDS:
            e = self._exprs[f]
            if e.is_constant():
                const[f] = np.array(ca.evalf(e), float).ravel()
            else:
                varying.append((f, e))
        gap_all = [r for rs in gap for r in rs]
        pi_scale = np.concatenate(scale) if scale else np.zeros(0)
        # the hot start, written to HPIPM's solution in one go: ux = 0, π from λ of the gap rows, λ, t
        hot = ca.vertcat(ca.DM.zeros(sum(len(iu[k]) + len(ix[k]) for k in range(N + 1))),
                         ca.DM(pi_scale) * lam_g[gap_all] if gap_all else ca.SX(0, 1), t0_lam0[1], t0_lam0[0])
        self.fun = FastCall(ca.Function("sqp_stage_qp", [w, p, lam_g, lam_x],
                                        [kkt, nlp.f, hot] + [e for _, e in varying],
                                        ["w", "p", "lam_g", "lam_x"], ["kkt", "f", "hot"] + [f for f, _ in varying]),
                            rebind=False)
        # the check alone, on the same inputs: the first evaluation after a solve that needed no QP
        self.check = FastCall(ca.Function("sqp_stage_check", [w, p, lam_g, lam_x], [kkt, nlp.f]), rebind=False)
        for i in range(4):
            self.check.bind_arg(i, self.fun.arg[i])
        self._quiet = False                          # the last solve needed no QP
        self.timings: dict = {}
        masks = {}
        for name, idx, var in (("u", idxbu, iu), ("x", idxbx, ix)):
            masks["lb" + name] = [np.array([float(fin(lbx[var[k][i]])) for i in idx[k]]) for k in range(N + 1)]
            masks["ub" + name] = [np.array([float(fin(ubx[var[k][i]])) for i in idx[k]]) for k in range(N + 1)]
        masks["lg"] = [np.array([float(fin(lbg[r])) for r in rows[k]]) for k in range(N + 1)]
        masks["ug"] = [np.array([float(fin(ubg[r])) for r in rows[k]]) for k in range(N + 1)]
        hp = {k: v for k, v in hpipm.items() if k not in ("mode", "inf")}
        mode = str(hpipm.get("mode", "robust"))
        self.cold_iter_max = int(hp.get("iter_max", 50))
        unknown = [k for k in hp if _hpipm.CASADI_NAMES.get(k, k) not in _hpipm.INT_OPTIONS | _hpipm.DOUBLE_OPTIONS]
        self.qp = qp = _hpipm.OcpQP(dims, mode, {k: v for k, v in hp.items() if k not in unknown}, masks)
        self.ignored = unknown                        # CasADi-interface options (e.g. itref_corr_max)
        for f, arr in const.items():
            qp.bind(f, arr)
        for i, (f, _) in enumerate(varying):
            qp.bind(f, self.fun.res[3 + i])
        cat = lambda lists: np.array([i for lst in lists for i in lst], np.intp)  # noqa: E731
        self._ux, self._w_of_ux = qp.index("ux"), cat([iu[k] + ix[k] for k in range(N + 1)])
        self._hot = np.concatenate([self._ux, qp.index("pi"), qp.index("lam"), qp.index("t")])
        self._pi, self._gap, self._pi_scale = qp.index("pi"), cat(gap), pi_scale
        self._lam_lb, self._lam_ub, self._bvar = qp.index("lam_lb"), qp.index("lam_ub"), cat(bvar)
        self._lam_lg, self._lam_ug, self._rows = qp.index("lam_lg"), qp.index("lam_ug"), cat(rows)
        self._free = np.setdiff1d(np.arange(nw), self._bvar)
        self.varying = tuple(f for f, _ in varying)
        self._t_lg, self._t_ug = qp.index("t_lg"), qp.index("t_ug")
        self._row_lower = np.array([bool(fin(lbg[r])) for r in self._rows], bool)
        self._row_upper = np.array([bool(fin(ubg[r])) for r in self._rows], bool)

    #: QP fields that the parameters move in the real-time iteration's initial-value embedding: the
    #: gaps' constant b, the rows' bounds (through g) and the gradient (through ∂(∇_w L)/∂p)
    EMBEDDED = ("b", "q", "r", "lg", "ug")

    def embedding(self) -> tuple[FastCall, tuple]:
        """The initial-value embedding of the real-time iteration (:class:`~.casadi_rti.RtiBackend`), on this QP:
        a function (w, p, λ_g) -> the sensitivities ∂/∂p of the QP fields in :attr:`EMBEDDED`
        (dense, column-major, one output per field, in the order of the returned names; fields
        without entries left out) — b and the rows' bounds from this QP's own expressions, q and r
        the rows of ∂(∇_w L)/∂p of the Lagrangian whose Hessian the QP uses, as the CasADi-conic
        RTI's gradient correction.  Built on first use.  Raises ``ValueError`` when a field that
        the parameters move is one of the constant blocks bound once (it could not be corrected
        in place)."""
        if self._embedding is None:
            ca = casadi_module()
            w, p, lam_g, gradL = self._sym
            names, outs = [], []
            for f in self.EMBEDDED:
                e = self._exprs[f] if f not in self._grad_rows else gradL[self._grad_rows[f]]
                if e.numel() == 0:
                    continue
                S = ca.jacobian(e, p)
                if f not in self.varying and S.nnz():
                    raise ValueError(f"the QP field {f} is bound as a constant but depends on the parameters")
                if S.nnz():
                    names.append(f)
                    outs.append(ca.densify(S))
            self._embedding = (FastCall(ca.Function("rti_embedding", [w, p, lam_g], outs), rebind=False),
                               tuple(names))
        return self._embedding

    def solve_qp(self) -> tuple[int, int]:
        """HPIPM on the QP in its arrays, hot-started from the point in ``qp.flat``; solved again
        from HPIPM's own initial point when the hot start does not reach the tolerances within
        ``hot_iter_max`` iterations.  Returns (HPIPM's status, its iterations in all)."""
        st, n = self.qp.solve(3, self.hot_iter_max)
        if st != 0:
            st, m = self.qp.solve(0, self.cold_iter_max)
            n += m
        return st, n

    def hot_start(self, hot: np.ndarray) -> None:
        """Write a hot start (the ``hot`` output of :attr:`fun`) to HPIPM's solution; the rows'
        slacks made those of the rows' bounds in the QP's arrays now (the embedding moves them)."""
        flat, d = self.qp.flat, self.qp.data
        flat[self._hot] = hot
        if self._rows.size:
            flat[self._t_lg] = np.where(self._row_lower, -d["lg"], 1.0)
            flat[self._t_ug] = np.where(self._row_upper, d["ug"], 1.0)

    def read_step(self, w: np.ndarray, lam_g: np.ndarray, lam_x: np.ndarray) -> None:
        """The QP's solution into an SQP iterate, in place: w += the step; the multipliers of the
        gaps (π, scaled back), of the rows and of the bounds (upper minus lower, CasADi's sign)."""
        flat = self.qp.flat
        w[self._w_of_ux] += flat[self._ux]
        lam_g[self._gap] = self._pi_scale * flat[self._pi]
        lam_g[self._rows] = flat[self._lam_ug] - flat[self._lam_lg]
        lam_x[self._bvar] = flat[self._lam_ub] - flat[self._lam_lb]

    @staticmethod
    def _check_stagewise(H, J, iu, ix, gap, rows) -> None:
        """Every constraint row and every Hessian entry within one stage (a gap row: stages k, k+1)."""
        stage = {}
        for k, (u, x) in enumerate(zip(iu, ix)):
            for v in u + x:
                stage[v] = k
        Jsp = J.sparsity()
        jcol, jrow, cols = Jsp.colind(), Jsp.row(), {}
        for c in range(Jsp.size2()):
            for el in range(jcol[c], jcol[c + 1]):
                cols.setdefault(jrow[el], set()).add(stage[c])
        for k, rs in enumerate(gap):
            if any(not cols.get(r, set()) <= {k, k + 1} for r in rs):
                raise ValueError(f"a gap row of stage {k} couples other stages")
        for k, rs in enumerate(rows):
            if any(not cols.get(r, set()) <= {k} for r in rs):
                raise ValueError(f"a constraint row of stage {k} couples other stages")
        Hsp = H.sparsity()
        hcol, hrow = Hsp.colind(), Hsp.row()
        for c in range(Hsp.size2()):
            for el in range(hcol[c], hcol[c + 1]):
                if stage[hrow[el]] != stage[c]:
                    raise ValueError("the Lagrangian's Hessian couples two stages")

    def solve(self, w0, pval, lam_g0, lam_x0) -> NLPSolution:
        """Full-step SQP from (w0, λ_g0, λ_x0) (class doc); ``ok`` only at a point that passed the check."""
        fun, qp = self.fun, self.qp
        a, res, flat = fun.arg, fun.res, qp.flat
        a[0][:], a[1][:], a[2][:], a[3][:] = w0, pval, lam_g0, lam_x0
        a[3][self._free] = 0.0                        # no bound, no multiplier
        w, lam_g, lam_x = a[0], a[2], a[3]
        tol_pr, tol_du, tol_co = self.tol
        ipm, errors, status, note = [], [], "optimal", ""
        t_fun = t_qp = 0.0
        t0 = time.perf_counter()
        if self._quiet:                               # likely converged already: the check alone first
            self.check()
            pr, du, co = self.check.res[0]
            t_fun = time.perf_counter() - t0
            if pr <= tol_pr and du <= tol_du and co <= tol_co:
                errors.append(max(pr, du))
                self.timings = {"function evaluations (CasADi)": t_fun, "QPs (HPIPM)": 0.0}
                return NLPSolution(True, "optimal", w.copy(), lam_g.copy(), lam_x.copy(), float(self.check.res[1][0]),
                                   0, f"direct HPIPM SQP: 0 QPs, stationarity {du:.1e}, primal infeasibility "
                                      f"{pr:.1e}, complementarity {co:.1e}", {"ipm_iterations": ipm, "kkt_errors": errors})
        for it in range(self.max_qp + 1):
            t1 = time.perf_counter()
            fun()
            t2 = time.perf_counter()
            t_fun += t2 - t1
            pr, du, co = res[0]
            errors.append(max(pr, du))
            if pr <= tol_pr and du <= tol_du and co <= tol_co:
                break
            if it == self.max_qp:
                status = "max_iterations"
                note = f"; not converged after {it} QPs (direct.max_qp)"
                break
            flat[self._hot] = res[2]                  # hot start at the current point
            t1 = time.perf_counter()
            st, n = self.solve_qp()
            t_qp += time.perf_counter() - t1
            ipm.append(n)
            if st != 0:
                status = _hpipm.hpipm_status(st)
                note = f"; HPIPM status {st} at QP {it + 1}"
                break
            self.read_step(w, lam_g, lam_x)
        ok = status == "optimal"
        self._quiet = ok and not ipm
        self.timings = {"function evaluations (CasADi)": t_fun, "QPs (HPIPM)": t_qp}
        message = (f"direct HPIPM SQP: {len(ipm)} QPs (HPIPM iterations {'+'.join(map(str, ipm)) or '-'}), "
                   f"stationarity {du:.1e}, primal infeasibility {pr:.1e}, complementarity {co:.1e}{note}")
        return NLPSolution(ok, status, w.copy(), lam_g.copy(), lam_x.copy(), float(res[1][0]), len(ipm), message,
                           {"ipm_iterations": ipm, "kkt_errors": errors})


