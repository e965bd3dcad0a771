"""Issue 10: the inner-loop-aware model, its certificate, the estimator, and short closed loops
(convergence, no offset with offset-free control, an offset without it, inputs in U)."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from thrust_nmpc.certificates.flight import (FlightSpec, certify_flight, jacobian_change_intervals, remainder_bound,
                                             steady_state_box)
from thrust_nmpc.certificates.flight_audit import audit_flight_design
from thrust_nmpc.errors import CertificateError, ParameterError
from thrust_nmpc.io import load_scenario, load_spec, scenario_path
from thrust_nmpc.io.designs import spec_from_dict
from thrust_nmpc.model.dynamics import acceleration, step
from thrust_nmpc.model.inner_loop import (Discretisation, InnerLoop, Layout, from_yaw_frame, linear_structure,
                                          step_array, target_state)
from thrust_nmpc.nmpc.controller import Controller
from thrust_nmpc.nmpc.estimator import StateEstimator
from thrust_nmpc.nmpc.inner_loop_model import InnerLoopModel
from thrust_nmpc.simulation.closed_loop import RunOptions, run_closed_loop
from thrust_nmpc.simulation.plant import PlantSettings

LAYOUTS = [Layout(thrust=t, disturbance=d) for t in (False, True) for d in (False, True)]


@pytest.fixture(scope="module")
def designs():
    return {k: load_scenario(scenario_path(k))[0] for k in ("experiment-nmpc-t", "experiment-u-nmpc")}


def _random_state(rng, lay, g):
    x = np.r_[rng.normal(0, 0.3, 6), rng.uniform(-0.15, 0.15, 2)]
    if lay.thrust:
        x = np.r_[x, rng.uniform(8, 12)]
    if lay.rates:
        x = np.r_[x, rng.normal(0, 0.5, 2)]
    if lay.setpoint:
        x = np.r_[x, rng.uniform(8, 12), rng.uniform(-0.15, 0.15, 2)]
    if lay.disturbance:
        x = np.r_[x, rng.normal(0, 0.3, 3)]
    return x


# ---------------------------------------------------------------- the model's equations
@pytest.mark.parametrize("lay", LAYOUTS)
def test_instant_inner_loop_is_model_1(vehicle, lay):
    """τ = 0 and gains 1: the inner-loop model's (p, v) step is (1) exactly (plus Δt²/2 d, Δt d)."""
    loop = InnerLoop(tau_roll=0, tau_pitch=0, tau_thrust=0)
    disc = Discretisation.of(loop, vehicle.dt, lay)
    rng = np.random.default_rng(1)
    X = np.stack([_random_state(rng, lay, vehicle.g) for _ in range(50)])
    U = rng.uniform([5, -0.17, -0.17], [15, 0.17, 0.17], (50, 3))
    psi = rng.uniform(-np.pi, np.pi, 50)
    Xp = step_array(X, U, psi, loop, lay, disc, vehicle.g)
    ref = step(X[:, :6], U, psi, vehicle)
    if lay.disturbance:
        d = X[:, lay.i_disturbance]
        ref = ref + np.c_[vehicle.dt**2 / 2 * d, vehicle.dt * d]
        np.testing.assert_array_equal(Xp[:, lay.i_disturbance], d)
    np.testing.assert_allclose(Xp[:, :6], ref, atol=1e-13)


def test_quadrature_weights_and_structure(vehicle):
    """Σ b_n = Δt, Σ c_n = Δt²/2, exact for a(t) quadratic in t; the matrix form of the
    certificates (A0, B0, W_n, Mz_n, Ms_n) is the numpy step, and (A, B) its Jacobian at hover."""
    loop = InnerLoop(substeps=3)
    lay = Layout(thrust=True)
    disc = Discretisation.of(loop, vehicle.dt, lay)
    dt = vehicle.dt
    assert disc.b.sum() == pytest.approx(dt) and disc.c.sum() == pytest.approx(dt**2 / 2)
    a = lambda t: 1 + 3 * t - 7 * t**2  # noqa: E731
    assert disc.b @ a(disc.t) == pytest.approx(dt + 1.5 * dt**2 - 7 / 3 * dt**3)
    assert disc.c @ a(disc.t) == pytest.approx(dt**2 / 2 + dt**3 / 2 - 7 / 12 * dt**4)   # ∫ (Δt − t) a(t) dt
    S = linear_structure(loop, lay, dt, vehicle.g)
    rng = np.random.default_rng(2)
    for _ in range(10):
        z, s = _random_state(rng, lay, vehicle.g), rng.uniform([8, -0.17, -0.17], [12, 0.17, 0.17])
        acc = [np.array(acceleration(*(S.Mz[n] @ z + S.Ms[n] @ s), 0.0, vehicle.g)) for n in range(len(disc.t))]
        lin = S.A0 @ z + S.B0 @ s + sum(S.W[n] @ acc[n] for n in range(len(acc)))
        np.testing.assert_allclose(step_array(z, s, 0.0, loop, lay, disc, vehicle.g), lin, atol=1e-12)
    ze, se = target_state(None, 0.0, loop, lay, vehicle.g), np.array([vehicle.g, 0, 0])
    h = 1e-6
    J = np.stack([(step_array(ze + h * e, se, 0.0, loop, lay, disc, vehicle.g)
                   - step_array(ze - h * e, se, 0.0, loop, lay, disc, vehicle.g)) / (2 * h) for e in np.eye(9)], 1)
    np.testing.assert_allclose(J, S.A, atol=1e-7)


