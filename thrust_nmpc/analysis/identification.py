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

**Second order** (:func:`fit_second_order`): a response that rings or rises late,

    ÿ(t) + 2ζω ẏ(t) + ω² y(t) = ω² K u(t − L),                                          (I3)

sampled exactly as (I2) — the state (y, ẏ) advanced by e^{AΔ} and the two held inputs of a sample
(before and after the fractional dead time ε) by the integrals of e^{As}B (:func:`_second_order_maps`)
— from y(0) = ŷ₀ at rest (ẏ(0) = 0).

**The fit** (:func:`fit_first_order`).  Least squares on (I2): for every whole delay n up to
``max_delay_s`` the equation-error regression of y[k+1] on (y[k], u[k−n], u[k−n−1]) gives a
starting point; from the best few, the output error Σ_k (y[k] − ŷ[k])² of the simulated (I2) is
minimised over (τ, K, L, ŷ[0]) (``scipy.optimize.least_squares``, bounds τ > 0, 0 <= L <=
``max_delay_s``).  ``delay=False`` fixes L = 0: the model of an inner-loop-aware NMPC without dead
time, and what the TOML snippet reports.  The fit reports τ, K, L, R² = 1 − Σ(y − ŷ)²/Σ(y − ȳ)²
of the simulated response and the root-mean-square residual.

**Which order the log supports** (:func:`identify_log`).  Both orders are fitted by their output
error; the second order is chosen when (a) its Bayesian information criterion
BIC = n ln(RSS/n) + p ln n (p = 4 parameters for (I1) with dead time, 5 for (I3)) is lower by more
than 10 — "very strong" evidence on Kass & Raftery's scale — and (b) its residual RMS is at least
10 % smaller: a better fit that matters, not one that only absorbs noise.  The first order is
nested in the second (ζ → ∞ with ω/2ζ → 1/τ), so on a first-order log the two fit alike and the
first order wins by its smaller p.  The reported choice is the order the data support; the snippet
uses it when the package's prediction model (:class:`~thrust_nmpc.model.inner_loop.InnerLoop`)
accepts an ``order`` key, and says so otherwise.

**Refused fits** (:func:`check_fit`).  A fit that cannot describe an inner loop is an error naming
the axis, the values and what to check, never a snippet: a time constant at the fit's bound or
longer than the log (the response does not settle: wrong columns, a drifting signal), a gain that
is not positive or far from 1 (0.25-4: units of command and response differ, or the columns are
swapped), a natural frequency at its bounds.  **Alignment**: a log whose response column holds the
value *after* the row's command acted (one sample late relative to the convention below, as the
package's simulated plant logged before this version) makes the response lead its command; the
fit detects it (the first-order fit of the response shifted back by one row leaves less than a
quarter of the residual and explains > 90 %), shifts the response and says so (``lead_samples``).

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
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.optimize import least_squares
from scipy.signal import lfilter

from .. import checks
from ..errors import ParameterError

AXES = {
    "roll": (("phi_cmd", "phi"), ("phi_meas", "phi_true")),
    "pitch": (("theta_cmd", "theta"), ("theta_meas", "theta_true")),
    "thrust": (("T_cmd", "T"), ("T_meas", "T_true")),
}
MIN_SAMPLES = 10
#: a fit that explains less of its axis is not written (``thrust-nmpc identify --min-r2``)
MIN_R2 = 0.9
SNIPPET_TABLE = "inner_loop"
#: order choice (module doc): BIC lower by more than this, and residual RMS smaller by this factor
BIC_MARGIN, RMS_GAIN = 10.0, 0.9
#: plausible gains of an inner loop (module doc: refused fits)
GAIN_RANGE = (0.25, 4.0)
TAU_MAX = 1e3


@dataclass(frozen=True)
class AxisFit:
    """A fit of one axis: first order (I1) or second order (I3).

    Attributes
    ----------
    axis : str
        ``"roll"``, ``"pitch"`` or ``"thrust"``.
    tau : float
        Time constant τ [s] of (I1) (NaN for order 2).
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
    order : int
        1 (I1) or 2 (I3).
    zeta, omega : float
        Damping ratio and natural frequency [rad/s] of (I3) (NaN for order 1).
    bic : float
        n ln(RSS/n) + p ln n of the fit (p its number of parameters).
    lead_samples : int
        1 when the log's response led its command by a sample and was shifted back (module doc).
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
    order: int = 1
    zeta: float = float("nan")
    omega: float = float("nan")
    bic: float = float("nan")
    lead_samples: int = 0

    @property
    def t63(self) -> float:
        """The model's time to 63 % of a step [s], dead time included."""
        if self.order == 1:
            return self.delay + self.tau
        from ..simulation.plant import second_order_t63
        return self.delay + second_order_t63(self.zeta, self.omega)

    def describe(self) -> str:
        core = (f"tau = {self.tau:.4f} s" if self.order == 1 else
                f"omega = {self.omega:.2f} rad/s, zeta = {self.zeta:.3f}")
        return f"{core}, gain = {self.gain:.4f}, L = {self.delay:.4f} s, R² = {self.r2:.4f}, 63 % at {self.t63:.3f} s"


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


