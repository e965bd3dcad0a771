"""The flight robustness matrix as a user reads it (:mod:`thrust_nmpc.campaigns.flight_matrix`):
a heat map (cells × controllers, colour = convergence time, marks for failures) and the Markdown
report (summary per controller, every run's metrics)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from .markdown import markdown

#: marks of the heat map (and the report's "targets missed" column)
MARKS = {"×": "not converged (or the run stopped)", "R": "residual above its target (1 mm clean, 3 mm noisy)",
         "V": "more than 10 set-point reversals (clean)", "S": "set-point RMS above 1.5° (noisy)",
         "M": "measured attitude worse than p, v alone (> 0.3 s or > 1 mm)", "U": "an input outside U",
         "T": "convergence above the all-runs target (4 s NMPC-t, 5 s u-NMPC)"}


SHORT_MARKS = {"×": "not converged", "T": "> 4 / 5 s", "R": "residual", "V": "reversals", "S": "set-point RMS",
               "M": "measured attitude worse", "U": "outside U"}


def run_marks(r, targets: dict, penalty: float | None = None, dres: float | None = None) -> str:
    """The failure marks of one run (:data:`MARKS`)."""
    if not bool(r.get("converged", False)):
        return "×"
    m = ""
    scheme = r.get("scheme", "")
    if r["convergence_s"] > targets["conv_all_s"].get(scheme, math.inf):
        m += "T"
    if r["noise"] == "clean":
        if not r["residual_m"] <= targets["clean_residual_m"]:
            m += "R"
        if not 0 <= r["reversals"] <= targets["clean_reversals"]:
            m += "V"
    else:
        if not r["residual_m"] <= targets["noisy_residual_m"]:
            m += "R"
        if not r["setpoint_rms_deg"] <= targets["noisy_rms_deg"]:
            m += "S"
    if penalty is not None and (penalty > targets["measured_conv_s"] or (dres is not None and dres > targets["measured_residual_m"])):
        m += "M"
    if r.get("input_violation", 0.0) > 1e-9:
        m += "U"
    return m


def _columns(df: pd.DataFrame) -> list[tuple[str, str]]:
    cols = []
    for (ctrl, variant), _ in df.groupby(["controller", "variant"], sort=False):
        cols.append((ctrl, variant))
    return cols


def with_marks(df: pd.DataFrame, targets: dict) -> pd.DataFrame:
    """``df`` with a ``marks`` column (the measured-attitude mark compares with the p, v run)."""
    from ..campaigns.flight_matrix import MEASUREMENTS, measured_penalty
    pen = measured_penalty(df).set_index(["controller", "variant", "cell", "noise"])
    marks = []
    for _, r in df.iterrows():
        p = d = None
        if r["measurement"] == MEASUREMENTS[1]:
            k = (r["controller"], r["variant"], r["cell"], r["noise"])
            if k in pen.index:
                p, d = float(pen.loc[k, "dconv_s"]), float(pen.loc[k, "dresidual_m"])
        marks.append(run_marks(r, targets, p, d))
    return df.assign(marks=marks)


def heatmap(df: pd.DataFrame, path, targets: dict, title: str = "Flight robustness matrix") -> None:
    """One panel per (measurement, noise); rows = cells, columns = controller (and its identified
    variant); colour = convergence time [s] (grey: not converged), text = the time and the marks."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import Normalize

    df = with_marks(df, targets)
    cells = list(dict.fromkeys(df["cell"]))
    cols = _columns(df)
    combos = [(m, n) for m in dict.fromkeys(df["measurement"]) for n in dict.fromkeys(df["noise"])]
    norm = Normalize(0.0, 6.0)
    cmap = matplotlib.colormaps["viridis_r"].with_extremes(bad="#b0b0b0")
    w = max(2.2, 0.9 * len(cols) + 0.6)
    fig, axes = plt.subplots(1, len(combos), figsize=(w * len(combos) + 3.2, 0.32 * len(cells) + 2.0), sharey=True,
                             squeeze=False)
    im = None
    for ax, (meas, noise) in zip(axes[0], combos):
        sub = df[(df["measurement"] == meas) & (df["noise"] == noise)]
        Z = np.full((len(cells), len(cols)), np.nan)
        T = [["" for _ in cols] for _ in cells]
        for _, r in sub.iterrows():
            i, j = cells.index(r["cell"]), cols.index((r["controller"], r["variant"]))
            if bool(r.get("converged", False)):
                Z[i, j] = r["convergence_s"]
                T[i][j] = f"{r['convergence_s']:.1f}{(' ' + r['marks']) if r['marks'] else ''}"
            else:
                T[i][j] = "×"
        im = ax.imshow(np.ma.masked_invalid(Z), cmap=cmap, norm=norm, aspect="auto")
        for i in range(len(cells)):
            for j in range(len(cols)):
                v = Z[i, j]
                dark = np.isfinite(v) and norm(v) > 0.55
                ax.text(j, i, T[i][j], ha="center", va="center", fontsize=6.5,
                        color="white" if dark else "black", fontweight="bold" if T[i][j].startswith("×") else None)
        ax.set_xticks(range(len(cols)))
        short = {c: Path(str(df.loc[df["controller"] == c, "controller_file"].iloc[0])).stem for c, _ in cols}
        ax.set_xticklabels([short[c] + ("" if v == "nominal" else f"\n{v}") for c, v in cols], fontsize=7,
                           rotation=30, ha="right")
        ax.set_title(f"{meas}, {noise}", fontsize=9)
        ax.set_yticks(range(len(cells)))
        ax.set_yticklabels(cells, fontsize=7)
    cb = fig.colorbar(im, ax=axes[0].tolist(), shrink=0.6, pad=0.01)
    cb.set_label("convergence time [s]")
    fig.suptitle(title, fontsize=11, y=1.0 + 0.55 / fig.get_figheight())
    fig.text(0.5, 1.0 + 0.25 / fig.get_figheight(), "   ".join(f"{k}: {v}" for k, v in SHORT_MARKS.items()),
             fontsize=7, ha="center")
    fig.savefig(Path(path), dpi=130, bbox_inches="tight")
    plt.close(fig)