@settings(max_examples=40, deadline=None)
@given(d=st.lists(st.floats(-0.4, 0.4), min_size=3, max_size=3), psi=st.floats(-np.pi, np.pi),
       kr=st.floats(0.8, 1.2), kt=st.floats(0.9, 1.1))
def test_target_is_a_steady_state(d, psi, kr, kt):
    """The target (x_s, s_s) of a bias d (the map (22) at −d, divided by the gains) is a fixed
    point of the model: a_ψ(y_s) + d = 0."""
    from thrust_nmpc.model.vehicle import Vehicle
    veh = Vehicle()
    loop = InnerLoop(gain_roll=kr, gain_pitch=kr, gain_thrust=kt)
    model = InnerLoopModel(veh, loop, Layout(True, True), np.zeros((3, 9)))
    x = target_state(d, psi, loop, model.layout, veh.g)
    xs, s_s = model.target(x, psi)
    np.testing.assert_allclose(xs, x)
    np.testing.assert_allclose(model.step(x, s_s, psi), x, atol=1e-12)
    np.testing.assert_allclose(model.deviation(x, psi), 0, atol=1e-12)
    np.testing.assert_allclose(model.local_input(x, psi), s_s, atol=1e-12)


def test_yaw_equivariance(designs):
    """The dynamics in the yaw frame do not depend on ψ: rotating (p, v, d) by ψ and predicting at
    yaw ψ gives the rotated prediction at ψ = 0, the same deviation and the same local input."""
    model = InnerLoopModel.from_design(designs["experiment-nmpc-t"].design)
    rng = np.random.default_rng(5)
    for psi in rng.uniform(-np.pi, np.pi, 5):
        x0 = _random_state(rng, model.layout, 9.81)
        xr = from_yaw_frame(x0, psi)
        i_d = model.layout.i_disturbance
        d0 = x0[i_d]
        xr[i_d] = [np.cos(psi) * d0[0] - np.sin(psi) * d0[1], np.sin(psi) * d0[0] + np.cos(psi) * d0[1], d0[2]]
        u = rng.uniform([8, -0.17, -0.17], [12, 0.17, 0.17])
        np.testing.assert_allclose(model.deviation(xr, psi), model.deviation(x0, 0.0), atol=1e-12)
        np.testing.assert_allclose(model.local_input(xr, psi), model.local_input(x0, 0.0), atol=1e-12)
        np.testing.assert_allclose(model.deviation(model.step(xr, u, psi), psi),
                                   model.deviation(model.step(x0, u, 0.0), 0.0), atol=1e-12)


def test_pyomo_model_is_the_numpy_model(designs):
    """The Pyomo dynamics and costs of the inner-loop model equal the numpy ones on a rollout."""
    import pyomo.environ as pyo
    from thrust_nmpc.model.costs import stage_cost, terminal_cost
    from thrust_nmpc.nmpc.problem import NMPCProblem
    from thrust_nmpc.nmpc.pyomo_model import build_model, warm_start
    d = designs["experiment-nmpc-t"].design
    pr = NMPCProblem(d)
    model = pr.model
    lay = model.layout
    x0 = model.x_e.copy()
    x0[:9] = [0.05, 0.15, -0.1, 0.1, -0.2, 0.05, 0.03, -0.02, 10.0]
    x0[lay.i_disturbance] = [0.1, -0.2, 0.15]
    if lay.setpoint:
        x0[lay.i_setpoint] = [9.9, 0.02, -0.01]
    psi = 0.6
    X, U = model.rollout(x0, psi, pr.N)
    m = build_model(pr, x0, psi)
    warm_start(m, X, U)
    res = [abs(pyo.value(c.body) - pyo.value(c.upper)) for c in m.dynamics.values()]
    assert max(res) < 1e-12
    E = model.deviation(X, psi)
    Eu = model.input_deviation(X[:-1], U, psi)
    cost = sum(stage_cost(E[i], Eu[i], pr.Q, pr.R, np.zeros(3)) + model.rate_cost(X[i], U[i]) for i in range(pr.N)) \
        + terminal_cost(E[-1], pr.P)
    assert pyo.value(m.cost) == pytest.approx(cost, rel=1e-12)


# ---------------------------------------------------------------- the certificate
def test_flight_certificates(designs):
    """The packaged flight designs (whatever their tuning): certified, δ within the input level, the
    directional remainder bound no worse than the componentwise one, the audit passes; without the
    bias range the linear margin is exactly κ − 1."""
    dt = designs["experiment-nmpc-t"].design
    du = designs["experiment-u-nmpc"].design
    assert du.N_min <= du.spec.N and du.horizon_certified and not dt.horizon_certified   # NMPC-t: its X_f
    for d in (dt, du):
        assert d.excess <= -1e-9 and 0 < d.delta <= d.delta_input and 0 < d.linear.mu <= d.spec.kappa - 1 + 1e-9
        assert d.remainder.cross_term(d.linear.g) <= d.remainder.gamma @ d.linear.g
        rep = audit_flight_design(d, n_states=300, n_psi=3, n_bias=3)
        assert rep.passed and "cross_bound" in {c.name for c in rep.checks}, rep.to_dict()
    assert du.alpha > 0 and du.gammas[0] == 1.0 and du.horizon_certified and not dt.horizon_certified
    nominal = certify_flight(dt.spec.replace(offset_free=False))
    assert nominal.linear.mu == pytest.approx(dt.spec.kappa - 1, rel=1e-9) and nominal.delta > dt.delta