def _expm2(A: np.ndarray, h: float) -> np.ndarray:
    """e^{Ah} of a real 2 × 2 matrix in closed form: e^{sh} (c(qh) I + S(qh) (A − sI)) with
    s = tr A / 2, q² = s² − det A, (c, S) = (cosh, sinh/q), (cos, sin/q) or their limits."""
    s = 0.5 * (A[0, 0] + A[1, 1])
    q2 = s * s - (A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0])
    x = q2 * h * h
    if abs(x) < 1e-8:                               # series: cosh(qh) = 1 + x/2, sinh(qh)/q = h(1 + x/6)
        c, S = 1.0 + 0.5 * x, h * (1.0 + x / 6.0)
    elif q2 > 0:
        q = math.sqrt(q2)
        c, S = math.cosh(q * h), math.sinh(q * h) / q
    else:
        q = math.sqrt(-q2)
        c, S = math.cos(q * h), math.sin(q * h) / q
    return math.exp(s * h) * (c * np.eye(2) + S * (A - s * np.eye(2)))


def _second_order_maps(zeta: float, omega: float, gain: float, delay: float, dt: float):
    """(n, Φ, Γ₀, Γ₁) of (I3) sampled every dt with L = n dt + ε: z[k+1] = Φ z[k] + Γ₀ u[k−n] +
    Γ₁ u[k−n−1], z = (y, ẏ); the held-input integrals ∫_0^h e^{As} ds B = A⁻¹(e^{Ah} − I)B."""
    n = int(math.floor(delay / dt + 1e-12))
    eps = delay - n * dt
    w2 = omega * omega
    A = np.array([[0.0, 1.0], [-w2, -2.0 * zeta * omega]])
    B = np.array([0.0, w2 * gain])
    A_inv = np.array([[-2.0 * zeta / omega, -1.0 / w2], [1.0, 0.0]])

    def zoh(h):                                   # (e^{Ah}, ∫_0^h e^{As} ds B)
        E = _expm2(A, h)
        return E, A_inv @ ((E - np.eye(2)) @ B)
    Phi, _ = zoh(dt)
    Ea, Ga = zoh(dt - eps)                        # the input of k−n over the last dt − ε
    _, Gb = zoh(eps)                              # the input of k−n−1 over the first ε
    return n, Phi, Ga, Ea @ Gb


def simulate_second_order(u, y0: float, zeta: float, omega: float, gain: float, delay: float, dt: float) -> np.ndarray:
    """ŷ[0..len(u)-1] of (I3) from (ŷ, ŷ') = (y0, 0) under the held commands ``u`` (u before the
    first sample = u[0])."""
    u = np.asarray(u, float)
    n, Phi, G0, G1 = _second_order_maps(zeta, omega, gain, delay, dt)
    m = len(u)
    padded = np.r_[np.full(n + 1, u[0]), u]          # padded[j + n + 1] = u[j]
    # y[k] = C z[k]: the transfer functions of the two input paths share the denominator of Φ
    den = np.array([1.0, -np.trace(Phi), np.linalg.det(Phi)])
    adj = np.array([[Phi[1, 1], -Phi[0, 1]], [-Phi[1, 0], Phi[0, 0]]])      # adj(zI − Φ) = zI − adj(Φ)
    # C (zI − Φ)^{-1} G = (C G z − C adj(Φ) G) / det(zI − Φ)
    num0 = np.array([0.0, G0[0], -(adj @ G0)[0]])
    num1 = np.array([0.0, G1[0], -(adj @ G1)[0]])
    forced = lfilter(num0, den, padded[1:m + 1]) + lfilter(num1, den, padded[:m])   # u[k−n], u[k−n−1]
    # the free response from (y0, 0) obeys the same recursion: y[0] = y0, y[1] = (Φ z0)[0]
    x = np.zeros(m)
    x[0] = y0
    if m > 1:
        x[1] = Phi[0, 0] * y0 - np.trace(Phi) * y0     # y[1] − tr Φ · y[0] (den = [1, −tr Φ, det Φ])
    return lfilter([1.0], den, x) + forced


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


def _check_inputs(u, y, dt, max_delay_s, axis, command, response):
    u, y = np.asarray(u, float), np.asarray(y, float)
    if u.shape != y.shape or u.ndim != 1:
        raise ParameterError(f"{axis or 'fit'}: command and response must be 1-D arrays of one length")
    if len(u) < MIN_SAMPLES:
        raise ParameterError(f"{axis or 'fit'}: {len(u)} samples; at least {MIN_SAMPLES} are needed")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise ParameterError(f"{axis or 'fit'}: the command and response must be finite")
    checks.number("dt", dt, low=0.0, low_open=True)
    checks.number("max_delay_s", max_delay_s, low=0.0)
    label = f"{axis} ({command})" if axis else "the command"
    if not excited(u):
        raise ParameterError(f"{label} never changes: a log needs command changes (e.g. steps) to identify from")
    ss = float(np.sum((y - y.mean()) ** 2))
    if ss <= 0.0:
        raise ParameterError(f"{axis or 'the response'} ({response}) never changes: nothing to fit")
    return u, y, ss


def _bic(res: np.ndarray, p: int) -> float:
    n = len(res)
    rss = max(float(np.sum(res**2)), 1e-300 * n)
    return float(n * math.log(rss / n) + p * math.log(n))


