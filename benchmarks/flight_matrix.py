"""The experiment matrix of issue 10: the flight controllers (inner-loop-aware, delay-aware,
offset-free) and the paper's uncompensated ones, on the package's plant with the Crazyflie's
inner-loop lags, from Section VI's x0, one-step delay, 8 s runs.

Conditions (one row each, per controller):

* ``lag τ``: the plant's roll/pitch time constant τ ∈ {0.08, 0.1, 0.13, 0.16, 0.2} s (the
  controller keeps its file's nominal 0.13 s), motor lag 0.1 s, no thrust or wind mismatch;
* ``thrust 3 %``: τ = 0.13 s and 3 % less thrust than commanded (thrust_gain 0.97);
* ``wind 0.3``: τ = 0.13 s and a constant 0.3 m/s² lateral acceleration (y);
* ``experiment file``: the plant of ``scenarios/experiment-*.toml`` (τ = 0.13 s, thrust 0.97).

each with the file's yaw random walk and measurement noise ("noisy") and without them ("clean":
what is left is the controller's own motion — a limit cycle — not the noise).  Metrics:
convergence time (‖p‖ within 5 % of ‖p(0)‖ for the rest of the run; it must hold for at least the
last second), residual motion (max ‖p − mean p‖ over the last 2 s), steady offset (‖mean p‖ over
the last second), input violation, the spread of the roll/pitch set-points over the last 4 s (how
much the noise shakes them), and the computing time per step in persistent mode (worst
step, worst after the first, share over Δt).  Targets (issue 10): NMPC-t within 2.5 s, u-NMPC
within 4.5 s, residual <= 2 mm, offset <= 2 mm, inputs in U, every solve within Δt.

    .venv/bin/python benchmarks/flight_matrix.py --out results/flight      # ~5 min on 2 cores
    .venv/bin/python benchmarks/flight_matrix.py --quick                   # 3 conditions, clean only
    .venv/bin/python benchmarks/flight_matrix.py --plant rotorpy --jobs 2 --out results/flight-rotorpy

``--plant rotorpy`` runs the same controllers on rotorpy's Crazyflie (its own attitude loop and
motors: roll 63 % in 0.144 s, motor lag 0.073 s; ``results/rotorpy.md``) with the one-step delay:
conditions ``rotorpy`` (nominal), ``thrust 3 %`` (rotorpy given 3 % less thrust than commanded)
and ``wind 0.3 m/s² (y)`` (a constant lateral acceleration added to rotorpy's dynamics), clean and
with the experiment files' measurement noise (rotorpy has no yaw drift: it holds yaw).  ~40 s of
rotorpy per run (500 Hz in Python).  ``--jobs 2`` runs two closed loops at a time (the per-step
computing times are then measured with both cores busy).

Writes ``matrix.csv``, ``matrix.md``, ``summary.md`` and ``lags.png`` / ``mismatch.png`` in
``--out`` (default ``out/flight``).  Timings depend on the machine's load: run on a quiet one.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from dataclasses import replace

import numpy as np
import pandas as pd

from thrust_nmpc.io import load_scenario, scenario_path
from thrust_nmpc.reports.markdown import markdown
from thrust_nmpc.simulation import RunOptions, run_closed_loop
from thrust_nmpc.simulation.plant import PlantSettings, plant_of_kind
from thrust_nmpc.simulation.metrics import convergence_time, input_violation, realtime_report, residual_amplitude

CONTROLLERS = ["experiment-nmpc-t", "experiment-u-nmpc", "experiment-nmpc-t-paper", "experiment-u-nmpc-paper"]
TARGET_S = {"nmpc-t": 2.5, "u-nmpc": 4.5}
LAGS = [0.08, 0.1, 0.13, 0.16, 0.2]


def rotorpy_conditions() -> list[tuple[str, dict]]:
    """(label, rotorpy plant settings besides the delay and the noise)."""
    return [("rotorpy", {}), ("thrust 3 %", dict(thrust_gain=0.97)),
            ("wind 0.3 m/s² (y)", dict(disturbance=(0.0, 0.3, 0.0)))]


def conditions(quick: bool) -> list[tuple[str, dict]]:
    """(label, changes to the experiment plant)."""
    lags = [0.08, 0.2] if quick else LAGS
    out = [(f"lag τ = {t:g} s", dict(attitude_tau=t, thrust_gain=1.0)) for t in lags]
    out += [("thrust 3 %", dict(attitude_tau=0.13, thrust_gain=0.97)),
            ("wind 0.3 m/s² (y)", dict(attitude_tau=0.13, thrust_gain=1.0, disturbance=(0.0, 0.3, 0.0)))]
    if not quick:
        out.append(("experiment file", {}))
    return out


def metrics(res, sc) -> dict:
    """The row of one run (module doc)."""
    veh = sc.design.spec.vehicle
    dt = veh.dt
    L = res.log[res.log["action"] != "final"]
    ms = 1e3 * L["total_s"].to_numpy()
    t = res.log["t"].to_numpy()
    p = np.linalg.norm(res.states[:, :3], axis=1)
    conv = convergence_time(res)
    n_last = max(2, int(round(1.0 / dt)))
    rt = realtime_report(res, dt)
    return {
        "completed": res.completed, "stopped_at_k": (len(L) - 1) if not res.completed else -1,
        "convergence_s": conv, "converged": bool(res.completed and np.isfinite(conv) and conv <= t[-1] - 1.0),
        "max_position_last_s_m": float(p[-n_last:].max()),
        "residual_m": residual_amplitude(res, dt) if res.completed else np.nan,
        "offset_m": float(np.linalg.norm(res.states[-n_last:, :3].mean(axis=0))) if res.completed else np.nan,
        "input_violation": input_violation(L[["T", "phi", "theta"]].dropna().to_numpy(), veh),
        "setpoint_std_deg": float(np.degrees(L[["phi", "theta"]].iloc[-40:].to_numpy().std(axis=0).max()))
        if res.completed else np.nan,
        "median_ms": float(np.median(ms)) if len(ms) else np.nan,
        "worst_ms": float(ms.max()) if len(ms) else np.nan,
        "worst_after_first_ms": float(ms[1:].max()) if len(ms) > 1 else np.nan,
        "over_budget_share": rt["over_budget_share"], "worst_step_k": rt["worst_step_k"],
    }


def _plant(sc, changes: dict, noisy: bool, kind: str) -> PlantSettings:
    """The plant of one run: the experiment file's, changed (simulated), or rotorpy's vehicle under
    the file's delay and, when noisy, its noise and seed."""
    if kind == "rotorpy":
        plant = replace(plant_of_kind(sc.plant, "rotorpy"), **changes)
        return plant if noisy else replace(plant, noise_std=(0.0, 0.0, 0.0))
    plant = replace(sc.plant, **changes)
    if not noisy:
        plant = replace(plant, yaw_model="constant", yaw_rate_std=0.0, noise_std=(0.0, 0.0, 0.0))
    return plant


