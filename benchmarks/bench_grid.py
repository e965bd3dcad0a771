"""Time the Figure 2 data set of Remark 6: 51×41 (m2, m3) × 16×16 (k1, k2) points.

The paper reports 0.08 s.  Prints, measured side by side in one run: the vectorised γ2 mesh
(the data of Figure 2), the full grid search with its minimisation (65) and the certificate at
the minimisers, and a scalar reference (the general 6×6 certificate at a sample of points,
extrapolated), with the ratios.

    .venv/bin/python benchmarks/bench_grid.py
"""

import time

import numpy as np

from thrust_nmpc.certificates import ControllerSpec, certify
from thrust_nmpc.certificates.tuning import FIG2_K1, FIG2_K2, FIG2_M2, FIG2_M3, gamma2_mesh, grid_search
from thrust_nmpc.model import FeedbackGains, Vehicle


def best_of(f, n=7):
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return min(ts), float(np.median(ts))


def main():
    n = len(FIG2_K1) * len(FIG2_K2) * len(FIG2_M2) * len(FIG2_M3)
    K1, K2, M2, M3 = np.meshgrid(FIG2_K1, FIG2_K2, FIG2_M2, FIG2_M3, indexing="ij", sparse=True)
    mesh = best_of(lambda: gamma2_mesh(K1, K2, M2, M3))
    full = best_of(lambda: grid_search(FIG2_K1, FIG2_K2, FIG2_M2, FIG2_M3))
    v = Vehicle()
    rng = np.random.default_rng(0)
    sample = 200
    t0 = time.perf_counter()
    for _ in range(sample):
        k1, k2 = rng.choice(FIG2_K1), rng.choice(FIG2_K2)
        m3 = rng.choice(FIG2_M3)
        m2 = max(rng.choice(FIG2_M2), m3**2 + 0.05)
        if not (-20 < k2 < 0.05 * k1):
            continue
        certify(ControllerSpec("u-nmpc", v, 1.0, 0.01, 1.0875, FeedbackGains.uniform(k1, k2), [[1, m3], [m3, m2]], 2))
    scalar = (time.perf_counter() - t0) / sample * n
    print(f"Figure 2 data set: {n} points (51x41 (m2, m3) x 16x16 (k1, k2)); paper: 0.08 s")
    print(f"  vectorised gamma2 mesh          best {mesh[0] * 1e3:8.2f} ms  median {mesh[1] * 1e3:8.2f} ms  "
          f"(paper / ours = {0.08 / mesh[0]:.1f}x)")
    print(f"  grid search + minimisers (65)   best {full[0] * 1e3:8.2f} ms  median {full[1] * 1e3:8.2f} ms  "
          f"(paper / ours = {0.08 / full[0]:.1f}x)")
    print(f"  scalar 6x6 certify per point    {scalar:8.1f} s (extrapolated from {sample} points; "
          f"{scalar / full[0]:.0f}x the vectorised search)")


if __name__ == "__main__":
    main()