def fit_first_order(u, y, dt: float, delay: bool = True, max_delay_s: float = 0.1, axis: str = "",
                    command: str = "", response: str = "") -> AxisFit:
    """Fit (I1) to the commands ``u`` and responses ``y`` sampled every ``dt`` (module doc)."""
    u, y, ss = _check_inputs(u, y, dt, max_delay_s, axis, command, response)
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
    hi = np.array([TAU_MAX, np.inf, max(max_delay_s, 1e-15), np.inf])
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
                   samples=len(u), sample_s=float(dt), command=command, response=response, order=1,
                   bic=_bic(res, 4 if delay else 3))


def fit_second_order(u, y, dt: float, delay: bool = True, max_delay_s: float = 0.1, axis: str = "",
                     command: str = "", response: str = "", start: AxisFit | None = None) -> AxisFit:
    """Fit (I3) to the commands ``u`` and responses ``y`` sampled every ``dt`` by output error over
    (ω, ζ, K, L, ŷ₀), from starts that match the 63 % time of the first-order fit ``start``
    (computed when not given) for several ζ (module doc)."""
    from ..simulation.plant import second_order_omega
    u, y, ss = _check_inputs(u, y, dt, max_delay_s, axis, command, response)
    max_delay_s = max_delay_s if delay else 0.0
    if start is None:
        start = fit_first_order(u, y, dt, delay=delay, max_delay_s=max_delay_s)
    w_lo, w_hi = 0.05 / (len(u) * dt), 20.0 / dt
    lo = np.array([w_lo, 0.05, -np.inf, 0.0, -np.inf])
    hi = np.array([w_hi, 10.0, np.inf, max(max_delay_s, 1e-15), np.inf])

    def residual(p):
        return simulate_second_order(u, p[4], p[1], p[0], p[2], p[3], dt) - y

    tau0 = min(max(start.tau, dt * 0.05), 50.0 * len(u) * dt)
    candidates = []                               # starts matching the first-order 63 % time, best two refined
    for zeta in (0.3, 0.5, 0.7, 1.0, 1.5, 3.0):
        for L0 in sorted({0.0, min(start.delay, max_delay_s)}):
            t63 = max(tau0 + start.delay - L0, 0.05 * dt)
            p = np.clip([second_order_omega(zeta, t63), zeta, start.gain, L0, y[0]], lo, hi)
            candidates.append((float(np.sum(residual(p) ** 2)), p))
    candidates.sort(key=lambda c: c[0])
    best = None
    for _, p in candidates[:2]:
        sol = least_squares(residual, p, bounds=(lo, hi), x_scale=[1.0 / dt, 0.5, 1.0, dt, 1.0])
        if best is None or sol.cost < best.cost:
            best = sol
    w, zeta, gain, L, _ = best.x
    res = best.fun
    return AxisFit(axis=axis, tau=float("nan"), gain=float(gain), delay=float(L) if delay else 0.0,
                   r2=float(1.0 - np.sum(res**2) / ss), rmse=float(np.sqrt(np.mean(res**2))), samples=len(u),
                   sample_s=float(dt), command=command, response=response, order=2, zeta=float(zeta),
                   omega=float(w), bic=_bic(res, 5 if delay else 4))


def check_fit(f: AxisFit, duration_s: float) -> None:
    """Refuse a fit that cannot describe an inner loop (module doc) with a ParameterError naming
    the axis, the value and what to check."""
    where = f"axis {f.axis} ({f.command} -> {f.response})"
    if f.order == 1 and (f.tau >= 0.5 * TAU_MAX or f.tau > 10.0 * duration_s):
        raise ParameterError(f"{where}: the fitted time constant {f.tau:.4g} s is longer than the log "
                             f"({duration_s:.3g} s) can tell: the response does not settle (a drifting signal, "
                             "the wrong columns, or a response that is not the command's); refusing the fit")
    if f.order == 2 and (f.omega * duration_s < 0.2 or f.omega * f.sample_s > 19.0):
        raise ParameterError(f"{where}: the fitted natural frequency {f.omega:.4g} rad/s is at the edge of what "
                             f"{f.samples} samples every {f.sample_s:g} s can tell; refusing the fit")
    if not (GAIN_RANGE[0] <= f.gain <= GAIN_RANGE[1]):
        raise ParameterError(f"{where}: the fitted gain {f.gain:.4g} is {'not positive' if f.gain <= 0 else 'far from 1'}"
                             f" (an inner loop's is near 1; allowed {GAIN_RANGE[0]:g}-{GAIN_RANGE[1]:g}): check that "
                             "command and response have the same unit (rad, deg, m/s²) and are not swapped; "
                             "refusing the fit")


def lead_samples(u, y, dt: float) -> int:
    """1 when the response leads its command by one sample (module doc), else 0."""
    u, y = np.asarray(u, float), np.asarray(y, float)
    if len(u) < MIN_SAMPLES + 1 or not excited(u[1:]):
        return 0
    try:
        a = fit_first_order(u, y, dt, delay=False)
        b = fit_first_order(u[1:], y[:-1], dt, delay=False)
    except ParameterError:
        return 0
    ra, rb = a.rmse ** 2 * a.samples, b.rmse ** 2 * b.samples
    return int(rb < 0.25 * ra and b.r2 > 0.9)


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
    if not len(df):
        raise ParameterError("the log has a header but no rows")
    cols = ["t"] + [c for a in wanted for c in found[a]]
    data = df[cols].apply(pd.to_numeric, errors="coerce").astype(float)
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
            raise ParameterError(f"column {c!r} is blank, NaN or infinite at row {int(bad_rows[0])} "
                                 f"(CSV line {int(bad_rows[0]) + 2}; {bad_rows.size} row(s)); clean the log or cut it")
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


