"""Proved lower bounds of V_N (certificates/value_bounds.py), checked independently: the closed
forms against brute-force minimisation over a grid of U, the bound against the cost of feasible
plans (any plan's cost is >= V_N >= the bound), and its tightness (a bound too high by a relative
1e-6 would exceed the cost of the optimal plan: caught)."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from thrust_nmpc.certificates.value_bounds import stage_lower_bound, support_min, value_lower_bound
from thrust_nmpc.errors import ParameterError
from thrust_nmpc.model import stage_cost
from thrust_nmpc.model.dynamics import acceleration_array, simulate

X0 = np.array([0.0, 0.15, -0.1, 0.0, 0.0, 0.0])


def grid_of_U(vehicle, n_T=41, n_a=61):
    T, ph, th = np.meshgrid(np.linspace(0, vehicle.T_limit, n_T), np.linspace(-vehicle.eps_c, vehicle.eps_c, n_a),
                            np.linspace(-vehicle.eps_c, vehicle.eps_c, n_a), indexing="ij")
    return np.stack([T.ravel(), ph.ravel(), th.ravel()], -1)


def plan_cost(x0, U, Q, R, vehicle, psi=0.0):
    X = simulate(x0, U, psi, vehicle)
    return sum(float(stage_cost(X[k], U[k], Q, R, vehicle.u_e)) for k in range(len(U)))


@pytest.fixture(scope="module")
def optimal_plans(table_iv):
    """u-NMPC plans from Section VI's x0 (multistart lowest value), N = 5 and 12."""
    from thrust_nmpc.certificates import certify
    from thrust_nmpc.nmpc.problem import NMPCProblem
    from thrust_nmpc.nmpc.solver import NMPCSolver
    out = {}
    for N in (5, 12):
        s = NMPCSolver(NMPCProblem(certify(table_iv.spec.replace(N=N))), "cyipopt", mode="persistent")
        best, _ = s.solve_multistart(X0, 0.0, starts=2)
        assert best.success
        out[N] = best
    return out


@pytest.mark.parametrize("psi", [0.0, 0.9, -2.6])
def test_support_min_is_the_minimum_over_U(vehicle, psi):
    rng = np.random.default_rng(3)
    W = rng.standard_normal((40, 3)) * rng.choice([1e-3, 1.0, 30.0], (40, 1))
    sig, u = support_min(W, psi, vehicle)
    a = acceleration_array(grid_of_U(vehicle), psi, vehicle.g)
    brute = (W @ a.T).min(axis=1)
    assert np.all(sig <= brute + 1e-12 * np.abs(W).sum(axis=1))
    assert vehicle.contains_input(u, tol=1e-12).all()
    np.testing.assert_allclose(np.einsum("ni,ni->n", W, acceleration_array(u, psi, vehicle.g)), sig, rtol=1e-12, atol=1e-14)


@settings(max_examples=40, deadline=None)
@given(w=st.lists(st.floats(-1, 1), min_size=3, max_size=3), scale=st.sampled_from([1e-5, 1e-3, 3e-2, 1.0]),
       u=st.lists(st.floats(0, 1), min_size=3, max_size=3), psi=st.floats(-math.pi, math.pi),
       r=st.sampled_from([0.0, 0.01, 0.5]))
def test_stage_bound_below_the_minimum_over_U(vehicle, w, scale, u, psi, r):
    """σ(w) = min_U (u − u_e)ᵀR(u − u_e) + wᵀa_ψ(u) >= the bound, for any ū (brute force on a grid
    of U refined near its best point)."""
    w = scale * np.asarray(w)
    R = r * np.diag([1.0, 2.0, 0.5])
    lo, hi = vehicle.u_lower, vehicle.u_upper
    ub = lo + (hi - lo) * np.asarray(u)
    bound = float(stage_lower_bound(w[None], ub[None], R, vehicle, psi)[0])
    G = grid_of_U(vehicle, 31, 31)
    f = np.einsum("ki,ij,kj->k", G - vehicle.u_e, R, G - vehicle.u_e) + acceleration_array(G, psi, vehicle.g) @ w
    assert bound <= f.min() + 1e-12 * (1 + abs(f.min()))