def _reference_nmpc_t(**changes):
    """The flight NMPC-t of docs/flight-certificates.md §4, written out (independent of the packaged
    files, which are tuned elsewhere): first-order lags 0.13/0.13/0.1 s, κ = 2, ‖d‖ <= 0.35."""
    from thrust_nmpc.model.vehicle import Vehicle
    spec = FlightSpec("nmpc-t", Vehicle(), InnerLoop(tau_roll=0.13, tau_pitch=0.13, tau_thrust=0.1),
                      [10, 10, 10, 1, 1, 1, 0.1, 0.1, 0.01], 0.1, 8, kappa=2.0, disturbance_bound=0.35,
                      name="reference NMPC-t")
    return certify_flight(spec.replace(**changes) if changes else spec)


def test_reference_nmpc_t_proves_half_the_input_level():
    """The directional remainder bound proves at least half of the input-limited level (the
    componentwise bound alone: 15 %), and the proved decrease bound holds at the level."""
    d = _reference_nmpc_t()
    assert d.binding == "remainder" and d.delta >= 0.5 * d.delta_input
    assert d.linear.mu == pytest.approx(0.6188, abs=1e-3) and d.excess <= -1e-9
    from dataclasses import replace
    from thrust_nmpc.certificates import flight as F
    plain = replace(d.linear, a0=None)                        # the componentwise bound only
    assert F.decrease_excess(d.delta, d.structure, d.K, d.P_state, d.Q_star, d.steady_box, plain) > 0
    assert F.decrease_excess(d.delta, d.structure, d.K, d.P_state, d.Q_star, d.steady_box, d.linear) <= -1e-9


@pytest.mark.parametrize("share", [0.5, 1.0])
def test_the_split_bound_cannot_prove_half_the_input_level_of_the_rate_design(designs, share):
    """The flown NMPC-t (rate cost, κ = 6): the decrease (13) holds on the samples of X_f at δ_input
    and at half of it, but a bound of the proved form −μ + √δ S + λ δ Γ₂ <= 0 (any valid cross-term
    constant S >= the sampled cross term) fails there: the sampled cross term alone exceeds
    μ/√δ.  So no improvement of S alone reaches 50 % (docs/flight-certificates.md §4)."""
    d = designs["experiment-nmpc-t"].design
    assert d.binding == "remainder" and d.delta < 0.01 * d.delta_input
    big = d.__class__(**{**d.__dict__, "delta": share * d.delta_input})
    worst = {c.name: c.worst_margin for c in audit_flight_design(big, n_states=2000, n_psi=3, n_bias=3).checks}
    assert worst["decrease"] > 0 and worst["input_admissible"] > 0          # the design itself is fine there
    sampled_S = d.remainder.cross_term(d.linear.g) - worst["cross_bound"]
    assert math.sqrt(big.delta) * sampled_S > 1.2 * d.linear.mu


def test_sublevel_cap_of_the_local_controller(designs):
    """The cap of any chain-into-X_f certificate around K: on {eᵀQ_ℓe <= cap} the local inputs stay
    in U (sampled, boundary included), just above it a state leaves U; the certified level is below
    it, and Section VI's x0 (V_N >= its first stage cost) is far above it."""
    from thrust_nmpc.certificates.flight import input_margins
    from thrust_nmpc.certificates.ellipsoid import Ellipsoid
    d = designs["experiment-u-nmpc"].design
    cap, Ql = d.sublevel_cap, d.spec.least_cost_matrix()
    m = input_margins(d.spec, d.steady_box)
    e = Ellipsoid(Ql, cap).sample_boundary(4000, np.random.default_rng(5))
    assert np.all(np.abs(e @ d.K.T) <= m * (1 + 1e-9))
    j = int(np.argmin(m**2 / np.einsum("ij,jk,ik->i", d.K, np.linalg.inv(Ql), d.K)))
    v = np.linalg.solve(Ql, d.K[j])
    e_out = v * np.sqrt(cap * (1 + 1e-6) / (v @ Ql @ v))
    assert abs(d.K[j] @ e_out) > m[j]
    assert d.sublevel <= cap
    x0 = np.zeros(d.spec.layout.nz)
    x0[1:3] = [0.15, -0.1]
    assert x0 @ Ql @ x0 > 10 * cap                    # 35x for today's files (docs/flight-certificates.md)


