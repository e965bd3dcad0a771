"""Numerical audit of an inner-loop-aware design (:mod:`.flight`) on its own prediction model.

Samples X_f = {eᵀPe <= δ} (half on its boundary, half inside) for each yaw ψ of a grid and each
bias d of a sample of the ball ‖d‖ <= ``disturbance_bound`` (d = 0 included), builds the world-
frame state x = x_s(d, ψ) + e (position and velocity rotated back from the yaw frame), applies the
local controller s = s_s + K e and one step of the model's numpy equations
(:func:`thrust_nmpc.model.inner_loop.step_array` — what the NMPC predicts with), and checks:

(i)   s ∈ U (4)                                             the support-function bound of δ
(i')  |s − s_prev| <= r (designs with rate limits)          the rate limits' support-function bound
(ii)  F(e⁺) − F(e) + ℓ(e, s − s_s) <= 0                     Assumption 1 / (13): the decrease
(iii) F(e⁺) <= ρ F(e)                                       the contraction ρ = 1 − q
(iv)  (F(e⁺) − F(e) + ℓ)/ℓ <= the proved bound ``excess``   the remainder bound holds at the samples
(v)   |2φ₂ᵀ P A_d e| / (√δ ℓ) <= the proved cross-term bound  the directional remainder bound, with
      φ₂ = e⁺ − A_d e and A_d the closed loop linearised at the sample's own biased steady state

ℓ is the design's stage cost with its rate term (:meth:`~.flight.FlightSpec.stage_cost`).
Margins are positive when the statement holds; (i), (i') in the inputs' units, (ii)-(iii) divided by
‖e‖², (iv) dimensionless.  (iv) checks the proof's arithmetic against the model's own step: a
sample above the proved bound would mean the structure the proof uses is not the model's.
"""

from __future__ import annotations

import numpy as np

from ..model.costs import quadratic_form
from ..model.inner_loop import (Discretisation, deviation_array, from_yaw_frame, hover_outputs,
                                 steady_state_terms, step_array, target_state)
from .audit import AuditReport, CheckResult
from .ellipsoid import Ellipsoid

CHECKS = {
    "input_admissible": "(i) local input in U (4)",
    "rate_admissible": "(i') local set-point change within the rate limits",
    "decrease": "(ii) F(e+) - F(e) + l(e, Ke) <= 0 (13)",
    "contraction": "(iii) F(e+) <= rho F(e)",
    "remainder_bound": "(iv) sampled decrease within the proved bound",
    "cross_bound": "(v) sampled remainder cross term within its bound",
}


def sample_biases(bound: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """d = 0 and ``n − 1`` biases in the ball ‖d‖ <= bound (half on its sphere)."""
    if bound <= 0 or n <= 1:
        return np.zeros((1, 3))
    s = rng.standard_normal((n - 1, 3))
    s /= np.linalg.norm(s, axis=1, keepdims=True)
    r = np.where(np.arange(n - 1) % 2 == 0, 1.0, rng.random(n - 1) ** (1 / 3))
    return np.vstack([np.zeros(3), bound * r[:, None] * s])


def flight_audit_margins(design: FlightDesign, e: np.ndarray, psi: np.ndarray, d: np.ndarray) -> dict:
    """Margins of (i)-(iv) at deviations ``e`` (n, nz) (yaw frame), yaws ``psi`` (n,), biases ``d`` (n, 3)."""
    spec = design.spec
    veh, loop, lay = spec.vehicle, spec.loop, spec.layout
    nz = lay.nz
    disc = Discretisation.of(loop, veh.dt, lay)
    xs = target_state(d if lay.disturbance else np.zeros_like(d), psi, loop, lay, veh.g)
    e_full = np.zeros((len(e), lay.nx))
    e_full[:, :nz] = e
    x = xs + from_yaw_frame(e_full, psi)
    e0, s_s = deviation_array(x, psi, loop, lay, veh.g)
    u = s_s + e0[:, :nz] @ design.K.T
    xp = step_array(x, u, psi, loop, lay, disc, veh.g)
    ep = deviation_array(xp, psi, loop, lay, veh.g)[0][:, :nz]
    P = design.P_state
    F0, F1 = quadratic_form(e0[:, :nz], P), quadratic_form(ep, P)
    ell = spec.stage_cost(e0[:, :nz], u - s_s)
    n2 = np.maximum(np.einsum("ni,ni->n", e, e), 1e-300)
    dec = F1 - F0 + ell
    # (v): φ₂ = e⁺ − A_d e at the sample's biased steady state y_s (yaw frame: a_0 at ψ = 0)
    if lay.disturbance:
        y_s = np.stack(np.broadcast_arrays(*steady_state_terms([d[:, 0], d[:, 1], d[:, 2]], psi, veh.g, loop)[0]), -1)
    else:
        y_s = np.broadcast_to(np.array(hover_outputs(veh.g)), (len(e), 3))
    A_d = design.closed_loop_at(y_s)
    ez = e0[:, :nz]
    lin_e = np.einsum("nij,nj->ni", A_d, ez)
    phi2 = ep - lin_e
    cross = np.abs(2 * np.einsum("ni,ij,nj->n", phi2, P, lin_e)) / (np.sqrt(design.delta) * np.maximum(ell, 1e-300))
    if spec.rate_limit is not None:
        rate = np.min(spec.rate_limit - np.abs(u - x[:, lay.i_setpoint]), axis=1)
    else:
        rate = np.full(len(u), np.inf)
    return {
        "input_admissible": np.min(veh.input_margin(u), axis=1),
        "rate_admissible": rate,
        "decrease": -dec / n2,
        "contraction": (design.rho * F0 - F1) / n2,
        "remainder_bound": design.excess - dec / np.maximum(ell, 1e-300),
        "cross_bound": design.remainder.cross_term(design.linear.g) - cross,
    }


def audit_flight_design(design: FlightDesign, n_states: int = 4000, n_psi: int = 7, n_bias: int = 5,
                        seed: int = 0) -> AuditReport:
    """Audit ``design`` at ``n_states`` samples of X_f × ``n_psi`` yaws × ``n_bias`` biases."""
    rng = np.random.default_rng(seed)
    E = Ellipsoid(design.P_state, design.delta)
    nb = n_states // 2
    e = np.vstack([E.sample_boundary(nb, rng), E.sample_interior(n_states - nb, rng)])
    psis = np.linspace(-np.pi, np.pi, n_psi)
    D = sample_biases(design.spec.disturbance_bound, n_bias, rng)
    ee = np.tile(e, (len(psis) * len(D), 1))
    pp = np.repeat(np.tile(psis, len(D)), len(e))
    dd = np.repeat(D, len(psis) * len(e), axis=0)
    margins = flight_audit_margins(design, ee, pp, dd)
    checks = []
    for name, statement in CHECKS.items():
        if name == "rate_admissible" and design.spec.rate_limit is None:
            continue                                   # no rate limits: nothing to check
        m = margins[name]
        k = int(np.argmin(m))
        checks.append(CheckResult(name, statement, True, float(m[k]), ee[k].copy(), float(pp[k])))
    return AuditReport(tuple(checks), n_states=len(e), n_psi=len(psis))
