"""rotorpy as a plant: the frame and sign map against model (1)-(3), its thrust range, the plant
protocol (delay, noise, seed, pickling), the plant selection and ``--plant rotorpy``.

rotorpy integrates at 500 Hz in Python: each test simulates at most 0.3 s; tests that do not need
the inner loop's accuracy run it at 100 Hz."""
import math
import pickle
import sys

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from thrust_nmpc.cli import main as nmpc_main
from thrust_nmpc.errors import ParameterError
from thrust_nmpc.io import load_scenario, load_vehicle, scenario_path
from thrust_nmpc.model.dynamics import acceleration
from thrust_nmpc.simulation.closed_loop import run_closed_loop
from thrust_nmpc.simulation.plant import Plant, PlantSettings, SimulatedPlant, make_plant, plant_of_kind
from thrust_nmpc.simulation.rotorpy_plant import (RotorpyPlant, command_quaternion, crazyflie_params,
                                                  euler_angles, hover_rotor_speed, rotor_thrust, thrust_range)

ROTORPY = PlantSettings(kind="rotorpy")


def _plant(vehicle, rate=500.0, **kw):
    return RotorpyPlant(vehicle, PlantSettings(kind="rotorpy", **kw), inner_rate_hz=rate, integrator="RK23")


# ---------------------------------------------------------------- the frame map, exactly
@settings(max_examples=60, deadline=None)
@given(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2), st.floats(-math.pi, math.pi), st.floats(1.0, 19.0))
def test_thrust_direction_of_the_command_quaternion_is_model_3(phi, theta, psi, T):
    """rotorpy's thrust direction R(q) e_z times T, minus g e_z, is a_ψ(u) of (3) for the quaternion
    the plant sends; and the Euler angles read back from it are (φ, θ, ψ)."""
    q = command_quaternion(phi, theta, psi)
    a_rotorpy = T * Rotation.from_quat(q).apply([0.0, 0.0, 1.0]) - [0.0, 0.0, 9.81]
    np.testing.assert_allclose(a_rotorpy, acceleration(T, phi, theta, psi, 9.81), atol=1e-12)
    back = euler_angles(q)
    np.testing.assert_allclose(back[:2], (phi, theta), atol=1e-9)
    assert abs(math.remainder(back[2] - psi, 2 * math.pi)) < 1e-9


def test_thrust_range_of_rotorpy_crazyflie_and_its_vehicle_file():
    p = crazyflie_params()
    T_min, T_max = thrust_range(p)
    assert T_min == 0.0                                     # rotor_speed_min = 0: (4)'s T >= 0 holds
    assert T_max == pytest.approx(4 * 2.3e-8 * 2500**2 / 0.03)
    veh = load_vehicle("rotorpy-crazyflie")
    assert veh.T_limit == pytest.approx(T_max, abs=1e-4) and veh.T_limit < 2 * veh.g
    assert rotor_thrust(np.full(4, hover_rotor_speed(p)), p) == pytest.approx(9.81)


# ---------------------------------------------------------------- open loop: signs of model (1)
def test_hover_thrust_holds_altitude(vehicle):
    pl = _plant(vehicle)
    pl.reset(np.zeros(6))
    for k in range(2):
        pl.advance(k, vehicle.u_e)
    np.testing.assert_allclose(pl.state, 0.0, atol=1e-9)
    assert pl.attitude()["T"] == pytest.approx(vehicle.g)


@pytest.mark.parametrize("psi, u_att", [(0.0, (1, 0)), (0.0, (0, 1)), (math.pi / 2, (0, 1)), (math.pi / 2, (1, 0))],
                         ids=["roll-psi0", "pitch-psi0", "pitch-psi90", "roll-psi90"])
def test_small_attitude_moves_the_vehicle_as_model_1_says(vehicle, psi, u_att):
    """A 3° roll or pitch (with its tilt-compensated thrust) for 0.2 s: rotorpy moves the way model
    (1) does — same direction of the horizontal displacement (a_y = −T sin φ at ψ = 0, a_x = T sin θ,
    at ψ = π/2 pitch moves +y and roll +x) — within the inner loop's lag of the size of a first-order
    lag of 0.15 s (the package's simulated plant)."""
    e = math.radians(3.0)
    u = np.array([vehicle.g / math.cos(e), e * u_att[0], e * u_att[1]])
    rp = _plant(vehicle, yaw0=psi)
    sim = SimulatedPlant(vehicle, PlantSettings(yaw0=psi, tau_roll=0.15, tau_pitch=0.15), steps=3)
    rp.reset(np.zeros(6))
    sim.reset(np.zeros(6))
    for k in range(2):
        rp.advance(k, u)
        sim.advance(k, u)
    d_rp, d_sim = rp.state[:2], sim.state[:2]
    ideal = np.array(acceleration(u[0], u[1], u[2], psi, vehicle.g)[:2])
    assert d_rp @ ideal / (np.linalg.norm(d_rp) * np.linalg.norm(ideal)) > 0.999
    assert 0.5 < np.linalg.norm(d_rp) / np.linalg.norm(d_sim) < 1.5
    assert abs(rp.measure(2)[1] - psi) < 1e-3                  # the measured yaw is the held yaw


