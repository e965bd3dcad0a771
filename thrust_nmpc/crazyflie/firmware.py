"""The CRTP wire format as the Crazyflie firmware reads and writes it: struct layouts transcribed from
bitcraze/crazyflie-firmware (the file and the C declaration are named at each), used to decode what
cflib sends (the wire-format tests, :mod:`.emulator`) and to encode what the firmware answers.

Nothing here imports cflib: these are the firmware's side of the protocol, written from its
sources, so that a test checks cflib's packets against the firmware and not against cflib itself.
All multi-byte fields are little endian and packed (``__attribute__((packed))``).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

__all__ = ["PORT", "CRTP_MAX_DATA_SIZE", "LOG_MAX_LEN", "LOG_TYPES", "header", "split_header",
           "LegacySetpoint", "decode_legacy_setpoint", "GENERIC_STOP", "GENERIC_MANUAL", "decode_generic",
           "META_NOTIFY_SETPOINTS_STOP", "HL_COMMANDS", "decode_high_level", "decode_log_control",
           "encode_log_data", "LOG_CONTROL"]

# src/modules/interface/crtp.h: CRTPPort, CRTP_MAX_DATA_SIZE, CRTP_HEADER(port, channel),
# the header byte's bit fields {channel : 2; reserved : 2; port : 4}
PORT = {"console": 0x00, "param": 0x02, "setpoint": 0x03, "mem": 0x04, "log": 0x05, "localization": 0x06,
        "setpoint_generic": 0x07, "setpoint_hl": 0x08, "supervisor": 0x09, "platform": 0x0D, "link": 0x0F}
CRTP_MAX_DATA_SIZE = 30

# src/modules/src/log.c: "Maximum log payload length (4 bytes are used for block id and timestamp)"
LOG_MAX_LEN = 26
# src/modules/interface/log.h: LOG_UINT8 1 ... LOG_FP16 8; src/modules/src/log.c: typeLength[]
LOG_TYPES = {1: ("uint8_t", "<B", 1), 2: ("uint16_t", "<H", 2), 3: ("uint32_t", "<I", 4), 4: ("int8_t", "<b", 1),
             5: ("int16_t", "<h", 2), 6: ("int32_t", "<i", 4), 7: ("float", "<f", 4), 8: ("FP16", "<e", 2)}
LOG_TYPE_ID = {v[0]: k for k, v in LOG_TYPES.items()}


def header(port: int, channel: int) -> int:
    """The CRTP header byte: port in the high nibble, channel in the low two bits (crtp.h); cflib
    also sets the two link bits (0x0C), which the firmware ignores (``reserved``)."""
    return ((port & 0x0F) << 4) | 0x0C | (channel & 0x03)


def split_header(h: int) -> tuple[int, int]:
    """(port, channel) of a header byte (crtp.h bit fields)."""
    return (h >> 4) & 0x0F, h & 0x03


# ---------------------------------------------------------------- port 3: the legacy set-point
# src/modules/src/crtp_commander_rpyt.c: struct CommanderCrtpLegacyValues
#   { float roll; /* deg */ float pitch; /* deg */ float yaw; /* deg */ uint16_t thrust; } packed
_LEGACY = struct.Struct("<fffH")


@dataclass(frozen=True)
class LegacySetpoint:
    """A decoded legacy packet: the packet's own floats (pitch as packed: the firmware's legacy
    pitch set-point; yaw as packed: the firmware negates it into its yaw rate) and thrust."""

    roll: float
    pitch: float
    yaw: float
    thrust: int


def decode_legacy_setpoint(data: bytes) -> LegacySetpoint:
    if len(data) != _LEGACY.size:
        raise ValueError(f"legacy set-point of {len(data)} bytes; struct CommanderCrtpLegacyValues has {_LEGACY.size}")
    return LegacySetpoint(*_LEGACY.unpack(data))


# ---------------------------------------------------------------- port 7: the generic set-points
# src/modules/src/crtp_commander_generic.c: enum packet_type { stopType = 0, ..., manualType = 11 };
# channel 0 (SET_SETPOINT_CHANNEL) carries [type, data...]; channel 1 (META_COMMAND_CHANNEL) carries
# meta commands (src/modules/src/crtp_commander.c: enum metaCommand_e { metaNotifySetpointsStop = 0 },
# struct notifySetpointsStopPacket { uint32_t remainValidMillisecs; } packed)
GENERIC_STOP = 0
GENERIC_MANUAL = 11
META_NOTIFY_SETPOINTS_STOP = 0
# struct manualPacket_s { float roll; float pitch; float yawrate; uint16_t thrust; char rate; } packed
_MANUAL = struct.Struct("<fffHB")


def decode_generic(channel: int, data: bytes) -> tuple[str, dict]:
    """(kind, fields) of a port-7 packet: ``("stop", {})``, ``("manual", {...})``,
    ``("notify_setpoint_stop", {"remain_valid_ms": n})`` or ``("other", {"type": t})``."""
    kind = data[0]
    if channel == 1:
        if kind == META_NOTIFY_SETPOINTS_STOP:
            (ms,) = struct.unpack("<I", data[1:5])
            return "notify_setpoint_stop", {"remain_valid_ms": ms}
        return "other", {"meta": kind}
    if kind == GENERIC_STOP:
        return "stop", {}
    if kind == GENERIC_MANUAL:
        roll, pitch, yawrate, thrust, rate = _MANUAL.unpack(data[1:1 + _MANUAL.size])
        return "manual", {"roll": roll, "pitch": pitch, "yawrate": yawrate, "thrust": thrust, "rate": bool(rate)}
    return "other", {"type": kind}


# ---------------------------------------------------------------- port 8: the high-level commander
# src/modules/src/crtp_commander_high_level.c: enum TrajectoryCommand_e and the packed structs
#   data_takeoff_2 { uint8_t groupMask; float height; float yaw; bool useCurrentYaw; float duration; }
#   data_land_2    { uint8_t groupMask; float height; float yaw; bool useCurrentYaw; float duration; }
#   data_stop      { uint8_t groupMask; }
#   data_go_to_2   { uint8_t groupMask; uint8_t relative; uint8_t linear; float x, y, z, yaw; float duration; }
#   data_go_to     { uint8_t groupMask; uint8_t relative; float x, y, z, yaw; float duration; }  (protocol < 8)
HL_COMMANDS = {3: ("stop", struct.Struct("<B"), ("group_mask",)),
               4: ("go_to", struct.Struct("<BBfffff"), ("group_mask", "relative", "x", "y", "z", "yaw", "duration")),
               7: ("takeoff", struct.Struct("<Bff?f"), ("group_mask", "height", "yaw", "use_current_yaw", "duration")),
               8: ("land", struct.Struct("<Bff?f"), ("group_mask", "height", "yaw", "use_current_yaw", "duration")),
               12: ("go_to", struct.Struct("<BBBfffff"),
                    ("group_mask", "relative", "linear", "x", "y", "z", "yaw", "duration"))}


def decode_high_level(data: bytes) -> tuple[str, dict]:
    """(command, fields) of a port-8 packet (the commands the station uses; others: ``("other", {})``)."""
    cmd = data[0]
    if cmd not in HL_COMMANDS:
        return "other", {"command": cmd}
    name, st, fields = HL_COMMANDS[cmd]
    values = st.unpack(data[1:1 + st.size])
    return name, dict(zip(fields, values))


# ---------------------------------------------------------------- port 5: logging
# src/modules/src/log.c: channels TOC_CH 0, CONTROL_CH 1, LOG_CH 2; control commands
# CONTROL_CREATE_BLOCK 0, CONTROL_APPEND_BLOCK 1, CONTROL_DELETE_BLOCK 2, CONTROL_START_BLOCK 3 (period in
# units of 10 ms: logStartBlock(p.data[1], p.data[2]*10)), CONTROL_STOP_BLOCK 4, CONTROL_RESET 5,
# CONTROL_CREATE_BLOCK_V2 6, CONTROL_APPEND_BLOCK_V2 7, CONTROL_START_BLOCK_V2 8;
# struct ops_setting_v2 { uint8_t logType; uint16_t id; } packed (logType: fetch type in the low
# nibble, storage type in the high nibble for raw memory); the answer is [command, block id, errno].
LOG_CONTROL = {0: "create", 1: "append", 2: "delete", 3: "start", 4: "stop", 5: "reset", 6: "create_v2",
               7: "append_v2", 8: "start_v2"}


def decode_log_control(data: bytes) -> tuple[str, dict]:
    """(command, fields) of a port-5 channel-1 packet."""
    cmd = LOG_CONTROL.get(data[0], "other")
    if cmd in ("create_v2", "append_v2"):
        ops = [(data[i] & 0x0F, struct.unpack("<H", data[i + 1:i + 3])[0]) for i in range(2, len(data) - 2, 3)]
        return cmd, {"block": data[1], "ops": ops}
    if cmd in ("create", "append"):
        ops = [(data[i] & 0x0F, data[i + 1]) for i in range(2, len(data) - 1, 2)]
        return cmd, {"block": data[1], "ops": ops}
    if cmd == "start":
        return cmd, {"block": data[1], "period_ms": data[2] * 10}
    if cmd == "start_v2":
        return cmd, {"block": data[1], "period_ms": struct.unpack("<H", data[2:4])[0]}
    if cmd in ("delete", "stop"):
        return cmd, {"block": data[1]}
    return cmd, {}


def encode_log_data(block_id: int, timestamp_ms: int, values: list[tuple[int, float]]) -> bytes:
    """A port-5 channel-2 packet as ``logRunBlock`` builds it (log.c): block id, a 24-bit
    millisecond timestamp, then each value in its fetch type; ``values`` = [(log type id, value)]."""
    ts = int(timestamp_ms) & 0xFFFFFF
    out = bytearray([block_id & 0xFF, ts & 0xFF, (ts >> 8) & 0xFF, (ts >> 16) & 0xFF])
    for type_id, v in values:
        fmt = LOG_TYPES[type_id][1]
        out += struct.pack(fmt, int(round(v)) if fmt[-1] in "BHIbhi" else float(v))
    if len(out) - 4 > LOG_MAX_LEN:
        raise ValueError(f"log block {block_id}: {len(out) - 4} bytes of data > LOG_MAX_LEN = {LOG_MAX_LEN}")
    return bytes(out)
