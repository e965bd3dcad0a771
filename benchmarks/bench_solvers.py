"""Side-by-side timing of the solve paths on Scenarios 1-3, in one process.

Paths: rebuild (new Pyomo model + SolverFactory('cyipopt') each step, the paper's stack),
persistent (PyNumero/ASL once, cyipopt with lean callbacks, warm start), the compiled CasADi
backends (casadi_ipopt, casadi_fatrop; the SQP with HPIPM, converged (casadi_sqp: warm steps by the
direct HPIPM SQP, and with ``direct=False`` sqpmethod on every step as before) and one real-time
iteration per step (casadi_sqp_rti), each with the exact and the Gauss-Newton Hessian),
and a plain CasADi reference written directly in CasADi (benchmarks/casadi_reference.py) with
IPOPT, fatrop and sqpmethod + HPIPM.

Per path and scenario: median / mean / max ms per closed-loop step (one-off set-up excluded and
reported apart), the median solver call (for RTI: the feedback phase), median iterations, the
ratio to the rebuild path and to the plain CasADi reference with the same solver, and a check that
the closed loop equals the rebuild one.  Then a profile of where each path spends a step, and the
issue's targets evaluated on this run.  The machine's load average is printed before and after
(the runs are interleaved because the machine may be shared).  Writes Markdown with ``--out``.

    .venv/bin/python benchmarks/bench_solvers.py --out out/benchmark.md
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

GN = {"hessian": "gauss-newton"}
PATHS = [
    ("rebuild", dict(mode="rebuild", solver="cyipopt"), "ipopt"),
    ("persistent", dict(mode="persistent", solver="cyipopt"), "ipopt"),
    ("compiled casadi_ipopt", dict(mode="persistent", solver="casadi_ipopt"), "ipopt"),
    ("compiled casadi_fatrop", dict(mode="persistent", solver="casadi_fatrop"), "fatrop"),
    ("compiled casadi_sqp", dict(mode="persistent", solver="casadi_sqp"), "sqp"),
    ("compiled casadi_sqp, sqpmethod every step", dict(mode="persistent", solver="casadi_sqp",
                                                       solver_options={"direct": False}), "sqp"),
    ("compiled casadi_sqp, Gauss-Newton", dict(mode="persistent", solver="casadi_sqp", solver_options=GN), "sqp"),
    ("compiled casadi_sqp_rti", dict(mode="persistent", solver="casadi_sqp_rti"), None),
    ("compiled casadi_sqp_rti, Gauss-Newton", dict(mode="persistent", solver="casadi_sqp_rti", solver_options=GN), None),
]
REFERENCES = ("ipopt", "fatrop", "sqp")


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
    # compiled: through the Controller, as the closed loop runs them
    for name in ("casadi_ipopt", "casadi_fatrop", "casadi_sqp", "casadi_sqp_rti"):
        out[f"compiled {name}"] = compiled_profile(sc, name)
    out["compiled casadi_sqp, sqpmethod every step"] = compiled_profile(sc, "casadi_sqp", options={"direct": False})
    return out


def compiled_profile(sc, solver, steps=30, warm=5, options=None):
    """Medians over the warm steps of a closed loop: the Controller's step, the backend's parts.
    casadi_sqp's warm steps are the direct HPIPM SQP's (unless ``options`` say ``direct=False``)."""
    from thrust_nmpc.nmpc import Controller
    ctrl = Controller(sc.design, sc.settings.replace(solver=solver, mode="persistent", solver_options=options or {}))
    backend = ctrl.solver.backend
    veh = sc.design.spec.vehicle
    parts, prev = {}, None
    add = lambda k, v: parts.setdefault(k, []).append(v)  # noqa: E731
    x = sc.x0.copy()
    for k in range(steps):
        t0 = time.perf_counter()
        u = ctrl.make_step(x, sc.psi)
        total = time.perf_counter() - t0
        last = ctrl.last
        st = backend.compiled.call.stats() if solver == "casadi_sqp" else None
        direct = last.message.startswith("direct HPIPM SQP") and "sqpmethod" not in last.message
        if k >= warm:
            add("Controller step outside the backend (checks, projection onto U, StepInfo)",
                total - last.prepare_s - last.solve_s)
            if solver == "casadi_sqp_rti":
                if last.status == "rti":
                    for key, v in backend.timings.items():
                        add(key, v)
            else:
                add("measurement, warm start (the shift of nmpc/warmstart.py)", last.prepare_s)
                if direct:                     # a warm step of the direct HPIPM SQP (casadi_sqp)
                    tm = backend.compiled.stagewise.timings
                    ev, qp = tm["function evaluations (CasADi)"], tm["QPs (HPIPM)"]
                    add("QPs (HPIPM called directly, hot-started)", qp)
                    add("function evaluations (KKT check and stage-wise QP data: one CasADi function)", ev)
                    add("rest of the solve: the SQP loop, hot starts, result (Python)", last.solve_s - qp - ev)
                elif st is not None and prev is not None:
                    d = {key: st[key] - prev[key] for key in st if key.startswith("t_wall")}
                    qp = d.get("t_wall_QP", 0.0)
                    ev = sum(d.get(f"t_wall_nlp_{n}", 0.0) for n in ("jac_fg", "hess_l", "fg"))
                    add("QP solves (HPIPM, incl. CasADi's interface)", qp)
                    add("function evaluations (Jacobian, Hessian, f and g)", ev)
                    add("rest of the solve: sqpmethod, KKT check, result (Python)", last.solve_s - qp - ev)
                else:
                    add("CasADi solver call and result", last.solve_s)
            add("= step (median)", total)
        prev = st
        x = step(x, u, sc.psi, veh)
    med = {key: float(np.median(v)) for key, v in parts.items()}
    if solver == "casadi_sqp_rti":        # feedback latency when prepare() runs before the measurement
        ctrl.reset()
        x, lat = sc.x0.copy(), []
        for k in range(steps):
            t0 = time.perf_counter()
            u = ctrl.make_step(x, sc.psi)
            if k >= warm and ctrl.last.status == "rti":
                lat.append(time.perf_counter() - t0)
            x = step(x, u, sc.psi, veh)
            ctrl.solver.prepare(sc.psi)      # while waiting for the next measurement
        med["feedback latency with prepare() called before the measurement (step median)"] = (
            float(np.median(lat)) if lat else float("nan"))
    return med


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
    load0 = os.getloadavg()
    say("# Solve-path benchmark")
    say()
    cpu = subprocess.run(["sh", "-c", "grep -m1 'model name' /proc/cpuinfo | cut -d: -f2"], capture_output=True, text=True).stdout.strip()
    import casadi, cyipopt, pyomo
    say(f"Machine: {cpu}, {os.cpu_count()} cores, {platform.platform()}; Python {platform.python_version()}, "
        f"Pyomo {pyomo.version.version}, cyipopt {cyipopt.__version__} (cyipopt-wheels, Ipopt 3.14.11, MUMPS 5.5.1), "
        f"CasADi {casadi.__version__} (Ipopt 3.14.19, MUMPS 5.8.2, fatrop, sqpmethod, HPIPM). {a.steps} closed-loop "
        "steps per run; one-off set-up excluded from the per-step times (reported apart). Times are per closed-loop "
        "step (`Controller.make_step`: the solve, its warm start and the checks on its result); \"solver call\" is "
        "the backend's solver call alone (for RTI: the feedback phase, the preparation being the rest of its step). "
        f"Each path run {a.repeat} times interleaved, the run with the best median kept (the machine may be shared).")
    say()
    import json
    env = dict(os.environ, THRUST_NMPC_IPOPT="casadi")
    child = subprocess.run([sys.executable, os.path.abspath(__file__), "--child", "--steps", str(a.steps),
                            "--scenarios", *a.scenarios, "--repeat", str(a.repeat)], capture_output=True, text=True, env=env)
    preloaded = json.loads(child.stdout.strip().splitlines()[-1]) if child.returncode == 0 else {}
    if child.returncode != 0:
        print(child.stderr[-1500:], file=sys.stderr)
    summary = {}
    for key in a.scenarios:
        sc, _ = load_scenario(scenario_path(key))
        say(f"## {sc.name}: {sc.controller}, N = {sc.design.spec.N}")
        say()
        say("| path | median ms | mean ms | max ms | solver call ms (median) | set-up ms | iterations (median) | "
            "vs rebuild (median) | vs plain CasADi, same solver | max state diff vs rebuild |")
        say("|---|---|---|---|---|---|---|---|---|---|")
        rows, logs = {}, {}
        for rep in range(a.repeat):                  # interleaved repetitions, best median kept
            for name, kw, solver in PATHS:
                r = run_closed_loop(sc.with_settings(**kw), options=RunOptions(steps=a.steps))
                if not r.completed:
                    raise RuntimeError(f"{name} on {sc.name}: {r.stopped}")
                L = r.log.iloc[:-1]
                cand = (stats(L["total_s"]), float(L["iterations"].median()), r.setup_s, solver, r.states,
                        float(L["solve_s"].median()))
                if name not in rows or cand[0][0] < rows[name][0][0]:
                    rows[name], logs[name] = cand, L
            for solver in REFERENCES:
                ts, its, X, setup = reference_loop(sc, solver, a.steps)
                cand = (stats(ts), float(np.median(its)), setup, solver, X, float(np.median(ts)))
                name = f"plain CasADi {solver}"
                if name not in rows or cand[0][0] < rows[name][0][0]:
                    rows[name] = cand
        if key in preloaded:
            pk = preloaded[key]
            rows["persistent, CasADi's IPOPT build (THRUST_NMPC_IPOPT=casadi)"] = (
                tuple(pk["stats"]), pk["iters"], pk["setup"], "ipopt", np.array(pk["states"]), float("nan"))
        reb = rows["rebuild"][0][0]
        ref_states = rows["rebuild"][4]
        for name, (st, it, setup, solver, X, call) in rows.items():
            plain = f"{st[0] / rows[f'plain CasADi {solver}'][0][0]:.2f}x" if solver else "—"
            diff = float(np.abs(X - ref_states).max())
            say(f"| {name} | {st[0]:.2f} | {st[1]:.2f} | {st[2]:.2f} | {1e3 * call:.2f} | {1e3 * setup:.1f} | {it:.0f} | "
                f"{reb / st[0]:.1f}x faster | {plain} | {diff:.1e} |")
        say()
        rti = logs["compiled casadi_sqp_rti"]
        say(f"RTI steps: {int((rti['status'] == 'rti').sum())} of {len(rti)} (the others converged: the first step, "
            "and steps whose RTI plan's NLP infeasibility exceeded rti.max_defect); RTI closed loop vs the converged "
            f"SQP's: max state difference {np.abs(rows['compiled casadi_sqp_rti'][4] - rows['compiled casadi_sqp'][4]).max():.1e} "
            f"(Gauss-Newton RTI: {np.abs(rows['compiled casadi_sqp_rti, Gauss-Newton'][4] - rows['compiled casadi_sqp'][4]).max():.1e}).")
        say()
        prof = profile(sc)
        say("Where a step goes (medians):")
        say()
        for path, parts in prof.items():
            say(f"- {path}: " + "; ".join(f"{k} {1e3 * v:.3f} ms" for k, v in parts.items()))
        say()
        summary[key] = {"rows": rows, "logs": logs, "name": sc.name}
    targets(summary, say, a.steps)
    load1 = os.getloadavg()
    say()
    say(f"Load average (1, 5, 15 min) before the run: {load0[0]:.2f}, {load0[1]:.2f}, {load0[2]:.2f}; after: "
        f"{load1[0]:.2f}, {load1[1]:.2f}, {load1[2]:.2f} on {os.cpu_count()} cores.")
    say()
    say(NOTES)
    if a.out:
        with open(a.out, "w") as fh:
            fh.write("\n".join(lines) + "\n")


def targets(summary, say, steps):
    """The targets of the solve-path issues, evaluated on this run."""
    keys = list(summary)
    F, S, R, P, B = ("compiled casadi_fatrop", "compiled casadi_sqp", "compiled casadi_sqp_rti", "persistent",
                     "rebuild")

    def med(k, n):
        return summary[k]["rows"][n][0][0]

    def call(k, n):
        return 1e3 * summary[k]["rows"][n][5]

    def diff(k, n, m):
        return float(np.abs(summary[k]["rows"][n][4] - summary[k]["rows"][m][4]).max())

    def join(values, fmt):
        return " / ".join(format(v, fmt) for v in values)

    say("## Targets (measured side by side in this run; Scenarios " + " / ".join(keys) + ")")
    say()
    say("| target | measured | met |")
    say("|---|---|---|")
    r = [med(k, S) / med(k, F) for k in keys]
    rc = [call(k, S) / call(k, F) for k in keys]
    Q = "compiled casadi_sqp, sqpmethod every step"
    r0 = [med(k, Q) / med(k, F) for k in keys]
    say(f"| casadi_sqp median step <= 0.5x casadi_fatrop | {join(r, '.2f')} (solver calls alone: {join(rc, '.2f')}; "
        f"with sqpmethod on every step, as before the direct HPIPM SQP: {join(r0, '.2f')}) "
        f"| {'yes' if max(r) <= 0.5 else 'no'} |")
    d = [diff(k, S, P) for k in keys]
    say(f"| casadi_sqp closed loop = IPOPT's within 1e-6 | {join(d, '.1e')} (vs the persistent cyipopt loop) "
        f"| {'yes' if max(d) <= 1e-6 else 'no'} |")
    r = [med(k, R) / med(k, F) for k in keys]
    rf = [call(k, R) / med(k, F) for k in keys]
    met = "yes" if max(r) <= 0.3 else f"step: no; feedback: {'yes' if max(rf) <= 0.3 else 'no'}"
    say(f"| casadi_sqp_rti <= 0.3x casadi_fatrop | whole step {join(r, '.2f')}; feedback phase (solver call) "
        f"{join(rf, '.2f')} of fatrop's step | {met} |")
    say(f"| RTI closed-loop deviation (reported) | {join([diff(k, R, S) for k in keys], '.1e')} from the converged "
        "SQP loop | — |")
    if "3" in summary:
        L = summary["3"]["logs"]
        sol = {n: 1e3 * float((L[n]["prepare_s"] + L[n]["solve_s"]).sum()) for n in L}
        tot = {n: 1e3 * float(L[n]["total_s"].sum()) for n in L}
        best = min(sol, key=sol.get)
        say(f"| {steps}-step closed loop of Scenario 3 < 30 ms of solver time, fastest path | {best}: "
            f"{sol[best]:.1f} ms solver time ({tot[best]:.1f} ms of Controller steps); casadi_sqp {sol[S]:.1f} ms, "
            f"casadi_fatrop {sol[F]:.1f} ms | {'yes' if sol[best] < 30 else 'no'} |")
    r = [med(k, B) / med(k, P) for k in keys]
    say(f"| persistent (the default) >= 8x over rebuild, every scenario | {join(r, '.1f')} "
        f"| {'yes' if min(r) >= 8 else 'no'} |")


NOTES = """## Why the IPOPT of cyipopt-wheels is slower (see `ipopt_linear_solver.txt`)

