"""The flight robustness matrix: one pair of flight controllers on a family of vehicles they were
not tuned on, one cell a task on the campaign engine (:mod:`.engine`).

**Cells** (:func:`cells`).  A cell is a vehicle; each is flown with the position and velocity only
("p, v") and with the measured attitude ("p, v, φ, θ": the vehicle's *true* roll and pitch, which
is not what a prediction model predicts), each clean (no noise, no yaw drift) and with the
controller file's noise (its ``noise_std``, ``attitude_noise_std``, yaw random walk and seed), from
the file's x0 (Section VI), one-step delay (``delay_steps = 1``), ``steps`` samples (8 s).

* family ``own`` (:class:`~thrust_nmpc.simulation.plant.SimulatedPlant`), nominal: roll/pitch lag
  τ = 0.13 s, motor lag 0.1 s, every gain 1, no dead time; one factor at a time at each level, the
  rest nominal: τ ∈ {0.06, 0.1, 0.18, 0.25} s; second-order roll/pitch responses ζ ∈ {0.5, 0.7,
  1.0} × 63 % step time {0.10, 0.15, 0.20} s (ω_n from :func:`second_order_omega`); a dead time
  of 20 or 40 ms on attitude and thrust; attitude gain 0.9 or 1.1; motor lag 0.05 or 0.15 s;
  thrust gain 0.95 or 1.05; a steady 0.3 m/s² lateral wind; and corners (:data:`OWN_CORNERS`);
* family ``rotorpy`` (:class:`~thrust_nmpc.simulation.rotorpy_plant.RotorpyPlant`): its
  Crazyflie as it is; ``kp_att`` and ``kd_att`` scaled together by 0.5 and 2, each alone by 0.5
  and 2; ``tau_m`` by 0.5 and 2; a steady 0.3 m/s² lateral wind; the brushless Crazyflie
  (``crazyfliebrushless_params``);
* family ``firmware`` (:class:`~thrust_nmpc.simulation.firmware_plant.FirmwarePlant`: the Crazyflie
  firmware's attitude PID cascade, power distribution and a motor model): as the firmware sets it;
  the attitude PID's k_p and k_i halved and doubled; the motor lag doubled; a steady wind.

**One task** (:func:`cell_task`) is one cell and one controller file: its four runs (p, v /
measured attitude × clean / noisy) and, with ``identify``, identify-then-fly: the clean p, v run's
log is fitted by :func:`thrust_nmpc.analysis.identification.identify` (first-order fits; the
model order the log supports is reported), the identified controller files are written by
:func:`thrust_nmpc.analysis.identification.write_identified` into a folder of the task, and the
four runs are flown again with them.  A rotorpy task also measures the 63 % step times of the
vehicle's roll and thrust with open-loop steps (:func:`step_response_times`), the reference of the
identified time constants (a firmware-style task too).

**Metrics of a run** (:func:`run_metrics`): convergence time (‖p‖ <= 5 % of ‖p(0)‖ for the rest of
the run, at least the last second), residual (max ‖p‖ over the last 2 s), roll/pitch set-point
reversals (sign changes with > 0.25° on both sides) in the last 6 s, the RMS of the set-points'
step-to-step change over the last 4 s, inputs in U, computing time per step (median, worst, share
over Δt), steps flown on the shifted plan after a failed solve (the files' ``on_failure = "shift"``).
**Targets** (:data:`TARGETS`, :func:`summary`): NMPC-t <= 2.5 s / u-NMPC <= 3.5 s in
>= 90 % of the runs and <= 4 / 5 s in all; clean residual <= 1 mm and <= 10 reversals; noisy
residual <= 3 mm and set-point RMS <= 1.5°; the measured attitude never worse than p, v alone by
more than 0.3 s of convergence or 1 mm of residual.
"""

from __future__ import annotations

import math
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .. import checks
from ..errors import CertificateError, ParameterError
from .engine import Campaign, Task

