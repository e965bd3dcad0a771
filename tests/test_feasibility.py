"""Membership in the feasible set X_N of NMPC-t: the reachability proof of infeasibility, the
verified plan of feasibility, and their agreement."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from thrust_nmpc.analysis import classify_feasibility, terminal_reachability
from thrust_nmpc.io import load_scenario
from thrust_nmpc.model import simulate
from thrust_nmpc.nmpc import NMPCProblem
from thrust_nmpc.nmpc.reachability import infeasibility_certificate, thrust_directions


@pytest.fixture(scope="module")
def d1():
    return load_scenario("1")[0].design


def test_classification_examples(d1):
    """Section VI's x0 is infeasible for N = 3 (proved), feasible for N = 4 and 5 (verified
    plans); y = 5 m is proved infeasible; y = 0.2 m is feasible at N = 5 and proved not at N = 4."""
    x0 = [0, 0.15, -0.1, 0, 0, 0]
    cases = [(3, x0, "infeasible"), (4, x0, "feasible"), (5, x0, "feasible"),
             (5, [0, 5, 0, 0, 0, 0], "infeasible"), (5, [0, 0.2, 0, 0, 0, 0], "feasible"),
             (4, [0, 0.2, 0, 0, 0, 0], "infeasible")]
    for N, x, verdict in cases:
        pr = NMPCProblem(d1, N=N)
        f = classify_feasibility(pr, x)
        assert f.verdict == verdict, (N, x, f.reason)
        if verdict == "feasible":           # the plan is re-checked here, independently
            X = simulate(np.asarray(x, float), f.inputs, 0.0, d1.spec.vehicle)
            assert d1.spec.vehicle.contains_input(f.inputs).all()
            assert X[-1] @ d1.P @ X[-1] <= d1.delta and f.margin > 0
        else:
            assert "reachability bound" in f.reason and f.margin > 0


def test_direction_grid_covers_the_angle_box():
    D, s = thrust_directions(np.radians(10), 0.3, n=21)
    np.testing.assert_allclose(np.linalg.norm(D, axis=0), 1.0)
    assert s == pytest.approx(2 * np.radians(10) / 20)


@settings(max_examples=10, deadline=None)
@given(y=st.floats(-0.6, 0.6), z=st.floats(-0.6, 0.6), vy=st.floats(-1, 1), vz=st.floats(-1, 1),
       psi=st.floats(-np.pi, np.pi))
def test_reachability_proof_never_contradicts_a_verified_plan(d1, y, z, vy, vz, psi):
    """Soundness: whenever a plan reaching X_f is found and verified, no infeasibility proof exists."""
    x = np.array([0.0, y, z, 0.0, vy, vz])
    pr = NMPCProblem(d1, N=5)
    v, U = terminal_reachability(pr, x, psi, 5)
    cert = infeasibility_certificate(pr, x, psi)
    if np.isfinite(v) and v <= d1.delta:
        assert not cert.proven, (x, psi, cert.gap)
    if cert.proven:
        assert not (v <= d1.delta)


def test_classify_feasibility_proves_5_m_outside_x_n():
    """Scenario 1's NMPC-t from y = 5 m: a reachability proof (a separating hyperplane), not an
    opaque solver failure."""
    from thrust_nmpc.analysis.feasibility import classify_feasibility
    from thrust_nmpc.nmpc import NMPCProblem
    s1 = load_scenario("1")[0]
    f = classify_feasibility(NMPCProblem(s1.design), [0, 5, 0, 0, 0, 0], 0.0)
    assert f.verdict == "infeasible" and "reachability bound" in f.reason and f.margin > 0
