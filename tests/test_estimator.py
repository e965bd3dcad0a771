"""The state estimator (thrust_nmpc/nmpc/estimator.py): its Kalman gain on the linearised model,
the bias observer it reduces to, the fusion of a measured attitude on a plant that is not the
prediction model (rotorpy), the yaw frame, bad settings."""
import numpy as np
import pytest

from thrust_nmpc.errors import ParameterError
from thrust_nmpc.model.inner_loop import InnerLoop, Layout, target_state
from thrust_nmpc.model.vehicle import Vehicle
from thrust_nmpc.nmpc.estimator import (StateEstimator, axis_gain, estimator_settings, filter_gain, filter_model)
from thrust_nmpc.nmpc.inner_loop_model import InnerLoopModel

VEH = Vehicle()
FUSE = {"attitude_process_std": 0.004, "attitude_std": 0.01}


def _model(loop=None, disturbance=True, setpoint=True):
    loop = loop or InnerLoop()
    lay = Layout.of(loop, disturbance=disturbance, setpoint=setpoint)
    return InnerLoopModel(VEH, loop, lay, np.zeros((3, lay.nz)), rate_weight=np.eye(3) if lay.setpoint else None)


LOOPS = [InnerLoop(), InnerLoop(order=2, omega_roll=12.0, omega_pitch=12.0, zeta_roll=0.7, zeta_pitch=0.7,
                                delay_attitude=0.02), InnerLoop(tau_thrust=0.0, delay_thrust=0.03)]


def test_without_inner_loop_noise_the_gain_is_the_bias_observer():
    """attitude_process_std = 0 (and thrust_process_std = 0): the (p, v, d) rows of every axis
    are the gain of the (p, v, d) filter of the previous version, the inner loop's rows are 0 and a
    measured attitude gets no weight."""
    m = _model()
    est = StateEstimator(m, {"attitude_process_std": 0.0})
    L1 = axis_gain(VEH.dt, est.settings)
    lay = m.layout
    for q in range(3):
        rows = [q, 3 + q, lay.i_disturbance.start + q]
        np.testing.assert_allclose(est.gains[6][np.ix_(rows, [q, 3 + q])], L1, rtol=1e-9, atol=1e-12)
    assert np.all(est.gains[6][list(lay.lag_indices) + list(range(lay.i_setpoint.start, lay.i_setpoint.stop))] == 0)
    assert np.all(est.gains[8][:, 6:] == 0) and np.all(est.gains[9][:, 6:] == 0)


def test_a_vertical_bias_speed_of_its_own():
    """disturbance_std_z sets the random walk of d_z alone: not given it is disturbance_std; given,
    the z rows of the gain are the one-axis observer of that level, x and y keep theirs, and a
    faster z estimate has the larger bias gain."""
    m = _model()
    lay = m.layout
    same = StateEstimator(m, {"disturbance_std": 0.02})
    assert same.settings["disturbance_std_z"] == 0.02
    fast = StateEstimator(m, {"disturbance_std": 0.02, "disturbance_std_z": 0.3})
    for q, est in ((0, same), (1, same), (2, same), (0, fast), (1, fast), (2, fast)):
        rows = [q, 3 + q, lay.i_disturbance.start + q]
        np.testing.assert_allclose(est.gains[6][np.ix_(rows, [q, 3 + q])], axis_gain(VEH.dt, est.settings, q),
                                   rtol=1e-9, atol=1e-12)
    dz = lay.i_disturbance.start + 2
    xy = [0, 1, 3, 4, dz - 2, dz - 1]
    np.testing.assert_allclose(fast.gains[6][xy], same.gains[6][xy], rtol=1e-9, atol=1e-12)     # x, y unchanged
    assert fast.gains[6][dz, 2] > 3 * same.gains[6][dz, 2] > 0
    with pytest.raises(ParameterError, match="estimator.disturbance_std_z"):
        estimator_settings({"disturbance_std_z": 0.0})


@pytest.mark.parametrize("loop", LOOPS)
@pytest.mark.parametrize("n", [6, 8, 9])
def test_error_dynamics_are_stable_and_the_previous_setpoint_is_never_corrected(loop, n):
    """For every measurement size and inner-loop order: (I − LC)A is Schur (the filter converges,
    the offset-free argument's detectability), and the previous set-point (known) has no gain."""
    m = _model(loop)
    if n == 9 and not m.layout.thrust:
        pytest.skip("no thrust state to measure")
    s = estimator_settings(dict(FUSE, thrust_process_std=0.2))
    A, _ = filter_model(m, s)
    L = filter_gain(m, s, n)
    lay = m.layout
    C = np.eye(lay.nx)[list(range(6)) + list(lay.lag_indices[:n - 6])]
    assert np.max(np.abs(np.linalg.eigvals((np.eye(lay.nx) - L @ C) @ A))) < 1 - 1e-6
    assert np.all(L[lay.i_setpoint] == 0)
    if n > 6:
        assert L[6, 6] > 0.05 and L[7, 7] > 0.05                     # the measured attitude has weight


