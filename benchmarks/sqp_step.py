"""Where a converged ``casadi_sqp`` step goes, and what accepting a step after fewer QPs would do.

For issue 13's follow-up (docs/solvers.md, "The direct HPIPM SQP"): per scenario, over a closed
loop run with the default options (warm steps by the direct HPIPM SQP),

* the QPs per warm step and the KKT error max(primal infeasibility, stationarity) before the first
  QP and after each one — the KKT check is what decides whether a step ends after one QP;
* **one-QP acceptance**: the closed loop when every warm step ends after its first QP whatever the
  check says (not converged: measured here only to show what the check protects), against the
  persistent cyipopt loop;
* **sqpmethod with max_iter = 1, continued while the check fails** (the previous backend with one
  QP per call): its median step against sqpmethod with max_iter = 50 (one call), side by side;
* a cProfile of the default path's warm steps (the functions with the largest own time).

    .venv/bin/python benchmarks/sqp_step.py --scenarios 1 3 --steps 60
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import time

import numpy as np

from thrust_nmpc.io import load_scenario, scenario_path
from thrust_nmpc.model import step
from thrust_nmpc.nmpc import Controller
from thrust_nmpc.nmpc.backends import stagewise_sqp as S
from thrust_nmpc.simulation import RunOptions, run_closed_loop


def loop(sc, steps, options=None, on_step=None):
    """The Controller's closed loop on the nominal model; wall time of each step after the first."""
    ctrl = Controller(sc.design, sc.settings.replace(solver="casadi_sqp", mode="persistent",
                                                     solver_options=options or {}))
    veh, x, ts, X = sc.design.spec.vehicle, sc.x0.copy(), [], [sc.x0.copy()]
    for k in range(steps):
        t0 = time.perf_counter()
        u = ctrl.make_step(x, sc.psi)
        if k:
            ts.append(time.perf_counter() - t0)
        if on_step:
            on_step(ctrl)
        x = step(x, u, sc.psi, veh)
        X.append(x)
    return np.array(ts), np.array(X), ctrl


def qp_counts(sc, steps):
    """QPs per warm step and the KKT errors along each (the direct path's own record)."""
    rec = []
    orig = S.StagewiseSQP.solve

    def solve(self, *a):
        sol = orig(self, *a)
        rec.append(sol.stats["kkt_errors"])
        return sol
    S.StagewiseSQP.solve = solve
    try:
        loop(sc, steps)
    finally:
        S.StagewiseSQP.solve = orig
    return rec


def one_qp_acceptance(sc, steps):
    """The closed loop when the direct path's first QP ends every warm step (check ignored)."""
    orig = S.StagewiseSQP.solve

    def solve(self, *a):
        self.max_qp = 1
        sol = orig(self, *a)
        return sol._replace(ok=True, status="optimal")      # what one-QP acceptance would do
    S.StagewiseSQP.solve = solve
    try:
        _, X, _ = loop(sc, steps)
    finally:
        S.StagewiseSQP.solve = orig
    return X


def sqpmethod_one_iteration(sc, steps, reps):
    """sqpmethod with max_iter = 1, called again from its end point while the check fails, against
    one sqpmethod call with max_iter = 50; both without the direct path, interleaved."""
    def continued(c):
        orig = c._run

        def run(call, w0, pval, lg, lx):
            sol = orig(call, w0, pval, lg, lx)
            n = max(sol.iterations, 0)
            while not sol.ok and sol.status == "max_iterations" and n < 50:
                sol = orig(call, sol.w, pval, sol.lam_g, sol.lam_x)
                n += max(sol.iterations, 0)
            return sol._replace(iterations=n)
        c._run = run
    best = {}
    for _ in range(reps):
        for name, opts in (("max_iter 50", {"direct": False}), ("max_iter 1, continued", {"direct": False,
                                                                                           "sqp.max_iter": 1})):
            ctrl = Controller(sc.design, sc.settings.replace(solver="casadi_sqp", mode="persistent",
                                                             solver_options=opts))
            if "continued" in name:
                continued(ctrl.solver.backend.compiled)
            veh, x, ts, X = sc.design.spec.vehicle, sc.x0.copy(), [], [sc.x0.copy()]
            for k in range(60):
                t0 = time.perf_counter()
                u = ctrl.make_step(x, sc.psi)
                if k:
                    ts.append(time.perf_counter() - t0)
                x = step(x, u, sc.psi, veh)
                X.append(x)
            med = 1e3 * float(np.median(ts))
            if name not in best or med < best[name][0]:
                best[name] = (med, np.array(X))
    return best


def profile(sc, steps, top):
    """cProfile of the default path's warm steps (own time, the largest ``top``)."""
    ctrl = Controller(sc.design, sc.settings.replace(solver="casadi_sqp", mode="persistent"))
    veh, x = sc.design.spec.vehicle, sc.x0.copy()
    u = ctrl.make_step(x, sc.psi)
    x = step(x, u, sc.psi, veh)
    pr = cProfile.Profile()
    for _ in range(steps):
        pr.enable()
        u = ctrl.make_step(x, sc.psi)
        pr.disable()
        x = step(x, u, sc.psi, veh)
    out = io.StringIO()
    pstats.Stats(pr, stream=out).sort_stats("tottime").print_stats(top)
    return out.getvalue()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", nargs="+", default=["1", "3"])
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--top", type=int, default=15)
    a = ap.parse_args(argv)
    import os
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    for key in a.scenarios:
        sc, _ = load_scenario(scenario_path(key))
        print(f"\n## {sc.name}")
        ref = run_closed_loop(sc.with_settings(mode="persistent"), options=RunOptions(steps=a.steps)).states
        rec = qp_counts(sc, a.steps)
        counts = np.bincount([len(e) - 1 for e in rec])
        after1 = [e[1] for e in rec if len(e) > 1]
        print("QPs per warm step (count of steps with 0, 1, 2, ... QPs):", counts.tolist())
        if after1:
            print(f"KKT error after the first QP: median {np.median(after1):.1e}, max {np.max(after1):.1e}, "
                  f"below 1e-8 on {sum(v <= 1e-8 for v in after1)} of {len(after1)} steps that needed a QP")
        X1 = one_qp_acceptance(sc, a.steps)
        _, X, _ = loop(sc, a.steps)
        print(f"closed loop vs persistent cyipopt: default {np.abs(X - ref).max():.1e}; "
              f"one-QP acceptance (check ignored) {np.abs(X1 - ref).max():.1e}")
        best = sqpmethod_one_iteration(sc, a.steps, a.repeat)
        (m50, X50), (m1, X1c) = best["max_iter 50"], best["max_iter 1, continued"]
        print(f"sqpmethod median step: max_iter 50 {m50:.3f} ms; max_iter 1 continued while the check fails "
              f"{m1:.3f} ms (closed loops differ by {np.abs(X50 - X1c).max():.1e})")
        print(f"\ncProfile of {a.steps - 1} warm steps (default path), by own time:")
        print("\n".join(line for line in profile(sc, a.steps - 1, a.top).splitlines() if line.strip())[:6000])
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
