"""A firmware-style Crazyflie: the Crazyflie firmware's attitude PID cascade at 500 Hz, its legacy
power distribution and a motor model, on a rigid body — a third simulator family behind the plant
protocol (:mod:`.plant`), ``PlantSettings(kind="firmware")``.

**What the firmware does with a set-point** (read from ``bitcraze/crazyflie-firmware``:
``src/modules/src/controller/controller_pid.c``, ``attitude_pid_controller.c``, ``src/utils/src/pid.c``,
``power_distribution_quadrotor.c``, ``src/platform/interface/platform_defaults_cf2.h``).  The
commander hands the controller roll and pitch set-points [deg] and a thrust command (16 bit).  At
``ATTITUDE_RATE`` = 500 Hz, ``controllerPid`` runs two PID loops per axis (``pidUpdate``: error =
desired − measured, P on the error, D on the *measurement* −(m − m_prev)/dt, I with a clamp
``iLimit``, no output limit by default, no derivative filter by default —
``ATTITUDE_LPF_ENABLE`` and ``ATTITUDE_RATE_LPF_ENABLE`` are false):

* attitude: Euler angle [deg] → desired body rate [deg/s]; roll and pitch k_p = 6, k_i = 3,
  k_d = 0, iLimit 20; yaw k_p = 6, k_i = 1, k_d = 0.35 (the yaw error wrapped to ±180°), iLimit 360;
* rate: gyro [deg/s] → actuator command, saturated to int16; roll and pitch k_p = 250, k_i = 500,
  k_d = 2.5, iLimit 33.3; yaw k_p = 120, k_i = 16.7, iLimit 166.7.

``powerDistributionLegacy`` mixes the 16-bit thrust with half the roll and pitch commands and the
yaw command per motor (m1 = T − r + p + y, m2 = T − r − p − y, m3 = T + r − p + y, m4 = T + r + p − y),
and ``powerDistributionCap`` lowers every motor by the excess when one is above 65535 (idle 0).
The firmware's pitch is the negative of the right-handed rotation about body y (it feeds
``-sensors->gyro.y`` to the pitch-rate loop; cflib negates pitch): this module writes the same
cascade in model (3)'s angles (φ, θ right-handed about body x, y; a positive roll command moves
towards −y), so that the mixing reads m1 = T − r − p + y, m2 = T − r + p − y, m3 = T + r + p + y,
m4 = T + r − p − y with the motors at (+x, −y), (−x, −y), (−x, +y), (+x, +y) (M1 front right,
clockwise seen from above).

**The motor model.**  A motor command c ∈ [0, 65535] asks for the force c/65535 · F_max (the
firmware's battery compensation makes thrust linear in the command; F_max = ``THRUST_MAX`` =
0.1125 N for the legacy propellers); the rotor speed follows its command with the time constant
τ_m and the force is quadratic in the speed (F = F_max (ω/ω_max)²); the yaw moment is
``THRUST2TORQUE`` × F per rotor, by its spin direction.  τ_m = 0.072 s is rotorpy's Crazyflie's
(identified by Eschmann et al. 2024), not a firmware constant.

**The vehicle.**  Mass 0.029 kg, arm 0.046 m (``platform_defaults_cf2.h``), inertia diag(1.657e-5,
1.666e-5, 2.926e-5) kg m² (Förster 2015, the Crazyflie 2.0 identification); a rigid body (quaternion,
body rates, four rotor speeds) with v̇ = R e_z ΣF/m − g e_z + d (no drag).  The NMPC's command
u = [T, φ, θ] is the set-point (T as the 16-bit thrust of m·gain_thrust·T); the yaw set-point is
``yaw0``.  Between controller ticks the motor commands are held and the body is integrated with
classical RK4 (``substeps`` per 2 ms tick, default 2).  Every entry of :data:`FIRMWARE_DEFAULTS`
can be changed with ``firmware_params``.

Of :class:`~thrust_nmpc.simulation.plant.PlantSettings` it honours :data:`HONOURED` (as the rotorpy
plant: the experimental conditions, ``gain_thrust``, ``disturbance``); the fields that emulate a
vehicle are errors.  The log convention is the package's (row k: the outputs at t_k).
"""

from __future__ import annotations

import math

import numpy as np

from .. import checks
from ..errors import ParameterError, SimulationError
from ..model.vehicle import Vehicle
from .measurement import measurement

HONOURED = ("kind", "firmware_params", "delay_steps", "gain_thrust", "disturbance", "yaw0", "noise_std",
            "measure_attitude", "measure_thrust", "attitude_noise_std", "thrust_noise_std", "seed")

