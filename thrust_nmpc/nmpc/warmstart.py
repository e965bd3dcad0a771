"""The one warm-start shift and the cold-start guess of the NMPC solve paths.

After a converged solve (x*(·|k), u*(·|k)), the start of the next solve is the candidate of the
stability proofs (Theorem 1; Proposition 4's (45)): the plan shifted by one stage, completed by the
local controller, u(i) = u*(i+1|k) for i < N−1, u(N−1) = u_loc(x*(N|k)) (22) (projected onto U (4),
which inside X_f it already is), x(i) = x*(i+1|k) and x(N) = F(x*(N|k), u(N−1)) by the prediction
model; the first state is then replaced by the new measurement.  For NMPC-t this start is feasible
whenever the previous plan was (X_f is invariant under u_loc).  Multipliers attached to stages are
shifted by one stage, the last repeated (:func:`shift_sequence`).

A first solve (or one after ``reset``) starts from the prediction model's local-controller rollout
(:func:`cold_start`): u_loc (22) projected onto U at every stage and the states it produces.  Far
from the origin this saturated feedback still points the thrust towards the equilibrium, which
gives IPOPT a start from which it converges where the hover guess does not (e.g. u-NMPC from
y = 5 m, tested).
"""

from __future__ import annotations

import numpy as np

from ..checks import integer


def shift_sequence(seq: np.ndarray) -> np.ndarray:
    """Stage-wise sequence shifted by one stage, its last entry repeated (axis 0)."""
    seq = np.asarray(seq)
    return np.concatenate([seq[1:], seq[-1:]], axis=0)


def shift_plan(X: np.ndarray, U: np.ndarray, psi: float, problem) -> tuple[np.ndarray, np.ndarray]:
    """(x(0..N), u(0..N-1)) shifted by one stage and completed by the local controller (module doc)."""
    model = problem.model
    u_tail = model.admissible_local_input(X[-1], psi)
    Us = np.concatenate([U[1:], u_tail[None]], axis=0)
    Xs = np.concatenate([X[1:], model.step(X[-1], u_tail, psi)[None]], axis=0)
    return Xs, Us


def cold_start(problem, x0: np.ndarray, psi: float) -> tuple[np.ndarray, np.ndarray]:
    """The guess of a first solve: the local controller's rollout from x0 (module doc)."""
    return problem.model.rollout(np.asarray(x0, float), psi, problem.N)


#: sign patterns of the restarts' roll/pitch dither (attempt 1, 2, ...)
_DITHER = ((1, 1), (1, -1), (-1, 1), (-1, -1))


def perturbed_start(problem, x0: np.ndarray, psi: float, attempt: int) -> tuple[np.ndarray, np.ndarray]:
    """A restart's guess: the cold start with its roll and pitch dithered by ±ε_c/4, alternating
    over the stages with the sign pattern of ``attempt`` (1, 2, ...), projected onto U (4), and the
    states the prediction model gives for these inputs.

    Why: a state with a symmetry (e.g. x = 0 and ψ = 0, so θ = 0 in the cold start) is a KKT point
    of the symmetric subspace where the gradient across it vanishes; such points are often saddles
    (a tilt that lowers the vertical thrust at a thrust closer to g is cheaper in (8)), where IPOPT
    converges slowly or stops.  The dither starts the solver off that subspace."""
    integer("attempt", attempt, low=1)
    model = problem.model
    veh = model.vehicle
    X, U = cold_start(problem, x0, psi)
    sp, st = _DITHER[(attempt - 1) % len(_DITHER)]
    amp = veh.eps_c / 4 * (1 + (attempt - 1) // len(_DITHER))
    alt = (-1.0) ** np.arange(len(U))
    U = U.copy()
    U[:, 1] += sp * amp * alt
    U[:, 2] += st * amp * alt
    U = veh.saturate(U)
    for i in range(len(U)):
        X[i + 1] = model.step(X[i], U[i], psi)
    return X, U