FAMILIES = ("own", "rotorpy", "firmware")
#: the own family's nominal vehicle (the experiment files' inner loop without their thrust error)
OWN_NOMINAL = {"tau_roll": 0.13, "tau_pitch": 0.13, "tau_thrust": 0.1}
TAUS = (0.06, 0.1, 0.18, 0.25)
ZETAS = (0.5, 0.7, 1.0)
T63S = (0.10, 0.15, 0.20)
DEAD_TIMES = (0.02, 0.04)
ATTITUDE_GAINS = (0.9, 1.1)
MOTOR_LAGS = (0.05, 0.15)
THRUST_GAINS = (0.95, 1.05)
WIND = (0.0, 0.3, 0.0)        # a steady lateral acceleration [m/s²] (offset-free control)
#: corners of the own family (labels and changes to the nominal): the worst one-factor levels together
OWN_CORNERS = (
    ("τ 0.25 s + dead 40 ms + motor 0.15 s", {"tau_roll": 0.25, "tau_pitch": 0.25, "delay_attitude": 0.04,
                                              "delay_thrust": 0.04, "tau_thrust": 0.15}),
    ("ζ 0.5, 63 % 0.20 s + dead 40 ms", {"order": 2, "zeta": 0.5, "t63": 0.20, "delay_attitude": 0.04,
                                         "delay_thrust": 0.04}),
    ("τ 0.25 s + gain 0.9 + thrust 0.95", {"tau_roll": 0.25, "tau_pitch": 0.25, "gain_roll": 0.9,
                                           "gain_pitch": 0.9, "gain_thrust": 0.95}),
    ("τ 0.06 s + gain 1.1 + motor 0.05 s", {"tau_roll": 0.06, "tau_pitch": 0.06, "gain_roll": 1.1,
                                            "gain_pitch": 1.1, "tau_thrust": 0.05}),
    # found worst by the first full matrix (today's controllers): the fast and the ringing loops
    ("τ 0.06 s + dead 40 ms", {"tau_roll": 0.06, "tau_pitch": 0.06, "delay_attitude": 0.04, "delay_thrust": 0.04}),
    ("ζ 0.5, 63 % 0.10 s + gain 1.1 + motor 0.05 s", {"order": 2, "zeta": 0.5, "t63": 0.10, "gain_roll": 1.1,
                                                      "gain_pitch": 1.1, "tau_thrust": 0.05}),
)
GAIN_SCALES = (0.5, 2.0)
#: the targets of the matrix (module doc)
TARGETS = {"conv_90_s": {"nmpc-t": 2.5, "u-nmpc": 3.5}, "conv_all_s": {"nmpc-t": 4.0, "u-nmpc": 5.0},
           "share": 0.9, "clean_residual_m": 1e-3, "clean_reversals": 10, "noisy_residual_m": 3e-3,
           "noisy_rms_deg": 1.5, "measured_conv_s": 0.3, "measured_residual_m": 1e-3}
CONTROLLER_FILES = ("experiment-nmpc-t", "experiment-u-nmpc")
MEASUREMENTS = ("p, v", "p, v, φ, θ")
NOISES = ("clean", "noisy")


@dataclass(frozen=True)
class Cell:
    """One vehicle of the matrix: ``family``, the ``factor`` varied (``"nominal"``, ``"tau"``, ...),
    its ``level``, a ``label`` and the plant ``settings`` (PlantSettings keywords besides the
    experimental conditions; ``zeta``/``t63`` stand for a second-order roll/pitch response)."""

    family: str
    factor: str
    level: float
    label: str
    settings: dict = field(default_factory=dict)

    @property
    def key(self) -> str:
        return f"{self.family}/{self.factor}/{self.level:g}" if self.factor != "corner" else \
            f"{self.family}/corner/{self.label}"


def _second_order(zeta: float, t63: float) -> dict:
    from ..simulation.plant import second_order_omega
    w = second_order_omega(zeta, t63)
    return {"order": 2, "tau_roll": 0.0, "tau_pitch": 0.0, "zeta_roll": zeta, "zeta_pitch": zeta, "omega_roll": w,
            "omega_pitch": w}


def _expand(changes: dict) -> dict:
    """Cell changes with ``zeta``/``t63`` turned into the second-order fields."""
    ch = dict(changes)
    if ch.pop("order", 1) == 2:
        ch.update(_second_order(ch.pop("zeta"), ch.pop("t63")))
    return ch