#: the firmware's defaults (module doc) and the vehicle's; ``firmware_params`` overrides any of them
FIRMWARE_DEFAULTS = {
    "rate_hz": 500.0, "substeps": 2,
    "roll_kp": 6.0, "roll_ki": 3.0, "roll_kd": 0.0, "roll_ilimit": 20.0,
    "pitch_kp": 6.0, "pitch_ki": 3.0, "pitch_kd": 0.0, "pitch_ilimit": 20.0,
    "yaw_kp": 6.0, "yaw_ki": 1.0, "yaw_kd": 0.35, "yaw_ilimit": 360.0,
    "roll_rate_kp": 250.0, "roll_rate_ki": 500.0, "roll_rate_kd": 2.5, "roll_rate_ilimit": 33.3,
    "pitch_rate_kp": 250.0, "pitch_rate_ki": 500.0, "pitch_rate_kd": 2.5, "pitch_rate_ilimit": 33.3,
    "yaw_rate_kp": 120.0, "yaw_rate_ki": 16.7, "yaw_rate_kd": 0.0, "yaw_rate_ilimit": 166.7,
    "mass": 0.029, "arm_length": 0.046, "Ixx": 1.657e-5, "Iyy": 1.666e-5, "Izz": 2.926e-5,
    "thrust_max": 0.1125, "thrust_to_torque": 0.005964552, "tau_m": 0.072, "g": 9.81,
}
INT16_MAX, UINT16_MAX = 32767, 65535
_POSITIVE = {"rate_hz", "mass", "arm_length", "Ixx", "Iyy", "Izz", "thrust_max", "tau_m", "g"}


def firmware_parameters(overrides=()) -> dict:
    """:data:`FIRMWARE_DEFAULTS` with ``overrides`` (a dict or pairs); unknown keys are errors
    naming the allowed ones."""
    p = dict(FIRMWARE_DEFAULTS)
    for k, v in (overrides.items() if isinstance(overrides, dict) else overrides):
        if k not in FIRMWARE_DEFAULTS:
            raise ParameterError(f"firmware_params: {k!r} is not a parameter of the firmware-style plant; allowed: "
                                 f"{', '.join(FIRMWARE_DEFAULTS)}")
        if k == "substeps":
            p[k] = checks.integer(f"firmware_params.{k}", int(v) if float(v).is_integer() else v, low=1)
        else:
            p[k] = checks.number(f"firmware_params.{k}", v, low=0.0, low_open=k in _POSITIVE)
    return p


class _PID:
    """``pidUpdate`` of the firmware's pid.c (P on the error, D on the measurement, clamped I)."""

    __slots__ = ("kp", "ki", "kd", "ilimit", "dt", "integ", "prev")

    def __init__(self, kp, ki, kd, ilimit, dt):
        self.kp, self.ki, self.kd, self.ilimit, self.dt = kp, ki, kd, ilimit, dt
        self.integ, self.prev = 0.0, 0.0

    def reset(self, measured: float = 0.0) -> None:
        self.integ, self.prev = 0.0, measured

    def update(self, desired: float, measured: float, error: float | None = None) -> float:
        e = desired - measured if error is None else error
        out = self.kp * e - self.kd * (measured - self.prev) / self.dt
        self.integ += e * self.dt
        if self.ilimit:
            self.integ = min(max(self.integ, -self.ilimit), self.ilimit)
        self.prev = measured
        return out + self.ki * self.integ


def _euler_deg(qx, qy, qz, qw) -> tuple[float, float, float]:
    """(φ, θ, ψ) [deg] of the body-to-world quaternion (intrinsic Z-Y-X, model (3)'s angles)."""
    phi = math.atan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
    s = 2 * (qw * qy - qz * qx)
    theta = math.asin(min(1.0, max(-1.0, s)))
    psi = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    return math.degrees(phi), math.degrees(theta), math.degrees(psi)


def _quat_of_euler(phi, theta, psi) -> list[float]:
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return [sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy]


