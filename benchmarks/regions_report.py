"""The comparison of the regions of results/regions/ (benchmarks/regions.sh): figures with every
region of a slice (X_f, X_N, the certified sets, the empirical regions, the paper's x0), the ray
radii per direction, and the theory–practice gap (certified / empirical, as ratios of slice areas
and of ray radii) as a Markdown table (printed, and written to OUT/gap.md with OUT/gap.json).

    .venv/bin/python benchmarks/regions_report.py [OUT]      # default results/regions

Missing campaigns are skipped (their rows say so).  Every ray campaign uses the same directions
(seed 0, uniform on the unit sphere of x, y, z, vx, vy, vz; the flight model's other states at
rest), so radii are compared direction by direction.
"""
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from thrust_nmpc.reports.region_figures import comparison_figure, region_area, rays_comparison_figure

OUT = Path(sys.argv[1] if len(sys.argv) > 1 else "results/regions")
SLICES = [("y", "vy"), ("x", "y"), ("y", "z")]
X0 = {"x": 0.0, "y": 0.15, "z": -0.1, "vx": 0.0, "vy": 0.0, "vz": 0.0}
DIRS = ["d_x", "d_y", "d_z", "d_vx", "d_vy", "d_vz"]


def read(path) -> pd.DataFrame | None:
    """A campaign's CSV, or its gzipped copy (the large X_N slices are committed as .csv.gz)."""
    p = OUT / path
    if not p.exists():
        p = p.with_name(p.name + ".gz")
    if not p.exists():
        return None
    t = pd.read_csv(p)
    if "error" in t and (t["error"].dropna().astype(str).str.len() > 0).any():
        print(f"warning: {p} has error rows", file=sys.stderr)
    return t


def horizon(campaign: str, fallback: str = "?") -> str:
    """The horizon of a campaign as its summary.json records it ("N = 78"): the flight campaigns are
    labelled with the design they ran, not the one of the day."""
    p = OUT / campaign / "summary.json"
    if not p.exists():
        return f"N = {fallback}"
    return f"N = {json.loads(p.read_text()).get('N', fallback)}"


def slice_tables(a: str, b: str) -> dict:
    s = f"{a}-{b}"
    return {
        "X_N": read(f"nmpc-t/{s}/X_N/roa-{s}.csv"),
        "u_loc": read(f"u_loc/{s}/empirical/roa-cl-{s}.csv"),
        "u_loc wide": read(f"u_loc/{s}-wide/empirical/roa-cl-{s}.csv"),
        "cert10": read(f"u-nmpc-N10/{s}/certified-optimized/certified-{s}.csv"),
        "cert12": read(f"u-nmpc-N12/{s}/certified-growth/certified-{s}.csv"),
        "emp10": read(f"u-nmpc-N10/{s}-wide/empirical/roa-cl-{s}.csv"),
        "emp12": read(f"u-nmpc-N12/{s}-wide/empirical/roa-cl-{s}.csv"),
        "fX_N": read(f"flight-nmpc-t/{s}/X_N/roa-{s}.csv"),
        "femp": read(f"flight-u-nmpc/{s}-wide/empirical/roa-cl-{s}.csv"),
    }


def area(t, states, col):
    if t is None:
        return float("nan"), False
    return region_area(t, states, col)


def fmt(v, cut=False):
    if v is None or not np.isfinite(v):
        return "—"
    return (f"≥ {v:.3g}" if cut else f"{v:.3g}")


def ratio(num, den, den_cut=False):
    if not (np.isfinite(num) and np.isfinite(den)) or den <= 0:
        return "—"
    return (f"≤ {num / den:.2g}" if den_cut else f"{num / den:.2g}")


