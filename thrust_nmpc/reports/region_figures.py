"""Figures of the regions of attraction (:mod:`thrust_nmpc.analysis.regions`): each slice with
X_f, X_N or the empirical region, the certified set and the paper's x0; and the ray radii."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .figures import _finish, plt


def _grid_values(table: pd.DataFrame, states, column: str, axes) -> np.ndarray:
    """The boolean ``column`` of a slice table as an (n_b, n_a) array (NaN where missing)."""
    a, b = axes
    Z = np.full((len(b), len(a)), np.nan)
    ia = np.searchsorted(a, table[states[0]].to_numpy() - 1e-12)
    ib = np.searchsorted(b, table[states[1]].to_numpy() - 1e-12)
    ok = (ia < len(a)) & (ib < len(b))
    Z[ib[ok], ia[ok]] = table[column].astype(float).to_numpy()[ok]
    return Z


def slice_figure(grid, path: Path, regions: list[tuple[str, pd.DataFrame, str]], x0=None, title: str = "",
                 filled: int = 0) -> None:
    """One slice: region ``filled`` (label, table, boolean column) shaded, every region's boundary
    drawn, and the projection of ``x0`` (the state names of the grid) marked."""
    a, b = grid.axes()
    fig, ax = plt.subplots(figsize=(5.6, 4.8))
    colors = ["tab:blue", "gold", "tab:red", "tab:green", "black", "tab:purple"]
    handles = []
    for k, (label, table, column) in enumerate(regions):
        if table is None or not len(table):
            continue
        Z = _grid_values(table, grid.states, column, (a, b))
        if k == filled:
            ax.pcolormesh(a, b, np.where(Z > 0.5, 1.0, np.nan), cmap="Blues", vmin=0, vmax=1.6, shading="nearest")
        if np.nanmax(Z) > 0.5 > np.nanmin(Z):
            ax.contour(a, b, np.nan_to_num(Z), levels=[0.5], colors=[colors[k % len(colors)]], linewidths=1.6)
        handles.append(plt.Line2D([], [], color=colors[k % len(colors)], lw=2,
                                  label=f"{label} ({100 * float(np.nanmean(Z > 0.5)):.1f} % of the grid)"))
    if x0 is not None:
        ax.plot(*x0, "k*", ms=12)
        handles.append(plt.Line2D([], [], color="k", marker="*", ls="", ms=10, label="paper's $x_0$"))
    ax.set_xlabel(grid.states[0])
    ax.set_ylabel(grid.states[1])
    ax.legend(handles=handles, fontsize=7, loc="upper right")
    _finish(fig, title or f"slice {grid.states[0]}–{grid.states[1]} (ψ = {grid.psi:g})", path)


def ray_figure(path: Path, radii: list[tuple[str, np.ndarray]], title: str = "Radius per direction") -> None:
    """Radii along the same random directions, sorted by the first series' radius."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    order = np.argsort(radii[0][1])
    for k, (label, r) in enumerate(radii):
        r = np.asarray(r, float)
        ax.plot(np.arange(len(r)), r[order], lw=1.2, label=f"{label} (median {np.nanmedian(r):.3g})")
    ax.set_xlabel("direction (sorted by the first radius)")
    ax.set_ylabel("radius along the ray")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    _finish(fig, title, path)
