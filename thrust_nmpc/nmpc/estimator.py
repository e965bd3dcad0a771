"""The state estimator of the inner-loop-aware controller: from what a user measures to the
prediction model's state — the disturbance observer of offset-free control and the fusion of a
measured attitude with the model's prediction.

A user measures position and velocity (and often the attitude); the model of
:mod:`.inner_loop_model` also carries the inner loop's roll, pitch (and thrust, rates), the
previous set-point and, for offset-free designs, a constant acceleration bias d.
:class:`StateEstimator` builds them at every step from the measurement y_k and the set-points the
controller itself sent, as a Kalman filter with a constant gain (the structure of ETH's
``mav_control_rw`` KF disturbance observer, extended to the inner loop's states):

1. **prediction**: x̂⁻_k = F(x̂_{k−1}, s_{k−1}; ψ_{k−1}) by the (nonlinear) prediction model, with
   s_{k−1} the set-point the vehicle received over [t_{k−1}, t_k) (with an input delay of d steps:
   the one the controller computed at k−1−d — its own queued output, not a plant's); the inner
   loop's states are the model's response to the controller's own commands, and the previous
   set-point is the one sent (it is known: never corrected);
2. **correction**: x̂_k = x̂⁻_k + L (y_k − C x̂⁻_k), with the steady-state Kalman gain L of the
   model linearised at hover (:func:`filter_model`, from
   :func:`~thrust_nmpc.model.inner_loop.linear_structure`, in the yaw frame: the innovations of p
   and v are rotated by −ψ and the corrections of p, v and d back), for the measurement the step
   receives: C picks (p, v), or (p, v, φ, θ), or (p, v, φ, θ, T).  The noise model: measurement
   noise on p, v (``position_std``, ``velocity_std``) and on a measured attitude and thrust
   (``attitude_std``, ``thrust_std``); process noise on the acceleration (``acceleration_std``),
   on the bias (``disturbance_std``, a random walk) and on the inner loop's response
   (``attitude_process_std``, ``thrust_process_std``: an unknown error of the channel's input,
   scaled to the error it makes in the output over one sample — how far a real inner loop departs
   from the model in a sample).

A **measured attitude is fused, not copied**: it moves the lag states by the gain that the ratio
of the noise levels gives, and it also corrects the bias and the velocity through the coupling
a ≈ (g θ, −g φ, T − g) of the linearised model — so that the fast transients of a real inner loop
that the model does not have (a second-order or firmware loop, motor dynamics) reach the
prediction only as far as they are consistent with it.  With ``attitude_process_std = 0`` the
lag states are the model's open-loop response to the controller's set-points (as in the filter of
the previous version) and a measured attitude is not used.

Without bias states (``offset_free = false``) the measured p and v replace the prediction (as
before); the inner loop's states are still corrected by the filter.

At a steady state of the closed loop the innovation is zero (the error dynamics (I − LC)A of the
linearised model are Schur: detectable), hence the model with the estimated d reproduces the
measured steady state exactly, and the target shift of :mod:`.inner_loop_model` leaves no offset
(the offset-free argument of Pannocchia & Rawlings 2003, ``docs/flight.md``).

Noise levels (``ControllerSettings.estimator``; standard deviations per sample):

=====================  =======  ==============================================================
key                    default  meaning
=====================  =======  ==============================================================
position_std           0.002    measurement noise of the position [m]
velocity_std           0.03     measurement noise of the velocity [m/s]
acceleration_std       0.2      process noise: unmodelled acceleration [m/s²]
disturbance_std        0.05     random walk of the bias per sample [m/s²] (speed of the estimate)
disturbance_std_z      same     the same for the vertical bias d_z (default: ``disturbance_std``):
                                a thrust or mass error is constant and shows in z alone, a slow or
                                ringing attitude loop in x, y alone, so the two may differ
attitude_std           0.01     measurement noise of a measured roll and pitch [rad]
attitude_process_std   0.0      the inner loop's roll/pitch error over one sample [rad] (0: the
                                model's response is trusted; a measured attitude is not used)
thrust_std             0.2      measurement noise of a measured thrust [m/s²]
thrust_process_std     0.0      the motors' thrust error over one sample [m/s²]
=====================  =======  ==============================================================

Tuning (``docs/flight.md``): larger process noise follows the bias faster but passes more
measurement noise to the set-points; a bias that moves much faster than the acceleration noise
lets the lag mismatch ring through the integral action; a measured attitude trusted more than the
model (``attitude_std`` small against ``attitude_process_std``) brings the inner loop's
unmodelled transients into the prediction, where the NMPC answers them at the sampling rate.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from .. import checks
from ..errors import ParameterError
from ..model.inner_loop import linear_structure
from .inner_loop_model import InnerLoopModel

ESTIMATOR_DEFAULTS = {"position_std": 0.002, "velocity_std": 0.03, "acceleration_std": 0.2,
                      "disturbance_std": 0.05, "disturbance_std_z": None, "attitude_std": 0.01,
                      "attitude_process_std": 0.0, "thrust_std": 0.2, "thrust_process_std": 0.0}
#: levels that may be 0 (a process noise of 0: that part of the model is trusted exactly)
_MAY_BE_ZERO = {"attitude_process_std", "thrust_process_std"}


def estimator_settings(data: dict | None) -> dict:
    """The estimator's noise levels: ``data`` over :data:`ESTIMATOR_DEFAULTS` (module doc);
    unknown keys and non-positive values are errors naming the key (the inner loop's process
    noises may be 0); ``disturbance_std_z`` not given is ``disturbance_std``."""
    if data is not None and not isinstance(data, dict):
        raise ParameterError(f"estimator={data!r} must be a mapping of noise levels")
    data = dict(data or {})
    unknown = set(data) - set(ESTIMATOR_DEFAULTS)
    if unknown:
        raise ParameterError(f"estimator: unknown keys {sorted(unknown)}; allowed: {sorted(ESTIMATOR_DEFAULTS)}")
    out = dict(ESTIMATOR_DEFAULTS)
    for k, v in data.items():
        if k == "disturbance_std_z" and v is None:
            continue
        out[k] = checks.number(f"estimator.{k}", v, low=0.0, low_open=k not in _MAY_BE_ZERO)
    if out["disturbance_std_z"] is None:
        out["disturbance_std_z"] = out["disturbance_std"]
    return out


def disturbance_levels(settings: dict) -> tuple[float, float, float]:
    """The random-walk levels of the bias (d_x, d_y, d_z) per sample: ``disturbance_std`` for the
    horizontal axes, ``disturbance_std_z`` for the vertical one (rotation about z keeps them);
    ``settings`` as :func:`estimator_settings` returns them."""
    h = settings["disturbance_std"]
    return h, h, settings["disturbance_std_z"]


def axis_gain(dt: float, settings: dict, axis: int = 0) -> np.ndarray:
    """The steady-state Kalman gain L (3, 2) of one axis (0, 1, 2: x, y, z) of the bias observer
    alone: state (p, v, d), measurement (p, v), the inner loop taken as known — the gain of
    :class:`StateEstimator` on (p, v, d) when the inner loop's process noise is 0."""
    A = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    gw = np.array([dt * dt / 2, dt, 0.0])
    W = settings["acceleration_std"] ** 2 * np.outer(gw, gw) + np.diag([0.0, 0.0, disturbance_levels(settings)[axis] ** 2])
    V = np.diag([settings["position_std"] ** 2, settings["velocity_std"] ** 2])
    S = scipy.linalg.solve_discrete_are(A.T, C.T, W, V)       # predicted covariance
    return S @ C.T @ np.linalg.inv(C @ S @ C.T + V)


