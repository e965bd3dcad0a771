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


# ---------------------------------------------------------------- the flight (inner-loop) model
@pytest.fixture(scope="module")
def flight(flight_reference):
    return flight_reference.problem             # conftest: the design before the files' robustness tuning


def _flight_state(pr, y, vy):
    x = pr.model.x_e.copy()
    x[1], x[4] = y, vy
    return x


def test_flight_oracle_decides_with_the_dual_proofs_and_the_cross_check_re_evaluates_them(flight):
    """Along v_y = 0: rest and y = 0.2 m feasible (re-simulated plans), y = 0.26 m proved by a
    bisection tree (with the proved X_f level of the directional remainder bound), y = 0.36, v_y = −0.15 by one dual separation, y = 3 m by the plain bound; the
    cross-check re-evaluates each proof (and fails once a proof is tampered with); IPOPT's phase 1
    (the reference) finds no plan for the proved states."""
    import pandas as pd

    from thrust_nmpc.analysis import regions as R
    pr = flight
    X = np.stack([_flight_state(pr, *s) for s in [(0.0, 0.0), (0.2, 0.0), (0.26, 0.0), (0.36, -0.15), (3.0, 0.0)]])
    rows = []
    for x in X:                                  # independent states (no neighbour hints)
        rows += R.feasibility_line(pr, 0.0, x[None])
    assert [r["verdict"] for r in rows] == ["feasible", "feasible", "infeasible", "infeasible", "infeasible"]
    assert rows[2]["status"] == "proof-tree" and rows[2]["proof"] and rows[2]["mu"] is None
    assert "dual separation" in rows[3]["reason"] and rows[3]["proof"] is None and rows[3]["mu"]
    assert rows[4]["mu"] is None and rows[4]["proof"] is None and "reachability bound" in rows[4]["reason"]
    t = pd.DataFrame(rows)
    chk = R.cross_check(t, pr)
    assert chk["passed"] and chk["infeasible_proved"] == 3 and chk["feasible_verified"] == 2, str(chk)
    for i in (2, 3):
        v, _ = terminal_reachability(pr, X[i], 0.0, pr.N, starts=1)
        assert v > pr.delta
    bad = t.copy()
    bad.at[3, "mu"] = list(np.zeros(len(rows[3]["mu"])))
    assert R.cross_check(bad, pr)["infeasible_proved"] == 2
    bad = t.copy()
    bad.at[2, "proof"] = rows[2]["proof"].replace('"l"', '"x"', 1)
    assert R.cross_check(bad, pr)["infeasible_proved"] == 2


def test_flight_reference_classification_uses_the_dual_proof(flight):
    f = classify_feasibility(flight, _flight_state(flight, 0.36, -0.15), starts=0)
    assert f.verdict == "infeasible" and "dual separation" in f.reason and f.mu is not None


def test_flight_oracle_on_a_second_order_loop_with_a_dead_time_and_a_rate_cost():
    """The augmented model (second-order roll/pitch that overshoot, a 20 ms attitude dead time, the
    previous set-point as a state, a rate cost): the lifted prediction is the model's rollout, its
    outputs stay in the exact boxes, and the oracle decides along v_y = 0 — a re-simulated plan,
    a dual separation, the plain bound — every verdict re-checked by the cross-check; IPOPT's
    phase 1 finds no plan for the dual-proved state."""
    import pandas as pd

    from thrust_nmpc.analysis import regions as R
    from thrust_nmpc.certificates.flight import FlightSpec, certify_flight
    from thrust_nmpc.model.dynamics import acceleration_array
    from thrust_nmpc.model.inner_loop import InnerLoop
    from thrust_nmpc.model.vehicle import Vehicle
    from thrust_nmpc.nmpc.dual_separation import DualSeparation
    il = InnerLoop(delay_attitude=0.02, order=2, omega_roll=12.0, omega_pitch=12.0, zeta_roll=0.5, zeta_pitch=0.5,
                   tau_thrust=0.1)
    spec = FlightSpec("nmpc-t", Vehicle(), il, [2, 2, 2, 0.3, 0.3, 0.3, 0.5, 0.5, 0.01, 0.005, 0.005], 0.02, 8,
                      kappa=3.0, rate_weight=[0.05, 4.0, 4.0], disturbance_bound=0.2, name="order 2")
    pr = NMPCProblem(certify_flight(spec))
    assert pr.model.layout.rates and pr.model.layout.setpoint
    hs, veh = DualSeparation(pr, 0.0).hs, pr.vehicle
    rng = np.random.default_rng(0)
    x0 = pr.model.x_e.copy()
    x0[:6] = rng.normal(0, 0.3, 6)
    U = rng.uniform(veh.u_lower, veh.u_upper, (pr.N, 3))
    X = pr.model.rollout_inputs(x0, U, 0.4)
    Y = hs.outputs(x0, U.ravel())
    np.testing.assert_allclose(hs.terminal(x0, U.ravel(), acceleration_array(Y, 0.4, veh.g)), X[-1][:hs.nz], atol=1e-12)
    lo, hi = hs.output_boxes(x0)
    assert np.all(Y >= lo - 1e-12) and np.all(Y <= hi + 1e-12)
    states = [_flight_state(pr, y, 0.0) for y in (0.2, 0.4, 3.0)]
    rows = [r for x in states for r in R.feasibility_line(pr, 0.0, x[None])]
    assert [r["verdict"] for r in rows] == ["feasible", "infeasible", "infeasible"]
    assert "dual separation" in rows[1]["reason"] and "reachability bound" in rows[2]["reason"]
    chk = R.cross_check(pd.DataFrame(rows), pr)
    assert chk["passed"] and chk["infeasible_proved"] == 2 and chk["feasible_verified"] == 1, str(chk)
    v, _ = terminal_reachability(pr, states[1], 0.0, pr.N, starts=1)
    assert v > pr.delta
