"""Relaxed-DP horizon certificates (certificates/horizon.py): the LP, the three bounds, the growth bound on X_f."""
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from thrust_nmpc.certificates import (alpha_closed_form, alpha_lp, growth_gammas, horizon_certificate, local_ingredients,
                                      lyapunov_gamma)
from thrust_nmpc.model import quadratic_form, stage_cost, step, u_loc



@pytest.fixture(scope="module")
def spec4(table_iv):
    return table_iv.spec


def test_lp_equals_closed_form(spec4, table_iv):
    ing = local_ingredients(spec4, "exact")
    g = growth_gammas(ing.A_cl, ing.Q_star, spec4.Q, 60)
    for N in (2, 5, 10, 12, 20, 60):
        assert alpha_lp(g[:N]) == pytest.approx(alpha_closed_form(g[:N]), abs=1e-9)
    for N in (2, 10, 151, 152):
        gam = np.full(N, table_iv.gamma)
        assert alpha_lp(gam) == pytest.approx(alpha_closed_form(gam), rel=1e-7, abs=1e-9)


def test_constant_gamma_threshold_is_20(table_iv):
    """α_N > 0 exactly when N > N0 of (20): 151.22 -> first certified horizon 152 (not the printed 153)."""
    gam = table_iv.gamma
    assert alpha_closed_form(np.full(151, gam)) < 0 < alpha_closed_form(np.full(152, gam))
    assert alpha_closed_form(np.full(2, 1.5)) > 0          # N0(1.5) = 1.37 < 2
    for g in (3.0, 10.0, 100.0):
        N0 = 2 + math.log(g - 1) / (math.log(g) - math.log(g - 1))
        n = math.floor(N0)
        assert alpha_closed_form(np.full(n, g)) <= 1e-12 and alpha_closed_form(np.full(n + 1, g)) > 0


def test_table_iv_horizons(spec4):
    """Paper's bound: 152 (printed 153); Lyapunov: 61; finite-horizon growth: 12 (issue target <= 12)."""
    for rule in ("eq34", "exact"):
        c = horizon_certificate(spec4.replace(N=12), "growth", rule)
        assert c.N_min == 12 and c.alpha_lp > 0
        assert horizon_certificate(spec4.replace(N=11), "growth", rule).alpha_lp < 0
    assert horizon_certificate(spec4.replace(N=12), "lyapunov").N_min == 61
    assert horizon_certificate(spec4.replace(N=152), "paper").N_min == 152


def test_growth_gammas_are_the_paper_special_case(spec4, table_iv):
    """γ_k <= γ_∞ <= γ of (43): the paper's constant bound dominates both."""
    ing = local_ingredients(spec4, "eq34")
    g = growth_gammas(ing.A_cl, ing.Q_star, spec4.Q, 400)
    g_inf = lyapunov_gamma(ing.A_cl, ing.Q_star, spec4.Q)
    assert np.all(np.diff(g) > 0) and g[-1] <= g_inf + 1e-9 and g_inf < table_iv.gamma
    assert g[0] == pytest.approx(table_iv.gamma1)


@settings(max_examples=60, deadline=None)
@given(direction=st.lists(st.floats(-1, 1), min_size=6, max_size=6), radius=st.floats(0.01, 1.0),
       psi=st.floats(-np.pi, np.pi))
def test_growth_bound_holds_on_Xf(spec4, direction, radius, psi):
    """Σ_{i<k} ℓ(x_i, u_loc(x_i)) <= γ_k ℓ*(x) along the nonlinear model, for x ∈ X_f (exact δ)."""
    ing = local_ingredients(spec4, "exact")
    g = growth_gammas(ing.A_cl, ing.Q_star, spec4.Q, 15)
    d = np.asarray(direction, float)
    assume(np.linalg.norm(d) > 1e-6)
    d /= np.linalg.norm(d)
    x = np.sqrt(ing.delta) * radius * np.linalg.solve(np.linalg.cholesky(ing.P).T, d)
    veh, acc, lstar = spec4.vehicle, 0.0, float(quadratic_form(x, spec4.Q))
    for k in range(15):
        u = u_loc(x, spec4.gains, psi, veh)
        assert veh.contains_input(u, tol=1e-9)
        acc += float(stage_cost(x, u, spec4.Q, spec4.R, veh.u_e))
        assert acc <= g[k] * lstar * (1 + 1e-9) + 1e-15
        x = step(x, u, psi, veh)
