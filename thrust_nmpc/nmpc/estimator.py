"""The state estimator of the inner-loop-aware controller: from what a user measures to the
prediction model's state, and the disturbance observer of offset-free control.

A user measures position and velocity (and often the attitude); the model of
:mod:`.inner_loop_model` also carries the inner loop's roll, pitch (and thrust) and, for
offset-free designs, a constant acceleration bias d.  :class:`StateEstimator` builds them at
every step from the measurement y_k and the set-points the controller itself sent:

1. **prediction**: x̂⁻_k = F(x̂_{k−1}, s_{k−1}; ψ_{k−1}) by the prediction model, with s_{k−1} the
   set-point the vehicle received over [t_{k−1}, t_k) (with an input delay of d steps: the one the
   controller computed at k−1−d — its own queued output, not a plant's);
2. **lag states**: the measured attitude (and thrust) when ``make_step`` receives them, else the
   prediction: the inner loop's response to the controller's own commands, reconstructed through
   the lag model (a stable open-loop observer; an error decays with the lag);
3. **offset-free** (designs with bias states): a Kalman-filter correction of (p, v, d) per axis,
   the constant steady-state gain L of the model p⁺ = p + Δt v + Δt²/2 (a + d), v⁺ = v + Δt (a + d),
   d⁺ = d + w_d, measured (p, v) — as ``mav_control_rw``'s KF disturbance observer (ETH ASL) does
   for its MPC; x̂_k = x̂⁻_k + L (y_k − C x̂⁻_k).  Without bias states, p and v are the measurement.

At a steady state of the closed loop the innovation is zero (the error dynamics (I − LC)A of the
augmented model are Schur, so their only fixed point is 0: the observer is detectable), hence the
model with the estimated d reproduces the measured steady state exactly, and the target shift of
:mod:`.inner_loop_model` leaves no offset (the offset-free argument of Pannocchia & Rawlings 2003,
``docs/flight.md``).

Noise levels (``ControllerSettings.estimator``; standard deviations per sample):

====================  =======  ===============================================================
key                   default  meaning
====================  =======  ===============================================================
position_std          0.002    measurement noise of the position [m]
velocity_std          0.03     measurement noise of the velocity [m/s]
acceleration_std      0.2      process noise: unmodelled acceleration [m/s²]
disturbance_std       0.05     random walk of the bias per sample [m/s²] (speed of the estimate)

The defaults were tuned on the experiment plant (lags 0.08-0.2 s, noise 1 mm, 1 cm/s, thrust and
wind mismatch; ``docs/flight.md``): larger process noise follows the bias faster but passes more
measurement noise to the set-points; a bias that moves much faster than the acceleration noise
lets the lag mismatch ring through the integral action.
====================  =======  ===============================================================
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from ..errors import ParameterError
from .inner_loop_model import InnerLoopModel

ESTIMATOR_DEFAULTS = {"position_std": 0.002, "velocity_std": 0.03, "acceleration_std": 0.2,
                      "disturbance_std": 0.05}


def estimator_settings(data: dict | None) -> dict:
    """The estimator's noise levels: ``data`` over :data:`ESTIMATOR_DEFAULTS` (module doc);
    unknown keys and non-positive values are errors naming the key."""
    data = dict(data or {})
    unknown = set(data) - set(ESTIMATOR_DEFAULTS)
    if unknown:
        raise ParameterError(f"estimator: unknown keys {sorted(unknown)}; allowed: {sorted(ESTIMATOR_DEFAULTS)}")
    out = dict(ESTIMATOR_DEFAULTS)
    for k, v in data.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ParameterError(f"estimator.{k}={v!r} must be a finite number > 0")
        out[k] = float(v)
    return out


def axis_gain(dt: float, settings: dict) -> np.ndarray:
    """The steady-state Kalman gain L (3, 2) of one axis: state (p, v, d), measurement (p, v)
    (module doc), from the discrete algebraic Riccati equation of the filter."""
    A = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    gw = np.array([dt * dt / 2, dt, 0.0])
    W = settings["acceleration_std"] ** 2 * np.outer(gw, gw) + np.diag([0.0, 0.0, settings["disturbance_std"] ** 2])
    V = np.diag([settings["position_std"] ** 2, settings["velocity_std"] ** 2])
    S = scipy.linalg.solve_discrete_are(A.T, C.T, W, V)       # predicted covariance
    return S @ C.T @ np.linalg.inv(C @ S @ C.T + V)


class StateEstimator:
    """Builds the inner-loop model's state from measurements and the controller's own set-points
    (module doc).  ``model``: an :class:`~.inner_loop_model.InnerLoopModel`."""

    def __init__(self, model, settings: dict | None = None):
        self.model = model
        self.settings = estimator_settings(settings)
        self.L = axis_gain(model.vehicle.dt, self.settings) if model.layout.disturbance else None
        self.reset()

    def reset(self) -> None:
        """Forget the estimate (a new flight): the next measurement initialises it at hover, no bias."""
        self.x: np.ndarray | None = None
        self.psi = 0.0

    def update(self, y: np.ndarray, psi: float, u_applied: np.ndarray) -> np.ndarray:
        """The state estimate at the measurement ``y`` ([p, v], [p, v, φ, θ] or [p, v, φ, θ, T]) and yaw ψ, given the
        set-point ``u_applied`` that acted since the previous measurement."""
        lay = self.model.layout
        lags = list(lay.lag_indices)
        if self.x is None:
            x = self.model.x_e.copy()
            x[:6] = y[:6]
        else:
            x = self.model.step(self.x, u_applied, self.psi)
            if self.L is not None:
                e = y[:6] - x[:6]
                dsl = lay.i_disturbance
                for q in range(3):
                    corr = self.L @ np.array([e[q], e[3 + q]])
                    x[q] += corr[0]
                    x[3 + q] += corr[1]
                    x[dsl.start + q] += corr[2]
            else:
                x[:6] = y[:6]
        if len(y) > 6:                                 # measured φ, θ (and T)
            x[lags[:len(y) - 6]] = y[6:]
        self.x, self.psi = x, float(psi)
        return x.copy()


def make_estimator(model, settings: dict | None):
    """The estimator a model needs: a :class:`StateEstimator` for the inner-loop model, None for a
    model whose state is the measurement (the paper's (1))."""
    if isinstance(model, InnerLoopModel):
        return StateEstimator(model, settings)
    if settings:
        raise ParameterError(f"estimator settings {sorted(settings)} given, but the prediction model "
                             f"{model.name!r} measures its whole state (no estimator)")
    return None
