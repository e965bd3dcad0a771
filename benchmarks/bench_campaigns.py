"""Throughput of the campaign engine with 1 and 2 workers, side by side in one run (repeated):
feasibility solves (X_N slice lines of Scenario 1's design), 60-step closed loops (Scenario 3,
compiled CasADi), and empty tasks (the engine's own per-task cost).  Each worker is warmed first
(imports and the controller its cache keeps: CasADi compiles Scenario 3's NLP once per process),
so the rates are a long campaign's.  Prints tasks/s, the ratio
2 workers / 1 worker, and the per-task overhead as a share of a closed loop's time.

    .venv/bin/python benchmarks/bench_campaigns.py [--repeat 2] [--loops 24] [--lines 24]
"""
import argparse
import os
import shutil
import tempfile
import time

import numpy as np


def campaigns(loops: int, lines: int):
    from thrust_nmpc.analysis.regions import SliceGrid, closed_loop_point, feasibility_line
    from thrust_nmpc.campaigns.engine import Campaign, Task
    from thrust_nmpc.campaigns.probes import sleep_task
    from thrust_nmpc.io.scenario_files import load_scenario
    from thrust_nmpc.nmpc.problem import NMPCProblem
    p1 = NMPCProblem(load_scenario("1")[0].design)
    g = SliceGrid.around(p1.model.state_names, ("y", "vy"), (25, lines))
    feas = Campaign("feasibility", [Task(f"l{j}", feasibility_line, (p1, 0.0, X))
                                    for j, X in enumerate(g.lines(p1.model.state_names, p1.model.x_e))])
    sc3 = load_scenario("3")[0].with_settings(mode="persistent", solver="casadi_ipopt")
    rng = np.random.default_rng(0)
    cl = Campaign("closed-loops", [Task(f"c{i}", closed_loop_point, (sc3, sc3.x0 + np.r_[rng.uniform(-.1, .1, 3), 0, 0, 0],
                                                                       0.0, 60)) for i in range(loops)])
    null = Campaign("empty", [Task(f"n{i}", sleep_task, (i,)) for i in range(400)])
    return feas, cl, null, 25, sc3


def _warm(sc3) -> None:
    """On a worker: the imports and Scenario 3's compiled controller (the per-process cache), so
    that the timed campaigns measure throughput, not each worker's one-off CasADi compilation."""
    from thrust_nmpc.analysis.regions import closed_loop_point
    closed_loop_point(sc3, sc3.x0, 0.0, 2)


def main():
    from distributed import Client, LocalCluster

    from thrust_nmpc.campaigns.engine import run_campaign
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--loops", type=int, default=24)
    ap.add_argument("--lines", type=int, default=24)
    a = ap.parse_args()
    feas, cl, null, per_line, sc3 = campaigns(a.loops, a.lines)
    print(f"load average before: {os.getloadavg()}")
    res, warm = {}, {}
    work = tempfile.mkdtemp(prefix="bench_campaigns-")      # fresh stores: nothing resumes
    for rep in range(a.repeat):
        for n in (1, 2):
            with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                              silence_logs=50) as cluster, Client(cluster) as c:
                t0 = time.perf_counter()
                c.run(_warm, sc3)                          # imports and the compiled controller, every worker
                warm[n] = time.perf_counter() - t0
                for camp in (feas, cl, null):
                    t0 = time.perf_counter()
                    r = run_campaign(camp, os.path.join(work, f"{camp.name}-{n}-{rep}"), client=c, restart=True)
                    wall = time.perf_counter() - t0
                    busy = float(r.table.groupby("task")["task_s"].first().sum())
                    res.setdefault((camp.name, n), []).append((len(camp.tasks) / wall, busy / len(camp.tasks), wall))
            print(f"rep {rep}: load average {os.getloadavg()}")
    print("| tasks | workers | tasks/s (best of runs) | task time (s) | unit |")
    print("|---|---|---|---|---|")
    for (name, n), v in sorted(res.items()):
        best = max(v)
        unit = f"{per_line} points per task" if name == "feasibility" else ""
        print(f"| {name} | {n} | {best[0]:.2f} | {best[1]:.4f} | {unit} |")
    for name in ("feasibility", "closed-loops"):
        r2, r1 = max(res[(name, 2)])[0], max(res[(name, 1)])[0]
        print(f"{name}: 2 workers / 1 worker = {r2 / r1:.2f}")
    cl1 = max(res[("closed-loops", 1)])
    overhead = 1 / cl1[0] - cl1[1]                       # wall per task minus time inside the task (1 worker)
    print(f"closed loop: {cl1[1]:.3f} s inside the task, {1 / cl1[0]:.3f} s wall per task on 1 worker: engine overhead "
          f"{overhead * 1e3:.1f} ms = {100 * overhead / cl1[1]:.1f} % of a closed loop")
    e1 = max(res[("empty", 1)])
    print(f"empty tasks: {e1[0]:.0f} tasks/s on 1 worker ({1e3 / e1[0]:.1f} ms per task)")
    print("per-worker warm-up (imports, Scenario 3's CasADi compilation), not in the rates: "
          + ", ".join(f"{n} worker(s) {w:.1f} s" for n, w in sorted(warm.items())))
    print(f"load average after: {os.getloadavg()}")
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
