"""A tighter proof that the NMPC-t problem (6)-(7) is infeasible from a state: a separating
hyperplane whose reachability bound keeps the coupling between the set-points, the inner-loop
states and the node accelerations (a Lagrangian dual of that coupling).  numpy and scipy only.

**The lifted prediction** (:func:`horizon_structure`).  One sample of a prediction model with an
:func:`~thrust_nmpc.nmpc.reachability.affine_structure` is x⁺ = A x + B s + Σ_n W_n a_ψ(y_n),
y_n = Mx_n x + Ms_n s.  Unrolled over the horizon with the set-points stacked in z = (s_0, …,
s_{N−1}) ∈ S = U^N (4) and the accelerations of the K = N·M nodes in a = (a_1, …, a_K):

    x(N) = Φ x0 + Γ z + Σ_k Λ_k a_k,        y_k = Ψ_k x0 + L_k z          (k = (stage i, node n)),

provided no output depends on an acceleration (Mx_n annihilates the acceleration part of every
x_i: the inner loop does not feel p, v — checked exactly, else there is no structure).  This is
the whole model, for any linear inner loop: first- or second-order channels (the rows of L_k are
the impulse-response sums of the channel, of either sign when it overshoots), dead times and the
previous set-point as a state (more linear states), constant bias states (in Φ).  Every reachable
output then lies in the exact interval box Y_k = Ψ_k x0 + L_k S = [c_k − |L_k| r, c_k + |L_k| r]
(c_k the image of S's centre, r its half-widths), tighter than hull(y(0), k·U) and valid when the
response is not a convex combination.

**The bound.**  For a direction h on the steered states and any multipliers μ_k ∈ ℝ³ of the
couplings y_k = Ψ_k x0 + L_k z, every plan z ∈ S satisfies

    hᵀx(N) = hᵀΦx0 + Σ_k μ_kᵀΨ_k x0 + (Γᵀh + Σ_k L_kᵀμ_k)ᵀz + Σ_k [w_kᵀa_ψ(y_k) − μ_kᵀy_k]
           >= hᵀΦx0 + Σ_k μ_kᵀΨ_k x0 + min_{z ∈ S} rᵀz + Σ_k min_{y ∈ Y_k} f_k(y)  =: m(h, μ),

w_k = Λ_kᵀh, r = Γᵀh + Σ_k L_kᵀμ_k, f_k(y) = w_kᵀa_ψ(y) − μ_kᵀy.  If m(h, μ) > max_{X_f} hᵀx =
hᵀx_s + sqrt(δ hᵀP⁻¹h) (X_f centred at the target x_s of x0's bias; :class:`SeparationBound`),
no plan reaches X_f: x0 ∉ X_N.  With μ = 0 this is the relaxation of
:mod:`~thrust_nmpc.nmpc.reachability` (set-points and node accelerations free); maximising over μ
is the Lagrangian dual of the coupling, whose value is the bound with every f_k replaced by its
convex envelope over Y_k, tied to the set-points by y_k = Ψ_k x0 + L_k z.  The state constraints
(21) and any rate limits only shrink the feasible plans: the proof holds with them.

**Each term is bounded from below with no solver.**  min_{z ∈ S} rᵀz = Σ_j min(lo_j r_j, hi_j r_j)
exactly.  f_k is linear in the thrust T (a_ψ = T d(φ, θ, ψ) − g e_z), so its minimum is at
T ∈ {T_lo, T_hi}; for each, F(φ, θ) = T w_kᵀd(φ, θ) − μ_φφ − μ_θθ is evaluated with its gradient
on a G × G grid of the angle box (spacings s_φ, s_θ); every point of the box is p + Δ for a grid
point p with Δ in p's cell C_p = [−r_φ, r_φ] × [−r_θ, r_θ], r = (s_φ/2, s_θ/2) (one-sided, e.g.
[0, r_φ], for a point on the box's edge), and by Taylor's theorem

    F(p + Δ) >= F(p) + min_{Δ ∈ C_p} ∇F(p)ᵀΔ − ½ H (r_φ² + r_θ²),   H = 2|T|‖w_k‖,

H bounding the spectral norm of ∇²F (every second derivative of d has norm <= 1, so the 2 × 2
Hessian of w_kᵀd has entries <= ‖w_k‖).  The grid minimum of the right side bounds min f_k from
below.  Rounding: the boxes are widened by a relative 1e-12 and the gap returned is the computed
one minus ``allowance`` = 1e-9 · Σ|terms| (the terms are sums of a few dozen float64 products,
each ~1e-16 relative), so a positive gap is a proof that involves no NLP solver.

**Finding (h, μ)** (:meth:`DualSeparation.search`): m(h, μ) − hᵀx_s is concave and positively
homogeneous in (h, μ), and sqrt(δ hᵀP⁻¹h) = ‖C h‖ (C = √δ Lᵀ, P⁻¹ = LLᵀ), so the best bound is
max {m − hᵀx_s : ‖Ch‖ <= 1} > 1.  It is found by a cutting-plane linear programme (HiGHS):
each min_{Y_k} f_k replaced by a variable t_k <= f_k(y) at sampled outputs y (the corners of Y_k
at first, then the minimisers the rigorous evaluation finds: column generation), the ball by
tangent cuts u_lᵀCh <= 1 (first the faces of a box around it, then at each iterate).  The LP only
proposes (h, μ); the proof is the rigorous evaluation above.  An LP optimum <= 1 shows that the
sampled relaxation — hence the rigorous bound — cannot prove this state: the search stops there.

**Bisection** (:func:`branch_and_bound`).  The envelope of a node's T·d(φ, θ) over a box whose
thrust range is [0, 2g] lets a level attitude pass for a tilted one (mixing (2g, −ε) with (0, ε)
gives a lateral acceleration at φ = 0 and T = g), which is exactly what the inner loop's lag
forbids.  Splitting S into sub-boxes shrinks the output boxes and with them that gap; the same
bound with z restricted to a sub-box proves that no plan *in it* reaches X_f, and proofs of the
boxes of a partition of S prove x0 ∉ X_N (:class:`BranchProof`, re-walked by :func:`branch_gap`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.dynamics import acceleration_array
from .lifted_prediction import HorizonStructure, horizon_structure_of
from .reachability import SeparationBound, affine_structure

__all__ = ["HorizonStructure", "horizon_structure", "horizon_structure_of", "lower_bound", "DualCertificate",
           "DualSeparation", "ProofCheck", "node_minima", "BranchProof", "branch_gap", "branch_and_bound"]

#: angle grid of the rigorous node minima (per side)
GRID = 33
#: relative rounding allowance of a gap (module doc)
ALLOWANCE = 1e-9


def horizon_structure(model, N: int, lo, hi) -> HorizonStructure | None:
    """The :class:`HorizonStructure` of ``model`` over N stages with set-points in the box
    [lo, hi] (3,) per stage; None when the model has no affine structure or an output depends on
    a node acceleration."""
    st = affine_structure(model)
    return None if st is None else horizon_structure_of(st, N, lo, hi)


def node_minima(w, mu, ylo, yhi, psi: float, g: float, grid: int = GRID) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lower bounds of min_{y ∈ [ylo, yhi]} w_kᵀa_ψ(y) − μ_kᵀy for K nodes (rows), the module
    doc's Taylor bound on a ``grid`` × ``grid`` angle grid: (bounds (K,), the grid minimisers
    (K, 3), Σ|terms| (K,) for the rounding allowance)."""
    w, mu = np.atleast_2d(w), np.atleast_2d(mu)
    K = len(w)
    u = np.linspace(0.0, 1.0, grid)
    phi = ylo[:, 1:2] + (yhi[:, 1:2] - ylo[:, 1:2]) * u            # (K, G)
    th = ylo[:, 2:3] + (yhi[:, 2:3] - ylo[:, 2:3]) * u
    r_phi = 0.5 * (yhi[:, 1] - ylo[:, 1]) / (grid - 1) * (1 + 1e-12)
    r_th = 0.5 * (yhi[:, 2] - ylo[:, 2]) / (grid - 1) * (1 + 1e-12)
    c, s = math.cos(psi), math.sin(psi)
    wx, wy = w[:, 0] * c + w[:, 1] * s, -w[:, 0] * s + w[:, 1] * c      # w in the yaw frame
    wz = w[:, 2]
    cf, sf = np.cos(phi)[:, :, None], np.sin(phi)[:, :, None]          # (K, G, 1)
    ct, stt = np.cos(th)[:, None, :], np.sin(th)[:, None, :]           # (K, 1, G)
    X, Y, Z = (v[:, None, None] for v in (wx, wy, wz))
    p = cf * (X * stt + Z * ct) - Y * sf                               # w_kᵀd(φ, θ)
    p_phi = -sf * (X * stt + Z * ct) - Y * cf
    p_th = cf * (X * ct - Z * stt)
    wn = np.linalg.norm(w, axis=1)
    mphi, mth, mT = (mu[:, j][:, None, None] for j in (1, 2, 0))
    PH, TH = phi[:, :, None], th[:, None, :]
    best = np.full(K, np.inf)
    arg = np.zeros((K, 3))
    mag = np.zeros(K)
    # the cell of a grid point: [−r, r] inside, one-sided at the box's edges (the points of the box
    # nearest to an edge point lie on its inner side)
    side = np.ones(grid)
    lo_phi, hi_phi = -side.copy(), side.copy()
    lo_phi[0], hi_phi[-1] = 0.0, 0.0
    dlo_f, dhi_f = lo_phi[None, :, None] * r_phi[:, None, None], hi_phi[None, :, None] * r_phi[:, None, None]
    dlo_t, dhi_t = lo_phi[None, None, :] * r_th[:, None, None], hi_phi[None, None, :] * r_th[:, None, None]
    for T in (ylo[:, 0], yhi[:, 0]):
        Tk = T[:, None, None]
        F = Tk * p - mphi * PH - mth * TH
        gf, gt = Tk * p_phi - mphi, Tk * p_th - mth
        lb = (F + np.minimum(gf * dlo_f, gf * dhi_f) + np.minimum(gt * dlo_t, gt * dhi_t)
              - np.abs(T * wn)[:, None, None] * (r_phi ** 2 + r_th ** 2)[:, None, None])
        flat = lb.reshape(K, -1)
        j = flat.argmin(axis=1)
        v = flat[np.arange(K), j] - mu[:, 0] * T
        mag = np.maximum(mag, np.abs(flat).max(axis=1) + np.abs(mu[:, 0] * T))
        jf, jt = np.unravel_index(j, (grid, grid))
        take = v < best
        best = np.where(take, v, best)
        arg = np.where(take[:, None], np.stack([T, phi[np.arange(K), jf], th[np.arange(K), jt]], -1), arg)
    return best - g * wz, arg, mag + np.abs(g * wz)