def test_remainder_bound_dominates_the_sampled_remainder(designs):
    """At hover and sampled states of X_f (then locally maximised): |φ₂,i(e)| <= ½ γ_i ℓ(e, Ke)
    componentwise, and the cross term |2φ₂ᵀPA_K e| <= √δ · cross · ℓ — and the samples come within
    a factor 5 of that bound, so a bound 5× too small would be caught."""
    from scipy.optimize import minimize
    from thrust_nmpc.certificates.ellipsoid import Ellipsoid
    d = designs["experiment-nmpc-t"].design
    S, K, P = d.structure, d.K, d.P_state
    rem = remainder_bound(d.delta, S, K, P, d.Q_star, steady_state_box(d.spec.vehicle, 0.0), d.linear)
    lay = d.spec.layout
    lay0 = Layout(thrust=lay.thrust, rates=lay.rates, setpoint=lay.setpoint)
    loop = d.spec.loop
    disc = Discretisation.of(loop, 0.1, lay0)
    ze = target_state(None, 0.0, loop, lay0, 9.81)
    A_K = S.A + S.B @ K

    def phi_ell(e):
        s = np.array([9.81, 0, 0]) / loop.gains + e @ K.T
        phi = step_array(ze + e, s, 0.0, loop, lay0, disc, 9.81) - ze - e @ A_K.T
        return phi, np.einsum("ni,ij,nj->n", e, d.Q_star, e)

    def cross(e):
        phi, ell = phi_ell(np.atleast_2d(e))
        return np.abs(2 * np.einsum("ni,ij,nj->n", phi, P, np.atleast_2d(e) @ A_K.T)) / (np.sqrt(d.delta) * ell)

    e = Ellipsoid(P, d.delta).sample_boundary(3000, np.random.default_rng(0))
    phi, ell = phi_ell(e)
    assert np.all(np.abs(phi[:, :6]) <= 0.5 * rem.gamma * ell[:, None] + 1e-15)
    assert np.abs(phi[:, 6:]).max() < 1e-14          # the lags are exact: no remainder there
    c = cross(e)
    on_sphere = lambda v: v / np.sqrt(v @ P @ v) * np.sqrt(d.delta)  # noqa: E731
    best = max(-minimize(lambda v: -cross(on_sphere(v))[0], e[k], method="Nelder-Mead",
                         options={"maxiter": 1500}).fun for k in np.argsort(c)[-3:])
    assert c.max() <= best <= rem.cross and best >= rem.cross / 5


def test_directional_constant_bounds_the_supremum():
    """C >= sup over ‖v‖_P = 1 of |aᵀv| vᵀM̃v / vᵀQ*v (sampled, then locally maximised), on random
    instances and on a decoupled one (a in one block, M̃ in the other: the product of the maxima is
    far above the supremum, the S-procedure bound is not); λ = 0 alone is the product bound."""
    from scipy.optimize import minimize
    from thrust_nmpc.certificates.flight import directional_constant
    rng = np.random.default_rng(4)

    def sup(a, Mt, P, Q):
        f = lambda v: -abs(a @ v) * (v @ Mt @ v) / (v @ Q @ v) / np.sqrt(v @ P @ v)  # noqa: E731  (degree 0)
        V = rng.normal(size=(4000, len(a)))
        vals = np.array([-f(v) for v in V])
        return max(-minimize(f, V[k], method="Nelder-Mead", options={"maxiter": 4000}).fun
                   for k in np.argsort(vals)[-4:])

    for n in (4, 6):
        for _ in range(3):
            X, Y, Z = (rng.normal(size=(n, n)) for _ in range(3))
            P, Q, Mt = X @ X.T + 0.3 * np.eye(n), Y @ Y.T + 0.3 * np.eye(n), Z[:2].T @ Z[:2]
            a = rng.normal(size=n)
            C = directional_constant(a, Mt, P, Q)
            product = np.sqrt(a @ np.linalg.solve(P, a)) * np.linalg.eigvalsh(np.linalg.solve(np.linalg.cholesky(Q), np.linalg.solve(np.linalg.cholesky(Q), Mt).T))[-1]
            s = sup(a, Mt, P, Q)
            assert s <= C * (1 + 1e-6) and C <= product * (1 + 1e-6)
    P = Q = np.eye(4)
    a = np.array([1.0, 0, 0, 0])
    Mt = np.diag([0.0, 0, 1.0, 1.0])
    C, s = directional_constant(a, Mt, P, Q), sup(a, Mt, P, Q)
    assert s == pytest.approx(2 / 3 ** 1.5, rel=1e-3)         # max t (1 − t²) at t = 1/√3
    assert s <= C <= 0.5                                       # the product bound is 1


def test_hessian_intervals_contain_the_second_derivatives():
    """Every second derivative of a_0 (3) at sampled points of the box lies in its interval."""
    from thrust_nmpc.certificates.flight import hessian_intervals
    box = (9.0, 10.6, 0.15, 0.12)
    lo, hi = hessian_intervals(box)
    rng = np.random.default_rng(2)
    h = 1e-4
    for y in np.c_[rng.uniform(box[0], box[1], 300), rng.uniform(-box[2], box[2], 300), rng.uniform(-box[3], box[3], 300)]:
        a = lambda z: np.array(acceleration(*z, 0.0, 9.81))  # noqa: E731
        H = np.array([[(a(y + h * (ei + ej)) - a(y + h * (ei - ej)) - a(y - h * (ei - ej)) + a(y - h * (ei + ej))) / (4 * h * h)
                       for ej in np.eye(3)] for ei in np.eye(3)])      # (3, 3, comp)
        H = np.moveaxis(H, 2, 0)
        assert np.all(H >= lo - 1e-5) and np.all(H <= hi + 1e-5)