def filter_model(model, settings: dict) -> tuple[np.ndarray, np.ndarray]:
    """(A, W): the prediction model linearised at hover in the yaw frame (its steered states and
    the bias; :func:`~thrust_nmpc.model.inner_loop.linear_structure`) and the process-noise
    covariance of the module doc.  The inner loop's noise enters each channel as an error of its
    input, scaled so that its output moves by the level given over one sample."""
    lay, veh = model.layout, model.vehicle
    dt = veh.dt
    st = linear_structure(model.loop, lay, dt, veh.g)
    nz, nx = lay.nz, lay.nx
    A = np.eye(nx)
    A[:nz, :nz] = st.A
    cols = []
    for q in range(3):                                       # acceleration noise: (Δt²/2, Δt) per axis
        g = np.zeros(nx)
        g[q], g[3 + q] = dt * dt / 2, dt
        cols.append(settings["acceleration_std"] * g)
    if lay.disturbance:
        A[:3, nz:] = dt * dt / 2 * np.eye(3)
        A[3:6, nz:] = dt * np.eye(3)
        for q, level in enumerate(disturbance_levels(settings)):
            cols.append(level * np.eye(nx)[nz + q])
    for ch, key in ((0, "thrust_process_std"), (1, "attitude_process_std"), (2, "attitude_process_std")):
        idx = list(lay.channel_states(ch))
        if not idx or settings[key] == 0:
            continue
        col = np.zeros(nx)                                   # the channel's own states' response to its input
        col[idx] = st.B0[idx, ch]
        if abs(col[idx[0]]) > 0:
            cols.append(settings[key] * col / abs(col[idx[0]]))
    G = np.stack(cols, axis=1)
    return A, G @ G.T


