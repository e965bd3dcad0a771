"""The certificate optimiser (certificates/optimize.py): the axis fast paths against the general
6×6 code, the smallest certified horizon, the largest certified level at a horizon, and the
optimised certificates checked independently (general code with the proved X_f level; the growth
bound and u_loc ∈ U sampled along the nonlinear model)."""
import numpy as np
import pytest

from thrust_nmpc.analysis.horizon_validation import covers, validate_horizon_certificate
from thrust_nmpc.certificates import (AxisProblem, Ellipsoid, growth_gammas, horizon_certificate, local_ingredients,
                                      lyapunov_gamma, optimize_certificate)
from thrust_nmpc.model import quadratic_form, stage_cost, step, u_loc

X0 = [0.0, 0.15, -0.1, 0.0, 0.0, 0.0]


@pytest.fixture(scope="module")
def spec4(table_iv):
    return table_iv.spec


@pytest.fixture(scope="module")
def growth_at(spec4):
    """The growth certificates optimised for the largest level at N = 5, 6, 10."""
    return {N: optimize_certificate(spec4, "growth", horizon=N).certificate for N in (5, 6, 10)}


def sampled_growth_margin(cert, n=300, steps=None, seed=0):
    """min over sampled x ∈ X_f (half on ∂X_f) and ψ of γ_k ℓ*(x) − Σ_{i<k} ℓ(x_i, u_loc(x_i)) (k <= N)
    along the nonlinear model, over ℓ*(x), and the worst input margin of u_loc on the way."""
    s = cert.spec
    ing = local_ingredients(s, "exact")
    rng = np.random.default_rng(seed)
    E = Ellipsoid(ing.P, ing.delta)
    X = np.vstack([E.sample_boundary(n // 2, rng), E.sample_interior(n - n // 2, rng)])
    psi = rng.uniform(-np.pi, np.pi, n)
    lstar = quadratic_form(X, s.Q)
    acc, worst, worst_u = np.zeros(n), np.inf, np.inf
    x = X.copy()
    for k in range(steps or cert.N):
        u = u_loc(x, s.gains, psi, s.vehicle)
        worst_u = min(worst_u, float(s.vehicle.input_margin(u).min()))
        acc += stage_cost(x, u, s.Q, s.R, s.vehicle.u_e)
        worst = min(worst, float(np.min((cert.gammas[k] * lstar - acc) / lstar)))
        x = step(x, u, psi, s.vehicle)
    return worst, worst_u


def test_axis_fast_paths_match_general(spec4):
    ax = AxisProblem.from_spec(spec4)
    for rule in ("exact", "eq34"):
        ing = local_ingredients(spec4, rule)
        np.testing.assert_allclose(ax.growth(-1.2, -0.8, 1.0, 30, rule), growth_gammas(ing.A_cl, ing.Q_star, spec4.Q, 30),
                                   rtol=1e-12)
        assert ax.sublevel(-1.2, -0.8, 1.0, 0.0, 1.0, rule) == pytest.approx(ing.sublevel, rel=1e-12)
        assert ax.lyapunov_gamma(-1.2, -0.8, 1.0, rule) == pytest.approx(lyapunov_gamma(ing.A_cl, ing.Q_star, spec4.Q),
                                                                          rel=1e-12)
    assert ax.sublevel(-1.2, -0.8, 1.0, 1.0, 1.0) == -np.inf          # M singular: no certificate


def test_optimizer_beats_grid_and_certifies_scenario_3(spec4, growth_at):
    paper = optimize_certificate(spec4, "paper")
    assert paper.certificate.N0 <= paper.grid_best["N0"] + 1e-9 and paper.certificate.N_min == 152
    c = growth_at[10]
    assert c.N == 10 and c.alpha_lp > 0 and c.N_min <= 10
    assert c.sublevel == pytest.approx(2.21108, abs=1e-4)
    inside, V = covers(c, X0)
    assert inside and V == pytest.approx(0.26876, abs=1e-4)       # V_10(x0) of Scenario 3
    rep = validate_horizon_certificate(c, n_states=4, seed=2)
    assert rep.passed and rep.max_level_ratio <= 1.0 + 1e-9


def test_largest_level_at_a_horizon(spec4, growth_at):
    """N = 5 (the smallest certified horizon) and N = 6: the level the covering search uses, re-certified
    by the general 6×6 code with the proved X_f level (same α_N and level); levels grow with N."""
    assert growth_at[5].N_min == 5               # the smallest certified horizon (test_covering: its search starts there)
    assert growth_at[5].sublevel == pytest.approx(0.0760408, rel=1e-5)
    assert growth_at[6].sublevel == pytest.approx(0.341010, rel=1e-5)
    assert growth_at[5].sublevel < growth_at[6].sublevel < growth_at[10].sublevel
    for N, c in growth_at.items():
        again = horizon_certificate(c.spec.replace(N=N), "growth", "exact")
        assert again.alpha_lp == pytest.approx(c.alpha_lp, rel=1e-9) and again.alpha_lp >= 1e-4 * (1 - 1e-6)
        assert again.alpha_lp == pytest.approx(again.alpha_closed, abs=1e-9)
        assert again.sublevel == pytest.approx(c.sublevel, rel=1e-12)
        ax = AxisProblem.from_spec(spec4)
        own = ax.sublevel(float(c.spec.gains.K1[0]), float(c.spec.gains.K2[0]), 1.0, 0.0, 1.0)
        assert c.sublevel >= own            # at least the level of its own gains with M = I6


@pytest.mark.parametrize("N", [5, 6])
def test_optimised_certificate_sampled(growth_at, N):
    """The growth bound V_k <= γ_k ℓ* (through u_loc) and u_loc ∈ U hold at sampled states of the
    optimised X_f along the nonlinear model, and the growth bound is tight (within 2 %)."""
    worst, worst_u = sampled_growth_margin(growth_at[N])
    assert worst >= -1e-9 and worst_u >= -1e-12
    assert worst < 0.02 * growth_at[N].gammas.max()


def test_largest_level_other_bounds(spec4):
    """Paper's bound at N = 152: a larger certified level than the N0-minimising design's c (43)
    (N = 2, which it cannot certify: tests/test_reliability.py, exit 1)."""
    at152 = optimize_certificate(spec4, "paper", horizon=152).certificate
    assert at152.certified and at152.sublevel > 0.2949 and at152.sublevel == pytest.approx(0.35316, abs=1e-3)