def lower_bound(hs: HorizonStructure, x0, h, mu, psi: float, g: float, box=None, grid: int = GRID):
    """m(h, μ) of the module doc: a lower bound of hᵀx(N) over every plan with set-points in
    ``box`` (default S) from x0.  Returns (m, Σ|terms| for the rounding allowance, the node
    minimisers (K, 3))."""
    x0 = np.asarray(x0, float)
    zlo, zhi = (hs.lo, hs.hi) if box is None else box
    ylo, yhi = hs.output_boxes(x0, box)
    w = hs.Lam.transpose(0, 2, 1) @ h                       # (K, 3)
    r = hs.Gam.T @ h + np.einsum("kij,ki->j", hs.L, mu)
    lin = np.minimum(zlo * r, zhi * r)
    nodes, arg, nmag = node_minima(w, mu, ylo, yhi, psi, g, grid)
    free = float(h @ (hs.Phi @ x0))
    cpl = np.einsum("ki,kij,j->k", mu, hs.Psi, x0)
    m = free + float(cpl.sum()) + float(lin.sum()) + float(nodes.sum())
    mag = abs(free) + float(np.abs(cpl).sum()) + float(np.abs(lin).sum()) + float(nmag.sum())
    return m, mag, arg


@dataclass(frozen=True, eq=False)
class DualCertificate:
    """Result of :meth:`DualSeparation.search` / :meth:`DualSeparation.certificate`: ``proven``
    when ``gap`` > 0 (already net of the rounding ``allowance``); ``h`` the direction (steered
    states), ``mu`` (K, 3) the multipliers; ``bound_limit`` the LP's optimum − 1 when the search
    stopped on it (no proof of this kind exists for the state up to the sampling), else NaN;
    ``lps`` the LPs solved."""

    proven: bool
    gap: float
    h: np.ndarray
    mu: np.ndarray
    N: int
    allowance: float = 0.0
    bound_limit: float = float("nan")
    lps: int = 0
    relaxed_plan: np.ndarray | None = None

    def explain(self) -> str:
        if not self.proven:
            return f"no dual separation proof for N = {self.N} (best gap {self.gap:.3g} <= 0)"
        return (f"no input sequence in U reaches X_f in N = {self.N} steps: a hyperplane separates X_f from a "
                f"convex superset of the reachable states that keeps the set-point/inner-loop coupling "
                f"(Lagrangian dual, gap {self.gap:.3g} > 0 net of a rounding allowance {self.allowance:.2g})")


