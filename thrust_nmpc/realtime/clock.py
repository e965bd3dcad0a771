"""Clocks for loops that run on time: the wall clock, or a faster-than-real-time one for tests.

A clock has ``now()`` [s, monotonic, from its own origin], ``sleep_until(t, event=None)`` (returns
early, True, when ``event`` is set) and ``scale`` (simulated seconds per wall second).  Everything
that runs on time — the real-time loop (:mod:`.loop`), the simulated Crazyflie and its link — takes
its time from one clock object, so that a :class:`ScaledClock` speeds the whole flight up alike
(for tests whose subject is not the timing itself; the timing is measured on :class:`WallClock`).
A :class:`SimulationClock` is the time of a simulation that drives it (``driven = True``: the
simulated Crazyflie advances it after each step), at most ``max_speed`` times real time and as fast
as the machine allows: a busy machine slows the whole flight down instead of letting the simulation
fall behind its clock.
"""

from __future__ import annotations

import threading
import time

from .. import checks

__all__ = ["Clock", "WallClock", "ScaledClock", "SimulationClock"]


class Clock:
    """The wall clock scaled by ``scale`` (1: real time)."""

    driven = False

    def __init__(self, scale: float = 1.0):
        self.scale = checks.number("clock scale", scale, low=0.0, low_open=True)
        self._t0 = time.monotonic()

    def now(self) -> float:
        return (time.monotonic() - self._t0) * self.scale

    def sleep(self, seconds: float, event: threading.Event | None = None) -> bool:
        return self.sleep_until(self.now() + seconds, event)

    def sleep_until(self, t: float, event: threading.Event | None = None) -> bool:
        """Sleep until ``now() >= t``; True when ``event`` was set first (then returns at once)."""
        while True:
            remaining = (t - self.now()) / self.scale
            if remaining <= 0:
                return bool(event is not None and event.is_set())
            if event is not None:
                if event.wait(remaining):
                    return True
            else:
                time.sleep(remaining)


class WallClock(Clock):
    """Real time."""

    def __init__(self):
        super().__init__(1.0)


class ScaledClock(Clock):
    """``scale`` simulated seconds per wall second (e.g. 4: a 10 s flight in 2.5 s)."""


class SimulationClock(Clock):
    """The time of the simulation that advances it (module doc); ``scale`` is nominal (1)."""

    driven = True

    def __init__(self, max_speed: float = 4.0):
        super().__init__(1.0)
        self.max_speed = checks.number("max_speed", max_speed, low=0.0, low_open=True)
        self._t = 0.0
        self._cv = threading.Condition()

    def now(self) -> float:
        return self._t

    def advance(self, t: float) -> None:
        """The simulation's time is now ``t`` (the driver's call)."""
        with self._cv:
            self._t = float(t)
            self._cv.notify_all()

    def sleep_until(self, t: float, event: threading.Event | None = None) -> bool:
        with self._cv:
            while self._t < t:
                if event is not None and event.is_set():
                    return True
                self._cv.wait(0.002)
        return bool(event is not None and event.is_set())
