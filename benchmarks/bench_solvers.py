"""Side-by-side timing of the solve paths on Scenarios 1-3, in one process.

Paths: rebuild (new Pyomo model + SolverFactory('cyipopt') each step, the paper's stack),
persistent (PyNumero/ASL once, cyipopt with lean callbacks, warm start), the compiled CasADi
backend behind SolverFactory (casadi_ipopt, casadi_fatrop), and a plain CasADi reference written
directly in CasADi (benchmarks/casadi_reference.py) with IPOPT and fatrop.

Per path and scenario: median / mean / max ms per closed-loop step (one-off set-up excluded and
reported apart), median IPOPT iterations, the ratio to the rebuild path and to the plain CasADi
reference with the same solver, and a check that the closed loop equals the rebuild one.  Then a
profile of where each path spends a step.  Writes Markdown with ``--out``.

    .venv/bin/python benchmarks/bench_solvers.py --out results/benchmark.md
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from casadi_reference import CasadiReference  # noqa: E402

from thrust_nmpc.io import load_scenario, scenario_path  # noqa: E402
from thrust_nmpc.model import step  # noqa: E402
from thrust_nmpc.simulation import RunOptions, run_closed_loop  # noqa: E402

PATHS = [
    ("rebuild", dict(mode="rebuild", solver="cyipopt"), "ipopt"),
    ("persistent", dict(mode="persistent", solver="cyipopt"), "ipopt"),
    ("compiled casadi_ipopt", dict(mode="persistent", solver="casadi_ipopt"), "ipopt"),
    ("compiled casadi_fatrop", dict(mode="persistent", solver="casadi_fatrop"), "fatrop"),
]


def reference_loop(sc, solver, steps):
    d, s = sc.design, sc.design.spec
    t0 = time.perf_counter()
    ref = CasadiReference(s.N, s.Q, s.R, d.P if s.scheme == "nmpc-t" else None,
                          d.delta if s.scheme == "nmpc-t" else None, solver=solver)
    setup = time.perf_counter() - t0
    x = sc.x0.copy()
    X, ts, its = [x], [], []
    for _ in range(steps):
        t0 = time.perf_counter()
        u, _, it, ok, _ = ref.solve(x, sc.psi)
        ts.append(time.perf_counter() - t0)
        its.append(it)
        if not ok:
            raise RuntimeError(f"reference {solver} failed")
        u = np.clip(u, s.vehicle.u_lower, s.vehicle.u_upper)
        x = step(x, u, sc.psi, s.vehicle)
        X.append(x)
    return np.array(ts), np.array(its), np.array(X), setup


def stats(ts):
    ms = 1e3 * np.asarray(ts)
    return float(np.median(ms)), float(np.mean(ms)), float(np.max(ms))


def profile(sc):
    """Where a step goes, per path (second half of a run, warm)."""
    from thrust_nmpc.nmpc import NMPCProblem, build_model
    from thrust_nmpc.nmpc.backends.pynumero import PynumeroBackend
    from thrust_nmpc.nmpc.defaults import IPOPT_COLD, ipopt_options
    import pyomo.environ as pyo
    from pyomo.contrib.pynumero.interfaces.pyomo_nlp import PyomoNLP
    out = {}
    pr = NMPCProblem(sc.design)
    # rebuild: model construction, NL write + ASL load (PyomoNLP), the rest of the SolverFactory call
    tb, tn, tsolve = [], [], []
    opt = pyo.SolverFactory("cyipopt", options=ipopt_options(False))
    for _ in range(5):
        t0 = time.perf_counter(); m = build_model(pr, sc.x0, 0.0); t1 = time.perf_counter()
        PyomoNLP(m); t2 = time.perf_counter()
        res = opt.solve(m); t3 = time.perf_counter()
        tb.append(t1 - t0); tn.append(t2 - t1); tsolve.append(t3 - t2 - (t2 - t1))
        ipopt_wall = res.solver.wallclock_time
    out["rebuild"] = {"Pyomo model build": np.median(tb), "NL write + ASL load": np.median(tn),
                      "IPOPT incl. callbacks (SolverFactory)": ipopt_wall,
                      "rest of SolverFactory.solve (load results)": max(0.0, np.median(tsolve) - ipopt_wall)}
    # persistent: callbacks vs IPOPT proper
    fast = PynumeroBackend(pr)
    cb = fast.cb
    acc = {"t": 0.0}

    def timed(f):
        def g(*a):
            t0 = time.perf_counter(); r = f(*a); acc["t"] += time.perf_counter() - t0; return r
        return g
    for name in ("objective", "gradient", "constraints", "jacobian", "hessian"):
        setattr(cb, name, timed(getattr(cb, name)))
    import cyipopt
    fast.prob = cyipopt.Problem(n=fast.n, m=fast.m, problem_obj=cb, lb=fast.xl, ub=fast.xu, cl=fast.gl, cu=fast.gu)
    for k_, v_ in {**fast.options, **IPOPT_COLD}.items():
        fast.prob.add_option(k_, v_)
    fast.reset()
    x = sc.x0.copy()
    tot, cbt, ipt = [], [], []
    for k in range(20):
        acc["t"] = 0.0
        t0 = time.perf_counter(); r = fast.solve(x, 0.0); t1 = time.perf_counter()
        if k >= 5:
            tot.append(t1 - t0); cbt.append(acc["t"]); ipt.append(r.solve_s - acc["t"])
        x = step(x, r.u[0], 0.0, sc.design.spec.vehicle)
    out["persistent"] = {"Python callbacks (ASL evaluations)": np.median(cbt), "IPOPT proper": np.median(ipt),
                         "measurement, warm start, result": np.median(tot) - np.median(cbt) - np.median(ipt)}
    # compiled: parameter write vs CasADi call
    from thrust_nmpc.nmpc import NMPCSolver
    for name in ("casadi_ipopt", "casadi_fatrop"):
        s_ = NMPCSolver(pr, name, mode="persistent")
        x = sc.x0.copy()
        bt, st_ = [], []
        for k in range(20):
            r = s_.solve(x)
            if k >= 5:
                bt.append(r.prepare_s); st_.append(r.solve_s)
            x = step(x, r.u[0], 0.0, sc.design.spec.vehicle)
        out[f"compiled {name}"] = {"parameter write": np.median(bt), "CasADi solver call incl. warm start": np.median(st_)}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--scenarios", nargs="+", default=["1", "2", "3"])
    ap.add_argument("--out", default=None, help="write Markdown here")
    ap.add_argument("--repeat", type=int, default=3, help="runs per path (interleaved); the best median is kept")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:                       # persistent path only, JSON on stdout (run under LD_PRELOAD)
        from thrust_nmpc.nmpc.ipopt_library import ensure_ipopt_library, loaded_ipopt
        ensure_ipopt_library()
        import json
        out = {}
        for key in a.scenarios:
            sc, _ = load_scenario(scenario_path(key))
            best = None
            for _ in range(a.repeat):
                r = run_closed_loop(sc.with_settings(mode="persistent"), options=RunOptions(steps=a.steps))
                L = r.log.iloc[:-1]
                cand = {"stats": stats(L["total_s"]), "iters": float(L["iterations"].median()), "setup": r.setup_s,
                        "states": r.states.tolist(), "ipopt": loaded_ipopt()}
                if best is None or cand["stats"][0] < best["stats"][0]:
                    best = cand
            out[key] = best
        print(json.dumps(out))
        return
    lines = []
    say = lambda s="": (print(s, flush=True), lines.append(s))  # noqa: E731
    say("# Solve-path benchmark")
    say()
    cpu = subprocess.run(["sh", "-c", "grep -m1 'model name' /proc/cpuinfo | cut -d: -f2"], capture_output=True, text=True).stdout.strip()
    import casadi, cyipopt, pyomo
    say(f"Machine: {cpu}, {os.cpu_count()} cores, {platform.platform()}; Python {platform.python_version()}, "
        f"Pyomo {pyomo.version.version}, cyipopt {cyipopt.__version__} (cyipopt-wheels, Ipopt 3.14.11, MUMPS 5.5.1), "
        f"CasADi {casadi.__version__} (Ipopt 3.14.19, MUMPS 5.8.2, fatrop). {a.steps} closed-loop steps per run; "
        "one-off set-up excluded from the per-step times (reported apart). Times are per closed-loop step: "
        f"the solve and the checks on its result; each path run {a.repeat} times interleaved, the run with the "
        "best median kept (the machine is shared and noisy).")
    say()
    import json
    env = dict(os.environ, THRUST_NMPC_IPOPT="casadi")
    child = subprocess.run([sys.executable, os.path.abspath(__file__), "--child", "--steps", str(a.steps),
                            "--scenarios", *a.scenarios, "--repeat", str(a.repeat)], capture_output=True, text=True, env=env)
    preloaded = json.loads(child.stdout.strip().splitlines()[-1]) if child.returncode == 0 else {}
    if child.returncode != 0:
        print(child.stderr[-1500:], file=sys.stderr)
    for key in a.scenarios:
        sc, _ = load_scenario(scenario_path(key))
        say(f"## {sc.name}: {sc.controller}, N = {sc.design.spec.N}")
        say()
        say("| path | median ms | mean ms | max ms | set-up ms | iterations (median) | vs rebuild (median) | vs plain CasADi, same solver | max state diff vs rebuild |")
        say("|---|---|---|---|---|---|---|---|---|")
        rows, ref_states = {}, None
        for rep in range(a.repeat):                  # interleaved repetitions, best median kept
            for name, kw, solver in PATHS:
                r = run_closed_loop(sc.with_settings(**kw), options=RunOptions(steps=a.steps))
                L = r.log.iloc[:-1]
                cand = (stats(L["total_s"]), float(L["iterations"].median()), r.setup_s, solver, r.states)
                if name not in rows or cand[0][0] < rows[name][0][0]:
                    rows[name] = cand
            for solver in ("ipopt", "fatrop"):
                ts, its, X, setup = reference_loop(sc, solver, a.steps)
                cand = (stats(ts), float(np.median(its)), setup, solver, X)
                name = f"plain CasADi {solver}"
                if name not in rows or cand[0][0] < rows[name][0][0]:
                    rows[name] = cand
        if key in preloaded:
            pk = preloaded[key]
            rows["persistent, CasADi's IPOPT build (THRUST_NMPC_IPOPT=casadi)"] = (
                tuple(pk["stats"]), pk["iters"], pk["setup"], "ipopt", np.array(pk["states"]))
        reb = rows["rebuild"][0][0]
        ref_states = rows["rebuild"][4]
        for name, (st, it, setup, solver, X) in rows.items():
            plain = rows[f"plain CasADi {solver}"][0][0]
            diff = float(np.abs(X - ref_states).max())
            say(f"| {name} | {st[0]:.2f} | {st[1]:.2f} | {st[2]:.2f} | {1e3 * setup:.1f} | {it:.0f} | "
                f"{reb / st[0]:.1f}x faster | {st[0] / plain:.2f}x | {diff:.1e} |")
        say()
        prof = profile(sc)
        say("Where a step goes (medians):")
        say()
        for path, parts in prof.items():
            say(f"- {path}: " + "; ".join(f"{k} {1e3 * v:.2f} ms" for k, v in parts.items()))
        say()
    if a.out:
        with open(a.out, "w") as fh:
            fh.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
