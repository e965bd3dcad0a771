"""The inner-loop-aware prediction model: model (1)'s translational dynamics driven through the
inner loop's roll, pitch (and thrust) responses — first or second order, with dead times —
optionally with a constant acceleration bias for offset-free control and with the previous
set-point as a state for the set-point rate cost and rate limits.  The equations are
:mod:`thrust_nmpc.model.inner_loop`, written once for numpy and Pyomo; this class puts them behind
:class:`~.prediction.PredictionModel`, so every solve path handles it unchanged.

* **State** (``state_names``): x = [x, y, z, vx, vy, vz, φ, θ, (T), (φ̇, θ̇), (s_prev), (d)]: the
  position and velocity the user measures, the inner loop's actual roll, pitch (and thrust, and
  rates for a second-order response), the set-point sent one sample earlier s_prev (designs with
  a rate cost, rate limits or a dead time; s_prev⁺ = s) and the bias d (offset-free designs,
  d⁺ = d in the prediction).  The **inputs** are the set-points [T_c, φ_c, θ_c] sent to the inner
  loop, bounded by U (4).
* **Costs** (8)-(9) and the terminal set (33) measure the deviation from the **target**
  (:func:`~thrust_nmpc.model.inner_loop.deviation_terms`): the steady state at the origin that
  holds the vehicle against the bias d of the state, (p, v) = 0, outputs y_s = (22)(−d), rates 0,
  set-points and previous set-points s_s = y_s / k — the target shift of offset-free MPC
  (Pannocchia & Rawlings 2003; Maeder, Borrelli & Morari 2009).  Position and velocity deviations
  are taken in the yaw frame (rotated by −ψ), where the dynamics do not depend on ψ, so that the
  certificate of :mod:`thrust_nmpc.certificates.flight`, computed at ψ = 0, holds for every ψ.  The
  targets at stage i use the stage's own bias state, so every cost term stays stage-wise (fatrop).
* **Set-point rates** (do-mpc's ``rterm``): the stage cost gets ‖u(i) − s_prev(i)‖²_{R_Δ}
  (:meth:`InnerLoopModel.pyomo_stage_cost`), the change of the set-point over one sample — at
  stage 0 against the last output sent (with the controller's one-step delay: its own pending
  output, :mod:`.controller`) — and, with rate limits r, the stage constraints
  |u(i) − s_prev(i)| <= r (:meth:`InnerLoopModel.pyomo_path_constraints`).  Both couple x(i) and
  u(i) only: the problem stays stage-wise.
* **Local controller** (warm-start completion, cold start, ``local`` policy): s = s_s + K e, the
  design's LQR gain on the yaw-frame deviation.
* **Measurements**: ``make_step`` takes [x, y, z, vx, vy, vz] (the attitude is then reconstructed
  from the controller's own set-points through the model), or the same followed by the measured
  [φ, θ] (8 values) or [φ, θ, T] (9, with a thrust state); the estimator of :mod:`.estimator`
  builds the rest of the state (and fuses a measured attitude with the model's prediction).
"""

from __future__ import annotations

import numpy as np

from ..certificates.flight import FlightDesign
from ..model.costs import quadratic_form
from ..model.inner_loop import (AffineStep, Discretisation, InnerLoop, Layout, deviation_array, deviation_terms,
                                node_accelerations, step_from_accelerations, target_state)
from ..model.vehicle import Vehicle
from .prediction import PredictionModel