def test_jacobian_intervals_contain_the_biased_jacobians():
    box = steady_state_box(__import__("thrust_nmpc").Vehicle(), 0.35)
    lo, hi = jacobian_change_intervals(box, 9.81)
    rng = np.random.default_rng(0)
    for T, p, t in zip(rng.uniform(box[0], box[1], 200), rng.uniform(-box[2], box[2], 200), rng.uniform(-box[3], box[3], 200)):
        h = 1e-6
        J = np.stack([(np.array(acceleration(*(np.r_[T, p, t] + h * e), 0.0, 9.81))
                       - np.array(acceleration(*(np.r_[T, p, t] - h * e), 0.0, 9.81))) / (2 * h) for e in np.eye(3)], 1)
        D = J - np.array([[0, 0, 9.81], [0, -9.81, 0], [1, 0, 0]])
        assert np.all(D >= lo - 1e-8) and np.all(D <= hi + 1e-8)


def test_flight_spec_errors(vehicle):
    loop = InnerLoop()
    with pytest.raises(ParameterError, match="kappa=1.0 must be a number > 1"):
        FlightSpec("nmpc-t", vehicle, loop, 1.0, 0.1, 8, kappa=1.0)
    with pytest.raises(ParameterError, match="Q has shape \\(2,\\): expected a scalar, a list of 9 diagonal entries"):
        FlightSpec("nmpc-t", vehicle, loop, [1, 2], 0.1, 8)
    with pytest.raises(CertificateError, match="linear part of the decrease condition fails"):
        certify_flight(FlightSpec("nmpc-t", vehicle, loop, 1.0, 0.1, 8, kappa=1.1, disturbance_bound=1.0))
    with pytest.raises(ParameterError, match=r"inner_loop\] keys \['tau_yaw'\]"):
        spec_from_dict({"scheme": "nmpc-t", "model": "inner-loop", "vehicle": "crazyflie2", "Q": 1.0, "R": 0.1,
                        "N": 8, "inner_loop": {"tau_yaw": 0.1}})
    with pytest.raises(ParameterError, match="inner_loop.tau_roll=-0.1 must be a number >= 0"):
        spec_from_dict({"scheme": "nmpc-t", "model": "inner-loop", "vehicle": "crazyflie2", "Q": 1.0, "R": 0.1,
                        "N": 8, "inner_loop": {"tau_roll": -0.1}})
    with pytest.raises(ParameterError, match="model='quadrotor' is not one of"):
        spec_from_dict({"model": "quadrotor"})
    with pytest.raises(ParameterError, match="unknown keys \\['M'\\]"):
        spec_from_dict({"scheme": "nmpc-t", "model": "inner-loop", "vehicle": "crazyflie2", "Q": 1.0, "R": 0.1,
                        "N": 8, "M": 20})


def test_vehicle_inner_loop_and_overrides():
    s = load_spec("flight_nmpc_t")
    assert s.loop == InnerLoop(tau_roll=0.13, tau_pitch=0.13, tau_thrust=0.1)
    s2 = spec_from_dict({"scheme": "u-nmpc", "model": "inner-loop", "vehicle": "crazyflie2", "Q": 1.0, "R": 0.01,
                         "N": 10, "inner_loop": {"tau_roll": 0.2, "tau_thrust": 0.0}})
    assert s2.loop.tau_roll == 0.2 and s2.loop.tau_pitch == 0.13 and s2.layout.nz == 8 and s2.layout.nx == 11


