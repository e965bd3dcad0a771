"""The one warm-start shift and the cold-start guess of the NMPC solve paths.

After a converged solve (x*(·|k), u*(·|k)), the start of the next solve is the candidate of the
stability proofs (Theorem 1; Proposition 4's (45)): the plan shifted by one stage, completed by the
local controller, u(i) = u*(i+1|k) for i < N−1, u(N−1) = u_loc(x*(N|k)) (22) (projected onto U (4),
which inside X_f it already is), x(i) = x*(i+1|k) and x(N) = f(x*(N|k), u(N−1)) by the model (1);
the first state is then replaced by the new measurement.  For NMPC-t this start is feasible
whenever the previous plan was (X_f is invariant under u_loc).  Multipliers attached to stages are
shifted by one stage, the last repeated (:func:`shift_sequence`).
"""

from __future__ import annotations

import numpy as np

from ..certificates.design import Design
from ..model.dynamics import step
from ..model.local_controller import u_loc
from ..model.vehicle import Vehicle


def shift_sequence(seq: np.ndarray) -> np.ndarray:
    """Stage-wise sequence shifted by one stage, its last entry repeated (axis 0)."""
    seq = np.asarray(seq)
    return np.concatenate([seq[1:], seq[-1:]], axis=0)


def shift_plan(X: np.ndarray, U: np.ndarray, psi: float, design: Design) -> tuple[np.ndarray, np.ndarray]:
    """(x(0..N), u(0..N-1)) shifted by one stage and completed by u_loc (module doc)."""
    veh = design.spec.vehicle
    u_tail = veh.saturate(u_loc(X[-1], design.spec.gains, psi, veh))
    Us = np.concatenate([U[1:], u_tail[None]], axis=0)
    Xs = np.concatenate([X[1:], step(X[-1], u_tail, psi, veh)[None]], axis=0)
    return Xs, Us


def cold_start(x0: np.ndarray, N: int, vehicle: Vehicle) -> tuple[np.ndarray, np.ndarray]:
    """The guess of a first solve: hover input u_e at every stage and the state rollout of (1) under
    it, x(i) = Aⁱ x0 (u_e cancels gravity exactly)."""
    U = np.tile(vehicle.u_e, (N, 1))
    X = np.empty((N + 1, 6))
    X[0] = x0
    for i in range(N):
        X[i + 1] = step(X[i], U[i], 0.0, vehicle)
    return X, U
