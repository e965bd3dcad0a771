"""Structure-exploiting SQP with the HPIPM QP solver on the stage-wise NMPC problem, converged
every step (``casadi_sqp``) or one real-time iteration per step (``casadi_sqp_rti``).

Two SQP loops share the QPs' structure, the Hessian and the convergence check below:

* **warm steps** (a start with multipliers: the shift of the last solution) — the direct HPIPM
  SQP, :class:`StagewiseSQP`: full Newton steps whose QPs HPIPM solves through
  :mod:`.hpipm` (HPIPM called directly: its workspace created once, only the real bounds,
  hot-started from the current multipliers, so that a warm QP takes one or two interior-point
  iterations), the check evaluated before every QP (a start that passes it costs no QP);
* **cold starts** (the first step, after ``reset`` or a failure, a restart's guess), and a warm
  step that the direct SQP does not converge within ``direct.max_qp`` QPs or whose QP HPIPM does
  not solve — CasADi's ``sqpmethod`` with CasADi's HPIPM interface, from the same start (its
  line search globalises what full steps may not).

Option ``direct=False`` gives every step to sqpmethod (the path before the direct SQP); the
``"convexified"`` Hessian always uses sqpmethod.

Why: the NLPs (6)-(9) and (14)-(16) are small and almost quadratic — the dynamics (1) are linear in
x and nonlinear only in the three inputs, the costs (8)-(9) quadratic — so a warm-started SQP
converges in zero to two iterations, each one QP that HPIPM solves by a Riccati recursion in
O(N (nx + nu)³).

**The QP's structure** is the problem's (:class:`~.casadi.CasadiNLP` with ``layout="ocp"``): x(0)
eliminated (the initial constraint x(0) = x_k gives it as a parameter expression), the variables
stage-wise [u(0), x(1), u(1), ..., x(N)], stage k's gap rows x(k+1) − F(x(k), u(k); ψ) followed by
its own constraints — stages 1..N the state constraints (21), the last stage also the terminal
constraint (7c) — given to HPIPM as ``N``, ``nx = [0, nx, ..., nx]``, ``nu``, ``ng`` from the
prediction model (``problem.nx``, ``problem.model.nu``; any
:class:`~thrust_nmpc.nmpc.prediction.PredictionModel`) and the constraint rows.  The measurement
(x_k, ψ) is the NLP's parameter vector; CasADi's HPIPM interface bounds every variable, infinite
bounds by :data:`~thrust_nmpc.nmpc.defaults.HPIPM_INF`.

**Hessian** (option ``hessian``, :data:`~thrust_nmpc.nmpc.defaults.SQP_HESSIAN`):

* ``"exact"`` (default): the Lagrangian's Hessian, not convexified — its state block is the
  cost's (the dynamics are linear in x), its input blocks carry the dynamics' curvature and may be
  indefinite while the QP's reduced Hessian (what HPIPM's Riccati recursion factorises) is
  positive definite.  Convexifying it every iteration slows the steps where the roll switches
  between its bounds (Scenario 1: up to 20 SQP iterations instead of 4-6, see
  ``docs/solvers.md``).  It is
  regularised when needed: a solve that fails with it is solved once more with the
  **convexified** Hessian (eigenvalues of each diagonal block clipped at 1e-7, CasADi's
  ``eigen-clip``), and the message says so;
* ``"convexified"``: always that regularised Hessian;
* ``"gauss-newton"``: the Hessian without the dynamics' second derivatives (the cost's, plus the
  terminal constraint's multiplier times 2P): positive semi-definite by construction (definite
  when R is), converges linearly (Scenario 1: up to 31 iterations; measured in the benchmark).

**Convergence check, every step.**  sqpmethod's own test (primal infeasibility < ``sqp.tol_pr``,
Lagrangian gradient < ``sqp.tol_du``, both with the last QP's multipliers) and then thrust_nmpc's:
the returned point satisfies every bound and constraint to ``tol_pr`` and complementarity holds to
``tol_compl`` (a multiplier on an inactive or infinite bound fails it).  The direct SQP evaluates
the three together (stationarity ‖∇f + Jᵀλ_g + λ_x‖∞ ≤ ``sqp.tol_du`` with them) in the same
CasADi function as its QP data, at every iterate.  Anything else — the
iteration limit, a failed check — is a failed solve under the one rule of :mod:`..result`.
CasADi 3.8's sqpmethod does not stop at a QP that HPIPM did not solve (it takes the step HPIPM
returned), and it does not expose the QPs' statuses; a QP error cannot be made to stop it
without CasADi dumping the QP to stderr.  So this path does not rely on the QPs: a solve counts
only when its end point passes the test above — a verified KKT point, however it was reached —
and QPs that HPIPM cannot solve end at the iteration limit (tested).

**Warm start**: the previous solution and its multipliers shifted by the project's one shift
(:func:`..warmstart.shift_plan`, :meth:`~.casadi.CasadiNLP.shift_duals`).

**Real-time iteration** (``casadi_sqp_rti``, :class:`RtiBackend`): one SQP iteration per step,
split in two phases (Diehl's RTI scheme):

* *preparation* — :meth:`RtiBackend.prepare`, i.e. ``NMPCSolver.prepare()``, called after a step
  while waiting for the next measurement: shift the last plan and multipliers, linearise the NLP
  there (Hessian, gradient, constraint Jacobian and residuals, and their sensitivities to the
  parameters (x_k, ψ)), set up the QP;
* *feedback* — :meth:`RtiBackend.solve` when the measurement arrives: the initial-value embedding
  enters the new (x_k, ψ) into the prepared QP through those sensitivities (exact for x_k, which
  enters linearly; first order in ψ), HPIPM solves it, and the full step is the new plan.  When
  ``prepare`` was not called, ``solve`` prepares first (its time is then ``prepare_s``).

The feedback QP is the direct SQP's (:class:`StagewiseSQP`, whenever it exists): the preparation
evaluates its stage-wise QP-data function at the shifted plan and the predicted measurement (the
blocks go straight into HPIPM's arrays) and the sensitivities of the QP fields that the parameters
move (:meth:`StagewiseSQP.embedding`: b, the rows' bounds, the gradient); the feedback adds the
embedding to those arrays in place and solves the QP on the persistent workspace, hot-started from
the shifted multipliers (one interior-point iteration on Scenarios 1 and 3).  Without the direct
SQP (``direct=False``, the ``"convexified"`` Hessian, a model that is not stage-wise), and for a
step whose direct QP HPIPM does not solve, the same linearisation goes to CasADi's
``conic("hpipm")`` (with the exact Hessian: once more with the convexified one when that fails);
the message says which.

The first step (and the first after ``reset``, a failed step, or with a ``guess``) is a converged
SQP solve.  An RTI step is not converged: it reports the status ``"rti"``, which counts as a
success only for this backend (:func:`..result.succeeded` with ``realtime=True``), and only when
HPIPM solved its QP (status 0); a QP that HPIPM did not solve fails the step (HPIPM's status
normalised, :func:`..result.hpipm_status`), the controller's failure policy acts, and the next
step is a converged solve.  When the RTI plan's NLP infeasibility (the dynamics defect its
linearisation leaves, and any constraint violation) exceeds ``rti.max_defect``
(:data:`~thrust_nmpc.nmpc.defaults.RTI_MAX_DEFECT`), the linearisation is not trusted: the step
goes on with a converged SQP solve from the RTI plan and reports that solve's status (a slower
step, never an unchecked one).  The message of every step gives HPIPM's status and iterations and
the plan's NLP infeasibility.

**Options** (``solver_options``): ``hessian``, ``tol_compl``, ``rti.max_defect``, ``direct``,
``direct.max_qp``, ``direct.hot_iter_max``, sqpmethod's options as ``sqp.NAME`` (e.g.
``sqp.max_iter``, ``sqp.tol_du``) and HPIPM's as ``hpipm.NAME`` (e.g. ``hpipm.mode``,
``hpipm.iter_max``, ``hpipm.res_g_max``, ``hpipm.inf``; the direct SQP takes those HPIPM's own
``d_ocp_qp_ipm_arg_set`` knows, ``hpipm.inf`` and CasADi-only ones such as ``hpipm.itref_corr_max``
apply to sqpmethod's QPs alone); defaults in :mod:`..defaults`.  ``SolverFactory("casadi_sqp")``
(registered by importing this module) solves a thrust_nmpc NMPC model with the converged SQP (a
cold start: sqpmethod).
"""

