"""Metrics of closed-loop logs, each written once: convergence time, residual motion (limit
cycles), input violation, the real-time report, whether a run stabilized, and the set-points'
quality (what is left of the flight, reversals, the RMS of their step-to-step change)."""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from ..model.vehicle import Vehicle


def convergence_time(result, fraction: float = 0.05, rule: str = "stays",
                     coordinates: tuple[str, ...] = ("x", "y", "z")) -> float:
    """Convergence time (95 % for fraction = 0.05) of the position ‖(x, y, z)‖ (or of the norm
    of other ``coordinates``, e.g. ``("y",)``).

    ``rule="stays"``: the first t after which ‖p(t)‖ <= fraction·‖p(0)‖ for the rest of the run;
    ``rule="first"``: the first t with ‖p(t)‖ <= fraction·‖p(0)‖.  NaN if never reached."""
    if rule not in ("stays", "first"):
        raise ParameterError(f"rule={rule!r} must be 'stays' or 'first'")
    t = result.log["t"].to_numpy()
    p = np.linalg.norm(result.log[list(coordinates)].to_numpy(), axis=1)
    inside = p <= fraction * p[0]
    if rule == "first":
        idx = np.flatnonzero(inside)
        return float(t[idx[0]]) if idx.size else float("nan")
    if not inside[-1]:
        return float("nan")
    outside = np.flatnonzero(~inside)
    return float(t[outside[-1] + 1]) if outside.size else float(t[0])


def tail_window(result, dt: float, window_s: float = 2.0) -> np.ndarray:
    """The states of the last ``window_s`` seconds of the run (at least two samples)."""
    n = max(2, int(round(window_s / dt)))
    return result.states[-n:]


def residual_amplitude(result, dt: float, window_s: float = 2.0) -> float:
    """max ‖p − mean p‖ over the last ``window_s`` seconds: the size of a limit cycle (0 when the
    vehicle has settled, even at an offset)."""
    tail = tail_window(result, dt, window_s)[:, :3]
    return float(np.linalg.norm(tail - tail.mean(axis=0), axis=1).max())


def input_violation(inputs: np.ndarray, vehicle: Vehicle) -> float:
    """Largest distance outside U (4) of the applied inputs (0 when all are inside; NaN if none)."""
    if not len(inputs):
        return float("nan")
    return float(max(0.0, -np.min(vehicle.input_margin(inputs))))


def realtime_report(result, dt: float) -> dict:
    """Share of solved steps whose computing time exceeded Δt, and the worst step (k, ms)."""
    L = result.log[(result.log["action"] != "final") & (result.log["status"] != "n/a")]
    if not len(L):
        return {"over_budget_share": float("nan"), "worst_step_ms": float("nan"), "worst_step_k": -1}
    ms = 1e3 * L["total_s"].to_numpy()
    i = int(np.argmax(ms))
    return {"over_budget_share": float(np.mean(ms > 1e3 * dt)), "worst_step_ms": float(ms[i]),
            "worst_step_k": int(L["k"].iloc[i])}


def assess(result, vehicle: Vehicle, settle_s: float = 2.0, v_tol: float = 0.02, p_tol: float = 0.01) -> dict:
    """Did the run stabilize?  It completed (no failed solve), every applied input lies in U (4),
    and over its last ``settle_s`` seconds speed <= ``v_tol`` and residual motion <= ``p_tol``
    (a constant offset is allowed and reported as ``offset_m``)."""
    tail = tail_window(result, vehicle.dt, settle_s)
    inputs_ok = bool(len(result.inputs)) and bool(vehicle.contains_input(result.inputs, tol=1e-9).all())
    speed = float(np.linalg.norm(tail[:, 3:], axis=1).max())
    amplitude = residual_amplitude(result, vehicle.dt, settle_s)
    ok = result.completed and inputs_ok and speed <= v_tol and amplitude <= p_tol and bool(np.all(np.isfinite(result.states)))
    return {"stabilized": bool(ok), "completed": result.completed, "inputs_in_U": inputs_ok,
            "final_speed": speed, "amplitude_m": amplitude,
            "offset_m": float(np.linalg.norm(tail[:, :3].mean(axis=0)))}


# ---------------------------------------------------------------- set-point quality (the flight matrix)
def tail_max_position(result, dt: float, window_s: float = 2.0) -> float:
    """max ‖p‖ over the last ``window_s`` seconds: what is left of the flight, offset included."""
    return float(np.linalg.norm(tail_window(result, dt, window_s)[:, :3], axis=1).max())


def _setpoints(result, dt: float, window_s: float) -> np.ndarray:
    """The roll and pitch set-points [rad] applied over the last ``window_s`` seconds (n, 2)."""
    u = result.log[["phi", "theta"]].dropna().to_numpy()
    return u[-max(2, int(round(window_s / dt))):]


def setpoint_reversals(result, dt: float, window_s: float = 6.0, threshold_deg: float = 0.25) -> tuple[int, int]:
    """(roll, pitch): how often each set-point changes sign with more than ``threshold_deg`` on both
    sides over the last ``window_s`` seconds — a hysteresis count: the sign is that of the last
    value beyond ±threshold, and a reversal is a change of it (0.3°, 0.1°, −0.3° is one)."""
    s = _setpoints(result, dt, window_s)
    th = np.radians(threshold_deg)
    out = []
    for col in s.T:
        side, n = 0, 0
        for v in col:
            new = 1 if v > th else (-1 if v < -th else side)
            n += int(side != 0 and new != side)
            side = new
        out.append(n)
    return out[0], out[1]


def setpoint_rate_rms(result, dt: float, window_s: float = 4.0) -> tuple[float, float]:
    """(roll, pitch): RMS [deg] of the step-to-step change of each set-point over the last
    ``window_s`` seconds (how much the set-points shake)."""
    d = np.diff(_setpoints(result, dt, window_s + dt), axis=0)
    r = np.degrees(np.sqrt(np.mean(d * d, axis=0)))
    return float(r[0]), float(r[1])