def _moving(data, found, axes):
    if axes is not None:
        return found
    moving = {a: cm for a, cm in found.items() if excited(data[cm[0]].to_numpy())}
    if not moving:
        raise ParameterError(f"no command of the log changes ({', '.join(c for c, _ in found.values())}): "
                             "a log needs command changes (e.g. steps) to identify from")
    return moving


def identify(df: pd.DataFrame, axes=None, delay: bool = True, max_delay_s: float = 0.1) -> dict[str, AxisFit]:
    """Fit (I1) to every axis of the log ``df`` that has its columns and whose command changes
    (or to ``axes``, each required to be fittable), after the alignment check; implausible fits
    are refused (:func:`check_fit`).  τ, K and L do not depend on the unit of the angles (rad or
    deg); the RMSE is in the log's unit."""
    return {a: r.first_delay if delay else r.first for a, r in identify_log(df, axes, max_delay_s).axes.items()}


# ---------------------------------------------------------------- every fit of a log, and the order
@dataclass(frozen=True)
class AxisReport:
    """The fits of one axis: first order without and with dead time, second order with dead time
    (and without: ``second``), and the order the log supports (module doc)."""

    first: AxisFit
    first_delay: AxisFit
    second: AxisFit
    second_delay: AxisFit
    order: int
    reason: str

    def chosen(self, delay: bool) -> AxisFit:
        """The fit of the supported order, with or without dead time."""
        if self.order == 2:
            return self.second_delay if delay else self.second
        return self.first_delay if delay else self.first


def choose_order(first: AxisFit, second: AxisFit) -> tuple[int, str]:
    """Order 2 when its BIC is lower by more than :data:`BIC_MARGIN` and its RMS residual smaller
    by :data:`RMS_GAIN` (module doc); with the reason in words."""
    d = first.bic - second.bic
    better = second.rmse <= RMS_GAIN * first.rmse
    if d > BIC_MARGIN and better:
        return 2, f"order 2: BIC lower by {d:.1f} (> {BIC_MARGIN:g}), RMS residual {second.rmse / first.rmse:.0%} of order 1's"
    why = (f"order 2's BIC is {'higher' if d < 0 else 'lower'} by {abs(d):.1f} (needs lower by > {BIC_MARGIN:g})"
           if d <= BIC_MARGIN else
           f"order 2's RMS residual is {second.rmse / first.rmse:.0%} of order 1's (needs <= {RMS_GAIN:.0%})")
    return 1, f"order 1: {why}"


@dataclass(frozen=True)
class IdentificationReport:
    """Every fit of a log (:func:`identify_log`): per axis an :class:`AxisReport`, the log's
    period and length, the notes (alignment, refused axes) and the axes refused."""

    axes: dict
    sample_s: float
    samples: int
    notes: tuple = ()
    refused: tuple = ()

    def summary(self) -> dict:
        """Flat values (the flight matrix's columns): per axis the order, the chosen fit's 63 % time,
        and the first-order τ and gain without dead time."""
        out = {}
        for a, r in self.axes.items():
            out[f"{a}_order"] = r.order
            out[f"{a}_tau"] = r.first.tau
            out[f"{a}_gain"] = r.first.gain
            out[f"{a}_t63"] = r.chosen(True).t63
            out[f"{a}_r2"] = r.first.r2
        return out

    def written(self, accepted: set | None = None, min_r2: float = MIN_R2) -> tuple[dict, list[str]]:
        """The fit written per axis, and the notes: the supported order where the prediction model
        accepts it (``accepted``: its ``[inner_loop]`` keys; default the package's
        :class:`~thrust_nmpc.model.inner_loop.InnerLoop`), dead times where it accepts them; an
        axis whose fit explains less than ``min_r2`` is left out (the vehicle file keeps its value),
        and a roll or pitch left out (or not in the log) takes the other's fit (a symmetric vehicle)."""
        if accepted is None:
            from ..model.inner_loop import InnerLoop
            accepted = {f.name for f in fields(InnerLoop)}
        with_delay = "delay_attitude" in accepted
        notes = []
        att = [self.axes[a] for a in ("roll", "pitch") if a in self.axes]
        order2 = bool(att) and all(r.order == 2 for r in att) and "order" in accepted
        if att and any(r.order == 2 for r in att) and not order2:
            notes.append("the log supports a second-order attitude response, but "
                         + ("not on both axes" if "order" in accepted else
                            "the prediction model is first order (its [inner_loop] has no 'order' key)")
                         + ": the first-order fit is written")
        used = {}
        for a, r in self.axes.items():
            if order2 and a != "thrust":
                f = r.second_delay if with_delay else r.second
            else:
                f = r.first_delay if with_delay else r.first
            if not (math.isfinite(f.r2) and f.r2 >= min_r2):
                notes.append(f"axis {a}: the fit explains R² = {f.r2:.3f} < {min_r2:g} of the log (too little "
                             "excitation, or a response the model does not describe): not written")
                continue
            used[a] = f
        for a, b in (("roll", "pitch"), ("pitch", "roll")):
            if a in used and b not in used:
                from dataclasses import replace
                used[b] = replace(used[a], axis=b)
                notes.append(f"axis {b}: {'not in the log' if b not in self.axes else 'left out'}; {a}'s fit "
                             f"written for {b} (a symmetric vehicle)")
        return {a: used[a] for a in AXES if a in used}, notes

    def inner_loop(self, accepted: set | None = None, min_r2: float = MIN_R2) -> tuple[dict, list[str]]:
        """The ``[inner_loop]`` values to write (keys of the vehicle files) and the notes (:meth:`written`)."""
        used, notes = self.written(accepted, min_r2)
        values = {}
        if any(f.order == 2 for f in used.values()):
            values["order"] = 2
        att_delays = []
        for a, f in used.items():
            if f.order == 2:
                values[f"omega_{a}"], values[f"zeta_{a}"] = round(f.omega, 3), round(f.zeta, 4)
            else:
                values[f"tau_{a}"] = round(f.tau, 4)
            values[f"gain_{a}"] = round(f.gain, 4)
        if accepted is None:
            from ..model.inner_loop import InnerLoop
            accepted = {f.name for f in fields(InnerLoop)}
        if "delay_attitude" in accepted:
            for a, f in used.items():
                if a == "thrust":
                    values["delay_thrust"] = round(f.delay, 4)
                else:
                    att_delays.append(f.delay)
            if att_delays:                              # one dead time for roll and pitch: their mean
                values["delay_attitude"] = round(float(np.mean(att_delays)), 4)
        return values, notes

    def snippet(self, source: str = "", accepted: set | None = None, min_r2: float = MIN_R2) -> str:
        """The ``[inner_loop]`` table to paste into a vehicle file (with the fits as comments)."""
        values, notes = self.inner_loop(accepted, min_r2)
        lines = [f"# inner loop identified by thrust-nmpc identify{(' from ' + source) if source else ''} "
                 f"({self.samples} samples every {self.sample_s:g} s)"]
        lines += [f"# note: {n}" for n in (*self.notes, *notes)]
        lines.append(f"[{SNIPPET_TABLE}]")
        for k, v in values.items():
            lines.append(f"{k} = {v}")
        lines.append("# the fits (order the log supports, and why):")
        for a, r in self.axes.items():
            lines.append(f"#   {a}: {r.reason}")
            for label, f in (("order 1", r.first), ("order 1 + dead time", r.first_delay),
                             ("order 2 + dead time", r.second_delay)):
                lines.append(f"#     {label}: {f.describe()}")
        return "\n".join(lines) + "\n"