class FirmwarePlant:
    """The firmware-style Crazyflie (module doc), following the plant protocol."""

    detailed_log = True

    def __init__(self, vehicle: Vehicle, settings):
        if not isinstance(vehicle, Vehicle):
            raise ParameterError(f"vehicle={vehicle!r} must be a Vehicle")
        import dataclasses
        if not dataclasses.is_dataclass(settings) or getattr(settings, "kind", None) != "firmware":
            raise ParameterError(f"settings={settings!r} must be PlantSettings(kind='firmware', ...) "
                                 "(thrust_nmpc.simulation.plant)")
        _check_settings(settings)
        self.vehicle, self.s = vehicle, settings
        self.p = p = firmware_parameters(settings.firmware_params)
        n = round(vehicle.dt * p["rate_hz"])
        if n < 1 or abs(n - vehicle.dt * p["rate_hz"]) > 1e-6 * n:
            raise ParameterError(f"firmware_params.rate_hz={p['rate_hz']}: Δt = {vehicle.dt} s must be a whole "
                                 "number of controller ticks")
        self.ticks, self.h = int(n), vehicle.dt / n
        self.inner_dt = self.h                       # the controller tick (inner_loop_log's step)
        a = p["arm_length"] / math.sqrt(2.0)
        #: motor positions (x, y) and spin signs (yaw moment per newton of thrust)
        self.rx, self.ry = [a, -a, -a, a], [-a, -a, a, a]
        self.spin = [1.0, -1.0, 1.0, -1.0]
        self.reset(np.zeros(6))

    # ---------------------------------------------------------------- state
    def reset(self, x0) -> None:
        x0 = checks.vector("x0", x0, (6,))
        p, s = self.p, self.s
        w_hover = math.sqrt(p["mass"] * p["g"] / (4.0 * p["thrust_max"]))
        self.z = [*x0, *_quat_of_euler(0.0, 0.0, s.yaw0), 0.0, 0.0, 0.0, *([w_hover] * 4)]
        dt = self.h
        mk = {ax: _PID(p[f"{ax}_kp"], p[f"{ax}_ki"], p[f"{ax}_kd"], p[f"{ax}_ilimit"], dt)
              for ax in ("roll", "pitch", "yaw", "roll_rate", "pitch_rate", "yaw_rate")}
        self.pids = mk
        phi, theta, psi = _euler_deg(*self.z[6:10])
        for ax, m in (("roll", phi), ("pitch", theta), ("yaw", psi)):
            mk[ax].reset(m)
        self.pending = [self.vehicle.u_e.copy() for _ in range(s.delay_steps)]
        self.rng_noise = np.random.default_rng([s.seed, 2])
        self.rng_attitude = np.random.default_rng([s.seed, 3])
        self._snapshot = None

    @property
    def state(self) -> np.ndarray:
        return np.array(self.z[:6], float)

    def attitude(self) -> dict:
        phi, theta, psi = _euler_deg(*self.z[6:10])
        T = self.p["thrust_max"] * sum(w * w for w in self.z[13:17]) / self.p["mass"]
        return {"phi": math.radians(phi), "theta": math.radians(theta), "psi": math.radians(psi), "T": T}

    # ---------------------------------------------------------------- the plant protocol
    def measure(self, k: int) -> tuple[np.ndarray, float]:
        att = self.attitude()
        x, yaw_noise = measurement(self.s, self.state, (att["phi"], att["theta"]), att["T"], self.rng_noise,
                                   self.rng_attitude)
        return x, att["psi"] + yaw_noise

    def advance(self, k: int, u_command) -> np.ndarray:
        u_command = np.asarray(u_command, float)
        if u_command.shape != (3,) or not np.all(np.isfinite(u_command)):
            raise SimulationError(f"firmware plant at k={k}: command {u_command!r} must be 3 finite numbers")
        self._snapshot = (k, self.attitude())
        self.pending.append(u_command.copy())
        u = self.pending.pop(0)
        self.hold(u, self.ticks, k)
        return u.copy()

    def log_columns(self, k: int) -> dict:
        att = self._snapshot[1] if self._snapshot is not None and self._snapshot[0] == k else self.attitude()
        return {"yaw_true": att["psi"], "phi_true": att["phi"], "theta_true": att["theta"], "T_true": att["T"],
                "delay_steps": self.s.delay_steps}

    # ---------------------------------------------------------------- the firmware and the body
    def motor_commands(self, u) -> list[float]:
        """One 500 Hz tick of ``controllerPid`` and the legacy power distribution for the set-point
        u = [T, φ, θ] at the current state (module doc): the four motor commands in [0, 65535]."""
        p, z, pid = self.p, self.z, self.pids
        phi, theta, psi = _euler_deg(*z[6:10])
        gx, gy, gz = (math.degrees(w) for w in z[10:13])
        yaw_err = (math.degrees(self.s.yaw0) - psi + 180.0) % 360.0 - 180.0
        rr = pid["roll"].update(math.degrees(u[1]), phi)
        pr = pid["pitch"].update(math.degrees(u[2]), theta)
        yr = pid["yaw"].update(0.0, psi, error=yaw_err)

        def sat(v):
            return float(min(max(int(v), -INT16_MAX), INT16_MAX))    # saturateSignedInt16 (truncation)
        r = sat(pid["roll_rate"].update(rr, gx))
        q = sat(pid["pitch_rate"].update(pr, gy))
        y = sat(pid["yaw_rate"].update(yr, gz))
        thrust = min(max(self.s.gain_thrust * p["mass"] * float(u[0]) / (4.0 * p["thrust_max"]) * UINT16_MAX, 0.0),
                     float(UINT16_MAX))
        r2, q2 = float(int(r / 2.0)), float(int(q / 2.0))
        m = [thrust - r2 - q2 + y, thrust - r2 + q2 - y, thrust + r2 + q2 + y, thrust + r2 - q2 - y]
        excess = max(max(m) - UINT16_MAX, 0.0)
        return [max(c - excess, 0.0) for c in m]

    def _deriv(self, z, wc):
        p = self.p
        qx, qy, qz, qw = z[6], z[7], z[8], z[9]
        nq = 1.0 / math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        x, yq, zq, w = qx * nq, qy * nq, qz * nq, qw * nq
        wx, wy, wz = z[10], z[11], z[12]
        Fm = p["thrust_max"]
        f = [Fm * s * s for s in z[13:17]]
        F = f[0] + f[1] + f[2] + f[3]
        tx = sum(self.ry[i] * f[i] for i in range(4))
        ty = -sum(self.rx[i] * f[i] for i in range(4))
        tz = p["thrust_to_torque"] * sum(self.spin[i] * f[i] for i in range(4))
        Ixx, Iyy, Izz = p["Ixx"], p["Iyy"], p["Izz"]
        # thrust direction R e_z of the unit quaternion
        bx, by, bz = 2 * (x * zq + yq * w), 2 * (yq * zq - x * w), 1 - 2 * (x * x + yq * yq)
        d = self.s.disturbance
        a = F / p["mass"]
        tm = p["tau_m"]
        return [z[3], z[4], z[5], a * bx + d[0], a * by + d[1], a * bz - p["g"] + d[2],
                0.5 * (qw * wx - qz * wy + qy * wz), 0.5 * (qz * wx + qw * wy - qx * wz),
                0.5 * (-qy * wx + qx * wy + qw * wz), 0.5 * (-qx * wx - qy * wy - qz * wz),
                (tx - (Izz - Iyy) * wy * wz) / Ixx, (ty - (Ixx - Izz) * wz * wx) / Iyy,
                (tz - (Iyy - Ixx) * wx * wy) / Izz,
                *[(wc[i] - z[13 + i]) / tm for i in range(4)]]

    def hold(self, u, ticks: int, k: int | None = None) -> None:
        """Hold the set-point ``u`` for ``ticks`` controller ticks (no latency)."""
        m = self.p["substeps"]
        h = self.h / m
        for _ in range(int(ticks)):
            wc = [math.sqrt(c / UINT16_MAX) for c in self.motor_commands(u)]
            z = self.z
            for _ in range(m):
                k1 = self._deriv(z, wc)
                k2 = self._deriv([a + 0.5 * h * b for a, b in zip(z, k1)], wc)
                k3 = self._deriv([a + 0.5 * h * b for a, b in zip(z, k2)], wc)
                k4 = self._deriv([a + h * b for a, b in zip(z, k3)], wc)
                z = [a + h / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(z, k1, k2, k3, k4)]
            n = 1.0 / math.sqrt(sum(v * v for v in z[6:10]))
            z[6:10] = [v * n for v in z[6:10]]
            self.z = z
        if not all(math.isfinite(v) for v in self.z):
            raise SimulationError(f"firmware plant{'' if k is None else f' at k={k}'}: the state is not finite")


def _check_settings(settings) -> None:
    import dataclasses
    for f in dataclasses.fields(settings):
        if f.name in HONOURED:
            continue
        default = f.default
        value = getattr(settings, f.name)
        if not np.array_equal(np.asarray(value, dtype=object), np.asarray(default, dtype=object)):
            raise ParameterError(f"plant kind 'firmware': {f.name}={value!r} is not simulated by the firmware-style "
                                 f"plant (it has its own attitude loop and motors); leave it at its default "
                                 f"{default!r}; it honours {', '.join(HONOURED[1:])}")
