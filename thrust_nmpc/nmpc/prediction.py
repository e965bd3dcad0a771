"""Prediction models of the NMPC layer: x⁺ = F(x, u; ψ), written once for numpy and for Pyomo.

The NMPC problem, the Pyomo factory, every backend and the warm start see a prediction model only
through :class:`PredictionModel`: its state dimension ``nx`` and names, the equilibrium
(x_e, u_e), the numpy step, the Pyomo dynamics constraints, a local controller (the completion
of the warm-start shift, the ``local`` failure policy, the cold start) and the **deviations** the
costs (8)-(9) and the terminal set (33) measure: ℓ = ‖e_x‖²_Q + ‖e_u‖²_R and F = ‖e_x(N)‖²_P with
e_x = x − x_e, e_u = u − u_e for the paper's model; a model may measure them from a target that
depends on the state (the offset-free target of :mod:`.inner_loop_model`, which also expresses
them in the yaw frame).  :meth:`PredictionModel.deviation` is the numpy form,
:meth:`PredictionModel.pyomo_state_deviation` / :meth:`~PredictionModel.pyomo_input_deviation` the
Pyomo terms that :func:`~thrust_nmpc.nmpc.pyomo_model.build_model` puts into the objective.  The paper's model (1)-(3)
is :class:`TranslationalModel`; richer models (e.g. with the inner attitude loop's lag) implement
the same interface, and every solve path then handles them unchanged.

Conventions of the Pyomo model (:func:`~thrust_nmpc.nmpc.pyomo_model.build_model`): states
``m.x[i, j]`` (i ∈ ``m.I`` = 0..N, j ∈ ``m.J`` = 0..nx−1), inputs ``m.u[i, l]`` (i ∈ ``m.Iu``,
l ∈ ``m.L``), yaw ``m.psi``; :meth:`PredictionModel.pyomo_dynamics` adds ``m.dynamics[i, j]``
(the constraint x(i+1)_j = F_j(x(i), u(i); ψ)).
"""

from __future__ import annotations

import numpy as np

from ..model.dynamics import acceleration, input_matrix, state_matrix, step
from ..model.local_controller import FeedbackGains, u_loc
from ..model.vehicle import Vehicle

TRANSLATIONAL_STATES = ("x", "y", "z", "vx", "vy", "vz")


class PredictionModel:
    """Interface of a prediction model (module doc).  Subclasses set ``name``, ``nx``,
    ``state_names``, ``vehicle`` and implement :meth:`step`, :meth:`pyomo_dynamics` and
    :meth:`local_input`."""

    name: str = "prediction model"
    nx: int = 6
    nu: int = 3
    state_names: tuple[str, ...] = TRANSLATIONAL_STATES
    #: lengths of the measurement ``Controller.make_step`` accepts (the first is the usual one)
    measurement_sizes: tuple[int, ...] = (6,)
    vehicle: Vehicle

    @property
    def x_e(self) -> np.ndarray:
        """The equilibrium state (5)."""
        return np.zeros(self.nx)

    @property
    def u_e(self) -> np.ndarray:
        """The equilibrium input u_e = [g, 0, 0] of (5)."""
        return self.vehicle.u_e

    def step(self, x, u, psi) -> np.ndarray:
        """x⁺ = F(x, u; ψ), numpy, vectorised over leading dimensions."""
        raise NotImplementedError

    def deviation(self, x, psi) -> np.ndarray:
        """e_x, the state deviation of the costs (8)-(9) and of X_f (33) (numpy, vectorised):
        x − x_e."""
        return np.asarray(x, float) - self.x_e

    def input_deviation(self, x, u, psi) -> np.ndarray:
        """e_u, the input deviation of the stage cost (8): u − u_e."""
        return np.asarray(u, float) - self.u_e

    def pyomo_state_deviation(self, m, i: int) -> list:
        """Pyomo terms of e_x at stage i (x(i) − x_e)."""
        x_e = self.x_e
        return [m.x[i, j] - float(x_e[j]) if x_e[j] != 0 else m.x[i, j] for j in range(self.nx)]

    def pyomo_input_deviation(self, m, i: int) -> list:
        """Pyomo terms of e_u at stage i (u(i) − u_e)."""
        return [m.u[i, l] - float(self.u_e[l]) for l in range(self.nu)]

    def pyomo_dynamics(self, m) -> None:
        """Add ``m.dynamics[i, j]`` (i ∈ m.Iu, j ∈ m.J) to the Pyomo model ``m``."""
        raise NotImplementedError

    def pyomo_stage_cost(self, m, i: int):
        """An extra term of the stage cost of stage i (i ∈ m.Iu), a function of x(i) and u(i) only
        so that the problem stays stage-wise (e.g. the set-point rate cost of a model that carries
        the previous set-point as a state); default none (0)."""
        return 0.0

    def pyomo_path_constraints(self, m) -> None:
        """Add stage-wise constraints ``m.path[i, r]`` (i ∈ m.Iu), each on x(i) and u(i) only (e.g.
        set-point rate limits); default none.  The compiled paths place row (i, r) in stage i."""

    def local_input(self, x, psi) -> np.ndarray:
        """The local controller's input at x (it may lie outside U (4) far from x_e)."""
        raise NotImplementedError

    def admissible_local_input(self, x, psi) -> np.ndarray:
        """:meth:`local_input` projected onto U (4)."""
        return self.vehicle.saturate(self.local_input(x, psi))

    def rollout_inputs(self, x0, U, psi: float) -> np.ndarray:
        """x(0..N) of the model from x0 under the inputs U (N, nu)."""
        X = np.empty((len(U) + 1, self.nx))
        X[0] = x0
        for i, u in enumerate(U):
            X[i + 1] = self.step(X[i], u, psi)
        return X

    def rollout(self, x0, psi: float, N: int) -> tuple[np.ndarray, np.ndarray]:
        """(x(0..N), u(0..N-1)) under :meth:`admissible_local_input` from x0."""
        X = np.empty((N + 1, self.nx))
        U = np.empty((N, self.nu))
        X[0] = x0
        for i in range(N):
            U[i] = self.admissible_local_input(X[i], psi)
            X[i + 1] = self.step(X[i], U[i], psi)
        return X, U


class TranslationalModel(PredictionModel):
    """The paper's model (1)-(3): x⁺ = A x + B a_ψ(u); local controller u_loc (22)-(23) with the
    design's gains."""

    name = "translational (1)"
    nx = 6
    state_names = TRANSLATIONAL_STATES

    def __init__(self, vehicle: Vehicle, gains: FeedbackGains):
        self.vehicle, self.gains = vehicle, gains

    def step(self, x, u, psi) -> np.ndarray:
        return step(x, u, psi, self.vehicle)

    def local_input(self, x, psi) -> np.ndarray:
        return u_loc(x, self.gains, psi, self.vehicle)

    def pyomo_dynamics(self, m) -> None:
        import pyomo.environ as pyo
        veh = self.vehicle
        A, B = state_matrix(veh.dt), input_matrix(veh.dt)
        m.acc = pyo.Expression(m.Iu, m.L, rule=lambda m_, i, l: acceleration(
            m_.u[i, 0], m_.u[i, 1], m_.u[i, 2], m_.psi, veh.g, sin=pyo.sin, cos=pyo.cos)[l])

        def rule(m_, i, j):
            return m_.x[i + 1, j] == sum(A[j, q] * m_.x[i, q] for q in range(6) if A[j, q] != 0) + \
                sum(B[j, l] * m_.acc[i, l] for l in range(3) if B[j, l] != 0)
        m.dynamics = pyo.Constraint(m.Iu, m.J, rule=rule)
