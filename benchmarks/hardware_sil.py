"""Software in the loop: the flight files flown by ``thrust-nmpc fly --sim rotorpy`` on the wall clock,
against the lock-step rotorpy runs of the same files; writes the report ``results/hardware-sil.md``.

    .venv/bin/python benchmarks/hardware_sil.py --out out/hardware-sil.md          # the whole report
    .venv/bin/python benchmarks/hardware_sil.py --quick --out out/sil.md               # one solver, no competitor

Two parts, for ``experiment-u-nmpc`` and ``experiment-nmpc-t``:

1. **Convergence, SIL against lock-step** (measurement noise off in both, the files' solver): the
   lock-step run is ``run_closed_loop`` on rotorpy's Crazyflie from x0 with the file's one-step
   delay (what ``thrust-nmpc run FILE --plant rotorpy --mode persistent`` does); the SIL run takes off
   with the simulated high-level commander, hands over at x0 (within 5 mm and 2 cm/s) and flies the
   file's steps on the wall clock through the simulated link (4 ms latency, 2 ms log jitter), the
   set-point of x_k sent at t_{k+1}.  Convergence = the first t after which ‖p‖ stays within 5 % of
   ‖p(0)‖ (``thrust_nmpc.simulation.metrics.convergence_time``).
2. **Timing with one competing process** (a CPU-bound busy loop started by this script), the files'
   measurement noise, for the file's own solver (``casadi_sqp`` for the flight files, persistent),
   and ``cyipopt`` and ``casadi_ipopt`` beside it (persistent), every step measured (the flight is not ended after consecutive
   misses, as ``thrust-nmpc fly`` would: the misses are counted): period jitter (|send-to-send interval − Δt|) p50/p99/max,
   measurement age p50/p99, solve time p50/p99/max and deadline misses, and the convergence and
   residual motion of the noisy runs beside the lock-step one's.

The report says the machine's load average before and after: numbers taken on a shared machine are
contended, and the report says so.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from thrust_nmpc.crazyflie.config import load_crazyflie_config  # noqa: E402
from thrust_nmpc.crazyflie.sim_link import LinkQuality, SimulatedLink  # noqa: E402
from thrust_nmpc.crazyflie.simulator import SimParams  # noqa: E402
from thrust_nmpc.io.scenario_files import load_scenario, scenario_path  # noqa: E402
from thrust_nmpc.realtime.clock import Clock, SimulationClock, WallClock  # noqa: E402
from thrust_nmpc.simulation.closed_loop import run_closed_loop  # noqa: E402
from thrust_nmpc.simulation.metrics import convergence_time as _convergence, residual_amplitude as _residual  # noqa: E402
from thrust_nmpc.simulation.plant import plant_of_kind  # noqa: E402
from thrust_nmpc.station.flight import FlightController, FlightOptions, fly  # noqa: E402

FILES = ("experiment-u-nmpc", "experiment-nmpc-t")
SOLVERS = ("cyipopt", "casadi_ipopt", "casadi_sqp")


def lock_step(sc, noise: bool):
    plant = plant_of_kind(sc.plant, "rotorpy", sc.psi)
    if not noise:
        plant = dataclasses.replace(plant, noise_std=(0.0, 0.0, 0.0))
    return run_closed_loop(sc.replace(plant=plant).with_settings(mode="persistent"))


def sil(sc, cfg, solver: str, noise: bool, inner_rate_hz: float = 500.0, clock_scale: float = 1.0,
        sim_clock: str = "wall"):
    sc = sc.with_settings(solver=solver, mode="persistent", on_failure="shift")
    ctrl = FlightController(sc.design, sc.settings, state_constraints=sc.state_constraints)
    ctrl.make_step(sc.x0, sc.psi)
    ctrl.reset()
    plant = sc.plant
    params = SimParams(noise_std=tuple(plant.noise_std) if noise else (0.0, 0.0, 0.0), seed=plant.seed,
                       thrust_map=cfg.thrust_map, inner_rate_hz=inner_rate_hz)
    clock = SimulationClock(clock_scale) if sim_clock == "simulation" else (
        WallClock() if clock_scale == 1 else Clock(clock_scale))
    link = SimulatedLink(clock, params, LinkQuality(seed=plant.seed))
    options = FlightOptions(handover_radius=0.005, handover_speed=0.02, handover_timeout_s=8.0,
                            max_consecutive_misses=10_000)    # measure every step: misses are counted, not landed on
    res = fly(sc, link, cfg, options, controller=ctrl)
    return res, link.vehicle.lag_max_s


def convergence_time(res):
    return _convergence(res) if len(res.log) > 2 else float("nan")


def residual_amplitude(res, dt):
    return _residual(res, dt) if len(res.log) > 2 else float("nan")


def _ms(v):
    return "—" if v is None or not np.isfinite(v) else f"{v:.1f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="out/hardware-sil.md", help="the report (default out/hardware-sil.md)")
    ap.add_argument("--quick", action="store_true", help="the files' solver only, no competing process")
    ap.add_argument("--files", nargs="+", default=list(FILES))
    ap.add_argument("--solvers", nargs="+", default=None)
    ap.add_argument("--inner-rate", type=float, default=500.0,
                    help="the simulated inner loop's rate [Hz] (default 500, the Crazyflie's and the lock-step runs'; "
                         "lower it only on a machine too busy to simulate 500 Hz in real time, and say so)")
    ap.add_argument("--clock-scale", type=float, default=1.0,
                    help="simulated seconds per wall second (default 1: the wall clock; < 1 gives a busy machine time "
                         "to simulate: the convergence is then comparable, the timing numbers are not real)")
    ap.add_argument("--sim-clock", choices=["wall", "simulation"], default="wall",
                    help="simulation: the simulated vehicle's own time, at most --clock-scale times real time and "
                         "slower on a busy machine (the closed loop is then comparable, no timing number is real)")
    args = ap.parse_args(argv)
    load0 = os.getloadavg()
    started = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    conv_rows, timing_rows = [], []
    for name in args.files:
        sc, _ = load_scenario(scenario_path(name))
        cfg = load_crazyflie_config(scenario_path(name))
        print(f"[{name}] lock-step rotorpy (clean, noisy) ...", flush=True)
        ls_clean, ls_noisy = lock_step(sc, False), lock_step(sc, True)
        print(f"[{name}] SIL clean ({sc.settings.solver}) ...", flush=True)
        r, lag = sil(sc, cfg, sc.settings.solver, noise=False, inner_rate_hz=args.inner_rate, clock_scale=args.clock_scale,
                     sim_clock=args.sim_clock)
        c_ls, c_sil = convergence_time(ls_clean), convergence_time(r)
        conv_rows.append((name, sc.settings.solver, c_ls, c_sil, c_sil - c_ls, r.outcome, r.stats.get("deadline_misses")))
        solvers = args.solvers or ([sc.settings.solver] if args.quick else
                                   list(dict.fromkeys([sc.settings.solver, *SOLVERS])))
        competitor = None
        if not args.quick:
            competitor = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        try:
            for solver in solvers:
                print(f"[{name}] SIL with the files' noise, {solver} ...", flush=True)
                r, lag = sil(sc, cfg, solver, noise=True, inner_rate_hz=args.inner_rate, clock_scale=args.clock_scale,
                     sim_clock=args.sim_clock)
                timing_rows.append((name, solver, r.stats, convergence_time(r), residual_amplitude(r, 0.1),
                                    convergence_time(ls_noisy), residual_amplitude(ls_noisy, 0.1), r.outcome, lag))
        finally:
            if competitor is not None:
                competitor.kill()
                competitor.wait()
    load1 = os.getloadavg()
    contended = max(load0[0], load1[0]) > 1.5
    extra = "" if args.quick else ", plus the script's one competing process"
    if contended:
        label = (f"**contended**: the machine was shared (load average {load0[0]:.1f} / {load0[1]:.1f} before, "
                 f"{load1[0]:.1f} / {load1[1]:.1f} after, 1 / 5 min, on 2 cores){extra}")
    else:
        label = f"quiet machine (load average {load0[0]:.1f} before, {load1[0]:.1f} after){extra}"
    lines = ["# Software in the loop: the flight files on the simulated Crazyflie, on the wall clock", "",
             f"Produced by `.venv/bin/python benchmarks/hardware_sil.py{' --quick' if args.quick else ''}"
             f"{'' if args.inner_rate == 500 else f' --inner-rate {args.inner_rate:g}'}"
             f"{'' if args.clock_scale == 1 else f' --clock-scale {args.clock_scale:g}'}"
             f"{'' if args.sim_clock == 'wall' else ' --sim-clock simulation'} --out {args.out}` at {started}; "
             f"{label}.  Method: the docstring of `benchmarks/hardware_sil.py`; the "
             "flight: `thrust_nmpc/station/flight.py`, the simulated vehicle: `thrust_nmpc/crazyflie/simulator.py`.",
             "", "## Convergence: SIL against the lock-step rotorpy run (noise off)", "",
             "| file | solver | lock-step [s] | SIL [s] | SIL − lock-step [s] | SIL outcome | deadline misses |",
             "|---|---|---|---|---|---|---|"]
    for name, solver, a, b, d, outcome, misses in conv_rows:
        lines.append(f"| {name} | {solver} | {a:.2f} | {b:.2f} | {d:+.2f} | {outcome} | {misses} |")
    lines += ["", "## Timing with one competing process (the files' noise)", "",
              "| file | solver | jitter p50 / p99 / max [ms] | measurement age p50 / p99 [ms] | solve p50 / p99 / max [ms] "
              "| deadline misses | convergence SIL / lock-step [s] | residual SIL / lock-step [mm] | outcome | sim lag max [ms] |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for name, solver, s, c, res_amp, c_ls, res_ls, outcome, lag in timing_rows:
        lines.append(f"| {name} | {solver} | {_ms(s.get('jitter_p50_ms'))} / {_ms(s.get('jitter_p99_ms'))} / "
                     f"{_ms(s.get('jitter_max_ms'))} | {_ms(s.get('measurement_age_p50_ms'))} / "
                     f"{_ms(s.get('measurement_age_p99_ms'))} | {_ms(s.get('compute_p50_ms'))} / "
                     f"{_ms(s.get('compute_p99_ms'))} / {_ms(s.get('compute_max_ms'))} | {s.get('deadline_misses')} | "
                     f"{c:.2f} / {c_ls:.2f} | {1e3 * res_amp:.1f} / {1e3 * res_ls:.1f} | {outcome} | {1e3 * lag:.0f} |")
    lines += ["", "Targets (issue 19): |SIL − lock-step| ≤ 0.3 s, jitter p99 ≤ 5 ms, no deadline miss with the files' "
              "solver with one competing process.  The noisy runs' convergence is the last time ‖p‖ leaves a 5 % band "
              "(9 mm) that the files' noise (1 mm, 1 cm/s) makes the set-points dither in: compare the residual motion "
              "there, the clean table for the convergence itself.  `sim lag max` is how far the simulated vehicle fell "
              "behind the wall clock (its 500 Hz inner loop needs about a fifth of a core on a quiet machine).", ""]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
