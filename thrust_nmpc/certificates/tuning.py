"""Tuning the u-NMPC certificate (Section V): the grid search (65) of Remark 6.

With equal weights and gains on the three axes — Q = diag(q1 I3, q2 I3) (51), K1 = k1 I3 (52),
K2 = k2 I3 (53), M = [[m1 I3, m3 I3], [m3 I3, m2 I3]] (55) — the certificate reduces to the
per-axis closed forms of :mod:`.axis`, vectorised here over any array shape of (k1, k2, m2, m3):
γ2 = λmax(P)² / (λmin(P) λmin(M)) (50), γ = γ1 γ2, N0 (20), c (43).

:func:`grid_search` evaluates (65) on a mesh (Remark 6) in one vectorised pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..checks import vector
from ..errors import ParameterError
from .axis import eig_2x2, gains_admissible, lambda_max_q_star, lyapunov_closed_form, r_bar
from .design import horizon_bound_array


def certificate_closed_form(k1, k2, m2, m3, *, q1=1.0, q2=1.0, lam_max_R=0.01, U=1.0875,
                            g=9.81, dt=0.1, m1=1.0) -> dict:
    """Every scalar of Section V at (k1, k2, m2, m3), vectorised; NaN where (26) or (56) fails.

    Returns a dict of arrays: p1, p2, p3, lam_min_P, lam_max_P, lam_min_M, gamma1, gamma2,
    gamma, N0, delta, c, rho."""
    k1, k2, m2, m3 = np.broadcast_arrays(*(np.asarray(v, float) for v in (k1, k2, m2, m3)))
    ok = gains_admissible(k1, k2, dt) & (m1 * m2 > m3**2)
    k1s, k2s = np.where(ok, k1, -1.0), np.where(ok, k2, -1.0)
    m2s, m3s = np.where(ok, m2, 1.0), np.where(ok, m3, 0.0)
    p1, p2, p3 = lyapunov_closed_form(k1s, k2s, m2s, m3s, m1, dt)
    lmin_P, lmax_P = eig_2x2(p1, p2, p3)
    lmin_M, _ = eig_2x2(np.broadcast_to(m1, m2s.shape), m2s, m3s)
    rb = r_bar(lam_max_R, U, g)
    gamma1 = lambda_max_q_star(q1, q2, k1s, k2s, rb) / min(q1, q2)
    gamma2 = lmax_P**2 / (lmin_P * lmin_M)
    gamma = gamma1 * gamma2
    r2 = U**2 / (k1s**2 + k2s**2)
    delta = lmin_P * r2
    out = dict(p1=p1, p2=p2, p3=p3, lam_min_P=lmin_P, lam_max_P=lmax_P, lam_min_M=lmin_M,
               gamma1=gamma1, gamma2=gamma2, gamma=gamma, N0=horizon_bound_array(gamma),
               delta=delta, c=delta * min(q1, q2) / lmax_P, rho=1 - lmin_M / lmax_P)
    return {k: np.where(ok, v, np.nan) for k, v in out.items()}


def gamma2_mesh(k1, k2, m2, m3, dt: float = 0.1, m1: float = 1.0) -> np.ndarray:
    """γ2 (50)/(64) only, on broadcastable (k1, k2, m2, m3) — the lean path of the grid search
    (NaN where (26) or (56) fails)."""
    ok_k = gains_admissible(k1, k2, dt)
    ok_m = m1 * np.asarray(m2) > np.asarray(m3) ** 2
    p1, p2, p3 = lyapunov_closed_form(np.where(ok_k, k1, -1.0), np.where(ok_k, k2, -1.0), m2, m3, m1, dt)
    lmin_P, lmax_P = eig_2x2(p1, p2, p3)
    lmin_M, _ = eig_2x2(m1, m2, m3)
    with np.errstate(divide="ignore", invalid="ignore"):
        g2 = lmax_P**2 / (lmin_P * lmin_M)
    return np.where(ok_k & ok_m, g2, np.nan)


@dataclass(frozen=True, eq=False)
class GridResult:
    """Result of :func:`grid_search` on the mesh k1s × k2s × m2s × m3s.

    ``gamma2`` has shape (len(k1s), len(k2s), len(m2s), len(m3s)) (NaN where (26) or (56) fails);
    ``gamma2_star``, ``m2_star``, ``m3_star``, ``N0``, ``c``, ``gamma`` have shape (len(k1s), len(k2s)):
    the minimiser (65) of γ2 over (m2, m3) for each (k1, k2) and the certificate there."""

    k1s: np.ndarray
    k2s: np.ndarray
    m2s: np.ndarray
    m3s: np.ndarray
    gamma2: np.ndarray
    gamma2_star: np.ndarray
    m2_star: np.ndarray
    m3_star: np.ndarray
    gamma1: np.ndarray
    gamma: np.ndarray
    N0: np.ndarray
    c: np.ndarray

    def best(self, n: int = 4) -> list[dict]:
        """The ``n`` (k1, k2) with the smallest N0 (Table II's ranking), each with its (m2, m3)."""
        flat = np.where(np.isfinite(self.N0), self.N0, np.inf).ravel()
        order = np.argsort(flat, kind="stable")[:n]
        rows = []
        for idx in order:
            i, j = np.unravel_index(idx, self.N0.shape)
            rows.append(dict(k1=float(self.k1s[i]), k2=float(self.k2s[j]), m3=float(self.m3_star[i, j]),
                             m2=float(self.m2_star[i, j]), gamma2=float(self.gamma2_star[i, j]),
                             gamma=float(self.gamma[i, j]), N0=float(self.N0[i, j]), c=float(self.c[i, j])))
        return rows

    def to_frame(self):
        """Long table (one row per (k1, k2)) of the minimisers."""
        import pandas as pd
        K1, K2 = np.meshgrid(self.k1s, self.k2s, indexing="ij")
        return pd.DataFrame(dict(k1=K1.ravel(), k2=K2.ravel(), m2=self.m2_star.ravel(), m3=self.m3_star.ravel(),
                                 gamma1=self.gamma1.ravel(), gamma2=self.gamma2_star.ravel(),
                                 gamma=self.gamma.ravel(), N0=self.N0.ravel(), c=self.c.ravel()))


def grid_search(k1s, k2s, m2s, m3s, *, q1=1.0, q2=1.0, lam_max_R=0.01, U=1.0875, g=9.81,
                dt=0.1) -> GridResult:
    """Remark 6: evaluate γ2(k1, k2, m2, m3) (64) on the mesh and minimise over (m2, m3) (65)."""
    k1s, k2s, m2s, m3s = (np.atleast_1d(vector(f"{name} grid", v)) for name, v in
                          (("k1", k1s), ("k2", k2s), ("m2", m2s), ("m3", m3s)))
    for name, arr in (("k1", k1s), ("k2", k2s), ("m2", m2s), ("m3", m3s)):
        if arr.ndim != 1 or arr.size == 0:
            raise ParameterError(f"{name} grid must be a non-empty 1-D array of finite numbers")
    K1, K2, M2, M3 = np.meshgrid(k1s, k2s, m2s, m3s, indexing="ij", sparse=True)
    g2 = gamma2_mesh(K1, K2, M2, M3, dt)
    flat = np.where(np.isfinite(g2), g2, np.inf).reshape(len(k1s), len(k2s), -1)
    arg = np.argmin(flat, axis=-1)
    g2s = np.take_along_axis(flat, arg[..., None], -1)[..., 0]
    g2s = np.where(np.isfinite(g2s), g2s, np.nan)
    i2, i3 = np.unravel_index(arg, (len(m2s), len(m3s)))
    m2_star, m3_star = m2s[i2], m3s[i3]
    K1b, K2b = np.meshgrid(k1s, k2s, indexing="ij")
    best = certificate_closed_form(K1b, K2b, m2_star, m3_star, q1=q1, q2=q2, lam_max_R=lam_max_R, U=U, g=g, dt=dt)
    valid = np.isfinite(g2s)
    nanify = lambda a: np.where(valid, a, np.nan)  # noqa: E731
    return GridResult(k1s, k2s, m2s, m3s, g2, g2s, nanify(m2_star), nanify(m3_star),
                      nanify(best["gamma1"]), nanify(best["gamma"]), nanify(best["N0"]), nanify(best["c"]))


# The mesh of Figure 2 (Remark 6): 51 × 41 (m2, m3) and 16 × 16 (k1, k2).  The paper does not
# print the ranges; these are our assumption (step 0.1, consistent with Table II's values).
FIG2_K1 = np.round(np.arange(-1.6, -0.05, 0.1), 10)
FIG2_K2 = np.round(np.arange(-1.6, -0.05, 0.1), 10)
FIG2_M2 = np.round(np.linspace(1.0, 6.0, 51), 10)
FIG2_M3 = np.round(np.linspace(-2.0, 2.0, 41), 10)
