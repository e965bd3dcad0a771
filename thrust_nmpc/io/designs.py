"""Design and vehicle files (TOML): the data behind :class:`~thrust_nmpc.certificates.ControllerSpec`
and :class:`~thrust_nmpc.model.Vehicle`.

A **design file** holds a controller spec::

    name = "Table IV (u-NMPC)"
    scheme = "u-nmpc"                      # or "nmpc-t"
    vehicle = "../models/crazyflie2.toml"  # path relative to this file, or a packaged name
    Q = 1.0        # scalar s -> s I;  list -> diagonal;  6x6 -> full;  2x2 -> blocks ⊗ I3
    R = 0.01
    U = 1.0875     # scalar or [U_x, U_y, U_z]
    K1 = -1.2      # scalar or [K1_x, K1_y, K1_z]
    K2 = -0.8
    M = 1.0
    N = 153
    # optional, typed in from a table: used instead of (32) and (34)
    # P = [[18.22, 4.02], [4.02, 12.22]]
    # delta = 5.78
    [paper]        # optional: values printed in the paper, for comparison only
    delta = 5.78

A file may start from another with ``base = "other.toml"`` (:mod:`.toml_files`).  A scenario file
holds a design in its ``[design]`` table (:mod:`.scenarios`).  Unknown keys are errors.

A **flight design** (``model = "inner-loop"``, issue 10) is certified for the inner-loop-aware
model (:mod:`thrust_nmpc.certificates.flight`) instead of (1)::

    name = "Flight NMPC-t"
    scheme = "nmpc-t"
    model = "inner-loop"
    vehicle = "../models/crazyflie2.toml"   # its [inner_loop] table: the lags and gains
    Q = [10, 10, 10, 1, 1, 1, 0.1, 0.1, 0.01]   # p, v, roll, pitch, thrust states (scalar, diagonal or full)
    R = 0.1
    N = 8
    kappa = 2.0                # P = κ P_lqr
    offset_free = true         # carry and estimate a constant acceleration bias
    disturbance_bound = 0.35   # ‖d‖ [m/s²] over which X_f is certified
    rate_weight = [0.1, 5, 5]  # optional: cost of the set-point change per sample (T, roll, pitch)
    rate_limit = [3.0, 0.06, 0.06]   # optional: |s − s_prev| per sample (m/s², rad, rad)
    [inner_loop]               # optional: overrides of the vehicle's (thrust_nmpc.model.inner_loop)
    tau_roll = 0.15

A **vehicle file** holds ``g``, ``dt``, ``T_limit``, ``eps_c_deg`` (and optional ``name``,
``description``, and an ``[inner_loop]`` table: :class:`~thrust_nmpc.model.inner_loop.InnerLoop`),
at the top level or in a ``[vehicle]`` table.
"""

from __future__ import annotations

import math
from pathlib import Path

from ..certificates.design import ControllerSpec
from ..certificates.flight import FlightSpec
from ..errors import ParameterError
from ..model.inner_loop import InnerLoop
from ..model.local_controller import FeedbackGains
from ..model.vehicle import Vehicle
from .resources import locate
from .toml_files import read_toml

DESIGN_KEYS = {"name", "description", "scheme", "vehicle", "Q", "R", "U", "K1", "K2", "M", "N",
               "P", "delta", "paper", "model"}
MODELS = ("translational", "inner-loop")
FLIGHT_DESIGN_KEYS = {"name", "description", "scheme", "model", "vehicle", "Q", "R", "N", "kappa", "offset_free",
                      "disturbance_bound", "inner_loop", "paper", "rate_weight", "rate_limit"}
REQUIRED_FLIGHT_KEYS = {"scheme", "model", "vehicle", "Q", "R", "N"}
PAPER_KEYS = {"P", "delta", "r2", "rho", "c", "gamma", "N0", "N_U", "table"}
REQUIRED_DESIGN_KEYS = {"scheme", "vehicle", "Q", "R", "U", "K1", "K2", "M", "N"}
VEHICLE_KEYS = {"name", "g", "dt", "T_limit", "eps_c_deg", "description", "inner_loop"}
REQUIRED_VEHICLE_KEYS = {"g", "dt", "T_limit", "eps_c_deg"}


def check_keys(data, allowed: set, required: set, source: str, what: str) -> None:
    """``data`` is a table with no unknown and no missing keys (errors name them and the file)."""
    if not isinstance(data, dict):
        raise ParameterError(f"{source}: {what} must be a table, got {type(data).__name__}")
    unknown = set(data) - allowed
    if unknown:
        raise ParameterError(f"{source}: unknown keys {sorted(unknown)}; allowed: {sorted(allowed)}")
    missing = required - set(data)
    if missing:
        raise ParameterError(f"{source}: missing keys {sorted(missing)}")


def vehicle_from_dict(data: dict, source: str = "vehicle") -> Vehicle:
    """Build a :class:`Vehicle` from a mapping (module doc); unknown keys are an error."""
    check_keys(data, VEHICLE_KEYS, REQUIRED_VEHICLE_KEYS, source, "a vehicle")
    for key in REQUIRED_VEHICLE_KEYS:
        v = data[key]
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            raise ParameterError(f"{source}: {key}={v!r} must be a number")
    if "inner_loop" in data:                 # validated here too, so that a bad table fails on load
        InnerLoop.from_dict(data["inner_loop"], source=f"{source}[inner_loop]")
    return Vehicle(g=float(data["g"]), dt=float(data["dt"]), T_limit=float(data["T_limit"]),
                   eps_c=math.radians(data["eps_c_deg"]), name=str(data.get("name", Path(source).stem)))


