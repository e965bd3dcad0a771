"""The ``[crazyflie]`` table of a vehicle file: what the station needs to know of the real vehicle.

.. code-block:: toml

    [crazyflie]
    thrust_map = [0.0, 14.55, 0.0]   # T [m/s²] = c0 + c1 c + c2 c², c = command / 65535
    battery_takeoff_v = 3.8          # pre-flight: refuse to take off below (idle, on the ground)
    battery_land_v = 3.1             # in flight: hand back and land below (under load)

**The thrust map** gives the collective thrust per mass T [m/s²] (the model's input) produced by the
16-bit thrust command of the legacy set-point, as a polynomial of the normalised command
c = command / 65535.  With the firmware's battery compensation (``CONFIG_ENABLE_THRUST_BAT_COMPENSATED``,
default ``y`` for the Crazyflie 2.x, crazyflie-firmware ``Kconfig``) each motor makes
(command / 65535) · ``THRUST_MAX`` newtons whatever the battery voltage
(``src/drivers/src/motors.c``, ``motorsCompensateBatteryVoltage``; ``THRUST_MAX = 0.12 N`` per motor
for the 2.1+ and the legacy propellers, ``src/platform/interface/platform_defaults_cf2.h``), so the
map is linear: T = 4 · 0.12 N · c / m, i.e. c1 = 14.55 m/s² for m = 33 g (a Crazyflie 2.x with
battery and motion-capture markers).  **Weigh your vehicle**, or fit the map from a hover log with
``thrust-nmpc identify LOG.csv --thrust`` (:mod:`thrust_nmpc.analysis.thrust_map`), which prints a
table to paste here.  Without the compensation the map is not linear and depends on the battery:
fit it (``--thrust-model quadratic``) on a charged battery and watch the voltage column of the log.

The map must be increasing on [0, 1]; :meth:`ThrustMap.command` inverts it and clips to the legacy
commander's range (1000 … 60000: below 1000 the firmware cuts the motors,
``crtp_commander_rpyt.c``).  :meth:`ThrustMap.max_thrust` is the largest T the vehicle can make
through that commander: a design whose ``T_limit`` exceeds it is flown with its thrust clipped
there (the station says so before take-off).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import checks
from ..errors import ParameterError
from .conventions import LEGACY_MAX_THRUST, LEGACY_MIN_THRUST

__all__ = ["ThrustMap", "CrazyflieConfig", "CRAZYFLIE_KEYS", "load_crazyflie_config", "DEFAULT_THRUST_MAP"]

CRAZYFLIE_KEYS = {"thrust_map", "battery_takeoff_v", "battery_land_v"}
COMMAND_SCALE = 65535.0
#: the firmware's compensated map for a 33 g vehicle (module doc)
DEFAULT_THRUST_MAP = (0.0, 4 * 0.12 / 0.033, 0.0)


@dataclass(frozen=True)
class ThrustMap:
    """T [m/s²] = Σ_i coefficients[i] · c^i with c = command / 65535 (module doc)."""

    coefficients: tuple = DEFAULT_THRUST_MAP

    def __post_init__(self):
        c = checks.vector("thrust_map", self.coefficients)
        if c.ndim != 1 or not 1 <= c.size <= 4:
            raise ParameterError(f"thrust_map={list(np.atleast_1d(c))} must list 1 to 4 polynomial coefficients "
                                 "[c0, c1, ...] of the normalised command")
        object.__setattr__(self, "coefficients", tuple(float(v) for v in c))
        grid = np.linspace(LEGACY_MIN_THRUST, LEGACY_MAX_THRUST, 257) / COMMAND_SCALE
        values = np.polyval(c[::-1], grid)
        if not np.all(np.diff(values) > 0):
            raise ParameterError(f"thrust_map={list(self.coefficients)} must increase with the command over "
                                 f"[{LEGACY_MIN_THRUST}, {LEGACY_MAX_THRUST}] (a thrust map T(c) per mass)")
        if values[-1] <= 0:
            raise ParameterError(f"thrust_map={list(self.coefficients)} gives no positive thrust")

    def thrust(self, command) -> np.ndarray | float:
        """T [m/s²] of a 16-bit command (0 below the firmware's 1000: motors off)."""
        cmd = np.asarray(command, float)
        t = np.polyval(np.asarray(self.coefficients)[::-1], cmd / COMMAND_SCALE)
        t = np.where(cmd < LEGACY_MIN_THRUST, 0.0, t)
        return float(t) if t.ndim == 0 else t

    @property
    def max_thrust(self) -> float:
        """T at the legacy commander's cap (60000)."""
        return float(self.thrust(LEGACY_MAX_THRUST))

    @property
    def min_thrust(self) -> float:
        """T at the smallest command that spins the motors (1000)."""
        return float(self.thrust(LEGACY_MIN_THRUST))

    def command(self, T: float) -> int:
        """The 16-bit command for T [m/s²]: the inverse of the map (bisection: the map is
        increasing), rounded, clipped to [1000, 60000]."""
        T = float(T)
        if not math.isfinite(T):
            raise ParameterError(f"thrust T={T!r} must be finite")
        lo, hi = float(LEGACY_MIN_THRUST), float(LEGACY_MAX_THRUST)
        if T <= self.thrust(lo):
            return LEGACY_MIN_THRUST
        if T >= self.thrust(hi):
            return LEGACY_MAX_THRUST
        for _ in range(40):                       # 59000 / 2**40: far below one command step
            mid = 0.5 * (lo + hi)
            if self.thrust(mid) < T:
                lo = mid
            else:
                hi = mid
        return int(round(0.5 * (lo + hi)))

    def to_toml(self) -> str:
        return "thrust_map = [" + ", ".join(f"{c:.6g}" for c in self.coefficients) + "]"


@dataclass(frozen=True)
class CrazyflieConfig:
    """The ``[crazyflie]`` table (module doc)."""

    thrust_map: ThrustMap = ThrustMap()
    battery_takeoff_v: float = 3.8
    battery_land_v: float = 3.1

    def __post_init__(self):
        if not isinstance(self.thrust_map, ThrustMap):
            raise ParameterError(f"thrust_map={self.thrust_map!r} must be a ThrustMap")
        checks.number("battery_takeoff_v", self.battery_takeoff_v, low=0.0)
        checks.number("battery_land_v", self.battery_land_v, low=0.0)
        if self.battery_land_v > self.battery_takeoff_v:
            raise ParameterError(f"battery_land_v={self.battery_land_v} must be <= battery_takeoff_v="
                                 f"{self.battery_takeoff_v}")

    @classmethod
    def from_dict(cls, data: dict, source: str = "[crazyflie]") -> "CrazyflieConfig":
        if not isinstance(data, dict):
            raise ParameterError(f"{source} must be a table")
        unknown = set(data) - CRAZYFLIE_KEYS
        if unknown:
            raise ParameterError(f"{source}: unknown keys {sorted(unknown)}; allowed: {sorted(CRAZYFLIE_KEYS)}")
        try:
            kw = {}
            if "thrust_map" in data:
                tm = data["thrust_map"]
                kw["thrust_map"] = ThrustMap(tuple(tm) if isinstance(tm, list) else tm)
            for key in ("battery_takeoff_v", "battery_land_v"):
                if key in data:
                    kw[key] = checks.number(key, data[key], low=0.0)
            return cls(**kw)
        except ParameterError as exc:
            raise ParameterError(f"{source}: {exc}") from None


def load_crazyflie_config(path: str | Path) -> CrazyflieConfig:
    """The ``[crazyflie]`` table of the vehicle file of a scenario or design file (a path or a
    packaged name), or of a vehicle file itself; the defaults (module doc) where there is none."""
    from ..io.designs import design_table
    from ..io.resources import locate
    from ..io.toml_files import read_toml
    p = locate(path, "scenarios", "scenario or design file")
    data = read_toml(p)
    if "crazyflie" in data or "g" in data or isinstance(data.get("vehicle"), dict) and "design" not in data:
        veh = data.get("vehicle", data) if isinstance(data.get("vehicle"), dict) else data
        source = str(p)
    else:
        d, _ = design_table(data, p)
        veh_path = d.get("vehicle")
        if isinstance(veh_path, dict):
            veh, source = veh_path, f"{p}[design][vehicle]"
        elif isinstance(veh_path, str):
            veh, source = read_toml(veh_path), veh_path
            veh = veh.get("vehicle", veh)
        else:
            raise ParameterError(f"{p}: its design names no vehicle (key 'vehicle')")
    return CrazyflieConfig.from_dict(veh.get("crazyflie", {}), source=f"{source}[crazyflie]")