class DualSeparation:
    """The bound of the module doc for one NMPC-t problem and yaw ψ.  :meth:`gap` (x0, h, μ)
    evaluates it rigorously; :meth:`search` finds (h, μ) by the cutting-plane LP.  Raises
    ValueError for a model without a :func:`horizon_structure`."""

    def __init__(self, problem, psi: float = 0.0, grid: int = GRID):
        veh = problem.vehicle
        hs = horizon_structure(problem.model, problem.N, veh.u_lower, veh.u_upper)
        if hs is None:
            raise ValueError(f"no lifted affine structure for the prediction model {problem.model.name!r}")
        self.hs, self.sep = hs, SeparationBound(problem, psi)
        self.psi, self.g, self.delta, self.N = float(psi), veh.g, problem.delta, problem.N
        self.grid = int(grid)
        self.P, self.Pinv = self.sep.P, self.sep.Pinv
        Lc = np.linalg.cholesky(0.5 * (self.Pinv + self.Pinv.T))
        self.C = math.sqrt(self.delta) * Lc.T                  # ‖C h‖ = sqrt(δ hᵀP⁻¹h)

    # ------------------------------------------------------------------ the rigorous bound
    def gap(self, x0, h, mu=None, box=None) -> float:
        """m(h, μ) − max_{X_f} hᵀx net of the rounding allowance (module doc): > 0 proves x0 ∉ X_N
        (no plan with set-points in ``box`` reaches X_f, when a sub-box of S is given)."""
        return self.evaluate(x0, h, mu, box)[0]

    def evaluate(self, x0, h, mu=None, box=None):
        """(gap net of the allowance, allowance, node minimisers (K, 3))."""
        hs = self.hs
        x0 = np.asarray(x0, float)
        h = np.asarray(h, float)
        mu = np.zeros((hs.K, 3)) if mu is None else np.asarray(mu, float).reshape(hs.K, 3)
        if h.shape != (hs.nz,) or not (np.all(np.isfinite(h)) and np.all(np.isfinite(mu))) or not np.any(h):
            return -np.inf, 0.0, None
        m, mag, arg = lower_bound(hs, x0, h, mu, self.psi, self.g, box, self.grid)
        centre = float(h @ self.sep.center(x0))
        ball = math.sqrt(max(float(self.delta * h @ self.Pinv @ h), 0.0))
        total = m - centre - ball
        allowance = ALLOWANCE * (mag + abs(centre) + ball)
        return total - allowance, allowance, arg

    def certificate(self, x0, h, mu=None, box=None) -> "DualCertificate":
        g, al, _ = self.evaluate(x0, h, mu, box)
        mu = np.zeros((self.hs.K, 3)) if mu is None else np.asarray(mu, float).reshape(self.hs.K, 3)
        return DualCertificate(bool(g > 0), float(g), np.asarray(h, float), mu, self.N, al)

    def _relaxed_plan(self, res, nv: int, lo, hi):
        """The set-points (N, 3) of the LP's primal (its multipliers on the rows q_j <= lo_j r_j,
        q_j <= hi_j r_j are the weights of z_j on lo_j, hi_j): a plan of the convexified problem
        that reaches X_f's polyhedral outer approximation — a start for the phase-1 search."""
        m = getattr(getattr(res, "ineqlin", None), "marginals", None)
        if m is None:
            return None
        a, b = np.maximum(-m[:nv], 0.0), np.maximum(-m[nv:2 * nv], 0.0)
        w = a + b
        z = np.where(w > 0, (a * lo + b * hi) / np.where(w > 0, w, 1.0), 0.5 * (lo + hi))
        return z.reshape(self.N, 3)

    # ------------------------------------------------------------------ the search
    def search(self, x0, starts=(), max_lps: int = 30, box=None) -> DualCertificate:
        """Find (h, μ) with a positive gap (module doc): first the given ``starts`` ((h, μ) pairs,
        e.g. a neighbouring state's), then the cutting-plane LP from the corners of the boxes."""
        from scipy.optimize import linprog
        from scipy.sparse import coo_matrix, vstack

        hs = self.hs
        x0 = np.asarray(x0, float)
        best = DualCertificate(False, -np.inf, np.zeros(hs.nz), np.zeros((hs.K, 3)), self.N)
        for h0, mu0 in starts:
            if h0 is None:
                continue
            c = self.certificate(x0, h0, mu0, box)
            if c.gap > best.gap:
                best = c
            if c.proven:
                return c
        nz, K, nv = hs.nz, hs.K, 3 * hs.N
        ih, imu, it, iq = 0, nz, nz + 3 * K, nz + 4 * K
        nvar = iq + nv
        zlo, zhi = (hs.lo, hs.hi) if box is None else box
        ylo, yhi = hs.output_boxes(x0, box)
        # objective: maximise hᵀ(Φx0 − x_s) + Σ μ_kᵀΨ_k x0 + Σ t_k + Σ q_j
        cost = np.zeros(nvar)
        cost[ih:imu] = hs.Phi @ x0 - self.sep.center(x0)
        cost[imu:it] = (hs.Psi @ x0).ravel()
        cost[it:iq] = 1.0
        cost[iq:] = 1.0
        # q_j <= lo_j r_j and q_j <= hi_j r_j, r = Γᵀh + Σ L_kᵀμ_k
        R = np.hstack([hs.Gam.T, hs.L.transpose(2, 0, 1).reshape(nv, 3 * K)])     # (nv, nz + 3K)
        rows = []
        for b in (zlo, zhi):
            blk = np.zeros((nv, nvar))
            blk[:, :imu + 3 * K] = -b[:, None] * R
            blk[np.arange(nv), iq + np.arange(nv)] = 1.0
            rows.append(coo_matrix(blk))
        rhs = [np.zeros(2 * nv)]
        # samples: the 8 corners of each Y_k
        corners = np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)], float)

        def sample_rows(Ys):                                  # Ys (K, S, 3): t_k − (Λ_kᵀ... )·h + μ_k·y <= 0
            Kk, S, _ = Ys.shape
            Acc = acceleration_array(Ys, self.psi, self.g)                       # (K, S, 3)
            Hc = -np.einsum("kij,ksj->ksi", hs.Lam, Acc)                          # coefficients of h
            r_idx = np.arange(Kk * S)
            k_idx = np.repeat(np.arange(Kk), S)
            data = [Hc.reshape(-1, nz), Ys.reshape(-1, 3), np.ones((Kk * S, 1))]
            cols = [np.tile(np.arange(nz), (Kk * S, 1)), imu + 3 * k_idx[:, None] + np.arange(3),
                    (it + k_idx)[:, None]]
            ri = np.concatenate([np.repeat(r_idx, c.shape[1]) for c in cols])
            ci = np.concatenate([c.ravel() for c in cols])
            di = np.concatenate([d.ravel() for d in data])
            return coo_matrix((di, (ri, ci)), shape=(Kk * S, nvar))

        Ys = ylo[:, None, :] + (yhi - ylo)[:, None, :] * corners[None]
        rows.append(sample_rows(Ys))
        rhs.append(np.zeros(K * len(corners)))
        cut = np.zeros((2 * nz, nvar))
        cut[:nz, :nz], cut[nz:, :nz] = self.C, -self.C
        rows.append(coo_matrix(cut))
        rhs.append(np.ones(2 * nz))
        lps = 0
        for _ in range(max_lps):
            res = linprog(-cost, A_ub=vstack(rows).tocsr(), b_ub=np.concatenate(rhs), bounds=(None, None),
                          method="highs")
            lps += 1
            if res.status != 0:
                break
            opt = -res.fun
            if opt <= 1.0 + 1e-9:                              # the relaxation cannot prove x0
                return DualCertificate(False, best.gap, best.h, best.mu, self.N, best.allowance, opt - 1.0, lps,
                                       self._relaxed_plan(res, nv, zlo, zhi))
            v = res.x
            h, mu = v[:nz], v[imu:it].reshape(K, 3)
            n = np.linalg.norm(self.C @ h)
            if not n > 0:
                break
            h, mu = h / n, mu / n
            g, al, arg = self.evaluate(x0, h, mu, box)
            if g > best.gap:
                best = DualCertificate(bool(g > 0), float(g), h, mu, self.N, al, lps=lps)
            if g > 0:
                return DualCertificate(True, float(g), h, mu, self.N, al, lps=lps)
            u = self.C @ h
            u /= np.linalg.norm(u)
            c = np.zeros((1, nvar))
            c[0, :nz] = u @ self.C
            rows.append(coo_matrix(c))
            rhs.append(np.ones(1))
            if arg is not None:
                rows.append(sample_rows(arg[:, None, :]))
                rhs.append(np.zeros(K))
        return DualCertificate(False, best.gap, best.h, best.mu, self.N, best.allowance, lps=lps)


