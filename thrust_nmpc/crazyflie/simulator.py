"""A simulated Crazyflie: rotorpy's vehicle advanced on a clock in its own thread, behind the firmware's
behaviours that a flight depends on.

**The vehicle** is rotorpy's Crazyflie 2.0 (``rotorpy.vehicles.multirotor.Multirotor`` with
``crazyflie_params``, rotor drag on, ground contact on) under its thrust-and-attitude command
``cmd_ctatt`` called at ``inner_rate_hz`` (500 Hz, the Crazyflie's inner loop), with the frame map of
:mod:`thrust_nmpc.simulation.rotorpy_plant` (no sign flip: the model's φ, θ, ψ are rotorpy's Z-Y-X
Euler angles).  Each inner step integrates rotorpy's own dynamics (``Multirotor._s_dot_fn``) with
the rotor-speed command held, as its ``step`` does, but with one explicit midpoint step of h = 2 ms
(``integrator="rk2"``; ``"rk4"``: classical Runge-Kutta) instead of ``solve_ivp``, whose adaptive
stepping costs 4 ms of CPU per 2 ms simulated here, i.e. cannot run on the wall clock: the rotor lag
τ_m = 72 ms and the attitude loop (poles at −6 and −51 rad/s) are resolved far below the closed
loop's scale (checked against rotorpy's ``step`` in the tests).

**The firmware**, emulated from its sources (crazyflie-firmware, files named at each rule):

* set-point priorities (``commander.c``, ``commander.h``): the legacy set-point (port 3) has priority
  CRTP (2), the high-level commander HIGHLEVEL (1); a set-point is taken when its priority is at
  least the active one; a CRTP set-point stops the high-level planner; notify-setpoint-stop relaxes
  the priority to the lowest (1) so the planner can take over again;
* the thrust lock (``crtp_commander_rpyt.c``): locked from boot until a legacy set-point with thrust
  0 arrives; thrust < 1000 → 0; capped at 60000; roll and pitch in angle mode, yaw in rate mode,
  yaw rate inverted; the commanded yaw integrates the rate (``controller_pid.c``);
* the high-level commander (``crtp_commander_high_level.c``, ``planner.c``): take-off, go-to and land
  follow a 7th-order polynomial in time from the current position (zero velocity, acceleration and
  jerk at both ends) tracked by rotorpy's SE(3) position controller (standing in for the firmware's
  position PID) at 100 Hz, the firmware's ``POSITION_RATE``, under the 500 Hz attitude loop; stop
  disables it (no set-point: motors off);
* the supervisor's watchdog (``supervisor.c``: ``COMMANDER_WDT_TIMEOUT_STABILIZE`` 500 ms,
  ``COMMANDER_WDT_TIMEOUT_SHUTDOWN`` 2000 ms; ``supervisorOverrideSetpoint``): a set-point older than
  0.5 s → level out (roll = pitch = 0, yaw rate 0, thrust kept); older than 2 s → motors off and
  locked until reboot;
* the generic stop set-point: motors off at once;
* the state estimate logged at the log period: the true state plus seeded noise (``noise_std``:
  position, velocity, yaw), in the firmware's units and signs (:func:`.conventions.estimate_from_state`:
  legacy pitch inverted), ``stateEstimate.az`` [g] from the velocity change, ``pm.vbat`` from a battery
  model (drain and sag under load) and ``stabilizer.thrust`` (the legacy command, or under the
  high-level commander the command that makes its thrust); ``kalman.varX..Z`` decay after
  ``kalman.resetEstimation``.

Thrust: the legacy command c produces T = ``thrust_gain`` · map(c) [m/s²] with the vehicle file's
thrust map (:mod:`.config`), i.e. rotorpy's ``cmd_thrust`` = m · T: the station's map is right unless
``thrust_gain`` says otherwise.

**Faults** (:class:`SimFault`) for the station's fault matrix: ``stale-log`` (the log stops),
``link-lost`` (nothing passes either way), ``low-battery`` (the voltage drops to ``value``), ``push``
(a lateral acceleration ``value`` m/s² for one second: a gust that leaves the geofence) and ``tilt``
(a roll-rate kick of ``value`` rad/s).  The link (:mod:`.sim_link`) adds latency, jitter and loss.
"""