def main() -> None:
    fig_dir = OUT / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    gap = {"slices": {}, "rays": {}}
    fxn = horizon("flight-nmpc-t/y-vy")                 # flight NMPC-t X_N slices
    fwide = horizon("flight-u-nmpc/y-vy-wide")          # flight u-NMPC closed-loop slices
    frays_t = horizon("flight-nmpc-t/rays")
    fcert = horizon("flight-u-nmpc/rays-certified")
    femp = horizon("flight-u-nmpc/rays-empirical")
    lines = ["## Slices (ψ = 0, other states at rest): areas in the slice's units", "",
             "| slice | X_f (Sc. 1) | X_N (Sc. 1, N = 5) | u_loc (Sc. 4) | certified N = 10 (optimised) | "
             "certified N = 12 (Table IV) | empirical u-NMPC N = 10 | empirical N = 12 | certified / empirical, N = 10 | "
             f"N = 12 | flight X_f | flight X_N ({fxn}) | flight u-NMPC empirical ({fwide}) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for a, b in SLICES:
        st = (a, b)
        T = slice_tables(a, b)
        A = {}
        A["X_f"] = area(T["X_N"], st, "in_Xf")
        A["X_N"] = area(T["X_N"], st, "feasible")
        ul = area(T["u_loc wide"], st, "converged")
        ul_zoom = area(T["u_loc"], st, "converged")
        A["u_loc"] = ul if np.isfinite(ul[0]) else ul_zoom
        A["cert10"] = area(T["cert10"], st, "certified")
        A["cert12"] = area(T["cert12"], st, "certified")
        A["emp10"] = area(T["emp10"], st, "converged")
        A["emp12"] = area(T["emp12"], st, "converged")
        A["fX_f"] = area(T["fX_N"], st, "in_Xf")
        A["fX_N"] = area(T["fX_N"], st, "feasible")
        A["femp"] = area(T["femp"], st, "converged")
        gap["slices"][f"{a}-{b}"] = {k: {"area": v[0], "cut_by_window": v[1]} for k, v in A.items()}
        lines.append(f"| {a}–{b} | " + " | ".join(fmt(*A[k]) for k in ("X_f", "X_N", "u_loc", "cert10", "cert12",
                                                                           "emp10", "emp12"))
                     + f" | {ratio(A['cert10'][0], *A['emp10'])} | {ratio(A['cert12'][0], *A['emp12'])} | "
                     + " | ".join(fmt(*A[k]) for k in ("fX_f", "fX_N", "femp")) + " |")
        x0 = [X0[a], X0[b]]
        zoom = {"states": st, "x0": x0, "title": "near hover: X_f, X_N (N = 5), the certified sets, u_loc",
                "layers": [("$X_f$ (Scenario 1)", T["X_N"], "in_Xf", "gold", True),
                           ("$X_N$ (Scenario 1, N = 5)", T["X_N"], "feasible", "tab:blue", True),
                           ("certified $V_{10} \\leq c_\\ell$ (optimised)", T["cert10"], "certified", "tab:red", False),
                           ("certified $V_{12} \\leq c_\\ell$ (Table IV)", T["cert12"], "certified", "tab:purple", False),
                           ("u_loc (Scenario 4)", T["u_loc"], "converged", "black", False)]}
        wide = {"states": st, "x0": x0, "title": "closed loops (20-30 s): the empirical regions",
                "layers": [("u-NMPC N = 10 (Scenario 3)", T["emp10"], "converged", "tab:green", True),
                           ("u-NMPC N = 12", T["emp12"], "converged", "tab:olive", False),
                           ("u_loc (Scenario 4)", T["u_loc wide"], "converged", "black", False),
                           ("certified $V_{10} \\leq c_\\ell$", T["cert10"], "certified", "tab:red", False),
                           ("$X_N$ (Scenario 1)", T["X_N"], "feasible", "tab:blue", False)]}
        comparison_figure(fig_dir / f"{a}-{b}.png", [zoom, wide],
                          f"Regions of attraction on the {a}–{b} slice (ψ = 0, other states 0)")
        fz = {"states": st, "x0": x0, "title": f"flight NMPC-t ({fxn}): X_f and X_N on the augmented state",
              "layers": [("flight $X_f$", T["fX_N"], "in_Xf", "gold", True),
                         ("flight $X_N$ (verified plans)", T["fX_N"], "feasible", "tab:blue", True),
                         ("$X_N$ of the paper's NMPC-t (N = 5)", T["X_N"], "feasible", "tab:gray", False)]}
        fw = {"states": st, "x0": x0, "title": f"flight u-NMPC ({fwide}): closed loops of 15 s, inner loop at rest",
              "layers": [("flight u-NMPC, empirical", T["femp"], "converged", "tab:green", True),
                         ("flight $X_N$", T["fX_N"], "feasible", "tab:blue", False)]}
        if T["fX_N"] is not None or T["femp"] is not None:
            comparison_figure(fig_dir / f"flight-{a}-{b}.png", [fz, fw],
                              f"Flight controllers (inner-loop lags, delay 1 step) on the {a}–{b} slice")
    # ------------------------------------------------------------------ rays
    R = {
        "X_f (Sc. 1)": ("nmpc-t/rays/X_N/rays.csv", "Xf_radius"),
        "X_N (Sc. 1, N = 5)": ("nmpc-t/rays/X_N/rays.csv", "radius"),
        "certified N = 10 (optimised)": ("u-nmpc-N10/rays-certified/certified-optimized/rays-certified.csv", "radius"),
        "certified N = 12 (Table IV)": ("u-nmpc-N12/rays-certified/certified-growth/rays-certified.csv", "radius"),
        "certified N = 153 (paper's bound)": ("u-nmpc-N153/rays-certified/certified-paper/rays-certified.csv", "radius"),
        "u_loc (Sc. 4)": ("u_loc/rays/empirical/rays-cl.csv", "radius"),
        "empirical u-NMPC N = 10": ("u-nmpc-N10/rays-empirical/empirical/rays-cl.csv", "radius"),
        "empirical u-NMPC N = 12": ("u-nmpc-N12/rays-empirical/empirical/rays-cl.csv", "radius"),
        f"flight X_f ({frays_t})": ("flight-nmpc-t/rays/X_N/rays.csv", "Xf_radius"),
        f"flight X_N ({frays_t})": ("flight-nmpc-t/rays/X_N/rays.csv", "radius"),
        f"flight certified ({fcert})": ("flight-u-nmpc/rays-certified/certified/rays-certified.csv", "radius"),
        f"flight empirical u-NMPC ({femp})": ("flight-u-nmpc/rays-empirical/empirical/rays-cl.csv", "radius"),
    }
    n = 0
    loaded = {}
    ref_dirs = None
    for k, (p, col) in R.items():
        t = read(p)
        if t is None:
            continue
        t = t.sort_values("ray")
        D = t[DIRS].to_numpy(float)
        D = D / np.linalg.norm(D, axis=1, keepdims=True)
        if ref_dirs is None or len(D) > len(ref_dirs):
            if ref_dirs is not None and not np.allclose(ref_dirs, D[:len(ref_dirs)], atol=1e-9):
                raise SystemExit(f"{p}: its directions are not the common ones")
            ref_dirs = D
        elif not np.allclose(ref_dirs[:len(D)], D, atol=1e-9):
            raise SystemExit(f"{p}: its directions are not the common ones")
        loaded[k] = t[col].to_numpy(float)
        n = max(n, len(D))
    radii = {k: np.r_[v, np.full(n - len(v), np.nan)] for k, v in loaded.items()}
    lines += ["", "## Rays (the same random directions in x, y, z, vx, vy, vz): radius", "",
              "| region | rays | median | min | max |", "|---|---|---|---|---|"]
    for k, v in radii.items():
        ok = v[np.isfinite(v)]
        lines.append(f"| {k} | {len(ok)} | {np.median(ok):.3g} | {ok.min():.3g} | {ok.max():.3g} |")
        gap["rays"][k] = {"rays": int(len(ok)), "median": float(np.median(ok)), "min": float(ok.min()),
                          "max": float(ok.max())}
    pairs = [("certified N = 10 (optimised)", "empirical u-NMPC N = 10"),
             ("certified N = 12 (Table IV)", "empirical u-NMPC N = 12"),
             ("certified N = 153 (paper's bound)", "empirical u-NMPC N = 10"),
             ("X_N (Sc. 1, N = 5)", "u_loc (Sc. 4)"), ("X_f (Sc. 1)", "X_N (Sc. 1, N = 5)"),
             (f"flight certified ({fcert})", f"flight empirical u-NMPC ({femp})"),
             (f"flight X_f ({frays_t})", f"flight X_N ({frays_t})"), (f"flight X_N ({frays_t})", "X_N (Sc. 1, N = 5)")]
    lines += ["", "## Ratios of ray radii, direction by direction (directions where both were run)", "",
              "| ratio | directions | median | min | max |", "|---|---|---|---|---|"]
    for num, den in pairs:
        if num in radii and den in radii:
            with np.errstate(divide="ignore", invalid="ignore"):
                r = radii[num] / radii[den]
            r = r[np.isfinite(r)]
            if len(r):
                lines.append(f"| {num} / {den} | {len(r)} | {np.median(r):.3g} | {r.min():.3g} | {r.max():.3g} |")
                gap["rays"][f"{num} / {den}"] = {"directions": int(len(r)), "median": float(np.median(r)),
                                                 "min": float(r.min()), "max": float(r.max())}
    paper = [(k, radii[k]) for k in R if k in radii and not k.startswith("flight")]
    if paper:
        order = [k for k, _ in paper].index("empirical u-NMPC N = 10") if "empirical u-NMPC N = 10" in radii else 0
        rays_comparison_figure(fig_dir / "rays.png", paper, order,
                               "Radius of each region along the same random directions (paper's designs)")
    fl = [(k, radii[k]) for k in R if k in radii and (k.startswith("flight") or k == "X_N (Sc. 1, N = 5)")]
    if len(fl) > 1:
        rays_comparison_figure(fig_dir / "flight-rays.png", fl, 0,
                               "Radius along the same directions: flight controllers (attitude at rest)")
    text = "\n".join(lines) + "\n"
    (OUT / "gap.md").write_text(text)
    (OUT / "gap.json").write_text(json.dumps(gap, indent=1))
    print(text)


if __name__ == "__main__":
    main()
