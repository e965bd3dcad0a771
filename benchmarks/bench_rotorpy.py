"""The rotorpy plant's integration: speed and accuracy of the default path (rotorpy's equations and
controller on scalars, RK4; thrust_nmpc/simulation/rotorpy_plant.py) against rotorpy's own
``Multirotor.step`` (solve_ivp RK45), side by side in one run, and both against a tight reference
(rotorpy's step with DOP853, rtol 1e-11, atol 1e-12).

Each vehicle flies the same 8 s of random held commands in U (4) (seeded), with a 0.3 m/s² wind;
the table gives the seconds per simulated second of each path, their ratio, and the largest
difference to the reference over the run (position, velocity, roll/pitch, rotor thrust per mass).

    .venv/bin/python benchmarks/bench_rotorpy.py [--seconds 8] [--vehicles crazyflie crazyfliebrushless]
"""
import argparse
import time

import numpy as np


def fly(name: str, params: dict, integrator: str, U, reference: bool = False):
    from thrust_nmpc.io import load_vehicle
    from thrust_nmpc.simulation.plant import PlantSettings
    from thrust_nmpc.simulation.rotorpy_plant import RotorpyPlant
    veh = load_vehicle("rotorpy-crazyflie")
    pl = RotorpyPlant(veh, PlantSettings(kind="rotorpy", rotorpy_vehicle=name, rotorpy_params=params,
                                         disturbance=(0.0, 0.3, 0.0)), integrator=integrator)
    if reference:
        pl.multirotor.integrator_kwargs = {"method": "DOP853", "rtol": 1e-11, "atol": 1e-12}
    pl.reset(np.zeros(6))
    out = []
    t0 = time.perf_counter()
    for k, u in enumerate(U):
        pl.advance(k, u)
        a = pl.attitude()
        out.append(np.r_[pl.state, a["phi"], a["theta"], a["T"]])
    return np.array(out), time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--vehicles", nargs="+", default=["crazyflie", "crazyfliebrushless", "crazyflie:tau_m=0.144"])
    args = ap.parse_args(argv)
    n = int(round(args.seconds / 0.1))
    rng = np.random.default_rng(1)
    U = np.c_[rng.uniform(7, 13, n), rng.uniform(-0.17, 0.17, n), rng.uniform(-0.17, 0.17, n)]
    print("| vehicle | rk4 [s/s] | rotorpy RK45 [s/s] | ratio | rk4 − ref: p [m], v [m/s], φθ [rad], T [m/s²] "
          "| RK45 − ref: p, v, φθ, T |")
    print("|---|---|---|---|---|---|")
    for spec in args.vehicles:
        name, _, over = spec.partition(":")
        params = {k: float(v) for k, v in (kv.split("=") for kv in over.split(",") if kv)}
        ref, _ = fly(name, params, "DOP853", U, reference=True)
        fast, t_fast = fly(name, params, "rk4", U)
        own, t_own = fly(name, params, "RK45", U)

        def err(x):
            d = np.abs(x - ref).max(axis=0)
            return f"{d[:3].max():.1e}, {d[3:6].max():.1e}, {d[6:8].max():.1e}, {d[8]:.1e}"
        print(f"| {spec} | {t_fast / args.seconds:.3f} | {t_own / args.seconds:.3f} | {t_own / t_fast:.1f} | "
              f"{err(fast)} | {err(own)} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