from __future__ import annotations

import heapq
import logging
import math
import threading
from dataclasses import dataclass, field

import numpy as np

from .. import checks
from ..errors import ParameterError
from .config import ThrustMap
from .conventions import LEGACY_MAX_THRUST, LEGACY_MIN_THRUST, estimate_from_state, model_from_legacy_setpoint

log = logging.getLogger(__name__)

__all__ = ["SimFault", "SimParams", "SimulatedCrazyflie", "FAULT_KINDS", "smoothstep7"]

FAULT_KINDS = ("stale-log", "link-lost", "low-battery", "push", "tilt", "solve-overrun")
PRIORITY_DISABLE, PRIORITY_HL, PRIORITY_CRTP = 0, 1, 2
WDT_STABILIZE_S, WDT_SHUTDOWN_S = 0.5, 2.0
POSITION_PERIOD_S = 0.01          # the firmware's position loop: POSITION_RATE = RATE_100_HZ (stabilizer_types.h)


@dataclass(frozen=True)
class SimFault:
    """A fault injected ``at_s`` seconds after the take-off command; ``value`` as
    the kind needs it (module doc).  ``solve-overrun`` is the station's (a solve made late)."""

    kind: str
    at_s: float
    value: float = float("nan")

    def __post_init__(self):
        checks.choice("fault kind", self.kind, FAULT_KINDS)
        checks.number(f"fault {self.kind} time", self.at_s, low=0.0)

    @classmethod
    def parse(cls, text: str) -> "SimFault":
        """``KIND@SECONDS`` or ``KIND@SECONDS=VALUE`` (e.g. ``low-battery@3=3.0``)."""
        if "@" not in text:
            raise ParameterError(f"fault {text!r} must be KIND@SECONDS[=VALUE] with KIND in {FAULT_KINDS}")
        kind, rest = text.split("@", 1)
        at, _, value = rest.partition("=")
        try:
            return cls(kind.strip(), float(at), float(value) if value else float("nan"))
        except ValueError:
            raise ParameterError(f"fault {text!r}: SECONDS and VALUE must be numbers") from None


@dataclass(frozen=True)
class SimParams:
    """The simulated vehicle (module doc)."""

    inner_rate_hz: float = 500.0
    log_period_ms: int = 10
    noise_std: tuple = (0.0, 0.0, 0.0)
    seed: int = 0
    thrust_gain: float = 1.0
    pad: tuple = (0.0, 0.0, 0.0)
    yaw0: float = 0.0
    vbat_full: float = 4.1
    vbat_drain_per_s: float = 0.002
    vbat_sag: float = 0.25
    estimator_settle_s: float = 0.8
    faults: tuple = ()
    thrust_map: ThrustMap = field(default_factory=ThrustMap)
    integrator: str = "rk2"

    def __post_init__(self):
        checks.number("inner_rate_hz", self.inner_rate_hz, low=50.0)
        checks.integer("log_period_ms", self.log_period_ms, low=1)
        checks.vector("noise_std", self.noise_std, (3,))
        checks.seed("seed", self.seed)
        checks.number("thrust_gain", self.thrust_gain, low=0.0, low_open=True)
        checks.vector("pad", self.pad, (3,))
        checks.choice("integrator", self.integrator, ("rk2", "rk4"))
        for f in self.faults:
            if not isinstance(f, SimFault):
                raise ParameterError(f"faults must be SimFault, got {f!r}")

    def fault(self, kind: str) -> SimFault | None:
        return next((f for f in self.faults if f.kind == kind), None)


