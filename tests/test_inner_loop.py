"""The inner loop's equations (thrust_nmpc/model/inner_loop.py): first- and second-order responses,
dead times through the previous set-point, the quadrature on the dead-time grid, the matrix form
of the certificates, parameter errors."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from thrust_nmpc.errors import ParameterError
from thrust_nmpc.model.dynamics import acceleration
from thrust_nmpc.model.inner_loop import (Discretisation, InnerLoop, Layout, deviation_array, linear_structure,
                                          step_array, target_state)
from thrust_nmpc.model.vehicle import Vehicle
from thrust_nmpc.nmpc.inner_loop_model import InnerLoopModel

VEH = Vehicle()
RINGING = dict(order=2, omega_roll=14.0, omega_pitch=11.0, zeta_roll=0.5, zeta_pitch=0.9)


def _continuous_step(loop: InnerLoop, x, u, psi, d, dt):
    """One sample of the continuous model (module doc of model/inner_loop.py) by solve_ivp, the
    channels' dead times switching the input from s_prev to s: states p, v, (φ, φ̇), (θ, θ̇), T."""
    sp = x["s_prev"]
    k = loop.gains

    def rhs(t, z):
        uu = [sp[c] if t < loop.delays[c] else u[c] for c in range(3)]
        p_, v_, (phi, phd, th, thd, T) = z[:3], z[3:6], z[6:]
        a = acceleration(T, phi, th, psi, VEH.g, sin=np.sin, cos=np.cos)
        if loop.order == 2:
            wr, zr, wp, zp = loop.omega_roll, loop.zeta_roll, loop.omega_pitch, loop.zeta_pitch
            dphi = (phd, wr * wr * (k[1] * uu[1] - phi) - 2 * zr * wr * phd)
            dth = (thd, wp * wp * (k[2] * uu[2] - th) - 2 * zp * wp * thd)
        else:
            dphi = ((k[1] * uu[1] - phi) / loop.tau_roll, 0.0)
            dth = ((k[2] * uu[2] - th) / loop.tau_pitch, 0.0)
        return [*v_, *(np.asarray(a) + d), *dphi, *dth, (k[0] * uu[0] - T) / loop.tau_thrust]

    z0 = np.r_[x["p"], x["v"], x["phi"], x["phi_rate"], x["theta"], x["theta_rate"], x["T"]]
    sol = solve_ivp(rhs, (0.0, dt), z0, method="DOP853", rtol=1e-12, atol=1e-13,
                    t_eval=[dt], max_step=dt / 200)
    return sol.y[:, -1]


@pytest.mark.parametrize("params", [dict(RINGING, delay_attitude=0.03, delay_thrust=0.015, gain_roll=0.9),
                                    dict(tau_roll=0.2, tau_pitch=0.07, delay_attitude=0.04),
                                    dict(RINGING)])
def test_step_is_the_continuous_model(params):
    """One sample of the model (exact channels, RK4 on the dead-time grid) against a numerical
    integration of the continuous equations: the channels to 1e-10, (p, v) to the quadrature's
    order (fine substeps: 1e-8)."""
    loop = InnerLoop(substeps=8, **params)
    lay = Layout.of(loop, disturbance=True, setpoint=True)
    disc = Discretisation.of(loop, VEH.dt, lay)
    rng = np.random.default_rng(3)
    for _ in range(3):
        x = target_state(rng.normal(0, 0.2, 3), 0.0, loop, lay, VEH.g)
        x[:6] += rng.normal(0, 0.3, 6)
        x[6:8] += rng.uniform(-0.1, 0.1, 2)
        x[8] += rng.uniform(-1, 1)
        if lay.rates:
            x[lay.i_rates] = rng.normal(0, 0.5, 2)
        x[lay.i_setpoint] = [rng.uniform(8, 12), *rng.uniform(-0.15, 0.15, 2)]
        u, psi = np.r_[rng.uniform(8, 12), rng.uniform(-0.15, 0.15, 2)], rng.uniform(-np.pi, np.pi)
        d = x[lay.i_disturbance]
        xp = step_array(x, u, psi, loop, lay, disc, VEH.g)
        rates = x[lay.i_rates] if lay.rates else (0.0, 0.0)
        ref = _continuous_step(loop, dict(p=x[:3], v=x[3:6], phi=x[6], theta=x[7], T=x[8], phi_rate=rates[0],
                                          theta_rate=rates[1], s_prev=x[lay.i_setpoint]), u, psi, d, VEH.dt)
        np.testing.assert_allclose(xp[:6], ref[:6], atol=2e-8)
        np.testing.assert_allclose([xp[6], xp[7], xp[8]], [ref[6], ref[8], ref[10]], atol=1e-10)
        if lay.rates:
            np.testing.assert_allclose(xp[lay.i_rates], [ref[7], ref[9]], atol=1e-9)
        np.testing.assert_array_equal(xp[lay.i_setpoint], u)                 # s_prev⁺ = s
        np.testing.assert_array_equal(xp[lay.i_disturbance], d)


