"""The Pyomo model factory of the NMPC problems of :mod:`.problem` ((6)-(9) and (14)-(16)).

:func:`build_model` turns an :class:`~.problem.NMPCProblem` into a ``ConcreteModel`` whose initial
state ``m.x0`` and yaw ``m.psi`` are mutable parameters, so one model can be re-solved from new
measurements.  The dynamics are the prediction model's (:mod:`.prediction`; for the paper's
(1)-(3) they use :func:`thrust_nmpc.model.dynamics.acceleration` — the same definition as the
numpy plant); the costs are :mod:`thrust_nmpc.model.costs` of the deviations the model defines
(:meth:`~.prediction.PredictionModel.pyomo_state_deviation`, x − x_e and u − u_e for (1)).
"""

from __future__ import annotations

import numpy as np
import pyomo.environ as pyo

from ..linalg import as_finite_array
from ..model.costs import stage_cost, terminal_cost
from .problem import NMPCProblem
from .warmstart import cold_start


def build_model(problem: NMPCProblem, x0, psi: float = 0.0, yaw_variable: bool = False) -> pyo.ConcreteModel:
    """Pyomo ``ConcreteModel`` of ``problem`` from initial state ``x0`` and yaw ``psi``.

    Components: ``x[i, j]`` (i = 0..N, j = 0..nx-1), ``u[i, l]`` (i = 0..N-1, l = 0..2, bounds (4)),
    mutable ``x0[j]`` and ``psi``, constraints ``initial`` (x(0) = x0), ``dynamics`` (the prediction
    model's), ``path`` (the model's stage-wise constraints, if any), ``terminal`` (33, NMPC-t only), ``state`` (21, optional), objective ``cost``.
    Variables are initialised by :func:`~.warmstart.cold_start`.

    With ``yaw_variable=True`` (for solvers that compile the model once, e.g.
    :mod:`thrust_nmpc.nmpc.backends.pynumero`), ψ is a variable ``psi`` tied to the mutable parameter
    ``psi_value`` by the linear constraint ``yaw``, so that every measurement (x_k, ψ) enters the
    NLP only through the right-hand sides of linear equality constraints.
    """
    d = problem.design
    veh = problem.vehicle
    model = problem.model
    N, nx, nu = problem.N, model.nx, model.nu
    x0 = as_finite_array("x0", x0, (nx,))
    m = pyo.ConcreteModel(name=f"{d.spec.scheme} N={N}")
    m.I = pyo.RangeSet(0, N)
    m.Iu = pyo.RangeSet(0, N - 1)
    m.J = pyo.RangeSet(0, nx - 1)
    m.L = pyo.RangeSet(0, nu - 1)
    m.x0 = pyo.Param(m.J, mutable=True, initialize={j: float(x0[j]) for j in range(nx)})
    if yaw_variable:
        m.psi_value = pyo.Param(mutable=True, initialize=float(psi))
        m.psi = pyo.Var(initialize=float(psi))
        m.yaw = pyo.Constraint(expr=m.psi == m.psi_value)
    else:
        m.psi = pyo.Param(mutable=True, initialize=float(psi))
    lo, up = veh.u_lower, veh.u_upper
    X_guess, U_guess = cold_start(problem, x0, float(psi))
    m.u = pyo.Var(m.Iu, m.L, bounds=lambda _, i, l: (lo[l], up[l]),
                  initialize=lambda _, i, l: float(U_guess[i, l]))
    m.x = pyo.Var(m.I, m.J, initialize=lambda _, i, j: float(X_guess[i, j]))
    m.initial = pyo.Constraint(m.J, rule=lambda m_, j: m_.x[0, j] == m_.x0[j])
    model.pyomo_dynamics(m)
    model.pyomo_path_constraints(m)

    # ℓ (8) and F (9) of the model's deviations (x(i) − x_e, u(i) − u_e for the paper's model),
    # plus the model's own stage-wise terms (none for the paper's model)
    ex = model.pyomo_state_deviation
    no_ref = np.zeros(nu)
    running = sum(stage_cost(ex(m, i), model.pyomo_input_deviation(m, i), problem.Q, problem.R, no_ref)
                  + model.pyomo_stage_cost(m, i) for i in range(N))
    if problem.terminal:
        m.terminal_value = pyo.Expression(expr=terminal_cost(ex(m, N), problem.P))
        m.terminal = pyo.Constraint(expr=m.terminal_value <= problem.delta)
        m.cost = pyo.Objective(expr=running + m.terminal_value)
    else:
        m.cost = pyo.Objective(expr=running)
    X = problem.state_constraints
    if X is not None:
        m.R_X = pyo.RangeSet(0, len(X.h) - 1)
        m.state = pyo.Constraint(pyo.RangeSet(1, N), m.R_X, rule=lambda m_, i, r: sum(
            float(X.H[r, j]) * m_.x[i, j] for j in range(nx) if X.H[r, j] != 0) <= float(X.h[r]))
    return m


def set_measurement(m: pyo.ConcreteModel, x0, psi: float) -> None:
    """Update the mutable initial state and yaw of a model built by :func:`build_model`."""
    for j in m.J:
        m.x0[j] = float(x0[j])
    if isinstance(m.psi, pyo.Var):
        m.psi_value = float(psi)
    else:
        m.psi = float(psi)


def plan(m: pyo.ConcreteModel) -> tuple[np.ndarray, np.ndarray]:
    """Predicted (x(0..N), u(0..N-1)) currently stored in the model."""
    x = np.array([[pyo.value(m.x[i, j]) for j in m.J] for i in m.I])
    u = np.array([[pyo.value(m.u[i, l]) for l in m.L] for i in m.Iu])
    return x, u


def warm_start(m: pyo.ConcreteModel, x_plan: np.ndarray, u_plan: np.ndarray) -> None:
    """Load an initial guess (N+1, nx), (N, nu) into the model's variables."""
    for i in m.I:
        for j in m.J:
            m.x[i, j].set_value(float(x_plan[i, j]), skip_validation=True)
    for i in m.Iu:
        for l in m.L:
            m.u[i, l].set_value(float(u_plan[i, l]), skip_validation=True)