def own_cells() -> list[Cell]:
    """The own family (module doc)."""
    out = [Cell("own", "nominal", 0.13, "nominal (τ 0.13 s, motor 0.1 s)", {})]
    out += [Cell("own", "tau", t, f"τ = {t:g} s", {"tau_roll": t, "tau_pitch": t}) for t in TAUS]
    for z in ZETAS:
        for t in T63S:
            ch = _second_order(z, t)
            out.append(Cell("own", f"order 2, ζ {z:g}", t, f"2nd order ζ {z:g}, 63 % {t:.2f} s (ω {ch['omega_roll']:.1f})",
                            ch))
    out += [Cell("own", "dead time", L, f"dead time {1e3 * L:.0f} ms", {"delay_attitude": L, "delay_thrust": L})
            for L in DEAD_TIMES]
    out += [Cell("own", "attitude gain", g, f"attitude gain {g:g}", {"gain_roll": g, "gain_pitch": g})
            for g in ATTITUDE_GAINS]
    out += [Cell("own", "motor lag", t, f"motor lag {t:g} s", {"tau_thrust": t}) for t in MOTOR_LAGS]
    out += [Cell("own", "thrust gain", g, f"thrust gain {g:g}", {"gain_thrust": g}) for g in THRUST_GAINS]
    out.append(Cell("own", "wind", WIND[1], f"wind {WIND[1]:g} m/s² (y)", {"disturbance": WIND}))
    out += [Cell("own", "corner", 0.0, label, _expand(ch)) for label, ch in OWN_CORNERS]
    return out


def rotorpy_cells() -> list[Cell]:
    """The rotorpy family (module doc); the levels scale the Crazyflie's ``quad_params``."""
    from ..simulation.rotorpy_plant import vehicle_params
    p = vehicle_params("crazyflie")
    kp, kd, tm = p["kp_att"], p["kd_att"], p["tau_m"]
    out = [Cell("rotorpy", "nominal", 1.0, "rotorpy Crazyflie", {})]
    out += [Cell("rotorpy", "kp_att & kd_att", s, f"kp_att & kd_att × {s:g}",
                 {"rotorpy_params": {"kp_att": s * kp, "kd_att": s * kd}}) for s in GAIN_SCALES]
    out += [Cell("rotorpy", "kp_att", s, f"kp_att × {s:g}", {"rotorpy_params": {"kp_att": s * kp}}) for s in GAIN_SCALES]
    out += [Cell("rotorpy", "kd_att", s, f"kd_att × {s:g}", {"rotorpy_params": {"kd_att": s * kd}}) for s in GAIN_SCALES]
    out += [Cell("rotorpy", "tau_m", s, f"tau_m × {s:g}", {"rotorpy_params": {"tau_m": s * tm}}) for s in GAIN_SCALES]
    out.append(Cell("rotorpy", "wind", WIND[1], f"rotorpy, wind {WIND[1]:g} m/s² (y)", {"disturbance": WIND}))
    out.append(Cell("rotorpy", "brushless", 1.0, "rotorpy Crazyflie brushless", {"rotorpy_vehicle": "crazyfliebrushless"}))
    return out


def firmware_cells() -> list[Cell]:
    """The firmware family (module doc): the firmware-style Crazyflie as its firmware sets it, its
    attitude PID gains (roll and pitch k_p, k_i) halved and doubled, its motor lag doubled, a wind."""
    from ..simulation.firmware_plant import FIRMWARE_DEFAULTS as F
    out = [Cell("firmware", "nominal", 1.0, "firmware-style Crazyflie", {})]
    for s in GAIN_SCALES:
        out.append(Cell("firmware", "attitude PID", s, f"firmware, attitude PID × {s:g}", {"firmware_params": {
            k: s * F[k] for k in ("roll_kp", "roll_ki", "pitch_kp", "pitch_ki")}}))
    out.append(Cell("firmware", "tau_m", 2.0, "firmware, tau_m × 2", {"firmware_params": {"tau_m": 2 * F["tau_m"]}}))
    out.append(Cell("firmware", "wind", WIND[1], f"firmware, wind {WIND[1]:g} m/s² (y)", {"disturbance": WIND}))
    return out


def cells(family: str = "all") -> list[Cell]:
    """The cells of ``family`` (``"own"``, ``"rotorpy"``, ``"firmware"`` or ``"all"``)."""
    checks.choice("family", family, FAMILIES + ("all",))
    make = {"own": own_cells, "rotorpy": rotorpy_cells, "firmware": firmware_cells}
    return [c for f in FAMILIES if family in (f, "all") for c in make[f]()]


