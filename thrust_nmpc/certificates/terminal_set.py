"""Beyond (34): the largest terminal level δ for which u_loc (22) stays in U (4), and the U_z that
Γ (31) must use on a given X_f.  Used by the horizon certificates (``delta_rule="exact"``)."""

from __future__ import annotations

import math

import numpy as np

from ..model.local_controller import FeedbackGains
from ..model.vehicle import Vehicle


def largest_admissible_delta(P: np.ndarray, gains: FeedbackGains, vehicle: Vehicle,
                             n_angles: int = 1441) -> tuple[float, str]:
    """Largest δ such that u_loc(x) ∈ U (4) for every x with xᵀPx <= δ and every ψ ∈ [−π, π].

    Exact replacement of the conservative (34).  With v = Kx (23): for all ψ, |θ_loc| <= ε_c and
    |φ_loc| <= ε_c both reduce to  ‖(v_x, v_y)‖ <= tan ε_c (v_z + g)  (a cone C_ε), and
    T_loc <= T_limit to ‖v + g e_z‖ <= T_limit (a ball); T_loc >= 0 always.  The image of
    {xᵀPx <= δ} under K is {vᵀW⁻¹v <= δ}, W = K P⁻¹ Kᵀ, so

        δ* = min( min_{v ∈ ∂C_ε} vᵀW⁻¹v ,  min_{‖v + g e_z‖ = T_limit} vᵀW⁻¹v ).

    On the cone, for each azimuth a the minimum over the generatrix is a 1-D quadratic (closed
    form); over a, and on the sphere, a fine grid is refined by a local minimiser.  Returns
    (δ*, binding) with binding "angles" or "thrust"."""
    from scipy.optimize import minimize, minimize_scalar

    K = gains.K
    W = K @ np.linalg.solve(P, K.T)
    Wi = np.linalg.inv(0.5 * (W + W.T))
    g, t = vehicle.g, math.tan(vehicle.eps_c)
    c0 = np.array([0.0, 0.0, -g])

    def cone_value(a):
        a = np.atleast_1d(a)
        d = np.stack([np.cos(a), np.sin(a), np.full_like(a, 1 / t)], -1)
        dWd = np.einsum("ni,ij,nj->n", d, Wi, d)
        dWc = d @ Wi @ c0
        r = np.maximum(-dWc / dWd, 0.0)
        v = r[:, None] * d + c0
        return np.einsum("ni,ij,nj->n", v, Wi, v)

    a = np.linspace(-np.pi, np.pi, n_angles)
    vals = cone_value(a)
    i = int(np.argmin(vals))
    h = a[1] - a[0]
    res = minimize_scalar(lambda s: float(cone_value(s)[0]), bounds=(a[i] - h, a[i] + h), method="bounded",
                          options={"xatol": 1e-12})
    d_cone = float(min(res.fun, vals[i]))

    T = vehicle.T_limit

    def sphere_value(angles):
        b, az = np.atleast_1d(angles[0]), np.atleast_1d(angles[1])
        v = c0 + T * np.stack([np.sin(b) * np.cos(az), np.sin(b) * np.sin(az), np.cos(b)], -1)
        return np.einsum("...i,ij,...j->...", v, Wi, v)

    B, AZ = np.meshgrid(np.linspace(0, np.pi, 361), np.linspace(-np.pi, np.pi, 361), indexing="ij")
    sv = sphere_value((B, AZ))
    j = np.unravel_index(int(np.argmin(sv)), sv.shape)
    res2 = minimize(lambda z: float(sphere_value(z)[0]), x0=[B[j], AZ[j]], method="Nelder-Mead",
                    options={"xatol": 1e-12, "fatol": 1e-14})
    d_sphere = float(min(res2.fun, sv[j]))
    return (d_cone, "angles") if d_cone <= d_sphere else (d_sphere, "thrust")


def max_abs_uz(P: np.ndarray, gains: FeedbackGains, delta: float) -> float:
    """max_{xᵀPx <= δ} |u_z(x)| = sqrt(δ K_z P⁻¹ K_zᵀ), the U_z that Γ (31) must use on X_f."""
    kz = gains.K[2]
    return float(math.sqrt(delta * kz @ np.linalg.solve(P, kz)))