from __future__ import annotations

import logging
import time

import numpy as np
from pyomo.opt import SolverFactory

from ...errors import ParameterError
from ..defaults import (HPIPM, HPIPM_HOT_ITER_MAX, HPIPM_INF, RTI_MAX_DEFECT, SQP, SQP_COMPLEMENTARITY,
                        SQP_DIRECT, SQP_DIRECT_MAX_QP, SQP_HESSIAN)
from ..problem import NMPCProblem
from ..result import SUCCESS, hpipm_status, status_from_name, succeeded
from . import casadi as _cas
from . import hpipm as _hpipm
from .casadi import CasadiNLP, CasadiSolver, CompiledBackend, CompiledNLP, FastCall, NLPSolution, _casadi, _interruptible, _raise_if_interrupted

log = logging.getLogger(__name__)

HESSIANS = ("exact", "convexified", "gauss-newton")
#: CasADi's convexification of the regularised Hessian
CONVEXIFY = {"convexify_strategy": "eigen-clip", "convexify_margin": 1e-7}


def split_options(options: dict) -> tuple[dict, dict, dict]:
    """(sqpmethod options, HPIPM options, thrust_nmpc's own) of a ``solver_options`` mapping,
    each over its defaults (module doc)."""
    sqp, hp = dict(SQP), dict(HPIPM)
    own = {"hessian": SQP_HESSIAN, "tol_compl": SQP_COMPLEMENTARITY, "rti.max_defect": RTI_MAX_DEFECT,
           "direct": SQP_DIRECT, "direct.max_qp": SQP_DIRECT_MAX_QP, "direct.hot_iter_max": HPIPM_HOT_ITER_MAX}
    for k, v in options.items():
        if k.startswith("sqp."):
            sqp[k[4:]] = v
        elif k.startswith("hpipm."):
            hp[k[6:]] = v
        elif k in own:
            own[k] = v
        else:
            raise ParameterError(f"solver_options key {k!r} is not an option of the SQP paths: use sqp.NAME "
                                 "(sqpmethod), hpipm.NAME (HPIPM), hessian, tol_compl, rti.max_defect, direct, "
                                 "direct.max_qp or direct.hot_iter_max")
    if own["hessian"] not in HESSIANS:
        raise ParameterError(f"solver_options hessian={own['hessian']!r} is not one of {HESSIANS}")
    for key in ("tol_compl", "rti.max_defect"):
        if not isinstance(own[key], (int, float)) or not own[key] > 0:
            raise ParameterError(f"solver_options {key}={own[key]!r} must be a number > 0")
    if not isinstance(own["direct"], bool):
        raise ParameterError(f"solver_options direct={own['direct']!r} must be True or False")
    for key in ("direct.max_qp", "direct.hot_iter_max"):
        if isinstance(own[key], bool) or not isinstance(own[key], int) or own[key] < 1:
            raise ParameterError(f"solver_options {key}={own[key]!r} must be an integer >= 1")
    return sqp, hp, own