def test_dead_time_grid_quadrature():
    """With dead times the grid breaks at them (each break node once per piece); Σ b = Δt,
    Σ c = Δt²/2, weights >= 0, and the quadrature is exact for an a(t) that is quadratic on each
    piece, even when it jumps at a break (an instantaneous channel with a dead time)."""
    loop = InnerLoop(delay_attitude=0.03, delay_thrust=0.015, substeps=2)
    disc = Discretisation.of(loop, VEH.dt, Layout.of(loop))
    dt, t = VEH.dt, disc.t
    assert disc.b.sum() == pytest.approx(dt) and disc.c.sum() == pytest.approx(dt**2 / 2)
    assert np.all(disc.b >= 0) and np.all(disc.c >= 0) and np.all(np.diff(t) >= 0)
    splits = np.flatnonzero(np.diff(t) == 0) + 1              # a break node repeated: a new piece
    np.testing.assert_allclose(t[splits], [0.015, 0.03])
    piece = np.searchsorted(splits, np.arange(len(t)), side="right")
    coef = np.array([[1.0, -2.0, 5.0], [3.0, 1.0, -4.0], [-1.0, 2.0, 7.0]])   # a = c0 + c1 t + c2 t² per piece
    a = coef[piece, 0] + coef[piece, 1] * t + coef[piece, 2] * t**2
    bounds = [0.0, 0.015, 0.03, dt]
    F1 = lambda c, t0, t1: c[0] * (t1 - t0) + c[1] * (t1**2 - t0**2) / 2 + c[2] * (t1**3 - t0**3) / 3  # noqa: E731
    # ∫_0^Δt (Δt − t) a(t) dt, piece by piece
    Fc = lambda c, t0, t1: dt * F1(c, t0, t1) - (c[0] * (t1**2 - t0**2) / 2 + c[1] * (t1**3 - t0**3) / 3  # noqa: E731
                                                 + c[2] * (t1**4 - t0**4) / 4)
    assert disc.b @ a == pytest.approx(sum(F1(coef[j], bounds[j], bounds[j + 1]) for j in range(3)), rel=1e-12)
    assert disc.c @ a == pytest.approx(sum(Fc(coef[j], bounds[j], bounds[j + 1]) for j in range(3)), rel=1e-12)


def test_first_order_rise_time_and_second_order_step():
    """The 63 % time of a first-order lag is τ (+ its dead time); a second-order step response
    has the textbook overshoot exp(−πζ/√(1−ζ²))."""
    assert InnerLoop(tau_roll=0.13).rise_time(1) == pytest.approx(0.13, abs=2e-5)
    assert InnerLoop(tau_roll=0.1, delay_attitude=0.03).rise_time(1) == pytest.approx(0.13, abs=2e-5)
    assert InnerLoop(tau_thrust=0.07).rise_time(0) == pytest.approx(0.07, abs=2e-5)
    loop = InnerLoop(order=2, omega_roll=10.0, omega_pitch=10.0, zeta_roll=0.5, zeta_pitch=0.5)
    w_d = 10.0 * math.sqrt(1 - 0.25)
    y_peak = loop.step_response(1, math.pi / w_d)[0]
    assert y_peak == pytest.approx(1 + math.exp(-math.pi * 0.5 / math.sqrt(0.75)), rel=1e-9)


@pytest.mark.parametrize("params", [dict(), dict(RINGING), dict(RINGING, delay_attitude=0.02, delay_thrust=0.01),
                                    dict(tau_thrust=0.0, delay_attitude=0.04)])
