"""The Crazyflie firmware's side of CRTP, emulated for cflib: a cflib link driver (``emulated://NAME``)
that answers what cflib's connection asks and decodes what it sends the way the firmware does
(:mod:`.firmware`).

cflib opens a link by asking the link service for the firmware's magic string and the platform for
its protocol version, then fetches the log table of contents (port 5, TOC v2), the memories (port 4)
and the parameter table of contents (port 2), and reads every parameter; the emulator answers each
as the firmware does (crazyflie-firmware ``src/modules/src/log.c``, ``param_logic.c``,
``platformservice.c``, ``crtpservice.c``, ``mem.c``) for the variables and parameters the station
uses.  Afterwards it decodes the commander's packets (ports 3, 7, 8) with the firmware's struct
layouts and hands each to its **target** as the same command tuples the simulated link uses
(``("legacy", roll, pitch_as_packed, yaw_as_packed, thrust)``, ``("notify_stop",)``, ``("stop",)``,
``("takeoff", None, None, z, yaw, duration)``, ...), keeps every raw packet in :attr:`EmulatedFirmware.sent`
(what cflib put on the wire), creates and starts log blocks (``E2BIG`` when a block exceeds
``LOG_MAX_LEN``, as the firmware), and sends log data packets built as ``logRunBlock`` builds them.

The target is a :class:`RecordingTarget` (the wire-format tests) or a
:class:`~.simulator.SimulatedCrazyflie` (cflib's whole stack over the simulated vehicle).
:func:`register` adds the driver to cflib's driver list (``cflib.crtp.CLASSES``).
"""

from __future__ import annotations

import queue
import struct
import threading
import zlib

from .firmware import (CRTP_MAX_DATA_SIZE, LOG_MAX_LEN, LOG_TYPE_ID, PORT, decode_generic, decode_high_level,
                       decode_legacy_setpoint, decode_log_control, encode_log_data, split_header)
from .log_blocks import CONVERGENCE_VARIABLES, STATE_VARIABLES

__all__ = ["EmulatedFirmware", "RecordingTarget", "register", "PARAMETERS", "PROTOCOL_VERSION"]

#: crtp.h CRTP_PROTOCOL_VERSION of the firmware read for this module
PROTOCOL_VERSION = 12
#: the parameters the station reads or writes: name -> (cflib/param.h type byte, value)
PARAMETERS = {"stabilizer.controller": (0x08, 1), "stabilizer.estimator": (0x08, 2),
              "kalman.resetEstimation": (0x08, 0), "flightmode.stabModeRoll": (0x08, 1),
              "flightmode.stabModePitch": (0x08, 1), "flightmode.stabModeYaw": (0x08, 0)}
_PARAM_FMT = {0x08: "<B", 0x09: "<H", 0x0A: "<I", 0x00: "<b", 0x01: "<h", 0x02: "<i", 0x06: "<f"}
LOG_VARIABLES = tuple(dict.fromkeys(v.name for v in STATE_VARIABLES + CONVERGENCE_VARIABLES))
ENOENT, E2BIG = 2, 7


class RecordingTarget:
    """A vehicle that records what it is told: ``commands`` = [(arrival, command tuple)]."""

    def __init__(self):
        self.commands = []
        self.emit = None
        self.t = 0.0

    def deliver(self, arrival, command):
        self.commands.append((arrival, command))

    def start(self):
        pass

    def stop(self):
        pass


