"""rotorpy (S. Folk et al., PyPI ``rotorpy``) as a plant behind the plant protocol (:mod:`.plant`).

rotorpy's :class:`rotorpy.vehicles.multirotor.Multirotor` is a rigid-body multirotor with first-
order motor dynamics (rotor speed ω, ω̇ = (ω_c − ω)/τ_m, rotor thrust k_η ω²), rotor drag
(``aero``) and its own low-level controllers.  This plant drives it through the control abstraction
``cmd_ctatt`` — a collective thrust [N] and an attitude quaternion, the interface the paper's
Crazyflie takes (Section VII: "the thrust and the three angles") — and calls its ``step`` at
``inner_rate_hz`` (500 Hz, the Crazyflie's inner loop) so that rotorpy's attitude controller
(a PD on the SO(3) attitude error with gains ``kp_att``, ``kd_att``) runs at the vehicle's rate;
the NMPC command is held over each sampling period Δt of the vehicle file.

**Frames and signs** (read from rotorpy's source, checked open-loop in ``tests/test_rotorpy.py``).
rotorpy's world frame has z up (its weight is [0, 0, −m g]), its state ``q`` is the body-to-world
rotation as a scalar-last quaternion [i, j, k, w] (``scipy.spatial.transform.Rotation``), and its
rotors push along the body z axis: the acceleration without drag is v̇ = R(q) e_z f/m − g e_z.
Model (3)'s acceleration a_ψ(u) = T R_z(ψ) R_y(θ) R_x(φ) e_z − g e_z is the same with
R(q) = R_z(ψ) R_y(θ) R_x(φ), i.e. intrinsic Z-Y-X Euler angles (yaw ψ, pitch θ, roll φ).  Hence,
with no sign flip:

* state x = [x, y, z, v_x, v_y, v_z] = rotorpy's (``x``, ``v``), world frame, z up;
* command u = [T, φ, θ]:  ``cmd_thrust = m · thrust_gain · T`` [N] and
  ``cmd_q = Rotation.from_euler("ZYX", [ψ_c, θ, φ]).as_quat()`` with ψ_c = ``yaw0`` (the NMPC does
  not command yaw; the vehicle holds it, as the Crazyflie does);
* measured yaw ψ = the first of ``Rotation.from_quat(q).as_euler("ZYX")`` (roll φ the third,
  pitch θ the second), the yaw the controller's model (1) is evaluated at.

So at ψ = 0 a positive roll accelerates towards −y (a_y = −T sin φ), a positive pitch towards +x
(a_x = T cos φ sin θ); at ψ = π/2 a positive pitch accelerates towards +y; T = g at level attitude
holds the altitude.

**Thrust range.**  The rotor speeds are clipped to [``rotor_speed_min``, ``rotor_speed_max``], so
the normalised thrust lies in [n k_η ω_min²/m, n k_η ω_max²/m] (:func:`thrust_range`).  For
rotorpy's Crazyflie (``crazyflie_params``: ω_min = 0, ω_max = 2500 rad/s, k_η = 2.3e-8 N s²,
m = 0.03 kg) that is [0, 19.17] m/s² = [0, 1.954 g]: the lower bound of (4), T >= 0, holds as it is
and the upper bound is ``T_limit = 19.1667`` (vehicle file ``rotorpy-crazyflie``), slightly below
the paper's 2 g.  At full collective thrust no rotor is left for attitude moments; the plant warns
when the controller's ``T_limit`` exceeds the rotors' range.

**Settings** (:class:`~thrust_nmpc.simulation.plant.PlantSettings` with ``kind = "rotorpy"``): the
plant honours ``delay_steps`` (the input computed from x_k is applied from k + delay_steps; before
the first one arrives the vehicle hovers at u_e), ``thrust_gain`` (applied / commanded collective
thrust: a thrust-coefficient error), ``disturbance`` (a constant world-frame acceleration [m/s²], e.g. a
steady wind: after each of rotorpy's inner steps of length h the plant adds its exact contribution
x += d h²/2, v += d h — an operator split whose only error is rotor drag evaluated at the velocity
before the kick, O(h) with h = 2 ms), ``yaw0`` (commanded yaw, and the initial yaw), ``noise_std``
(seeded Gaussian noise on the measured position, velocity and yaw) and ``seed``.  The fields that
emulate a vehicle (``attitude_tau``, the yaw models, ...) are errors when not at their defaults:
rotorpy simulates the vehicle itself.  rotorpy-specific options are constructor arguments:
``params`` (a rotorpy parameter dictionary; default its Crazyflie), ``inner_rate_hz``, ``aero``
(rotor drag; rotorpy's default True) and ``integrator`` (``solve_ivp`` method of each inner step).

The plant is picklable (a closed loop ships to a worker) and deterministic given its seed: every
:meth:`RotorpyPlant.reset` restarts the noise sequence.  rotorpy's optional motor noise
(``motor_noise_std``, zero for its Crazyflie) draws from numpy's global generator and is not seeded
here.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import math

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from ..errors import ParameterError, SimulationError
from ..model.vehicle import Vehicle
from .measurement import measurement_noise

log = logging.getLogger(__name__)

INSTALL_HINT = "pip install 'thrust_nmpc[rotorpy]' (or: pip install rotorpy)"
ROTORPY_G = 9.81        # rotorpy's gravity (Multirotor.g), fixed in its source
HONOURED = ("kind", "delay_steps", "thrust_gain", "disturbance", "yaw0", "noise_std", "seed")
LOG_COLUMNS = ("T_cmd", "phi_cmd", "theta_cmd", "T_meas", "phi_meas", "theta_meas", "psi_meas")


def require_rotorpy():
    """rotorpy's ``Multirotor`` class; a ParameterError saying how to install rotorpy when it is missing."""
    try:
        from rotorpy.vehicles.multirotor import Multirotor
    except ImportError as exc:
        raise ParameterError(f"plant kind 'rotorpy' needs the optional package rotorpy, which cannot be "
                             f"imported ({exc}); install it with {INSTALL_HINT}") from None
    return Multirotor


