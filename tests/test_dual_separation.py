"""The dual separation proof of NMPC-t infeasibility (thrust_nmpc/nmpc/dual_separation.py): the
lifted prediction equals the model, the node minima are lower bounds, the bound never exceeds
hᵀx(N) of a plan (sampled and locally minimised plans), a proved state has no feasible plan from
many starts, a certificate moved to a feasible state fails — on the flight model and on a
hand-built second-order (overshooting) inner loop."""
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.optimize import minimize

from thrust_nmpc.analysis.feasibility import FeasibilityOracle, verify_plan
from thrust_nmpc.io import load_scenario
from thrust_nmpc.model.dynamics import acceleration_array
from thrust_nmpc.nmpc import NMPCProblem
from thrust_nmpc.nmpc.dual_separation import (DualSeparation, ProofCheck, horizon_structure, horizon_structure_of,
                                              lower_bound, node_minima)
from thrust_nmpc.nmpc.reachability import AffineStructure, SeparationBound

#: a state of the flight y–v_y slice that the plain reachability bound leaves unproved (unknown
#: on the committed 41 × 41 slice's neighbourhood) and the dual separation proves
PROVED = (0.36, -0.15)


@pytest.fixture(scope="module")
def flight(flight_reference):
    pr = flight_reference.problem                # conftest: the design before the files' robustness tuning
    return SimpleNamespace(problem=pr, dual=DualSeparation(pr, 0.0))


def _state(pr, y, vy):
    x = pr.model.x_e.copy()
    x[1], x[4] = y, vy
    return x


def _hx(hs, x0, h, z, psi, g):
    return float(h @ hs.terminal(x0, z, acceleration_array(hs.outputs(x0, z), psi, g)))


def _min_hx(hs, x0, h, psi, g, rng, starts=6):
    """min over plans of hᵀx(N) found by L-BFGS-B from random plans (a local minimum: >= the true one)."""
    best = np.inf
    for _ in range(starts):
        r = minimize(lambda z: _hx(hs, x0, h, z, psi, g), rng.uniform(hs.lo, hs.hi), method="L-BFGS-B",
                     bounds=list(zip(hs.lo, hs.hi)))
        best = min(best, r.fun)
    return best


def test_lifted_prediction_is_the_flight_model(flight):
    pr, hs = flight.problem, flight.dual.hs
    veh = pr.vehicle
    rng = np.random.default_rng(3)
    for _ in range(3):
        x0 = pr.model.x_e.copy()
        x0[:6] = rng.normal(0, 0.5, 6)
        x0[6:8] = rng.uniform(-0.15, 0.15, 2)
        x0[8] = rng.uniform(5, 15)
        x0[9:] = rng.normal(0, 0.2, 3)
        U = rng.uniform(veh.u_lower, veh.u_upper, (pr.N, 3))
        X = pr.model.rollout_inputs(x0, U, 0.4)
        Y = hs.outputs(x0, U.ravel())
        XN = hs.terminal(x0, U.ravel(), acceleration_array(Y, 0.4, veh.g))
        np.testing.assert_allclose(XN, X[-1][:hs.nz], atol=1e-12)
        lo, hi = hs.output_boxes(x0)
        assert np.all(Y >= lo) and np.all(Y <= hi)
        # the lag states at the stage boundaries are the node-0 outputs of the next stage
        np.testing.assert_allclose(Y[hs.stage == 1][0][1:], X[1][6:8], atol=1e-12)


def test_node_minima_are_lower_bounds_and_tight():
    rng = np.random.default_rng(0)
    K = 6
    w, mu = rng.normal(size=(K, 3)), rng.normal(size=(K, 3))
    lo = np.column_stack([rng.uniform(0, 8, K), rng.uniform(-0.17, 0, K), rng.uniform(-0.17, 0, K)])
    hi = lo + np.column_stack([rng.uniform(1, 10, K), rng.uniform(0.01, 0.17, K), rng.uniform(0.01, 0.17, K)])
    b, arg, _ = node_minima(w, mu, lo, hi, 0.7, 9.81, grid=17)
    Y = lo[:, None] + (hi - lo)[:, None] * rng.random((K, 20000, 3))
    Y[:, :8] = lo[:, None] + (hi - lo)[:, None] * np.array([[a, c, d] for a in (0, 1) for c in (0, 1) for d in (0, 1)])
    f = np.einsum("ki,ksi->ks", w, acceleration_array(Y, 0.7, 9.81)) - np.einsum("ki,ksi->ks", mu, Y)
    assert np.all(b <= f.min(axis=1))
    assert np.all(f.min(axis=1) - b < 1e-2 * (1 + np.abs(w).sum(axis=1)))   # tight (17-point grid)
    fa = np.einsum("ki,ki->k", w, acceleration_array(arg, 0.7, 9.81)) - np.einsum("ki,ki->k", mu, arg)
    assert np.all(fa >= b)


