"""The package's plant family (thrust_nmpc/simulation/plant.py): its settings (the vocabulary of the
vehicle files' [inner_loop], old keys refused by name, noise levels), second-order responses and
dead times against their closed forms, the measured attitude, and the log convention that
identification relies on."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from thrust_nmpc.errors import ParameterError
from thrust_nmpc.io import load_scenario
from thrust_nmpc.simulation.closed_loop import RunOptions, run_closed_loop
from thrust_nmpc.simulation.plant import (INNER_LOOP_FIELDS, PlantSettings, SimulatedPlant, plant_of_kind,
                                          second_order_omega, second_order_step, second_order_t63)


# ---------------------------------------------------------------- settings
@pytest.mark.parametrize("old,new", [("attitude_tau", "tau_roll and tau_pitch"), ("attitude_gain", "gain_roll and gain_pitch"),
                                     ("thrust_tau", "tau_thrust"), ("thrust_gain", "gain_thrust")])
def test_old_keys_are_errors_naming_the_new_ones(tmp_path, old, new):
    with pytest.raises(ParameterError, match=f"{old} is no longer a plant setting.*write {new}"):
        PlantSettings(**{old: 0.1})
    f = tmp_path / "s.toml"
    f.write_text(f'controller = "local"\nx0 = [0.0, 0.1, 0.0, 0.0, 0.0, 0.0]\n[design]\nbase = "table_iv_u_nmpc.toml"\n'
                 f'[plant]\n{old} = 0.1\n')
    with pytest.raises(ParameterError, match=rf"s.toml\[plant\]: {old} is no longer.*{new}"):
        load_scenario(f)


def test_plant_keys_are_the_inner_loop_keys_of_the_vehicle_files():
    from thrust_nmpc.model.inner_loop import InnerLoop
    shared = {f for f in ("tau_roll", "tau_pitch", "gain_roll", "gain_pitch", "tau_thrust", "gain_thrust")}
    assert shared <= set(INNER_LOOP_FIELDS) and shared <= set(InnerLoop.__dataclass_fields__)
    loop = InnerLoop(tau_roll=0.12, tau_pitch=0.16, gain_roll=0.92, gain_pitch=1.05, tau_thrust=0.08, gain_thrust=0.97)
    p = PlantSettings.from_inner_loop(loop, delay_steps=1)
    assert (p.tau_roll, p.tau_pitch, p.gain_roll, p.gain_pitch, p.tau_thrust, p.gain_thrust, p.delay_steps) == (
        0.12, 0.16, 0.92, 1.05, 0.08, 0.97, 1)

    class Order2:                        # a second-order loop that keeps its first-order τ at a default
        order, tau_roll, tau_pitch, zeta_roll, zeta_pitch, omega_roll, omega_pitch = 2, 0.13, 0.13, 0.6, 0.6, 20.0, 21.0
    q = PlantSettings.from_inner_loop(Order2())
    assert q.order == 2 and q.taus == (0.0, 0.0) and (q.omega_roll, q.omega_pitch, q.zeta_roll) == (20.0, 21.0, 0.6)


@pytest.mark.parametrize("value", [[0.1], 0.1, [0.1, 0.2], [0.1, 0.2, 0.3, 0.4], "0.1", [0.1, -0.1, 0.0]])
def test_noise_std_needs_three_values(value):
    with pytest.raises(ParameterError, match="noise_std"):
        PlantSettings(noise_std=value)
    assert PlantSettings(noise_std=[0.001, 0.01, 0.0035]).noise_std == (0.001, 0.01, 0.0035)


def test_settings_errors_name_the_key():
    cases = [(dict(order=3), "order=3"), (dict(order=2), "omega_roll=0.0: order = 2 needs"),
             (dict(order=2, omega_roll=20.0, omega_pitch=20.0, tau_roll=0.1), "tau_roll=0.1 is the first-order"),
             (dict(omega_roll=20.0), "omega_roll=20.0 describes a second-order"), (dict(zeta_pitch=0.0), "zeta_pitch"),
             (dict(delay_attitude=-0.01), "delay_attitude"), (dict(gain_roll=True), "gain_roll=True"),
             (dict(measure_thrust=True), "measure_thrust=true needs measure_attitude"),
             (dict(attitude_noise_std=-1.0), "attitude_noise_std"), (dict(rotorpy_params={"kp_att": 1.0}), "need kind = 'rotorpy'"),
             (dict(rotorpy_vehicle="hummingbird", kind="rotorpy"), "rotorpy_vehicle='hummingbird'"),
             (dict(seed=-1), "seed=-1"), (dict(measure_attitude=1), "measure_attitude=1")]
    for kw, msg in cases:
        with pytest.raises(ParameterError, match=msg):
            PlantSettings(**kw)
    with pytest.raises(ParameterError, match="unknown key 'foo'"):
        PlantSettings.from_table({"foo": 1})


# ---------------------------------------------------------------- second-order responses, dead times
@settings(max_examples=30, deadline=None)
@given(st.floats(0.3, 2.0), st.floats(0.08, 0.3))
def test_second_order_omega_gives_the_63_percent_time(zeta, t63):
    w = second_order_omega(zeta, t63)
    assert second_order_step(t63, zeta, w) == pytest.approx(1 - math.exp(-1), abs=1e-9)
    assert second_order_t63(zeta, w) == pytest.approx(t63, rel=1e-9)
    t = np.linspace(0, 0.999 * t63, 50)               # the first crossing
    assert np.all(second_order_step(t, zeta, w) < 1 - math.exp(-1))


def _open_loop(vehicle, ps, commands):
    pl = SimulatedPlant(vehicle, ps, steps=len(commands))
    pl.reset(np.zeros(6))
    out = [pl.out.copy()]
    for k, u in enumerate(commands):
        pl.advance(k, u)
        out.append(pl.out.copy())
    return np.array(out)


@pytest.mark.parametrize("zeta", [0.5, 0.7, 1.0, 1.4])
@pytest.mark.parametrize("delay", [0.0, 0.025, 0.1, 0.14])
def test_second_order_roll_and_dead_time_match_the_closed_form(vehicle, zeta, delay):
    """A roll step of 0.1 rad and a pitch step of −0.05 rad at t = 0 through ω_n of a 63 % time of
    0.15 s, gains 0.9 / 1.1, dead time L: the plant's attitude at t_k is 0.1·0.9·step(t_k − L)."""
    w = second_order_omega(zeta, 0.15)
    ps = PlantSettings(order=2, zeta_roll=zeta, zeta_pitch=zeta, omega_roll=w, omega_pitch=w, gain_roll=0.9,
                       gain_pitch=1.1, delay_attitude=delay)
    u = np.array([vehicle.g, 0.1, -0.05])
    out = _open_loop(vehicle, ps, [u] * 8)
    t = np.arange(9) * vehicle.dt
    ref = second_order_step(np.clip(t - delay, 0, None), zeta, w)
    np.testing.assert_allclose(out[:, 1], 0.09 * ref, atol=1e-9)
    np.testing.assert_allclose(out[:, 2], -0.055 * ref, atol=1e-9)
    assert ps.step_time_63() == pytest.approx(0.15 + delay)