def identify_log(df: pd.DataFrame, axes=None, max_delay_s: float = 0.1, order: str = "auto") -> IdentificationReport:
    """Every fit of the log ``df`` (module doc): per axis the first-order fits without and with
    dead time, the second-order fits, the order the log supports (``order="auto"``; ``"1"`` or
    ``"2"`` impose it), after the alignment check.  An implausible fit (:func:`check_fit`) refuses
    its axis: with ``axes`` given, the log (a ParameterError); else the axis is left out with a
    note (``refused``), and the log only when no axis is left."""
    checks.choice("order", str(order), ("auto", "1", "2"))
    checks.number("max_delay_s", max_delay_s, low=0.0)
    data, dt, found = prepare_log(df, axes)
    found = _moving(data, found, axes)
    duration = dt * len(data)
    out, notes, refused = {}, [], []
    for axis, (c, m) in found.items():
        u, y = data[c].to_numpy(), data[m].to_numpy()
        lead = lead_samples(u, y, dt)
        if lead:
            notes.append(f"axis {axis}: the response column {m!r} leads its command {c!r} by one sample (row k "
                         "holds the response at t_(k+1), after row k's command acted); it was shifted back one row")
            u, y = u[1:], y[:-1]
        kw = dict(axis=axis, command=c, response=m)
        f1 = replace_lead(fit_first_order(u, y, dt, delay=False, **kw), lead)
        f1d = replace_lead(fit_first_order(u, y, dt, delay=True, max_delay_s=max_delay_s, **kw), lead)
        f2 = replace_lead(fit_second_order(u, y, dt, delay=False, start=f1, **kw), lead)
        f2d = replace_lead(fit_second_order(u, y, dt, delay=True, max_delay_s=max_delay_s, start=f1d, **kw), lead)
        try:
            for f in (f1, f1d):
                check_fit(f, duration)
        except ParameterError as exc:
            if axes is not None:                 # an axis the user asked for: the log is refused
                raise
            refused.append(axis)
            notes.append(f"not identified: {exc}")
            continue
        if order == "auto":
            chosen, reason = choose_order(f1d, f2d)
        else:
            chosen, reason = int(order), f"order {order}: imposed (--order)"
        if chosen == 2:
            try:
                check_fit(f2d, duration)
                check_fit(f2, duration)
            except ParameterError as exc:
                if order == "2":
                    raise
                chosen, reason = 1, f"order 1: the second-order fit is refused ({exc})"
        out[axis] = AxisReport(f1, f1d, f2, f2d, chosen, reason)
    if not out:
        raise ParameterError("no axis of the log can be identified: " + "; ".join(n for n in notes if n.startswith("not ")))
    return IdentificationReport(out, dt, len(data), tuple(notes), tuple(refused))


