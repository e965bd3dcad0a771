"""Vehicle data, dynamics (1)-(3), the input set (4), the local controller (22)-(26)."""
import math

import numpy as np
import pyomo.environ as pyo
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from thrust_nmpc.errors import ParameterError
from thrust_nmpc.io import load_vehicle, vehicle_from_dict
from thrust_nmpc.model import (FeedbackGains, Vehicle, acceleration, acceleration_array, closed_loop_matrix, h,
                               input_matrix, state_matrix, step, u_loc, virtual_inputs)


def test_crazyflie_file(vehicle):
    assert vehicle.g == 9.81 and vehicle.dt == 0.1
    assert vehicle.T_limit == pytest.approx(2 * 9.81)
    assert vehicle.eps_c == pytest.approx(math.radians(10))
    np.testing.assert_array_equal(vehicle.u_e, [9.81, 0, 0])
    np.testing.assert_array_equal(vehicle.x_e, np.zeros(6))


def test_vehicle_file_errors(tmp_path):
    p = tmp_path / "v.toml"
    p.write_text('g = 9.81\ndt = 0.1\nT_limit = 19.62\neps_c_deg = 10\nmass = 0.03\n')
    with pytest.raises(ParameterError, match="unknown keys.*mass"):
        load_vehicle(p)
    with pytest.raises(ParameterError, match="T_limit=5.0 violates T_limit > g"):
        vehicle_from_dict({"g": 9.81, "dt": 0.1, "T_limit": 5.0, "eps_c_deg": 10})
    with pytest.raises(ParameterError, match="eps_c"):
        vehicle_from_dict({"g": 9.81, "dt": 0.1, "T_limit": 20.0, "eps_c_deg": 95})
    with pytest.raises(ParameterError, match="dt=nan must be a finite number"):
        Vehicle(dt=float("nan"))


def test_input_set(vehicle):
    u = np.array([[9.81, 0, 0], [0, 0.1, -0.1], [20.0, 0, 0], [5, 0.2, 0], [5, 0, -0.18]])
    np.testing.assert_array_equal(vehicle.contains_input(u), [True, True, False, False, False])
    assert vehicle.contains_input(vehicle.saturate(u)).all()


def test_equilibrium_is_fixed_point(vehicle):
    for psi in np.linspace(-np.pi, np.pi, 7):
        np.testing.assert_allclose(step(np.zeros(6), vehicle.u_e, psi, vehicle), 0, atol=1e-15)


def test_matrices(vehicle):
    A, B = state_matrix(0.1), input_matrix(0.1)
    assert A[0, 3] == 0.1 and A[3, 3] == 1 and A[3, 0] == 0
    assert B[0, 0] == pytest.approx(0.005) and B[3, 0] == pytest.approx(0.1)


def test_numpy_and_pyomo_h_agree(vehicle):
    """The Pyomo-expression form of h_psi is the same definition as the numpy one."""
    rng = np.random.default_rng(1)
    m = pyo.ConcreteModel()
    m.u = pyo.Var(range(3))
    m.psi = pyo.Param(mutable=True, initialize=0.0)
    ex = acceleration(m.u[0], m.u[1], m.u[2], m.psi, vehicle.g, sin=pyo.sin, cos=pyo.cos)
    for _ in range(200):
        u = rng.uniform([0, -1, -1], [20, 1, 1])
        psi = rng.uniform(-np.pi, np.pi)
        for i in range(3):
            m.u[i].value = u[i]
        m.psi.value = psi
        np.testing.assert_allclose([pyo.value(e) for e in ex], acceleration_array(u, psi, vehicle.g), rtol=1e-14, atol=1e-13)


def test_gain_condition_26():
    FeedbackGains.uniform(-5, -5).check(0.1)
    with pytest.raises(ParameterError, match=r"K2_x=-25 must be > -2/Δt = -20"):
        FeedbackGains.uniform(-5, -25).check(0.1)
    with pytest.raises(ParameterError, match=r"K2_x=-0.01 must be < \(Δt/2\)K1_x = -0.05"):
        FeedbackGains.uniform(-1, -0.01).check(0.1)
    with pytest.raises(ParameterError, match="K1_y=1 must be < 0"):
        FeedbackGains([-1, 1, -1], [-1, -1, -1]).check(0.1)
    with pytest.raises(ParameterError, match="shape"):
        FeedbackGains([-1, -1], -1)


@settings(max_examples=60, deadline=None)
@given(k1=st.floats(-30, -0.01), frac=st.floats(0.01, 0.99))
def test_26_iff_schur(k1, frac):
    """(26) is exactly the Schur condition of A_cl (Jury test of the 2x2 axis block)."""
    dt = 0.1
    lo, hi = -2 / dt, dt / 2 * k1
    k2 = lo + frac * (hi - lo)
    A = closed_loop_matrix(FeedbackGains.uniform(k1, k2), dt)
    assert max(abs(np.linalg.eigvals(A))) < 1
    k2_bad = hi + 0.1 * (1 - frac)
    assert max(abs(np.linalg.eigvals(closed_loop_matrix(FeedbackGains.uniform(k1, k2_bad), dt)))) >= 1 - 1e-12


def test_acl_is_54_not_25(vehicle):
    g = FeedbackGains.uniform(-1.2, -0.8)
    A = closed_loop_matrix(g, 0.1)
    dt, k1, k2 = 0.1, -1.2, -0.8
    A54 = np.kron([[1 + dt**2 / 2 * k1, dt * (1 + dt / 2 * k2)], [dt * k1, 1 + dt * k2]], np.eye(3))
    A25 = np.kron([[1 + dt / 2 * k1, dt + dt / 2 * k2], [dt * k1, 1 + dt * k2]], np.eye(3))
    np.testing.assert_allclose(A, A54, atol=1e-15)
    assert np.abs(A - A25).max() > 0.05