def qp_options(nlp: CasadiNLP, hpipm: dict) -> dict:
    """CasADi ``conic("hpipm")`` options: the OCP structure of ``nlp`` (module doc) and HPIPM's."""
    hp = dict(hpipm)
    inf = float(hp.pop("inf", HPIPM_INF))
    N, nu = nlp.N, nlp.nu
    return {"N": N, "nx": nlp.stage_nx, "nu": [nu] * N + [0], "ng": nlp.stage_rows, "inf": inf,
            "hpipm": hp, "print_problem": False, "print_time": False, "error_on_fail": False}


def lagrangian(nlp: CasadiNLP, hessian: str, lam_f, lam_g):
    """The Lagrangian whose Hessian the QPs use: all rows, or for ``gauss-newton`` every row but
    the dynamics (module doc)."""
    ca = _casadi()
    if hessian == "gauss-newton":
        keep = np.array([t[0] != "dynamics" for t in nlp.tags])
        rows = np.flatnonzero(keep).tolist()
        return lam_f * nlp.f + (ca.dot(lam_g[rows], nlp.g[rows]) if rows else 0)
    return lam_f * nlp.f + ca.dot(lam_g, nlp.g)


def kkt_function(nlp: CasadiNLP, inf: float, free_multipliers: bool = True):
    """CasADi function (w, g, λ_g, λ_x) -> (primal infeasibility, complementarity) of a primal-dual
    point: bounds and constraints violated by at most the first; |λ_i| times the distance to the
    bound on its side (CasADi's sign: λ > 0 upper) at most the second, an infinite bound counted
    at distance ``inf`` (HPIPM's stand-in), equality rows left out.  ``free_multipliers=False``
    leaves out the variables without any finite bound too: for a caller whose λ_x is zero there by
    construction (:class:`StagewiseSQP`), where their terms are zero."""
    ca = _casadi()
    lb, ub = np.r_[nlp.lbg, nlp.lbx], np.r_[nlp.ubg, nlp.ubx]
    w, g = ca.SX.sym("w", len(nlp.lbx)), ca.SX.sym("g", len(nlp.lbg))
    lg, lx = ca.SX.sym("lam_g", len(nlp.lbg)), ca.SX.sym("lam_x", len(nlp.lbx))
    v, lam = ca.vertcat(g, w), ca.vertcat(lg, lx)
    fl, fu = np.isfinite(lb), np.isfinite(ub)
    il, iu_ = np.flatnonzero(fl).tolist(), np.flatnonzero(fu).tolist()
    viol = ca.vertcat(ca.DM(lb[fl]) - v[il], v[iu_] - ca.DM(ub[fu]))
    keep = lb != ub
    if not free_multipliers:
        keep &= (np.arange(len(lb)) < len(nlp.lbg)) | fl | fu
    sel = np.flatnonzero(keep)
    comp = ca.SX(0, 1)
    if sel.size:
        vs, ls = v[sel.tolist()], lam[sel.tolist()]
        one = lambda m: ca.DM(m.astype(float))  # noqa: E731
        # distance to the bound on each side; an infinite bound at distance inf (0 * expression is 0 in SX)
        du = one(fu[sel]) * (ca.DM(np.where(fu, ub, 0.0)[sel]) - vs) + ca.DM(np.where(fu[sel], 0.0, inf))
        dl = one(fl[sel]) * (vs - ca.DM(np.where(fl, lb, 0.0)[sel])) + ca.DM(np.where(fl[sel], 0.0, inf))
        comp = ca.fabs(ls) * ca.fmax(ca.if_else(ls > 0, du, dl), 0)
    mx = lambda e: ca.fmax(ca.mmax(e), 0) if e.numel() else ca.SX(0)  # noqa: E731
    return ca.Function("kkt_check", [w, g, lg, lx], [mx(viol), mx(comp)], ["w", "g", "lam_g", "lam_x"], ["pr", "co"])