class ProofCheck:
    """Re-evaluates the infeasibility proofs of X_N tables for one problem, independently of the
    search that found them: a direction h alone by the plain reachability bound
    (:class:`~thrust_nmpc.nmpc.reachability.SeparationBound`), (h, μ) by the dual separation bound;
    the bounds are built once per yaw."""

    def __init__(self, problem):
        self.problem = problem
        self._plain: dict = {}
        self._dual: dict = {}

    def gap(self, x0, psi: float, h, mu=None, tree=None) -> float:
        """The proof's gap at x0 (> 0: x0 ∉ X_N is proved); -inf for a malformed proof.  ``tree``:
        a :class:`BranchProof` (or its JSON text), re-walked by :func:`branch_gap`."""
        if tree is not None:
            d = self._dual.setdefault(psi, DualSeparation(self.problem, psi))
            t = BranchProof.from_json(tree).tree if isinstance(tree, str) else tree.tree
            return branch_gap(d, x0, t)
        h = np.asarray(h, float)
        if mu is None or (np.ndim(mu) == 0 and not np.isfinite(mu)):
            b = self._plain.setdefault(psi, SeparationBound(self.problem, psi))
            return b.gap(x0, h)
        d = self._dual.setdefault(psi, DualSeparation(self.problem, psi))
        mu = np.asarray(mu, float)
        if mu.size != 3 * d.hs.K:
            return -np.inf
        return d.gap(x0, h, mu)


