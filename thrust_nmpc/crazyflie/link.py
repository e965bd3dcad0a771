"""The link to a Crazyflie: what the station may ask of a vehicle, whatever carries it.

:class:`CrazyflieLink` is the interface; :class:`~thrust_nmpc.crazyflie.cflib_link.CflibLink` carries
it over cflib (radio, USB, ...), :class:`~thrust_nmpc.crazyflie.sim_link.SimulatedLink` to the
simulated Crazyflie (rotorpy on the wall clock, with latency, log jitter and packet loss).  The
station's flight (:mod:`thrust_nmpc.station.flight`) only talks to this interface.

Every command is the firmware's own: the legacy roll/pitch/yaw-rate/thrust set-point (port 3, in
the units and signs of :mod:`.conventions`), the generic stop set-point and the notify-setpoint-stop
meta command (port 7), the high-level commander's take-off, go-to, land and stop (port 8), parameter
writes and reads, log blocks (port 5), and the supervisor's arming request.  The state estimate
streams in through :meth:`CrazyflieLink.start_logging` as blocks stamped with the link's clock at
arrival.  A lost link sets :attr:`CrazyflieLink.lost` (an event) and :attr:`lost_reason`; commands
sent on a lost link are dropped (they cannot reach the vehicle).
"""

from __future__ import annotations

import threading
from abc import ABC, abstractmethod

from ..errors import ThrustNMPCError

__all__ = ["CrazyflieLink", "LinkError"]


class LinkError(ThrustNMPCError):
    """The link cannot be opened or was lost."""


class CrazyflieLink(ABC):
    """The interface (module doc).  ``clock`` stamps arrivals (:mod:`thrust_nmpc.realtime.clock`)."""

    uri: str = ""

    def __init__(self, clock):
        self.clock = clock
        self.lost = threading.Event()
        self.lost_reason = ""

    def mark_lost(self, reason: str) -> None:
        if not self.lost.is_set():
            self.lost_reason = reason
            self.lost.set()

    # -------------------------------------------------------------- connection
    @abstractmethod
    def connect(self, timeout: float = 10.0) -> None:
        """Open the link and fetch what the vehicle declares (log and parameter tables); a
        :class:`LinkError` saying why when it cannot."""

    @abstractmethod
    def close(self) -> None:
        """Stop logging and close (idempotent)."""

    # -------------------------------------------------------------- parameters and logs
    @abstractmethod
    def get_param(self, name: str) -> str: ...

    @abstractmethod
    def set_param(self, name: str, value) -> None: ...

    @abstractmethod
    def start_logging(self, blocks, on_block) -> None:
        """Start the log blocks (:class:`~.log_blocks.LogBlock`); ``on_block(block_name, values,
        firmware_ms, arrival)`` is called from the link's thread for each packet that arrives."""

    @abstractmethod
    def stop_logging(self) -> None: ...

    # -------------------------------------------------------------- commands
    @abstractmethod
    def send_setpoint(self, roll: float, pitch: float, yawrate: float, thrust: int) -> None:
        """cflib's legacy ``send_setpoint`` arguments (:func:`.conventions.legacy_setpoint`)."""

    @abstractmethod
    def send_notify_setpoint_stop(self) -> None:
        """Let lower-priority set-points (the high-level commander) take over again."""

    @abstractmethod
    def send_stop_setpoint(self) -> None:
        """The generic stop set-point: the motors stop at once (on the ground, or as a kill switch)."""

    @abstractmethod
    def takeoff(self, height: float, duration: float) -> None: ...

    @abstractmethod
    def go_to(self, x: float, y: float, z: float, yaw: float, duration: float) -> None: ...

    @abstractmethod
    def land(self, height: float, duration: float) -> None: ...

    @abstractmethod
    def hl_stop(self) -> None: ...

    @abstractmethod
    def arm(self, armed: bool) -> None:
        """The supervisor's arming request (firmware built with ``CONFIG_MOTORS_REQUIRE_ARMING``;
        harmless otherwise)."""