def kkt_violation(nlp: CasadiNLP, w, g, lam_g, lam_x, inf: float) -> tuple[float, float]:
    """:func:`kkt_function` evaluated once (the solvers bind it to their outputs instead)."""
    pr, co = kkt_function(nlp, inf)(w, g, lam_g, lam_x)
    return float(pr), float(co)


class StagewiseSQP:
    """The converged SQP's warm steps without sqpmethod: full Newton steps whose QPs HPIPM solves
    directly (:class:`~.hpipm.OcpQP`: workspace created once, only the real bounds, hot-started
    from the current multipliers), converged when the KKT check passes — stationarity
    ‖∇f + Jᵀλ_g + λ_x‖∞ ≤ ``sqp.tol_du``, primal infeasibility ≤ ``sqp.tol_pr``, complementarity
    ≤ ``tol_compl`` (:func:`kkt_function`), with the last QP's multipliers: sqpmethod's test and
    thrust_nmpc's check together, evaluated before every QP, so a start that passes it costs no QP
    (module doc).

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
        ca = _casadi()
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
        """The initial-value embedding of the real-time iteration (:class:`RtiBackend`), on this QP:
        a function (w, p, λ_g) -> the sensitivities ∂/∂p of the QP fields in :attr:`EMBEDDED`
        (dense, column-major, one output per field, in the order of the returned names; fields
        without entries left out) — b and the rows' bounds from this QP's own expressions, q and r
        the rows of ∂(∇_w L)/∂p of the Lagrangian whose Hessian the QP uses, as the CasADi-conic
        RTI's gradient correction.  Built on first use.  Raises ``ValueError`` when a field that
        the parameters move is one of the constant blocks bound once (it could not be corrected
        in place)."""
        if self._embedding is None:
            ca = _casadi()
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
                status = hpipm_status(st)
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


class CompiledSQP(CompiledNLP):
    """sqpmethod + HPIPM on a :class:`CasadiNLP` in the OCP layout (module doc)."""

    layout = "ocp"

    def make_solver(self, plugin: str, options: dict, warm: bool):
        ca = _casadi()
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
        ca = _casadi()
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
            ca = _casadi()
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
    """``casadi_sqp``: the converged SQP, registered for ``(mode="persistent", solver="casadi_sqp")``."""

    name = "casadi-sqp"
    compiled_class = CompiledSQP

    def __init__(self, problem: NMPCProblem, solver: str = "casadi_sqp", options: dict | None = None):
        super().__init__(problem, "casadi_sqp", dict(options or {}))


class RtiBackend(SqpBackend):
    """``casadi_sqp_rti``: one real-time SQP iteration per step (module doc), registered for
    ``(mode="persistent", solver="casadi_sqp_rti")``.

    Its feedback QP is the converged path's stage-wise QP whenever that exists (the **direct**
    path): :class:`StagewiseSQP`'s QP-data function evaluated at the prepared linearisation point,
    its persistent :class:`~.hpipm.OcpQP` hot-started from the shifted multipliers, and the
    initial-value embedding added to the QP's arrays in place (:meth:`StagewiseSQP.embedding`).
    Without it (``direct=False``, the ``"convexified"`` Hessian, an NLP that is not stage-wise,
    no loadable HPIPM), and for a step whose direct QP HPIPM does not solve, the QP goes to
    CasADi's ``conic("hpipm")`` on the same linearisation (with the exact Hessian: once more with
    the convexified one when that fails).  The linearisations, the QPs and the plan check are
    CasADi functions called through :class:`~.casadi.FastCall` buffers that share their arrays, so a
    step moves no data between Python and CasADi but the measurement and the plan."""

    name = "casadi-sqp-rti"
    realtime = True

    def __init__(self, problem: NMPCProblem, solver: str = "casadi_sqp_rti", options: dict | None = None):
        t0 = time.perf_counter()
        super().__init__(problem, "casadi_sqp", options)
        ca = _casadi()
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
        the embedding's sensitivities (:meth:`StagewiseSQP.embedding`)."""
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
            with _interruptible() as interrupt:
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
            _raise_if_interrupted(interrupt)
            return self._crashed(exc, t1 - t0, time.perf_counter() - t1)
        _raise_if_interrupted(interrupt)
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
            with _interruptible() as interrupt:
                conv = self.compiled.solve(w, pval, lam_g, lam_x)
            _raise_if_interrupted(interrupt)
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
        place, HPIPM hot-started from the prepared point (:meth:`StagewiseSQP.solve_qp`), the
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


@SolverFactory.register("casadi_sqp", doc="CasADi sqpmethod with HPIPM on the NMPC model compiled once to CasADi")
class CasadiSqp(CasadiSolver):
    """``SolverFactory("casadi_sqp")``: the converged SQP (options as for the backend)."""

    plugin = "sqp"
    compiled_class = CompiledSQP

    def available(self, exception_flag: bool = False) -> bool:
        if not _cas._CASADI:
            return super().available(exception_flag)
        ca = _casadi()
        return ca.has_nlpsol("sqpmethod") and ca.has_conic("hpipm")