@pytest.mark.parametrize("delay", [0.0, 0.03, 0.1, 0.17])
def test_first_order_thrust_and_attitude_dead_times(vehicle, delay):
    """Motor lag 0.1 s with a thrust dead time; roll lag 0.13 s with an attitude dead time of half
    as much: closed forms of the first-order responses to a step at t = 0 (hover before)."""
    ps = PlantSettings(tau_roll=0.13, tau_pitch=0.13, tau_thrust=0.1, gain_thrust=0.97, delay_thrust=delay,
                       delay_attitude=delay / 2)
    g = vehicle.g
    out = _open_loop(vehicle, ps, [np.array([1.2 * g, 0.1, 0.0])] * 6)
    t = np.arange(7) * vehicle.dt
    sT = np.clip(t - delay, 0, None)
    np.testing.assert_allclose(out[:, 0], 0.97 * g * (1 + 0.2 * (1 - np.exp(-sT / 0.1))), rtol=1e-9)
    np.testing.assert_allclose(out[:, 1], 0.1 * (1 - np.exp(-np.clip(t - delay / 2, 0, None) / 0.13)), atol=1e-10)


def test_a_command_change_reaches_each_channel_after_its_dead_time(vehicle):
    """Commands alternate every sample; a 0.04 s attitude dead time: within sample k the roll goal
    is the command of k−1 for 0.04 s, then that of k (checked through a fast lag, τ = 1 ms)."""
    ps = PlantSettings(tau_roll=1e-3, tau_pitch=1e-3, delay_attitude=0.14)
    cmds = [np.array([vehicle.g, 0.1 * (-1) ** k, 0.0]) for k in range(5)]
    out = _open_loop(vehicle, ps, cmds)
    # at t_k (k >= 2) the roll follows the command of sample k − 2 (0.14 s = 1 sample + 0.04 s: at t_k
    # it has seen the command of k − 2 for the last 0.06 s)
    for k in range(2, 6):
        assert out[k, 1] == pytest.approx(cmds[k - 2][1], abs=1e-9)
    assert out[1, 1] == pytest.approx(0.0, abs=1e-12)        # hover before the first command