def filter_gain(model, settings: dict, n_measured: int) -> np.ndarray:
    """The steady-state Kalman gain L (nx, n_measured) of the module doc for a measurement of
    ``n_measured`` values (6: p, v; 8: and φ, θ; 9: and T), innovations in the yaw frame."""
    lay = model.layout
    nx = lay.nx
    A, W = filter_model(model, settings)
    rows = list(range(6)) + list(lay.lag_indices[:n_measured - 6])
    C = np.eye(nx)[rows]
    v = [settings["position_std"]] * 3 + [settings["velocity_std"]] * 3
    v += [settings["attitude_std"]] * min(2, n_measured - 6) + [settings["thrust_std"]] * max(0, n_measured - 8)
    V = np.diag(np.square(v))
    S = scipy.linalg.solve_discrete_are(A.T, C.T, W, V)       # predicted covariance
    S = 0.5 * (S + S.T)
    L = S @ C.T @ np.linalg.inv(C @ S @ C.T + V)
    L[np.abs(L) < 1e-12 * max(1.0, float(np.abs(L).max()))] = 0.0
    return L


def _rotate(v: np.ndarray, psi: float, blocks) -> np.ndarray:
    """``v`` with each (x, y) pair starting at an index of ``blocks`` rotated by ψ (in place)."""
    c, s = math.cos(psi), math.sin(psi)
    for i in blocks:
        a, b = v[i], v[i + 1]
        v[i], v[i + 1] = c * a - s * b, s * a + c * b
    return v


class StateEstimator:
    """Builds the inner-loop model's state from measurements and the controller's own set-points
    (module doc).  ``model``: an :class:`~.inner_loop_model.InnerLoopModel`.  ``gains[n]`` is the
    Kalman gain of a measurement of n values."""

    def __init__(self, model, settings: dict | None = None):
        self.model = model
        self.settings = estimator_settings(settings)
        self.gains = {n: filter_gain(model, self.settings, n) for n in model.measurement_sizes}
        lay = model.layout
        self._blocks = (0, 3) + ((lay.nz,) if lay.disturbance else ())
        self.reset()

    @property
    def L(self) -> np.ndarray:
        """The gain of the (p, v) measurement (nx, 6)."""
        return self.gains[6]

    def reset(self) -> None:
        """Forget the estimate (a new flight): the next measurement initialises it at hover, no bias."""
        self.x: np.ndarray | None = None
        self.psi = 0.0

    def update(self, y: np.ndarray, psi: float, u_applied: np.ndarray) -> np.ndarray:
        """The state estimate at the measurement ``y`` ([p, v], [p, v, φ, θ] or [p, v, φ, θ, T])
        and yaw ψ, given the set-point ``u_applied`` that acted since the previous measurement."""
        lay = self.model.layout
        y = np.asarray(y, float)
        lags = list(lay.lag_indices[:len(y) - 6])
        if self.x is None:
            x = self.model.x_e.copy()
            x[:6] = y[:6]
            x[lags] = y[6:]                            # a measured attitude starts the filter
        else:
            x = self.model.step(self.x, u_applied, self.psi)
            innovation = np.r_[y[:6] - x[:6], y[6:] - x[lags]]
            _rotate(innovation, -psi, (0, 3))            # into the yaw frame of the gain
            x += _rotate(self.gains[len(y)] @ innovation, psi, self._blocks)
            if not lay.disturbance:
                x[:6] = y[:6]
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
