"""Cold starts from the local-controller rollout, restarts from perturbed starts, multistart: the
symmetric KKT points of the NLP are saddles (docs/reproduction.md, "Local minima")."""
import numpy as np
import pytest

from thrust_nmpc.io import load_scenario
from thrust_nmpc.nmpc import NMPCProblem, NMPCSolver
from thrust_nmpc.nmpc.warmstart import cold_start, perturbed_start


@pytest.fixture(scope="module")
def s3():
    return load_scenario("3")[0]


@pytest.mark.parametrize("mode,solver", [("rebuild", "cyipopt"), ("persistent", "cyipopt"),
                                         ("persistent", "casadi_ipopt")])
def test_u_nmpc_from_5_m_needs_a_restart(s3, mode, solver):
    """From y = 5 m with ψ = 0 the cold start has θ ≡ 0, a saddle: IPOPT does not converge in 500
    iterations; the first perturbed start converges to the symmetry-broken minimum 232.11807."""
    pr = NMPCProblem(s3.design)
    plain = NMPCSolver(pr, solver, mode=mode).solve([0, 5, 0, 0, 0, 0], 0.0)
    assert not plain.success and plain.status == "max_iterations"
    r = NMPCSolver(pr, solver, mode=mode, restarts=2).solve([0, 5, 0, 0, 0, 0], 0.0)
    assert r.success and "after 1 restart" in r.message
    assert r.value == pytest.approx(232.118073, abs=1e-5)
    assert np.abs(r.u[:, 2]).max() > 0.1            # the minimiser pitches: the symmetry is broken
    s3.design.spec.vehicle.contains_input(r.u).all()


def test_perturbed_starts_are_admissible_rollouts(s3):
    pr = NMPCProblem(s3.design)
    x0 = np.array([1.0, -2.0, 0.5, 0.3, 0.0, -1.0])
    X0, U0 = cold_start(pr, x0, 0.4)
    for a in range(1, 6):
        X, U = perturbed_start(pr, x0, 0.4, a)
        assert s3.design.spec.vehicle.contains_input(U).all()
        np.testing.assert_allclose(X[0], x0)
        for i in range(len(U)):
            np.testing.assert_allclose(X[i + 1], pr.model.step(X[i], U[i], 0.4), atol=1e-12)
        assert np.abs(U - U0).max() > 1e-3
    with pytest.raises(ValueError):
        perturbed_start(pr, x0, 0.0, 0)


def test_multistart_finds_lower_minima():
    """Two documented cases: u-NMPC moving upward (the symmetric KKT point 2.19976 against the
    minimum 2.19076) and Scenario 1's first NMPC-t problem (1.432496 against 1.432441)."""
    s3 = load_scenario("3")[0]
    best, tries = NMPCSolver(NMPCProblem(s3.design), restarts=0).solve_multistart([0, 0, 0, 0, 0, 1.138], 0.0)
    assert best.value == pytest.approx(2.190760, abs=2e-6)
    assert max(r.value for r in tries if r.success) > best.value + 5e-3
    s1 = load_scenario("1")[0]
    best1, tries1 = NMPCSolver(NMPCProblem(s1.design)).solve_multistart(s1.x0, 0.0)
    assert tries1[0].success and tries1[0].value == pytest.approx(1.4324956, abs=1e-6)    # the cold start's
    assert best1.value == pytest.approx(1.4324413, abs=2e-6)
    assert best1.value < tries1[0].value - 5e-5


def test_no_restarts_no_proof_inside_the_step(monkeypatch):
    """NMPC-t (Scenario 1) from y = 5 m, outside its feasible set: with restarts the reachability
    proof decides that no restart can help and the message says why; with restarts = 0 (the flight
    files' real-time setting) the proof, which decides nothing then, is not computed (on the flight
    model it takes 0.6 s or more, beyond the 100 ms step) and the message says so."""
    from thrust_nmpc.nmpc import solver as solver_module
    pr = NMPCProblem(load_scenario("1")[0].design)
    far = [0, 5, 0, 0, 0, 0]
    r = NMPCSolver(pr, "cyipopt", {"max_iter": 60}, restarts=1).solve(far, 0.0)
    assert not r.success and "outside the feasible set of NMPC-t for N = 5" in r.message
    called = []
    monkeypatch.setattr(solver_module, "infeasibility_certificate", lambda *a, **k: called.append(a))
    r0 = NMPCSolver(pr, "cyipopt", {"max_iter": 60}, restarts=0).solve(far, 0.0)
    assert not r0.success and not called and "feasibility not checked (restarts = 0" in r0.message