@settings(max_examples=200, deadline=None)
@given(x=st.lists(st.floats(-0.3, 0.3), min_size=6, max_size=6), psi=st.floats(-np.pi, np.pi),
       k1=st.floats(-6, -0.2), r=st.floats(0.05, 0.95))
def test_feedback_linearisation_exact(vehicle, x, psi, k1, r):
    """f(x, u_loc(x)) = A_cl x wherever u_loc is unsaturated, for any yaw."""
    k2 = -20 + r * (20 + 0.05 * k1)
    gains = FeedbackGains([k1, k1 * 0.9, k1 * 1.1], [k2, k2, k2 * 0.95])
    x = np.array(x)
    u = u_loc(x, gains, psi, vehicle)
    assume(vehicle.contains_input(u))
    np.testing.assert_allclose(step(x, u, psi, vehicle), closed_loop_matrix(gains, 0.1) @ x, atol=1e-12)
    np.testing.assert_allclose(acceleration_array(u, psi, vehicle.g), virtual_inputs(x, gains), atol=1e-12)


def test_vectorised_step_matches_loop(vehicle):
    rng = np.random.default_rng(0)
    x = rng.normal(size=(50, 6))
    u = rng.uniform([5, -0.1, -0.1], [15, 0.1, 0.1], size=(50, 3))
    psi = rng.uniform(-np.pi, np.pi, 50)
    batch = step(x, u, psi, vehicle)
    for i in range(50):
        np.testing.assert_allclose(batch[i], state_matrix(0.1) @ x[i] + h(u[i], psi[i], vehicle))


def _rotation(phi, theta, psi):
    """Body-to-world rotation R = Rz(ψ) Ry(θ) Rx(φ) (ZYX Euler angles), written out independently."""
    Rx = np.array([[1, 0, 0], [0, math.cos(phi), -math.sin(phi)], [0, math.sin(phi), math.cos(phi)]])
    Ry = np.array([[math.cos(theta), 0, math.sin(theta)], [0, 1, 0], [-math.sin(theta), 0, math.cos(theta)]])
    Rz = np.array([[math.cos(psi), -math.sin(psi), 0], [math.sin(psi), math.cos(psi), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


@settings(max_examples=200, deadline=None)
@given(T=st.floats(0, 20), phi=st.floats(-1.5, 1.5), theta=st.floats(-1.5, 1.5), psi=st.floats(-np.pi, np.pi))
def test_acceleration_is_rotated_thrust(vehicle, T, phi, theta, psi):
    """(3): a_ψ(u) = R(φ, θ, ψ) [0, 0, T] − g e_z, the thrust along the body z axis rotated to the world frame."""
    a = _rotation(phi, theta, psi) @ np.array([0.0, 0.0, T]) - np.array([0.0, 0.0, vehicle.g])
    np.testing.assert_allclose(acceleration_array([T, phi, theta], psi, vehicle.g), a, atol=1e-12)


def test_step_is_exact_integration_of_constant_acceleration(vehicle):
    """(1)-(2): with constant acceleration a over Δt, p⁺ = p + Δt v + Δt²/2 a and v⁺ = v + Δt a
    (the exact solution of ṗ = v, v̇ = a), independently of the matrices A and B."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        x = rng.normal(size=6)
        u = rng.uniform([5, -0.17, -0.17], [15, 0.17, 0.17])
        psi = rng.uniform(-np.pi, np.pi)
        a = _rotation(u[1], u[2], psi) @ [0, 0, u[0]] - [0, 0, vehicle.g]
        dt = vehicle.dt
        np.testing.assert_allclose(step(x, u, psi, vehicle), np.r_[x[:3] + dt * x[3:] + dt**2 / 2 * a, x[3:] + dt * a],
                                   atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(x=st.lists(st.floats(-3, 3), min_size=6, max_size=6), u=st.lists(st.floats(-1, 20), min_size=3, max_size=3),
       psi=st.floats(-np.pi, np.pi), k1=st.floats(-6, -0.2))
def test_one_state_paths_equal_the_vectorised_ones(vehicle, x, u, psi, k1):
    """step and u_loc of one state (Python's math) equal the vectorised numpy forms of (1)-(3) and
    (22)-(23) (a batch of two rows takes the numpy path), also where u_loc saturates its arcsin."""
    x, u = np.array(x), np.array(u)
    gains = FeedbackGains.uniform(k1, -1.0)
    np.testing.assert_allclose(step(x, u, psi, vehicle), step(np.stack([x, x]), np.stack([u, u]), psi, vehicle)[0],
                               rtol=1e-13, atol=1e-13)
    one, batch = u_loc(x, gains, psi, vehicle), u_loc(np.stack([x, x]), gains, psi, vehicle)[0]
    np.testing.assert_allclose(one, batch, rtol=1e-13, atol=1e-13)


def test_matrices_are_built_once_and_read_only():
    assert state_matrix(0.1) is state_matrix(0.1) and input_matrix(0.1) is input_matrix(0.1)
    with pytest.raises(ValueError, match="read-only"):
        state_matrix(0.1)[0, 0] = 2.0
    v = Vehicle()
    lo = v.u_lower
    lo[0] = -1.0                                     # a copy: the bounds of (4) stay
    assert v.u_lower[0] == 0.0 and v.saturate([-5.0, 1.0, -1.0]).tolist() == [0.0, v.eps_c, -v.eps_c]
