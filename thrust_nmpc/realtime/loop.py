"""A periodic control loop on a clock, with a deadline per step: measure at t_k, compute, send.

:class:`RealTimeLoop` runs any plant with a clock (the Crazyflie's link, a simulator) through four
callables::

    measure(k, t)      -> measurement (or raise StopLoop(reason))       at t_k = t_0 + kΔt
    compute(k, m)      -> command                                       in a worker thread
    fallback(k, why)   -> command, or None (then raise StopLoop)        when compute misses its deadline
    send(k, command)                                                    at the send instant

**When the command is sent** (``send_at``):

* ``"next"`` (default): at t_{k+1}, just before the measurement of step k+1 — Section VII-A's
  one-step delay: the input computed from x_k acts from t_{k+1}.  The flight designs predict exactly
  this delay (``delay_steps = 1``: the controller solves from the state predicted one period ahead
  through its own pending set-point), and the delay does not depend on how long the solve took.
* ``"asap"``: as soon as ``compute`` returns.  The delay is then the solve time plus the link's
  latency, a fraction of Δt that changes from step to step; a design for it must model a fractional
  input delay τ ∈ (0, Δt) (the prediction model integrated over τ with the old input, then Δt − τ
  with the new one) — the package's designs model whole periods only, so ``"asap"`` with a
  ``delay_steps = 1`` design applies every input up to Δt early and with ``delay_steps = 0`` late.

**Deadlines.**  ``compute`` runs in a worker thread; the loop waits for it until the deadline
(t_{k+1} − ``send_margin_s`` for ``"next"``; t_k + ``budget_s`` for ``"asap"``).  A miss calls
``fallback(k, why)`` (the flight sends the NMPC's ``shift`` action: the next input of the last
converged plan) and sends that on time; the late result is handed to ``late(k, command)`` when it
comes, and steps whose worker is still busy are misses too.  ``max_consecutive_misses`` misses in a
row stop the loop (``StopLoop``).

**Statistics** (:class:`LoopStats`, one :class:`StepTiming` per step): the lateness of each wake-up
and of each send against its schedule, the period jitter (send-to-send interval − Δt), the
measurement's age (the loop's time at t_k minus the arrival of the newest sample), the compute time,
and the misses.  Times come from the loop's clock (:mod:`.clock`).
"""

from __future__ import annotations

import gc
import logging
import math
import queue
import sys
import threading
from dataclasses import dataclass, field

import numpy as np

from .. import checks
from ..errors import ThrustNMPCError

log = logging.getLogger(__name__)

__all__ = ["RealTimeLoop", "LoopStats", "StepTiming", "StopLoop", "SEND_POLICIES", "percentiles"]

SEND_POLICIES = ("next", "asap")


class StopLoop(ThrustNMPCError):
    """Raised by a callable (or the loop) to end the loop; ``str()`` says why."""


@dataclass
class StepTiming:
    k: int
    scheduled: float
    woke: float
    measured_age: float = float("nan")
    compute_s: float = float("nan")
    sent: float = float("nan")
    send_scheduled: float = float("nan")
    miss: bool = False
    why: str = ""


def percentiles(values, qs=(50, 99, 100)) -> list[float]:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], float)
    if not v.size:
        return [float("nan")] * len(qs)
    return [float(np.percentile(v, q)) for q in qs]


@dataclass
class LoopStats:
    """Per-step timings of one run (module doc) and their summary."""

    period: float
    steps: list = field(default_factory=list)

    @property
    def misses(self) -> int:
        return sum(s.miss for s in self.steps)

    def jitter(self) -> list[float]:
        """|send-to-send interval − Δt| [s] between consecutive sends."""
        sends = [s.sent for s in self.steps if math.isfinite(s.sent)]
        return [abs(b - a - self.period) for a, b in zip(sends, sends[1:])]

    def send_lateness(self) -> list[float]:
        return [s.sent - s.send_scheduled for s in self.steps if math.isfinite(s.sent)]

    def wake_lateness(self) -> list[float]:
        return [s.woke - s.scheduled for s in self.steps]

    def summary(self) -> dict:
        """p50 / p99 / max of each timing [ms], the step count and the misses."""
        out = {"steps": len(self.steps), "deadline_misses": self.misses, "period_ms": 1e3 * self.period}
        for name, vals in (("jitter", self.jitter()), ("send_late", self.send_lateness()),
                           ("wake_late", self.wake_lateness()),
                           ("measurement_age", [s.measured_age for s in self.steps]),
                           ("compute", [s.compute_s for s in self.steps])):
            p50, p99, mx = percentiles(vals)
            out.update({f"{name}_p50_ms": 1e3 * p50, f"{name}_p99_ms": 1e3 * p99, f"{name}_max_ms": 1e3 * mx})
        return out


class _Worker:
    """One thread that runs ``compute`` calls one at a time (``t_end``: the clock's time at the end)."""

    def __init__(self, clock):
        self.clock = clock
        self.jobs: queue.Queue = queue.Queue()
        self.busy = threading.Event()
        self.thread = threading.Thread(target=self._run, name="realtime-compute", daemon=True)
        self.thread.start()

    def _run(self):
        while True:
            job = self.jobs.get()
            if job is None:
                return
            fn, box, done = job
            try:
                box["value"] = fn()
            except BaseException as exc:          # handed to the loop's thread
                box["error"] = exc
            box["t_end"] = self.clock.now()
            self.busy.clear()
            done.set()

    def submit(self, fn):
        box, done = {}, threading.Event()
        self.busy.set()
        self.jobs.put((fn, box, done))
        return box, done

    def close(self):
        self.jobs.put(None)


