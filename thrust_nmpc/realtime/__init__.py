"""Loops that run on time: clocks (:mod:`.clock`: the wall clock, a faster or slower one for tests)
and the periodic loop with deadlines and its statistics (:mod:`.loop`), for any plant with a clock."""

from .._lazy import lazy_exports

_EXPORTS = {"Clock": ".clock", "WallClock": ".clock", "ScaledClock": ".clock",
            "RealTimeLoop": ".loop", "LoopStats": ".loop", "StopLoop": ".loop"}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