# ---------------------------------------------------------------- branch and bound over the set-points
def _round_sig(a, digits: int) -> list:
    return [float(f"{v:.{digits}g}") for v in np.ravel(a)]


@dataclass(frozen=True, eq=False)
class BranchProof:
    """A proof by bisection of the set-point box S (module doc of :func:`branch_and_bound`):
    ``tree`` in depth-first preorder, each entry ``["s", j, m]`` (split z_j at m: the lower half
    first) or ``["l", h, mu]`` (a leaf: the dual separation (h, μ) on that sub-box); ``min_gap``
    the smallest leaf gap (net of its allowance); ``nodes`` the boxes examined."""

    tree: list
    min_gap: float
    nodes: int

    @property
    def leaves(self) -> int:
        return sum(1 for e in self.tree if e[0] == "l")

    def to_json(self) -> str:
        import json
        return json.dumps(self.tree, separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str) -> "BranchProof":
        import json
        return cls(json.loads(text), float("nan"), 0)

    def explain(self) -> str:
        return (f"no input sequence in U reaches X_f: the set-point box split into {self.leaves} boxes, each "
                f"proved by a dual separation (smallest gap {self.min_gap:.3g} > 0)")


def branch_gap(ds: "DualSeparation", x0, tree) -> float:
    """Re-evaluate a :class:`BranchProof` tree at x0: the smallest leaf gap (> 0 proves x0 ∉ X_N:
    the leaves partition S by construction of the walk); -inf for a malformed tree (an index or a
    split point outside its box, leaves missing or left over)."""
    hs = ds.hs
    pos = 0
    worst = np.inf

    def walk(lo, hi):
        nonlocal pos, worst
        if pos >= len(tree):
            raise ValueError("missing entries")
        e = tree[pos]
        pos += 1
        if e[0] == "s":
            j, m = int(e[1]), float(e[2])
            if not (0 <= j < len(lo) and lo[j] < m < hi[j]):
                raise ValueError("bad split")
            a_hi, b_lo = hi.copy(), lo.copy()
            a_hi[j], b_lo[j] = m, m
            walk(lo, a_hi)
            walk(b_lo, hi)
        elif e[0] == "l":
            h, mu = np.asarray(e[1], float), np.asarray(e[2], float)
            if h.size != hs.nz or mu.size != 3 * hs.K:
                raise ValueError("bad leaf")
            worst = min(worst, ds.gap(x0, h, mu, (lo, hi)))
        else:
            raise ValueError("bad entry")

    try:
        walk(hs.lo.copy(), hs.hi.copy())
    except (ValueError, TypeError, IndexError):
        return -np.inf
    return float(worst) if pos == len(tree) else -np.inf