def test_bound_never_exceeds_a_plan(flight):
    """For random directions and multipliers, m(h, μ) <= hᵀx(N) of random plans and of locally
    minimised plans (a wrong bound would be caught here)."""
    pr, ds = flight.problem, flight.dual
    hs, g = ds.hs, pr.vehicle.g
    rng = np.random.default_rng(1)
    for y, vy in [(0.3, -0.4), (0.0, 0.9), PROVED]:
        x0 = _state(pr, y, vy)
        for scale in (0.0, 1.0, 10.0):
            h = rng.normal(size=hs.nz)
            mu = scale * rng.normal(size=(hs.K, 3))
            m, _, _ = lower_bound(hs, x0, h, mu, 0.0, g)
            Z = rng.uniform(hs.lo, hs.hi, (50, hs.lo.size))
            assert m <= min(_hx(hs, x0, h, z, 0.0, g) for z in Z)
            assert m <= _min_hx(hs, x0, h, 0.0, g, rng, starts=2) + 1e-9


def test_dual_proof_where_the_plain_bound_fails(flight):
    """PROVED: no plain reachability proof, a dual separation proof; its bound is below every
    plan's hᵀx(N); no plan reaches X_f from many starts; moved to rest (feasible) or with its
    multipliers dropped, the certificate fails; ProofCheck re-evaluates it."""
    pr, ds = flight.problem, flight.dual
    x0 = _state(pr, *PROVED)
    assert not SeparationBound(pr, 0.0).certificate(x0, maxiter=1000).proven
    c = ds.search(x0)
    assert c.proven and c.gap > 0 and c.allowance > 0 and "Lagrangian dual" in c.explain()
    hs, g = ds.hs, pr.vehicle.g
    rng = np.random.default_rng(2)
    m, _, _ = lower_bound(hs, x0, c.h, c.mu, 0.0, g)
    assert m <= _min_hx(hs, x0, c.h, 0.0, g, rng)
    o = FeasibilityOracle(pr, 0.0)
    for _ in range(6):
        v, U = o._shoot(x0, rng.uniform(pr.vehicle.u_lower, pr.vehicle.u_upper, (pr.N, 3)))
        assert not verify_plan(pr, x0, 0.0, U)[0]
    assert not ds.certificate(pr.model.x_e, c.h, c.mu).proven
    assert not ds.certificate(x0, c.h, None).proven
    check = ProofCheck(pr)
    assert check.gap(x0, 0.0, c.h, c.mu.ravel()) > 0
    assert not check.gap(x0, 0.0, c.h) > 0
    assert check.gap(x0, 0.0, c.h, c.mu.ravel()[:-1]) == -np.inf


def test_feasible_states_are_never_proved(flight):
    """States with verified plans (rest, Section VI's x0): the search stops on the LP (the
    relaxation cannot separate them) and hands back a relaxed plan."""
    pr, ds = flight.problem, flight.dual
    for x in (pr.model.x_e, _state(pr, 0.15, -0.1)):
        c = ds.search(x)
        assert not c.proven and c.bound_limit <= 0
        assert c.relaxed_plan is not None and pr.vehicle.contains_input(c.relaxed_plan, tol=1e-9).all()