def test_estimate_is_yaw_equivariant():
    """Rotating the measurements (p, v) and the true bias by ψ and estimating at yaw ψ gives the
    rotated estimate: the gain acts in the yaw frame."""
    m = _model()
    rng = np.random.default_rng(4)
    ys = [np.r_[rng.normal(0, 0.1, 6), rng.normal(0, 0.02, 2)] for _ in range(6)]
    us = [np.r_[9.81 + rng.normal(0, 0.3), rng.normal(0, 0.05, 2)] for _ in range(6)]
    psi = 0.7
    c, s = np.cos(psi), np.sin(psi)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    e0, e1 = StateEstimator(m, FUSE), StateEstimator(m, FUSE)
    for y, u in zip(ys, us):
        x0 = e0.update(y, 0.0, u)
        yr = np.r_[R @ y[:3], R @ y[3:6], y[6:]]
        x1 = e1.update(yr, psi, u)
    d = m.layout.i_disturbance
    np.testing.assert_allclose(x1[:3], R @ x0[:3], atol=1e-12)
    np.testing.assert_allclose(x1[3:6], R @ x0[3:6], atol=1e-12)
    np.testing.assert_allclose(x1[d], R @ x0[d], atol=1e-12)
    np.testing.assert_allclose(x1[6:d.start], x0[6:d.start], atol=1e-12)


def test_measured_attitude_is_fused_on_a_plant_that_is_not_the_model():
    """rotorpy's Crazyflie (its own attitude PD and motors: not the first-order lag of the model)
    driven open loop by roll/pitch set-point steps: the estimate of the attitude from (p, v) and the
    measured attitude is closer to the true one than the model's open-loop response, and it is not
    the measurement (a fusion, not a copy)."""
    pytest.importorskip("rotorpy")
    from thrust_nmpc.simulation.plant import PlantSettings
    from thrust_nmpc.simulation.rotorpy_plant import RotorpyPlant
    plant = RotorpyPlant(VEH, PlantSettings(kind="rotorpy"), inner_rate_hz=250.0)
    plant.reset(np.zeros(6))
    m = _model()
    trust = {"attitude_process_std": 0.01, "attitude_std": 0.003}      # the measurement's noise level
    fused, blind = StateEstimator(m, trust), StateEstimator(m, trust)
    rng = np.random.default_rng(0)
    err_f, err_b, gap = [], [], []
    u_prev = m.u_e.copy()
    for k in range(25):
        att = plant.attitude()
        x = plant.state
        truth = np.array([att["phi"], att["theta"]])
        meas = truth + rng.normal(0, 0.003, 2)
        xf = fused.update(np.r_[x, meas], 0.0, u_prev)
        xb = blind.update(x, 0.0, u_prev)
        if k >= 3:
            err_f.append(np.abs(xf[6:8] - truth).max())
            err_b.append(np.abs(xb[6:8] - truth).max())
            gap.append(np.abs(xf[6:8] - meas).max())
        u = np.array([VEH.g, 0.08 * (-1) ** (k // 4), -0.06 * (-1) ** (k // 5)])
        plant.advance(k, u)
        u_prev = u
    assert np.mean(err_f) < 0.5 * np.mean(err_b)
    assert np.max(gap) > 1e-4                                        # not a copy of the measurement


def test_settings_errors():
    with pytest.raises(ParameterError, match=r"estimator: unknown keys \['attitude_noise'\]"):
        estimator_settings({"attitude_noise": 0.01})
    with pytest.raises(ParameterError, match="estimator.attitude_std=0.0 must be a number > 0"):
        estimator_settings({"attitude_std": 0.0})
    with pytest.raises(ParameterError, match="estimator.attitude_process_std=-0.1 must be a number >= 0"):
        estimator_settings({"attitude_process_std": -0.1})
    assert estimator_settings({"attitude_process_std": 0})["attitude_process_std"] == 0.0


def test_first_measured_attitude_starts_the_filter():
    m = _model()
    est = StateEstimator(m, FUSE)
    x = est.update(np.r_[np.zeros(6), 0.05, -0.02], 0.0, m.u_e)
    assert x[6] == 0.05 and x[7] == -0.02
    np.testing.assert_allclose(x[m.layout.i_setpoint], m.u_e)
    np.testing.assert_allclose(x, np.r_[target_state(np.zeros(3), 0.0, m.loop, m.layout, VEH.g)[:6], x[6:]])