# ---------------------------------------------------------------- the plant protocol
def test_delay_queue_and_thrust_gain(vehicle):
    pl = _plant(vehicle, rate=100.0, delay_steps=1, gain_thrust=0.97)
    pl.reset(np.zeros(6))
    u1, u2 = np.array([10.0, 0.01, 0.0]), np.array([9.5, 0.0, 0.01])
    np.testing.assert_allclose(pl.advance(0, u1), vehicle.u_e)      # hover until the first input arrives
    np.testing.assert_allclose(pl.advance(1, u2), u1)
    assert pl.control(u1)["cmd_thrust"] == pytest.approx(0.03 * 0.97 * 10.0)
    cols = pl.log_columns(1)
    assert cols["delay_steps"] == 1 and set(cols) >= {"phi_true", "theta_true", "yaw_true", "T_true"}


def test_constant_disturbance_accelerates_the_hovering_vehicle(vehicle):
    """A constant world-frame acceleration d (a steady wind): at hover for 0.5 s without rotor drag
    the vehicle moves by d t²/2 and gains d t exactly; rotor drag (rotorpy's default) takes some of
    the velocity (about 6 % here), never adds to it."""
    for aero in (False, True):
        pl = RotorpyPlant(vehicle, PlantSettings(kind="rotorpy", disturbance=(0.0, 0.3, 0.0)), inner_rate_hz=100.0,
                          integrator="RK23", aero=aero)
        pl.reset(np.zeros(6))
        for k in range(5):
            pl.advance(k, vehicle.u_e)
        x = pl.state
        if not aero:
            assert x[4] == pytest.approx(0.15, rel=1e-6) and x[1] == pytest.approx(0.0375, rel=1e-6)
        else:
            assert 0.85 * 0.15 < x[4] < 0.15 and 0.85 * 0.0375 < x[1] < 0.0375
        assert abs(x[0]) < 1e-6 and abs(x[2]) < 1e-3


def test_noise_is_seeded_and_restarts_on_reset(vehicle):
    a = _plant(vehicle, rate=100.0, noise_std=(0.01, 0.1, 0.01), seed=3)
    b = _plant(vehicle, rate=100.0, noise_std=(0.01, 0.1, 0.01), seed=3)
    a.reset(np.zeros(6))
    b.reset(np.zeros(6))
    ma = [a.measure(k) for k in range(3)]
    mb = [b.measure(k) for k in range(3)]
    for (xa, pa), (xb, pb) in zip(ma, mb):
        np.testing.assert_array_equal(xa, xb)
        assert pa == pb
    assert np.std([m[0][0] for m in ma]) > 0
    a.reset(np.zeros(6))
    np.testing.assert_array_equal(a.measure(0)[0], ma[0][0])


def test_plant_is_picklable_mid_run(vehicle):
    pl = _plant(vehicle, rate=100.0)
    pl.reset([0.0, 0.1, -0.1, 0.0, 0.0, 0.0])
    pl.advance(0, [10.5, 0.02, -0.01])
    clone = pickle.loads(pickle.dumps(pl))
    u = [9.0, -0.01, 0.02]
    pl.advance(1, u)
    clone.advance(1, u)
    np.testing.assert_array_equal(pl.state, clone.state)


def test_settings_rotorpy_does_not_simulate_are_errors(vehicle):
    with pytest.raises(ParameterError, match="tau_roll=0.1 is not simulated by rotorpy"):
        RotorpyPlant(vehicle, PlantSettings(kind="rotorpy", tau_roll=0.1))
    with pytest.raises(ParameterError, match="yaw_model"):
        RotorpyPlant(vehicle, PlantSettings(kind="rotorpy", yaw_model="sinusoid"))
    with pytest.raises(ParameterError, match="whole number of inner steps"):
        RotorpyPlant(vehicle, ROTORPY, inner_rate_hz=333.0)
    with pytest.raises(ParameterError, match="kind"):
        RotorpyPlant(vehicle, PlantSettings())
    with pytest.raises(ParameterError, match="kind='nope' is not one of"):
        PlantSettings(kind="nope")