# ---------------------------------------------------------------- a second-order inner loop
def _second_order_structure(dt=0.1, omega=20.0, zeta=0.4, tau_T=0.1):
    """p, v, (φ, φ̇), (θ, θ̇), T: second-order roll and pitch (overshoot for ζ < 1), first-order
    thrust, Simpson's rule on the nodes 0, dt/2, dt (one RK4 substep), discretised exactly."""
    Ac = np.array([[0.0, 1.0], [-omega ** 2, -2 * zeta * omega]])
    Bc = np.array([0.0, omega ** 2])

    def chan(t):                       # [φ(t), φ̇(t)] = E [φ0, φ̇0] + F s
        Big = np.zeros((3, 3))
        Big[:2, :2], Big[:2, 2] = Ac, Bc
        Ex = expm(Big * t)
        return Ex[:2, :2], Ex[:2, 2]
    nx, M = 11, 3
    t_nodes = np.array([0.0, dt / 2, dt])
    b = dt * np.array([1 / 6, 4 / 6, 1 / 6])
    c = dt * dt * np.array([1 / 6, 2 / 6, 0.0])
    A = np.eye(nx)
    A[:3, 3:6] = dt * np.eye(3)
    B = np.zeros((nx, 3))
    for i0, q in ((6, 1), (8, 2)):
        E, F = chan(dt)
        A[i0:i0 + 2, i0:i0 + 2], B[i0:i0 + 2, q] = E, F
    lam = np.exp(-dt / tau_T)
    A[10, 10], B[10, 0] = lam, 1 - lam
    W = np.zeros((M, nx, 3))
    Mx, Ms = np.zeros((M, 3, nx)), np.zeros((M, 3, 3))
    for n, t in enumerate(t_nodes):
        W[n, :3], W[n, 3:6] = c[n] * np.eye(3), b[n] * np.eye(3)
        ln = np.exp(-t / tau_T)
        Mx[n, 0, 10], Ms[n, 0, 0] = ln, 1 - ln
        for ch, i0 in ((1, 6), (2, 8)):
            E, F = chan(t)
            Mx[n, ch, i0:i0 + 2], Ms[n, ch, ch] = E[0], F[0]
    return AffineStructure(A, B, W, Mx, Ms, nx, (10, 6, 8), np.ones(3))


def test_second_order_inner_loop():
    """The lifted prediction of an overshooting second-order loop equals its step; its outputs
    leave hull(y(0), k·U) (no convex combination) but stay in the exact boxes; the bound stays
    below every plan's hᵀx(N) with multipliers of either sign."""
    st = _second_order_structure()
    eps, Tl, g, N = np.radians(10), 19.62, 9.81, 6
    lo, hi = np.array([0.0, -eps, -eps]), np.array([Tl, eps, eps])
    hs = horizon_structure_of(st, N, lo, hi)
    assert hs is not None and hs.L.min() < -1e-3          # an impulse response of either sign
    rng = np.random.default_rng(4)
    x0 = np.zeros(11)
    x0[:6] = rng.normal(0, 0.3, 6)
    x0[10] = g
    overshoot = 0.0
    for _ in range(20):
        Z = np.where(rng.random((N, 3)) < 0.5, lo, hi)
        x = x0.copy()
        for i in range(N):
            x = st.step(x[None], Z[i][None], 0.2, g)[0]
        Y = hs.outputs(x0, Z.ravel())
        np.testing.assert_allclose(hs.terminal(x0, Z.ravel(), acceleration_array(Y, 0.2, g)), x, atol=1e-12)
        ylo, yhi = hs.output_boxes(x0)
        assert np.all(Y >= ylo) and np.all(Y <= yhi)
        overshoot = max(overshoot, np.abs(Y[:, 1:]).max() - eps)
    assert overshoot > 1e-3                                # the roll exceeds ε_c: not a convex combination
    for scale in (0.0, 3.0):
        h = rng.normal(size=11)
        mu = scale * rng.normal(size=(hs.K, 3))
        m, _, _ = lower_bound(hs, x0, h, mu, 0.2, g)
        Zs = rng.uniform(hs.lo, hs.hi, (100, hs.lo.size))
        assert m <= min(_hx(hs, x0, h, z, 0.2, g) for z in Zs)
        assert m <= _min_hx(hs, x0, h, 0.2, g, rng, starts=3) + 1e-9


def test_outputs_that_feel_the_accelerations_have_no_structure():
    st = _second_order_structure()
    Mx = st.Mx.copy()
    Mx[1, 1, 4] = 0.1                                      # roll driven by v_y: not a linear inner loop
    bad = AffineStructure(st.A, st.B, st.W, Mx, st.Ms, st.nz, st.lag_index, st.gains)
    assert horizon_structure_of(bad, 3, np.zeros(3), np.ones(3)) is None