def test_zero_mismatch_second_order_limit_is_model_1(vehicle):
    """A very fast, well-damped second-order loop and no dead time: the closed loop is model (1)."""
    from thrust_nmpc.model.dynamics import step
    ps = PlantSettings(order=2, zeta_roll=1.0, zeta_pitch=1.0, omega_roll=5e3, omega_pitch=5e3)
    pl = SimulatedPlant(vehicle, ps, steps=3)
    x = np.array([0.0, 0.1, -0.1, 0.1, 0.0, 0.0])
    pl.reset(x)
    u = np.array([10.0, 0.05, -0.03])
    for k in range(3):
        pl.advance(k, u)
        x = step(x, u, 0.0, vehicle)
    np.testing.assert_allclose(pl.state, x, atol=5e-4)


# ---------------------------------------------------------------- measurement and the log convention
def test_measured_attitude_is_the_true_one_with_its_own_noise(vehicle):
    base = dict(tau_roll=0.1, tau_pitch=0.1, tau_thrust=0.1, noise_std=(0.001, 0.01, 0.0035), seed=4)
    a = SimulatedPlant(vehicle, PlantSettings(**base), steps=5)
    b = SimulatedPlant(vehicle, PlantSettings(**base, measure_attitude=True, measure_thrust=True,
                                              attitude_noise_std=0.01, thrust_noise_std=0.05), steps=5)
    c = SimulatedPlant(vehicle, PlantSettings(**base, measure_attitude=True), steps=5)
    errs = []
    for pl in (a, b, c):
        pl.reset(np.zeros(6))
    for k in range(5):
        (xa, pa), (xb, pb), (xc, pc) = a.measure(k), b.measure(k), c.measure(k)
        assert xa.shape == (6,) and xb.shape == (9,) and xc.shape == (8,)
        np.testing.assert_array_equal(xa, xb[:6])           # same p, v, yaw noise with or without attitude
        assert pa == pb == pc
        np.testing.assert_allclose(xc[6:], c.out[1:], atol=1e-15)   # attitude_noise_std = 0: exact
        errs.append(np.r_[xb[6:8] - b.out[1:], (xb[8] - b.out[0]) / 5])
        for pl in (a, b, c):
            pl.advance(k, [10.0, 0.1, -0.05])
    errs = np.array(errs)
    assert 0.002 < np.abs(errs).max() < 0.05 and np.abs(errs).min() > 0


def test_log_rows_hold_the_inner_loop_outputs_at_their_own_time(vehicle):
    """Row k of a closed-loop log: phi_true/theta_true/T_true are the outputs at t_k, before the
    command of row k acts (the convention of rotorpy's plant and of identify): the first row is
    hover, and row k+1's roll is the closed form of row k's under row k's command."""
    sc = load_scenario("4")[0]                          # u_loc (22): no solver to build
    ps = PlantSettings(tau_roll=0.13, tau_pitch=0.13, tau_thrust=0.1, delay_steps=1)
    r = run_closed_loop(sc, options=RunOptions(steps=8, plant=ps))
    L = r.log
    assert L["phi_true"].iloc[0] == 0.0 and L["T_true"].iloc[0] == pytest.approx(vehicle.g)
    a = math.exp(-vehicle.dt / 0.13)
    pred = a * L["phi_true"].to_numpy()[:-1] + (1 - a) * L["phi"].to_numpy()[:-1]
    np.testing.assert_allclose(L["phi_true"].to_numpy()[1:], pred, atol=1e-9)


def test_plant_of_kind_rotorpy_keeps_what_is_measured():
    ps = PlantSettings(tau_roll=0.13, tau_pitch=0.13, gain_thrust=0.97, delay_steps=1, measure_attitude=True,
                       attitude_noise_std=0.002, noise_std=(0.001, 0.01, 0.0035), seed=3)
    r = plant_of_kind(ps, "rotorpy")
    assert r.kind == "rotorpy" and r.measure_attitude and r.attitude_noise_std == 0.002 and r.delay_steps == 1
    assert r.taus == (0.0, 0.0) and r.gain_thrust == 1.0
    back = plant_of_kind(PlantSettings(kind="rotorpy", rotorpy_params={"kp_att": 100.0}, delay_steps=1), "simulated")
    assert back.kind == "simulated" and back.rotorpy_params == () and back.delay_steps == 1
