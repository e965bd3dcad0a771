"""A flight of a scenario's controller on a Crazyflie from the station computer (Section VII's set-up).

:func:`fly` runs, on any :class:`~thrust_nmpc.crazyflie.link.CrazyflieLink` (the radio through cflib,
or the simulated Crazyflie):

1. **connect** and read the firmware's ``stabilizer.controller`` and ``flightmode.stabModeRoll/Pitch``;
2. **log** the state estimate at 100 Hz (:mod:`thrust_nmpc.crazyflie.log_blocks`) and the estimator's
   variances at 10 Hz; **reset the estimator** (``kalman.resetEstimation`` 1 then 0) and wait for it
   to converge;
3. **pre-flight checks** (:meth:`~.supervisor.Supervisor.preflight`); a dry run (``dry_run``) stops
   here after ``dry_run_s`` seconds of logging with the motors off;
4. **arming**: legacy set-points with thrust 0 (the firmware's thrust lock opens on them), the
   supervisor's arming request, then notify-setpoint-stop so the high-level commander may fly;
5. **take-off** with the high-level commander to the start point p_ref + x0[:3] (vertical take-off,
   then go-to); **hand-over** to the NMPC when the vehicle is inside a ball of ``handover_radius``
   around it and slower than ``handover_speed`` (else land after ``handover_timeout_s``);
6. **the NMPC** on the real-time loop (:mod:`thrust_nmpc.realtime.loop`) for the scenario's steps:
   at t_k the newest sample is the measurement x_k = [p − p_ref, v] with its age, the yaw is held by a
   yaw-rate command (:func:`~thrust_nmpc.crazyflie.conventions.yaw_rate_hold`), the set-point
   computed from x_k is sent at t_{k+1} (the one-step delay the flight designs predict); a solve that
   misses its deadline sends the ``shift`` action (the next input of the last converged plan) and the
   controller's own pending set-point is made the one really sent;
7. **hand-back and landing**: notify-setpoint-stop, the high-level commander lands on the pad, then
   the high-level stop and the stop set-point turn the motors off.

The supervisor (:mod:`.supervisor`) checks every sample from take-off to landing; a broken rule ends
the flight with its action (land, or stop set-points and land), Ctrl-C lands too (a second Ctrl-C
during the landing sends the stop set-point: motors off at once).  Every flight returns its log,
also when it ends early: :class:`FlightResult` (the NMPC's rows in the columns of the simulated
closed loops, :mod:`thrust_nmpc.simulation.closed_loop`, every sample of the whole flight, the events,
the loop's timing statistics, the outcome and its exit code: 0 completed, 1 ended by the supervisor
or refused, 130 Ctrl-C).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np
import pandas as pd

from .. import checks
from ..crazyflie.config import CrazyflieConfig
from ..crazyflie.conventions import attitude_from_estimate, legacy_setpoint, state_from_estimate, yaw_rate_hold
from ..crazyflie.log_blocks import (CONVERGENCE_PERIOD_MS, CONVERGENCE_VARIABLES, STATE_PERIOD_MS, STATE_VARIABLES,
                                    SampleAssembler, split_blocks)
from ..errors import ParameterError, SolveError
from ..nmpc.controller import Controller
from ..realtime.loop import SEND_POLICIES, RealTimeLoop, StopLoop
from ..simulation.closed_loop import INPUT_COLUMNS, STATE_COLUMNS, LoggedRun
from .supervisor import SafetyLimits, Supervisor

log = logging.getLogger(__name__)

__all__ = ["FlightOptions", "FlightResult", "FlightController", "fly", "check_plan", "EXIT_COMPLETED", "EXIT_ENDED_EARLY",
           "EXIT_INTERRUPTED"]

EXIT_COMPLETED, EXIT_ENDED_EARLY, EXIT_INTERRUPTED = 0, 1, 130


@dataclass(frozen=True)
class FlightOptions:
    """How to fly (module doc).  Lengths in m, times in s (on the link's clock)."""

    reference: tuple = (0.0, 0.0, 1.0)
    steps: int | None = None
    takeoff_s: float = 2.0
    goto_s: float = 2.0
    land_s: float = 2.5
    handover_radius: float = 0.02
    handover_speed: float = 0.05
    handover_timeout_s: float = 6.0
    converge_timeout_s: float = 5.0
    send_at: str = "next"
    send_margin_s: float = 0.005
    max_consecutive_misses: int = 3
    yaw_gain: float = 1.0
    yaw_max_rate_deg: float = 30.0
    dry_run: bool = False
    dry_run_s: float = 2.0
    limits: SafetyLimits = field(default_factory=SafetyLimits)
    overrun_steps: tuple = ()           # steps whose solve is made late on purpose (the fault matrix)

    def __post_init__(self):
        ref = checks.vector("reference", self.reference, (3,))
        object.__setattr__(self, "reference", tuple(float(v) for v in ref))
        if self.steps is not None:
            checks.integer("steps", self.steps, low=1)
        for name in ("takeoff_s", "goto_s", "land_s", "handover_radius", "handover_speed", "handover_timeout_s",
                     "converge_timeout_s", "yaw_gain", "yaw_max_rate_deg", "dry_run_s"):
            checks.number(name, getattr(self, name), low=0.0, low_open=True)
        checks.choice("send_at", self.send_at, SEND_POLICIES)
        checks.flag("dry_run", self.dry_run)
        if not isinstance(self.limits, SafetyLimits):
            raise ParameterError(f"limits={self.limits!r} must be SafetyLimits")
        if not self.limits.inside(ref):
            raise ParameterError(f"reference={list(ref)} is outside the geofence "
                                 f"[{list(self.limits.fence_min)}, {list(self.limits.fence_max)}]")


@dataclass(frozen=True, eq=False)
class FlightResult(LoggedRun):
    """What a flight leaves (module doc)."""

    scenario: str
    controller: str
    log: pd.DataFrame
    samples: pd.DataFrame
    events: list
    stats: dict
    outcome: str
    exit_code: int
    backend: str = ""
    setup_s: float = 0.0

    @property
    def completed(self) -> bool:
        return self.exit_code == EXIT_COMPLETED

    @property
    def stopped(self) -> str | None:
        return None if self.completed else self.outcome



class FlightController(Controller):
    """The :class:`~thrust_nmpc.nmpc.controller.Controller` with one thing a real-time loop needs:
    when the loop sent another set-point than the controller's last output (a missed deadline sent
    the shift action), :meth:`replace_last_output` makes the controller's pending set-point the one
    the vehicle really received, so that its delay compensation and estimator predict with it."""

    def replace_last_output(self, u) -> None:
        u = np.asarray(u, float).reshape(3)
        if self._queue:
            self._queue[-1] = u.copy()

    def reset_keeping_warm_start(self) -> None:
        """:meth:`reset` (a new flight: hover pending, estimator and step count reset) without
        dropping the solver's warm start: after a warm-up solve at the hand-over state, the first
        real solve starts from its plan instead of cold."""
        solver, self.solver = self.solver, None
        try:
            self.reset()
        finally:
            self.solver = solver


class _Aborted(Exception):
    def __init__(self, action: str, reason: str):
        super().__init__(reason)
        self.action, self.reason = action, reason


class _Flight:
    """One flight's state (the steps of the module doc)."""

    def __init__(self, scenario, link, config: CrazyflieConfig, options: FlightOptions):
        self.sc, self.link, self.cfg, self.o = scenario, link, config, options
        self.clock = link.clock
        self.veh = scenario.design.spec.vehicle
        self.dt = self.veh.dt
        self.sup = Supervisor(options.limits, self.dt, config.battery_takeoff_v, config.battery_land_v)
        self.state_blocks = split_blocks("state", STATE_VARIABLES, STATE_PERIOD_MS)
        self.var_blocks = split_blocks("variance", CONVERGENCE_VARIABLES, CONVERGENCE_PERIOD_MS)
        self.samples = SampleAssembler(self.state_blocks)
        self.variances = SampleAssembler(self.var_blocks)
        self.events: list = []
        self.sample_rows: list = []
        self.rows: list = []
        self.phase = "connect"
        self.trip: tuple[str, str] | None = None
        self.trip_event = threading.Event()
        self.last_command = (0.0, 0.0, 0.0, 0)
        self.ref = np.asarray(options.reference, float)
        self.start_point = self.ref + scenario.x0[:3]
        self.airborne = False
        self.stats = None
        self.pad = np.zeros(3)
        self.samples.listeners.append(self._on_sample)

    # ---------------------------------------------------------------- bookkeeping
    def event(self, text: str) -> None:
        t = self.clock.now()
        self.events.append({"t": round(t, 4), "phase": self.phase, "event": text})
        log.info("[%s] t=%.2f %s", self.phase, t, text)

    def _on_block(self, name, values, fw, arrival):
        (self.samples if name.startswith("state") else self.variances).add(name, values, fw, arrival)

    def _on_sample(self, s):
        v = s.values
        x = state_from_estimate(v)
        phi, theta, psi = attitude_from_estimate(v)
        self.sample_rows.append({"t": s.arrival, "phase": self.phase, "firmware_ms": s.firmware_ms, "skew_ms": s.skew_ms,
                                 **dict(zip(STATE_COLUMNS, x)), "phi": phi, "theta": theta, "psi": psi,
                                 "az_g": v["stateEstimate.az"], "vbat": v["pm.vbat"],
                                 "thrust_cmd": v["stabilizer.thrust"], "sent_thrust_cmd": self.last_command[3]})
        if self.airborne and self.trip is None:
            verdict = self.sup.check(v)
            if not verdict.ok:
                self.trip = (verdict.action, verdict.reason)
                self.trip_event.set()

    def newest(self):
        s = self.samples.latest()
        return s, (None if s is None else self.clock.now() - s.arrival)

    def check_now(self) -> None:
        """The in-flight rules on the newest sample now; raises :class:`_Aborted`."""
        if self.trip is not None:
            raise _Aborted(*self.trip)
        s, age = self.newest()
        verdict = self.sup.check(s.values if s else {}, age if s else math.inf,
                                 link_lost=self.link.lost_reason if self.link.lost.is_set() else "")
        if not verdict.ok:
            raise _Aborted(verdict.action, verdict.reason)

    def wait(self, seconds: float, until=None) -> bool:
        """Wait ``seconds`` checking the rules every 10 ms; True as soon as ``until()`` holds."""
        end = self.clock.now() + seconds
        while self.clock.now() < end:
            self.check_now()
            if until is not None and until():
                return True
            if self.clock.sleep(0.01, self.trip_event):
                self.check_now()
        return until is not None and until()

    # ---------------------------------------------------------------- the sequence
    def preflight(self):
        self.phase = "preflight"
        params = {}
        for name in ("stabilizer.controller", "flightmode.stabModeRoll", "flightmode.stabModePitch"):
            try:
                params[name] = self.link.get_param(name)
            except Exception as exc:                  # a firmware without the parameter: not a reason to refuse
                self.event(f"parameter {name} not read ({exc})")
        self.link.start_logging(self.state_blocks + self.var_blocks, self._on_block)
        self.link.set_param("kalman.resetEstimation", 1)
        self.clock.sleep(0.1)
        self.link.set_param("kalman.resetEstimation", 0)
        self.event("estimator reset (kalman.resetEstimation)")
        history: list = []
        end = self.clock.now() + self.o.converge_timeout_s
        verdict = None
        last_seq = -1
        while self.clock.now() < end:
            self.clock.sleep(0.1)
            v = self.variances.latest()
            if v is not None and v.seq != last_seq:
                history = (history + [v.values])[-10:]
                last_seq = v.seq
            s, age = self.newest()
            verdict = self.sup.preflight(s.values if s else None, age, history if len(history) >= 10 else [], params)
            if verdict.ok:
                break
        s, _ = self.newest()
        self.pad = state_from_estimate(s.values)[:3] if s is not None else np.zeros(3)
        self.event("pre-flight checks passed" if verdict and verdict.ok else f"pre-flight refused: {verdict.reason}")
        if self.cfg.thrust_map.max_thrust < self.veh.T_limit:
            self.event(f"note: the design's T_limit = {self.veh.T_limit:g} m/s² exceeds the vehicle's "
                       f"{self.cfg.thrust_map.max_thrust:.3g} m/s² at the legacy cap 60000: thrust is clipped there")
        return verdict

    def arm_and_take_off(self):
        self.phase = "arming"
        for _ in range(3):                                   # the thrust lock opens on thrust 0
            self.send(0.0, 0.0, 0.0, 0)
            self.clock.sleep(0.02)
        self.link.arm(True)
        self.link.send_notify_setpoint_stop()
        self.event("armed: zero set-points sent, thrust lock open; high-level commander enabled")
        self.phase = "takeoff"
        self.airborne = True
        self.link.takeoff(float(self.start_point[2]), self.o.takeoff_s)
        self.event(f"take-off to z = {self.start_point[2]:.3f} m in {self.o.takeoff_s:g} s")
        self.wait(self.o.takeoff_s + 0.3)
        self.link.go_to(*map(float, self.start_point), 0.0, self.o.goto_s)
        self.event(f"go to the start point {np.round(self.start_point, 3).tolist()} m in {self.o.goto_s:g} s")
        self.wait(self.o.goto_s)

        def inside():
            s, _ = self.newest()
            if s is None:
                return False
            x = state_from_estimate(s.values)
            return (np.linalg.norm(x[:3] - self.start_point) <= self.o.handover_radius
                    and np.linalg.norm(x[3:]) <= self.o.handover_speed)
        if not self.wait(self.o.handover_timeout_s, inside):
            raise _Aborted("land", f"hand-over: the vehicle did not settle within {self.o.handover_radius:g} m and "
                                   f"{self.o.handover_speed:g} m/s of the start point in {self.o.handover_timeout_s:g} s")
        self.event("inside the hand-over ball: the NMPC takes over")

    def truth(self):
        """The simulated vehicle's true state (model frame) and attitude, or None on a real one."""
        truth = getattr(self.link, "truth", None)
        if truth is None:
            return None
        x, att = truth()
        return np.r_[x[:3] - self.ref, x[3:]], att

    def send(self, roll, pitch, yawrate, thrust):
        self.last_command = (roll, pitch, yawrate, thrust)
        self.link.send_setpoint(roll, pitch, yawrate, thrust)

    def nmpc(self, ctrl: FlightController):
        self.phase = "nmpc"
        sc, o = self.sc, self.o
        steps = o.steps or sc.steps
        loop = RealTimeLoop(self.clock, self.dt, send_at=o.send_at, send_margin_s=o.send_margin_s,
                            max_consecutive_misses=o.max_consecutive_misses, stop=self.trip_event)
        s0, _ = self.newest()                    # warm-up solve at the hand-over state (output not sent)
        v0 = state_from_estimate(s0.values)
        w0 = time.perf_counter()
        ctrl.reset()
        ctrl.make_step(np.r_[v0[:3] - self.ref, v0[3:]], attitude_from_estimate(s0.values)[2])
        ctrl.reset_keeping_warm_start()
        self.event(f"warm-up solve at the hand-over state: {1e3 * (time.perf_counter() - w0):.0f} ms")
        psi_ref = [None]
        records: dict[int, dict] = {}
        sent_u: dict[int, np.ndarray] = {}
        infos: dict[int, object] = {}
        applied = {0: ctrl.pending[0].copy() if ctrl.pending else self.veh.u_e.copy()}
        max_rate = math.radians(o.yaw_max_rate_deg)
        overrun = set(o.overrun_steps)

        def measure(k, t_k):
            if self.trip is not None:
                raise StopLoop(f"{self.trip[0]}: {self.trip[1]}")
            s, age = self.newest()
            verdict = self.sup.check(s.values if s else {}, age if s else math.inf,
                                     link_lost=self.link.lost_reason if self.link.lost.is_set() else "")
            if not verdict.ok:
                self.trip = (verdict.action, verdict.reason)
                raise StopLoop(f"{verdict.action}: {verdict.reason}")
            v = s.values
            p_v = state_from_estimate(v)
            phi, theta, psi = attitude_from_estimate(v)
            if psi_ref[0] is None:
                psi_ref[0] = psi
            x = np.r_[p_v[:3] - self.ref, p_v[3:]]
            tr = self.truth()
            records[k] = {"x": x, "psi": psi, "phi": phi, "theta": theta, "v": v, "age": age, "t": t_k,
                          "truth": tr}
            return (x, psi), age

        def compute(k, m):
            x, psi = m
            if k in overrun:
                self.clock.sleep(1.2 * self.dt)
            u = ctrl.make_step(x, psi)
            infos[k] = ctrl.last
            return u

        def command(k, u):
            psi = records[k]["psi"]
            rate = yaw_rate_hold(psi, psi_ref[0], o.yaw_gain, max_rate)
            return legacy_setpoint(float(u[1]), float(u[2]), rate, self.cfg.thrust_map.command(float(u[0]))), u

        def fallback(k, why):
            last = ctrl.last                       # with delay 1, input i of the plan of step j acts over
            j = self._k_of(infos, last)            # [t_{j+1+i}, t_{j+2+i}): step k's command is input k - j
            if last is None:                       # no plan yet: the hover the controller assumes pending
                records[k]["fallback"] = True
                self.event(f"step {k}: {why}; no plan yet: hover set-point")
                return self.veh.u_e.copy()
            if j < 0 or not 0 <= k - j < len(last.u_plan):
                return None
            u = self.veh.saturate(last.u_plan[k - j])
            self.event(f"step {k}: {why}; shift action (input {k - j} of the plan of step {j})")
            records[k]["fallback"] = True
            return u

        def send(k, u):
            cmd, _ = command(k, u)
            self.send(*cmd)
            sent_u[k] = np.asarray(u, float).copy()
            applied[k + 1] = sent_u[k]

        def late(k, u):
            if k in sent_u and not np.allclose(sent_u[k], u):
                ctrl.replace_last_output(sent_u[k])
                self.event(f"step {k}: the late solve returned; the controller's pending set-point is the shift sent")

        self.event(f"NMPC: {steps} steps of {self.dt:g} s, send at {'t_k+1' if o.send_at == 'next' else 'once ready'}")
        try:
            stats, reason = loop.run(steps, measure, compute, send, fallback, late=late)
        finally:                                   # the rows also when Ctrl-C ends the loop
            self.stats = loop.stats
            self._rows(steps, loop.stats, records, infos, applied, sent_u)
        if reason is not None:
            if self.trip is not None:
                raise _Aborted(*self.trip)
            raise _Aborted("land", f"the real-time loop stopped: {reason}")

    @staticmethod
    def _k_of(infos, info) -> int:
        for k, i in infos.items():
            if i is info:
                return k
        return -1

    def _rows(self, steps, stats, records, infos, applied, sent_u):
        g = self.veh.g
        d = self.sc.design
        timings = {s.k: s for s in stats.steps}
        for k in sorted(records):
            r, info = records[k], infos.get(k)
            x_true = r["truth"][0] if r["truth"] is not None else r["x"]
            att = r["truth"][1] if r["truth"] is not None else (r["phi"], r["theta"], r["psi"])
            u_app = applied.get(k, np.full(3, np.nan))
            row = {"k": k, "t": k * self.dt, **dict(zip(STATE_COLUMNS, map(float, x_true))),
                   **dict(zip(INPUT_COLUMNS, map(float, u_app)))}
            if info is not None:
                row.update(psi=info.psi, V=info.value, terminal_value=info.terminal_value, delta=d.delta,
                           status=info.status, iterations=info.iterations,
                           action=("shift (deadline missed)" if r.get("fallback") else info.action),
                           prepare_s=info.prepare_s, solve_s=info.solve_s, total_s=info.total_s,
                           u_projection=info.u_projection)
                u_comp = info.u
            else:
                row.update(psi=r["psi"], V=np.nan, terminal_value=np.nan, delta=d.delta,
                           status="deadline missed" if r.get("fallback") else "n/a", iterations=0,
                           action="shift (deadline missed)" if r.get("fallback") else "none",
                           prepare_s=0.0, solve_s=0.0, total_s=0.0, u_projection=0.0)
                u_comp = sent_u.get(k, np.full(3, np.nan))
            row.update({f"{c}_meas": float(v) for c, v in zip(STATE_COLUMNS, r["x"])})
            row.update({f"{c}_computed": float(v) for c, v in zip(INPUT_COLUMNS, u_comp)})
            v = r["v"]
            phi, theta, psi = att
            T_est = g * (1.0 + v["stateEstimate.az"]) / max(1e-6, math.cos(r["phi"]) * math.cos(r["theta"]))
            tm = timings.get(k)
            row.update(yaw_true=psi, phi_true=phi, theta_true=theta, T_true=T_est, delay_steps=1,
                       compensated_steps=self.sc.settings.delay_steps,
                       thrust_cmd=self.cfg.thrust_map.command(float(u_app[0])) if np.isfinite(u_app[0]) else 0,
                       vbat=v["pm.vbat"], meas_age_s=r["age"],
                       wake_late_s=(tm.woke - tm.scheduled) if tm else np.nan,
                       send_late_s=(tm.sent - tm.send_scheduled) if tm else np.nan,
                       deadline_miss=bool(tm.miss) if tm else False)
            self.rows.append(row)
        if self.rows:                                        # the final state, as the simulated runs
            s, _ = self.newest()
            tr = self.truth()
            xf = tr[0] if tr is not None else np.r_[state_from_estimate(s.values)[:3] - self.ref,
                                                     state_from_estimate(s.values)[3:]]
            k = max(records) + 1
            self.rows.append({"k": k, "t": k * self.dt, **dict(zip(STATE_COLUMNS, map(float, xf))),
                              **{c: np.nan for c in INPUT_COLUMNS}, "status": "final", "action": "final",
                              "delta": d.delta, "iterations": 0, "prepare_s": 0.0, "solve_s": 0.0, "total_s": 0.0,
                              "u_projection": 0.0})

    def land(self, emergency: bool = False):
        """Hand back to the high-level commander and land; then the motors off."""
        self.phase = "landing"
        if not self.airborne:
            return
        try:
            self.link.send_notify_setpoint_stop()
            self.link.land(float(self.pad[2]), self.o.land_s)
            self.event(f"hand-back: notify-setpoint-stop, high-level land in {self.o.land_s:g} s")
            end = self.clock.now() + 1.3 * self.o.land_s + 0.2
            while self.clock.now() < end:
                self.clock.sleep(0.05)
            self.link.hl_stop()
            self.link.send_stop_setpoint()
            self.event("landed: high-level stop and stop set-point (motors off)")
        except KeyboardInterrupt:
            self.link.send_stop_setpoint()
            self.event("second Ctrl-C during the landing: stop set-point sent (motors off)")
            raise
        finally:
            self.airborne = False
            self.phase = "done"

    def result(self, outcome: str, exit_code: int, ctrl) -> FlightResult:
        summary = self.stats.summary() if self.stats is not None else {}
        return FlightResult(self.sc.name, self.sc.controller, pd.DataFrame(list(self.rows)),
                            pd.DataFrame(list(self.sample_rows)),       # a copy: the link's thread may still append
                            list(self.events), summary, outcome, exit_code,
                            backend=ctrl.backend_name if ctrl is not None else "", setup_s=ctrl.setup_s if ctrl else 0.0)


PEAK_SPEED = 35 / 16     # max of σ'(s) of the 7th-order smoothstep: peak speed = 2.19 distance / duration


def check_plan(scenario, options: FlightOptions) -> None:
    """The start point is inside the geofence and the high-level segments stay below 70 % of the
    speed limit (else the supervisor would land at once): a ParameterError naming the option."""
    start = np.asarray(options.reference, float) + scenario.x0[:3]
    _check_plan(SimpleNamespace(o=options, start_point=start))


def _check_plan(f) -> None:
    lim = f.o.limits
    if not lim.inside(f.start_point):
        raise ParameterError(f"the start point reference + x0 = {np.round(f.start_point, 3).tolist()} m is outside "
                             f"the geofence [{list(lim.fence_min)}, {list(lim.fence_max)}]")
    for what, dist, dur, opt in (("take-off", f.start_point[2], f.o.takeoff_s, "takeoff_s"),     # from a pad at z = 0
                                 ("go-to", float(np.linalg.norm(f.start_point[:2])), f.o.goto_s, "goto_s"),
                                 ("landing", f.start_point[2], f.o.land_s, "land_s")):
        peak = PEAK_SPEED * max(0.0, dist) / dur
        if peak > 0.7 * lim.speed_max:
            raise ParameterError(f"{opt}={dur:g} s: the {what} of {dist:.2f} m would peak at {peak:.2f} m/s, above "
                                 f"70 % of the speed limit {lim.speed_max:g} m/s; give it at least "
                                 f"{PEAK_SPEED * dist / (0.7 * lim.speed_max):.2f} s")


def fly(scenario, link, config: CrazyflieConfig | None = None, options: FlightOptions | None = None,
        controller: FlightController | None = None) -> FlightResult:
    """Fly ``scenario`` (a :class:`~thrust_nmpc.simulation.scenario.Scenario`) on ``link`` (module
    doc).  ``controller``: a prepared :class:`FlightController` of the scenario (its solver set up
    before the link opens); default: built here.  Ctrl-C lands and returns the result with exit code
    130 (a :class:`KeyboardInterrupt` is not raised)."""
    o = options or FlightOptions()
    cfg = config or CrazyflieConfig()
    f = _Flight(scenario, link, cfg, o)
    ctrl = controller
    if ctrl is None and not o.dry_run:
        settings = scenario.settings
        if settings.on_failure == "raise":
            settings = settings.replace(on_failure="shift")
        ctrl = FlightController(scenario.design, settings, state_constraints=scenario.state_constraints)
    _check_plan(f)
    outcome, code = "completed", EXIT_COMPLETED
    try:
        link.connect()
        f.event(f"connected to {link.uri}")
        verdict = f.preflight()
        if not verdict.ok:
            return f.result(f"refused: {verdict.reason}", EXIT_ENDED_EARLY, ctrl)
        if o.dry_run:
            f.phase = "dry-run"
            f.clock.sleep(o.dry_run_s)
            f.event(f"dry run: {len(f.sample_rows)} samples logged, motors off")
            return f.result("dry run: checks passed, motors off", EXIT_COMPLETED, ctrl)
        try:
            f.arm_and_take_off()
            f.nmpc(ctrl)
            f.event("NMPC run complete")
            f.land()
        except _Aborted as exc:
            f.event(f"supervisor: {exc.action}: {exc.reason}")
            outcome, code = f"{exc.action}: {exc.reason}", EXIT_ENDED_EARLY
            if exc.action == "stop-and-land" and link.lost.is_set():
                f.event("link lost: nothing reaches the vehicle; its watchdog levels out after 0.5 s and stops "
                        "the motors after 2 s (crazyflie-firmware supervisor.c)")
            f.land(emergency=True)
        except SolveError as exc:
            f.event(f"solve failed and the controller's policy cannot act: {exc}")
            outcome, code = f"land: {exc}", EXIT_ENDED_EARLY
            f.land(emergency=True)
        except KeyboardInterrupt:
            f.event("Ctrl-C: landing")
            outcome, code = "interrupted (Ctrl-C): landed", EXIT_INTERRUPTED
            f.land(emergency=True)
        except Exception as exc:                 # whatever went wrong in the air: land first, then report it
            log.exception("flight error")
            f.event(f"error: {exc!r}; landing")
            outcome, code = f"error: {exc}", EXIT_ENDED_EARLY
            f.land(emergency=True)
    except KeyboardInterrupt:
        f.event("Ctrl-C")
        outcome, code = "interrupted (Ctrl-C)", EXIT_INTERRUPTED
    finally:
        try:
            link.stop_logging()
        finally:
            link.close()
    return f.result(outcome, code, ctrl)
