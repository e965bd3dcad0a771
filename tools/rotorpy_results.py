"""Measurements behind ``results/rotorpy.md``: rotorpy's inner loop and the paper's controllers on it.

    .venv/bin/python tools/rotorpy_results.py --out out/rotorpy         # ~10-20 min on 2 cores
    .venv/bin/python tools/rotorpy_results.py --out out/rotorpy --only inner

1. The inner loop of rotorpy's Crazyflie (``cmd_ctatt`` at 500 Hz): steps of roll 5°, pitch −4°
   and thrust g -> 1.1 g, logged every 2 ms (and resampled every 10 ms and 100 ms): the 63 % / 95 %
   times, settling and final fraction (``step_times``), what rotorpy's parameters imply (the
   linearised loop ``attitude_transfer_function``), and the first-order fits of ``thrust-nmpc
   identify`` with and without dead time.
2. The paper's controllers (the translational-model NMPC-t of Table III and u-NMPC of Table IV,
   as in ``scenarios/experiment-*-paper.toml``, uncompensated; the flight controllers on rotorpy are
   ``benchmarks/flight_matrix.py --plant rotorpy``) on rotorpy from Section VI's x0 for 8 s,
   with and without the one-step delay, without and with the experiment files' measurement
   noise, with a 3 % thrust deficit, and with the delay compensated (``delay_steps`` = 1: the
   controller predicts through its own pending input); every metric from ``thrust_nmpc.simulation.metrics``
   (via ``reports.tables.table_v_row`` and ``metrics.assess``).

Writes ``inner_loop.csv``, ``inner_loop_fits.csv``, ``closed_loop.csv``, one CSV log per run and
``rotorpy_tables.md`` into ``--out``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import signal

from thrust_nmpc.analysis.identification import fit_first_order, identify, step_times
from thrust_nmpc.io import load_scenario, load_vehicle, scenario_path
from thrust_nmpc.nmpc.result import SUCCESS
from thrust_nmpc.reports.markdown import markdown
from thrust_nmpc.reports.tables import table_v_row
from thrust_nmpc.simulation.closed_loop import RunOptions, run_closed_loop
from thrust_nmpc.simulation.metrics import assess, tail_window
from thrust_nmpc.simulation.plant import PlantSettings, plant_of_kind
from thrust_nmpc.simulation.rotorpy_plant import RotorpyPlant, attitude_transfer_function, inner_loop_log

AXES = {"roll": ("phi_cmd", "phi_meas"), "pitch": ("theta_cmd", "theta_meas"), "thrust": ("T_cmd", "T_meas")}


def inner_loop(out: Path) -> str:
    veh = load_vehicle("crazyflie2")
    pl = RotorpyPlant(veh, PlantSettings(kind="rotorpy"))
    dt, n = 0.002, 1000                                      # 2 s at 500 Hz, steps at 0.1 s
    c = np.tile(veh.u_e, (n, 1))
    c[50:] = [1.1 * veh.g, math.radians(5), math.radians(-4)]
    df = inner_loop_log(pl, c, dt)
    df.to_csv(out / "inner_loop.csv", index=False)
    num, den = attitude_transfer_function(pl.params)
    tl, yl = signal.step((num, den), T=np.arange(0, 2.0, 1e-4))
    lin = step_times(np.r_[-1e-4, tl], np.r_[0.0, np.ones_like(tl)], np.r_[0.0, yl])
    rows = []
    for axis, (cc, mm) in AXES.items():
        st = step_times(df.t, df[cc], df[mm])
        rows.append({"axis": axis, "source": "rotorpy (500 Hz log)", **st})
    rows.append({"axis": "roll/pitch", "source": "implied: k_p/(τ_m s³+s²+k_d s+k_p)", **lin})
    rows.append({"axis": "thrust", "source": "implied: 1/(τ_m s+1)", "t63_s": pl.params["tau_m"],
                 "t95_s": 3 * pl.params["tau_m"], "settle5_s": 3 * pl.params["tau_m"], "final": 1.0})
    steps = pd.DataFrame(rows)
    fits = []
    for sample_s in (0.002, 0.01, 0.1):
        k = round(sample_s / dt)
        sub = df.iloc[::k].reset_index(drop=True)
        for dead in (False, True):
            for axis, f in identify(sub, delay=dead, max_delay_s=0.1).items():
                fits.append({"log_every_s": sample_s, "dead_time": dead, "axis": axis, "tau_s": f.tau,
                             "gain": f.gain, "delay_s": f.delay, "r2": f.r2, "rmse": f.rmse})
    sysd = signal.cont2discrete(signal.tf2ss(num, den), 0.01, method="zoh")
    u = df.phi_cmd.iloc[::5].to_numpy()
    _, y, _ = signal.dlsim(sysd, u)
    f = fit_first_order(u, y[:, 0], 0.01, delay=False)
    fits.append({"log_every_s": 0.01, "dead_time": False, "axis": "roll (implied loop)", "tau_s": f.tau,
                 "gain": f.gain, "delay_s": 0.0, "r2": f.r2, "rmse": f.rmse})
    fits = pd.DataFrame(fits)
    fits.to_csv(out / "inner_loop_fits.csv", index=False)
    return ("### Step responses\n\n" + markdown(steps, "{:.3f}") + "\n### First-order fits (thrust-nmpc identify)\n\n"
            + markdown(fits, "{:.4f}"))


def closed_loops(out: Path, steps: int, labels=()) -> str:
    runs = []
    for key in ("experiment-nmpc-t-paper", "experiment-u-nmpc-paper"):
        sc, paper = load_scenario(scenario_path(key))
        sc = sc.with_settings(mode="persistent", delay_steps=0)
        base = plant_of_kind(sc.plant, "rotorpy")          # the file's delay (1), noise, seed
        quiet = replace(base, noise_std=(0.0, 0.0, 0.0))
        variants = [("delay 1", quiet), ("no delay", replace(quiet, delay_steps=0)),
                    ("delay 1, noise", base), ("no delay, noise", replace(base, delay_steps=0)),
                    ("no delay, thrust 0.97", replace(quiet, delay_steps=0, gain_thrust=0.97))]
        if key == "experiment-nmpc-t-paper":
            variants.append(("delay 1, on_failure=shift", quiet))
        variants.append(("delay 1, compensated", quiet))
        for label, ps in variants:
            if labels and not any(w in label for w in labels):
                continue
            s = sc.with_settings(on_failure="shift") if "shift" in label else sc
            s = s.with_settings(delay_steps=ps.delay_steps) if "compensated" in label else s
            runs.append((key, label, s.replace(plant=ps), paper))
    rows = []
    for i, (key, label, sc, paper) in enumerate(runs, 1):
        t0 = time.perf_counter()
        res = run_closed_loop(sc, options=RunOptions(steps=steps))
        name = f"{key}_{label.replace(', ', '_').replace(' ', '-').replace('=', '-')}.csv"
        res.to_csv(out / name)
        veh = sc.design.spec.vehicle
        row = table_v_row(res, sc, paper)
        a = assess(res, veh)
        L = res.log[res.log["action"] != "final"]
        tail = tail_window(res, veh.dt)
        rows.append({
            "controller": sc.controller, "plant": f"rotorpy, {label}", "completed": res.completed,
            "stopped_at_k": int(L["k"].iloc[-1]) if not res.completed else "",
            "convergence_s": row["convergence_s"], "residual_m": row["residual_amplitude_m"],
            "offset_m": a["offset_m"], "altitude_offset_m": float(tail[:, 2].mean()),
            "final_speed": a["final_speed"], "inputs_in_U": a["inputs_in_U"],
            "max_T_applied": float(L["T"].max()),
            "failed_solves": int((~L["status"].isin(SUCCESS + ("n/a",))).sum()),
            "non_mpc_steps": int(L["action"].str.startswith(("shift", "local")).sum()),
            "phi_sign_changes_last_2s": int(np.sum(np.diff(np.sign(L["phi"].to_numpy()[-20:])) != 0)),
            "phi_saturated_share_last_2s": float(np.mean(np.abs(L["phi"].to_numpy()[-20:]) >= veh.eps_c - 1e-6)),
            "compute_median_ms": row["compute_median_ms"], "over_budget_share": row["over_budget_share"],
            "paper_hardware_s": row["paper_convergence_s"], "stopped": (res.stopped or "")[:90],
        })
        print(f"[{i}/{len(runs)}] {key} {label}: {'completed' if res.completed else 'STOPPED'}, convergence "
              f"{row['convergence_s']:.2f} s, residual {row['residual_amplitude_m']:.4f} m "
              f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    table = pd.DataFrame(rows)
    table.to_csv(out / "closed_loop.csv", index=False)
    return "### The paper's controllers on rotorpy (x0 of Section VI, 8 s)\n\n" + markdown(table.drop(columns=["stopped"]))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="out/rotorpy")
    p.add_argument("--only", choices=["inner", "closed"], default=None)
    p.add_argument("--steps", type=int, default=80)
    p.add_argument("--labels", nargs="*", default=(), help="only the closed-loop variants whose label has one of these")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    parts = []
    if args.only in (None, "inner"):
        parts.append(inner_loop(out))
    if args.only in (None, "closed"):
        parts.append(closed_loops(out, args.steps, args.labels))
    text = "\n".join(parts)
    (out / "rotorpy_tables.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
