"""Regenerate the committed ``results/`` from today's code: the one command that writes there.

    make results                                        # = .venv/bin/python tools/regenerate_results.py
    .venv/bin/python tools/regenerate_results.py --list                 # the parts and their commands
    .venv/bin/python tools/regenerate_results.py --only tables scenarios
    .venv/bin/python tools/regenerate_results.py --with-heavy           # + flight matrices, rotorpy, stress, regions
    .venv/bin/python tools/regenerate_results.py --quick --out /tmp/r   # truncated runs, to check the script

No README command writes into ``results/`` (they write under ``out/``); this script runs the same
commands into a staging folder and, once a part has finished, copies its files into ``--out``
(default ``results/``) — a part that fails or is interrupted changes nothing there.  The output
folders' manifests (``thrust_nmpc-manifest.json``) and the campaign parts a command keeps to resume
(``robustness-campaign/``) stay in the staging folder: ``results/`` holds only the results.

Default parts (about 10-20 minutes on 2 cores): ``tables`` (Tables I-II, Figures 1-2),
``scenarios`` (Table V and Figures 3-6 in rebuild mode, the paper's way, so that the computing
times compare with Table V's; docs/reproduction.md), ``experiment`` (Section VII in simulation with
the flight controllers, Figures 7-9), ``compensated`` (the same with the
paper's controllers too, predicting through the delay), ``flight-experiment`` (the flight and the
paper's controllers side by side), ``rotorpy-experiment`` (Figures 7-9 on rotorpy's Crazyflie).
``--with-heavy`` adds ``sweep`` (the experiment's robustness sweep) and the benchmark scripts whose
outputs are committed: ``flight-robustness``
(benchmarks/flight_matrix.py), ``rotorpy`` (tools/rotorpy_results.py),
``stress`` (benchmarks/stress.py) and ``regions`` (benchmarks/regions.sh: several hours).  The
timing benchmarks (``results/benchmark.md``, ``results/ipopt_linear_solver.txt``) are measured on a
quiet machine with their own scripts (README, "Which solve path when") and are not rerun here.

``--quick`` runs every command truncated (3 closed-loop steps, small matrices) to check that the
script and the commands work; it refuses to write into ``results/``.  Exit code 0 when every part
ran, 1 when one failed (the others are still copied), 2 on bad arguments, 130 on Ctrl-C.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
CLI = [PY, "-m", "thrust_nmpc.cli"]
#: what a command's output folder holds that is not a result
NOT_RESULTS = {"thrust_nmpc-manifest.json"}
NOT_RESULT_DIRS = {"robustness-campaign", "parts", "flight-matrix-store"}


@dataclass(frozen=True)
class Part:
    """One part of ``results/``: the command that makes it (``{out}`` is its staging folder) and
    where its files go under ``--out`` ("" = the top)."""

    name: str
    dest: str
    command: list
    quick: list | None = None      # --quick: these arguments ([]: the command as it is; None: not run)
    heavy: bool = False
    what: str = ""
    results_codes: tuple = (0,)    # exit codes whose outputs are the results (run: 1 = a run stopped, recorded)


PARTS = [
    Part("tables", "", CLI + ["tune", "tables", "--out", "{out}"], quick=[], what="Tables I-II, Figures 1-2"),
    Part("scenarios", "", CLI + ["run", "all", "--mode", "rebuild", "--out", "{out}", "--quiet"],
         quick=["--steps", "3"], what="Table V, Figures 3-6 (rebuild mode: the paper's way, for its timings)"),
    Part("experiment", "", CLI + ["run", "experiment", "--out", "{out}", "--quiet"],
         quick=["--steps", "3"], what="Section VII in simulation, Figures 7-9"),
    Part("compensated", "experiment-compensated",
         CLI + ["run", "experiment", "--paper", "--delay-compensation", "--out", "{out}", "--quiet"],
         quick=["--steps", "3"], what="the same, the paper's controllers predicting through the delay"),
    Part("flight-experiment", "flight/experiment", CLI + ["run", "experiment", "--paper", "--out", "{out}", "--quiet"],
         quick=["--steps", "3"], what="the flight and the paper's controllers on the same plant",
         results_codes=(0, 1)),        # the paper's NMPC-t stops (infeasible) on this plant: that is the result
    Part("rotorpy-experiment", "experiment-rotorpy",
         CLI + ["run", "experiment", "--plant", "rotorpy", "--out", "{out}", "--quiet"], quick=["--steps", "3"],
         what="Figures 7-9 on rotorpy's Crazyflie"),
    Part("flight-robustness", "", [PY, "benchmarks/flight_matrix.py", "--family", "all", "--identify", "all",
                                   "--workers", "2", "--out", "{out}", "--store", "{out}/flight-matrix-store"],
         quick=["--quick"], heavy=True,
         what="the robustness matrix: own plant, rotorpy and firmware-style families, identify-then-fly"),
    Part("sweep", "", CLI + ["run", "experiment", "--sweep", "--out", "{out}", "--quiet"], quick=["--steps", "3"],
         heavy=True, what="the robustness sweep of the experiment (38 points x 2 controllers: about an hour on 2 cores)"),
    Part("rotorpy", "", [PY, "tools/rotorpy_results.py", "--out", "{out}"], quick=["--only", "inner"], heavy=True,
         what="rotorpy's inner loop and the paper's controllers on it"),
    Part("stress", "", [PY, "benchmarks/stress.py", "--states", "1000", "--out", "{out}/stress.md"],
         quick=["--states", "4"], heavy=True, what="1000 random states"),
    Part("regions", "regions", ["bash", "benchmarks/regions.sh", "{out}"], heavy=True,
         what="regions of attraction (several hours; --quick: not run)"),
]
BY_NAME = {p.name: p for p in PARTS}


def command_of(part: Part, out: Path, quick: bool) -> list[str] | None:
    """The command of ``part`` into ``out`` (None: the part has no quick form)."""
    cmd = [a.replace("{out}", str(out)) for a in part.command]
    if quick:
        if part.quick is None:
            return None
        q = list(part.quick)
        opt = q[0] if q else None
        if not q:
            pass
        elif opt in cmd and len(q) == 2:                  # replace the option's value
            i = cmd.index(opt)
            cmd[i + 1] = q[1]
        else:
            cmd += q
    return cmd


def copy_results(staging: Path, dest: Path) -> list[Path]:
    """Copy the results of ``staging`` (not its manifests, not the parts kept to resume) into
    ``dest``; returns the files written."""
    written = []
    for src in sorted(staging.rglob("*")):
        rel = src.relative_to(staging)
        if src.is_dir() or src.name in NOT_RESULTS or any(p in NOT_RESULT_DIRS for p in rel.parts):
            continue
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, target)
        written.append(target)
    return written


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                epilog="Parts: " + ", ".join(f"{x.name}{' (heavy)' if x.heavy else ''}" for x in PARTS))
    p.add_argument("--out", default=str(ROOT / "results"), help="where the results go (default: results/)")
    p.add_argument("--only", nargs="+", choices=sorted(BY_NAME), default=None, metavar="PART",
                   help="these parts only (default: every part that is not heavy)")
    p.add_argument("--with-heavy", action="store_true", help="also the heavy parts (benchmark scripts)")
    p.add_argument("--quick", action="store_true", help="truncated runs, to check the script (never into results/)")
    p.add_argument("--list", action="store_true", help="print the parts and their commands, run nothing")
    p.add_argument("--staging", default=None, help="staging folder (default: a temporary one, removed after)")
    a = p.parse_args(argv)
    out = Path(a.out).resolve()
    if not a.out.strip():
        p.error("--out '' must name a folder")
    if a.quick and out == (ROOT / "results").resolve():
        p.error("--quick writes truncated runs: give --out a folder other than results/ (e.g. --out /tmp/results)")
    parts = [BY_NAME[n] for n in a.only] if a.only else [x for x in PARTS if a.with_heavy or not x.heavy]
    if a.list:
        for part in PARTS:
            cmd = command_of(part, Path("STAGING"), False)
            print(f"{part.name:<19} -> {a.out}/{part.dest or ''}  {'[heavy] ' if part.heavy else ''}{part.what}\n"
                  f"{'':<22}{' '.join(cmd)}")
        return 0
    staging_root = Path(a.staging) if a.staging else Path(tempfile.mkdtemp(prefix="thrust_nmpc_results_"))
    failed = []
    try:
        for part in parts:
            stage = staging_root / part.name
            stage.mkdir(parents=True, exist_ok=True)
            cmd = command_of(part, stage, a.quick)
            if cmd is None:
                print(f"[{part.name}] skipped: no quick form", file=sys.stderr)
                continue
            print(f"[{part.name}] {' '.join(cmd)}", file=sys.stderr, flush=True)
            t0 = time.perf_counter()
            rc = subprocess.call(cmd, cwd=ROOT)
            if rc not in part.results_codes:
                print(f"[{part.name}] FAILED (exit {rc}); {out / part.dest} left as it was", file=sys.stderr)
                failed.append(part.name)
                if rc == 130:
                    raise KeyboardInterrupt
                continue
            files = copy_results(stage, out / part.dest)
            print(f"[{part.name}] {len(files)} file(s) -> {out / part.dest} ({time.perf_counter() - t0:.0f} s)",
                  file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        print("regenerate_results: interrupted; the parts finished before are in place", file=sys.stderr)
        return 130
    finally:
        if a.staging is None:
            shutil.rmtree(staging_root, ignore_errors=True)
    if failed:
        print(f"regenerate_results: {len(failed)} part(s) failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