# ---------------------------------------------------------------- the plant of a run
def plant_settings(cell: Cell, file_plant, measured: bool, noisy: bool):
    """The PlantSettings of one run: the cell's vehicle, one-step delay, the measured attitude when
    ``measured``, and (``noisy``) the controller file's noise, attitude noise, yaw random walk
    (own family; rotorpy holds its yaw) and seed."""
    from ..simulation.plant import PlantSettings
    kw = {"delay_steps": 1, "measure_attitude": bool(measured)}
    if cell.family == "own":
        kw.update(OWN_NOMINAL)
    else:
        kw["kind"] = cell.family
    kw.update(cell.settings)
    if noisy and file_plant is not None:
        kw.update(noise_std=file_plant.noise_std, attitude_noise_std=file_plant.attitude_noise_std, seed=file_plant.seed)
        if cell.family == "own":
            kw.update(yaw_model=file_plant.yaw_model, yaw_rate_std=file_plant.yaw_rate_std)
    return PlantSettings(**kw)


# ---------------------------------------------------------------- metrics
def run_metrics(result, scenario) -> dict:
    """The metrics of one run (module doc)."""
    from ..simulation.metrics import (convergence_time, input_violation, realtime_report, setpoint_rate_rms,
                                      setpoint_reversals, tail_max_position)
    veh = scenario.design.spec.vehicle
    dt = veh.dt
    L = result.log[result.log["action"] != "final"]
    ms = 1e3 * L["total_s"].to_numpy()
    t_end = float(result.log["t"].iloc[-1])
    conv = convergence_time(result) if result.completed else float("nan")
    converged = bool(result.completed and math.isfinite(conv) and conv <= t_end - 1.0 + 1e-9)
    rev = setpoint_reversals(result, dt) if result.completed else (-1, -1)
    rms = setpoint_rate_rms(result, dt) if result.completed else (float("nan"),) * 2
    rt = realtime_report(result, dt)
    return {"completed": bool(result.completed), "stopped": result.stopped or "",
            "convergence_s": conv if converged else float("nan"), "converged": converged,
            "residual_m": tail_max_position(result, dt) if result.completed else float("nan"),
            "reversals_roll": rev[0], "reversals_pitch": rev[1], "reversals": max(rev),
            "setpoint_rms_roll_deg": rms[0], "setpoint_rms_pitch_deg": rms[1], "setpoint_rms_deg": max(rms),
            "input_violation": input_violation(L[["T", "phi", "theta"]].dropna().to_numpy(), veh),
            "shifted_steps": int(L["action"].astype(str).str.startswith("shift").sum()),
            "median_ms": float(np.median(ms)) if len(ms) else float("nan"),
            "worst_ms": float(ms.max()) if len(ms) else float("nan"),
            "over_dt_share": rt["over_budget_share"]}


def step_response_times(cell: Cell, vehicle, sample_s: float = 0.01, duration_s: float = 1.0) -> dict:
    """63 % step times [s] of the cell's vehicle measured open loop: a 5° roll step and a 10 %
    thrust step from hover (:func:`~thrust_nmpc.analysis.identification.step_times`); for the own
    family also the value its settings give."""
    from ..analysis.identification import step_times
    from ..simulation.plant import PlantSettings
    n = int(round(duration_s / sample_s))
    c = np.tile(vehicle.u_e, (n, 1))
    c[5:] = [1.1 * vehicle.g, math.radians(5.0), 0.0]
    if cell.family in ("rotorpy", "firmware"):
        from ..simulation.plant import make_plant
        from ..simulation.rotorpy_plant import inner_loop_log
        ps = PlantSettings(kind=cell.family, **{k: v for k, v in cell.settings.items() if k != "disturbance"})
        df = inner_loop_log(make_plant(ps, vehicle, 0.0, 1), c, sample_s)
        roll = step_times(df.t, df.phi_cmd, df.phi_meas)
        thrust = step_times(df.t, df.T_cmd, df.T_meas)
        return {"t63_roll_s": roll["t63_s"], "t63_thrust_s": thrust["t63_s"]}
    ps = PlantSettings(**{**OWN_NOMINAL, **cell.settings})
    return {"t63_roll_s": ps.step_time_63("roll"), "t63_thrust_s": ps.delay_thrust + ps.tau_thrust}


# ---------------------------------------------------------------- one task: one cell, one controller
def _scenario(path: str):
    from ..io.scenario_files import load_scenario
    from .cache import worker_cached
    return worker_cached("matrix-scenario", str(path), lambda: load_scenario(path)[0], size=8)