def smoothstep7(s: float) -> tuple[float, float, float]:
    """σ(s) = 35s⁴ − 84s⁵ + 70s⁶ − 20s⁷ on [0, 1] and its first two derivatives: zero velocity,
    acceleration and jerk at both ends (the shape of the firmware planner's polynomials)."""
    s = min(max(s, 0.0), 1.0)
    p = 35 * s**4 - 84 * s**5 + 70 * s**6 - 20 * s**7
    dp = 140 * s**3 - 420 * s**4 + 420 * s**5 - 140 * s**6
    ddp = 420 * s**2 - 1680 * s**3 + 2100 * s**4 - 840 * s**5
    return p, dp, ddp


class _Plan:
    """A high-level-commander segment: from p0 to p1 in ``duration`` starting at ``t0``."""

    def __init__(self, t0: float, p0, p1, duration: float, yaw: float):
        self.t0, self.p0, self.p1 = t0, np.asarray(p0, float), np.asarray(p1, float)
        self.T, self.yaw = max(float(duration), 1e-3), float(yaw)

    def flat(self, t: float) -> dict:
        s = (t - self.t0) / self.T
        p, dp, ddp = smoothstep7(s)
        d = self.p1 - self.p0
        return {"x": self.p0 + p * d, "x_dot": dp / self.T * d, "x_ddot": ddp / self.T**2 * d,
                "x_dddot": np.zeros(3), "x_ddddot": np.zeros(3), "yaw": self.yaw, "yaw_dot": 0.0}