# ---------------------------------------------------------------- plant selection
def test_plant_of_kind_keeps_conditions_and_drops_emulation():
    sc = load_scenario(scenario_path("experiment-u-nmpc"))[0]
    r = plant_of_kind(sc.plant, "rotorpy")
    assert r.kind == "rotorpy" and r.delay_steps == 1 and r.noise_std == sc.plant.noise_std and r.seed == 1
    assert r.taus == (0, 0) and r.gain_thrust == 1 and r.yaw_model == "constant"
    assert plant_of_kind(r, "rotorpy") is r
    assert plant_of_kind(sc.plant, "model") is None
    assert plant_of_kind(None, "simulated") == PlantSettings()
    assert plant_of_kind(None, "rotorpy", psi=0.3) == PlantSettings(kind="rotorpy", yaw0=0.3)
    assert plant_of_kind(r, "simulated").kind == "simulated"
    plant = make_plant(PlantSettings(kind="rotorpy"), load_vehicle("crazyflie2"), 0.0, 5)
    assert isinstance(plant, RotorpyPlant) and isinstance(plant, Plant)


def test_scenario_file_selects_rotorpy_and_closed_loop_logs_attitude(tmp_path):
    f = tmp_path / "rp.toml"
    f.write_text('controller = "local"\nx0 = [0.0, 0.15, -0.1, 0.0, 0.0, 0.0]\nsteps = 2\n'
                 '[design]\nbase = "table_iv_u_nmpc.toml"\nN = 10\n[plant]\nkind = "rotorpy"\ndelay_steps = 1\n')
    sc = load_scenario(f)[0]
    assert sc.plant.kind == "rotorpy"
    res = run_closed_loop(pickle.loads(pickle.dumps(sc)))
    assert res.completed and len(res.log) == 3
    L = res.log
    np.testing.assert_allclose(L[["T", "phi", "theta"]].iloc[0], [9.81, 0, 0])   # hover while the delay fills
    np.testing.assert_allclose(L[["T", "phi", "theta"]].iloc[1], L[["T_computed", "phi_computed", "theta_computed"]].iloc[0])
    assert np.isfinite(L[["phi_true", "theta_true", "T_true", "yaw_true"]].to_numpy()).all()
    assert L["y"].iloc[-1] < 0.15 and L["phi"].iloc[1] > 0    # u_loc (22) rolls towards the origin (−y)


