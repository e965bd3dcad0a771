"""The convergence check of the SQP paths, and the Lagrangian whose Hessian their QPs use.

A solve counts only when its end point passes the check — a verified KKT point, however it was
reached (docs/solvers.md, "Convergence check"): every bound and constraint satisfied to the primal
tolerance, |λ_i| times the distance to the bound on its side at most the complementarity tolerance
(a multiplier on an inactive bound, or on HPIPM's stand-in for an infinite one, fails it); the
direct SQP adds stationarity (:mod:`.stagewise_sqp`).
"""

from __future__ import annotations

import numpy as np

from .casadi_nlp import CasadiNLP, casadi_module

__all__ = ["lagrangian", "kkt_function", "kkt_violation"]


def lagrangian(nlp: CasadiNLP, hessian: str, lam_f, lam_g):
    """The Lagrangian whose Hessian the QPs use: all rows, or for ``gauss-newton`` every row but
    the dynamics (docs/solvers.md, "Hessian")."""
    ca = casadi_module()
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
    ca = casadi_module()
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


