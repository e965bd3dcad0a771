"""What the station logs from the Crazyflie, in log blocks that fit one CRTP packet, and how the
blocks become one measurement.

**The variables** (names and types as the firmware declares them: ``LOG_ADD_CORE(LOG_FLOAT, ...)`` in
``src/modules/src/stabilizer.c`` for ``stateEstimate.*`` and ``stabilizer.thrust``,
``src/hal/src/pm_stm32f4.c`` for ``pm.vbat``, ``src/modules/src/estimator/estimator_kalman.c`` for
``kalman.varX`` ... (the *position* variances; ``kalman.varPX`` ... are the velocity's)):
:data:`STATE_VARIABLES` at 100 Hz — position, velocity, roll, pitch, yaw, the vertical acceleration
``stateEstimate.az`` [g, world frame, gravity removed], the battery voltage and the thrust the
stabilizer applies — and :data:`CONVERGENCE_VARIABLES` at 10 Hz before take-off (the estimator's
convergence check).

**Blocks.**  A log packet carries at most ``LOG_MAX_LEN`` = 26 bytes of data after its block id and
3-byte timestamp (firmware ``src/modules/src/log.c``; cflib ``LogConfig.MAX_LEN``), i.e. six floats:
:func:`split_blocks` packs the variables in order into as few blocks as fit (here two: position and
velocity; attitude, acceleration, battery and thrust).  The firmware runs one timer per block, so the
blocks of one period arrive as separate packets with their own firmware timestamps.

**A measurement** (:class:`SampleAssembler`): the newest value of every variable, stamped with the
station's clock at the arrival of its block; a sample is complete when every block has arrived at
least once, its arrival time is that of its **oldest** block (what the age of the measurement must
count), and ``skew_ms`` is the spread of the blocks' firmware timestamps (one period at most when the
stream is healthy).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

from .firmware import LOG_MAX_LEN, LOG_TYPE_ID, LOG_TYPES

__all__ = ["LogVariable", "LogBlock", "STATE_VARIABLES", "CONVERGENCE_VARIABLES", "split_blocks", "Sample",
           "SampleAssembler", "STATE_PERIOD_MS", "CONVERGENCE_PERIOD_MS"]


@dataclass(frozen=True)
class LogVariable:
    name: str          # group.name of the firmware's log TOC
    ctype: str = "float"

    @property
    def size(self) -> int:
        return LOG_TYPES[LOG_TYPE_ID[self.ctype]][2]


STATE_VARIABLES = tuple(LogVariable(n) for n in (
    "stateEstimate.x", "stateEstimate.y", "stateEstimate.z",
    "stateEstimate.vx", "stateEstimate.vy", "stateEstimate.vz",
    "stateEstimate.roll", "stateEstimate.pitch", "stateEstimate.yaw",
    "stateEstimate.az", "pm.vbat", "stabilizer.thrust"))
CONVERGENCE_VARIABLES = tuple(LogVariable(n) for n in ("kalman.varX", "kalman.varY", "kalman.varZ"))
STATE_PERIOD_MS = 10
CONVERGENCE_PERIOD_MS = 100


@dataclass(frozen=True)
class LogBlock:
    name: str
    variables: tuple
    period_ms: int

    @property
    def size(self) -> int:
        return sum(v.size for v in self.variables)


def split_blocks(name: str, variables, period_ms: int, max_len: int = LOG_MAX_LEN) -> list[LogBlock]:
    """``variables`` in order, in consecutive blocks of at most ``max_len`` bytes (module doc)."""
    blocks, current, size = [], [], 0
    for v in variables:
        if v.size > max_len:
            raise ValueError(f"log variable {v.name} ({v.size} bytes) does not fit a block of {max_len}")
        if size + v.size > max_len:
            blocks.append(current)
            current, size = [], 0
        current.append(v)
        size += v.size
    if current:
        blocks.append(current)
    return [LogBlock(f"{name}{i}", tuple(b), period_ms) for i, b in enumerate(blocks)]


@dataclass(frozen=True)
class Sample:
    """One measurement: ``values`` by variable name, ``arrival`` [s, station clock] of its oldest
    block, ``firmware_ms`` of its newest block, ``skew_ms`` between its blocks, ``seq`` a counter of
    complete samples."""

    values: dict
    arrival: float
    firmware_ms: int
    skew_ms: int
    seq: int


@dataclass
class SampleAssembler:
    """Joins the blocks of one stream into samples (module doc); thread-safe: the link's receive
    thread calls :meth:`add`, the station's loop :meth:`latest`."""

    blocks: list
    _values: dict = field(default_factory=dict)
    _arrivals: dict = field(default_factory=dict)
    _stamps: dict = field(default_factory=dict)
    _latest: Sample | None = None
    _seq: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock)
    listeners: list = field(default_factory=list)

    def add(self, block_name: str, values: dict, firmware_ms: int, arrival: float) -> Sample | None:
        with self._lock:
            self._values.update(values)
            self._arrivals[block_name] = arrival
            self._stamps[block_name] = int(firmware_ms)
            if len(self._arrivals) < len(self.blocks):
                return None
            self._seq += 1
            stamps = self._stamps.values()
            self._latest = Sample(dict(self._values), min(self._arrivals.values()), max(stamps),
                                  max(stamps) - min(stamps), self._seq)
            sample = self._latest
        for cb in list(self.listeners):
            cb(sample)
        return sample

    def latest(self) -> Sample | None:
        with self._lock:
            return self._latest
