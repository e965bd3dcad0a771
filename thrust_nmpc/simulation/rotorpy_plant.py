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
* command u = [T, φ, θ]:  ``cmd_thrust = m · gain_thrust · T`` [N] and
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

**Settings** (:class:`~thrust_nmpc.simulation.plant.PlantSettings` with ``kind = "rotorpy"``,
:data:`HONOURED`): ``rotorpy_vehicle`` (``"crazyflie"``: ``rotorpy.vehicles.crazyflie_params``;
``"crazyfliebrushless"``: ``crazyfliebrushless_params``) and ``rotorpy_params`` (overrides of that
parameter set's numeric entries, e.g. ``{kp_att = 155.0, kd_att = 28.5}`` for half of the
Crazyflie's attitude gains, ``{tau_m = 0.144}`` for twice its motor lag: :func:`rotorpy_parameters`);
``delay_steps`` (the input computed from x_k is applied from k + delay_steps; before the first one
arrives the vehicle hovers at u_e); ``gain_thrust`` (applied / commanded collective thrust: a
thrust-coefficient error); ``disturbance`` (a constant world-frame acceleration [m/s²], e.g. a
steady wind: after each of rotorpy's inner steps of length h the plant adds its exact contribution
x += d h²/2, v += d h — an operator split whose only error is rotor drag evaluated at the velocity
before the kick, O(h) with h = 2 ms); ``yaw0`` (commanded yaw, and the initial yaw); ``noise_std``
(seeded Gaussian noise on the measured position, velocity and yaw); ``measure_attitude`` /
``measure_thrust`` (the measurement then appends rotorpy's true roll and pitch, read from its
quaternion, and the rotor thrust per mass, with ``attitude_noise_std`` / ``thrust_noise_std``) and
``seed``.  The fields that emulate a vehicle (``tau_roll``, ``order``, the yaw models, ...) are
errors when not at their defaults: rotorpy simulates the vehicle itself.  rotorpy-specific options
are constructor arguments: ``params`` (a whole rotorpy parameter dictionary instead of
``rotorpy_vehicle``), ``inner_rate_hz``, ``aero`` (rotor drag; rotorpy's default True) and
``integrator``.

**Integration** (``integrator``).  rotorpy's ``Multirotor.step`` evaluates its attitude controller
once per inner step (the motor-speed command is held over it, as the 500 Hz firmware holds it) and
integrates the rigid body, the rotors and the drag over the step with ``solve_ivp`` (RK45): about
1.7 ms of Python per 2 ms step, 7 s for an 8 s flight.  ``integrator="rk4"`` (the default) keeps
rotorpy's controller (its own ``get_cmd_motor_speeds``, once per inner step, the same hold) and
rotorpy's equations of motion (:class:`RigidBody`: its ``_s_dot_fn`` and ``compute_body_wrench``
rewritten on scalars — equal to rotorpy's to 1e-12, tested on random states of both vehicles) and
integrates them with one classical RK4 step per inner step (four evaluations instead of RK45's
eight and its set-up): about 10x faster.  The physics are the same; the integration error is
compared with rotorpy's own step in ``tests/test_rotorpy.py`` (an 8 s closed loop: positions agree
to 1e-6 m) and measured side by side by ``benchmarks/bench_rotorpy.py``.  Any ``solve_ivp`` method
name (``"RK45"``, ``"RK23"``, ``"DOP853"``, ...) runs rotorpy's own ``step`` with that method.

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

from .. import checks
from ..errors import ParameterError, SimulationError
from ..model.vehicle import Vehicle
from .measurement import measurement

log = logging.getLogger(__name__)
_WARNED: set = set()          # each warning once per process (a matrix builds many plants)


def _warn_once(msg: str, *args) -> None:
    key = msg % args
    if key not in _WARNED:
        _WARNED.add(key)
        log.warning(msg, *args)

INSTALL_HINT = "pip install 'thrust_nmpc[rotorpy]' (or: pip install rotorpy)"
ROTORPY_G = 9.81        # rotorpy's gravity (Multirotor.g), fixed in its source
#: the PlantSettings fields the rotorpy plant honours (the others must stay at their defaults)
HONOURED = ("kind", "rotorpy_vehicle", "rotorpy_params", "delay_steps", "gain_thrust", "disturbance", "yaw0",
            "noise_std", "measure_attitude", "measure_thrust", "attitude_noise_std", "thrust_noise_std", "seed")
#: the integrator of the default fast path (module doc); any other name is a solve_ivp method
FAST_INTEGRATOR = "rk4"
#: rotorpy's parameter sets the plant offers (``rotorpy.vehicles.<name>_params``)
ROTORPY_VEHICLES = ("crazyflie", "crazyfliebrushless")


def require_rotorpy():
    """rotorpy's ``Multirotor`` class; a ParameterError saying how to install rotorpy when it is missing."""
    try:
        from rotorpy.vehicles.multirotor import Multirotor
    except ImportError as exc:
        raise ParameterError(f"plant kind 'rotorpy' needs the optional package rotorpy, which cannot be "
                             f"imported ({exc}); install it with {INSTALL_HINT}") from None
    return Multirotor


def vehicle_params(name: str = "crazyflie") -> dict:
    """A copy of one of rotorpy's parameter sets: ``"crazyflie"`` (``rotorpy.vehicles.crazyflie_params``,
    the Crazyflie 2.0) or ``"crazyfliebrushless"`` (``crazyfliebrushless_params``)."""
    checks.choice("rotorpy_vehicle", name, ROTORPY_VEHICLES)
    require_rotorpy()
    import importlib
    return copy.deepcopy(importlib.import_module(f"rotorpy.vehicles.{name}_params").quad_params)


def crazyflie_params() -> dict:
    """A copy of rotorpy's Crazyflie 2.0 parameters (``rotorpy.vehicles.crazyflie_params``)."""
    return vehicle_params("crazyflie")


def rotorpy_parameters(name: str = "crazyflie", overrides=(), base: dict | None = None) -> dict:
    """rotorpy's parameter set ``name`` (or ``base``) with ``overrides`` (a dict or (key, value)
    pairs) of its numeric entries; an unknown or non-numeric key is an error naming the allowed ones."""
    params = vehicle_params(name) if base is None else copy.deepcopy(dict(base))
    numeric = sorted(k for k, v in params.items()
                     if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool))
    for key, value in (overrides.items() if isinstance(overrides, dict) else overrides):
        if key not in numeric:
            raise ParameterError(f"rotorpy_params: {key!r} is not a numeric parameter of rotorpy's {name} "
                                 f"(quad_params); allowed: {', '.join(numeric)}")
        low_open = key in ("mass", "Ixx", "Iyy", "Izz", "k_eta", "tau_m", "rotor_speed_max")
        params[key] = checks.number(f"rotorpy_params.{key}", value, low=0.0 if (low_open or key in (
            "kp_att", "kd_att", "rotor_speed_min", "k_m")) else None, low_open=low_open)
    if params["rotor_speed_min"] >= params["rotor_speed_max"]:
        raise ParameterError("rotorpy_params: rotor_speed_min must be below rotor_speed_max")
    return params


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

    The thrust follows its command as 1 / (τ_m s + 1) (linearised ω² about hover).  The loop is
    stable iff k_d > τ_m k_p (Routh-Hurwitz; :func:`attitude_loop_stable`)."""
    kp, kd, tm = float(params["kp_att"]), float(params["kd_att"]), float(params["tau_m"])
    return np.array([kp]), np.array([tm, 1.0, kd, kp])


def attitude_loop_stable(params: dict) -> bool:
    """Whether rotorpy's linearised attitude loop (:func:`attitude_transfer_function`) is stable:
    all coefficients > 0 and k_d > τ_m k_p (Routh-Hurwitz for a cubic)."""
    kp, kd, tm = float(params["kp_att"]), float(params["kd_att"]), float(params["tau_m"])
    return kp > 0 and kd > 0 and tm > 0 and kd > tm * kp


#: largest h·|λ| of an RK4 substep (λ: the fastest pole of the linearised attitude loop or the motors)
RK4_STEP_PER_POLE = 0.06


def rk4_substeps(params: dict, h: float) -> int:
    """RK4 substeps per inner step of length h: enough that h/m · ρ <= :data:`RK4_STEP_PER_POLE`,
    ρ the largest modulus of the poles of the linearised attitude loop
    (:func:`attitude_transfer_function`) and of the motors (1/τ_m): one for rotorpy's Crazyflie
    (ρ = 27 s⁻¹, h = 2 ms), three for the brushless one (ρ = 84 s⁻¹, a lightly damped 13 Hz mode)."""
    _, den = attitude_transfer_function(params)
    rho = max(float(np.max(np.abs(np.roots(den)))), 1.0 / float(params["tau_m"]))
    return max(1, math.ceil(h * rho / RK4_STEP_PER_POLE - 1e-9))


# ---------------------------------------------------------------- rotorpy's equations, on scalars
def _rotation(qx: float, qy: float, qz: float, qw: float) -> list:
    """Rows of the rotation matrix of the quaternion [i, j, k, w], normalised first (as scipy's
    ``Rotation.from_quat``)."""
    nq = 1.0 / math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    x, y, z, w = qx * nq, qy * nq, qz * nq, qw * nq
    return [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]


class RigidBody:
    """rotorpy's ``Multirotor`` under ``cmd_ctatt`` for one vehicle, written on Python scalars: its
    equations of motion (``_s_dot_fn`` with ``compute_body_wrench``: rigid body, rotor thrust and
    yaw moments, rotor drag, translational lift, flapping, parasitic drag, motor lag) and its
    attitude controller (``get_cmd_motor_speeds``: the SO(3) PD law, the allocation ``TM_to_f``,
    the rotor-speed command), with the parameters read from the ``Multirotor`` instance — the same
    arithmetic without its per-call ``Rotation`` objects, dictionaries, ``einsum`` and ``cross``
    (equal to rotorpy's to rounding, tested on random states of both vehicles).  The state vector
    is rotorpy's packed one: x (3), v (3), q [i, j, k, w] (4), ω (3), wind (3), rotor speeds (n).
    Ground contact is not modelled (rotorpy's ``enable_ground`` is off here)."""

    def __init__(self, m):
        self.mass, self.g = float(m.mass), float(m.g)
        self.I = np.array(m.inertia, float).tolist()
        self.Iinv = np.array(m.inv_inertia, float).tolist()
        r = np.array(m.rotor_geometry, float)
        self.n = r.shape[0]
        self.rx, self.ry, self.rz = r[:, 0].tolist(), r[:, 1].tolist(), r[:, 2].tolist()
        self.k_eta, self.k_m = float(m.k_eta), float(m.k_m)
        self.k_h, self.k_flap = float(m.k_h), float(m.k_flap)
        self.k_d, self.k_z = float(m.k_d), float(m.k_z)
        self.c_D = (float(m.c_Dx), float(m.c_Dy), float(m.c_Dz))
        self.rotor_dir = np.array(m.rotor_dir, float).tolist()
        self.tau_m = float(m.tau_m)
        self.aero = bool(m.aero)
        self.kp, self.kd = float(m.kp_att), float(m.kd_att)
        self.TM_to_f = np.array(m.TM_to_f, float)
        self.speed_min, self.speed_max = float(m.rotor_speed_min), float(m.rotor_speed_max)

    @staticmethod
    def _mv(A, x, y, z):
        return (A[0][0] * x + A[0][1] * y + A[0][2] * z, A[1][0] * x + A[1][1] * y + A[1][2] * z,
                A[2][0] * x + A[2][1] * y + A[2][2] * z)

    def derivative(self, s, cmd_speeds) -> np.ndarray:
        """ds/dt at s under the held rotor-speed command (rotorpy's ``_s_dot_fn``)."""
        s = s.tolist() if isinstance(s, np.ndarray) else s
        cmd = cmd_speeds.tolist() if isinstance(cmd_speeds, np.ndarray) else cmd_speeds
        qx, qy, qz, qw = s[6], s[7], s[8], s[9]
        R = _rotation(qx, qy, qz, qw)
        wx, wy, wz = s[10], s[11], s[12]
        ux, uy, uz = s[3] - s[13], s[4] - s[14], s[5] - s[15]
        # body airspeed Rᵀ (v − wind)
        vax = R[0][0] * ux + R[1][0] * uy + R[2][0] * uz
        vay = R[0][1] * ux + R[1][1] * uy + R[2][1] * uz
        vaz = R[0][2] * ux + R[1][2] * uy + R[2][2] * uz
        n, kd, kz, kh, kf, keta = self.n, self.k_d, self.k_z, self.k_h, self.k_flap, self.k_eta
        Fx = Fy = Fz = 0.0
        Mx = My = Mz = 0.0
        yaw = 0.0
        for i in range(n):
            w = s[16 + i]
            rx, ry, rz = self.rx[i], self.ry[i], self.rz[i]
            fz = keta * w * w
            fx = fy = 0.0
            if self.aero:
                lx = vax + wy * rz - wz * ry               # local airspeed va + ω × r_i
                ly = vay + wz * rx - wx * rz
                lz = vaz + wx * ry - wy * rx
                fx = -w * kd * lx
                fy = -w * kd * ly
                fz = fz - w * kz * lz + kh * (lx * lx + ly * ly)
                if kf:                                     # −k_flap ω_i (l × e_z) = −k_flap ω_i (l_y, −l_x, 0)
                    Mx -= kf * w * ly
                    My += kf * w * lx
            Fx += fx
            Fy += fy
            Fz += fz
            Mx += ry * fz - rz * fy                        # r_i × f_i
            My += rz * fx - rx * fz
            Mz += rx * fy - ry * fx
            yaw += self.rotor_dir[i] * w * w
        Mz += self.k_m * yaw
        if self.aero:
            sp = math.sqrt(vax * vax + vay * vay + vaz * vaz)
            Fx -= sp * self.c_D[0] * vax
            Fy -= sp * self.c_D[1] * vay
            Fz -= sp * self.c_D[2] * vaz
        ax, ay, az = self._mv(R, Fx, Fy, Fz)
        m = self.mass
        Iw = self._mv(self.I, wx, wy, wz)
        # ω × Iω
        cx, cy, cz = wy * Iw[2] - wz * Iw[1], wz * Iw[0] - wx * Iw[2], wx * Iw[1] - wy * Iw[0]
        dw = self._mv(self.Iinv, Mx - cx, My - cy, Mz - cz)
        tm = self.tau_m
        return np.array([s[3], s[4], s[5], ax / m, ay / m, az / m - self.g,
                         0.5 * (qw * wx - qz * wy + qy * wz), 0.5 * (qz * wx + qw * wy - qx * wz),
                         0.5 * (-qy * wx + qx * wy + qw * wz), 0.5 * (-qx * wx - qy * wy - qz * wz),
                         dw[0], dw[1], dw[2], 0.0, 0.0, 0.0, *[(cmd[i] - s[16 + i]) / tm for i in range(n)]])

    def command(self, s, thrust: float, R_des) -> np.ndarray:
        """The clipped rotor-speed command of rotorpy's ``cmd_ctatt`` controller at state s for the
        collective thrust [N] and desired rotation ``R_des`` (rows) (``get_cmd_motor_speeds``)."""
        s = s.tolist() if isinstance(s, np.ndarray) else s
        R = _rotation(s[6], s[7], s[8], s[9])
        # S = ½ (R_desᵀ R − Rᵀ R_des); e = (−S[1][2], S[0][2], −S[0][1])
        def rdr(i, j):                                     # (R_desᵀ R)[i][j]
            return R_des[0][i] * R[0][j] + R_des[1][i] * R[1][j] + R_des[2][i] * R[2][j]
        e = (-0.5 * (rdr(1, 2) - rdr(2, 1)), 0.5 * (rdr(0, 2) - rdr(2, 0)), -0.5 * (rdr(0, 1) - rdr(1, 0)))
        wx, wy, wz = s[10], s[11], s[12]
        a = (-self.kp * e[0] - self.kd * wx, -self.kp * e[1] - self.kd * wy, -self.kp * e[2] - self.kd * wz)
        Ia = self._mv(self.I, *a)
        Iw = self._mv(self.I, wx, wy, wz)
        M = (Ia[0] + wy * Iw[2] - wz * Iw[1], Ia[1] + wz * Iw[0] - wx * Iw[2], Ia[2] + wx * Iw[1] - wy * Iw[0])
        f = self.TM_to_f @ np.array([thrust, *M]) / self.k_eta
        return np.clip(np.sign(f) * np.sqrt(np.abs(f)), self.speed_min, self.speed_max)

    def rk4(self, s: np.ndarray, cmd_speeds, h: float) -> np.ndarray:
        """One classical RK4 step of length h under the held command."""
        f = self.derivative
        cmd = cmd_speeds.tolist() if isinstance(cmd_speeds, np.ndarray) else cmd_speeds
        k1 = f(s, cmd)
        k2 = f(s + 0.5 * h * k1, cmd)
        k3 = f(s + 0.5 * h * k2, cmd)
        k4 = f(s + h * k3, cmd)
        return s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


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
        if f.name in HONOURED or f.name == "firmware_params" or default is dataclasses.MISSING:
            continue
        if not np.array_equal(np.asarray(value, dtype=object), np.asarray(default, dtype=object)):
            raise ParameterError(
                f"plant kind 'rotorpy': {f.name}={value!r} is not simulated by rotorpy (it has its own attitude "
                f"loop, motors and yaw hold); leave it at its default {default!r}; rotorpy honours "
                f"{', '.join(HONOURED[1:])}")


class RotorpyPlant:
    """rotorpy's multirotor under ``cmd_ctatt`` at ``inner_rate_hz``, following the plant protocol
    (module doc: frames, signs, settings, integration)."""

    detailed_log = True

    def __init__(self, vehicle: Vehicle, settings, *, params: dict | None = None, inner_rate_hz: float = 500.0,
                 aero: bool = True, integrator: str = FAST_INTEGRATOR):
        if not isinstance(vehicle, Vehicle):
            raise ParameterError(f"vehicle={vehicle!r} must be a Vehicle")
        _check_settings(settings)
        Multirotor = require_rotorpy()
        inner_rate_hz = checks.number("inner_rate_hz", inner_rate_hz, low=0.0, low_open=True)
        checks.text("integrator", integrator)
        n = round(vehicle.dt * inner_rate_hz)
        if n < 1 or abs(n - vehicle.dt * inner_rate_hz) > 1e-6 * n:
            raise ParameterError(f"inner_rate_hz={inner_rate_hz}: Δt = {vehicle.dt} s must be a whole number of "
                                 f"inner steps (Δt·rate = {vehicle.dt * inner_rate_hz:g})")
        self.vehicle, self.s = vehicle, settings
        self.params = rotorpy_parameters(settings.rotorpy_vehicle, settings.rotorpy_params, base=params)
        self.inner_steps, self.inner_dt = int(n), vehicle.dt / n
        self.mass = float(self.params["mass"])
        self.T_range = thrust_range(self.params)
        self.w_hover = hover_rotor_speed(self.params)
        self.integrator = integrator
        self.multirotor = Multirotor(self.params, initial_state=self._rotorpy_state(np.zeros(6)),
                                     control_abstraction="cmd_ctatt", aero=checks.flag("aero", aero),
                                     integrator_kwargs={"method": integrator if integrator != FAST_INTEGRATOR
                                                        else "RK45"})
        self.body = RigidBody(self.multirotor)
        self.rk4_substeps = rk4_substeps(self.params, self.inner_dt)
        if not attitude_loop_stable(self.params):
            _warn_once("rotorpy plant: the attitude loop of these parameters is unstable when linearised "
                        "(kd_att = %g <= tau_m kp_att = %g)", self.params["kd_att"],
                        self.params["tau_m"] * self.params["kp_att"])
        if vehicle.T_limit > self.T_range[1] * (1 + 1e-5):   # files round to 4 decimals
            _warn_once("rotorpy plant: the controller's T_limit = %.4g m/s² exceeds the rotors' %.4g m/s² "
                        "(vehicle file rotorpy-crazyflie has the rotors' range)", vehicle.T_limit, self.T_range[1])
        if self.T_range[0] > 0:
            _warn_once("rotorpy plant: the rotors cannot give less than T = %.4g m/s² (rotor_speed_min > 0); "
                        "the input set (4) assumes T >= 0", self.T_range[0])
        if abs(vehicle.g - ROTORPY_G) > 1e-9:
            _warn_once("rotorpy plant: rotorpy's g = %g differs from the vehicle file's g = %g", ROTORPY_G, vehicle.g)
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
        x0 = checks.vector("x0", x0, (6,))
        self.rp = self._rotorpy_state(x0)
        self.pending = [self.vehicle.u_e.copy() for _ in range(self.s.delay_steps)]
        self.rng_noise = np.random.default_rng([self.s.seed, 2])
        self.rng_attitude = np.random.default_rng([self.s.seed, 3])
        self._snapshot: tuple[int, dict] | None = None

    def measure(self, k: int) -> tuple[np.ndarray, float]:
        """Measured state (with ``measure_attitude``: and rotorpy's true roll and pitch, with
        ``measure_thrust`` its rotor thrust) and yaw at sample k (seeded noise on the true ones)."""
        att = self.attitude()
        x, yaw_noise = measurement(self.s, self.state, (att["phi"], att["theta"]), att["T"], self.rng_noise,
                                   self.rng_attitude)
        return x, att["psi"] + yaw_noise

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
        step's command acts: the log convention of :mod:`.plant`) and the delay."""
        att = self._snapshot[1] if self._snapshot is not None and self._snapshot[0] == k else self.attitude()
        return {"yaw_true": att["psi"], "phi_true": att["phi"], "theta_true": att["theta"], "T_true": att["T"],
                "delay_steps": self.s.delay_steps}

    # ---------------------------------------------------------------- the inner loop
    def control(self, u) -> dict:
        """rotorpy's ``cmd_ctatt`` control of the command u = [T, φ, θ] (module doc)."""
        return {"cmd_thrust": self.mass * self.s.gain_thrust * float(u[0]),
                "cmd_q": command_quaternion(float(u[1]), float(u[2]), self.s.yaw0)}

    def hold(self, u, inner_steps: int, k: int | None = None) -> None:
        """Hold the command ``u`` (no latency) for ``inner_steps`` steps of rotorpy's loop."""
        ctrl = self.control(u)
        d = np.asarray(self.s.disturbance, float)
        h = self.inner_dt
        mr = self.multirotor
        if self.integrator == FAST_INTEGRATOR:
            from rotorpy.vehicles.multirotor import Multirotor
            s = Multirotor._pack_state(self.rp)
            lo, hi = mr.rotor_speed_min, mr.rotor_speed_max
            R_des = Rotation.from_quat(ctrl["cmd_q"]).as_matrix().tolist()
            body = self.body
            m = self.rk4_substeps
            for _ in range(int(inner_steps)):
                cmd = body.command(s, ctrl["cmd_thrust"], R_des)       # held over the inner step
                for _ in range(m):
                    s = body.rk4(s, cmd, h / m)
                s[6:10] /= math.sqrt(s[6:10] @ s[6:10])
                if mr.motor_noise:                 # as rotorpy's step (its global generator)
                    s[16:] += np.random.normal(scale=abs(mr.motor_noise), size=mr.num_rotors)
                s[16:] = np.clip(s[16:], lo, hi)
                if d.any():                        # the constant acceleration, split off (module doc)
                    s[0:3] += 0.5 * h * h * d
                    s[3:6] += h * d
            self.rp = {key: np.array(v) for key, v in Multirotor._unpack_state(s).items()}
        else:
            for _ in range(int(inner_steps)):
                self.rp = mr.step(self.rp, ctrl, h)
                if d.any():
                    self.rp["x"] = self.rp["x"] + 0.5 * h * h * d
                    self.rp["v"] = self.rp["v"] + h * d
        if not all(np.all(np.isfinite(v)) for v in self.rp.values()):
            raise SimulationError(f"rotorpy plant{'' if k is None else f' at k={k}'}: the state is not finite")


def inner_loop_log(plant, commands, sample_s: float, x0=None) -> pd.DataFrame:
    """Open-loop log of the inner loop of ``plant`` (rotorpy's, or the firmware-style
    :class:`~thrust_nmpc.simulation.firmware_plant.FirmwarePlant`: any plant with ``inner_dt``,
    ``hold``, ``attitude`` and ``reset``) for identification (:mod:`thrust_nmpc.analysis.identification`).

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
