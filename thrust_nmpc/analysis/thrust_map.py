"""The thrust map T [m/s²] ← 16-bit thrust command, fitted from a flight or hover log (``thrust-nmpc
identify LOG.csv --thrust``), for the ``[crazyflie]`` table of a vehicle file
(:mod:`thrust_nmpc.crazyflie.config`).

The thrust per mass the vehicle produced is read from its own acceleration: with the world-frame
vertical acceleration a_z (gravity removed) and the attitude (φ, θ),

    T = (g + a_z) / (cos φ cos θ)                                              (T1)

(the vertical component of a_ψ of (3) is T cos θ cos φ − g).  A log of ``thrust-nmpc fly`` has it
twice: ``SCENARIO-samples.csv`` (every 10 ms sample: ``thrust_cmd`` = the firmware's
``stabilizer.thrust``, ``az_g`` [g], ``phi``, ``theta`` [rad], ``vbat``) and the per-period
``SCENARIO.csv`` (``thrust_cmd`` sent, ``T_true`` = (T1)); any CSV with ``thrust_cmd`` and either
``T_true`` or ``az_g`` works (``phi``/``theta`` or ``phi_true``/``theta_true`` when present, else level).

The map is fitted by least squares in the normalised command c = command / 65535 over the samples
whose command spins the motors (≥ 1000) and, when the log has ``z``, that are airborne (5 cm above
the lowest z of the log: on the pad the ground carries part of the weight and (T1) is not the
rotors' thrust): ``proportional`` T = c1 c (the firmware's battery-
compensated map, one number, well determined by a hover alone), ``affine`` T = c0 + c1 c and
``quadratic`` T = c0 + c1 c + c2 c² (these need the command to vary: a hover log determines only
the hover point; the fit refuses a log whose commands span less than 2 % of the range).  The result
is a trimmed least-squares fit: samples whose residual exceeds 3 robust standard deviations
(1.4826 × the median absolute deviation) are dropped and the fit repeated — take-off and landing
transients, where the thrust lags its command by the motors' time constant or the command sits at
its cap, would otherwise bias it by a few per cent.  The result gives the coefficients, their standard errors, the hover command (T = g), the RMS residual and the
battery voltage range of the samples used (without the firmware's compensation the map drifts with
it: fit on a charged battery).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .. import checks
from ..crazyflie.config import COMMAND_SCALE, ThrustMap
from ..crazyflie.conventions import LEGACY_MIN_THRUST
from ..errors import ParameterError

__all__ = ["ThrustFit", "fit_thrust_map", "thrust_from_log", "MODELS"]

MODELS = {"proportional": (1,), "affine": (0, 1), "quadratic": (0, 1, 2)}
MIN_SPAN = 0.02
AIRBORNE_M = 0.05
TRIM = 3.0


@dataclass(frozen=True, eq=False)
class ThrustFit:
    """A fitted thrust map (module doc)."""

    model: str
    coefficients: tuple          # c0, c1, c2 (zeros where the model has none)
    std_errors: tuple
    samples: int
    rms: float                   # m/s²
    hover_command: int
    command_span: tuple          # (min, max) of the commands used
    battery: tuple               # (min, max) V, NaN when the log has none

    @property
    def thrust_map(self) -> ThrustMap:
        return ThrustMap(self.coefficients)

    def toml(self, source: str = "") -> str:
        c = ", ".join(f"{v:.6g}" for v in self.coefficients)
        lo, hi = self.battery
        batt = f"; battery {lo:.2f}-{hi:.2f} V" if math.isfinite(lo) else ""
        return (f"# thrust map fitted by thrust-nmpc identify --thrust {self.model}"
                f"{' from ' + source if source else ''}: {self.samples} samples, commands "
                f"{self.command_span[0]}-{self.command_span[1]}, RMS residual {self.rms:.3g} m/s², hover at "
                f"{self.hover_command}{batt}\n[crazyflie]\nthrust_map = [{c}]\n")


def _column(df: pd.DataFrame, *names):
    for n in names:
        if n in df.columns:
            return n
    return None


def thrust_from_log(df: pd.DataFrame, g: float = 9.81) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(command, T (T1), battery voltage) of the rows that have them (module doc)."""
    if "thrust_cmd" not in df.columns:
        raise ParameterError("the log has no column 'thrust_cmd' (the 16-bit thrust command): a log of "
                             "thrust-nmpc fly (SCENARIO-samples.csv or SCENARIO.csv) has it")
    cmd = pd.to_numeric(df["thrust_cmd"], errors="coerce").to_numpy(float)
    if "T_true" in df.columns:
        T = pd.to_numeric(df["T_true"], errors="coerce").to_numpy(float)
    elif "az_g" in df.columns:
        phi_c, theta_c = _column(df, "phi", "phi_true"), _column(df, "theta", "theta_true")
        phi = df[phi_c].to_numpy(float) if phi_c else 0.0
        theta = df[theta_c].to_numpy(float) if theta_c else 0.0
        T = g * (1.0 + df["az_g"].to_numpy(float)) / (np.cos(phi) * np.cos(theta))
    else:
        raise ParameterError("the log has neither 'T_true' nor 'az_g' (the measured thrust or the vertical "
                             "acceleration [g]): see thrust_nmpc/analysis/thrust_map.py")
    vbat = df["vbat"].to_numpy(float) if "vbat" in df.columns else np.full(len(df), np.nan)
    keep = np.isfinite(cmd) & np.isfinite(T) & (cmd >= LEGACY_MIN_THRUST)
    if "z" in df.columns:                      # on the pad the ground carries the weight: T (T1) is not the rotors'
        z = pd.to_numeric(df["z"], errors="coerce").to_numpy(float)
        keep &= np.isfinite(z) & (z > np.nanmin(z) + AIRBORNE_M)
    return cmd[keep], T[keep], vbat[keep]