def _nested(tree):
    """The preorder list of a :class:`BranchProof` as nested tuples (None when malformed)."""
    pos = 0

    def parse():
        nonlocal pos
        e = tree[pos]
        pos += 1
        if e[0] == "s":
            return ("s", int(e[1]), float(e[2]), parse(), parse())
        return ("l", np.asarray(e[1], float), np.asarray(e[2], float))
    try:
        out = parse()
    except (IndexError, TypeError, ValueError, RecursionError):
        return None
    return out if pos == len(tree) else None


def branch_and_bound(ds: "DualSeparation", x0, max_nodes: int = 200, start=None, digits: int = 6,
                     hint: "BranchProof | None" = None, max_lps: int = 8) -> BranchProof | None:
    """Prove x0 ∉ X_N by bisecting S = U^N until every box has a dual separation proof (None when
    ``max_nodes`` boxes do not suffice).  Why it tightens: the relaxation replaces each node's
    T·d(φ, θ) by its convex envelope over the output box, and that envelope's gap grows with the
    product of the thrust and angle ranges; halving a set-point's range shrinks the boxes of the
    nodes it drives.  The variable split is the one of largest relative width, thrust set-points
    counted double (the thrust range is what lets a level attitude pretend to a lateral
    acceleration in the envelope), at its midpoint; depth first, each box starting from its
    parent's (h, μ).  A leaf's (h, μ) is stored rounded to ``digits`` significant digits when the
    rounded pair still proves its box (any (h, μ) gives a valid bound), in full otherwise.
    ``hint``: the tree of a neighbouring state, followed first (its splits, its leaves' (h, μ)
    tried as they are, then as starts), so that a grid line's band costs a few evaluations per
    state; ``max_lps`` LPs per box."""
    hs = ds.hs
    x0 = np.asarray(x0, float)
    span = hs.hi - hs.lo
    weight = np.ones_like(span)
    weight[0::3] = 2.0
    tree: list = []
    nodes = 0
    worst = np.inf

    def leaf(c, lo, hi):
        nonlocal worst
        h, mu = _round_sig(c.h, digits), _round_sig(c.mu, digits)
        g = ds.gap(x0, np.array(h), np.array(mu), (lo, hi))
        if not g > 0:
            h, mu, g = c.h.tolist(), c.mu.ravel().tolist(), c.gap
        tree.append(["l", h, mu])
        worst = min(worst, g)
        return True

    def follow(lo, hi, node, start):
        """Follow the hint's subtree ``node`` on the box (lo, hi)."""
        nonlocal nodes
        if node is None:
            return prove(lo, hi, start)
        if node[0] == "l":
            nodes += 1
            c = ds.certificate(x0, node[1], node[2], (lo, hi)) if node[2].size == 3 * hs.K else None
            if c is not None and c.proven:
                return leaf(c, lo, hi)
            nodes -= 1
            return prove(lo, hi, (node[1], node[2]))
        _, j, m, left, right = node
        if not (0 <= j < len(lo) and lo[j] < m < hi[j]):
            return prove(lo, hi, start)
        tree.append(["s", j, m])
        a_hi, b_lo = hi.copy(), lo.copy()
        a_hi[j], b_lo[j] = m, m
        return follow(lo, a_hi, left, start) and follow(b_lo, hi, right, start)

    def prove(lo, hi, start):
        nonlocal nodes
        nodes += 1
        if nodes > max_nodes:
            return False
        c = ds.search(x0, starts=[start] if start is not None else (), box=(lo, hi), max_lps=max_lps)
        if c.proven:
            return leaf(c, lo, hi)
        j = int(np.argmax(weight * (hi - lo) / span))
        m = 0.5 * (lo[j] + hi[j])
        if not lo[j] < m < hi[j]:
            return False
        tree.append(["s", j, m])
        a_hi, b_lo = hi.copy(), lo.copy()
        a_hi[j], b_lo[j] = m, m
        return prove(lo, a_hi, (c.h, c.mu)) and prove(b_lo, hi, (c.h, c.mu))

    root = _nested(hint.tree) if hint is not None else None
    if not follow(hs.lo.copy(), hs.hi.copy(), root, start):
        return None
    return BranchProof(tree, float(worst), nodes)
