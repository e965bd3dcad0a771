"""Empirical regions of attraction (``thrust_nmpc/analysis/regions/empirical.py``): closed loops on
the region plant (controller reuse, early settling, the fallback solve path), u_loc's region, the
settling window checked against the run's length."""

import numpy as np
import pytest

from thrust_nmpc.analysis import regions as R
from thrust_nmpc.errors import ParameterError
from thrust_nmpc.io import load_scenario


@pytest.fixture(scope="module")
def flight(flight_reference):
    """The flight NMPC-t problem (12 states: p, v, φ, θ, T, bias) and the flight u-NMPC scenario
    (conftest: the designs before the files' robustness tuning)."""
    return flight_reference

def test_region_plant_is_the_prediction_model(flight):
    """Paper designs: the nominal model (1); the flight designs: the simulated vehicle with the
    design's own lags and gains and the scenario's (compensated) delay, inner loop at rest."""
    assert R.region_plant(load_scenario("3")[0], 0.2) is None
    sc = flight.scenario_u
    L = sc.design.spec.loop
    p = R.region_plant(sc, 0.2)
    assert p.taus == (L.tau_roll, L.tau_pitch) and p.tau_thrust == L.tau_thrust and p.gain_thrust == L.gain_thrust
    assert p.delay_steps == sc.settings.delay_steps == 1 and p.yaw0 == 0.2 and p.noise_std == (0.0, 0.0, 0.0)

def test_reused_controller_and_early_settling():
    """run_closed_loop(controller=) gives the run of a new controller; settle= ends a converged
    run early, complete, its last second within tol; a controller of other settings is refused."""
    from thrust_nmpc.nmpc.controller import Controller
    from thrust_nmpc.simulation.closed_loop import RunOptions, run_closed_loop
    sc = load_scenario("3")[0].with_settings(mode="persistent", solver="casadi_sqp")
    ctrl = Controller(sc.design, sc.settings)
    x0 = [0.4, -0.3, 0.2, 0.1, 0.3, -0.2]
    a = run_closed_loop(sc, x0, RunOptions(steps=20))
    run_closed_loop(sc, [1, 1, 1, 0, 0, 0], RunOptions(steps=5), controller=ctrl)      # leave a warm start behind
    b = run_closed_loop(sc, x0, RunOptions(steps=20), controller=ctrl)
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.inputs, b.inputs)
    c = run_closed_loop(sc, x0, RunOptions(steps=400, settle=(0.01, 1.0)), controller=ctrl)
    assert c.completed and 20 < len(c.log) - 1 < 400
    assert np.abs(c.states[-10:]).max() <= 0.01 and np.abs(c.states[-11]).max() > 0.01
    with pytest.raises(ParameterError, match="other settings"):
        run_closed_loop(sc.with_settings(horizon=5), x0, RunOptions(steps=2), controller=ctrl)
    with pytest.raises(ParameterError, match="settle"):
        RunOptions(settle=(0.0, 1.0))

def test_closed_loop_points_fast_path_and_fallback():
    """u-NMPC N = 10 from an off-nominal state: casadi_sqp gives IPOPT's closed loop; where the
    fast path fails (here forced by an SQP iteration limit of 1) the point is decided by the
    fallback IPOPT with its own options, and the row says so."""
    from thrust_nmpc.simulation.closed_loop import RunOptions, run_closed_loop
    sc = load_scenario("3")[0].with_settings(mode="persistent")
    x0 = np.array([0.5, -1.0, 0.3, 0.2, 0.5, -0.4])
    a, b = (run_closed_loop(sc.with_settings(solver=s), x0, RunOptions(steps=25)) for s in ("casadi_sqp", "casadi_ipopt"))
    np.testing.assert_allclose(a.states, b.states, atol=1e-7)
    f = R.closed_loop_point(sc.with_settings(solver="casadi_sqp", solver_options={"sqp.max_iter": 1}),
                            [0, 0.05, 0, 0, 0, 0], 0.0, 60)
    assert "Maximum_Iterations_Exceeded" in f["first_failure"] and f["backend"] == "casadi-compiled"
    assert f["converged"] and f["inputs_in_U"]

def test_u_loc_region_bounds_its_velocity():
    """Scenario 4 (u_loc saturated onto U) comes back from 10 m but not from 6 m/s (measured)."""
    sc = load_scenario("4")[0]
    ok = R.closed_loop_point(sc, [0, 10, 0, 0, 0, 0], 0.0, 300)
    bad = R.closed_loop_point(sc, [0, 0, 0, 0, 6, 0], 0.0, 300)
    assert ok["converged"] and ok["inputs_in_U"] and not bad["converged"] and bad["final_distance"] > 100


def test_a_settling_window_longer_than_the_run_is_refused():
    """``settle_s`` longer than steps × Δt: no run could ever count as converged (every point would
    be reported outside the region): refused when the campaign is made."""
    sc = load_scenario("3")[0].with_settings(mode="persistent", solver="casadi_sqp")
    grid = R.SliceGrid.around(("x", "y", "z", "vx", "vy", "vz"), ("y", "vy"), (2, 2))
    with pytest.raises(ParameterError, match=r"settle_s=100 s is longer than the simulated run \(steps=5 × Δt 0.1 s"):
        R.closed_loop_slice_campaign(sc, grid, steps=5, settle_s=100.0)
    with pytest.raises(ParameterError, match="settle_s=2 s is longer"):
        R.closed_loop_ray_campaign(sc, np.eye(6)[[1]], steps=10, settle_s=2.0)
    R.check_settle(10, 1.0, 0.1)                          # exactly the run: allowed
    with pytest.raises(ParameterError, match="tol=0.0 must be a number > 0"):
        R.check_settle(10, 1.0, 0.1, tol=0.0)