def _fmt_runs(df: pd.DataFrame) -> pd.DataFrame:
    def mm(v):
        return "—" if not (isinstance(v, (int, float)) and math.isfinite(v)) else f"{1e3 * v:.2f}"

    def num(v, f="{:.1f}"):
        return "—" if not (isinstance(v, (int, float)) and math.isfinite(v)) else f.format(v)
    rows = []
    for _, r in df.iterrows():
        conv = num(r["convergence_s"]) if bool(r.get("converged", False)) else (
            "stopped" if not bool(r.get("completed", True)) else "not converged")
        rows.append({"cell": r["cell"], "controller": r["controller"] + ("" if r["variant"] == "nominal" else " (identified)"),
                     "measurement": r["measurement"], "noise": r["noise"], "convergence [s]": conv,
                     "residual [mm]": mm(r.get("residual_m", np.nan)),
                     "reversals roll / pitch": (f"{int(r['reversals_roll'])} / {int(r['reversals_pitch'])}"
                                                if bool(r.get("completed", False)) else "—"),
                     "set-point RMS [°]": num(r.get("setpoint_rms_deg", np.nan), "{:.2f}"),
                     "inputs in U": "yes" if r.get("input_violation", 0.0) <= 1e-9 else "no",
                     "median / worst [ms]": (f"{r['median_ms']:.0f} / {r['worst_ms']:.0f}"
                                             if isinstance(r.get("median_ms"), float) and math.isfinite(r["median_ms"]) else "—"),
                     "missed": r["marks"]})
    return pd.DataFrame(rows)


def matrix_markdown(df: pd.DataFrame, summary: pd.DataFrame, targets: dict, head: str = "",
                    figure: str | None = None, identified: pd.DataFrame | None = None) -> str:
    """The report: ``head``, the summary per controller, the heat map, the identified inner loops
    (when given) and every run."""
    df = with_marks(df, targets)
    out = [head.rstrip() + "\n" if head else ""]
    out.append("## Summary per controller\n")
    out.append(markdown(summary, floatfmt="{:.2f}"))
    out.append("\nTargets: convergence within 2.5 s (NMPC-t) / 3.5 s (u-NMPC) in >= 90 % of the runs and within "
               "4 / 5 s in all; clean residual (max ‖p‖, last 2 s) <= 1 mm and <= 10 set-point reversals (last "
               "6 s); noisy residual <= 3 mm and set-point RMS (step-to-step, last 4 s) <= 1.5°; the measured "
               "attitude never worse than p, v alone by > 0.3 s or > 1 mm.  Shares are over the runs of a column "
               "(cells × measurement × noise).\n")
    if figure:
        out.append(f"\n![heat map]({figure})\n")
    out.append("\nMarks: " + "; ".join(f"**{k}** {v}" for k, v in MARKS.items()) + ".\n")
    if identified is not None and len(identified):
        out.append("\n## Identified inner loops (identify-then-fly)\n")
        out.append(markdown(identified, floatfmt="{:.3f}"))
    for fam, g in df.groupby("family", sort=False):
        out.append(f"\n## Every run: family {fam}\n")
        out.append(markdown(_fmt_runs(g)))
    return "".join(out)
