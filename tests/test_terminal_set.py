"""The proved largest admissible level of X_f (33) (certificates/terminal_set.py), checked
independently: a direct search for a state of X_f whose u_loc leaves U finds none at the proved
level and finds one when the level is raised by a relative 1e-6 (so a bound wrong by that much
would fail); the former gridded estimate agrees; the closed form for equal gains agrees."""
import math

import numpy as np
import pytest
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st

from thrust_nmpc.certificates import (ControllerSpec, Ellipsoid, admissible_level, certify, gridded_admissible_delta,
                                      max_abs_uz)
from thrust_nmpc.errors import CertificateError
from thrust_nmpc.model import FeedbackGains, Vehicle, quadratic_form, u_loc


def worst_input_margin(P, gains, vehicle, delta, seed=0, n=3000, refine=5):
    """min over x with xᵀPx = δ and ψ of the margin of u_loc(x) in U (4) (negative: outside U), by
    sampling ∂X_f × 25 yaws and refining the worst samples with Nelder-Mead on (direction, ψ).
    Uses only u_loc and the vehicle's own input margins: independent of the proof."""
    rng = np.random.default_rng(seed)
    X = Ellipsoid(P, delta).sample_boundary(n, rng)
    psis = np.linspace(-np.pi, np.pi, 25)
    m = np.stack([vehicle.input_margin(u_loc(X, gains, p, vehicle)).min(-1) for p in psis], 1)
    L = np.linalg.cholesky(P)

    def margin(z):
        s = z[:6] / np.linalg.norm(z[:6])
        x = math.sqrt(delta) * np.linalg.solve(L.T, s)
        return float(vehicle.input_margin(u_loc(x, gains, z[6], vehicle)).min())

    best = float(m.min())
    for k in np.argsort(m, axis=None)[:refine]:
        i, j = np.unravel_index(k, m.shape)
        z0 = np.r_[L.T @ X[i] / math.sqrt(delta), psis[j]]
        r = scipy.optimize.minimize(margin, z0, method="Nelder-Mead",
                                    options={"xatol": 1e-13, "fatol": 1e-15, "maxiter": 3000, "maxfev": 3000})
        best = min(best, float(r.fun))
    return best


def spec_with(vehicle, K1, K2, M=1.0):
    return ControllerSpec("u-nmpc", vehicle, 1.0, 0.01, 1.0875 if vehicle.T_limit > 1.5 * vehicle.g else 0.3,
                          FeedbackGains(K1, K2), M, 2)


@pytest.mark.parametrize("which", ["table_iv", "table_iii"])
def test_proved_level_of_the_paper_designs(which, request):
    d = request.getfixturevalue(which)
    v, gains = d.spec.vehicle, d.spec.gains
    lv = admissible_level(d.P, gains, v)
    # equal gains: W = w I3 and δ* = min(g sin ε_c, T_limit − g)² / w (axis.exact_uz)
    k = np.array([gains.K1[0], gains.K2[0]])
    w = k @ np.linalg.solve(d.P[np.ix_([0, 3], [0, 3])], k)
    closed = min(v.g * math.sin(v.eps_c), v.T_limit - v.g) ** 2 / w
    assert lv.binding == "angles"
    assert lv.delta <= closed * (1 + 1e-15) and lv.delta == pytest.approx(closed, rel=1e-13)
    assert lv.delta <= lv.gridded and lv.grid_gap < 1e-12 and 0 <= lv.gap < 1e-12
    assert lv.delta == pytest.approx({"table_iv": 27.816998909481, "table_iii": 3.394931222569}[which], rel=1e-11)
    assert worst_input_margin(d.P, gains, v, lv.delta) >= -1e-12
    assert worst_input_margin(d.P, gains, v, lv.delta * (1 + 1e-6)) < -1e-8


