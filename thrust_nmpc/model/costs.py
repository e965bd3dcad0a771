"""Stage cost ℓ (8) and terminal cost F (9), with x_e = 0 and u_e = [g, 0, 0] (5).

    ℓ(x, u) = ‖x − x_e‖²_Q + ‖u − u_e‖²_R,      F(x) = ‖x − x_e‖²_P.

:func:`quadratic_form` is the one definition of ‖v‖²_W; it accepts numpy arrays (vectorised
over leading dimensions) or sequences of Pyomo expressions (then it returns an expression),
so the formulations and the numpy checks share it.
"""

from __future__ import annotations

import numpy as np


def quadratic_form(v, W: np.ndarray):
    """‖v‖²_W = vᵀ W v.  ``v``: numpy array (..., n) or a length-n sequence of Pyomo terms."""
    if isinstance(v, np.ndarray) and v.dtype != object:
        return np.einsum("...i,ij,...j->...", v, W, v)
    n = len(v)
    return sum(float(W[i, j]) * v[i] * v[j] for i in range(n) for j in range(n) if W[i, j] != 0.0)


def stage_cost(x, u, Q: np.ndarray, R: np.ndarray, u_e: np.ndarray):
    """ℓ(x, u) of (8).  numpy arrays, or sequences of Pyomo terms."""
    if isinstance(u, np.ndarray) and u.dtype != object:
        du = u - u_e
    else:
        du = [u[i] - float(u_e[i]) for i in range(len(u))]
    return quadratic_form(x, Q) + quadratic_form(du, R)


def terminal_cost(x, P: np.ndarray):
    """F(x) of (9)."""
    return quadratic_form(x, P)
