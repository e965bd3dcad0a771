"""Two source trees of thrust_nmpc side by side: the median closed-loop step of each solve path,
measured in alternating subprocesses (A, B, A, B, ...), and the ratio B / A.

For a refactoring that must not slow a path down (e.g. a module split): export the tree before it,
``git archive <commit> thrust_nmpc | tar -x -C /tmp/before``, and compare it with the working tree::

    .venv/bin/python benchmarks/ab_trees.py /tmp/before . --scenarios 1 2 3 --repeat 5

Each child process runs the Controller's closed loop on the nominal model (1) (the user's loop:
``make_step`` then the model's step) for every (scenario, solver) in persistent mode and prints the
median time of its warm steps (wall time, or with ``--clock process`` the process's CPU time).  The parent keeps, per tree, the best median over the repeats
and prints both and their ratio.  On a contended machine only the ratios mean something.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

CHILD = r"""
import json, sys, time
import numpy as np
from thrust_nmpc.io import load_scenario
from thrust_nmpc.model import step
from thrust_nmpc.nmpc import Controller
scenarios, solvers, steps, clock = json.loads(sys.argv[1])
now = time.process_time if clock == "process" else time.perf_counter
out = {}
for key in scenarios:
    sc = load_scenario(key)[0]
    for solver in solvers:
        ctrl = Controller(sc.design, sc.settings.replace(solver=solver, mode="persistent"))
        x, ts = sc.x0.copy(), []
        for k in range(steps):
            t0 = now()
            u = ctrl.make_step(x, sc.psi)
            if k:
                ts.append(now() - t0)
            x = step(x, u, sc.psi, sc.design.spec.vehicle)
        out[f"{key}/{solver}"] = float(np.median(ts))
print(json.dumps(out))
"""


def run_tree(tree: Path, scenarios, solvers, steps, clock) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    r = subprocess.run([sys.executable, "-c", CHILD, json.dumps([scenarios, solvers, steps, clock])], capture_output=True,
                       text=True, env=env, cwd=str(tree), timeout=3600)
    if r.returncode != 0:
        raise SystemExit(f"{tree}: {r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", type=Path, help="the first tree (e.g. before a change)")
    ap.add_argument("b", type=Path, help="the second tree (e.g. after it)")
    ap.add_argument("--scenarios", nargs="+", default=["1", "3"])
    ap.add_argument("--solvers", nargs="+", default=["casadi_sqp", "casadi_sqp_rti", "casadi_fatrop", "casadi_ipopt",
                                                     "cyipopt"])
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--clock", choices=("wall", "process"), default="wall",
                    help="wall time, or the process's CPU time (less sensitive to a contended machine)")
    args = ap.parse_args(argv)
    best = {"a": {}, "b": {}}
    for rep in range(args.repeat):
        order = ("a", "b") if rep % 2 == 0 else ("b", "a")
        for which in order:
            res = run_tree(getattr(args, which).resolve(), args.scenarios, args.solvers, args.steps, args.clock)
            for k, v in res.items():
                best[which][k] = min(v, best[which].get(k, float("inf")))
    print(f"median warm step ({args.clock} clock), best of {args.repeat} interleaved runs ({args.steps} steps, "
          "persistent mode)")
    print(f"{'scenario/solver':<28} {'A ms':>9} {'B ms':>9} {'B / A':>7}")
    for k in best["a"]:
        a, b = best["a"][k] * 1e3, best["b"][k] * 1e3
        print(f"{k:<28} {a:9.3f} {b:9.3f} {b / a:7.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
