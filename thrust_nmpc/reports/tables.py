"""The paper's tables recomputed, with its printed values beside ours: Tables I and II (Section V)
and Table V (Section VI, from closed-loop logs, with the real-time report and the certificate
verdict of each controller)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from ..certificates.design import ControllerSpec, certify, horizon_bound, lyapunov_P
from ..certificates.tuning import FIG2_K1, FIG2_K2, FIG2_M2, FIG2_M3, GridResult, grid_search
from ..model.local_controller import FeedbackGains, closed_loop_matrix
from ..model.vehicle import Vehicle
from ..simulation.metrics import convergence_time, input_violation, realtime_report, residual_amplitude
from .certificate import audit, verdict
from .markdown import cell, markdown

#: Table I as printed: description, Q, R, k1, k2, M (2×2 block), N0, c.
TABLE_I = [
    ("First choice", [1, 1, 1, .1, .1, .1], 0.1, -1.0, -1.0, [[1, 0], [0, 1]], 3121, 0.024),
    ("Tuning R", [1, 1, 1, .1, .1, .1], 0.01, -1.0, -1.0, [[1, 0], [0, 1]], 2786, 0.024),
    ("Tuning Q", 1.0, 0.01, -1.0, -1.0, [[1, 0], [0, 1]], 176.1, 0.2397),
    ("Tuning K1, K2", 1.0, 0.01, -1.2, -0.9, [[1, 0], [0, 1]], 154.1, 0.2438),
    ("Tuning M", 1.0, 0.01, -1.2, -0.9, [[1, 0.1], [0.1, 1.3]], 153.1, 0.2708),
]
#: Table II's four best rows as printed: k1, k2, m3, m2, N0, c.
TABLE_II = [(-1.3, -1.1, 0.2, 1.6, 153.8, 0.206), (-1.3, -1.0, 0.1, 1.3, 153.5, 0.215),
            (-1.2, -0.9, 0.1, 1.3, 153.0, 0.272), (-1.2, -0.8, 0.0, 1.0, 152.2, 0.287)]
#: Table II's linear-controller rows (method of the paper's [16]): k1, k2, N0, c (orders of magnitude).
TABLE_II_LINEAR = [(-0.1, -0.1, 1e6, 1e-4), (-1.0, -1.0, 5124, 1e-7), (-2.0, -2.0, 1112, 1e-7)]


def table_i(vehicle: Vehicle | None = None, U: float = 1.0875) -> pd.DataFrame:
    """Table I recomputed with Procedure 2 (general 6×6 code)."""
    veh = vehicle or Vehicle()
    rows = []
    for name, Q, R, k1, k2, M, N0p, cp in TABLE_I:
        d = certify(ControllerSpec("u-nmpc", veh, Q, R, U, FeedbackGains.uniform(k1, k2), M, 2))
        rows.append(dict(description=name, Q=str(Q), R=R, k1=k1, k2=k2, M=str(M), N0=d.N0, N0_plus_1=d.N0 + 1,
                         N0_paper=N0p, c=d.c, c_paper=cp, c_with_U_1085=d.c * (1.085 / U) ** 2, gamma=d.gamma))
    return pd.DataFrame(rows)


def table_ii(grid: GridResult | None = None, n_best: int = 4) -> pd.DataFrame:
    """Table II: the paper's four rows recomputed, then the ``n_best`` rows of our grid (Figure 2's mesh)."""
    grid = grid or grid_search(FIG2_K1, FIG2_K2, FIG2_M2, FIG2_M3)
    rows = []
    for k1, k2, m3, m2, N0p, cp in TABLE_II:
        d = certify(ControllerSpec("u-nmpc", Vehicle(), 1.0, 0.01, 1.0875, FeedbackGains.uniform(k1, k2),
                                   [[1, m3], [m3, m2]], 2))
        rows.append(dict(source="paper row", k1=k1, k2=k2, m3=m3, m2=m2, N0=d.N0, N0_paper=N0p, c=d.c, c_paper=cp))
    for r, b in enumerate(grid.best(n_best), 1):
        rows.append(dict(source=f"our grid #{r}", k1=b["k1"], k2=b["k2"], m3=b["m3"], m2=b["m2"], N0=b["N0"],
                         N0_paper=math.nan, c=b["c"], c_paper=math.nan))
    return pd.DataFrame(rows)


def table_ii_linear(vehicle: Vehicle | None = None, Q: float = 1.0, R: float = 0.01) -> pd.DataFrame:
    """Our reconstruction attempt of Table II's linear-controller rows ([16]'s method).

    Linearising (1)-(3) at (x_e, u_e), ψ = 0: a ≈ G Δu with G = [[0, 0, g], [0, −g, 0], [1, 0, 0]]
    (a_x ≈ gθ, a_y ≈ −gφ, a_z ≈ ΔT).  The linear controller Δu = G⁻¹Kx gives the same A_cl (54) on
    the linearised model; its input set is |u_x|, |u_y| <= g ε_c, |u_z| <= min(g, T_limit − g);
    ‖Δu‖² = xᵀKᵀG⁻ᵀG⁻¹Kx exactly, so Q*_lin = Q + λmax(R)KᵀG⁻ᵀG⁻¹K; then δ, c, γ, N0 as in
    (34), (43), (20) with M = I6.  This is what the linearisation alone gives; the paper's rows must
    also contain [16]'s treatment of the linearisation error, which the paper does not state."""
    veh = vehicle or Vehicle()
    g = veh.g
    G = np.array([[0.0, 0.0, g], [0.0, -g, 0.0], [1.0, 0.0, 0.0]])
    Gi = np.linalg.inv(G)
    rows = []
    for k1, k2, N0p, cp in TABLE_II_LINEAR:
        gains = FeedbackGains.uniform(k1, k2)
        K = gains.K
        P = lyapunov_P(closed_loop_matrix(gains, veh.dt), np.eye(6))
        lmin, lmax = np.linalg.eigvalsh(P)[[0, -1]]
        Ulin = np.array([g * veh.eps_c, g * veh.eps_c, min(g, veh.T_limit - g)])
        delta = lmin * float(np.min(Ulin**2 / (k1**2 + k2**2)))
        Qs = Q * np.eye(6) + R * K.T @ Gi.T @ Gi @ K
        gamma = np.linalg.eigvalsh(Qs)[-1] * lmax**2 / (Q * lmin * 1.0)
        fl = certify(ControllerSpec("u-nmpc", veh, Q, R, 1.0875, gains, 1.0, 2))
        rows.append(dict(k1=k1, k2=k2, N0_linearised=horizon_bound(gamma), c_linearised=Q * delta / lmax,
                         N0_feedback_linearisation=fl.N0, c_feedback_linearisation=fl.c, N0_paper=N0p, c_paper=cp))
    return pd.DataFrame(rows)