def replace_lead(f: AxisFit, lead: int) -> AxisFit:
    """``f`` marked as fitted on a response shifted back by ``lead`` rows."""
    from dataclasses import replace
    return replace(f, lead_samples=int(lead))


# ---------------------------------------------------------------- identify, then fly: the files
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return '"' + str(v).replace("\\", "\\\\").replace('"', '\\"') + '"'


def _first_step_solves(scenario) -> bool:
    """Whether the controller of ``scenario`` solves its first step from the scenario's x0."""
    from ..errors import SolveError
    from ..nmpc.controller import Controller
    ctrl = Controller(scenario.design, scenario.settings.replace(on_failure="raise"),
                      state_constraints=scenario.state_constraints)
    try:
        ctrl.make_step(scenario.x0, scenario.psi)
        return True
    except SolveError:
        return False


def _horizon(path: Path, text, max_factor: int = 3) -> tuple[int | None, str]:
    """The horizon to write for the identified design of the scenario file ``path``: u-NMPC at
    least the certified N_min of the identified model; NMPC-t the shortest N from the file's on
    whose first step from x0 solves (the file's rule: "the shortest horizon feasible from x0 with
    the lags and the delay"), at most ``max_factor`` times the file's; ``text(extra_lines)`` is the
    file's text with lines added to its ``[design]`` table.  (None, "") keeps the file's."""
    from ..io.scenario_files import load_scenario
    sc = load_scenario(path)[0]
    N = sc.design.spec.N
    if sc.design.spec.scheme == "u-nmpc":
        n_min = getattr(sc.design, "N_min", None)
        if n_min is not None and n_min > N:
            return int(n_min), f"N = {n_min}: the certified N_min of the identified model (the file's N = {N} is shorter)"
        return None, ""
    if _first_step_solves(sc):
        return None, ""
    for n in range(N + 1, max_factor * N + 1):
        path.write_text(text([f"N = {n}"]))
        if _first_step_solves(load_scenario(path)[0]):
            return n, (f"N = {n}: the shortest horizon from the file's N = {N} on whose first step from x0 solves "
                       "with the identified model")
    raise ParameterError(f"{path.name}: the identified design's first step from x0 does not solve for N = {N} ... "
                         f"{max_factor * N}; the identified inner loop may be too slow for this design")


#: the bias level (``estimator.disturbance_std``, per sample) of the identified files: the nominal
#: files keep the bias slow (0.02) so that an inner loop they do not know does not ring through the
#: integral action (docs/flight-robustness.md §8); with the loop identified that guard is not needed
#: and a constant disturbance is followed in about 0.5 s instead of 1 s (§7 has the measured trade)
IDENTIFIED_DISTURBANCE_STD = 0.04


def _estimator_lines(table: dict, level: float | None) -> tuple[list[str], str]:
    """The ``[settings]`` lines of an identified file, from the scenario's resolved ``table``: its
    ``estimator`` with ``disturbance_std`` raised to ``level`` (kept when the file's is at least
    that, when ``level`` is None, or when the design carries no bias: ``offset_free = false``), and
    the note that says so ("" when nothing is written).  The whole table is written (a ``base``
    file's tables merge key by key, so ``estimator`` replaces the file's)."""
    if level is None or not table.get("design", {}).get("offset_free", True):
        return [], ""
    from ..nmpc.estimator import estimator_settings
    given = dict(table.get("settings", {}).get("estimator") or {})
    current = estimator_settings(given)["disturbance_std"]
    if current >= level:
        return [], ""
    new = {**given, "disturbance_std": level}
    table = "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in new.items()) + " }"
    why = (f"estimator.disturbance_std = {level:g} (the file's {current:g}): with the inner loop identified the "
           "bias may follow a constant disturbance faster (docs/flight-robustness.md §7-8)")
    return ["[settings]", f"# {why}", f"estimator = {table}"], why


#: the factors of the file's κ that :func:`_kappa` tries, in order (NMPC-t's P = κ P_lqr)
KAPPA_FACTORS = (2, 4, 8)


def _kappa(path: Path, text, design: dict) -> tuple[float | None, str]:
    """The terminal-cost factor to write for the identified design of the scenario file ``path``
    (``text(extra_lines)`` its text with lines added to ``[design]``, ``design`` its resolved
    ``[design]`` table): (None, "") when the file certifies as it is; for NMPC-t whose certificate
    fails with the file's κ (a slower identified loop leaves the linear decrease margin μ of
    P = κ P_lqr at or below 0, ``docs/flight-certificates.md``), the first of κ · 2, 4, 8
    (:data:`KAPPA_FACTORS`) that certifies.  The first CertificateError is raised again when none
    does, or for u-NMPC (no terminal cost: its κ sets the certified horizon, not P)."""
    from ..errors import CertificateError
    from ..io.scenario_files import load_scenario
    try:
        load_scenario(path)
        return None, ""
    except CertificateError as exc:
        kappa = design.get("kappa")
        if design.get("scheme") != "nmpc-t" or not isinstance(kappa, (int, float)):
            raise
        first = exc
    for factor in KAPPA_FACTORS:
        k = float(kappa) * factor
        path.write_text(text([f"kappa = {_toml_value(k)}"]))
        try:
            load_scenario(path)
        except CertificateError:
            continue
        return k, (f"kappa = {k:g}: the file's κ = {float(kappa):g} is not certified with the identified model "
                   f"({first}); the first of {', '.join(f'{f}κ' for f in KAPPA_FACTORS)} that is")
    raise first