def test_tight_state_on_the_boundary(table_iv, vehicle):
    """The state of X_f whose virtual input is the cone point nearest the origin,
    v* = g sin ε (cos ε, 0, −sin ε), lies on ∂X_f and gives |θ| = ε_c exactly at ψ = 0."""
    lv = admissible_level(table_iv.P, table_iv.spec.gains, vehicle)
    assert lv.delta / table_iv.delta > 4.7            # 27.82 against (34)'s 5.805
    assert max_abs_uz(table_iv.P, table_iv.spec.gains, lv.delta) == pytest.approx(9.81 * math.sin(math.radians(10)))
    eps = vehicle.eps_c
    v = 9.81 * math.sin(eps) * np.array([math.cos(eps), 0.0, -math.sin(eps)])
    K = table_iv.spec.gains.K
    Pinv_Kt = np.linalg.solve(table_iv.P, K.T)
    x_star = Pinv_Kt @ np.linalg.solve(K @ Pinv_Kt, v)
    assert float(quadratic_form(x_star, table_iv.P)) == pytest.approx(lv.delta, rel=1e-9)
    assert u_loc(x_star, table_iv.spec.gains, 0.0, vehicle)[2] == pytest.approx(eps, rel=1e-9)
    assert not vehicle.contains_input(u_loc(1.001 * x_star, table_iv.spec.gains, 0.0, vehicle))


def test_general_gains_angles_bind(vehicle):
    d = certify(spec_with(vehicle, [-1, -2, -0.5], [-0.9, -1.5, -3]))
    lv = admissible_level(d.P, d.spec.gains, vehicle)
    assert lv.binding == "angles" and lv.delta > d.delta
    assert lv.delta <= lv.gridded * (1 + 1e-15) and lv.grid_gap < 1e-12
    assert worst_input_margin(d.P, d.spec.gains, vehicle, lv.delta) >= -1e-12
    assert worst_input_margin(d.P, d.spec.gains, vehicle, lv.delta * (1 + 1e-6)) < -1e-8


def test_thrust_ball_binds():
    """A vehicle with little thrust margin (T_limit = 1.1 g) and wide angles (30°): the thrust
    ball binds; the proof of the ball bound is checked the same way."""
    veh = Vehicle(T_limit=1.1 * 9.81, eps_c=math.radians(30))
    d = certify(spec_with(veh, [-1.0, -1.4, -0.6], [-1.1, -0.9, -2.0]))
    lv = admissible_level(d.P, d.spec.gains, veh)
    assert lv.binding == "thrust" and lv.delta_thrust < lv.delta_angles
    grid, binding = gridded_admissible_delta(d.P, d.spec.gains, veh)
    assert binding == "thrust" and lv.delta <= grid * (1 + 1e-12) and lv.delta == pytest.approx(grid, rel=1e-9)
    assert worst_input_margin(d.P, d.spec.gains, veh, lv.delta) >= -1e-12
    assert worst_input_margin(d.P, d.spec.gains, veh, lv.delta * (1 + 1e-6)) < -1e-8


@settings(max_examples=12, deadline=None)
@given(k1=st.lists(st.floats(0.05, 8.0), min_size=3, max_size=3),
       frac=st.lists(st.floats(0.02, 0.98), min_size=3, max_size=3),
       m=st.floats(-0.9, 0.9), m2=st.floats(0.2, 20.0))
def test_proved_below_gridded_for_random_designs(vehicle, k1, frac, m, m2):
    """For random gains satisfying (26) and random M of the form (55): the proved level never
    exceeds the gridded estimate, and agrees with it to 1e-9 (the grid's own accuracy)."""
    dt = vehicle.dt
    K1 = -np.asarray(k1)
    K2 = -2 / dt + (dt / 2 * K1 + 2 / dt) * np.asarray(frac)
    M = [[1.0, m * math.sqrt(m2)], [m * math.sqrt(m2), m2]]
    try:
        d = certify(spec_with(vehicle, K1, K2, M))
    except Exception:          # gains too close to the limits of (26) for the certificate's numerics
        return
    lv = admissible_level(d.P, d.spec.gains, vehicle)
    assert lv.delta <= lv.gridded * (1 + 1e-14)
    assert lv.delta == pytest.approx(lv.gridded, rel=1e-9)
    x = Ellipsoid(d.P, lv.delta).sample_boundary(500, np.random.default_rng(0))
    for p in (-2.0, 0.0, 0.7, np.pi):
        assert vehicle.contains_input(u_loc(x, d.spec.gains, p, vehicle), tol=1e-12).all()


def test_not_positive_definite_is_refused(vehicle):
    from thrust_nmpc.certificates.terminal_set import _exact_W
    P = np.eye(6)
    P[0, 0] = -1.0
    with pytest.raises(CertificateError, match="positive definite"):
        _exact_W(P, FeedbackGains.uniform(-1.2, -0.8).K)