Measured for the solve-path issue (earlier runs, not regenerated by this script): same NLP, same
options, IPOPT's `print_timing_statistics`: the primal-dual system solves (`PDSystemSolverTotal`)
of cyipopt-wheels' IPOPT take 2.6–3.5× those of CasADi's IPOPT for Scenario 2's first problem
(N = 153), 2.7–3.5× for Scenario 3's (N = 10). Changing the BLAS threads (OPENBLAS_NUM_THREADS=1),
the MUMPS ordering (`mumps_pivot_order` AMD / AMF / METIS / auto) or the BLAS itself (CasADi's
OpenBLAS preloaded) does not close the gap; running CasADi's whole `libipopt` under cyipopt
(LD_PRELOAD) does. The difference is therefore the IPOPT/MUMPS build: Ipopt 3.14.11 with MUMPS
5.5.1 (cyipopt-wheels) against Ipopt 3.14.19 with MUMPS 5.8.2 and METIS (CasADi). A cyipopt built
from source against Debian's Ipopt 3.11.9 / MUMPS 5.5.1 / OpenBLAS 0.3.21 is slower than
cyipopt-wheels (2.5 / 9.6 / 3.1 ms per step on Scenarios 1 / 2 / 3). What it costs: 0.3–0.6 ms
per step for N ≤ 10, about 3.5 ms for N = 153, in the persistent path. Function evaluations are a
second, smaller cost of the Pyomo paths: ASL through Python callbacks (0.2 ms per step for
N ≤ 10, 1 ms for N = 153) against CasADi's generated code.

The SQP paths, their design and these numbers are explained in `docs/solvers.md`."""


if __name__ == "__main__":
    main()
