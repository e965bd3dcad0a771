"""Flying from the station computer: the safety supervisor's rules (:mod:`.supervisor`) and the
flight itself (:mod:`.flight`: connect, check, take off, hand over to the NMPC on the real-time
loop, hand back, land, log)."""

from .._lazy import lazy_exports

_EXPORTS = {"SafetyLimits": ".supervisor", "Supervisor": ".supervisor",
            "FlightOptions": ".flight", "FlightResult": ".flight", "FlightController": ".flight", "fly": ".flight"}
__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
