"""Stress run: random initial states and yaws in the box |p_i| <= 10 m, |v_i| <= 5 m/s, ψ ∈ [−π, π],
each scheme on the persistent path (PyNumero + cyipopt, cold start from the saturated u_loc
rollout, restarts from perturbed starts — what ``Controller.make_step`` does at its first step).

* u-NMPC (Scenario 3's design, N = 10) has only input constraints: it must solve every state.
* NMPC-t (Scenario 1's design, N = 5, X_f of Table III): it must solve, or the state must be
  classified by :func:`thrust_nmpc.analysis.feasibility.classify_feasibility` (feasible with a
  verified plan / provably infeasible by the reachability bound / unknown with its reason).  A
  failed solve at a state classified feasible is a solver failure and is counted as such.

Every state is handled in a catch-all that counts unhandled errors (there must be none).  Writes
the counts, the statuses, the worst and median solve times to Markdown (``--out``):

    .venv/bin/python benchmarks/stress.py --states 1000 --out out/stress.md

Timings are wall times of one process; on a shared machine they are contended (the report gives
the load average).  ``tests/test_stress.py`` runs 50 states through :func:`stress`.
"""

from __future__ import annotations

import argparse
import collections
import os
import platform
import time
import traceback

import numpy as np

from thrust_nmpc.analysis.feasibility import classify_feasibility
from thrust_nmpc.io import load_scenario
from thrust_nmpc.nmpc import NMPCProblem, NMPCSolver

SCHEMES = {"u-nmpc": "3", "nmpc-t": "1"}           # scheme -> the scenario whose design it uses
BOX_P, BOX_V = 10.0, 5.0


