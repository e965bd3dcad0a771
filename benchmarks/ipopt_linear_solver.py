"""Why the IPOPT of cyipopt-wheels spends longer in its linear solves than CasADi's IPOPT.

Same NLP (Scenario 2's first u-NMPC problem, N = 153, cold start; and Scenario 3's, N = 10),
same IPOPT options, IPOPT's own ``print_timing_statistics``; each configuration in a fresh
subprocess (BLAS thread counts are read when the libraries load):

* builds: cyipopt-wheels (Ipopt 3.14.11, coinmumps 3.0.4, OpenBLAS 0.3.15, no METIS) vs the
  IPOPT bundled with CasADi (Ipopt 3.14.19, coinmumps 3.0.12, METIS, its own OpenBLAS);
* BLAS threads: default vs OPENBLAS_NUM_THREADS=1 / OMP_NUM_THREADS=1;
* MUMPS ordering: ``mumps_pivot_order`` 0 (AMD), 2 (AMF), 5 (METIS), 7 (automatic, the default);
* BLAS library: cyipopt-wheels' MUMPS with CasADi's OpenBLAS preloaded (LD_PRELOAD), which
  isolates the BLAS from the MUMPS build (swapping MUMPS alone is not ABI-safe);
* the whole IPOPT: cyipopt running CasADi's libipopt (LD_PRELOAD; cyipopt uses only IPOPT's C
  interface), i.e. ``THRUST_NMPC_IPOPT=casadi``.

Prints the time in LinearSystemFactorization + LinearSystemBackSolve (IPOPT's numbers) per
configuration and ratios to CasADi's default.

    .venv/bin/python benchmarks/ipopt_linear_solver.py
"""

import json
import os
import subprocess
import sys

CHILD = r'''
import json, re, sys, os, tempfile, time
import numpy as np
sys.path.insert(0, "benchmarks")
which, key, order, reps = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
from thrust_nmpc.io import load_scenario, scenario_path
sc, _ = load_scenario(scenario_path(key))
d = sc.design; s = d.spec
out = tempfile.mktemp(suffix=".txt")
opts = {"print_timing_statistics": "yes", "output_file": out, "file_print_level": 5, "tol": 1e-9,
        "bound_relax_factor": 0.0, "mu_strategy": "monotone", "print_level": 0, "sb": "yes"}
if order >= 0:
    opts["mumps_pivot_order"] = order
keys = ["OverallAlgorithm", "PDSystemSolverTotal", "LinearSystemSymbolicFactorization", "LinearSystemBackSolve",
        "Function Evaluations"]
acc = {k: 0.0 for k in keys}; wall = 0.0; iters = 0
for r in range(reps):
    if which == "cyipopt":
        from thrust_nmpc.nmpc import NMPCProblem
        from thrust_nmpc.nmpc.backends.pynumero import PynumeroBackend
        nlp = PynumeroBackend(NMPCProblem(d), "cyipopt", {**opts, "warm_start_init_point": "no"})
        t0 = time.perf_counter(); res = nlp.solve(sc.x0, 0.0); wall += time.perf_counter() - t0; iters = res.iterations
    else:
        import casadi
        from casadi_reference import CasadiReference
        ref2 = CasadiReference(s.N, s.Q, s.R, d.P if s.scheme == "nmpc-t" else None,
                               d.delta if s.scheme == "nmpc-t" else None)
        w0 = np.zeros(len(ref2.lbw)); w0[ref2.iu[:, 0]] = 9.81; w0[ref2.ix[0]] = sc.x0
        S2 = casadi.nlpsol("S2", "ipopt", ref2.nlp, {"ipopt": opts, "print_time": False})
        t0 = time.perf_counter()
        r_ = S2(x0=w0, p=np.r_[sc.x0, 0.0], lbx=ref2.lbw, ubx=ref2.ubw, lbg=ref2.lbg, ubg=ref2.ubg)
        wall += time.perf_counter() - t0; iters = S2.stats()["iter_count"]
    txt = open(out).read()
    for k in keys:
        m = re.search(re.escape(k) + r"\.*:.*?wall:\s*([0-9.]+)\)", txt)
        acc[k] += float(m.group(1))
    mv = re.search(r"running with linear solver (MUMPS [0-9.]+)", txt)
    version = mv.group(1) if mv else "?"
print(json.dumps({**{k: v / reps for k, v in acc.items()}, "wall": wall / reps, "iters": iters, "mumps": version}))
'''


def run(which, key, order, env_extra, reps=10):
    env = {**os.environ, **env_extra}
    r = subprocess.run([sys.executable, "-c", CHILD, which, key, str(order), str(reps)], capture_output=True, text=True, env=env)
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-2000:])
    return json.loads(r.stdout.strip().splitlines()[-1])


def main():
    for key in ("2", "3"):
        print(f"Scenario {key} first u-NMPC problem (cold start), IPOPT timing statistics, mean of 10 runs")
        base = run("casadi", key, -1, {})
        ref = base["PDSystemSolverTotal"]
        print(f"  {'build':<9} {'threads':<10} {'ordering':<9} {'IPOPT ms':>8} {'PDsys ms':>8} {'symb ms':>8} "
              f"{'backsolve':>9} {'f-evals':>8} {'PD ratio':>8} {'iters':>5}  MUMPS")
        import casadi
        cas_blas = os.path.join(os.path.dirname(casadi.__file__), "libcasadi-tp-openblas.so.0")
        for which in ("casadi", "cyipopt"):
            envs = [("default", {}), ("1 thread", {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"})]
            if which == "cyipopt":
                envs.append(("casadiBLAS", {"LD_PRELOAD": cas_blas}))
                envs.append(("casadiIPOPT", {"LD_PRELOAD": os.path.join(os.path.dirname(casadi.__file__), "libipopt.so.3")}))
            for env_name, env in envs:
                for order, oname in ((-1, "auto"), (0, "AMD"), (2, "AMF"), (5, "METIS")):
                    try:
                        r = run(which, key, order, env)
                    except RuntimeError as exc:
                        print(f"  {which:<9} {env_name:<10} {oname:<9} failed: {str(exc).splitlines()[-1][:60]}")
                        continue
                    print(f"  {which:<9} {env_name:<10} {oname:<9} {1e3 * r['OverallAlgorithm']:8.1f} "
                          f"{1e3 * r['PDSystemSolverTotal']:8.1f} {1e3 * r['LinearSystemSymbolicFactorization']:8.1f} "
                          f"{1e3 * r['LinearSystemBackSolve']:9.1f} {1e3 * r['Function Evaluations']:8.1f} "
                          f"{r['PDSystemSolverTotal'] / ref:8.2f} {r['iters']:5d}  {r['mumps']}")


if __name__ == "__main__":
    main()
