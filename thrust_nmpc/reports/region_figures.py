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


# ---------------------------------------------------------------- comparisons of several regions
def table_field(table: pd.DataFrame, states, column: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(a, b, Z): the grid axes of a slice table (the distinct values of its two state columns)
    and its boolean ``column`` as an (n_b, n_a) array (NaN where a point is missing)."""
    a = np.unique(table[states[0]].to_numpy(float))
    b = np.unique(table[states[1]].to_numpy(float))
    return a, b, _grid_values(table, states, column, (a, b))


def region_area(table: pd.DataFrame, states, column: str) -> tuple[float, bool]:
    """(area, truncated): the area of the region ``column`` in the slice's units (its share of the
    grid times the window), and whether it touches the window's border (then the area is a lower
    bound of the region's)."""
    a, b, Z = table_field(table, states, column)
    inside = Z > 0.5
    share = float(np.nanmean(inside)) if np.isfinite(Z).any() else float("nan")
    border = bool(inside[0].any() or inside[-1].any() or inside[:, 0].any() or inside[:, -1].any())
    return share * (a[-1] - a[0]) * (b[-1] - b[0]), border


def comparison_figure(path: Path, panels: list[dict], title: str = "") -> None:
    """Several regions on one or more slice panels.  Each panel: ``states`` (two names),
    ``layers`` [(label, table, boolean column, color, filled)], optional ``x0`` (the two
    coordinates of the paper's x0), ``title``; filled layers are shaded, every layer's boundary
    is drawn at its own grid, and the legend gives each region's area."""
    fig, axes = plt.subplots(1, len(panels), figsize=(5.8 * len(panels), 5.0), squeeze=False)
    for ax, p in zip(axes[0], panels):
        handles = []
        for label, table, column, color, filled in p["layers"]:
            if table is None or not len(table):
                continue
            a, b, Z = table_field(table, p["states"], column)
            inside = np.where(Z > 0.5, 1.0, np.nan)
            if filled:
                ax.contourf(a, b, np.nan_to_num(Z), levels=[0.5, 1.5], colors=[color], alpha=0.25)
            if np.nanmax(Z) > 0.5 > np.nanmin(Z):
                ax.contour(a, b, np.nan_to_num(Z), levels=[0.5], colors=[color], linewidths=1.6)
            elif np.nanmin(Z) > 0.5:                      # the whole window: its frame
                ax.plot([a[0], a[-1], a[-1], a[0], a[0]], [b[0], b[0], b[-1], b[-1], b[0]], color=color, lw=1.6)
            area, cut = region_area(table, p["states"], column)
            n_in = int(np.nansum(inside))
            note = f"area {area:.3g}" + (", cut by the window" if cut else "") if n_in > 1 else (
                "one grid point" if n_in == 1 else "no grid point")
            handles.append(plt.Line2D([], [], color=color, lw=2, label=f"{label} ({note})"))
        if p.get("x0") is not None:
            ax.plot(*p["x0"], "k*", ms=11)
            handles.append(plt.Line2D([], [], color="k", marker="*", ls="", ms=9, label="paper's $x_0$"))
        units = {"x": "m", "y": "m", "z": "m", "vx": "m/s", "vy": "m/s", "vz": "m/s"}
        ax.set_xlabel(f"{p['states'][0]} [{units.get(p['states'][0], '')}]")
        ax.set_ylabel(f"{p['states'][1]} [{units.get(p['states'][1], '')}]")
        if "xlim" in p:
            ax.set_xlim(p["xlim"])
            ax.set_ylim(p["ylim"])
        ax.set_title(p.get("title", ""), fontsize=9)
        ax.grid(alpha=0.25)
        ax.legend(handles=handles, fontsize=6.5, loc="upper right", framealpha=0.85)
    _finish(fig, title, path)


def rays_comparison_figure(path: Path, series: list[tuple[str, np.ndarray]], order_by: int = 0,
                           title: str = "Radius per direction") -> None:
    """Radii along the same directions (one array per region, NaN where a region was not run):
    left, per direction sorted by series ``order_by``; right, the distribution of each series."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4.4))
    ref = np.asarray(series[order_by][1], float)
    n = int(np.sum(np.isfinite(ref)))
    order = np.argsort(np.where(np.isfinite(ref), ref, np.inf))[:n]
    for k, (label, r) in enumerate(series):
        r = np.asarray(r, float)
        ok = np.isfinite(r)
        ax.plot(np.arange(n), r[order], marker=".", ms=4, lw=1.0, color=f"C{k}",
                label=f"{label} (median {np.nanmedian(r):.3g})")
        v = np.sort(r[ok])
        if len(v):
            bx.step(v, np.arange(1, len(v) + 1) / len(v), where="post", color=f"C{k}", label=f"{label} ({len(v)} rays)")
    for a_ in (ax, bx):
        a_.grid(alpha=0.3)
        a_.legend(fontsize=7)
    ax.set_yscale("log")
    ax.set_xlabel(f"direction (the {n} with a '{series[order_by][0]}' radius, sorted by it)")
    ax.set_ylabel("radius along the ray")
    bx.set_xscale("log")
    bx.set_xlabel("radius")
    bx.set_ylabel("share of the directions with a smaller radius")
    _finish(fig, title, path)
