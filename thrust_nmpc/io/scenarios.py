"""Scenario files (TOML) and the scenario registry.

A **scenario file** describes a closed-loop experiment::

    name = "Scenario 3"
    controller = "u-nmpc"            # "nmpc-t", "u-nmpc" (must match the design) or "local" (u_loc (22))
    x0 = [0.0, 0.15, -0.1, 0.0, 0.0, 0.0]
    psi = 0.0                        # yaw [rad] of the nominal plant
    steps = 60
    [design]                         # a design (thrust_nmpc.io.designs), usually base = "..."
    base = "table_iv_u_nmpc.toml"
    N = 10
    [settings]                       # optional: ControllerSettings fields (thrust_nmpc.nmpc.settings)
    on_failure = "shift"
    [plant]                          # optional: PlantSettings fields (thrust_nmpc.simulation.plant)
    delay_steps = 1                  # kind = "rotorpy": rotorpy's vehicle (extra thrust_nmpc[rotorpy])
    [state_constraints]              # optional: a box on x(1..N) (21)
    lower = [-inf, -0.01, -inf, -inf, -inf, -inf]
    upper = [inf, inf, inf, inf, inf, inf]
    [paper]                          # optional: the paper's Table V values, for comparison
    convergence_s = 4.4

``delay_compensation = true`` is shorthand for ``[settings] delay_steps`` equal to the plant's
delay (false: 0, the paper's uncompensated controller).

**Registry.**  :func:`scenario_path` accepts a path to any scenario file, a packaged scenario's
name (``scenario3``, ``experiment-u-nmpc``), or the short keys of the paper's scenarios
(``1`` … ``4``, ``1-paper-table``).
"""

from __future__ import annotations

from pathlib import Path

from ..certificates.design import Design
from ..certificates.flight import FlightDesign, certify_spec
from ..errors import ParameterError
from ..nmpc.problem import StateConstraints
from ..nmpc.settings import ControllerSettings, settings_from_dict
from ..simulation.plant import PlantSettings
from ..simulation.scenario import Scenario
from .designs import design_table, spec_from_dict
from .resources import data_dir, locate, packaged_file, packaged_names
from .toml_files import read_toml

SCENARIO_KEYS = {"name", "description", "controller", "x0", "psi", "steps", "design", "paper", "plant",
                 "settings", "state_constraints", "delay_compensation"}
PAPER_RUN_KEYS = {"convergence_s", "compute_mean_ms", "compute_min_ms", "compute_max_ms"}
CONTROLLERS = ("nmpc-t", "u-nmpc", "local")
NOMINAL = ["1", "2", "3", "4"]
EXPERIMENT = ["experiment-nmpc-t", "experiment-u-nmpc"]
#: the paper's uncompensated controllers on the same plant (Section VII as printed)
EXPERIMENT_PAPER = ["experiment-nmpc-t-paper", "experiment-u-nmpc-paper"]


def scenario_path(key: str | Path) -> Path:
    """The scenario file of ``key``: an existing path, a packaged name, or a short key (module doc)."""
    key = str(key)
    if not Path(key).exists() and packaged_file("scenarios", f"scenario{key}") is not None:
        return packaged_file("scenarios", f"scenario{key}")
    try:
        return locate(key, "scenarios", "scenario")
    except ParameterError:
        known = ", ".join(NOMINAL + ["1-paper-table"] + EXPERIMENT + EXPERIMENT_PAPER)
        raise ParameterError(f"scenario {key!r} is neither a file nor a packaged scenario "
                             f"(short keys {known}; packaged files in {data_dir('scenarios')})") from None


def packaged_scenarios() -> list[str]:
    """Names of the packaged files that are scenarios (they have a ``[design]`` table)."""
    return [n for n in packaged_names("scenarios") if "design" in read_toml(data_dir("scenarios") / f"{n}.toml")]


def _plant(data: dict, path) -> PlantSettings | None:
    if "plant" not in data:
        return None
    table = data["plant"]
    if not isinstance(table, dict):
        raise ParameterError(f"{path}: plant={table!r} must be a table")
    return PlantSettings.from_table(table, f"{path}[plant]")


