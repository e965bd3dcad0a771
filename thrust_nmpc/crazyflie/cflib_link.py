"""The link to a real Crazyflie through cflib (optional extra ``crazyflie``: ``pip install
'thrust_nmpc[crazyflie]'``), behind :class:`~.link.CrazyflieLink`.

Every call is cflib's own: ``Crazyflie.open_link`` (waits for ``fully_connected``: the log and
parameter tables fetched and every parameter read), ``param.get_value``/``set_value``, ``LogConfig``
blocks added with ``log.add_config`` and started (their ``data_received_cb`` gives the firmware's
millisecond timestamp; the station stamps the arrival with its own clock),
``commander.send_setpoint`` (the legacy set-point, port 3), ``send_notify_setpoint_stop`` and
``send_stop_setpoint`` (port 7), ``high_level_commander.takeoff/go_to/land/stop`` (port 8; take-off
and landing keep the current yaw) and ``supervisor.send_arming_request``.  cflib's
``connection_lost`` marks the link lost.  The wire format of these calls is checked against the
firmware's decoders in ``tests/test_crazyflie.py`` (cflib driven over the emulated firmware of
:mod:`.emulator`).
"""

from __future__ import annotations

import threading

from ..errors import ParameterError
from .link import CrazyflieLink, LinkError

__all__ = ["CflibLink", "require_cflib", "INSTALL_HINT"]

INSTALL_HINT = "pip install 'thrust_nmpc[crazyflie]' (or: pip install cflib)"


def require_cflib():
    """cflib's ``crtp`` module; a ParameterError saying how to install cflib when it is missing."""
    try:
        import cflib.crtp
        from cflib.crazyflie import Crazyflie  # noqa: F401
    except ImportError as exc:
        raise ParameterError(f"flying a Crazyflie (--uri) needs the optional package cflib, which cannot be "
                             f"imported ({exc}); install it with {INSTALL_HINT}") from None
    return cflib.crtp


class CflibLink(CrazyflieLink):
    """A Crazyflie at ``uri`` through cflib (module doc)."""

    def __init__(self, clock, uri: str):
        super().__init__(clock)
        self.uri = uri
        self.cf = None
        self._configs = []

    def connect(self, timeout: float = 10.0) -> None:
        crtp = require_cflib()
        from cflib.crazyflie import Crazyflie
        if not crtp.CLASSES:
            crtp.init_drivers()
        self.cf = Crazyflie(rw_cache=None)
        done, failed = threading.Event(), []
        self.cf.fully_connected.add_callback(lambda uri: done.set())
        self.cf.connection_failed.add_callback(lambda uri, msg: (failed.append(msg), done.set()))
        self.cf.connection_lost.add_callback(lambda uri, msg: self.mark_lost(str(msg)))
        self.cf.open_link(self.uri)
        if not done.wait(timeout):
            self.close()
            raise LinkError(f"{self.uri}: no Crazyflie answered within {timeout:g} s (is it on, on this channel "
                            "and address, and the radio dongle plugged in?)")
        if failed:
            self.close()
            raise LinkError(f"{self.uri}: cannot connect: {str(failed[0]).splitlines()[0]}")

    def close(self) -> None:
        if self.cf is not None:
            try:
                self.cf.close_link()
            finally:
                self.cf = None

    def _need(self):
        if self.cf is None:
            raise LinkError("the link is not open")
        return self.cf

    def get_param(self, name: str) -> str:
        return str(self._need().param.get_value(name, timeout=5))

    def set_param(self, name: str, value) -> None:
        self._need().param.set_value(name, value)

    def start_logging(self, blocks, on_block) -> None:
        from cflib.crazyflie.log import LogConfig
        cf = self._need()
        for b in blocks:
            lc = LogConfig(name=b.name, period_in_ms=b.period_ms)
            for v in b.variables:
                lc.add_variable(v.name, v.ctype)
            try:
                cf.log.add_config(lc)
            except (KeyError, AttributeError) as exc:
                raise LinkError(f"log block {b.name}: {exc} (is the Kalman estimator in this firmware?)") from None
            lc.data_received_cb.add_callback(
                lambda ts, data, conf: on_block(conf.name, data, ts, self.clock.now()))
            lc.start()
            self._configs.append(lc)

    def stop_logging(self) -> None:
        for lc in self._configs:
            try:
                lc.stop()
                lc.delete()
            except Exception:                    # the link may already be gone
                pass
        self._configs = []

    def send_setpoint(self, roll, pitch, yawrate, thrust) -> None:
        if self.cf is not None:
            self.cf.commander.send_setpoint(roll, pitch, yawrate, int(thrust))

    def send_notify_setpoint_stop(self) -> None:
        if self.cf is not None:
            self.cf.commander.send_notify_setpoint_stop()

    def send_stop_setpoint(self) -> None:
        if self.cf is not None:
            self.cf.commander.send_stop_setpoint()

    def takeoff(self, height, duration) -> None:
        self._need().high_level_commander.takeoff(float(height), float(duration), yaw=None)

    def go_to(self, x, y, z, yaw, duration) -> None:
        self._need().high_level_commander.go_to(float(x), float(y), float(z), float(yaw), float(duration))

    def land(self, height, duration) -> None:
        if self.cf is not None:
            self.cf.high_level_commander.land(float(height), float(duration), yaw=None)

    def hl_stop(self) -> None:
        if self.cf is not None:
            self.cf.high_level_commander.stop()

    def arm(self, armed: bool) -> None:
        cf = self._need()
        sup = getattr(cf, "supervisor", None)
        (sup if sup is not None else cf.platform).send_arming_request(bool(armed))