class InnerLoopModel(PredictionModel):
    """The inner-loop-aware model (module doc).

    Parameters
    ----------
    vehicle : Vehicle
    loop : InnerLoop
    layout : Layout
        Thrust state and bias states.
    K : array (3, nz)
        The local controller's gain on the yaw-frame deviation of the steered states.
    rate_weight : array (3, 3), optional
        R_Δ of the set-point rate cost (needs ``layout.setpoint``); None or 0: no rate cost.
    rate_limit : array (3,), optional
        |s − s_prev| <= rate_limit per sample (T [m/s²], φ, θ [rad]; inf: no limit in that channel).
    """

    name = "inner-loop"

    def __init__(self, vehicle: Vehicle, loop: InnerLoop, layout: Layout, K: np.ndarray,
                 rate_weight=None, rate_limit=None):
        self.vehicle, self.loop, self.layout = vehicle, loop, layout
        self.K = np.asarray(K, float)
        if self.K.shape != (3, layout.nz):
            raise ValueError(f"K has shape {self.K.shape}; expected (3, {layout.nz})")
        self.disc = Discretisation.of(loop, vehicle.dt, layout)
        self._step = AffineStep.of(loop, layout, self.disc, vehicle.g)
        self.nx = layout.nx
        self.state_names = layout.state_names
        self.measurement_sizes = (6, 8, 9) if layout.thrust else (6, 8)
        Rd = np.zeros((3, 3)) if rate_weight is None else np.asarray(rate_weight, float)
        lim = np.full(3, np.inf) if rate_limit is None else np.asarray(rate_limit, float)
        if (np.any(Rd != 0) or np.any(np.isfinite(lim))) and not layout.setpoint:
            raise ValueError("a rate cost or rate limit needs the previous set-point in the layout")
        self.rate_weight, self.rate_limit = Rd, lim

    @classmethod
    def from_design(cls, design: FlightDesign) -> "InnerLoopModel":
        s = design.spec
        return cls(s.vehicle, s.loop, s.layout, design.K, s.rate_weight, s.rate_limit)

    def previous_setpoint(self, x) -> np.ndarray:
        """s_prev of the state(s) ``x`` (..., nx) (the set-point sent one sample earlier)."""
        return np.asarray(x, float)[..., self.layout.i_setpoint]

    def rate_cost(self, x, u) -> np.ndarray:
        """‖u − s_prev‖²_{R_Δ} (numpy, vectorised): the set-point rate term of the stage cost."""
        if not self.layout.setpoint:
            return np.zeros(np.shape(u)[:-1])
        return quadratic_form(np.asarray(u, float) - self.previous_setpoint(x), self.rate_weight)

    # ---------------------------------------------------------------- equilibrium and targets
    @property
    def x_e(self) -> np.ndarray:
        """Hover without bias: (p, v) = 0, level attitude, thrust g."""
        return target_state(np.zeros(3), 0.0, self.loop, self.layout, self.vehicle.g)

    @property
    def u_e(self) -> np.ndarray:
        """The hover set-points (g / k_T, 0, 0)."""
        return np.array([self.vehicle.g / self.loop.gain_thrust, 0.0, 0.0])

    def target(self, x, psi) -> tuple[np.ndarray, np.ndarray]:
        """(x_s, s_s): the target state and set-points of the state's bias (module doc)."""
        x = np.asarray(x, float)
        d = x[self.layout.i_disturbance] if self.layout.disturbance else np.zeros(3)
        _, s_s = deviation_array(x, psi, self.loop, self.layout, self.vehicle.g)
        return target_state(d, psi, self.loop, self.layout, self.vehicle.g), s_s

    # ---------------------------------------------------------------- numpy
    def step(self, x, u, psi) -> np.ndarray:
        """x⁺ (numpy, vectorised): :func:`~thrust_nmpc.model.inner_loop.step_terms` in its matrix form
        (:class:`~thrust_nmpc.model.inner_loop.AffineStep`)."""
        return self._step(x, u, psi)

    def deviation(self, x, psi) -> np.ndarray:
        return deviation_array(x, psi, self.loop, self.layout, self.vehicle.g)[0]

    def input_deviation(self, x, u, psi) -> np.ndarray:
        return np.asarray(u, float) - deviation_array(x, psi, self.loop, self.layout, self.vehicle.g)[1]

    def local_input(self, x, psi) -> np.ndarray:
        e, s_s = deviation_array(x, psi, self.loop, self.layout, self.vehicle.g)
        return s_s + e[..., :self.layout.nz] @ self.K.T

    # ---------------------------------------------------------------- Pyomo
    def _pyomo_functions(self):
        import pyomo.environ as pyo
        return dict(sqrt=pyo.sqrt, asin=pyo.asin, atan=pyo.atan, sin=pyo.sin, cos=pyo.cos)

    def pyomo_dynamics(self, m) -> None:
        import pyomo.environ as pyo
        lay, loop, disc, g = self.layout, self.loop, self.disc, self.vehicle.g
        m.Nodes = pyo.RangeSet(0, len(disc.t) - 1)
        m.A3 = pyo.RangeSet(0, 2)

        def xs(m_, i):
            return [m_.x[i, j] for j in range(lay.nx)]

        def us(m_, i):
            return [m_.u[i, l] for l in range(3)]
        m.acc = pyo.Expression(m.Iu, m.Nodes, m.A3, rule=lambda m_, i, n, q: node_accelerations(
            xs(m_, i), us(m_, i), m_.psi, loop, lay, disc, g, sin=pyo.sin, cos=pyo.cos)[n][q])
        nxt = {}

        def rule(m_, i, j):
            if i not in nxt:
                acc = [[m_.acc[i, n, q] for q in range(3)] for n in range(len(disc.t))]
                nxt[i] = step_from_accelerations(xs(m_, i), us(m_, i), acc, loop, lay, disc)
            return m_.x[i + 1, j] == nxt[i][j]
        m.dynamics = pyo.Constraint(m.Iu, m.J, rule=rule)

    def _pyomo_targets(self, m, i):
        if not hasattr(m, "_flight_targets"):
            m._flight_targets = {}
        if i not in m._flight_targets:
            e, s_s = deviation_terms([m.x[i, j] for j in range(self.nx)], m.psi, self.loop, self.layout,
                                     self.vehicle.g, **self._pyomo_functions())
            m._flight_targets[i] = (e, s_s)
        return m._flight_targets[i]

    def pyomo_state_deviation(self, m, i: int) -> list:
        return self._pyomo_targets(m, i)[0]

    def pyomo_input_deviation(self, m, i: int) -> list:
        s_s = self._pyomo_targets(m, i)[1]
        return [m.u[i, l] - s_s[l] for l in range(3)]

    def _pyomo_rates(self, m, i: int) -> list:
        sp = self.layout.i_setpoint.start
        return [m.u[i, l] - m.x[i, sp + l] for l in range(3)]

    def pyomo_stage_cost(self, m, i: int):
        """‖u(i) − s_prev(i)‖²_{R_Δ} (module doc); 0 without a rate cost."""
        if not np.any(self.rate_weight != 0):
            return 0.0
        return quadratic_form(self._pyomo_rates(m, i), self.rate_weight)

    def pyomo_path_constraints(self, m) -> None:
        """−r_l <= u(i)_l − s_prev(i)_l <= r_l for the channels l with a finite rate limit r_l."""
        import pyomo.environ as pyo
        chans = [l for l in range(3) if np.isfinite(self.rate_limit[l])]
        if not chans:
            return
        m.R_rate = pyo.Set(initialize=chans)
        lim = self.rate_limit
        m.path = pyo.Constraint(m.Iu, m.R_rate, rule=lambda m_, i, l: (
            -float(lim[l]), self._pyomo_rates(m_, i)[l], float(lim[l])))