def _constraints(data: dict, path) -> StateConstraints | None:
    if "state_constraints" not in data:
        return None
    t = data["state_constraints"]
    if not isinstance(t, dict) or set(t) - {"lower", "upper"} or not t:
        raise ParameterError(f"{path}: [state_constraints] must hold 'lower' and/or 'upper' (6 values each)")
    inf = float("inf")
    try:
        return StateConstraints.box(t.get("lower", [-inf] * 6), t.get("upper", [inf] * 6))
    except (ValueError, TypeError) as exc:
        raise ParameterError(f"{path}[state_constraints]: {exc}") from None


def _read(path) -> tuple[dict, Path]:
    p = scenario_path(path)
    return read_toml(p), p


def load_controller_config(path) -> tuple[Design | FlightDesign, ControllerSettings, StateConstraints | None]:
    """(design, settings, state constraints) of a scenario file, or of a design file (its scheme,
    default settings)."""
    data, p = _read(path)
    if "design" not in data:                       # a design file
        d, source = design_table(data, p)
        return certify_spec(spec_from_dict(d, source=source)), ControllerSettings(), None
    sc, _ = _scenario(data, p)
    return sc.design, sc.settings, sc.state_constraints


def load_scenario(path) -> tuple[Scenario, dict]:
    """A scenario file (or registry key) -> (Scenario, the paper's printed Table V values)."""
    data, p = _read(path)
    return _scenario(data, p)


def _scenario(data: dict, path) -> tuple[Scenario, dict]:
    unknown = set(data) - SCENARIO_KEYS
    if unknown:
        raise ParameterError(f"{path}: unknown keys {sorted(unknown)}; allowed: {sorted(SCENARIO_KEYS)}")
    for key in ("controller", "x0", "design"):
        if key not in data:
            raise ParameterError(f"{path}: missing key {key!r}")
    paper = data.get("paper", {})
    if not isinstance(paper, dict) or set(paper) - PAPER_RUN_KEYS:
        raise ParameterError(f"{path}: [paper] has unknown keys; allowed: {sorted(PAPER_RUN_KEYS)}")
    for key, v in paper.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ParameterError(f"{path}: [paper] {key}={v!r} must be a number (a value printed in the paper)")
    controller = data["controller"]
    if controller not in CONTROLLERS:
        raise ParameterError(f"{path}: controller={controller!r} is not one of {CONTROLLERS}")
    d, source = design_table(data, path)
    design = certify_spec(spec_from_dict(d, source=source))
    if controller != "local" and controller != design.spec.scheme:
        raise ParameterError(f"{path}: controller={controller!r} does not match the design's scheme "
                             f"{design.spec.scheme!r}")
    plant = _plant(data, path)
    settings = settings_from_dict(data.get("settings", {}), f"{path}[settings]")
    if controller == "local":
        settings = settings.replace(law="local")
    if "delay_compensation" in data:
        comp = data["delay_compensation"]
        if not isinstance(comp, bool):
            raise ParameterError(f"{path}: delay_compensation={comp!r} must be true or false")
        if "delay_steps" in data.get("settings", {}):
            raise ParameterError(f"{path}: give either delay_compensation or [settings] delay_steps, not both")
        settings = settings.replace(delay_steps=(plant.delay_steps if (comp and plant is not None) else 0))
    for key, typ in (("steps", int), ("psi", (int, float))):
        if key in data and (isinstance(data[key], bool) or not isinstance(data[key], typ)):
            raise ParameterError(f"{path}: {key}={data[key]!r} must be {'an integer' if typ is int else 'a number'}")
    sc = Scenario(name=str(data.get("name", Path(path).stem)), design=design, x0=data["x0"],
                  psi=float(data.get("psi", 0.0)), steps=int(data.get("steps", 60)), settings=settings,
                  state_constraints=_constraints(data, path), plant=plant,
                  description=str(data.get("description", "")))
    return sc, dict(paper)