def crazyflie_params() -> dict:
    """A copy of rotorpy's Crazyflie 2.0 parameters (``rotorpy.vehicles.crazyflie_params``)."""
    require_rotorpy()
    from rotorpy.vehicles.crazyflie_params import quad_params
    return copy.deepcopy(quad_params)


# ---------------------------------------------------------------- the frame map (module doc)
def command_quaternion(phi: float, theta: float, psi: float) -> np.ndarray:
    """rotorpy's ``cmd_q`` (scalar-last) of roll φ, pitch θ, yaw ψ: R = R_z(ψ) R_y(θ) R_x(φ), model (3)."""
    return Rotation.from_euler("ZYX", [psi, theta, phi]).as_quat()


def euler_angles(q) -> tuple[float, float, float]:
    """(φ, θ, ψ) of rotorpy's attitude quaternion ``q`` [i, j, k, w] (intrinsic Z-Y-X)."""
    psi, theta, phi = Rotation.from_quat(np.asarray(q, float)).as_euler("ZYX")
    return float(phi), float(theta), float(psi)


def rotor_thrust(rotor_speeds, params: dict) -> float:
    """Collective rotor thrust per mass [m/s²] of the rotor speeds: Σ k_η ω_i² / m (rotorpy's
    rotor model; the rotor-drag force of ``aero`` is not included)."""
    w = np.asarray(rotor_speeds, float)
    return float(params["k_eta"] * np.sum(w**2) / params["mass"])


def thrust_range(params: dict) -> tuple[float, float]:
    """(T_min, T_max) [m/s²]: the normalised collective thrust the clipped rotor speeds allow."""
    n, k, m = params["num_rotors"], params["k_eta"], params["mass"]
    return (n * k * params["rotor_speed_min"] ** 2 / m, n * k * params["rotor_speed_max"] ** 2 / m)


def hover_rotor_speed(params: dict, g: float = ROTORPY_G) -> float:
    """Rotor speed [rad/s] at which the rotors carry the weight."""
    return math.sqrt(params["mass"] * g / (params["num_rotors"] * params["k_eta"]))


def attitude_transfer_function(params: dict) -> tuple[np.ndarray, np.ndarray]:
    """(numerator, denominator) in s of rotorpy's roll (and pitch) loop under ``cmd_ctatt``,
    linearised at hover: the commanded moment I(−k_p (φ − φ_c) − k_d φ̇) acts through the motor lag
    τ_m (thrust k_η ω², ω first order), so I φ̈ (τ_m s + 1) = I(−k_p (φ − φ_c) − k_d φ̇), i.e.

        φ / φ_c = k_p / (τ_m s³ + s² + k_d s + k_p).

    The thrust follows its command as 1 / (τ_m s + 1) (linearised ω² about hover)."""
    kp, kd, tm = float(params["kp_att"]), float(params["kd_att"]), float(params["tau_m"])
    return np.array([kp]), np.array([tm, 1.0, kd, kp])