def test_stage_bound_is_tight_at_the_minimiser(vehicle):
    """Small multipliers (unsaturated stages): at the minimiser of f the bound equals f(ū)."""
    import scipy.optimize
    R = 0.01 * np.eye(3)
    rng = np.random.default_rng(5)
    for _ in range(10):
        w = 1e-3 * rng.standard_normal(3)
        f = lambda u: float((u - vehicle.u_e) @ R @ (u - vehicle.u_e) + w @ acceleration_array(u, 0.0, vehicle.g))  # noqa: E731
        r = scipy.optimize.minimize(f, vehicle.u_e, method="L-BFGS-B", bounds=list(zip(vehicle.u_lower, vehicle.u_upper)),
                                    options={"ftol": 1e-16, "gtol": 1e-14})
        bound = float(stage_lower_bound(w[None], r.x[None], R, vehicle)[0])
        assert bound <= r.fun + 1e-15 and bound == pytest.approx(r.fun, abs=1e-10)


@pytest.mark.parametrize("N", [5, 12])
def test_value_bound_is_tight_and_below_every_plan(table_iv, optimal_plans, N):
    """At Section VI's x0 the dual bound at the optimal plan's costates equals the plan's cost to
    1e-9 (the plan is proved globally optimal), and no feasible plan costs less."""
    s, v = table_iv.spec, table_iv.spec.vehicle
    best = optimal_plans[N]
    U = v.saturate(best.u)
    J = plan_cost(X0, U, s.Q, s.R, v)
    lb = value_lower_bound(X0, N, s.Q, s.R, v, 0.0, plan_u=U)
    assert lb.value <= J and J < lb.value * (1 + 1e-6)           # +1e-6 on the bound would exceed a plan's cost
    assert J - lb.value < 1e-9
    assert lb.value == pytest.approx({5: 0.15679771, 12: 0.29708264}[N], abs=1e-7)
    rng = np.random.default_rng(N)
    for scale in (1e-3, 1e-2, 0.1):                               # other plans: bounds below, costs above
        Up = v.saturate(U + scale * rng.standard_normal(U.shape))
        assert value_lower_bound(X0, N, s.Q, s.R, v, 0.0, plan_u=Up).value <= J
        assert plan_cost(X0, Up, s.Q, s.R, v) >= lb.value
    for _ in range(50):                                           # random admissible plans
        Ur = v.u_lower + (v.u_upper - v.u_lower) * rng.random((N, 3))
        assert plan_cost(X0, Ur, s.Q, s.R, v) >= lb.value


def test_value_bound_without_a_plan_and_edge_cases(table_iv):
    s, v = table_iv.spec, table_iv.spec.vehicle
    first = float(X0 @ s.Q @ X0)
    one = value_lower_bound(X0, 1, s.Q, s.R, v)
    assert one.value <= first and one.value == pytest.approx(first, rel=1e-12)
    rough = value_lower_bound(X0, 5, s.Q, s.R, v, gains=s.gains)     # the u_loc rollout's costates
    assert first * (1 - 1e-9) <= rough.value <= 0.15679772
    with pytest.raises(ParameterError, match="plan_u"):
        value_lower_bound(X0, 5, s.Q, s.R, v)
    with pytest.raises(ParameterError, match="plan_u has shape"):
        value_lower_bound(X0, 5, s.Q, s.R, v, plan_u=np.zeros((3, 3)))
    with pytest.raises(ParameterError, match="Q must be positive definite"):
        value_lower_bound(X0, 5, -np.eye(6), s.R, v, plan_u=np.zeros((5, 3)))
    with pytest.raises(ParameterError, match="N="):
        value_lower_bound(X0, 0, s.Q, s.R, v, plan_u=np.zeros((5, 3)))
