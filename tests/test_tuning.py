"""Section V closed forms (57)-(63), the grid search (65) and Tables I-II."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from thrust_nmpc.certificates import ControllerSpec, certify, lyapunov_P
from thrust_nmpc.certificates.axis import (acl_coefficients, eig_2x2, gamma1_bounds, gamma1_star, lambda_max_q_star,
                                           lyapunov_closed_form, q_star_block, r_bar)
from thrust_nmpc.certificates.tuning import (FIG2_K1, FIG2_K2, FIG2_M2, FIG2_M3, certificate_closed_form,
                                             gamma2_mesh, grid_search)
from thrust_nmpc.model import FeedbackGains, Vehicle, closed_loop_matrix
from thrust_nmpc.reports.tables import TABLE_I, table_i, table_ii, table_ii_linear


def _gains(k1, frac):
    return k1, -20 + frac * (20 + 0.05 * k1)


@settings(max_examples=80, deadline=None)
@given(k1=st.floats(-8, -0.05), frac=st.floats(0.02, 0.98), m3=st.floats(-2, 2), extra=st.floats(0.05, 5))
def test_closed_form_P_matches_lyapunov(k1, frac, m3, extra):
    k1, k2 = _gains(k1, frac)
    m2 = m3**2 + extra
    p1, p2, p3 = lyapunov_closed_form(k1, k2, m2, m3)
    A = closed_loop_matrix(FeedbackGains.uniform(k1, k2), 0.1)
    P = lyapunov_P(A, np.kron([[1, m3], [m3, m2]], np.eye(3)))
    np.testing.assert_allclose([p1, p2, p3], [P[0, 0], P[3, 3], P[0, 3]], rtol=1e-7)
    lo, hi = eig_2x2(p1, p2, p3)
    np.testing.assert_allclose([lo, hi], np.linalg.eigvalsh(P)[[0, -1]], rtol=1e-9)


def test_printed_58_ordering_is_a_typo():
    """Solving (58) with the printed unknown vector [p1, p2, p3] does not give the Lyapunov solution."""
    a1, a2, a3, a4 = acl_coefficients(-1.2, -0.8, 0.1)
    G = np.array([[1 - a1**2, -2 * a1 * a3, -a3**2], [-a2**2, -2 * a2 * a4, 1 - a4**2],
                  [-a1 * a2, 1 - a1 * a4 - a2 * a3, -a3 * a4]])
    printed = np.linalg.solve(G, [1.0, 1.0, 0.0])          # read as (p1, p2, p3)
    assert abs(printed[1] - 12.2218) > 1                    # p2 would be 4.0156: wrong
    np.testing.assert_allclose(printed[[0, 2, 1]], [18.2235, 12.2218, 4.0156], atol=1e-4)


@settings(max_examples=60, deadline=None)
@given(q1=st.floats(0.1, 5), q2=st.floats(0.1, 5), k1=st.floats(-6, -0.1), frac=st.floats(0.05, 0.95),
       R=st.floats(0.001, 1))
def test_60_to_63_against_numeric(q1, q2, k1, frac, R):
    k1, k2 = _gains(k1, frac)
    v = Vehicle()
    d = certify(ControllerSpec("u-nmpc", v, np.diag([q1] * 3 + [q2] * 3), R, 1.0875, FeedbackGains.uniform(k1, k2), 1.0, 2))
    rb = r_bar(R, 1.0875, v.g)
    lq = lambda_max_q_star(q1, q2, k1, k2, rb)
    assert lq == pytest.approx(np.linalg.eigvalsh(d.Q_star)[-1], rel=1e-10)
    if q1 == q2:       # (60) is the λmax of the x/y block of Q*
        assert lq == pytest.approx(np.linalg.eigvalsh(q_star_block(k1, k2, q1, rb))[-1], rel=1e-10)
    lo, up = gamma1_bounds(q1, q2, k1, k2, rb)
    assert lo <= d.gamma1 * (1 + 1e-12) and d.gamma1 <= up * (1 + 1e-12)
    root = math.sqrt((q1 - q2 + rb * (k1**2 - k2**2)) ** 2 + 4 * rb**2 * k1**2 * k2**2)
    assert root <= math.sqrt(2 * (q1 - q2) ** 2 + 2 * rb**2 * (k1**4 + k2**4)) * (1 + 1e-12)
    assert gamma1_star(q1, k1, k2, rb) == pytest.approx(1 + rb * (k1**2 + k2**2) / q1)


def test_inequality_under_60_bounds_the_root_not_lambda_max():
    rb = r_bar(0.01, 1.0875, 9.81)
    lam = float(lambda_max_q_star(1.0, 1.0, -1.2, -0.8, rb))
    assert lam == pytest.approx(1.021347, abs=1e-6) == float(gamma1_star(1.0, -1.2, -0.8, rb))
    assert lam > math.sqrt(2 * 0 + 2 * rb**2 * (1.2**4 + 0.8**4))   # the printed "λmax <= ..." is false


def test_closed_form_matches_general_code():
    rng = np.random.default_rng(5)
    for _ in range(20):
        k1, k2 = _gains(rng.uniform(-5, -0.2), rng.uniform(0.1, 0.9))
        m3 = rng.uniform(-1, 1)
        m2 = m3**2 + rng.uniform(0.1, 3)
        cf = certificate_closed_form(k1, k2, m2, m3)
        d = certify(ControllerSpec("u-nmpc", Vehicle(), 1.0, 0.01, 1.0875, FeedbackGains.uniform(k1, k2),
                                   [[1, m3], [m3, m2]], 2))
        for key, val in [("gamma", d.gamma), ("gamma1", d.gamma1), ("gamma2", d.gamma2), ("N0", d.N0),
                         ("c", d.c), ("delta", d.delta), ("rho", d.rho)]:
            assert float(cf[key]) == pytest.approx(val, rel=1e-9), key
        assert float(gamma2_mesh(k1, k2, m2, m3)) == pytest.approx(d.gamma2, rel=1e-9)


def test_invalid_points_are_nan():
    assert np.isnan(gamma2_mesh(-1.0, -25.0, 1.0, 0.0))       # (26)
    assert np.isnan(gamma2_mesh(-1.0, -1.0, 1.0, 1.5))        # (56)
    assert np.isnan(certificate_closed_form(-1.0, -0.01, 1.0, 0.0)["N0"])


def test_grid_search_figure_2_mesh():
    r = grid_search(FIG2_K1, FIG2_K2, FIG2_M2, FIG2_M3)
    assert r.gamma2.size == 16 * 16 * 51 * 41 == 535296
    best = r.best(3)
    assert [(b["k1"], b["k2"], b["m3"], b["m2"]) for b in best] == [(-1.2, -0.8, 0.0, 1.0), (-1.2, -0.9, 0.1, 1.3),
                                                                    (-1.3, -1.0, 0.1, 1.3)]
    # Table II's printed c at its precision; N0 = printed − 1 (docs/reproduction.md)
    assert [round(b["c"], 3) for b in best] == [0.287, 0.272, 0.215]
    assert [round(b["N0"] + 1, 1) for b in best] == [152.2, 153.1, 153.5]


def test_table_i():
    t = table_i()
    assert len(t) == 5
    np.testing.assert_allclose(t["N0_plus_1"].round(1), [3121.1, 2785.8, 176.1, 154.1, 153.1], atol=0.051)
    for (_, r), row in zip(t.iterrows(), TABLE_I):
        printed = row[7]
        digits = len(str(printed).split(".")[1])
        assert round(r["c_with_U_1085"], digits) == printed


def test_table_ii_and_linear_rows():
    t = table_ii()
    paper = t[t["source"] == "paper row"]
    np.testing.assert_allclose(paper["N0"] + 1, paper["N0_paper"], atol=0.06)
    np.testing.assert_allclose(paper["c"].round(3), paper["c_paper"], atol=1e-9)
    lin = table_ii_linear()
    # the linearisation alone gives the same N0 as feedback linearisation (same A_cl and ≈ Q*)...
    np.testing.assert_allclose(lin["N0_linearised"], lin["N0_feedback_linearisation"], rtol=5e-3)
    # ...and neither the paper's orders of magnitude nor its ordering ((-2,-2) below (-1,-1))
    assert lin["N0_linearised"].iloc[2] > lin["N0_linearised"].iloc[1]