def random_states(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """n states uniform in the box and n yaws uniform in [−π, π]."""
    rng = np.random.default_rng(seed)
    X = np.hstack([rng.uniform(-BOX_P, BOX_P, (n, 3)), rng.uniform(-BOX_V, BOX_V, (n, 3))])
    return X, rng.uniform(-np.pi, np.pi, n)


def stress(n: int = 1000, seed: int = 0, schemes=tuple(SCHEMES), classify: bool = True, progress=None,
           solver_options: dict | None = None) -> dict:
    """Solve every state with each scheme; returns per scheme the counts, the times and the cases.

    ``classify``: classify every failed NMPC-t solve (else only those the solver's own
    reachability diagnosis did not settle); ``solver_options``: per scheme, IPOPT options over the
    defaults (the suite's short version bounds NMPC-t's failing solves)."""
    X, PSI = random_states(n, seed)
    out = {}
    for scheme in schemes:
        sc = load_scenario(SCHEMES[scheme])[0]
        problem = NMPCProblem(sc.design)
        t0 = time.perf_counter()
        solver = NMPCSolver(problem, "cyipopt", (solver_options or {}).get(scheme), mode="persistent", restarts=2)
        setup_s = time.perf_counter() - t0
        rec = {"design": sc.design.spec.name, "N": problem.N, "states": n, "setup_s": setup_s,
               "status": collections.Counter(), "outcome": collections.Counter(), "restarted": 0,
               "solve_s": [], "classify_s": [], "unhandled": [], "failures": [], "worst": None, "reasons": collections.Counter()}
        for i, (x, psi) in enumerate(zip(X, PSI)):
            try:
                solver.reset()                          # each state is a first step (cold start)
                t = time.perf_counter()
                r = solver.solve(x, psi)
                dt = time.perf_counter() - t
                rec["solve_s"].append(dt)
                if rec["worst"] is None or dt > rec["worst"][0]:
                    rec["worst"] = (dt, x.tolist(), float(psi), r.status, r.iterations)
                rec["status"][r.status] += 1
                if r.success:
                    rec["outcome"]["solved"] += 1
                    rec["restarted"] += "restart" in r.message
                    continue
                if not problem.terminal:
                    rec["outcome"]["FAILED"] += 1
                    rec["failures"].append((x.tolist(), float(psi), r.status, r.message))
                    continue
                if not classify and "outside the feasible set" in r.message:
                    rec["outcome"]["infeasible (solver's reachability proof)"] += 1
                    continue
                t = time.perf_counter()
                f = classify_feasibility(problem, x, psi)
                rec["classify_s"].append(time.perf_counter() - t)
                rec["outcome"][f.verdict] += 1
                rec["reasons"][f.reason.split(":")[0]] += 1
                if f.verdict != "infeasible":
                    rec["failures"].append((x.tolist(), float(psi), r.status, f"{f.verdict}: {f.reason}"))
            except Exception:                           # must never happen: counted and shown
                rec["unhandled"].append((x.tolist(), float(psi), traceback.format_exc(limit=3)))
            finally:
                if progress is not None and (i + 1) % progress == 0:
                    print(f"[{scheme}] {i + 1}/{n}: {dict(rec['outcome'])}", flush=True)
        out[scheme] = rec
    return out


def report(res: dict, seed: int, seconds: float) -> str:
    lines = ["# Stress run: random states in |p_i| <= 10 m, |v_i| <= 5 m/s, ψ ∈ [−π, π]", "",
             f"`benchmarks/stress.py --states {next(iter(res.values()))['states']} --seed {seed}`; persistent path "
             "(PyNumero + cyipopt), every state a cold first step with up to 2 restarts from perturbed starts; "
             "failed NMPC-t solves classified by `classify_feasibility`.", "",
             f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average "
             f"{', '.join(f'{v:.1f}' for v in os.getloadavg())} at the end (timings are wall times: above ≈ 2 on these 2 cores they are contended). "
             f"Total {seconds:.0f} s.", "",
             "| scheme | design, N | states | solved | (after restarts) | failed solve, classified feasible / infeasible / unknown "
             "| unhandled errors | median / worst solve [ms] | worst at (x, ψ) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for scheme, r in res.items():
        o = r["outcome"]
        t = np.array(r["solve_s"]) * 1e3
        w = r["worst"]
        cls = "—" if scheme == "u-nmpc" else f"{o['feasible']} / {o['infeasible']} / {o['unknown']}"
        lines.append(f"| {scheme} | {r['design']}, {r['N']} | {r['states']} | {o['solved']} | {r['restarted']} | {cls} "
                     f"| {len(r['unhandled'])} | {np.median(t):.1f} / {t.max():.1f} | "
                     f"{np.round(w[1], 2).tolist()}, {w[2]:.2f} ({w[3]}, {w[4]} it.) |")
    lines += ["", "Solver statuses (after restarts):", ""]
    for scheme, r in res.items():
        lines.append(f"- {scheme}: " + ", ".join(f"{k} {v}" for k, v in sorted(r["status"].items())))
        if r["classify_s"]:
            c = np.array(r["classify_s"]) * 1e3
            lines.append(f"  classification: median {np.median(c):.0f} ms, worst {c.max():.0f} ms; grounds: "
                         + ", ".join(f"{k} ({v})" for k, v in r["reasons"].items()))
    for scheme, r in res.items():
        if r["failures"]:
            lines += ["", f"{scheme}: states not solved and not proved infeasible:", ""]
            lines += [f"- x = {np.round(x, 3).tolist()}, ψ = {p:.3f}: {s}; {m}" for x, p, s, m in r["failures"][:20]]
        if r["unhandled"]:
            lines += ["", f"{scheme}: UNHANDLED ERRORS:", ""] + [f"```\n{tb}\n```" for _, _, tb in r["unhandled"][:5]]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--states", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--schemes", nargs="+", choices=sorted(SCHEMES), default=list(SCHEMES))
    p.add_argument("--out", default=None, help="Markdown report (default: print only)")
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    res = stress(a.states, a.seed, a.schemes, progress=max(1, a.states // 10))
    text = report(res, a.seed, time.perf_counter() - t0)
    print(text)
    if a.out:
        with open(a.out, "w") as fh:
            fh.write(text)
    bad = any(r["unhandled"] for r in res.values()) or res.get("u-nmpc", {"outcome": {}})["outcome"].get("FAILED", 0)
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