def test_cli_plant_rotorpy_and_missing_rotorpy(tmp_path, capsys, monkeypatch):
    rc = nmpc_main(["run", "4", "--plant", "rotorpy", "--steps", "1", "--quiet", "--out", str(tmp_path)])
    assert rc == 0
    log = pd.read_csv(tmp_path / "scenario4.csv")
    assert "phi_true" in log.columns and log["delay_steps"].iloc[0] == 0
    monkeypatch.setitem(sys.modules, "rotorpy.vehicles.multirotor", None)      # rotorpy not importable
    rc = nmpc_main(["run", "experiment", "--plant", "rotorpy", "--out", str(tmp_path / "x"), "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "needs the optional package rotorpy" in err and "pip install 'thrust_nmpc[rotorpy]'" in err


# ---------------------------------------------------------------- the fast integration (module doc)
@pytest.mark.parametrize("name", ["crazyflie", "crazyfliebrushless"])
def test_rigid_body_on_scalars_is_rotorpys_equations_and_controller(name):
    """RigidBody's derivative and rotor-speed command equal rotorpy's ``_s_dot_fn`` and
    ``get_cmd_motor_speeds`` (clipped) on random states, with and without rotor drag."""
    from rotorpy.vehicles.multirotor import Multirotor
    from thrust_nmpc.simulation.rotorpy_plant import RigidBody, vehicle_params
    rng = np.random.default_rng(5)
    for aero in (True, False):
        m = Multirotor(vehicle_params(name), control_abstraction="cmd_ctatt", aero=aero)
        body = RigidBody(m)
        for i in range(30):
            s = np.r_[rng.normal(0, 1, 3), rng.normal(0, 2, 3), 1.1 * rng.normal(0, 1, 4), rng.normal(0, 5, 3),
                      rng.normal(0, 1, 3), rng.uniform(500, 2500, 4)]
            cmd = rng.uniform(0, 2500, 4)
            ref = m._s_dot_fn(0.0, s, cmd)
            np.testing.assert_allclose(body.derivative(s, cmd), ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
            q, thrust = Rotation.random(random_state=i).as_quat(), float(rng.uniform(0, 0.6))
            want = np.clip(m.get_cmd_motor_speeds(Multirotor._unpack_state(s), {"cmd_thrust": thrust, "cmd_q": q}),
                           m.rotor_speed_min, m.rotor_speed_max)
            np.testing.assert_allclose(body.command(s, thrust, Rotation.from_quat(q).as_matrix().tolist()), want,
                                       rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("name", ["crazyflie", "crazyfliebrushless"])
def test_fast_integration_agrees_with_rotorpys_own_step(vehicle, name):
    """0.4 s of varied commands (and a wind): the default RK4 path and rotorpy's ``step`` (RK45)
    agree to 1e-6 m, 1e-5 m/s and 1e-6 rad (benchmarks/bench_rotorpy.py: 8 s, against a tight
    DOP853 reference)."""
    rng = np.random.default_rng(2)
    U = np.c_[rng.uniform(8, 12, 4), rng.uniform(-0.17, 0.17, 4), rng.uniform(-0.17, 0.17, 4)]
    out = {}
    for integ in ("rk4", "RK45"):
        pl = RotorpyPlant(vehicle, PlantSettings(kind="rotorpy", rotorpy_vehicle=name, disturbance=(0.0, 0.3, 0.0)),
                          integrator=integ)
        pl.reset([0.0, 0.15, -0.1, 0.0, 0.0, 0.0])
        for k, u in enumerate(U):
            pl.advance(k, u)
        a = pl.attitude()
        out[integ] = np.r_[pl.state, a["phi"], a["theta"]]
    d = np.abs(out["rk4"] - out["RK45"])
    assert d[:3].max() < 1e-6 and d[3:6].max() < 1e-5 and d[6:].max() < 1e-6


# ---------------------------------------------------------------- rotorpy variants, measured attitude
def test_quad_params_overrides_and_the_brushless_vehicle(vehicle):
    from thrust_nmpc.simulation.rotorpy_plant import attitude_loop_stable, rotorpy_parameters
    pl = _plant(vehicle, rate=100.0, rotorpy_params={"kp_att": 155.0, "kd_att": 28.5, "tau_m": 0.144})
    assert (pl.params["kp_att"], pl.params["kd_att"], pl.params["tau_m"]) == (155.0, 28.5, 0.144)
    assert pl.multirotor.kp_att == 155.0 and pl.multirotor.tau_m == 0.144
    b = _plant(vehicle, rate=100.0, rotorpy_vehicle="crazyfliebrushless")
    assert b.params["mass"] == 0.044 and b.T_range[1] > 2 * vehicle.g
    assert not attitude_loop_stable(rotorpy_parameters("crazyflie", {"kp_att": 620.0, "kd_att": 28.5}))
    with pytest.raises(ParameterError, match="'kp' is not a numeric parameter.*allowed: .*kp_att"):
        rotorpy_parameters("crazyflie", {"kp": 1.0})
    with pytest.raises(ParameterError, match="rotorpy_params.tau_m=0.0 must be a number > 0"):
        rotorpy_parameters("crazyflie", {"tau_m": 0.0})
    f_settings = PlantSettings.from_table({"kind": "rotorpy", "rotorpy_vehicle": "crazyfliebrushless",
                                           "rotorpy_params": {"kd_att": 300.0}})
    assert f_settings.rotorpy_params == (("kd_att", 300.0),)


def test_measured_attitude_is_rotorpys_with_its_own_noise(vehicle):
    pl = _plant(vehicle, rate=100.0, measure_attitude=True, measure_thrust=True, attitude_noise_std=0.0,
                noise_std=(0.001, 0.01, 0.0))
    pl.reset(np.zeros(6))
    pl.advance(0, [10.0, 0.1, -0.05])
    x, psi = pl.measure(1)
    a = pl.attitude()
    assert x.shape == (9,)
    np.testing.assert_allclose(x[6:], [a["phi"], a["theta"], a["T"]], atol=1e-15)
    assert 0.02 < a["phi"] < 0.1 and -0.05 < a["theta"] < -0.01      # on its way to the set-point