def _fly(scenario, cell: Cell, measured: bool, noisy: bool, steps: int):
    from ..simulation.closed_loop import RunOptions, run_closed_loop
    from .cache import cached_controller
    plant = plant_settings(cell, scenario.plant, measured, noisy)
    return run_closed_loop(scenario, options=RunOptions(steps=steps, plant=plant), controller=cached_controller(scenario))


def cell_task(cell: Cell, controller_file: str, steps: int = 80, identify: bool = False,
              identified_dir: str | None = None) -> list[dict]:
    """The runs of one cell with one controller file (module doc): rows of :func:`run_metrics`,
    one per (variant, measurement, noise)."""
    sc = _scenario(controller_file).with_settings(mode="persistent")
    base = {"cell": cell.label, "cell_key": cell.key, "family": cell.family, "factor": cell.factor,
            "level": cell.level, "controller_file": str(controller_file), "controller": sc.name, "scheme": sc.controller}
    extra: dict = {}
    if cell.family != "own" or identify:
        extra.update(step_response_times(cell, sc.design.spec.vehicle))
    rows, logs = [], {}
    for measured in (False, True):
        for noisy in (False, True):
            t0 = time.perf_counter()
            r = _fly(sc, cell, measured, noisy, steps)
            logs[(measured, noisy)] = r
            rows.append({**base, **extra, "variant": "nominal", "measurement": MEASUREMENTS[measured],
                         "noise": NOISES[noisy], **run_metrics(r, sc), "wall_s": time.perf_counter() - t0})
    if identify:
        rows += _identify_then_fly(cell, controller_file, sc, logs[(False, False)], base, extra, steps, identified_dir)
    return rows


def _identify_then_fly(cell, controller_file, sc, log_result, base, extra, steps, identified_dir) -> list[dict]:
    from ..analysis.identification import identify_log, write_identified
    rows = []
    tmp = None
    folder = identified_dir
    if folder is None:
        tmp = tempfile.TemporaryDirectory(prefix="thrust_nmpc_identified_")
        folder = tmp.name
    folder = Path(folder) / cell.key.replace("/", "_").replace(" ", "_")
    try:
        report = identify_log(log_result.log)
        files = write_identified(report, folder, scenarios=[controller_file], source=f"{cell.label} (clean p, v run)")
        sc_id = _scenario(files["scenarios"][0]).with_settings(mode="persistent")
        fit = {f"id_{k}": v for k, v in report.summary().items()}
        for measured in (False, True):
            for noisy in (False, True):
                t0 = time.perf_counter()
                r = _fly(sc_id, cell, measured, noisy, steps)
                rows.append({**base, **extra, **fit, "variant": "identified", "measurement": MEASUREMENTS[measured],
                             "noise": NOISES[noisy], **run_metrics(r, sc_id), "wall_s": time.perf_counter() - t0})
    except (ParameterError, CertificateError) as exc:   # identification refused the log, or the identified
        # model's files cannot be certified with the controllers' tuning: recorded, not hidden
        for measured in (False, True):
            for noisy in (False, True):
                rows.append({**base, **extra, "variant": "identified", "measurement": MEASUREMENTS[measured],
                             "noise": NOISES[noisy], "completed": False, "converged": False,
                             "stopped": f"identify: {exc}"})
    finally:
        if tmp is not None:
            tmp.cleanup()
    return rows


def matrix_campaign(family: str = "all", controller_files=CONTROLLER_FILES, steps: int = 80, identify: str = "rotorpy",
                    only: str | None = None, identified_dir: str | None = None, name: str = "flight-matrix") -> Campaign:
    """The matrix as a campaign: one task per (cell, controller file).  ``identify``: the families
    where identify-then-fly runs (``"rotorpy"``, ``"all"``, ``"none"``); ``only``: a substring
    of the cell labels or keys to keep."""
    checks.choice("identify", identify, FAMILIES + ("all", "none"))
    steps = checks.integer("steps", steps, low=10)
    chosen = [c for c in cells(family) if only is None or only in c.label or only in c.key]
    if not chosen:
        raise ParameterError(f"no cell of family {family!r} matches {only!r}")
    files = [str(f) for f in controller_files]
    if not files:
        raise ParameterError("controller_files: give at least one controller file")
    tasks = []
    for c in chosen:
        ident = identify == "all" or identify == c.family
        for f in files:
            tasks.append(Task(f"{c.key}/{Path(f).stem}", cell_task, (c, f, steps, ident, identified_dir)))
    spec = {"family": family, "controllers": files, "steps": steps, "identify": identify, "only": only,
            "cells": [c.key for c in chosen]}
    return Campaign(name, tasks, spec)