def table_v_row(result, scenario, paper: dict) -> dict:
    """One row of Table V from a closed-loop result: convergence readings (README), computing
    times of the solved steps, input violation, final distance, the real-time report and the
    certificate verdict of the controller."""
    L = result.log[result.log["action"] != "final"]
    solved = L[L["status"] != "n/a"]
    ms = 1e3 * solved["total_s"] if len(solved) else pd.Series(dtype=float)
    veh = scenario.design.spec.vehicle
    nan = float("nan")
    if scenario.controller == "local":
        certified, note = True, "u_loc (22): no certificate needed"
    else:
        certified, note = verdict(scenario.design, audit(scenario.design), N=scenario.horizon)
    return {
        "scenario": scenario.name, "controller": scenario.controller, "N": scenario.horizon,
        "completed": result.completed,
        "convergence_s": convergence_time(result, rule="stays"),
        "convergence_first_s": convergence_time(result, rule="first"),
        "convergence_y_first_s": convergence_time(result, rule="first", coordinates=("y",)),
        "paper_convergence_s": paper.get("convergence_s", nan),
        "compute_mean_ms": float(ms.mean()) if len(ms) else nan,
        "compute_median_ms": float(ms.median()) if len(ms) else nan,
        "compute_min_ms": float(ms.min()) if len(ms) else nan,
        "compute_max_ms": float(ms.max()) if len(ms) else nan,
        "paper_compute_mean_ms": paper.get("compute_mean_ms", nan),
        "paper_compute_min_ms": paper.get("compute_min_ms", nan),
        "paper_compute_max_ms": paper.get("compute_max_ms", nan),
        "max_input_violation": input_violation(L[["T", "phi", "theta"]].dropna().to_numpy(), veh),
        "final_position_norm": float(np.linalg.norm(result.states[-1, :3])),
        "residual_amplitude_m": residual_amplitude(result, veh.dt),
        "certified": certified, "certificate": note,
        "stopped": result.stopped or "",
        **realtime_report(result, veh.dt),
    }


def table_v_markdown(table: pd.DataFrame) -> str:
    """Table V as Markdown: ours beside the paper's (one decimal for seconds and milliseconds)."""
    f = lambda v: cell(v, "{:.1f}") or "n/a"  # noqa: E731
    rows = []
    for _, r in table.iterrows():
        rows.append({
            "Scenario": r["scenario"], "controller": r["controller"], "N": r["N"] or "—",
            "convergence 95 % [s] (paper)": f"{f(r['convergence_s'])} ({f(r['paper_convergence_s'])})",
            "first within 5 % [s]": f(r["convergence_first_s"]),
            "y first within 5 % [s]": f(r["convergence_y_first_s"]),
            "computing mean / min / max [ms]": f"{f(r['compute_mean_ms'])} / {f(r['compute_min_ms'])} / {f(r['compute_max_ms'])}",
            "paper mean / min / max [ms]": f"{f(r['paper_compute_mean_ms'])} / {f(r['paper_compute_min_ms'])} / {f(r['paper_compute_max_ms'])}",
            "certificate": r.get("certificate", ""),
        })
    return markdown(pd.DataFrame(rows))
