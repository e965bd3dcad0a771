"""Phase 1 on the lifted prediction (thrust_nmpc/nmpc/lifted_phase1.py): the exact Jacobian, and
plans whose reported value is the model's own re-simulated terminal value."""
import numpy as np
import pytest

from thrust_nmpc.analysis.feasibility import verify_plan
from thrust_nmpc.io import load_scenario, scenario_path
from thrust_nmpc.model.dynamics import acceleration_array
from thrust_nmpc.nmpc import NMPCProblem
from thrust_nmpc.nmpc.dual_separation import DualSeparation
from thrust_nmpc.nmpc.lifted_phase1 import LiftedPhase1, acceleration_jacobian


@pytest.fixture(scope="module")
def flight():
    return NMPCProblem(load_scenario(scenario_path("experiment-nmpc-t"))[0].design)


def _state(pr, y, vy):
    x = pr.model.x_e.copy()
    x[1], x[4] = y, vy
    return x


def test_acceleration_jacobian_against_differences():
    rng = np.random.default_rng(0)
    Y = np.column_stack([rng.uniform(0, 20, 5), rng.uniform(-0.2, 0.2, 5), rng.uniform(-0.2, 0.2, 5)])
    J = acceleration_jacobian(Y, 0.7)
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1e-6
        d = (acceleration_array(Y + e, 0.7, 9.81) - acceleration_array(Y - e, 0.7, 9.81)) / 2e-6
        np.testing.assert_allclose(J[:, :, j], d, atol=1e-7)


def test_jacobian_and_plans(flight):
    pr = flight
    ds = DualSeparation(pr, 0.3)                  # X_f's weight in state coordinates depends on ψ
    lp = LiftedPhase1(ds.hs, ds.P, 0.3, pr.vehicle.g)
    rng = np.random.default_rng(6)
    x0 = _state(pr, 0.21, 0.1)
    c = ds.sep.center(x0)
    z = rng.uniform(ds.hs.lo, ds.hs.hi)
    J = lp.jacobian(x0, c, z)
    E = np.eye(z.size) * 1e-6
    Jn = np.stack([(lp.residual(x0, c, z + e) - lp.residual(x0, c, z - e)) / 2e-6 for e in E], axis=1)
    np.testing.assert_allclose(J, Jn, atol=1e-6 * np.abs(J).max())
    # the value it reports is the model's own (re-simulated) terminal value
    v, U = lp.solve(x0, c, np.tile(pr.model.u_e, (pr.N, 1)))
    assert pr.vehicle.contains_input(U).all()
    assert verify_plan(pr, x0, 0.3, U)[1] == pytest.approx(v, rel=1e-9)


def test_finds_the_plan_of_a_state_next_to_the_boundary(flight):
    """y = 0.205 m at rest: IPOPT's phase 1 finds 0.40 δ; so does the lifted Gauss-Newton from the
    hover plan (the single shooting on central differences stopped at 1.8 δ)."""
    ds = DualSeparation(flight, 0.0)
    lp = LiftedPhase1(ds.hs, ds.P, 0.0, flight.vehicle.g)
    x0 = _state(flight, 0.205, 0.0)
    v, U = lp.solve(x0, ds.sep.center(x0), np.tile(flight.model.u_e, (flight.N, 1)))
    ok, vv, _ = verify_plan(flight, x0, 0.0, U)
    assert ok and vv < 0.45 * flight.delta