def test_certify_cli_on_a_flight_design_loads_no_pyomo(root):
    import subprocess
    import sys
    code = ("import sys\nfrom thrust_nmpc.cli import main\n"
            "rc = main(['certify', '--samples', '60', '--psi', '2', 'flight_u_nmpc'])\n"
            "bad = [m for m in sys.modules if m.startswith(('pyomo', 'cyipopt', 'casadi'))]\n"
            "assert rc == 0 and not bad, (rc, bad[:5])\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "N_min = 78" in r.stdout and "CERTIFIED (relaxed DP" in r.stdout


# ---------------------------------------------------------------- the estimator and the controller
def test_estimator_finds_the_bias_on_its_own_model(designs):
    """Measurements from the model itself with a constant bias: the estimate converges to it; a
    measured attitude (the file's estimator: fused, trusted little) moves the reconstructed one
    towards it, part of the way."""
    sc = designs["experiment-nmpc-t"]
    model = InnerLoopModel.from_design(sc.design)
    est = StateEstimator(model, sc.settings.estimator)
    d_true = np.array([0.2, -0.3, -0.29])
    x = model.x_e.copy()
    i_d = model.layout.i_disturbance
    x[i_d] = d_true
    u = model.target(x, 0.3)[1]
    rng = np.random.default_rng(0)
    for k in range(80):
        est.update(x[:6], 0.3, u)
        u_k = u + rng.normal(0, 0.01, 3)
        x = model.step(x, u_k, 0.3)
        u = u_k
    xh = est.update(x[:6], 0.3, u)
    np.testing.assert_allclose(xh[i_d], d_true, atol=2e-3)
    before = est.x.copy()
    xm = est.update(np.r_[x[:6], 0.05, -0.04], 0.3, u)
    pred = model.step(before, u, 0.3)[6:8]
    moved = (xm[6:8] - pred) / (np.array([0.05, -0.04]) - pred)
    assert np.all((moved > 0.01) & (moved < 0.99)), moved


def test_controller_from_file_is_the_flight_controller(designs):
    c = Controller.from_file("experiment-u-nmpc")
    assert isinstance(c.model, InnerLoopModel) and c.model.nx == 15 and c.nx == 6   # p, v, φ, θ, T, s_prev, d
    assert c.settings.delay_steps == 1 and c.pending[0].tolist() == [9.81, 0.0, 0.0]
    u = c.make_step([0, 0.15, -0.1, 0, 0, 0], 0.0)
    assert c.last.action == "mpc" and c.vehicle.contains_input(u)
    assert c.last.x_solved.shape == (15,) and c.last.x_plan.shape == (79, 15)
    c.make_step([0, 0.15, -0.1, 0, 0, 0, 0.01, 0.0, 9.81], 0.0)
    with pytest.raises(ParameterError, match=r"lengths \(6, 8, 9\)"):
        c.make_step([0, 0.15, -0.1, 0, 0], 0.0)
    c.reset()
    assert c.estimator.x is None and c.last is None
    with pytest.raises(ParameterError, match="measures its whole state"):
        Controller.from_file("scenario1", estimator={"disturbance_std": 0.1})


# ---------------------------------------------------------------- short closed loops
def _run(sc, steps, **plant):
    base = dict(tau_roll=0.13, tau_pitch=0.13, tau_thrust=0.1, delay_steps=1)
    return run_closed_loop(sc, options=RunOptions(steps=steps, plant=PlantSettings(**{**base, **plant})))


@pytest.mark.parametrize("key,tau,limit", [("experiment-nmpc-t", 0.08, 2.5), ("experiment-nmpc-t", 0.2, 3.0),
                                           ("experiment-u-nmpc", 0.2, 3.5)])
def test_flight_controllers_converge_with_lag_mismatch_and_delay(designs, key, tau, limit):
    """The controller keeps the file's τ = 0.13 s; the plant's lag is 0.08 or 0.2 s; one-step delay:
    converges (5 % of ‖p(0)‖ and stays) within the 90 % targets of the robustness matrix (NMPC-t
    2.5 s, u-NMPC 3.5 s; NMPC-t with a lag 50 % slower than its model 3 s), no limit cycle, inputs in U (4)."""
    sc = designs[key]
    r = _run(sc, 50, tau_roll=tau, tau_pitch=tau)
    assert r.completed, r.stopped
    p = np.linalg.norm(r.states[:, :3], axis=1)
    k = int(round(limit / 0.1))
    assert np.all(p[k:] <= 0.05 * p[0]) and p[-1] < 2e-3
    assert sc.design.spec.vehicle.contains_input(r.inputs, tol=1e-9).all()


@pytest.mark.parametrize("disturbance", ["thrust", "wind"])
def test_offset_free_removes_the_offset(designs, disturbance):
    """A 3 % thrust-coefficient error, or a constant 0.3 m/s² lateral acceleration: no steady
    offset with offset-free control; the same design without it keeps one."""
    sc = designs["experiment-nmpc-t"]
    mismatch = dict(gain_thrust=0.97) if disturbance == "thrust" else dict(disturbance=(0.0, 0.3, 0.0))
    r = _run(sc, 80, **mismatch)
    assert r.completed and np.linalg.norm(r.states[-5:, :3], axis=1).max() < 1e-3
    off = sc.replace(design=certify_flight(sc.design.spec.replace(offset_free=False)))
    r0 = _run(off, 80, **mismatch)
    assert r0.completed and np.linalg.norm(r0.states[-5:, :3].mean(axis=0)) > 5e-3
    assert sc.design.spec.vehicle.contains_input(r.inputs, tol=1e-9).all()


@pytest.mark.parametrize("mode,solver", [("rebuild", "cyipopt"), ("persistent", "casadi_ipopt"),
                                         ("persistent", "casadi_fatrop")])
def test_every_solve_path_handles_the_inner_loop_model(designs, mode, solver):
    """The same closed loop (first steps) on the other solve paths as on persistent PyNumero/cyipopt."""
    sc = designs["experiment-nmpc-t"]
    steps = 3 if mode == "rebuild" else 6
    ref = _run(sc.with_settings(mode="persistent", solver="cyipopt"), steps)
    r = _run(sc.with_settings(mode=mode, solver=solver), steps)
    assert r.completed and (r.log["status"].iloc[:-1] == "optimal").all()
    np.testing.assert_allclose(r.states, ref.states, atol=1e-6)


# ---------------------------------------------------------------- set-point rates (the previous set-point as a state)
def _rate_design(scheme="u-nmpc", N=8, limit=(3.0, 0.06, 0.06), **loop):
    from thrust_nmpc.model.vehicle import Vehicle
    il = InnerLoop(delay_attitude=0.02, **loop)
    Q = [2, 2, 2, 0.3, 0.3, 0.3, 0.5, 0.5, 0.01] + ([0.005, 0.005] if il.order == 2 else [])
    spec = FlightSpec(scheme, Vehicle(), il, Q, 0.02, N, kappa=3.0, rate_weight=[0.05, 4.0, 4.0], rate_limit=list(limit),
                      name="rates")
    return spec.certify()                     # remembered per spec: the tests below share it


def test_rate_cost_is_in_the_objective_and_the_limits_are_stage_constraints():
    """The Pyomo objective is Σ ℓ(e, σ) with the rate term ‖u(i) − s_prev(i)‖²_{R_Δ} (the spec's
    stage cost); the rate limits are the rows m.path[i, l], one per stage and limited channel."""
    import pyomo.environ as pyo
    from thrust_nmpc.nmpc.problem import NMPCProblem
    from thrust_nmpc.nmpc.pyomo_model import build_model, warm_start
    d = _rate_design()
    pr = NMPCProblem(d)
    model, lay = pr.model, d.spec.layout
    assert lay.setpoint and model.state_names[lay.i_setpoint] == ("T_prev", "phi_prev", "theta_prev")
    rng = np.random.default_rng(3)
    x0 = model.x_e.copy()
    x0[:6] = [0.05, 0.15, -0.1, 0.1, -0.2, 0.05]
    x0[lay.i_setpoint] = [10.2, 0.04, -0.03]
    x0[lay.i_disturbance] = [0.1, -0.05, 0.2]
    U = model.vehicle.saturate(model.u_e + rng.normal(0, [0.5, 0.05, 0.05], (pr.N, 3)))
    X = model.rollout_inputs(x0, U, 0.4)
    m = build_model(pr, x0, 0.4)
    warm_start(m, X, U)
    E = model.deviation(X, 0.4)[:-1, :lay.nz]
    sig = model.input_deviation(X[:-1], U, 0.4)
    assert pyo.value(m.cost) == pytest.approx(float(d.spec.stage_cost(E, sig).sum()), rel=1e-12)
    np.testing.assert_allclose(d.spec.stage_cost(E, sig) - model.rate_cost(X[:-1], U),
                               np.einsum("ni,ij,nj->n", E, d.spec.Q[:lay.nz, :lay.nz], E)
                               + np.einsum("ni,ij,nj->n", sig, d.spec.R, sig), rtol=1e-12)
    assert sorted(m.path.keys()) == [(i, l) for i in range(pr.N) for l in range(3)]
    rates = U - np.vstack([x0[lay.i_setpoint], U[:-1]])
    for (i, l), c in m.path.items():
        assert pyo.value(c.body) == pytest.approx(rates[i, l]) and pyo.value(c.upper) == d.spec.rate_limit[l]


_RATE_REFERENCE: dict = {}


def _rate_reference(designs, steps):
    """The rate design's scenario and its closed loop on persistent PyNumero/cyipopt (computed once
    per number of steps)."""
    if steps not in _RATE_REFERENCE:
        sc = designs["experiment-u-nmpc"].replace(design=_rate_design())
        _RATE_REFERENCE[steps] = sc, _run(sc.with_settings(mode="persistent", solver="cyipopt"), steps)
    return _RATE_REFERENCE[steps]


RATE_PATHS = [("rebuild", "cyipopt", 3), ("persistent", "casadi_ipopt", 6), ("persistent", "casadi_fatrop", 6),
              ("persistent", "casadi_sqp", 6), ("persistent", "casadi_sqp_rti", 6)]


@pytest.mark.parametrize("mode,solver,steps", RATE_PATHS)
def test_rate_cost_and_limits_on_every_solve_path(designs, mode, solver, steps):
    """A design with a rate cost, rate limits and a dead time gives the same closed loop on every
    solve path as on persistent PyNumero/cyipopt (RTI: one iteration a step, to its own
    tolerance); every output is within the rate limits of the one before (the controller's own
    pending output: s_prev of stage 0)."""
    sc, ref = _rate_reference(designs, steps)
    r = _run(sc.with_settings(mode=mode, solver=solver), steps)
    assert r.completed and ref.completed
    np.testing.assert_allclose(r.states, ref.states, atol=5e-4 if solver.endswith("rti") else 1e-6)
    u = r.log[["T_computed", "phi_computed", "theta_computed"]].dropna().to_numpy()
    prev = np.vstack([sc.design.spec.vehicle.u_e, u[:-1]])
    assert np.all(np.abs(u - prev) <= sc.design.spec.rate_limit + 1e-7)


def test_rate_certificate_and_audit():
    """The certificate of a rate design: the rate limits bound δ by support functions, the audit's
    rate check passes at δ and fails well above it (the check can see a violation), the linear
    margin of the enclosure of the ball of biases is at least the box's."""
    from thrust_nmpc.certificates import flight as F
    d = _rate_design(limit=(3.0, 0.01, 0.01))
    assert d.binding == "rate limits" and d.delta == pytest.approx(d.delta_rate)
    rep = audit_flight_design(d, n_states=400, n_psi=3, n_bias=3)
    assert rep.passed, rep.to_dict()
    assert {c.name for c in rep.checks} >= {"rate_admissible", "decrease", "remainder_bound"}
    big = d.__class__(**{**d.__dict__, "delta": 30 * d.delta})
    worst = {c.name: c.worst_margin for c in audit_flight_design(big, n_states=400, n_psi=3, n_bias=3).checks}
    assert worst["rate_admissible"] < 0
    lo, hi = F.jacobian_change_intervals(d.steady_box, 9.81)
    w_box = F._vertex_maxima(d.structure, d.K, d.P_state, d.Q_star, F._box_vertices(lo, hi))[0]
    assert d.linear.mu >= -w_box - 1e-12


def test_jacobian_enclosure_contains_the_biased_jacobians():
    """Every biased change J(y_s(d)) − J(y_e), ‖d‖ <= d̄, is L(−d) + r' with −d inside the ball's
    polytope and |r'| <= R: the enclosure the linear margin maximises over (sampled, with the
    closed forms of J by finite differences)."""
    from scipy.spatial import Delaunay
    from thrust_nmpc.certificates import flight as F
    from thrust_nmpc.model.inner_loop import steady_state_terms
    from thrust_nmpc.model.vehicle import Vehicle
    veh = Vehicle()
    lin, R = F.jacobian_change_enclosure(0.35, veh)
    V = F._ball_polytope()
    hull = Delaunay(V)
    D, half, r = F._jacobian_taylor(F.steady_state_box(veh, 0.35), veh.g)
    G = np.array([[0.0, 0.0, 1.0], [0.0, -1 / veh.g, 0.0], [1 / veh.g, 0.0, 0.0]])
    L = np.einsum("ija,ab->ijb", D, G)
    np.testing.assert_allclose(lin, np.einsum("ijb,vb->vij", L, 0.35 * V))
    rng = np.random.default_rng(1)
    h = 1e-6
    Je = np.array([[0, 0, veh.g], [0, -veh.g, 0], [1, 0, 0]])
    for _ in range(300):
        d = rng.normal(size=3)
        d *= 0.35 * rng.random() ** (1 / 3) / np.linalg.norm(d)
        y = np.array(steady_state_terms(d, 0.0, veh.g, InnerLoop())[0])
        J = np.stack([(np.array(acceleration(*(y + h * e), 0.0, veh.g))
                       - np.array(acceleration(*(y - h * e), 0.0, veh.g))) / (2 * h) for e in np.eye(3)], 1)
        assert hull.find_simplex(-d / 0.35) >= 0
        assert np.all(np.abs(J - Je - L @ (-d)) <= R + 1e-7)


@settings(max_examples=60, deadline=None)
@given(u=st.lists(st.floats(-1, 1), min_size=14, max_size=14), r=st.floats(1e-3, 1.0), psi=st.floats(-np.pi, np.pi),
       b=st.lists(st.floats(-1, 1), min_size=3, max_size=3))
def test_for_all_e_in_Xf_the_rate_design_decreases(u, r, psi, b):
    """For all e in X_f (a direction and a radius drawn by hypothesis), every yaw and every bias
    of the ball: the local set-points are in U and within the rate limits, and
    F(e⁺) − F(e) + ℓ(e, Ke) <= excess · ℓ <= 0 on the model's own step."""
    from thrust_nmpc.certificates.flight_audit import flight_audit_margins
    d = _rate_design_cached()
    nz = d.spec.layout.nz
    v = np.asarray(u[:nz], float)
    if np.linalg.norm(v) < 1e-6:
        return
    e = v / np.sqrt(v @ d.P_state @ v) * np.sqrt(d.delta) * r
    bias = np.asarray(b) * d.spec.disturbance_bound / max(1.0, np.linalg.norm(b))
    m = flight_audit_margins(d, e[None], np.array([psi]), bias[None])
    for name in ("input_admissible", "rate_admissible", "decrease", "remainder_bound"):
        assert m[name][0] >= -1e-9, (name, m[name][0])


_CACHE = {}


def _rate_design_cached():
    if "d" not in _CACHE:
        _CACHE["d"] = _rate_design(limit=(3.0, 0.04, 0.04), order=2, omega_roll=12.0, omega_pitch=12.0,
                                   zeta_roll=0.7, zeta_pitch=0.7)
    return _CACHE["d"]


@pytest.mark.parametrize("key", ["experiment-nmpc-t", "experiment-u-nmpc"])
def test_tuned_files_on_a_plant_that_is_not_their_model(designs, key):
    """The packaged pair on a vehicle whose roll/pitch respond as a second-order loop (ζ = 0.7, 63 %
    in 0.15 s; the files' model: first order, τ = 0.13 s), one-step delay, Section VI's x0, 8 s, with
    p, v only and with the measured attitude (fused by the estimator): the robustness matrix's
    targets hold (docs/flight-robustness.md) — converged within 2.5 s (NMPC-t) / 3.5 s (u-NMPC),
    clean residual <= 1 mm and <= 10 set-point reversals, noisy set-point RMS <= 1.5° and residual
    <= 3 mm, the measured attitude not worse than p, v alone by more than 0.3 s or 1 mm, inputs in U."""
    from thrust_nmpc.campaigns import flight_matrix as fm
    sc = designs[key]
    cell = next(c for c in fm.own_cells() if c.factor == "order 2, ζ 0.7" and c.level == 0.15)
    runs = {(m, n): fm.run_metrics(fm._fly(sc, cell, m, n, 80), sc) for m, n in ((False, False), (True, False), (True, True))}
    limit = fm.TARGETS["conv_90_s"][sc.controller]
    for (measured, noisy), r in runs.items():
        assert r["completed"] and r["converged"] and r["convergence_s"] <= limit, (measured, noisy, r)
        assert r["input_violation"] <= 1e-9
        if noisy:
            assert r["setpoint_rms_deg"] <= 1.5 and r["residual_m"] <= 3e-3, r
        else:
            assert r["residual_m"] <= 1e-3 and r["reversals"] <= 10, r
    pv, att = runs[(False, False)], runs[(True, False)]
    assert att["convergence_s"] <= pv["convergence_s"] + 0.3 and att["residual_m"] <= pv["residual_m"] + 1e-3