class EmulatedFirmware:
    """The firmware's CRTP answers (module doc) for one link; ``target`` receives the commands."""

    def __init__(self, target=None, clock=None):
        self.target = target if target is not None else RecordingTarget()
        self.clock = clock
        self.sent: list[tuple[int, int, bytes]] = []          # (port, channel, data) cflib sent
        self.commands: list[tuple[float, tuple]] = []         # the decoded commands handed to the target
        self.incoming: queue.Queue = queue.Queue()            # (header, data) to cflib
        self.log_toc = [(LOG_TYPE_ID["float"], n) for n in LOG_VARIABLES]
        self.param_toc = list(PARAMETERS)
        self.params = {n: v for n, (_, v) in PARAMETERS.items()}
        self.blocks: dict[int, dict] = {}
        self.errors: list[str] = []
        self._lock = threading.Lock()
        if hasattr(self.target, "emit"):
            self.target.emit = self._emit
        self._deliver = self.target.deliver
        self.target_deliver = self._record

    def _record(self, now, command):
        self.commands.append((now, command))
        self._deliver(now, command)

    # ---------------------------------------------------------------- to cflib
    def _reply(self, port: int, channel: int, data: bytes) -> None:
        if len(data) > CRTP_MAX_DATA_SIZE:
            raise ValueError(f"emulated firmware packet of {len(data)} bytes > {CRTP_MAX_DATA_SIZE}")
        self.incoming.put(((port << 4) | 0x0C | channel, bytes(data)))

    def _emit(self, values: dict, firmware_ms: int) -> None:
        """The target's log tick: one data packet per started block whose period has come."""
        with self._lock:
            blocks = [(i, b) for i, b in self.blocks.items() if b["started"]]
        for i, b in blocks:
            if (firmware_ms // 10) % max(1, b["period_ms"] // 10):
                continue
            vals = [(t, values[self.log_toc[vid][1]]) for t, vid in b["ops"]]
            self.incoming.put(((PORT["log"] << 4) | 0x0C | 2, encode_log_data(i, firmware_ms, vals)))

    # ---------------------------------------------------------------- from cflib
    def receive(self, header: int, data: bytes) -> None:
        port, channel = split_header(header)
        data = bytes(data)
        self.sent.append((port, channel, data))
        now = self.clock.now() if self.clock is not None else 0.0
        try:
            handler = {PORT["link"]: self._link, PORT["platform"]: self._platform, PORT["log"]: self._log,
                       PORT["param"]: self._param, PORT["mem"]: self._mem, PORT["setpoint"]: self._setpoint,
                       PORT["setpoint_generic"]: self._generic, PORT["setpoint_hl"]: self._high_level,
                       PORT["supervisor"]: self._supervisor}.get(port)
            if handler is not None:
                handler(channel, data, now)
        except Exception as exc:                 # a malformed packet: record it, as the tests check none
            self.errors.append(f"port {port} channel {channel} {data.hex()}: {exc!r}")

    def _link(self, channel, data, now):
        if channel == 1:                          # LINKSERVICE_SOURCE: the magic string (crtpservice.c)
            self._reply(PORT["link"], 1, b"Bitcraze Crazyflie")
        elif channel == 0:                        # echo
            self._reply(PORT["link"], 0, data)

    def _platform(self, channel, data, now):
        if channel == 1 and data[:1] == b"\x00":  # VERSION_COMMAND / getProtocolVersion
            self._reply(PORT["platform"], 1, bytes([0, PROTOCOL_VERSION]))
        elif channel == 0 and data[:1] == b"\x01":
            self.target_deliver(now, ("arm", bool(data[1])))

    def _toc(self, port, data, items, element):
        cmd = data[0]
        if cmd == 3:                              # TOC info v2: count (uint16), CRC (uint32), limits
            crc = zlib.crc32(repr(items).encode()) & 0xFFFFFFFF
            self._reply(port, 0, bytes([3]) + struct.pack("<HI", len(items), crc) + bytes([16, 128]))
        elif cmd == 2:                            # TOC item v2: id (uint16), type, group\0name\0
            (ident,) = struct.unpack("<H", data[1:3])
            if ident < len(items):
                self._reply(port, 0, bytes([2]) + struct.pack("<H", ident) + element(items[ident]))

    def _log(self, channel, data, now):
        if channel == 0:
            self._toc(PORT["log"], data, self.log_toc,
                      lambda it: bytes([it[0]]) + b"\x00".join(p.encode() for p in it[1].split(".")) + b"\x00")
            return
        if channel != 1:
            return
        cmd, f = decode_log_control(data)
        if cmd == "reset":
            with self._lock:
                self.blocks.clear()
            self._reply(PORT["log"], 1, bytes([5, 0, 0]))
        elif cmd in ("create_v2", "append_v2"):
            block = f["block"]
            with self._lock:
                if cmd == "create_v2":
                    self.blocks[block] = {"ops": [], "period_ms": 0, "started": False}
                b = self.blocks.get(block)
                status = 0
                if b is None:
                    status = ENOENT
                else:
                    for t, vid in f["ops"]:
                        size = sum(_size(x) for x, _ in b["ops"])
                        if vid >= len(self.log_toc):
                            status = ENOENT
                            break
                        if size + _size(t) > LOG_MAX_LEN:
                            status = E2BIG
                            break
                        b["ops"].append((t, vid))
            self._reply(PORT["log"], 1, bytes([data[0], block, status]))
        elif cmd in ("start", "start_v2"):
            with self._lock:
                b = self.blocks.get(f["block"])
                if b is not None:
                    b["period_ms"], b["started"] = f["period_ms"], True
            self._reply(PORT["log"], 1, bytes([data[0], f["block"], 0 if b is not None else ENOENT]))
        elif cmd in ("stop", "delete"):
            with self._lock:
                b = self.blocks.get(f["block"])
                if b is not None:
                    b["started"] = False
                    if cmd == "delete":
                        del self.blocks[f["block"]]
            self._reply(PORT["log"], 1, bytes([data[0], f["block"], 0 if b is not None else ENOENT]))

    def _param(self, channel, data, now):
        if channel == 0:
            self._toc(PORT["param"], data, self.param_toc,
                      lambda n: bytes([PARAMETERS[n][0]]) + b"\x00".join(p.encode() for p in n.split(".")) + b"\x00")
        elif channel == 1:                        # read: [id (uint16), status 0, value] (param_logic.c)
            (ident,) = struct.unpack("<H", data[:2])
            name = self.param_toc[ident]
            fmt = _PARAM_FMT[PARAMETERS[name][0]]
            self._reply(PORT["param"], 1, data[:2] + b"\x00" + struct.pack(fmt, self.params[name]))
        elif channel == 2:                        # write: [id (uint16), value]; answered with the same
            (ident,) = struct.unpack("<H", data[:2])
            name = self.param_toc[ident]
            (value,) = struct.unpack(_PARAM_FMT[PARAMETERS[name][0]], data[2:])
            self.params[name] = value
            self.target_deliver(now, ("param", name, value))
            self._reply(PORT["param"], 2, data)

    def _supervisor(self, channel, data, now):
        if channel == 1 and data[:1] == b"\x01":  # crtp_supervisor.c: CMD_ARM_SYSTEM, doArm = data[1]
            self.target_deliver(now, ("arm", bool(data[1])))

    def _mem(self, channel, data, now):
        if channel == 0 and data[:1] == b"\x01":  # CMD_INFO_NBR: no memories
            self._reply(PORT["mem"], 0, bytes([1, 0]))

    def _setpoint(self, channel, data, now):
        if channel == 0:
            s = decode_legacy_setpoint(data)
            self.target_deliver(now, ("legacy", s.roll, s.pitch, s.yaw, s.thrust))

    def _generic(self, channel, data, now):
        kind, f = decode_generic(channel, data)
        if kind == "notify_setpoint_stop":
            self.target_deliver(now, ("notify_stop",))
        elif kind == "stop":
            self.target_deliver(now, ("stop",))
        elif kind == "manual":
            self.target_deliver(now, ("manual", f))

    def _high_level(self, channel, data, now):
        name, f = decode_high_level(data)
        if name in ("takeoff", "land"):
            yaw = None if f["use_current_yaw"] else f["yaw"]
            self.target_deliver(now, (name, None, None, f["height"], yaw, f["duration"]))
        elif name == "go_to":
            self.target_deliver(now, ("go_to", f["x"], f["y"], f["z"], f["yaw"], f["duration"]))
        elif name == "stop":
            self.target_deliver(now, ("hl_stop",))
        self._reply(PORT["setpoint_hl"], channel, bytes([data[0], 0, 0, 0]))


def _size(type_id: int) -> int:
    from .firmware import LOG_TYPES
    return LOG_TYPES[type_id][2]


#: firmwares by URI name, for the driver (set by the code that registers them)
FIRMWARES: dict[str, EmulatedFirmware] = {}


def register(name: str, firmware: EmulatedFirmware) -> str:
    """Make ``emulated://NAME`` reach ``firmware`` through cflib (its driver added to
    ``cflib.crtp.CLASSES`` once); returns the URI."""
    import cflib.crtp
    driver = _driver_class()
    if driver not in cflib.crtp.CLASSES:
        cflib.crtp.CLASSES.insert(0, driver)
    FIRMWARES[name] = firmware
    return f"emulated://{name}"


_DRIVER = None


def _driver_class():
    global _DRIVER
    if _DRIVER is not None:
        return _DRIVER
    from cflib.crtp.crtpdriver import CRTPDriver
    from cflib.crtp.crtpstack import CRTPPacket
    from cflib.crtp.exceptions import WrongUriType

    class EmulatedDriver(CRTPDriver):
        """cflib link driver for ``emulated://NAME`` (module doc)."""

        def __init__(self):
            super().__init__()
            self.needs_resending = False
            self.fw = None

        def connect(self, uri, radio_link_statistics_callback, link_error_callback):
            if not uri.startswith("emulated://"):
                raise WrongUriType("not an emulated Crazyflie")
            name = uri[len("emulated://"):]
            if name not in FIRMWARES:
                raise WrongUriType(f"no emulated Crazyflie named {name!r}")
            self.fw = FIRMWARES[name]

        def send_packet(self, pk):
            self.fw.receive(pk.header, bytes(pk.data))

        def receive_packet(self, wait=0):
            try:
                header, data = self.fw.incoming.get(timeout=wait if wait and wait > 0 else None) if wait != 0 \
                    else self.fw.incoming.get_nowait()
            except queue.Empty:
                return None
            return CRTPPacket(header, data)

        def get_status(self):
            return "emulated"

        def get_name(self):
            return "emulated"

        def scan_interface(self, address=None):
            return [[f"emulated://{n}", ""] for n in FIRMWARES]

        def close(self):
            pass

    _DRIVER = EmulatedDriver
    return _DRIVER