def load_vehicle(path: str | Path) -> Vehicle:
    """Read a vehicle file (TOML; a path, or a packaged name such as ``crazyflie2``)."""
    p = locate(path, "models", "vehicle file")
    data = read_toml(p)
    return vehicle_from_dict(data.get("vehicle", data), source=str(p))


def _vehicle(value, source: str) -> Vehicle:
    if isinstance(value, str):
        return load_vehicle(value)
    if isinstance(value, dict):
        return vehicle_from_dict(value, source=f"{source}[vehicle]")
    raise ParameterError(f"{source}: vehicle={value!r} must be a file path or a table")


def load_inner_loop(path: str | Path) -> InnerLoop:
    """The ``[inner_loop]`` table of a vehicle file (the defaults of
    :class:`~thrust_nmpc.model.inner_loop.InnerLoop` where it has none)."""
    p = locate(path, "models", "vehicle file")
    data = read_toml(p)
    data = data.get("vehicle", data)
    return InnerLoop.from_dict(data.get("inner_loop", {}), source=f"{p}[inner_loop]")


def flight_spec_from_dict(data: dict, source: str = "design") -> FlightSpec:
    """Build and validate a :class:`~thrust_nmpc.certificates.flight.FlightSpec` from a flight
    design mapping (``model = "inner-loop"``, module doc)."""
    check_keys(data, FLIGHT_DESIGN_KEYS, REQUIRED_FLIGHT_KEYS, source, "a flight design")
    veh_value = data["vehicle"]
    vehicle = _vehicle(veh_value, source)
    if isinstance(veh_value, str):
        loop = load_inner_loop(veh_value)
    else:
        loop = InnerLoop.from_dict(veh_value.get("inner_loop", {}), source=f"{source}[vehicle][inner_loop]")
    if "inner_loop" in data:
        loop = InnerLoop.from_dict(data["inner_loop"], source=f"{source}[inner_loop]", base=loop)
    for key, typ in (("kappa", (int, float)), ("disturbance_bound", (int, float)), ("offset_free", bool)):
        if key in data and (not isinstance(data[key], typ) or (typ is not bool and isinstance(data[key], bool))):
            raise ParameterError(f"{source}: {key}={data[key]!r} must be " + ("true or false" if typ is bool else "a number"))
    kw = {k: data[k] for k in ("kappa", "offset_free", "disturbance_bound", "rate_weight", "rate_limit") if k in data}
    try:
        return FlightSpec(scheme=data["scheme"], vehicle=vehicle, loop=loop, Q_state=data["Q"], R=data["R"],
                          N=data["N"], name=str(data.get("name", Path(source).stem)), **kw)
    except ParameterError as exc:
        raise ParameterError(f"{source}: {exc}") from None


def spec_from_dict(data: dict, source: str = "design") -> ControllerSpec | FlightSpec:
    """Build and validate a :class:`ControllerSpec` from a design mapping (see module doc), or a
    :class:`~thrust_nmpc.certificates.flight.FlightSpec` when it says ``model = "inner-loop"``."""
    model = data.get("model", "translational") if isinstance(data, dict) else None
    if model not in MODELS:
        raise ParameterError(f"{source}: model={model!r} is not one of {MODELS}")
    if model == "inner-loop":
        return flight_spec_from_dict(data, source)
    check_keys(data, DESIGN_KEYS, REQUIRED_DESIGN_KEYS, source, "a design")
    paper = data.get("paper", {})
    if not isinstance(paper, dict) or set(paper) - PAPER_KEYS:
        bad = sorted(set(paper) - PAPER_KEYS) if isinstance(paper, dict) else paper
        raise ParameterError(f"{source}: [paper] has unknown keys {bad}; allowed: {sorted(PAPER_KEYS)}")
    return ControllerSpec(
        scheme=data["scheme"], vehicle=_vehicle(data["vehicle"], source),
        Q=data["Q"], R=data["R"], U=data["U"],
        gains=FeedbackGains(data["K1"], data["K2"]), M=data["M"], N=data["N"],
        P_given=data.get("P"), delta_given=data.get("delta"),
        name=str(data.get("name", Path(source).stem)),
    )


def design_table(data: dict, path: str | Path) -> tuple[dict, str]:
    """The design mapping of a design file or of a scenario file's ``[design]`` table."""
    if "design" in data:
        if not isinstance(data["design"], dict):
            raise ParameterError(f"{path}: design={data['design']!r} must be a table")
        d = dict(data["design"])
        d.setdefault("name", data.get("name", Path(path).stem))
        return d, f"{path}[design]"
    return data, str(path)


def load_spec(path: str | Path) -> ControllerSpec | FlightSpec:
    """A design file, or the ``[design]`` table of a scenario file (a path, or a packaged name)."""
    p = locate(path, "scenarios", "design file")
    d, source = design_table(read_toml(p), p)
    return spec_from_dict(d, source=source)


def paper_values(path: str | Path) -> dict:
    """The ``[paper]`` table (printed values) of a design or scenario file's design, or {}."""
    p = locate(path, "scenarios", "design file")
    d, _ = design_table(read_toml(p), p)
    return dict(d.get("paper", {}))