def _run(task) -> dict:
    """One closed loop of the matrix (a picklable task for ``--jobs``)."""
    key, label, changes, noisy, kind, steps = task
    sc = load_scenario(scenario_path(key))[0].with_settings(mode="persistent")
    plant = _plant(sc, changes, noisy, kind)
    t0 = time.perf_counter()
    res = run_closed_loop(sc, options=RunOptions(steps=steps, plant=plant))
    row = {"controller": key, "scheme": sc.controller, "condition": label, "noise": "noisy" if noisy else "clean",
           "plant": kind, "plant_tau_s": plant.taus[0] if kind != "rotorpy" else np.nan,
           "thrust_gain": plant.thrust_gain, "disturbance_y": plant.disturbance[1],
           "lag_condition": label.startswith("lag") or label == "rotorpy",
           **metrics(res, sc), "target_s": TARGET_S[sc.controller], "wall_s": time.perf_counter() - t0}
    return row


def run_matrix(quick: bool, steps: int, progress: bool = True, kind: str = "simulated", jobs: int = 1) -> pd.DataFrame:
    conds = rotorpy_conditions() if kind == "rotorpy" else conditions(quick)
    todo = [(k, lab, ch, noisy, kind, steps) for noisy in ((False,) if quick else (False, True))
            for lab, ch in conds for k in CONTROLLERS]
    rows = []

    def report(i, row):
        if progress:
            print(f"[{i}/{len(todo)}] {row['controller']:<24} {row['condition']:<20} {row['noise']:<6} "
                  + (f"conv {row['convergence_s']:.1f} s, residual {1e3 * row['residual_m']:.1f} mm, "
                     f"offset {1e3 * row['offset_m']:.1f} mm" if row["completed"] else f"STOPPED at k = {row['stopped_at_k']}")
                  + f", worst {row['worst_ms']:.0f} ms ({row['wall_s']:.1f} s)", file=sys.stderr, flush=True)

    if jobs > 1:
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(jobs) as pool:
            for i, row in enumerate(pool.map(_run, todo), 1):
                rows.append(row)
                report(i, row)
    else:
        for i, task in enumerate(todo, 1):
            rows.append(_run(task))
            report(i, rows[-1])
    return pd.DataFrame(rows)


def _fmt(r) -> dict:
    mm = lambda v: "—" if not np.isfinite(v) else f"{1e3 * v:.1f}"  # noqa: E731
    conv = ("stopped at k = %d" % r["stopped_at_k"]) if not r["completed"] else (
        f"{r['convergence_s']:.1f}" if r["converged"] else "not converged")
    return {"controller": r["controller"], "condition": r["condition"], "noise": r["noise"],
            "convergence [s] (target)": f"{conv} ({r['target_s']:g})", "residual [mm]": mm(r["residual_m"]),
            "offset [mm]": mm(r["offset_m"]), "inputs in U": "yes" if r["input_violation"] <= 1e-9 else
            f"no ({r['input_violation']:.2g})", "roll/pitch set-point std, last 4 s [°]":
            "—" if not np.isfinite(r["setpoint_std_deg"]) else f"{r['setpoint_std_deg']:.2f}",
            "median / worst / worst after k=0 [ms]":
            f"{r['median_ms']:.0f} / {r['worst_ms']:.0f} / {r['worst_after_first_ms']:.0f}"}