def test_linear_structure_is_the_numpy_step(params):
    """The matrix form z⁺ = A0 z + B0 s + Σ W_n a_0(Mz_n z + Ms_n s) is the numpy step (every layout
    the flight designs use), and (A, B) is its Jacobian at hover."""
    loop = InnerLoop(**params)
    lay = Layout.of(loop, setpoint=True)
    disc = Discretisation.of(loop, VEH.dt, lay)
    S = linear_structure(loop, lay, VEH.dt, VEH.g)
    rng = np.random.default_rng(2)
    xe = target_state(None, 0.0, loop, lay, VEH.g)
    for _ in range(10):
        z = xe + rng.normal(0, 0.1, lay.nx)
        s = rng.uniform([8, -0.17, -0.17], [12, 0.17, 0.17])
        acc = [np.array(acceleration(*(S.Mz[n] @ z + S.Ms[n] @ s), 0.0, VEH.g)) for n in range(len(disc.t))]
        lin = S.A0 @ z + S.B0 @ s + sum(S.W[n] @ acc[n] for n in range(len(acc)))
        np.testing.assert_allclose(step_array(z, s, 0.0, loop, lay, disc, VEH.g), lin, atol=1e-12)
    se = xe[lay.i_setpoint]
    h = 1e-6
    J = np.stack([(step_array(xe + h * e, se, 0.0, loop, lay, disc, VEH.g)
                   - step_array(xe - h * e, se, 0.0, loop, lay, disc, VEH.g)) / (2 * h) for e in np.eye(lay.nx)], 1)
    Jb = np.stack([(step_array(xe, se + h * e, 0.0, loop, lay, disc, VEH.g)
                    - step_array(xe, se - h * e, 0.0, loop, lay, disc, VEH.g)) / (2 * h) for e in np.eye(3)], 1)
    np.testing.assert_allclose(J, S.A, atol=1e-6)
    np.testing.assert_allclose(Jb, S.B, atol=1e-6)


@settings(max_examples=30, deadline=None)
@given(d=st.lists(st.floats(-0.4, 0.4), min_size=3, max_size=3), psi=st.floats(-np.pi, np.pi),
       kr=st.floats(0.8, 1.2), zeta=st.floats(0.3, 1.5), delay=st.floats(0.0, 0.09))
def test_target_is_a_steady_state_of_every_layout(d, psi, kr, zeta, delay):
    """The target of a bias d (outputs y_s, rates 0, previous set-point s_s) is a fixed point of
    the second-order model with a dead time, and its deviation is 0."""
    loop = InnerLoop(gain_roll=kr, gain_pitch=kr, order=2, omega_roll=12.0, omega_pitch=9.0, zeta_roll=zeta,
                     zeta_pitch=zeta, delay_attitude=delay)
    lay = Layout.of(loop, disturbance=True, setpoint=True)
    model = InnerLoopModel(VEH, loop, lay, np.zeros((3, lay.nz)), rate_weight=np.eye(3))
    x = target_state(d, psi, loop, lay, VEH.g)
    xs, s_s = model.target(x, psi)
    np.testing.assert_allclose(xs, x)
    np.testing.assert_allclose(model.step(x, s_s, psi), x, atol=1e-11)
    np.testing.assert_allclose(deviation_array(x, psi, loop, lay, VEH.g)[0], 0, atol=1e-12)
    np.testing.assert_allclose(model.rate_cost(x, s_s), 0, atol=1e-20)


def test_parameter_errors():
    with pytest.raises(ParameterError, match="inner_loop.order=3 must be an integer >= 1 and <= 2"):
        InnerLoop(order=3)
    with pytest.raises(ParameterError, match="inner_loop.omega_roll=0.0: order = 2 needs the roll natural frequency"):
        InnerLoop(order=2, omega_pitch=10.0)
    with pytest.raises(ParameterError, match="inner_loop.zeta_pitch=0.0 must be a number > 0"):
        InnerLoop(zeta_pitch=0)
    with pytest.raises(ParameterError, match="inner_loop.delay_attitude=-0.01 must be a number >= 0"):
        InnerLoop(delay_attitude=-0.01)
    loop = InnerLoop(delay_attitude=0.1)
    with pytest.raises(ParameterError, match=r"inner_loop.delay_attitude=0.1 s must be < Δt = 0.1 s"):
        Discretisation.of(loop, 0.1, Layout.of(loop))
    with pytest.raises(ParameterError, match="dead time: the layout must carry the previous set-point"):
        Discretisation.of(InnerLoop(delay_thrust=0.02), 0.1, Layout())
    with pytest.raises(ParameterError, match=r"unknown \[inner_loop\] keys \['omega'\]"):
        InnerLoop.from_dict({"omega": 3.0})


def test_layout_indices():
    lay = Layout.of(InnerLoop(**RINGING), disturbance=True, setpoint=True)
    names = lay.state_names
    assert names[lay.i_rates] == ("phi_rate", "theta_rate")
    assert names[lay.i_setpoint] == ("T_prev", "phi_prev", "theta_prev")
    assert names[lay.i_disturbance] == ("d_x", "d_y", "d_z")
    assert [names[j] for j in lay.channel_states(1)] == ["phi", "phi_rate"]
    assert lay.n_physical == 11 and lay.nz == 14 and lay.nx == 17
    assert Layout.of(InnerLoop(delay_attitude=0.02)).setpoint        # a dead time needs s_prev
