"""The numerical audit, and its statements as property tests over X_f and ψ."""
import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from thrust_nmpc.certificates import Ellipsoid, audit_design, audit_margins, design
from thrust_nmpc.io import load_spec


def _state_in(design_, direction, radius):
    d = np.asarray(direction, float)
    assume(np.linalg.norm(d) > 1e-6)
    d /= np.linalg.norm(d)
    L = np.linalg.cholesky(design_.P)
    return np.sqrt(design_.delta) * radius * np.linalg.solve(L.T, d)


directions = st.lists(st.floats(-1, 1), min_size=6, max_size=6)


@settings(max_examples=300, deadline=None)
@given(direction=directions, radius=st.floats(1e-3, 1.0), psi=st.floats(-np.pi, np.pi))
def test_statements_hold_on_Xf_table_iii(table_iii, direction, radius, psi):
    x = _state_in(table_iii, direction, radius)
    assert table_iii.terminal_set.contains(x, tol=1e-12)
    m = audit_margins(table_iii, x[None], np.array([psi]))
    for k in ("input_admissible", "contraction", "decrease", "stage_bound"):
        assert m[k][0] >= -1e-9, k


@settings(max_examples=300, deadline=None)
@given(direction=directions, radius=st.floats(1e-3, 1.0), psi=st.floats(-np.pi, np.pi))
def test_statements_hold_on_Xf_table_iv(table_iv, direction, radius, psi):
    x = _state_in(table_iv, direction, radius)
    m = audit_margins(table_iv, x[None], np.array([psi]))
    for k in ("input_admissible", "contraction", "stage_bound"):
        assert m[k][0] >= -1e-9, k


def test_audit_report_tables(table_iii, table_iv):
    r3 = audit_design(table_iii, n_states=10_000, n_psi=9)
    assert r3.passed and r3.n_states == 10_000
    assert r3["decrease"].required and r3["decrease"].worst_margin > 10   # M − Q* has λmin 13.87
    r4 = audit_design(table_iv, n_states=10_000, n_psi=9)
    assert r4.passed
    assert not r4["decrease"].required and r4["decrease"].worst_margin < 0   # M = I does not dominate Q*
    # stage bound (41) is tight at the origin direction where the Γ terms vanish
    assert 0 <= r4["stage_bound"].worst_margin < 1e-3


def test_audit_detects_inflated_delta(table_iv):
    """Typed-in delta far above (34): the audit finds inputs leaving U."""
    bad = design(table_iv.spec.replace(delta_given=60.0))
    rep = audit_design(bad, n_states=4000, n_psi=5)
    assert not rep["input_admissible"].passed and not rep.passed
    x = rep["input_admissible"].worst_x
    assert bad.terminal_set.contains(x, tol=1e-9)


def test_audit_of_printed_table_iii(root):
    """Printed P of Table III with M = 20 I: (36) claims ρ = 0.316, the exact contraction is 0.851."""
    d = design(load_spec(root / "scenarios" / "table_iii_nmpc_t_printed.toml"))
    rep = audit_design(d, n_states=4000, n_psi=5)
    assert not rep["contraction"].passed
    assert rep["input_admissible"].passed and rep["decrease"].passed and rep["stage_bound"].passed
    assert round(d.rho_effective, 3) == 0.851


def test_ellipsoid_sampling_and_slices():
    rng = np.random.default_rng(0)
    E = Ellipsoid(np.kron([[18.22, 4.02], [4.02, 12.22]], np.eye(3)), 5.78)
    b = E.sample_boundary(1000, rng)
    np.testing.assert_allclose(E.value(b), 5.78, rtol=1e-12)
    i = E.sample_interior(1000, rng)
    assert E.contains(i).all() and (E.value(i) < 5.78 * 0.5).any()
    s = E.slice_2d(1, 4, 100)
    full = np.zeros((100, 6)); full[:, 1], full[:, 4] = s[:, 0], s[:, 1]
    np.testing.assert_allclose(E.value(full), 5.78, rtol=1e-12)
    np.testing.assert_allclose(E.support(np.eye(6)[1]), np.abs(s[:, 0]).max(), rtol=1e-3)