def _default_of(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def _check_settings(settings) -> None:
    if not dataclasses.is_dataclass(settings) or not hasattr(settings, "kind"):
        raise ParameterError(f"settings={settings!r} must be PlantSettings (thrust_nmpc.simulation.plant)")
    if settings.kind != "rotorpy":
        raise ParameterError(f"settings.kind={settings.kind!r}: RotorpyPlant needs PlantSettings(kind='rotorpy', ...)")
    for f in dataclasses.fields(settings):
        default = _default_of(f)
        value = getattr(settings, f.name)
        if f.name in HONOURED or default is dataclasses.MISSING:
            continue
        if not np.array_equal(np.asarray(value, dtype=object), np.asarray(default, dtype=object)):
            raise ParameterError(
                f"plant kind 'rotorpy': {f.name}={value!r} is not simulated by rotorpy (it has its own attitude "
                f"loop, motors and yaw hold); leave it at its default {default!r}; rotorpy honours {HONOURED[1:]}")


class RotorpyPlant:
    """rotorpy's multirotor under ``cmd_ctatt`` at ``inner_rate_hz``, following the plant protocol
    (module doc: frames, signs, settings)."""

    detailed_log = True

    def __init__(self, vehicle: Vehicle, settings, *, params: dict | None = None, inner_rate_hz: float = 500.0,
                 aero: bool = True, integrator: str = "RK45"):
        if not isinstance(vehicle, Vehicle):
            raise ParameterError(f"vehicle={vehicle!r} must be a Vehicle")
        _check_settings(settings)
        Multirotor = require_rotorpy()
        if not (isinstance(inner_rate_hz, (int, float)) and math.isfinite(inner_rate_hz) and inner_rate_hz > 0):
            raise ParameterError(f"inner_rate_hz={inner_rate_hz!r} must be a positive number")
        n = round(vehicle.dt * inner_rate_hz)
        if n < 1 or abs(n - vehicle.dt * inner_rate_hz) > 1e-6 * n:
            raise ParameterError(f"inner_rate_hz={inner_rate_hz}: Δt = {vehicle.dt} s must be a whole number of "
                                 f"inner steps (Δt·rate = {vehicle.dt * inner_rate_hz:g})")
        self.vehicle, self.s = vehicle, settings
        self.params = crazyflie_params() if params is None else copy.deepcopy(dict(params))
        self.inner_steps, self.inner_dt = int(n), vehicle.dt / n
        self.mass = float(self.params["mass"])
        self.T_range = thrust_range(self.params)
        self.w_hover = hover_rotor_speed(self.params)
        self.multirotor = Multirotor(self.params, initial_state=self._rotorpy_state(np.zeros(6)),
                                     control_abstraction="cmd_ctatt", aero=bool(aero),
                                     integrator_kwargs={"method": integrator})
        if vehicle.T_limit > self.T_range[1] * (1 + 1e-9):
            log.warning("rotorpy plant: the controller's T_limit = %.4g m/s² exceeds the rotors' %.4g m/s² "
                        "(vehicle file rotorpy-crazyflie has the rotors' range)", vehicle.T_limit, self.T_range[1])
        if self.T_range[0] > 0:
            log.warning("rotorpy plant: the rotors cannot give less than T = %.4g m/s² (rotor_speed_min > 0); "
                        "the input set (4) assumes T >= 0", self.T_range[0])
        if abs(vehicle.g - ROTORPY_G) > 1e-9:
            log.warning("rotorpy plant: rotorpy's g = %g differs from the vehicle file's g = %g", ROTORPY_G, vehicle.g)
        self.reset(np.zeros(6))

    # ---------------------------------------------------------------- rotorpy's state
    def _rotorpy_state(self, x) -> dict:
        x = np.asarray(x, float)
        return {"x": x[:3].copy(), "v": x[3:].copy(), "q": command_quaternion(0.0, 0.0, self.s.yaw0),
                "w": np.zeros(3), "wind": np.zeros(3), "rotor_speeds": np.full(self.params["num_rotors"], self.w_hover)}

    @property
    def state(self) -> np.ndarray:
        """The true translational state [x, y, z, v_x, v_y, v_z] now."""
        return np.r_[self.rp["x"], self.rp["v"]]

    def attitude(self) -> dict:
        """The vehicle's true attitude (φ, θ, ψ) [rad] and rotor thrust per mass [m/s²] now."""
        phi, theta, psi = euler_angles(self.rp["q"])
        return {"phi": phi, "theta": theta, "psi": psi, "T": rotor_thrust(self.rp["rotor_speeds"], self.params)}

    # ---------------------------------------------------------------- the plant protocol
    def reset(self, x0) -> None:
        x0 = np.asarray(x0, float)
        if x0.shape != (6,) or not np.all(np.isfinite(x0)):
            raise ParameterError(f"x0={x0!r} must be 6 finite numbers")
        self.rp = self._rotorpy_state(x0)
        self.pending = [self.vehicle.u_e.copy() for _ in range(self.s.delay_steps)]
        self.rng_noise = np.random.default_rng([self.s.seed, 2])
        self._snapshot: tuple[int, dict] | None = None

    def measure(self, k: int) -> tuple[np.ndarray, float]:
        """Measured state and yaw at sample k (seeded noise on the true ones)."""
        noise, yaw_noise = measurement_noise(self.rng_noise, self.s.noise_std)
        return self.state + noise, self.attitude()["psi"] + yaw_noise

    def advance(self, k: int, u_command) -> np.ndarray:
        """Queue ``u_command`` (computed at k), send the command due at k to rotorpy over
        [kΔt, (k+1)Δt) (``inner_steps`` calls of its ``step``) and return it."""
        u_command = np.asarray(u_command, float)
        if u_command.shape != (3,) or not np.all(np.isfinite(u_command)):
            raise SimulationError(f"rotorpy plant at k={k}: command {u_command!r} must be 3 finite numbers")
        self._snapshot = (k, self.attitude())
        self.pending.append(u_command.copy())
        u = self.pending.pop(0)
        self.hold(u, self.inner_steps, k=k)
        return u.copy()

    def log_columns(self, k: int) -> dict:
        """Extra log columns at step k: the true attitude and rotor thrust at t = kΔt (before the
        step's command acts) and the delay."""
        att = self._snapshot[1] if self._snapshot is not None and self._snapshot[0] == k else self.attitude()
        return {"yaw_true": att["psi"], "phi_true": att["phi"], "theta_true": att["theta"], "T_true": att["T"],
                "delay_steps": self.s.delay_steps}

    # ---------------------------------------------------------------- the inner loop
    def control(self, u) -> dict:
        """rotorpy's ``cmd_ctatt`` control of the command u = [T, φ, θ] (module doc)."""
        return {"cmd_thrust": self.mass * self.s.thrust_gain * float(u[0]),
                "cmd_q": command_quaternion(float(u[1]), float(u[2]), self.s.yaw0)}

    def hold(self, u, inner_steps: int, k: int | None = None) -> None:
        """Hold the command ``u`` (no latency) for ``inner_steps`` steps of rotorpy's loop."""
        ctrl = self.control(u)
        d = np.asarray(self.s.disturbance, float)
        h = self.inner_dt
        for _ in range(int(inner_steps)):
            self.rp = self.multirotor.step(self.rp, ctrl, h)
            if d.any():                 # the constant acceleration, split off (module doc)
                self.rp["x"] = self.rp["x"] + 0.5 * h * h * d
                self.rp["v"] = self.rp["v"] + h * d
        if not all(np.all(np.isfinite(v)) for v in self.rp.values()):
            raise SimulationError(f"rotorpy plant{'' if k is None else f' at k={k}'}: the state is not finite")


def inner_loop_log(plant: RotorpyPlant, commands, sample_s: float, x0=None) -> pd.DataFrame:
    """Open-loop log of rotorpy's inner loop for identification (:mod:`thrust_nmpc.analysis.identification`).

    ``commands``: array (n, 3) of u = [T, φ, θ], row i held over [t_i, t_i + sample_s) with
    t_i = i·sample_s (no latency; ``sample_s`` a whole number of inner steps).  Returns one row per
    sample: t, the command (``T_cmd``, ``phi_cmd``, ``theta_cmd``), the true attitude and rotor
    thrust at t_i (``T_meas``, ``phi_meas``, ``theta_meas``, ``psi_meas``) and the state x … v_z."""
    cmds = np.asarray(commands, float)
    if cmds.ndim != 2 or cmds.shape[1] != 3 or not np.all(np.isfinite(cmds)):
        raise ParameterError("commands must be a finite array (n, 3) of [T, phi, theta]")
    n_inner = round(sample_s / plant.inner_dt)
    if n_inner < 1 or abs(n_inner * plant.inner_dt - sample_s) > 1e-9:
        raise ParameterError(f"sample_s={sample_s} must be a whole number of inner steps of {plant.inner_dt} s")
    plant.reset(np.zeros(6) if x0 is None else x0)
    rows = []
    for i, u in enumerate(cmds):
        att = plant.attitude()
        rows.append({"t": i * sample_s, "T_cmd": u[0], "phi_cmd": u[1], "theta_cmd": u[2], "T_meas": att["T"],
                     "phi_meas": att["phi"], "theta_meas": att["theta"], "psi_meas": att["psi"],
                     **dict(zip(("x", "y", "z", "vx", "vy", "vz"), plant.state))})
        plant.hold(u, n_inner, k=i)
    return pd.DataFrame(rows)
