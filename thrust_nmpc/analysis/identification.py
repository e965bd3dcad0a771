"""Fit the inner loop (roll, pitch, thrust) of a vehicle from a log of commands and responses.

**The model.**  Each axis (roll φ, pitch θ, normalised thrust T) is a first-order response to its
command with a gain and an optional dead time,

    τ ẏ(t) = −y(t) + K u(t − L),                                                       (I1)

where u is the command (held constant between log samples: zero-order hold, as the NMPC sends it)
and y the measured response.  Sampled every Δ (the log's period) with L = nΔ + ε, 0 <= ε < Δ, (I1)
is exactly

    y[k+1] = a y[k] + b₀ u[k−n] + b₁ u[k−n−1],   a = e^{−Δ/τ},
    b₀ = K (1 − e^{−(Δ−ε)/τ}),   b₁ = K (e^{−(Δ−ε)/τ} − a),                           (I2)

(for L = 0: y[k+1] = a y[k] + K(1 − a) u[k]).  Commands before the first sample are taken equal
to the first one (the vehicle at rest before the log).

**The fit** (:func:`fit_first_order`).  Least squares on (I2): for every whole delay n up to
``max_delay_s`` the equation-error regression of y[k+1] on (y[k], u[k−n], u[k−n−1]) gives a
starting point; from the best few, the output error Σ_k (y[k] − ŷ[k])² of the simulated (I2) is
minimised over (τ, K, L, ŷ[0]) (``scipy.optimize.least_squares``, bounds τ > 0, 0 <= L <=
``max_delay_s``).  ``delay=False`` fixes L = 0: the model of an inner-loop-aware NMPC without dead
time, and what the TOML snippet reports.  The fit reports τ, K, L, R² = 1 − Σ(y − ŷ)²/Σ(y − ȳ)²
of the simulated response and the root-mean-square residual.

**The log** (:func:`identify`): a table with a time column ``t`` [s], uniformly sampled, and per
axis a command and a measured column — roll ``phi_cmd`` / ``phi_meas``, pitch ``theta_cmd`` /
``theta_meas`` [rad], thrust ``T_cmd`` / ``T_meas`` [m/s², thrust per mass] — or the column names
of a closed-loop log of the package (``phi`` / ``phi_true``, ``theta`` / ``theta_true``, ``T`` /
``T_true``: the applied command and the plant's true attitude, e.g. from ``--plant rotorpy``).
Row k's command acts over [t_k, t_{k+1}) and row k's measurement is taken at t_k.  Trailing rows
without a command (a closed-loop log's final row) are dropped; any other NaN is an error.

:func:`step_times` gives the model-free numbers of a step response: the times to 63 % and 95 %
of the commanded change and the final fraction reached.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.optimize import least_squares
from scipy.signal import lfilter

from ..errors import ParameterError

AXES = {
    "roll": (("phi_cmd", "phi"), ("phi_meas", "phi_true")),
    "pitch": (("theta_cmd", "theta"), ("theta_meas", "theta_true")),
    "thrust": (("T_cmd", "T"), ("T_meas", "T_true")),
}
ANGLE_AXES = ("roll", "pitch")
MIN_SAMPLES = 10
SNIPPET_TABLE = "inner_loop"


@dataclass(frozen=True)
class AxisFit:
    """First-order fit (I1) of one axis.

    Attributes
    ----------
    axis : str
        ``"roll"``, ``"pitch"`` or ``"thrust"``.
    tau : float
        Time constant τ [s].
    gain : float
        Steady-state gain K (response / command).
    delay : float
        Dead time L [s] (0 when not fitted).
    r2 : float
        Coefficient of determination of the simulated response.
    rmse : float
        Root-mean-square residual, in the axis' unit (rad, or m/s² for thrust).
    samples : int
        Number of samples fitted.
    sample_s : float
        The log's sampling period Δ [s].
    command, response : str
        The log columns used.
    """

    axis: str
    tau: float
    gain: float
    delay: float
    r2: float
    rmse: float
    samples: int
    sample_s: float
    command: str = ""
    response: str = ""


# ---------------------------------------------------------------- the model (I2)
def _coefficients(tau: float, gain: float, delay: float, dt: float) -> tuple[int, float, float, float]:
    n = int(math.floor(delay / dt + 1e-12))
    eps = delay - n * dt
    a = math.exp(-dt / tau)
    e = math.exp(-(dt - eps) / tau)
    return n, a, gain * (1.0 - e), gain * (e - a)


def simulate_first_order(u, y0: float, tau: float, gain: float, delay: float, dt: float) -> np.ndarray:
    """ŷ[0..len(u)-1] of (I2) from ŷ[0] = y0 under the held commands ``u`` (u before the first
    sample = u[0])."""
    u = np.asarray(u, float)
    n, a, b0, b1 = _coefficients(tau, gain, delay, dt)
    padded = np.r_[np.full(n + 1, u[0]), u]          # padded[j + n + 1] = u[j]
    m = len(u)
    w = b0 * padded[1:m + 1] + b1 * padded[:m]        # w[k] = b0 u[k-n] + b1 u[k-n-1]
    z, _ = lfilter([1.0], [1.0, -a], w, zi=[a * y0])  # z[k] = ŷ[k+1]
    return np.r_[y0, z[:-1]]


def _arx_start(u, y, n: int, dt: float, delay: bool):
    """Equation-error least squares of (I2) for whole delay n -> (τ, K, L) or None."""
    padded = np.r_[np.full(n + 1, u[0]), u]
    m = len(u)
    cols = [y[:-1], padded[n + 1:n + m]]
    if delay:
        cols.append(padded[n:n + m - 1])
    A = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(A, y[1:], rcond=None)
    a = float(coef[0])
    if not 0.0 < a < 1.0:
        return None
    b = float(np.sum(coef[1:]))
    tau, K = -dt / math.log(a), b / (1.0 - a)
    eps = 0.0
    if delay and K != 0.0:
        ratio = 1.0 - float(coef[1]) / K              # = e^{-(dt - eps)/tau}
        if 0.0 < ratio < 1.0:
            eps = min(max(dt + tau * math.log(ratio), 0.0), dt * (1 - 1e-9))
    return tau, K, n * dt + eps


def excited(u) -> bool:
    """Whether the command ``u`` changes at all (a constant command identifies nothing)."""
    u = np.asarray(u, float)
    return bool(np.ptp(u) > 1e-12 * max(1.0, float(np.max(np.abs(u)))))


def fit_first_order(u, y, dt: float, delay: bool = True, max_delay_s: float = 0.1, axis: str = "",
                    command: str = "", response: str = "") -> AxisFit:
    """Fit (I1) to the commands ``u`` and responses ``y`` sampled every ``dt`` (module doc)."""
    u, y = np.asarray(u, float), np.asarray(y, float)
    if u.shape != y.shape or u.ndim != 1:
        raise ParameterError(f"{axis or 'fit'}: command and response must be 1-D arrays of one length")
    if len(u) < MIN_SAMPLES:
        raise ParameterError(f"{axis or 'fit'}: {len(u)} samples; at least {MIN_SAMPLES} are needed")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise ParameterError(f"{axis or 'fit'}: the command and response must be finite")
    if not (dt > 0 and math.isfinite(dt)):
        raise ParameterError(f"dt={dt!r} must be a positive number")
    if not (max_delay_s >= 0 and math.isfinite(max_delay_s)):
        raise ParameterError(f"max_delay_s={max_delay_s!r} must be a number >= 0")
    label = f"{axis} ({command})" if axis else "the command"
    if not excited(u):
        raise ParameterError(f"{label} never changes: a log needs command changes (e.g. steps) to identify from")
    ss = float(np.sum((y - y.mean()) ** 2))
    if ss <= 0.0:
        raise ParameterError(f"{axis or 'the response'} ({response}) never changes: nothing to fit")
    max_delay_s = max_delay_s if delay else 0.0
    n_max = min(int(math.floor(max_delay_s / dt + 1e-9)), len(u) - 3)

    def residual(p):
        return simulate_first_order(u, p[3], p[0], p[1], p[2], dt) - y

    starts = []
    for n in range(0, max(n_max, 0) + 1):
        s = _arx_start(u, y, n, dt, delay)
        if s is not None:
            p = np.array([s[0], s[1], min(s[2], max_delay_s), y[0]])
            starts.append((float(np.sum(residual(p) ** 2)), p))
    if not starts:
        starts = [(math.inf, np.array([dt, float(np.mean(y) / np.mean(u)) if np.mean(u) else 1.0, 0.0, y[0]]))]
    starts.sort(key=lambda c: c[0])
    lo = np.array([dt * 1e-3, -np.inf, 0.0, -np.inf])
    hi = np.array([1e3, np.inf, max(max_delay_s, 1e-15), np.inf])
    best = None
    for _, p in starts[:3]:
        p = np.clip(p, lo, hi)
        sol = least_squares(residual, p, bounds=(lo, hi), x_scale=[dt, 1.0, dt, 1.0])
        if best is None or sol.cost < best.cost:
            best = sol
    tau, gain, L, _ = best.x
    res = best.fun
    return AxisFit(axis=axis, tau=float(tau), gain=float(gain), delay=float(L) if delay else 0.0,
                   r2=float(1.0 - np.sum(res**2) / ss), rmse=float(np.sqrt(np.mean(res**2))),
                   samples=len(u), sample_s=float(dt), command=command, response=response)


# ---------------------------------------------------------------- the log
def _column(df: pd.DataFrame, names: tuple[str, ...]) -> str | None:
    return next((c for c in names if c in df.columns), None)


def log_axes(df: pd.DataFrame) -> dict[str, tuple[str, str]]:
    """The axes a log holds: {axis: (command column, response column)} (module doc's names)."""
    out = {}
    for axis, (cmds, meas) in AXES.items():
        c, m = _column(df, cmds), _column(df, meas)
        if c is not None and m is not None:
            out[axis] = (c, m)
    return out


def prepare_log(df: pd.DataFrame, axes=None) -> tuple[pd.DataFrame, float, dict[str, tuple[str, str]]]:
    """Check a log (module doc) -> (rows used, sampling period Δ, {axis: (command, response)}).
    Every problem is a ParameterError naming the column and the condition."""
    if not isinstance(df, pd.DataFrame):
        raise ParameterError("the log must be a table (pandas DataFrame)")
    if "t" not in df.columns:
        raise ParameterError(f"the log has no time column 't' (columns: {', '.join(map(str, df.columns))})")
    found = log_axes(df)
    wanted = list(AXES) if axes is None else list(axes)
    bad = [a for a in wanted if a not in AXES]
    if bad:
        raise ParameterError(f"axes {bad} are not among {list(AXES)}")
    if axes is None:
        wanted = [a for a in wanted if a in found]
        if not wanted:
            need = "; ".join(f"{a}: {'/'.join(c)} and {'/'.join(m)}" for a, (c, m) in AXES.items())
            raise ParameterError(f"the log has no command/response column pair of any axis (need, per axis, "
                                 f"{need}; columns: {', '.join(map(str, df.columns))})")
    missing = [a for a in wanted if a not in found]
    if missing:
        a = missing[0]
        raise ParameterError(f"axis {a}: the log needs a command column ({' or '.join(AXES[a][0])}) and a "
                             f"response column ({' or '.join(AXES[a][1])})")
    cols = ["t"] + [c for a in wanted for c in found[a]]
    data = df[cols].apply(pd.to_numeric, errors="coerce")
    for c in cols:
        nonnum = df[c].notna() & data[c].isna()
        if nonnum.any():
            raise ParameterError(f"column {c!r} row {int(np.flatnonzero(nonnum.to_numpy())[0])}: "
                                 f"{df[c][nonnum].iloc[0]!r} is not a number")
    cmd_cols = [found[a][0] for a in wanted]
    has_cmd = data[cmd_cols].notna().all(axis=1).to_numpy()
    last = int(np.flatnonzero(has_cmd)[-1]) + 1 if has_cmd.any() else 0
    data = data.iloc[:last]                               # drop trailing rows without a command
    for c in cols:
        bad_rows = np.flatnonzero(~np.isfinite(data[c].to_numpy()))
        if bad_rows.size:
            raise ParameterError(f"column {c!r} is NaN or infinite at row {int(bad_rows[0])} "
                                 f"({bad_rows.size} row(s)); clean the log or cut it")
    if len(data) < MIN_SAMPLES:
        raise ParameterError(f"the log is too short: {len(data)} usable rows; at least {MIN_SAMPLES} are needed")
    t = data["t"].to_numpy()
    steps = np.diff(t)
    if np.any(steps <= 0):
        raise ParameterError(f"column 't' must increase strictly (row {int(np.flatnonzero(steps <= 0)[0]) + 1})")
    dt = float(np.median(steps))
    if np.max(np.abs(steps - dt)) > 0.01 * dt:
        raise ParameterError(f"column 't' is not uniformly sampled: steps from {steps.min():.6g} to "
                             f"{steps.max():.6g} s (resample the log to one period)")
    return data.reset_index(drop=True), dt, {a: found[a] for a in wanted}


def identify(df: pd.DataFrame, axes=None, delay: bool = True, max_delay_s: float = 0.1) -> dict[str, AxisFit]:
    """Fit (I1) to every axis of the log ``df`` that has its columns and whose command changes
    (or to ``axes``, each required to be fittable).  τ, K and L do not depend on the unit of the
    angles (rad or deg); the RMSE is in the log's unit."""
    data, dt, found = prepare_log(df, axes)
    if axes is None:
        moving = {a: cm for a, cm in found.items() if excited(data[cm[0]].to_numpy())}
        if not moving:
            raise ParameterError(f"no command of the log changes ({', '.join(c for c, _ in found.values())}): "
                                 "a log needs command changes (e.g. steps) to identify from")
        found = moving
    out = {}
    for axis, (c, m) in found.items():
        out[axis] = fit_first_order(data[c].to_numpy(), data[m].to_numpy(), dt, delay=delay,
                                    max_delay_s=max_delay_s, axis=axis, command=c, response=m)
    return out


def toml_snippet(fits: dict[str, AxisFit], source: str = "", dead_time: dict[str, AxisFit] | None = None) -> str:
    """The ``[inner_loop]`` table of ``fits`` (keys ``tau_<axis>``, ``gain_<axis>``) to paste into a
    vehicle or scenario file; ``dead_time`` fits (with L) are added as comments."""
    lines = [f"# inner loop identified by thrust-nmpc identify{(' from ' + source) if source else ''}: first-order "
             "response (I1) without dead time", f"[{SNIPPET_TABLE}]"]
    for axis, f in fits.items():
        lines.append(f"tau_{axis} = {f.tau:.4f}    # [s], R² = {f.r2:.4f}, {f.samples} samples every {f.sample_s:g} s")
        lines.append(f"gain_{axis} = {f.gain:.4f}")
    if dead_time:
        lines.append("# fitted with a dead time L (not keys of the table):")
        lines += [f"#   {a}: tau = {f.tau:.4f} s, gain = {f.gain:.4f}, L = {f.delay:.4f} s, R² = {f.r2:.4f}"
                  for a, f in dead_time.items()]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- model-free step numbers
def step_times(t, u, y) -> dict:
    """Times to 63 % and 95 % of a step's commanded change and the final fraction reached.

    The step is the first change of ``u``; the response is measured from y just before it,
    relative to the commanded change (so a gain K < 1 shows as ``final`` < 1 and may never reach
    95 %: NaN).  Returns t63_s, t95_s (first crossings after the step, linear between samples),
    settle5_s (from when on it stays within ±5 % of the commanded change; NaN if it does not by
    the end), final (the fraction at the last sample) and step_t (the step's time)."""
    t, u, y = (np.asarray(v, float) for v in (t, u, y))
    change = np.flatnonzero(np.abs(np.diff(u)) > 1e-12)
    if not change.size:
        raise ParameterError("step_times: the command never changes")
    i = int(change[0]) + 1
    du = u[i] - u[i - 1]
    r = (y[i:] - y[i - 1]) / du
    ts = t[i:] - t[i]

    def first(level):                                   # linear between the samples around the crossing
        hit = np.flatnonzero(r >= level)
        if not hit.size:
            return float("nan")
        j = int(hit[0])
        if j == 0:
            return float(ts[0])
        return float(ts[j - 1] + (level - r[j - 1]) / (r[j] - r[j - 1]) * (ts[j] - ts[j - 1]))
    outside = np.flatnonzero(np.abs(r - 1.0) > 0.05)
    settle = float("nan") if outside.size and outside[-1] == len(r) - 1 else (
        float(ts[outside[-1] + 1]) if outside.size else float(ts[0]))
    return {"t63_s": first(1 - math.exp(-1)), "t95_s": first(0.95), "settle5_s": settle, "final": float(r[-1]),
            "step_t": float(t[i])}