class SimulatedCrazyflie:
    """rotorpy's Crazyflie behind the firmware's behaviours (module doc), stepped on ``clock`` by its
    own thread (:meth:`start`).  The link (:mod:`.sim_link`) calls :meth:`deliver` with commands and
    receives log packets through ``emit(block_name, values, firmware_ms)``."""

    def __init__(self, clock, params: SimParams | None = None):
        from ..simulation.rotorpy_plant import command_quaternion, crazyflie_params, euler_angles, require_rotorpy
        Multirotor = require_rotorpy()
        from rotorpy.controllers.quadrotor_control import SE3Control
        self.clock, self.p = clock, params or SimParams()
        self.params = crazyflie_params()
        self.mass = float(self.params["mass"])
        self._quat, self._euler = command_quaternion, euler_angles
        pad = np.asarray(self.p.pad, float)
        state = {"x": pad.copy(), "v": np.zeros(3), "q": command_quaternion(0.0, 0.0, self.p.yaw0), "w": np.zeros(3),
                 "wind": np.zeros(3), "rotor_speeds": np.zeros(self.params["num_rotors"])}
        self.vehicle = Multirotor(self.params, initial_state=state, control_abstraction="cmd_ctatt", aero=True,
                                  enable_ground=True)
        self.position_controller = SE3Control(self.params)
        self.rp = state
        self.h = 1.0 / float(self.p.inner_rate_hz)
        self.t = 0.0                              # simulated time [s] on the clock's scale
        self.rng = np.random.default_rng([self.p.seed, 19])
        # firmware state
        self.priority = PRIORITY_DISABLE
        self.thrust_locked = True
        self.mode = "idle"                        # idle | hl | rpyt | level | locked | stopped
        self.setpoint = (0.0, 0.0, 0.0, 0)        # φ [rad], θ [rad], ψ̇ [rad/s], thrust command
        self.yaw_des = float(self.p.yaw0)
        self.last_setpoint_t = -math.inf
        self.plan: _Plan | None = None
        self.hl_thrust_cmd = 0
        self._hl_control, self._hl_next = None, -math.inf
        self.flight_t0: float | None = None       # first command: faults are timed from here
        self.vbat_drain = 0.0
        self.estimator_reset_t = -math.inf
        self.events: list[tuple[float, str]] = []
        self._inbox: list = []
        self._seq = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.emit = None                          # set by the link
        self._next_log_t = 0.0
        self._v_prev = np.zeros(3)
        self.lag_max_s = 0.0                      # how far the simulation fell behind the clock
        self.error: BaseException | None = None

    # ---------------------------------------------------------------- thread
    def start(self) -> None:
        if self._thread is None:
            self.t = self.clock.now()
            self._next_log_t = self.t
            self._thread = threading.Thread(target=self._run, name="simulated-crazyflie", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def _run(self) -> None:
        if self.clock.driven:
            return self._run_driving()
        try:
            while not self._stop.is_set():
                now = self.clock.now()
                self.lag_max_s = max(self.lag_max_s, now - self.t - self.h)
                if self.t + self.h > now:
                    self.clock.sleep_until(self.t + self.h, self._stop)
                    continue
                self._step()
        except BaseException as exc:              # the station sees a dead vehicle as a lost link
            self.error = exc
            log.error("simulated Crazyflie stopped: %r", exc)

    def _run_driving(self) -> None:
        """The clock is the simulation's (``SimulationClock``): step, advance it, and keep within its
        ``max_speed`` times real time (yielding to the station's threads at every step)."""
        import time
        wall0, t0 = time.monotonic(), self.t
        try:
            while not self._stop.is_set():
                self._step()
                self.clock.advance(self.t)
                ahead = (self.t - t0) / self.clock.max_speed - (time.monotonic() - wall0)
                time.sleep(ahead if ahead > 0 else 0)
        except BaseException as exc:
            self.error = exc
            log.error("simulated Crazyflie stopped: %r", exc)

    # ---------------------------------------------------------------- commands from the link
    def deliver(self, arrival: float, command: tuple) -> None:
        """Queue ``command`` (``(kind, *args)``) to act from simulated time ``arrival``."""
        with self._lock:
            self._seq += 1
            heapq.heappush(self._inbox, (arrival, self._seq, command))

    def _apply_due(self) -> None:
        while True:
            with self._lock:
                if not self._inbox or self._inbox[0][0] > self.t:
                    return
                _, _, cmd = heapq.heappop(self._inbox)
            self._handle(cmd)

    def _event(self, text: str) -> None:
        self.events.append((self.t, text))
        log.debug("sim t=%.3f %s", self.t, text)

    def _accept(self, priority: int) -> bool:
        if priority >= self.priority:
            self.priority = priority
            self.last_setpoint_t = self.t
            return True
        return False

    def _handle(self, cmd: tuple) -> None:
        kind, args = cmd[0], cmd[1:]
        if self.flight_t0 is None and kind == "takeoff":
            self.flight_t0 = self.t
        if self.mode == "locked":
            return
        if kind == "legacy":                      # the packet's own floats (crtp_commander_rpyt.c)
            roll, pitch_packed, yaw_packed, thrust = args
            if self.priority == PRIORITY_DISABLE:
                self.thrust_locked = True
            if thrust == 0:
                self.thrust_locked = False
            if not self._accept(PRIORITY_CRTP):
                return
            thrust = 0 if (self.thrust_locked or thrust < LEGACY_MIN_THRUST) else min(int(thrust), LEGACY_MAX_THRUST)
            phi, theta, rate = model_from_legacy_setpoint(roll, pitch_packed, yaw_packed)
            if self.mode != "rpyt":
                self.yaw_des = self.attitude()[2]
                self._event("legacy set-points")
            self.plan = None                      # a CRTP set-point stops the planner (commander.c)
            self.setpoint = (phi, theta, rate, thrust)
            self.mode = "rpyt" if thrust > 0 else "idle"
        elif kind == "notify_stop":
            self.priority = PRIORITY_HL          # the last set-point stays until a planner command
            self._event("notify setpoint stop")
        elif kind == "stop":                       # generic stop set-point
            if self._accept(PRIORITY_CRTP):
                self.mode, self.plan = "stopped", None
                self._event("stop set-point: motors off")
        elif kind in ("takeoff", "go_to", "land"):
            if self.priority > PRIORITY_HL:
                self._event(f"{kind} ignored: a CRTP set-point has the priority")
                return
            x, y, z, yaw, duration = args
            p0 = self.rp["x"].copy()
            p1 = np.array([p0[0] if x is None else x, p0[1] if y is None else y, z])
            if kind == "takeoff" and self.mode == "stopped":
                self.mode = "idle"
            self.plan = _Plan(self.t, p0, p1, duration, self.attitude()[2] if yaw is None else yaw)
            self._hl_control = None
            self.plan.landing = kind == "land"
            self.priority = PRIORITY_HL
            self.mode = "hl"
            self.last_setpoint_t = self.t
            self._event(f"high-level {kind} to {np.round(p1, 3).tolist()} in {duration:g} s")
        elif kind == "hl_stop":
            if self.mode == "hl":
                self.mode, self.plan = "stopped", None
                self._event("high-level stop: motors off")
        elif kind == "param":
            name, value = args
            if name == "kalman.resetEstimation" and float(value) == 1:
                self.estimator_reset_t = self.t

    # ---------------------------------------------------------------- the inner loop
    def attitude(self) -> tuple[float, float, float]:
        return self._euler(self.rp["q"])

    def _motor_command(self) -> np.ndarray | None:
        """Rotor-speed command of this inner step, or None for motors off."""
        t = self.t
        since = t - self.last_setpoint_t
        if self.mode in ("rpyt", "level"):
            if since > WDT_SHUTDOWN_S:
                self.mode = "locked"
                self._event("watchdog: no set-point for 2 s, motors off, locked")
                return None
            if since > WDT_STABILIZE_S and self.mode == "rpyt":
                self.mode = "level"
                self._event("watchdog: no set-point for 0.5 s, levelling out")
        if self.mode == "rpyt" or self.mode == "level":
            phi, theta, rate, thrust = self.setpoint
            if self.mode == "level":
                phi, theta, rate = 0.0, 0.0, 0.0
            if thrust == 0:
                return None
            self.yaw_des += rate * self.h
            T = self.p.thrust_gain * float(self.p.thrust_map.thrust(thrust))
            control = {"cmd_thrust": self.mass * T, "cmd_q": self._quat(phi, theta, self.yaw_des)}
            return self.vehicle.get_cmd_motor_speeds(self.rp, control)
        if self.mode == "hl" and self.plan is not None:
            self.last_setpoint_t = t              # the planner refreshes its set-point (stabilizer.c)
            flat = self.plan.flat(t)
            if getattr(self.plan, "landing", False) and t - self.plan.t0 >= self.plan.T and self.rp["x"][2] <= \
                    self.p.pad[2] + 0.02:
                return None                       # landed: idle on the pad until stopped
            if self._hl_control is None or t + 1e-9 >= self._hl_next:    # the position loop at 100 Hz
                out = self.position_controller.update(t, self.rp, flat)
                self._hl_control = {"cmd_thrust": out["cmd_thrust"], "cmd_q": out["cmd_q"]}
                self._hl_next = t + POSITION_PERIOD_S
                # the firmware's stabilizer.thrust: the command that makes this thrust with the true map
                self.hl_thrust_cmd = self.p.thrust_map.command(out["cmd_thrust"] / self.mass / self.p.thrust_gain)
            return self.vehicle.get_cmd_motor_speeds(self.rp, self._hl_control)
        return None

    def _step(self) -> None:
        self._apply_due()
        cmd = self._motor_command()
        if cmd is None and self._at_rest():       # motors off on the ground: nothing moves (saves the CPU)
            self.t += self.h
            if self.t + 1e-9 >= self._next_log_t:
                self._log()
                self._next_log_t += self.p.log_period_ms / 1000.0
            return
        w_cmd = np.zeros(self.params["num_rotors"]) if cmd is None else \
            np.clip(cmd, self.params["rotor_speed_min"], self.params["rotor_speed_max"])
        s = self.vehicle._pack_state(self.rp)
        f = self.vehicle._s_dot_fn
        h = self.h
        k1 = f(0, s, w_cmd)
        if self.p.integrator == "rk4":
            k2 = f(0, s + 0.5 * h * k1, w_cmd)
            k3 = f(0, s + 0.5 * h * k2, w_cmd)
            k4 = f(0, s + h * k3, w_cmd)
            s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        else:                                     # explicit midpoint (module doc)
            s = s + h * f(0, s + 0.5 * h * k1, w_cmd)
        state = self.vehicle._unpack_state(s)
        state = {k: np.array(v, float) for k, v in state.items()}
        state["q"] = state["q"] / np.linalg.norm(state["q"])
        self._disturb(state)
        if self.vehicle._on_ground(state):
            state = self.vehicle._handle_vehicle_on_ground(state)
        self.rp = state
        self.t += h
        if self.mode in ("rpyt", "hl", "level"):
            self.vbat_drain += self.p.vbat_drain_per_s * h
        if self.t + 1e-9 >= self._next_log_t:
            self._log()
            self._next_log_t += self.p.log_period_ms / 1000.0

    def _at_rest(self) -> bool:
        rp = self.rp
        return (self.vehicle._on_ground(rp) and not np.any(rp["rotor_speeds"]) and not np.any(rp["v"])
                and not np.any(rp["w"]))

    def _elapsed(self) -> float:
        return -1.0 if self.flight_t0 is None else self.t - self.flight_t0

    def _disturb(self, state: dict) -> None:
        e = self._elapsed()
        push = self.p.fault("push")
        if push is not None and push.at_s <= e < push.at_s + 1.0:
            a = 2.0 if math.isnan(push.value) else push.value
            state["v"][1] += a * self.h
        tilt = self.p.fault("tilt")
        if tilt is not None and tilt.at_s <= e < tilt.at_s + self.h * 1.5:
            state["w"][0] += 20.0 if math.isnan(tilt.value) else tilt.value

    # ---------------------------------------------------------------- the log
    def battery(self) -> float:
        low = self.p.fault("low-battery")
        v = self.p.vbat_full - self.vbat_drain
        if low is not None and self._elapsed() >= low.at_s:
            v = min(v, 3.0 if math.isnan(low.value) else low.value)
        load = float(np.sum(self.rp["rotor_speeds"] ** 2)) / (self.params["num_rotors"] * self.params["rotor_speed_max"] ** 2)
        return float(v - self.p.vbat_sag * load)

    def _log(self) -> None:
        if self.emit is None:
            return
        phi, theta, psi = self.attitude()
        sp, sv, sy = self.p.noise_std
        p = self.rp["x"] + (self.rng.normal(0, sp, 3) if sp else 0.0)
        v = self.rp["v"] + (self.rng.normal(0, sv, 3) if sv else 0.0)
        psi_m = psi + (float(self.rng.normal(0, sy)) if sy else 0.0)
        values = estimate_from_state(p, v, phi, theta, psi_m)
        dt = self.p.log_period_ms / 1000.0
        values["stateEstimate.az"] = float((self.rp["v"][2] - self._v_prev[2]) / dt / 9.81)
        self._v_prev = self.rp["v"].copy()
        values["pm.vbat"] = self.battery()
        values["stabilizer.thrust"] = float(self.setpoint[3] if self.mode == "rpyt" else
                                            self.hl_thrust_cmd if self.mode == "hl" else 0)
        since = self.t - self.estimator_reset_t
        var = 1e-6 + (0.5 * math.exp(-since / (self.p.estimator_settle_s / 5)) if since >= 0 else 0.0)
        values.update({"kalman.varX": var, "kalman.varY": var, "kalman.varZ": var})
        self.emit(values, int(round(self.t * 1000)))