def summary(df: pd.DataFrame) -> pd.DataFrame:
    """Per controller and noise: the worst convergence time, residual and offset over the
    conditions, whether every target holds."""
    out = []
    for (key, noise), g in df.groupby(["controller", "noise"], sort=False):
        lag = g[g["lag_condition"]]
        mis = g[~g["lag_condition"]]
        ok_conv = bool(lag["converged"].all() and (lag["convergence_s"] <= lag["target_s"]).all())
        out.append({"controller": key, "noise": noise,
                    "worst convergence over lags [s]": lag["convergence_s"].max() if lag["completed"].all() else np.nan,
                    "all converge within target": ok_conv,
                    "worst residual [mm]": 1e3 * g["residual_m"].max(),
                    "worst offset with mismatch [mm]": 1e3 * mis["offset_m"].max(),
                    "inputs in U": bool((g["input_violation"] <= 1e-9).all()),
                    "worst set-point std [°]": g["setpoint_std_deg"].max(),
                    "worst step [ms]": g["worst_ms"].max(), "worst step after k = 0 [ms]": g["worst_after_first_ms"].max(),
                    "runs stopped": int((~g["completed"]).sum())})
    return pd.DataFrame(out)


def figures(df: pd.DataFrame, out: str, steps: int) -> None:
    """‖p(t)‖ of the flight and paper controllers at the extreme lags and under the mismatches."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    scen = {k: load_scenario(scenario_path(k))[0].with_settings(mode="persistent") for k in CONTROLLERS}
    for name, conds in (("lags", [("lag τ = 0.08 s", dict(attitude_tau=0.08, thrust_gain=1.0)),
                                  ("lag τ = 0.2 s", dict(attitude_tau=0.2, thrust_gain=1.0))]),
                        ("mismatch", [("thrust 3 %", dict(attitude_tau=0.13, thrust_gain=0.97)),
                                      ("wind 0.3 m/s² (y)", dict(attitude_tau=0.13, thrust_gain=1.0,
                                                                 disturbance=(0.0, 0.3, 0.0)))])):
        fig, axes = plt.subplots(1, len(conds), figsize=(11, 3.8), sharey=True)
        for ax, (label, ch) in zip(axes, conds):
            for key in CONTROLLERS:
                sc = scen[key]
                r = run_closed_loop(sc, options=RunOptions(steps=steps, plant=replace(sc.plant, **ch)))
                p = np.linalg.norm(r.states[:, :3], axis=1)
                ax.semilogy(r.log["t"], np.maximum(p, 1e-5), label=key + ("" if r.completed else " (stopped)"),
                            ls="-" if "paper" not in key else "--")
            ax.axhline(0.05 * 0.1803, color="gray", lw=0.8, ls=":")
            ax.set_title(f"{label} (noise, yaw drift, 1-step delay)")
            ax.set_xlabel("t [s]")
        axes[0].set_ylabel("‖p‖ [m]")
        axes[0].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(os.path.join(out, f"{name}.png"), dpi=120)
        plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out/flight", help="output folder (default out/flight)")
    ap.add_argument("--steps", type=int, default=80, help="steps per run (default 80 = 8 s)")
    ap.add_argument("--quick", action="store_true", help="two lags and the two mismatches, clean only")
    ap.add_argument("--no-figures", action="store_true")
    ap.add_argument("--plant", choices=["simulated", "rotorpy"], default="simulated",
                    help="the package's plant with the lag sweep (default) or rotorpy's Crazyflie")
    ap.add_argument("--jobs", type=int, default=1, help="closed loops run at a time (default 1)")
    args = ap.parse_args(argv)
    if args.jobs < 1:
        ap.error(f"--jobs={args.jobs} must be at least 1")
    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    df = run_matrix(args.quick, args.steps, kind=args.plant, jobs=args.jobs)
    df.to_csv(os.path.join(args.out, "matrix.csv"), index=False)
    head = (f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average "
            f"{os.getloadavg()[0]:.1f} at the end; {time.perf_counter() - t0:.0f} s.\n\n")
    with open(os.path.join(args.out, "matrix.md"), "w") as fh:
        fh.write(head + markdown(pd.DataFrame([_fmt(r) for _, r in df.iterrows()])))
    s = summary(df)
    with open(os.path.join(args.out, "summary.md"), "w") as fh:
        fh.write(head + markdown(s))
    print(markdown(s))
    if not args.no_figures and args.plant == "simulated":
        figures(df, args.out, args.steps)
    return 0


if __name__ == "__main__":
    sys.exit(main())
