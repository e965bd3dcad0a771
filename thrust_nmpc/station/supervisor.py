"""The safety supervisor's rules: what must hold before take-off and in flight, and what happens
when a rule breaks.  Pure decisions on measurements (no link, no clock): the flight
(:mod:`.flight`) asks, acts and logs.

**Pre-flight** (:meth:`Supervisor.preflight`), every one a reason to refuse the take-off: the link is
up and the state estimate streams (a complete sample younger than ``stale_periods`` periods); the
battery (idle, on the ground) is at least the vehicle file's ``battery_takeoff_v``; the estimator has
converged (the Kalman filter's position variances ``kalman.varX..Z`` below ``variance_max`` and
steady over the last second, after ``kalman.resetEstimation``); the vehicle is inside the geofence,
level (tilt below ``tilt_max_deg``) and still; the firmware's controller is the PID
(``stabilizer.controller`` 0 (auto) or 1: the legacy set-point's attitude mode is the PID's) and its
roll/pitch are in angle mode (``flightmode.stabModeRoll/Pitch`` = 1, the firmware's default).

**In flight** (:meth:`Supervisor.check`), at every sample the station receives and at every period
of the loop: outside the geofence (a box in the lab frame), tilt (the angle between the body z axis
and the vertical) above ``tilt_max_deg``, speed above ``speed_max``, battery (under load) below
``battery_land_v`` → **land** (hand back to the high-level commander, land, exit code 1); the newest
sample older than ``stale_periods`` periods of the loop, or the link lost → **stop set-points and
land**: the station stops streaming, sends notify-setpoint-stop and a high-level land (which the
vehicle flies on its own estimate); if the link is really gone nothing reaches the vehicle and the
firmware's watchdog acts alone: 0.5 s after the last set-point it levels out (roll = pitch = 0,
thrust kept), 2 s after it stops the motors and locks until reboot (crazyflie-firmware
``supervisor.c``: ``COMMANDER_WDT_TIMEOUT_STABILIZE``, ``COMMANDER_WDT_TIMEOUT_SHUTDOWN``) — the
vehicle falls from where it is: fly over a net or foam.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import checks
from ..errors import ParameterError
from ..crazyflie.conventions import attitude_from_estimate, state_from_estimate

__all__ = ["SafetyLimits", "Supervisor", "Verdict", "tilt_angle"]


def tilt_angle(phi: float, theta: float) -> float:
    """Angle [rad] between the body z axis and the vertical: cos(tilt) = cos φ cos θ."""
    return float(math.acos(max(-1.0, min(1.0, math.cos(phi) * math.cos(theta)))))


@dataclass(frozen=True)
class SafetyLimits:
    """The supervisor's limits (module doc).  ``fence_min``/``fence_max``: the geofence [m], a box
    in the lab frame."""

    fence_min: tuple = (-1.0, -1.0, -0.1)
    fence_max: tuple = (1.0, 1.0, 2.0)
    tilt_max_deg: float = 30.0
    speed_max: float = 1.5
    stale_periods: float = 3.0
    variance_max: float = 1e-3
    still_speed: float = 0.1

    def __post_init__(self):
        lo = checks.vector("fence_min", self.fence_min, (3,))
        hi = checks.vector("fence_max", self.fence_max, (3,))
        if not np.all(hi > lo):
            raise ParameterError(f"geofence: fence_max={hi.tolist()} must exceed fence_min={lo.tolist()}")
        object.__setattr__(self, "fence_min", tuple(lo))
        object.__setattr__(self, "fence_max", tuple(hi))
        checks.number("tilt_max_deg", self.tilt_max_deg, low=0.0, low_open=True, high=90.0)
        checks.number("speed_max", self.speed_max, low=0.0, low_open=True)
        checks.number("stale_periods", self.stale_periods, low=1.0)
        checks.number("variance_max", self.variance_max, low=0.0, low_open=True)

    def inside(self, p, margin: float = 0.0) -> bool:
        p = np.asarray(p, float)
        return bool(np.all(p >= np.asarray(self.fence_min) + margin) and np.all(p <= np.asarray(self.fence_max) - margin))


@dataclass(frozen=True)
class Verdict:
    """``ok``, else ``action`` (``"land"``, ``"stop-and-land"`` or ``"refuse"``) and ``reason``."""

    ok: bool
    action: str = ""
    reason: str = ""


OK = Verdict(True)


class Supervisor:
    """The rules (module doc) for one vehicle, loop period ``period`` [s] and battery thresholds."""

    def __init__(self, limits: SafetyLimits, period: float, battery_takeoff_v: float, battery_land_v: float):
        self.limits, self.period = limits, float(period)
        self.battery_takeoff_v, self.battery_land_v = float(battery_takeoff_v), float(battery_land_v)

    def stale_after(self) -> float:
        return self.limits.stale_periods * self.period

    def check(self, values: dict, age: float | None = None, link_lost: str = "") -> Verdict:
        """The in-flight rules on one sample's ``values`` and its ``age`` [s]."""
        if link_lost:
            return Verdict(False, "stop-and-land", f"link lost: {link_lost}")
        if age is not None and age > self.stale_after():
            return Verdict(False, "stop-and-land", f"stale measurement: the newest sample is {1e3 * age:.0f} ms old "
                                                   f"(> {self.limits.stale_periods:g} periods = "
                                                   f"{1e3 * self.stale_after():.0f} ms)")
        x = state_from_estimate(values)
        phi, theta, _ = attitude_from_estimate(values)
        L = self.limits
        if not L.inside(x[:3]):
            return Verdict(False, "land", f"geofence: position {np.round(x[:3], 3).tolist()} m is outside "
                                          f"[{list(L.fence_min)}, {list(L.fence_max)}]")
        tilt = math.degrees(tilt_angle(phi, theta))
        if tilt > L.tilt_max_deg:
            return Verdict(False, "land", f"tilt limit: {tilt:.1f} deg > {L.tilt_max_deg:g} deg")
        speed = float(np.linalg.norm(x[3:]))
        if speed > L.speed_max:
            return Verdict(False, "land", f"speed limit: {speed:.2f} m/s > {L.speed_max:g} m/s")
        vbat = values.get("pm.vbat", float("nan"))
        if math.isfinite(vbat) and vbat < self.battery_land_v:
            return Verdict(False, "land", f"low battery: {vbat:.2f} V < battery_land_v = {self.battery_land_v:g} V")
        return OK

    def preflight(self, values: dict | None, age: float | None, variances: list[dict], params: dict) -> Verdict:
        """The pre-flight rules (module doc); ``variances``: the estimator's samples of the last
        second; ``params``: the firmware parameters read from the vehicle."""
        L = self.limits
        if values is None:
            return Verdict(False, "refuse", "no state estimate arrives from the vehicle (log blocks not streaming)")
        if age is not None and age > self.stale_after():
            return Verdict(False, "refuse", f"the state estimate is stale ({1e3 * age:.0f} ms old)")
        vbat = values.get("pm.vbat", float("nan"))
        if not (math.isfinite(vbat) and vbat >= self.battery_takeoff_v):
            return Verdict(False, "refuse", f"battery {vbat:.2f} V < battery_takeoff_v = {self.battery_takeoff_v:g} V: "
                                            "charge it")
        if not variances:
            return Verdict(False, "refuse", "the estimator's variances (kalman.varX..Z) do not arrive")
        var = np.array([[v[f"kalman.var{a}"] for a in "XYZ"] for v in variances])
        spread = var.max(axis=0) - var.min(axis=0)
        if not (np.all(var[-1] < L.variance_max) and np.all(spread < L.variance_max)):
            return Verdict(False, "refuse", f"the estimator has not converged: position variances {var[-1].tolist()} "
                                            f"(spread {spread.tolist()} over the last samples; need < {L.variance_max:g})")
        x = state_from_estimate(values)
        if not L.inside(x[:3]):
            return Verdict(False, "refuse", f"the vehicle at {np.round(x[:3], 3).tolist()} m is outside the geofence "
                                            f"[{list(L.fence_min)}, {list(L.fence_max)}]")
        phi, theta, _ = attitude_from_estimate(values)
        if math.degrees(tilt_angle(phi, theta)) > 10.0:
            return Verdict(False, "refuse", "the vehicle is not level (tilt > 10 deg): is it on the pad?")
        if float(np.linalg.norm(x[3:])) > L.still_speed:
            return Verdict(False, "refuse", f"the vehicle moves ({np.linalg.norm(x[3:]):.2f} m/s) before take-off")
        ctrl = params.get("stabilizer.controller")
        if ctrl is not None and str(ctrl) not in ("0", "1"):
            return Verdict(False, "refuse", f"stabilizer.controller = {ctrl}: the legacy attitude set-point is flown by "
                                            "the PID controller (0 auto or 1); set it to 1")
        for axis in ("Roll", "Pitch"):
            mode = params.get(f"flightmode.stabMode{axis}")
            if mode is not None and str(mode) != "1":
                return Verdict(False, "refuse", f"flightmode.stabMode{axis} = {mode}: roll and pitch must be in angle "
                                                "mode (1), the firmware's default")
        return OK