def test_paper_model_has_a_direct_structure():
    pr = NMPCProblem(load_scenario("1")[0].design)
    hs = horizon_structure(pr.model, pr.N, pr.vehicle.u_lower, pr.vehicle.u_upper)
    assert hs is not None and not hs.Gam.any() and hs.K == pr.N
    np.testing.assert_array_equal(hs.L[0][:, :3], np.eye(3))


# ---------------------------------------------------------------- bisection of the set-points
def test_branch_and_bound_proves_the_band_next_to_the_boundary(flight):
    """y = 0.26 m at rest (0.28 m is proved without bisection): the dual separation alone cannot
    prove it, its bisection can (15 boxes; 0.24 m needs ~475, the same checks at 8 times the cost); the tree
    re-walks to a positive gap; no plan reaches X_f from many starts; a tampered tree (one leaf's
    multipliers dropped, a leaf removed, a split moved outside its box) or the tree moved to a
    feasible state (y = 0.2 m, with a verified plan) fails."""
    from thrust_nmpc.nmpc.dual_separation import BranchProof, branch_and_bound, branch_gap
    from thrust_nmpc.nmpc.lifted_phase1 import LiftedPhase1
    pr, ds = flight.problem, flight.dual
    x0 = _state(pr, 0.26, 0.0)
    assert not ds.search(x0).proven
    t = branch_and_bound(ds, x0, max_nodes=600)
    assert t is not None and t.leaves > 1 and t.min_gap > 0 and "boxes" in t.explain()
    tree = BranchProof.from_json(t.to_json()).tree
    assert branch_gap(ds, x0, tree) > 0
    lp = LiftedPhase1(ds.hs, ds.P, 0.0, pr.vehicle.g)
    rng = np.random.default_rng(5)
    for _ in range(8):
        v, U = lp.solve(x0, ds.sep.center(x0), rng.uniform(pr.vehicle.u_lower, pr.vehicle.u_upper, (pr.N, 3)))
        assert v > pr.delta and not verify_plan(pr, x0, 0.0, U)[0]
    leaf = next(i for i, e in enumerate(tree) if e[0] == "l")
    bad = [list(e) for e in tree]
    bad[leaf] = ["l", bad[leaf][1], [0.0] * len(bad[leaf][2])]
    assert not branch_gap(ds, x0, bad) > 0
    assert branch_gap(ds, x0, tree[:leaf] + tree[leaf + 1:]) == -np.inf
    split = next(i for i, e in enumerate(tree) if e[0] == "s")
    moved = [list(e) for e in tree]
    moved[split] = ["s", moved[split][1], 1e3]
    assert branch_gap(ds, x0, moved) == -np.inf
    x_f = _state(pr, 0.2, 0.0)
    v, U = lp.solve(x_f, ds.sep.center(x_f), np.tile(pr.model.u_e, (pr.N, 1)))
    assert verify_plan(pr, x_f, 0.0, U)[0]
    assert not branch_gap(ds, x_f, tree) > 0
    assert ProofCheck(pr).gap(x0, 0.0, None, tree=t.to_json()) > 0


def test_plain_bound_output_box_is_inside_the_first_order_hull(flight):
    """For first-order lags the union of the exact output boxes lies in hull(y(0), k·U) (the box
    the plain bound was derived with; tighter, as a lag never quite reaches k·s in N steps) and
    contains every output of a plan."""
    pr = flight.problem
    b = SeparationBound(pr, 0.0)
    x0 = pr.model.x_e.copy()
    x0[6], x0[7], x0[8] = 0.3, -0.05, 25.0
    lo, hi = b.output_box(x0)
    k, veh = pr.model.loop.gains, pr.vehicle
    h_lo = np.minimum(k * veh.u_lower, x0[[8, 6, 7]])
    h_hi = np.maximum(k * veh.u_upper, x0[[8, 6, 7]])
    assert np.all(lo >= h_lo - 1e-9) and np.all(hi <= h_hi + 1e-9)      # (the boxes are padded by 1e-12 relative)
    np.testing.assert_allclose(hi[:2], [25.0, 0.3], atol=1e-9)
    hs = flight.dual.hs
    Z = np.where(np.random.default_rng(7).random((200, hs.lo.size)) < 0.5, hs.lo, hs.hi)
    Y = np.stack([hs.outputs(x0, z) for z in Z])
    assert np.all(Y >= lo - 1e-12) and np.all(Y <= hi + 1e-12)