def fit_thrust_map(df: pd.DataFrame, model: str = "proportional", g: float = 9.81) -> ThrustFit:
    """The least-squares thrust map of a log (module doc)."""
    checks.choice("--thrust model", model, MODELS)
    cmd, T, vbat = thrust_from_log(df, g)
    powers = MODELS[model]
    if len(cmd) < 10 * len(powers):
        raise ParameterError(f"the log has {len(cmd)} samples with a thrust command >= {LEGACY_MIN_THRUST} (motors "
                             f"spinning); a {model} fit needs at least {10 * len(powers)}")
    c = cmd / COMMAND_SCALE
    span = float(c.max() - c.min())
    if len(powers) > 1 and span < MIN_SPAN:
        raise ParameterError(f"--thrust {model}: the log's commands span {span * COMMAND_SCALE:.0f} of 65535 "
                             f"(< {MIN_SPAN:.0%}): a hover determines one point of the map; fit 'proportional', "
                             "or log a flight whose thrust varies")
    A = np.stack([c**p for p in powers], axis=1)
    keep = np.ones(len(T), bool)
    for _ in range(8):                          # trimmed least squares: transients are outliers (module doc)
        coef, *_ = np.linalg.lstsq(A[keep], T[keep], rcond=None)
        r = T - A @ coef
        mad = 1.4826 * float(np.median(np.abs(r[keep] - np.median(r[keep]))))
        new = np.abs(r) <= max(TRIM * mad, 1e-9)
        if new.sum() < 10 * len(powers) or np.array_equal(new, keep):
            break
        keep = new
    A, T, cmd, vbat = A[keep], T[keep], cmd[keep], vbat[keep]
    resid = T - A @ coef
    dof = max(1, len(T) - len(powers))
    sigma2 = float(resid @ resid) / dof
    cov = sigma2 * np.linalg.pinv(A.T @ A)
    full, errs = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    for p, v, e in zip(powers, coef, np.sqrt(np.diag(cov))):
        full[p], errs[p] = float(v), float(e)
    while len(full) > 2 and full[-1] == 0.0 and errs[-1] == 0.0:
        full.pop()
        errs.pop()
    tm = ThrustMap(tuple(full))
    return ThrustFit(model, tuple(full), tuple(errs), int(len(T)), float(math.sqrt(float(np.mean(resid**2)))),
                     tm.command(g), (int(cmd.min()), int(cmd.max())),
                     (float(np.nanmin(vbat)), float(np.nanmax(vbat))) if np.isfinite(vbat).any() else
                     (float("nan"), float("nan")))