def _rate_state_weights(Q, values: dict, report: "IdentificationReport") -> list[str]:
    """The design's ``Q`` extended to a second-order model's roll/pitch rate states (the layout of
    :class:`~thrust_nmpc.model.inner_loop.Layout`: p, v, φ, θ, [T], φ̇, θ̇), as TOML lines; [] when
    the model stays first order or Q is a scalar.  Each rate weighs w_angle · t63² (t63 the
    identified 63 % time): a rate of one angle per t63 costs as much as that angle — a default
    the user may change in the written file."""
    if values.get("order", 1) != 2 or Q is None or isinstance(Q, (int, float)):
        return []
    q = np.asarray(Q, float)
    att = [r for a, r in report.axes.items() if a in ("roll", "pitch")]
    t63 = float(np.mean([r.chosen(True).t63 for r in att])) if att else 0.1
    n = q.shape[0]
    if q.ndim == 1 and n in (8, 9):
        w = [round(float(q[6]) * t63 ** 2, 6), round(float(q[7]) * t63 ** 2, 6)]
        return [f"# the rate states of the second-order model weigh w_angle · t63² (t63 = {t63:.3f} s)",
                f"Q = {_toml_value(q.tolist() + w)}"]
    if q.ndim == 2 and q.shape in ((8, 8), (9, 9)):
        full = np.zeros((n + 2, n + 2))
        full[:n, :n] = q
        full[n, n], full[n + 1, n + 1] = q[6, 6] * t63 ** 2, q[7, 7] * t63 ** 2
        return [f"# the rate states of the second-order model weigh w_angle · t63² (t63 = {t63:.3f} s)",
                f"Q = {[[round(float(v), 9) for v in row] for row in full]}"]
    return []


def write_identified(report: IdentificationReport, folder, scenarios=("experiment-nmpc-t", "experiment-u-nmpc"),
                     vehicle=None, source: str = "", accepted: set | None = None, min_r2: float = MIN_R2,
                     adapt_horizon: bool = True,
                     disturbance_std: float | None = IDENTIFIED_DISTURBANCE_STD) -> dict:
    """:func:`_write_identified`; when the designs cannot be certified with the model the log supports
    (a CertificateError, at every κ that :func:`_kappa` tries: the files' tuning was made for a
    first-order loop without dead time), a simpler fit is written instead, in this order: the
    first-order fit for a second-order model, then the fit without dead time (its τ takes the dead
    time in) — each with a note that says why and what to re-tune.  When none can be certified:
    a ParameterError that gives the first certificate's failure.  ``disturbance_std``: the bias
    level written into the files' estimator where theirs is lower (:data:`IDENTIFIED_DISTURBANCE_STD`;
    None keeps the files')."""
    from ..errors import CertificateError
    if disturbance_std is not None:
        disturbance_std = checks.number("disturbance_std", disturbance_std, low=0.0, low_open=True)
    if accepted is None:
        from ..model.inner_loop import InnerLoop
        accepted = {f.name for f in fields(InnerLoop)}
    values = report.inner_loop(accepted, min_r2)[0]
    simpler = []                                      # (keys left out, what they model, what is written)
    if "order" in accepted and values.get("order", 1) == 2:
        simpler.append(({"order"}, "the second-order model the log supports", "the first-order fit is written; "
                         "re-tune the design to fly the second-order model"))
    if accepted & {"delay_attitude", "delay_thrust"}:
        simpler.append(({"delay_attitude", "delay_thrust"}, "the fitted dead times",
                        "the fit without dead time is written (its time constant takes the dead time in)"))
    try:
        return _write_identified(report, folder, scenarios, vehicle, source, accepted, min_r2, adapt_horizon,
                                 disturbance_std=disturbance_std)
    except CertificateError as exc:
        first = exc
    notes: tuple[str, ...] = ()
    for keys, what, written in simpler:
        reduced = accepted - keys
        if report.inner_loop(reduced, min_r2)[0] == report.inner_loop(accepted, min_r2)[0]:
            continue                                  # nothing of that kind was fitted: the same file again
        accepted = reduced
        notes = (*notes, f"the designs cannot be certified with {what} ({first}): {written}")
        try:
            return _write_identified(report, folder, scenarios, vehicle, source, accepted, min_r2,
                                     adapt_horizon, extra_notes=notes, disturbance_std=disturbance_std)
        except CertificateError:
            continue
    raise ParameterError(f"the identified design cannot be certified as the file is tuned: {first}") from None


