"""The firmware-style Crazyflie (thrust_nmpc/simulation/firmware_plant.py): the firmware's PID
update, its mixing signs against model (1), its attitude step response, the plant protocol
(delay, noise, measured attitude, pickling) and its settings."""
import math
import pickle

import numpy as np
import pytest

from thrust_nmpc.analysis.identification import step_times
from thrust_nmpc.errors import ParameterError
from thrust_nmpc.model.dynamics import acceleration
from thrust_nmpc.simulation.firmware_plant import FIRMWARE_DEFAULTS, FirmwarePlant, _PID, firmware_parameters
from thrust_nmpc.simulation.plant import PlantSettings, make_plant, plant_of_kind


def _plant(vehicle, **kw):
    return FirmwarePlant(vehicle, PlantSettings(kind="firmware", **kw))


def test_pid_update_is_the_firmwares():
    """P on the error, D on the measurement (no kick from a set-point step), I clamped at iLimit."""
    pid = _PID(kp=2.0, ki=10.0, kd=0.5, ilimit=0.01, dt=0.002)
    pid.reset(0.0)
    out = pid.update(1.0, 0.0)                     # a set-point step: no derivative kick
    assert out == pytest.approx(2.0 + 10.0 * 0.002)
    out = pid.update(1.0, 0.1)                     # measurement moves 0.1: D = −0.5 · 0.1 / 0.002
    assert out == pytest.approx(2.0 * 0.9 - 25.0 + 10.0 * min(0.002 + 0.9 * 0.002, 0.01))
    for _ in range(100):
        pid.update(1.0, 0.1)
    assert pid.integ == pytest.approx(0.01)        # clamped


def test_hover_and_attitude_step_response(vehicle):
    """Hover holds; a 5° roll / −4° pitch step: 63 % in 0.13 s, 95 % in 0.33 s, a 5 % overshoot
    the attitude integrator takes back over a second (measured: the module doc's numbers)."""
    pl = _plant(vehicle)
    pl.reset(np.zeros(6))
    for k in range(3):
        pl.advance(k, vehicle.u_e)
    np.testing.assert_allclose(pl.state, 0.0, atol=1e-12)
    assert pl.attitude()["T"] == pytest.approx(vehicle.g)
    pl.reset(np.zeros(6))
    u = np.array([vehicle.g, math.radians(5), math.radians(-4)])
    t, phi, theta = [], [], []
    for i in range(100):
        a = pl.attitude()
        t.append(0.01 * i), phi.append(a["phi"]), theta.append(a["theta"])
        pl.hold(vehicle.u_e if i < 5 else u, 5)
    cmd = (np.arange(100) >= 5).astype(float)
    r = step_times(t, cmd * math.radians(5), phi)
    p = step_times(t, cmd * math.radians(-4), theta)
    assert 0.12 < r["t63_s"] < 0.14 and 0.3 < r["t95_s"] < 0.36 and 1.02 < max(phi) / math.radians(5) < 1.1
    assert p["t63_s"] == pytest.approx(r["t63_s"], abs=0.005)


@pytest.mark.parametrize("psi, u_att", [(0.0, (1, 0)), (0.0, (0, 1)), (math.pi / 2, (0, 1))])
def test_attitude_commands_move_the_vehicle_as_model_1_says(vehicle, psi, u_att):
    e = math.radians(3.0)
    u = np.array([vehicle.g / math.cos(e), e * u_att[0], e * u_att[1]])
    pl = _plant(vehicle, yaw0=psi)
    pl.reset(np.zeros(6))
    for k in range(3):
        pl.advance(k, u)
    d = pl.state[:2]
    ideal = np.array(acceleration(u[0], u[1], u[2], psi, vehicle.g)[:2])
    assert d @ ideal / (np.linalg.norm(d) * np.linalg.norm(ideal)) > 0.99
    assert abs(pl.measure(3)[1] - psi) < 2e-3 and abs(pl.state[2]) < 2e-3


def test_protocol_delay_noise_attitude_and_pickling(vehicle):
    pl = _plant(vehicle, delay_steps=1, measure_attitude=True, noise_std=(0.001, 0.01, 0.0), seed=2, gain_thrust=0.97)
    pl.reset(np.zeros(6))
    u1 = np.array([10.0, 0.05, 0.0])
    np.testing.assert_allclose(pl.advance(0, u1), vehicle.u_e)
    np.testing.assert_allclose(pl.advance(1, vehicle.u_e), u1)
    x, _ = pl.measure(2)
    a = pl.attitude()
    assert x.shape == (8,) and x[6:] == pytest.approx([a["phi"], a["theta"]]) and a["phi"] > 0.01
    assert pl.log_columns(1)["delay_steps"] == 1
    clone = pickle.loads(pickle.dumps(pl))
    pl.advance(2, u1)
    clone.advance(2, u1)
    np.testing.assert_array_equal(pl.state, clone.state)
    assert isinstance(make_plant(PlantSettings(kind="firmware"), vehicle, 0.0, 3), FirmwarePlant)
    assert plant_of_kind(PlantSettings(tau_roll=0.1, delay_steps=1), "firmware") == PlantSettings(kind="firmware",
                                                                                                 delay_steps=1)


def test_settings_errors(vehicle):
    with pytest.raises(ParameterError, match="tau_roll=0.1 is not simulated by the firmware-style plant"):
        _plant(vehicle, tau_roll=0.1)
    with pytest.raises(ParameterError, match="'kp' is not a parameter.*allowed: rate_hz"):
        firmware_parameters({"kp": 1.0})
    with pytest.raises(ParameterError, match="need kind = 'firmware'"):
        PlantSettings(firmware_params={"tau_m": 0.1})
    assert firmware_parameters({"roll_kp": 3.0})["roll_kp"] == 3.0 and FIRMWARE_DEFAULTS["roll_kp"] == 6.0
    with pytest.raises(ParameterError, match="firmware_params.tau_m=0.0 must be a number > 0"):
        firmware_parameters({"tau_m": 0.0})