class RealTimeLoop:
    """The loop (module doc)."""

    def __init__(self, clock, period: float, *, send_at: str = "next", send_margin_s: float = 0.005,
                 budget_s: float | None = None, max_consecutive_misses: int = 3, stop: threading.Event | None = None,
                 switch_interval_s: float | None = 5e-4):
        self.clock = clock
        self.period = checks.number("period", period, low=0.0, low_open=True)
        self.send_at = checks.choice("send_at", send_at, SEND_POLICIES)
        self.send_margin_s = checks.number("send_margin_s", send_margin_s, low=0.0, high=period, high_open=True)
        self.budget_s = (period - self.send_margin_s) if budget_s is None else \
            checks.number("budget_s", budget_s, low=0.0, low_open=True, high=period)
        self.max_consecutive_misses = checks.integer("max_consecutive_misses", max_consecutive_misses, low=1)
        self.stop = stop or threading.Event()
        self.switch_interval_s = switch_interval_s
        self.stats = LoopStats(self.period)

    def run(self, steps: int | None, measure, compute, send, fallback, late=None, on_step=None,
            t0: float | None = None) -> tuple[LoopStats, str | None]:
        """Run ``steps`` steps (None: until a callable raises :class:`StopLoop` or ``stop`` is set);
        returns the statistics and why it stopped (None: all steps done).  Ctrl-C propagates (the
        caller lands the vehicle); the worker thread is left to finish its call."""
        stats = self.stats = LoopStats(self.period)
        worker = _Worker(self.clock)
        pending = None                  # (k, box, done) of a compute that missed its deadline
        prev_switch = sys.getswitchinterval()
        if self.switch_interval_s:      # the loop's thread gets the GIL back quickly from the worker
            sys.setswitchinterval(self.switch_interval_s)
        gc.freeze()                     # what exists now (solvers, models) is never scanned again:
        #                                 no full collection over it pauses a tick
        dt = self.period
        start = self.clock.now() if t0 is None else t0
        outbox = None                   # (k, command) to send at the next tick ("next")
        misses_in_row, reason, k = 0, None, 0
        try:
            while steps is None or k < steps:
                t_k = start + k * dt
                if self.clock.sleep_until(t_k, self.stop):
                    reason = "stopped"
                    break
                timing = StepTiming(k, t_k, self.clock.now())
                if outbox is not None:                       # the previous step's command, at t_k
                    send(outbox[0], outbox[1])
                    prev = stats.steps[-1]
                    prev.sent, prev.send_scheduled = self.clock.now(), t_k
                    outbox = None
                if on_step is not None:
                    on_step(k)
                m, age = measure(k, t_k)
                timing.measured_age = age
                if pending is not None and pending[2].is_set():
                    self._finish_late(pending, late)
                    pending = None
                if pending is not None:                      # the worker still runs an older step
                    cmd = self._fallback(fallback, k, "the previous solve is still running")
                    timing.miss, timing.why = True, "busy"
                else:
                    c0 = self.clock.now()
                    box, done = worker.submit(lambda m=m, k=k: compute(k, m))
                    deadline = (t_k + dt - self.send_margin_s) if self.send_at == "next" else (t_k + self.budget_s)
                    self.clock.sleep_until(deadline, done)
                    if done.is_set():
                        timing.compute_s = box["t_end"] - c0
                        if "error" in box:
                            raise box["error"]
                        cmd = box["value"]
                    else:
                        why = f"compute missed its deadline ({1e3 * (self.clock.now() - t_k):.1f} ms after t_k)"
                        cmd = self._fallback(fallback, k, why)
                        timing.miss, timing.why = True, "overrun"
                        pending = (k, box, done)
                misses_in_row = misses_in_row + 1 if timing.miss else 0
                stats.steps.append(timing)
                if misses_in_row >= self.max_consecutive_misses:
                    raise StopLoop(f"{misses_in_row} deadline misses in a row")
                if self.send_at == "next":
                    outbox = (k, cmd)
                else:
                    send(k, cmd)
                    timing.sent, timing.send_scheduled = self.clock.now(), t_k + (timing.compute_s if
                                                                                  math.isfinite(timing.compute_s) else 0)
                k += 1
            else:
                if outbox is not None:                       # the last command, at t_N
                    if not self.clock.sleep_until(start + k * dt, self.stop):
                        send(outbox[0], outbox[1])
                        stats.steps[-1].sent, stats.steps[-1].send_scheduled = self.clock.now(), start + k * dt
        except StopLoop as exc:
            reason = str(exc)
        finally:
            sys.setswitchinterval(prev_switch)
            gc.unfreeze()
            worker.close()
        if pending is not None and (pending[2].is_set() or self.clock.sleep_until(self.clock.now() + 2 * dt, pending[2])):
            self._finish_late(pending, late)
        return stats, reason

    @staticmethod
    def _fallback(fallback, k, why):
        cmd = fallback(k, why)
        if cmd is None:
            raise StopLoop(f"step {k}: {why}, and no fallback command is left")
        log.warning("step %d: %s; sending the fallback command", k, why)
        return cmd

    @staticmethod
    def _finish_late(pending, late):
        k, box, _ = pending
        if late is not None and "value" in box:
            late(k, box["value"])