def _write_identified(report: IdentificationReport, folder, scenarios, vehicle, source, accepted, min_r2,
                      adapt_horizon, extra_notes=(), disturbance_std: float | None = None) -> dict:
    """Write the files to fly with the identified inner loop into ``folder``: ``vehicle.toml`` (the
    scenarios' vehicle file, or ``vehicle``, as its ``base``, with the identified ``[inner_loop]``:
    :meth:`IdentificationReport.inner_loop`) and one scenario file per ``scenarios`` entry
    (``<name>.toml``: the scenario as its ``base``, its design's vehicle replaced, the design's own
    ``[inner_loop]`` overrides replaced too when it has some).  With ``adapt_horizon`` the horizon
    follows the file's own rule for the identified model (:func:`_horizon`: u-NMPC its certified
    N_min when longer, NMPC-t the shortest N whose first step from x0 solves); an NMPC-t design
    whose certificate fails with the file's κ for the identified loop gets the first larger κ that
    certifies (:func:`_kappa`), with a comment in the file; the estimator's bias level is raised to
    ``disturbance_std`` (:func:`_estimator_lines`).  Dead times are
    written only when every design has a ``rate_weight`` (a dead time makes the previous set-point
    a state of the prediction model, which the certificate weighs through the rate cost).  Every
    file is loaded back (certified).  Returns ``{"vehicle": path, "scenarios": [paths], "inner_loop":
    values, "horizons": {...}, "kappas": {...}, "notes": [...]}``."""
    from ..io.designs import load_vehicle
    from ..io.resources import locate
    from ..io.scenario_files import load_scenario, scenario_path
    from ..io.toml_files import read_toml
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = [Path(scenario_path(s)).resolve() for s in scenarios]
    tables = [read_toml(p) for p in paths]
    if accepted is None:
        from ..model.inner_loop import InnerLoop
        accepted = {f.name for f in fields(InnerLoop)}
    pre = []
    if "delay_attitude" in accepted and not all("rate_weight" in t.get("design", {}) for t in tables):
        # a dead time makes the previous set-point a state of the model, which its certificate weighs
        # through the design's rate cost: without one, the fits without dead time are written
        accepted = accepted - {"delay_attitude", "delay_thrust"}
        pre.append("the designs have no rate_weight, so their model cannot carry a dead time: the fits without "
                   "dead time are written")
    values, notes = report.inner_loop(accepted, min_r2)
    if extra_notes:                                   # the order was left out on purpose: say why once
        notes = [n for n in notes if "prediction model is first order" not in n]
    notes = [*extra_notes, *pre, *notes]
    if not values:
        raise ParameterError("no axis of the log is fitted well enough to write (R² >= "
                             f"{min_r2:g}): nothing to fly with")
    if vehicle is None:
        bases = {str(t.get("design", {}).get("vehicle")) for t in tables}
        if len(bases) != 1 or "None" in bases:
            raise ParameterError(f"scenarios {list(scenarios)} do not share one vehicle file ({sorted(bases)}): "
                                 "give the vehicle to start from")
        base_vehicle = Path(bases.pop())
    else:
        base_vehicle = Path(locate(vehicle, "models", "vehicle file")).resolve()
    dt = load_vehicle(base_vehicle).dt
    for key in ("delay_attitude", "delay_thrust"):   # the model's dead times are shorter than a sample
        if values.get(key, 0.0) >= dt:
            notes.append(f"{key}: the fitted dead time {values[key]:g} s is a whole sample or more (Δt = {dt:g} s); "
                         f"written as {0.999 * dt:.4g} s (a longer one belongs in delay_steps)")
            values[key] = round(0.999 * dt, 4)
    body = [f"# written by thrust-nmpc identify{(' from ' + source) if source else ''}: {base_vehicle.name} with the "
            "identified inner loop", *[f"# note: {n}" for n in (*report.notes, *notes)],
            f"base = {_toml_value(str(base_vehicle))}", f"[{SNIPPET_TABLE}]"]
    body += [f"{k} = {_toml_value(v)}" for k, v in values.items()]
    vpath = folder / "vehicle.toml"
    vpath.write_text("\n".join(body) + "\n")
    load_vehicle(vpath)
    written, horizons, kappas = [], {}, {}
    for p, t in zip(paths, tables):
        lines = [f"# written by thrust-nmpc identify{(' from ' + source) if source else ''}: {p.name} flown with the "
                 f"identified inner loop of {vpath.name}", f"base = {_toml_value(str(p))}",
                 f"name = {_toml_value(str(t.get('name', p.stem)) + ' (identified)')}"]
        design = [f"vehicle = {_toml_value(str(vpath.resolve()))}"]
        design += _rate_state_weights(t.get("design", {}).get("Q"), values, report)
        own = [f"[design.{SNIPPET_TABLE}]", *[f"{k} = {_toml_value(v)}" for k, v in values.items()]] \
            if isinstance(t.get("design", {}).get("inner_loop"), dict) else []
        out = folder / f"{p.stem}.toml"

        settings, why_s = _estimator_lines(t, disturbance_std)
        if why_s:
            notes.append(f"{out.name}: {why_s}")
        chosen: list[str] = []                        # [design] lines decided below (κ), kept by every text

        def text(extra=(), settings=settings, chosen=chosen):
            return "\n".join([*lines, *settings, "[design]", *design, *chosen, *extra, *own]) + "\n"
        out.write_text(text())
        k, why_k = _kappa(out, text, t.get("design", {}))
        if k is not None:
            chosen += [f"# {why_k}", f"kappa = {_toml_value(k)}"]
            kappas[str(out)] = k
            notes.append(f"{out.name}: {why_k}")
            out.write_text(text())
        if adapt_horizon:
            n, why = _horizon(out, text)
            if n is not None:
                out.write_text(text([f"# {why}", f"N = {n}"]))
                horizons[str(out)] = n
        load_scenario(out)
        written.append(str(out))
    return {"vehicle": str(vpath), "scenarios": written, "inner_loop": values, "horizons": horizons,
            "kappas": kappas, "notes": [*report.notes, *notes]}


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
