"""Figures of the paper from our data (matplotlib, Agg backend, PNG files): Figures 1-2 (Section V's
tuning), 3-6 (Section VI's closed loops), 7-9 (Section VII in simulation)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..certificates.ellipsoid import Ellipsoid  # noqa: E402
from ..simulation.closed_loop import ClosedLoopResult  # noqa: E402

COLORS = {"Scenario 1": "tab:red", "Scenario 2": "tab:green", "Scenario 3": "tab:blue", "Scenario 4": "black",
          "Experiment NMPC-t": "tab:red", "Experiment u-NMPC": "tab:blue"}


def _color(name: str, i: int) -> str:
    return COLORS.get(name, f"C{i + 4}")


def _finish(fig, title: str, path: Path) -> None:
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig3_phase(results: list[ClosedLoopResult], X_f: Ellipsoid | None, path: Path) -> None:
    """(y, v_y) and (z, v_z) trajectories with the slices of X_f in those planes."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    for ax, (i, j, lab) in zip(axes, [(1, 4, "y"), (2, 5, "z")]):
        if X_f is not None:
            s = X_f.slice_2d(i, j)
            ax.fill(s[:, 0], s[:, 1], color="gold", alpha=0.5, label="$\\mathcal{X}_f$ slice (NMPC-t)")
        for n, r in enumerate(results):
            X = r.states
            ax.plot(X[:, i], X[:, j], ".-", ms=3, color=_color(r.scenario, n), label=r.scenario)
        ax.set_xlabel(f"{lab} [m]")
        ax.set_ylabel(f"$v_{lab}$ [m/s]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    _finish(fig, "Fig. 3: terminal region and trajectories", path)


def fig4_positions(results: list[ClosedLoopResult], path: Path, title: str = "Fig. 4: convergence of x, y, z") -> None:
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, c in zip(axes, ["x", "y", "z"]):
        for n, r in enumerate(results):
            ax.plot(r.log["t"], r.log[c], color=_color(r.scenario, n), label=r.scenario)
        ax.set_ylabel(f"{c} [m]")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    axes[0].legend(fontsize=8, ncol=2)
    _finish(fig, title, path)


def fig5_inputs(results: list[ClosedLoopResult], vehicle, path: Path, horizon_s: float = 1.0,
                title: str = "Fig. 5: inputs during the first second, with the bounds of (4)") -> None:
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    labels = [("T", "T [m/s²]", (0.0, vehicle.T_limit)),
              ("phi", "φ [deg]", (-np.degrees(vehicle.eps_c), np.degrees(vehicle.eps_c))),
              ("theta", "θ [deg]", (-np.degrees(vehicle.eps_c), np.degrees(vehicle.eps_c)))]
    for ax, (c, lab, (lo, hi)) in zip(axes, labels):
        for n, r in enumerate(results):
            L = r.log[(r.log["t"] <= horizon_s) & r.log[c].notna()]
            v = L[c] if c == "T" else np.degrees(L[c])
            ax.step(L["t"], v, where="post", color=_color(r.scenario, n), label=r.scenario)
        for b in (lo, hi):
            ax.axhline(b, color="gray", ls="--", lw=1)
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    axes[0].axhline(vehicle.g, color="gray", ls=":", lw=1)
    axes[-1].set_xlabel("t [s]")
    axes[0].legend(fontsize=8, ncol=2)
    _finish(fig, title, path)


def fig6_compute(results: list[ClosedLoopResult], dt: float, path: Path, title: str = "Fig. 6: computing time per step") -> None:
    fig, ax = plt.subplots(figsize=(8, 4))
    for n, r in enumerate(results):
        L = r.log[r.log["action"] != "final"]
        ax.plot(L["t"], 1e3 * L["total_s"], ".-", color=_color(r.scenario, n), label=r.scenario)
    ax.axhline(1e3 * dt, color="gray", ls="--", label="Δt budget")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("computing time [ms]")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    _finish(fig, title, path)


def fig1_gamma2(k_pairs, m2s, m3s, path: Path, dt: float = 0.1) -> None:
    """γ2(k1, k2, m2, m3) (64) over (m2, m3) for the given (k1, k2), log scale, minimum marked."""
    from ..certificates.tuning import gamma2_mesh
    fig, axes = plt.subplots(1, len(k_pairs), figsize=(5.2 * len(k_pairs), 4.2))
    M2, M3 = np.meshgrid(m2s, m3s, indexing="ij")
    for ax, (k1, k2) in zip(np.atleast_1d(axes), k_pairs):
        g2 = gamma2_mesh(np.float64(k1), np.float64(k2), M2, M3, dt)
        im = ax.pcolormesh(M3, M2, np.log10(g2), shading="auto", cmap="viridis")
        i = np.nanargmin(g2)
        ax.plot(M3.ravel()[i], M2.ravel()[i], "r*", ms=12, label=f"min γ2 = {np.nanmin(g2):.4g}")
        ax.set_xlabel("$m_3$")
        ax.set_ylabel("$m_2$")
        ax.set_title(f"$(k_1, k_2) = ({k1:g}, {k2:g})$")
        ax.legend(fontsize=8, loc="upper right")
        fig.colorbar(im, ax=ax, label="log10 γ2")
    _finish(fig, "Fig. 1: γ2(k1, k2, m2, m3) of (64); white: m2 <= m3² (56)", path)


def fig2_maps(grid, path: Path) -> None:
    """(a) γ2*(k1, k2) of (65); (b) N0 (20) at the minimiser."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4))
    K1, K2 = np.meshgrid(grid.k1s, grid.k2s, indexing="ij")
    for ax, data, lab in [(axes[0], np.log10(grid.gamma2_star), "log10 γ2*"), (axes[1], np.log10(grid.N0), "log10 N0")]:
        im = ax.pcolormesh(K1, K2, data, shading="auto", cmap="magma_r")
        fig.colorbar(im, ax=ax, label=lab)
        ax.set_xlabel("$k_1$")
        ax.set_ylabel("$k_2$")
    b = grid.best(1)[0]
    axes[1].plot(b["k1"], b["k2"], "c*", ms=12, label=f"min N0 = {b['N0']:.2f} at ({b['k1']:g}, {b['k2']:g})")
    axes[1].legend(fontsize=8)
    axes[0].set_title("(a) γ2*(k1, k2), Q = I6, R = 0.01 I3")
    axes[1].set_title("(b) N0 (20)")
    _finish(fig, f"Fig. 2: {len(grid.m2s)}×{len(grid.m3s)} (m2, m3) × {len(grid.k1s)}×{len(grid.k2s)} (k1, k2)", path)