# ---------------------------------------------------------------- the summary (targets)
def _worst(g: pd.DataFrame) -> str:
    bad = g[~g["converged"].astype(bool)]
    if len(bad):
        r = bad.iloc[0]
        return f"{r['cell']} ({r['measurement']}, {r['noise']}): not converged"
    r = g.loc[g["convergence_s"].idxmax()]
    return f"{r['cell']} ({r['measurement']}, {r['noise']}): {r['convergence_s']:.1f} s"


def measured_penalty(df: pd.DataFrame) -> pd.DataFrame:
    """Per (controller, variant, cell, noise): how much worse the measured attitude is than p, v
    alone — convergence time difference [s] (inf when only p, v converges) and residual difference [m]."""
    key = ["controller", "variant", "cell", "noise"]
    pv = df[df["measurement"] == MEASUREMENTS[0]].set_index(key)
    att = df[df["measurement"] == MEASUREMENTS[1]].set_index(key)
    cols = ["convergence_s", "residual_m", "converged"]
    j = pv[cols].join(att[cols].add_suffix("_att"), how="inner")
    dconv = np.where(j["converged_att"].astype(bool), j["convergence_s_att"] - j["convergence_s"].fillna(np.inf),
                     np.where(j["converged"].astype(bool), np.inf, 0.0))
    return pd.DataFrame({"dconv_s": dconv, "dresidual_m": j["residual_m_att"] - j["residual_m"]}, index=j.index).reset_index()


def summary(df: pd.DataFrame) -> pd.DataFrame:
    """One line per (controller, variant): the worst cell, the share of runs within the 90 %
    target, whether every run is within the all-runs target, and each of the other targets."""
    out = []
    df = df.copy()
    pen = measured_penalty(df)
    for (ctrl, variant), g in df.groupby(["controller", "variant"], sort=False):
        scheme = g["scheme"].iloc[0]
        c90, call = TARGETS["conv_90_s"].get(scheme, np.nan), TARGETS["conv_all_s"].get(scheme, np.nan)
        conv = g["convergence_s"].where(g["converged"].astype(bool), np.inf)
        clean, noisy = g[g["noise"] == "clean"], g[g["noise"] == "noisy"]
        p = pen[(pen["controller"] == ctrl) & (pen["variant"] == variant)]
        share90 = float((conv <= c90).mean())
        line = {"controller": ctrl, "variant": variant, "runs": len(g), "cells": g["cell"].nunique(),
                "worst cell": _worst(g),
                "share <= 90 % target": share90, "meets 90 % target": share90 >= TARGETS["share"],
                "all within all-runs target": bool((conv <= call).all()),
                "clean residual <= 1 mm": float((clean["residual_m"] <= TARGETS["clean_residual_m"]).mean()),
                "clean reversals <= 10": float((clean["reversals"].between(0, TARGETS["clean_reversals"])).mean()),
                "noisy residual <= 3 mm": float((noisy["residual_m"] <= TARGETS["noisy_residual_m"]).mean()),
                "noisy set-point RMS <= 1.5°": float((noisy["setpoint_rms_deg"] <= TARGETS["noisy_rms_deg"]).mean()),
                "measured attitude not worse": float(((p["dconv_s"] <= TARGETS["measured_conv_s"])
                                                      & (p["dresidual_m"].fillna(np.inf) <= TARGETS["measured_residual_m"])).mean())
                if len(p) else float("nan"),
                "inputs in U": bool((g["input_violation"].fillna(0) <= 1e-9).all()),
                "median / worst ms": f"{g['median_ms'].median():.0f} / {g['worst_ms'].max():.0f}"}
        out.append(line)
    return pd.DataFrame(out)


__all__ = ["Cell", "cells", "own_cells", "rotorpy_cells", "plant_settings", "run_metrics", "cell_task",
           "matrix_campaign", "summary", "measured_penalty", "step_response_times", "TARGETS", "FAMILIES",
           "CONTROLLER_FILES"]
