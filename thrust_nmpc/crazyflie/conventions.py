"""Units and signs between the paper's model and the Crazyflie, each written once, with its source.

The model (1)-(3) uses the world frame x, y, z with z up, roll φ and pitch θ of the intrinsic Z-Y-X
Euler angles (R = R_z(ψ) R_y(θ) R_x(φ), a_ψ of (3)), all in rad, and the thrust per mass T [m/s²].
The Crazyflie's Kalman estimator uses the same world frame (z up; gravity removed from ``acc.z``:
crazyflie-firmware ``src/modules/src/kalman_core/kalman_core.c``, ``kalmanCoreExternalizeState``)
and the same roll and yaw, but its **pitch is logged in the "legacy CF2 body coordinate system,
where pitch is inverted"**: ``state->attitude.pitch = -pitch*RAD_TO_DEG`` (same function; log
``stateEstimate.pitch``, ``src/modules/src/stabilizer.c``).  Hence, with θ_std the Z-Y-X pitch:

* **log → model**: φ = rad(``stateEstimate.roll``), θ = −rad(``stateEstimate.pitch``),
  ψ = rad(``stateEstimate.yaw``); positions [m] and velocities [m/s] as logged (world frame).
* **model → legacy set-point** (cflib ``Commander.send_setpoint(roll, pitch, yawrate, thrust)``,
  CRTP port 3): ``roll`` = deg(φ); ``pitch`` = deg(θ) — cflib packs ``-pitch``
  (``cflib/crazyflie/commander.py``: ``struct.pack('<fffH', roll, -pitch, yawrate, thrust)``)
  and the firmware takes the packed value as its legacy pitch set-point
  (``src/modules/src/crtp_commander_rpyt.c``: ``setpoint->attitude.pitch = values->pitch``),
  which its PID compares with the legacy pitch estimate (``controller_pid.c``); the two inversions
  cancel, so the model's θ goes in as it is.  (cflib's negation is discussed in
  bitcraze/crazyflie-lib-rs issue #7 and whoenig/crazyflie_cpp issue #16.)
* **yaw rate**: the firmware inverts the legacy rate (``crtp_commander_rpyt.c``: "legacy rate
  input is inverted", ``attitudeRate.yaw = -values->yaw``) and integrates it into its yaw set-point
  counter-clockwise positive (``controller_pid.c``: ``attitudeDesired.yaw += attitudeRate.yaw *
  dt``), so ``yawrate`` [deg/s] = −deg(ψ̇) for a wanted ψ̇ [rad/s].  cflib passes it unchanged.
* **thrust**: a ``uint16``; the firmware keeps the thrust locked (zero) from boot until it receives
  a legacy set-point with thrust 0, sets any value below 1000 to 0 and caps at 60000
  (``crtp_commander_rpyt.c``: ``MIN_THRUST 1000``, ``MAX_THRUST 60000``, ``thrustLocked``).  T
  [m/s²] → command through the vehicle file's thrust map (:mod:`.config`).

Yaw is not an input of the model: the station holds it with a yaw-rate command on the measured yaw
(:func:`yaw_rate_hold`), as Section VII-A stabilises ψ around a constant and feeds the measured
value to the NMPC at every step.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["LEGACY_MIN_THRUST", "LEGACY_MAX_THRUST", "state_from_estimate", "attitude_from_estimate",
           "estimate_from_state", "legacy_setpoint", "model_from_legacy_setpoint", "yaw_rate_hold", "wrap_angle"]

#: thrust below this is 0 (motors off) in the legacy commander (crtp_commander_rpyt.c, MIN_THRUST)
LEGACY_MIN_THRUST = 1000
#: the legacy commander's cap (crtp_commander_rpyt.c, MAX_THRUST)
LEGACY_MAX_THRUST = 60000


def wrap_angle(a: float) -> float:
    """``a`` [rad] in [−π, π)."""
    return float((a + math.pi) % (2 * math.pi) - math.pi)


def state_from_estimate(est: dict) -> np.ndarray:
    """The model's state [x, y, z, vx, vy, vz] from the logged ``stateEstimate`` values (m, m/s)."""
    return np.array([est["stateEstimate.x"], est["stateEstimate.y"], est["stateEstimate.z"],
                     est["stateEstimate.vx"], est["stateEstimate.vy"], est["stateEstimate.vz"]], float)


def attitude_from_estimate(est: dict) -> tuple[float, float, float]:
    """(φ, θ, ψ) [rad] of the model from the logged attitude [deg] (legacy pitch inverted)."""
    return (math.radians(est["stateEstimate.roll"]), -math.radians(est["stateEstimate.pitch"]),
            math.radians(est["stateEstimate.yaw"]))


def estimate_from_state(p, v, phi: float, theta: float, psi: float) -> dict:
    """The inverse of :func:`state_from_estimate` and :func:`attitude_from_estimate`: what the
    firmware logs for a vehicle at position ``p``, velocity ``v`` and attitude (φ, θ, ψ) [rad]
    (the simulated Crazyflie uses it)."""
    return {"stateEstimate.x": float(p[0]), "stateEstimate.y": float(p[1]), "stateEstimate.z": float(p[2]),
            "stateEstimate.vx": float(v[0]), "stateEstimate.vy": float(v[1]), "stateEstimate.vz": float(v[2]),
            "stateEstimate.roll": math.degrees(phi), "stateEstimate.pitch": -math.degrees(theta),
            "stateEstimate.yaw": math.degrees(psi)}


def legacy_setpoint(phi: float, theta: float, yaw_rate: float, thrust_command: int) -> tuple[float, float, float, int]:
    """The arguments of cflib's ``send_setpoint(roll, pitch, yawrate, thrust)`` for the model's
    roll φ and pitch θ [rad], a wanted yaw rate ψ̇ [rad/s] (counter-clockwise seen from above) and
    a 16-bit thrust command (module doc for each sign)."""
    return (math.degrees(phi), math.degrees(theta), -math.degrees(yaw_rate), int(thrust_command))


def model_from_legacy_setpoint(roll_deg: float, pitch_packed_deg: float, yaw_packed_deg_s: float) -> tuple[float, float, float]:
    """(φ, θ, ψ̇) [rad, rad/s] that the firmware acts on for a legacy packet's decoded floats, the
    packet's own values (``struct CommanderCrtpLegacyValues``: the pitch as packed, i.e. the legacy
    set-point, and the yaw rate before the firmware's inversion)."""
    return math.radians(roll_deg), -math.radians(pitch_packed_deg), -math.radians(yaw_packed_deg_s)


def yaw_rate_hold(psi: float, psi_ref: float, gain: float = 1.0, max_rate: float = math.radians(30.0)) -> float:
    """The yaw rate [rad/s] that holds ψ at ``psi_ref``: −gain·wrap(ψ − ψ_ref), saturated at
    ±``max_rate`` (a first-order return with time constant 1/gain on top of the firmware's own
    yaw hold)."""
    return float(np.clip(-gain * wrap_angle(psi - psi_ref), -max_rate, max_rate))
