"""Stability ingredients of the inner-loop-aware designs: the quasi-infinite-horizon construction
of Chen & Allgöwer (Automatica 34 (1998) 1205-1217), in its discrete-time form, for the model of
:mod:`thrust_nmpc.model.inner_loop` (first- or second-order attitude responses, dead times, the
previous set-point as a state), and a relaxed-dynamic-programming horizon certificate for u-NMPC
around the same local controller.  numpy/scipy only.

The paper's terminal ingredients rest on the exact feedback linearisation (22), which needs the
attitude to follow its set-point instantly.  With the inner loop's dynamics it does not exist;
instead (``docs/flight-certificates.md`` has the argument in full):

0. **Stage cost** on the deviation e (from the target) and σ = s − s_s:
   ℓ(e, σ) = eᵀQe + σᵀRσ + (σ − S e)ᵀ R_Δ (σ − S e), S e = s_prev − s_s, so that the last term is
   the set-point rate cost ‖s − s_prev‖²_{R_Δ} (do-mpc's ``rterm``; zero without it).  A quadratic
   form of (e, σ) with a cross term: ℓ(e, Ke) = eᵀQ*e with Q* = [I; K]ᵀ W_ℓ [I; K]
   (:meth:`FlightSpec.cost_matrix`).
1. **Local controller**: the LQR gain K of the linearisation (A, B) at hover (yaw frame, d = 0;
   :func:`~thrust_nmpc.model.inner_loop.linear_structure`) for ℓ (with its cross term):
   s = s_s + K e, e the deviation from the target (:func:`~thrust_nmpc.model.inner_loop.deviation_terms`).
2. **Terminal cost** F(e) = eᵀPe with P = κ P_lqr, κ > 1: P solves the Lyapunov equation
   A_Kᵀ P A_K − P = −κ Q*,  A_K = A + BK  (P_lqr solves it with κ = 1).
3. **Terminal set** X_f = {eᵀPe <= δ} with δ the largest level such that
   (i) the local input lies in U (4) on X_f — exact, by support functions, for every steady state
       of a bias ‖d‖ <= ``disturbance_bound`` — and, with rate limits r, |(K − S)e| <= r (exact);
   (ii) the decrease F(e⁺) − F(e) + ℓ(e, Ke) <= 0 holds on X_f, proved by splitting e⁺ into the
       linearisation at the biased steady state and the second-order remainder φ₂: the linear part
       is bounded over a box containing every biased Jacobian by a vertex enumeration (the bound
       is convex in the Jacobian: :func:`linear_margin`), the remainder componentwise by the second
       derivatives of a_0 (3) over the box of inner-loop outputs that X_f reaches, measured against
       ℓ(e, Ke) itself (:func:`remainder_bound`), and the cross term 2φ₂ᵀPA_d e node by node and
       component by component by an S-procedure that keeps the alignment of its multiplier with
       the remainder's quadratic form (:func:`directional_constant`); together
       (:func:`decrease_excess`) F(e⁺) − F(e) + ℓ <= ℓ · (−μ + √δ min(γ·g, cross) + λ_ℓ δ Γ₂) <= 0.
       This is Assumption 1 / (13): X_f is invariant and NMPC-t is stable (Theorem 1's argument,
       for every ψ: the dynamics in the yaw frame do not depend on ψ).
4. **u-NMPC**: with ℓ*(e) = min_σ ℓ(e, σ) >= eᵀQ_ℓe (Q_ℓ = Q + Sᵀ(R⁻¹ + R_Δ⁻¹)⁻¹S, the
   unconstrained minimum over σ; = Q without the previous set-point), on X_f the local controller
   gives V_k(e) <= γ_k ℓ*(e) with
   γ_1 = 1,  γ_k = λmax(Q_ℓ^-½ P Q_ℓ^-½) · min(1, λ_ℓ (1 − ρ^k)/(1 − ρ)),  λ_ℓ = λmax(P^-½ Q* P^-½),
   ρ = 1 − q (the decrease in 3 gives F(e_{i+1}) <= ρ F(e_i) and Σ_{i<k} ℓ_i <= F(e)); Grüne's LP
   (:func:`~.horizon.alpha_lp`) turns them into the smallest certified horizon, on the sublevel
   set {V_N <= δ / λmax(Q_ℓ^-½ P Q_ℓ^-½)} (the chain of :mod:`.horizon`).

What is proved and what is sampled: the bounds of 3 and the support functions are proofs about
the prediction model (up to floating point); :func:`thrust_nmpc.certificates.flight_audit.audit_flight_design`
checks (i), the rate limits, the decrease, the contraction, the remainder bound and its cross term
at sampled states, yaws and biases with the model's own numpy step.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from .. import checks
from ..errors import CertificateError, ParameterError
from ..linalg import eig_max, eig_min, matrix, require_definite
from ..model.costs import quadratic_form
from ..model.inner_loop import InnerLoop, Layout, LinearStructure, hover_jacobian, linear_structure
from ..model.vehicle import Vehicle
from .design import SCHEMES
from .ellipsoid import Ellipsoid
from .horizon import alpha_lp, smallest_horizon

logger = logging.getLogger(__name__)

# ==================================================================================================
# The design-kind protocol (:mod:`.design_kind`) of the inner-loop-aware designs: what the NMPC
# layer, the closed loops, the reports and the campaigns ask of them.  One block: FlightSpec and
# FlightDesign inherit it; the rest of this module does not depend on it.
from ..checks import integer  # noqa: E402
from .design_kind import CertifiedDesign, DesignSpec, SublevelCertificate, fingerprint  # noqa: E402

#: certificates computed in this process, by the fingerprint of their spec (a certificate is a pure
#: function of the spec; loading the same controller file twice certifies it once)
_CERTIFIED: dict = {}
_CERTIFIED_KEEP = 32


class _FlightSpecKind(DesignSpec):
    def certify(self) -> "FlightDesign":
        """The terminal ingredients and the horizon certificate of this spec (:func:`certify_flight`),
        remembered per process by the spec's :func:`~.design_kind.fingerprint` (the design
        returned carries this spec object)."""
        key = fingerprint(self)
        design = _CERTIFIED.get(key)
        if design is None:
            design = certify_flight(self)
            if len(_CERTIFIED) >= _CERTIFIED_KEEP:
                _CERTIFIED.pop(next(iter(_CERTIFIED)))
            _CERTIFIED[key] = design
        else:
            logger.debug("%s: certificate of an identical spec reused", self.name)
        return design if design.spec is self else dataclasses.replace(design, spec=self)


class _FlightDesignKind(CertifiedDesign):
    prediction_model = "thrust_nmpc.nmpc.inner_loop_model:InnerLoopModel"
    # casadi_sqp's convexified fallback fails far from hover on the inner-loop model (results/campaigns.md)
    default_solver = "casadi_ipopt"
    carries_horizon_certificate = True

    @property
    def inner_loop(self) -> InnerLoop:
        """The inner loop of the prediction model (the spec's)."""
        return self.spec.loop

    def check_state_constraints(self, X) -> None:
        raise ParameterError("state_constraints are not supported with an inner-loop design: its X_f is measured "
                             "from a target that moves with the estimated bias, so Remark 1's check X_f ⊆ X does "
                             "not apply")

    def audit(self, **sizes):
        """The sampled audit of the terminal ingredients (:func:`~.flight_audit.audit_flight_design`)."""
        from .flight_audit import audit_flight_design
        return audit_flight_design(self, **sizes)

    def verdict(self, audit=None, N: int | None = None) -> tuple[bool, str]:
        """:func:`flight_verdict`."""
        return flight_verdict(self, audit, N)

    def horizon_certificate(self, N: int) -> SublevelCertificate:
        """The relaxed-DP certificate of u-NMPC at horizon N from the design's γ_k (module doc, point 4)."""
        N = integer("N", N, low=2)
        alpha = alpha_lp(self.gammas[:N]) if N <= len(self.gammas) else float("nan")
        return SublevelCertificate(N, self.sublevel if alpha > 0 else None, float(alpha), self.N_min,
                                   "relaxed DP around the LQR (certificates/flight.py)")

    def closed_loop_at(self, y_s) -> np.ndarray:
        """A_d = A_K + Σ_n W_n (J(y_s) − J(hover)) N_n (..., nz, nz): the closed loop linearised at
        the biased steady-state outputs ``y_s`` (..., 3) (module doc, point 3 (ii))."""
        return biased_closed_loop(self.structure, self.K, output_jacobian(y_s) - hover_jacobian(self.spec.vehicle.g))

    def certificate_text(self, audit=None) -> str:
        """The certificate of the inner-loop-aware design, with the audit's worst margins when given."""
        d, s = self, self.spec
        v, lp = s.vehicle, s.loop
        lin = d.linear
        lines = [
            f"Certificate: {s.name}  [{s.scheme}, inner-loop model, N = {s.N}]",
            f"  vehicle      {v.name}: g = {v.g} m/s², Δt = {v.dt} s, T_limit = {v.T_limit} m/s², "
            f"ε_c = {np.degrees(v.eps_c):.4g}°",
            f"  inner loop   τ_φ = {lp.tau_roll:g} s, τ_θ = {lp.tau_pitch:g} s, τ_T = {lp.tau_thrust:g} s; gains "
            f"k_φ = {lp.gain_roll:g}, k_θ = {lp.gain_pitch:g}, k_T = {lp.gain_thrust:g}; RK4 substeps {lp.substeps}",
            f"  states       {', '.join(s.layout.state_names)}"
            + (f"  (offset-free: bias d certified for ‖d‖ <= {s.disturbance_bound:g} m/s²)" if s.offset_free else ""),
            f"  LQR          K = {np.array2string(d.K, precision=3, suppress_small=True, max_line_width=200)}",
            f"               spectral radius of A + BK = {max(abs(np.linalg.eigvals(d.A_K))):.4f}; "
            f"DARE residual {d.lqr_residual:.2g}",
            f"  P            κ P_lqr, κ = {s.kappa:g}; λ(P) ∈ [{eig_min(d.P_state):.4g}, {eig_max(d.P_state):.4g}]",
            f"  linear part  μ = {lin.mu:.4f} (κ − 1 at d = 0) over {lin.vertices} vertices of the biased Jacobians",
            f"  δ            {d.delta:.6g}  (inputs in U: {d.delta_input:.6g}; remainder dominated: "
            f"{d.delta_remainder:.6g}; binding: {d.binding}); proved δ / input-limited δ = "
            f"{d.delta / d.delta_input:.1%}",
            f"               proved (F(e⁺) − F(e) + ℓ)/ℓ <= {d.excess:.3g} on X_f; semi-axes "
            f"{np.array2string(d.terminal_set_state.semi_axes(), precision=4)}",
            f"               remainder: |2φ₂ᵀPA_d e| <= {d.remainder.cross_term(lin.g):.4g} √δ ℓ "
            f"({'directional S-procedure bound' if d.remainder.cross < d.remainder.gamma @ lin.g else 'componentwise bound'}"
            f"; componentwise γ·g = {d.remainder.gamma @ lin.g:.4g}), φ₂ᵀPφ₂ <= {d.remainder.Gamma2:.4g} ℓ²",
            f"               inner-loop outputs covered: T ∈ [{d.remainder.box[0]:.4f}, {d.remainder.box[1]:.4f}], "
            f"|φ| <= {d.remainder.box[2]:.4f}, |θ| <= {d.remainder.box[3]:.4f}",
            f"  ρ            {d.rho:.6f}  (F(e⁺) <= ρ F(e) on X_f)",
            f"  u-NMPC       γ_2 = {d.gammas[1]:.4f} (γ_k <= {d.gammas.max():.4f}); smallest certified horizon "
            f"N_min = {d.N_min}; α_N at N = {s.N}: {d.alpha:.4g}; covers V_N <= {d.sublevel:.4g}",
            f"               no certificate around this K covers V_N above {d.sublevel_cap:.4g} (any P, δ, γ_k, N: "
            f"its inputs leave U on {{eᵀQ_ℓe <= c}} beyond; proved)",
        ]
        if audit is not None:
            lines.append(f"  audit        {audit.n_states} states of X_f × {audit.n_psi} yaw angles ψ × sampled biases "
                         f"‖d‖ <= {s.disturbance_bound:g} (d = 0 included), worst margins:")
            for c in audit.checks:
                tag = "ok " if c.passed else "FAIL"
                lines.append(f"    [{tag}] {c.statement:<50} {c.worst_margin: .4e}  at ψ = {c.worst_psi:+.3f}")
        lines.append(f"  verdict      {self.verdict(audit)[1]}")
        return "\n".join(lines)
# ==================================================================================================


@dataclass(frozen=True, eq=False)
class FlightSpec(_FlightSpecKind):
    """What the designer chooses for an inner-loop-aware design.

    Attributes
    ----------
    scheme : {"nmpc-t", "u-nmpc"}
    vehicle : Vehicle
        g, Δt and the input set U (4) of the set-points.
    loop : InnerLoop
        The inner loop's lags and gains (:mod:`thrust_nmpc.model.inner_loop`).
    Q_state : array (n, n)
        Stage weight of the vehicle's states (p, v, φ, θ, [T], [φ̇, θ̇]) (8); positive definite.
    R : array (3, 3)
        Stage weight of the set-points' deviation from their target (8); positive definite (LQR).
    rate_weight : array (3, 3)
        R_Δ: weight of the set-point rate ‖s − s_prev‖² (do-mpc's ``rterm``); positive
        semi-definite, 0 = none; positive definite whenever the model carries the previous
        set-point (a rate cost, rate limits or a dead time of the inner loop).
    rate_limit : array (3,) or None
        |s − s_prev| <= rate_limit per sample (T [m/s²], φ, θ [rad]; inf: none in a channel).
    N : int
        Prediction horizon.
    kappa : float
        Margin κ > 1 of the terminal cost P = κ P_lqr (room for the nonlinearity).
    offset_free : bool
        Carry a constant acceleration bias d (3 states, d⁺ = d) estimated by the controller, and
        measure the costs from the target it shifts to (:mod:`thrust_nmpc.nmpc.inner_loop_model`).
    disturbance_bound : float
        ‖d‖ [m/s²] over which X_f is certified (offset-free designs; 0 otherwise).
    name : str
    """

    scheme: str
    vehicle: Vehicle
    loop: InnerLoop
    Q_state: np.ndarray
    R: np.ndarray
    N: int
    kappa: float = 1.2
    offset_free: bool = True
    disturbance_bound: float = 0.5
    name: str = "flight design"
    rate_weight: np.ndarray | float = 0.0
    rate_limit: np.ndarray | None = None

    def __post_init__(self):
        if self.scheme not in SCHEMES:
            raise ParameterError(f"scheme={self.scheme!r} is not one of {SCHEMES}")
        if not isinstance(self.vehicle, Vehicle):
            raise ParameterError(f"vehicle={self.vehicle!r} must be a Vehicle")
        if not isinstance(self.loop, InnerLoop):
            raise ParameterError(f"loop={self.loop!r} must be an InnerLoop")
        object.__setattr__(self, "rate_weight", require_definite("rate_weight", matrix("rate_weight", self.rate_weight, 3),
                                                                 semi=True))
        if self.rate_limit is not None:
            lim = checks.vector("rate_limit", self.rate_limit, finite=False)
            lim = np.full(3, float(lim)) if lim.ndim == 0 else lim
            if lim.shape != (3,) or np.any(np.isnan(lim)) or np.any(lim <= 0):
                raise ParameterError(f"rate_limit={lim.tolist()} must be a number or 3 numbers > 0 per sample "
                                     f"(T [m/s²], roll, pitch [rad]; inf: no limit)")
            object.__setattr__(self, "rate_limit", None if np.all(np.isinf(lim)) else lim)
        n = self.layout.n_physical
        object.__setattr__(self, "Q_state", require_definite("Q", matrix("Q", self.Q_state, n)))
        object.__setattr__(self, "R", require_definite("R", matrix("R", self.R, 3)))
        if self.layout.setpoint and eig_min(self.rate_weight) <= 1e-12 * max(1.0, float(np.abs(self.rate_weight).max())):
            why = "; ".join(w for w, on in (("a dead time of the inner loop", self.loop.delayed),
                                             ("rate limits", self.rate_limit is not None),
                                             ("a rate cost", True)) if on)
            raise ParameterError(f"rate_weight={self.rate_weight.diagonal().tolist()} (diagonal) must be positive definite: "
                                 f"the model carries the previous set-point ({why}) and the certificates "
                                 f"weigh it through the rate cost")
        if isinstance(self.N, bool) or not isinstance(self.N, (int, np.integer)) or self.N < 1:
            raise ParameterError(f"N={self.N!r} must be an integer >= 1")
        object.__setattr__(self, "N", int(self.N))
        k = self.kappa
        if isinstance(k, bool) or not isinstance(k, (int, float)) or not math.isfinite(k) or k <= 1:
            raise ParameterError(f"kappa={k!r} must be a number > 1 (P = κ P_lqr needs room for the nonlinearity)")
        object.__setattr__(self, "kappa", float(k))
        if not isinstance(self.offset_free, bool):
            raise ParameterError(f"offset_free={self.offset_free!r} must be true or false")
        b = self.disturbance_bound
        if isinstance(b, bool) or not isinstance(b, (int, float)) or not math.isfinite(b) or b < 0:
            raise ParameterError(f"disturbance_bound={b!r} must be a number >= 0 [m/s²]")
        if b >= self.vehicle.g / 2:
            raise ParameterError(f"disturbance_bound={b!r} must be < g/2 = {self.vehicle.g / 2:g}")
        object.__setattr__(self, "disturbance_bound", float(b) if self.offset_free else 0.0)

    @property
    def rates(self) -> bool:
        """A set-point rate cost or rate limit is part of the design."""
        return bool(np.any(np.asarray(self.rate_weight) != 0)) or self.rate_limit is not None

    @property
    def layout(self) -> Layout:
        return Layout.of(self.loop, disturbance=self.offset_free, setpoint=self.rates)

    @property
    def Q(self) -> np.ndarray:
        """Stage weight of the prediction model's whole state (the previous set-point and the bias
        blocks are 0: the first is weighed by the rate cost, the second has deviation 0)."""
        nx, n = self.layout.nx, self.layout.n_physical
        Q = np.zeros((nx, nx))
        Q[:n, :n] = self.Q_state
        return Q

    @property
    def selector(self) -> np.ndarray:
        """S (3, nz): S e = s_prev − s_s, the previous set-point's deviation (zeros without it)."""
        lay = self.layout
        S = np.zeros((3, lay.nz))
        if lay.setpoint:
            S[:, lay.i_setpoint] = np.eye(3)
        return S

    def cost_matrix(self) -> np.ndarray:
        """W_ℓ (nz + 3, nz + 3): ℓ(e, σ) = [e; σ]ᵀ W_ℓ [e; σ] on the steered deviation e and
        σ = s − s_s (module doc, point 0)."""
        lay, Rd = self.layout, self.rate_weight
        nz = lay.nz
        S = self.selector
        W = np.zeros((nz + 3, nz + 3))
        W[:lay.n_physical, :lay.n_physical] = self.Q_state
        W[:nz, :nz] += S.T @ Rd @ S
        W[nz:, nz:] = self.R + Rd
        W[:nz, nz:] = -S.T @ Rd
        W[nz:, :nz] = -Rd @ S
        return W

    def stage_cost(self, e, sigma) -> np.ndarray:
        """ℓ(e, σ) (numpy, vectorised over leading axes): e (..., nz), σ (..., 3)."""
        e, sigma = np.asarray(e, float), np.asarray(sigma, float)
        return quadratic_form(np.concatenate([e, sigma], axis=-1), self.cost_matrix())

    def least_cost_matrix(self) -> np.ndarray:
        """Q_ℓ (nz, nz): min over σ of ℓ(e, σ) = eᵀQ_ℓe (unconstrained; a lower bound of ℓ*)."""
        W = self.cost_matrix()
        nz = self.layout.nz
        Qz, N, Rt = W[:nz, :nz], W[:nz, nz:], W[nz:, nz:]
        Ql = Qz - N @ np.linalg.solve(Rt, N.T)
        return 0.5 * (Ql + Ql.T)

    def replace(self, **changes) -> "FlightSpec":
        from dataclasses import replace
        return replace(self, **changes)


@dataclass(frozen=True, eq=False)
class RemainderBound:
    """The proved bounds of the second-order remainder φ₂ on X_f at the level ``delta`` (module doc,
    point 3 (ii); :func:`remainder_bound`): componentwise |φ₂,i(e)| <= ½ γ_i ℓ(e, Ke); Γ₂ the bound
    of φ₂ᵀPφ₂ / ℓ²; ``cross`` the directional bound of |2φ₂ᵀPA_E e| / (√δ ℓ) (nan: not computed);
    ``box`` the inner-loop outputs covered: (T_min, T_max, |φ| max, |θ| max)."""

    delta: float
    gamma: np.ndarray
    Gamma2: float
    box: tuple[float, float, float, float]
    cross: float = float("nan")

    def cross_term(self, g: np.ndarray) -> float:
        """The bound of |2φ₂ᵀPA_E e| / (√δ ℓ) used in the decrease: the better of the componentwise
        product γ·g and the directional ``cross``."""
        prod = float(self.gamma @ g)
        return prod if not math.isfinite(self.cross) else min(prod, self.cross)


@dataclass(frozen=True, eq=False)
class FlightDesign(_FlightDesignKind):
    """An inner-loop-aware design and its certificate (module doc).

    Attributes
    ----------
    spec : FlightSpec
    structure : LinearStructure   the model's affine-plus-nonlinear form and its linearisation (A, B).
    K : (3, nz)        LQR gain (yaw frame): s = s_s + K e.
    P_lqr : (nz, nz)   the DARE solution; P_state = κ P_lqr the terminal weight.
    Q_star : (nz, nz)  Q + KᵀRK.
    q : float          λmin(P^-½ Q* P^-½) (ρ = 1 − q).
    linear : LinearMargin  the linear part of the decrease over the biased steady states (μ = κ − 1 at d = 0).
    delta : float      the level of X_f: min(delta_input, delta_remainder).
    delta_input, delta_remainder : float   the largest levels for (i) (inputs in U and rate limits) and for (ii).
    delta_rate : float the largest level for the rate limits alone (inf without them).
    binding : str      which of them binds ("inputs", "rate limits" or "remainder").
    remainder : RemainderBound  the bound at δ.
    excess : float     the proved bound of (F(e⁺) − F(e) + ℓ)/ℓ on X_f (<= 0: Assumption 1 holds).
    steady_box : (T_s min, T_s max, |φ_s| max, |θ_s| max) over ‖d‖ <= disturbance_bound.
    rho : float        1 − q: F(e⁺) <= ρ F(e) on X_f.
    lqr_residual : float  max |A_Kᵀ P_lqr A_K − P_lqr + Q*|.
    gammas : (n,)      γ_k of the u-NMPC bound, k = 1..n (n >= N).
    N_min : int | None smallest horizon with α_N > 0 (u-NMPC; None above the search range).
    alpha : float      α_N at the spec's N by the LP (nan for N < 2).
    sublevel : float   c_ℓ = δ / λmax(Q^-½ P Q^-½): the u-NMPC certificate covers {V_N <= c_ℓ}.
    """

    spec: FlightSpec
    structure: LinearStructure
    K: np.ndarray
    P_lqr: np.ndarray
    Q_star: np.ndarray
    q: float
    linear: LinearMargin
    delta: float
    delta_input: float
    delta_remainder: float
    binding: str
    remainder: RemainderBound
    excess: float
    steady_box: tuple[float, float, float, float]
    rho: float
    lqr_residual: float
    gammas: np.ndarray
    N_min: int | None
    alpha: float
    sublevel: float
    P_source: str = field(default="κ P_lqr (DARE)")
    delta_rate: float = float("inf")

    @property
    def sublevel_cap(self) -> float:
        """The largest level any certificate of this kind around the local controller K could cover:
        min_j m_j² / (K_j Q_ℓ⁻¹ K_jᵀ), m the input margins (:func:`input_margins`).  Why: the chain
        of :mod:`.horizon` covers {V_N <= c} only when {eᵀQ_ℓe <= c} ⊆ X_f (V_N >= ℓ* >= eᵀQ_ℓe at
        every point of an optimal trajectory), and on X_f the local input s_s + Ke must lie in U,
        i.e. |K_j e| <= m_j; the support function of {eᵀQ_ℓe <= c} in the direction K_j is
        sqrt(c K_j Q_ℓ⁻¹ K_jᵀ).  It holds for every terminal weight P, level δ, κ, growth bound γ_k
        and horizon N (``docs/flight-certificates.md``, "What no certificate of this kind can do")."""
        m = input_margins(self.spec, self.steady_box)
        Qi = np.linalg.inv(self.spec.least_cost_matrix())
        return float(np.min(m**2 / np.einsum("ij,jk,ik->i", self.K, Qi, self.K)))

    @property
    def P_state(self) -> np.ndarray:
        """Terminal weight of the steered states, κ P_lqr."""
        return self.spec.kappa * self.P_lqr

    @property
    def P(self) -> np.ndarray:
        """Terminal weight of the prediction model's whole state (identity on the bias block, whose
        deviation is identically 0), so that X_f is an :class:`Ellipsoid` of the model's dimension."""
        nx, nz = self.spec.layout.nx, self.spec.layout.nz
        P = np.eye(nx)
        P[:nz, :nz] = self.P_state
        return P

    @property
    def terminal_set(self) -> Ellipsoid:
        """X_f = {e : eᵀPe <= δ} in the deviation coordinates of the model (module doc)."""
        return Ellipsoid(self.P, self.delta)

    @property
    def terminal_set_state(self) -> Ellipsoid:
        """X_f on the steered states only."""
        return Ellipsoid(self.P_state, self.delta)

    @property
    def A_K(self) -> np.ndarray:
        return self.structure.A + self.structure.B @ self.K

    @property
    def horizon_certified(self) -> bool:
        """u-NMPC: α_N > 0 at the spec's horizon (NMPC-t: the terminal ingredients hold for any N)."""
        return bool(self.alpha > 0)

    def to_dict(self) -> dict:
        s = self.spec
        return {"name": s.name, "scheme": s.scheme, "model": "inner-loop", "N": s.N,
                "inner_loop": s.loop.to_dict(), "offset_free": s.offset_free,
                "rate_weight": s.rate_weight.tolist(),
                "rate_limit": None if s.rate_limit is None else s.rate_limit.tolist(), "delta_rate": self.delta_rate,
                "disturbance_bound": s.disturbance_bound, "kappa": s.kappa,
                "K": self.K.tolist(), "P": self.P_state.tolist(), "P_source": self.P_source,
                "delta": self.delta, "delta_input": self.delta_input, "delta_remainder": self.delta_remainder,
                "binding": self.binding, "decrease_excess": self.excess,
                "delta_over_input": self.delta / self.delta_input,
                "remainder_cross": self.remainder.cross_term(self.linear.g),
                "remainder_componentwise": float(self.remainder.gamma @ self.linear.g),
                "remainder_Gamma2": self.remainder.Gamma2,
                "mu": self.linear.mu, "q": self.q, "rho": self.rho, "lqr_residual": self.lqr_residual,
                "steady_box": list(self.steady_box), "remainder_box": list(self.remainder.box),
                "N_min": self.N_min, "alpha": self.alpha, "sublevel": self.sublevel,
                "sublevel_cap": self.sublevel_cap,
                "horizon_certified": self.horizon_certified}


# ------------------------------------------------------------------ the bounds
def steady_state_box(vehicle: Vehicle, bound: float) -> tuple[float, float, float, float]:
    """Ranges of the steady inner-loop outputs y_s = (22) at −d over ‖d‖ <= ``bound``:
    T_s = ‖g e_z − d‖ ∈ [g − b, g + b]; |φ_s| <= asin(b / (g − b)) (|v_xy| <= b, T_s >= g − b);
    |θ_s| <= atan(b / (g − b)) (|v_xy| <= b, v_z + g >= g − b)."""
    g, b = vehicle.g, bound
    return (g - b, g + b, math.asin(min(1.0, b / (g - b))), math.atan(b / (g - b)))


def hessian_bounds(T_abs: float, phi: float, theta: float) -> np.ndarray:
    """Entrywise bounds H̄_i (3, 3, 3) of |∂²a_i/∂y²| of a_0(T, φ, θ) (3) at ψ = 0 over the box
    |T| <= T_abs, |φ| <= phi, |θ| <= theta (y = (T, φ, θ); |sin| <= sin of the bound (<= π/2),
    |cos| <= 1):
    a_x = T cφ sθ, a_y = −T sφ, a_z = T cφ cθ − g."""
    sp, st = math.sin(min(phi, math.pi / 2)), math.sin(min(theta, math.pi / 2))
    T = T_abs
    Hx = [[0, sp * st, 1], [sp * st, T * st, T * sp], [1, T * sp, T * st]]
    Hy = [[0, 1, 0], [1, T * sp, 0], [0, 0, 0]]
    Hz = [[0, sp, st], [sp, T, T * sp * st], [st, T * sp * st, T]]
    return np.array([Hx, Hy, Hz], float)


def jacobian_change_intervals(box: tuple[float, float, float, float], g: float) -> tuple[np.ndarray, np.ndarray]:
    """Entrywise intervals [lo, hi] (3, 3) containing J(y_s) − J(y_e) for every steady state y_s of
    ``box`` (T_s ∈ [T_lo, T_hi], |φ_s| <= φ̄, |θ_s| <= θ̄), J = ∂a_0/∂(T, φ, θ) of (3) at ψ = 0:

        J(y) = [[cφ sθ, −T sφ sθ, T cφ cθ], [−sφ, −T cφ, 0], [cφ cθ, −T sφ cθ, −T cφ sθ]],
        J(y_e) = :func:`~thrust_nmpc.model.inner_loop.hover_jacobian` = [[0, 0, g], [0, −g, 0], [1, 0, 0]]."""
    T_lo, T_hi, p, t = box
    sp, st = math.sin(p), math.sin(t)
    cpt, cp = math.cos(p) * math.cos(t), math.cos(p)
    hi = np.array([[st, T_hi * sp * st, T_hi - g],
                   [sp, g - T_lo * cp, 0.0],
                   [0.0, T_hi * sp, T_hi * st]])
    lo = np.array([[-st, -T_hi * sp * st, T_lo * cpt - g],
                   [-sp, g - T_hi, 0.0],
                   [cpt - 1, -T_hi * sp, -T_hi * st]])
    return lo, hi


def _box_vertices(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The vertices of the box lo <= E <= hi of matrices (entries with lo = hi are fixed)."""
    free = np.flatnonzero((hi - lo).ravel() > 0)
    if free.size > 12:
        raise ParameterError(f"too many free entries ({free.size}) for a vertex enumeration")
    out = np.repeat(lo.ravel()[None], 2 ** free.size, axis=0)
    for b, idx in enumerate(free):
        pick = (np.arange(2 ** free.size) >> b) & 1
        out[:, idx] = np.where(pick, hi.ravel()[idx], lo.ravel()[idx])
    return out.reshape(-1, *lo.shape)


#: the entries of J = ∂a_0/∂(T, φ, θ) of (3) at ψ = 0 (rows a_x, a_y, a_z; columns T, φ, θ) as
#: coeff · T^a · F(φ) · G(θ), F, G ∈ {"s": sin, "c": cos, "1": 1} (:func:`jacobian_change_enclosure`)
JACOBIAN_ENTRIES = (((1, 0, "c", "s"), (-1, 1, "s", "s"), (1, 1, "c", "c")),
                    ((-1, 0, "s", "1"), (-1, 1, "c", "1"), (0, 0, "1", "1")),
                    ((1, 0, "c", "c"), (-1, 1, "s", "c"), (-1, 1, "c", "s")))


def _factor(kind: str, order: int, x: float) -> float:
    """The value at x of the order-th derivative of sin, cos or 1 (signs exact)."""
    if kind == "1":
        return 1.0 if order == 0 else 0.0
    phase = order + (1 if kind == "c" else 0)           # sin^{(k)}(x) = sin(x + kπ/2), cos(x) = sin(x + π/2)
    return math.sin(x + phase * math.pi / 2)


def _factor_bound(kind: str, order: int, b: float) -> float:
    """max over |x| <= b (<= π/2) of |order-th derivative of sin, cos or 1|."""
    if kind == "1":
        return 1.0 if order == 0 else 0.0
    sine_like = (order % 2 == 0) == (kind == "s")       # ±sin or ±cos
    return math.sin(min(b, math.pi / 2)) if sine_like else 1.0


def _jacobian_taylor(box: tuple[float, float, float, float], g: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(D, half, r): J(y_s) − J(y_e) = D·Δy + r for y_s in ``box``, Δy = y_s − y_e with
    |Δy| <= ``half`` = (h_T, φ̄, θ̄), D (3, 3, 3) the exact first derivatives of J at y_e
    (``D[i, j, a]`` = ∂J_ij/∂y_a) and |r_ij| <= ½ |Δy|ᵀ H̄_ij |Δy| <= ``r[i, j]``, H̄ the bounds of
    the second derivatives of J_ij over the box (Taylor with the Lagrange remainder on the
    segment [y_e, y_s], inside the convex box)."""
    T_lo, T_hi, p, t = box
    half = np.array([max(T_hi - g, g - T_lo), p, t])
    T_abs = max(abs(T_lo), abs(T_hi))
    D = np.zeros((3, 3, 3))
    r = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            c, a, F, G = JACOBIAN_ENTRIES[i][j]
            if c == 0:
                continue
            Tp = g ** a
            D[i, j] = c * np.array([a * _factor(F, 0, 0.0) * _factor(G, 0, 0.0),
                                    Tp * _factor(F, 1, 0.0) * _factor(G, 0, 0.0),
                                    Tp * _factor(F, 0, 0.0) * _factor(G, 1, 0.0)])
            Ta = T_abs ** a
            fb = lambda k: _factor_bound(F, k, p)  # noqa: E731
            gb = lambda k: _factor_bound(G, k, t)  # noqa: E731
            H = abs(c) * np.array([[0.0, a * fb(1) * gb(0), a * fb(0) * gb(1)],
                                   [a * fb(1) * gb(0), Ta * fb(2) * gb(0), Ta * fb(1) * gb(1)],
                                   [a * fb(0) * gb(1), Ta * fb(1) * gb(1), Ta * fb(0) * gb(2)]])
            r[i, j] = 0.5 * half @ H @ half
    return D, half, r


def _ball_polytope(n_directions: int = 32) -> np.ndarray:
    """Vertices of a polytope containing the unit ball: the intersection of the half-spaces
    uᵀz <= 1 tangent to the sphere at ``n_directions`` Fibonacci points (32: 60 vertices, radius <= 1.13)."""
    from scipy.spatial import HalfspaceIntersection
    k = np.arange(n_directions) + 0.5
    z = 1 - 2 * k / n_directions
    a = math.pi * (1 + 5 ** 0.5) * k
    U = np.c_[np.sqrt(1 - z * z) * np.cos(a), np.sqrt(1 - z * z) * np.sin(a), z]
    H = HalfspaceIntersection(np.c_[U, -np.ones(len(U))], np.zeros(3))
    V = H.intersections
    if not np.all(U @ V.T <= 1 + 1e-9) or np.min(np.linalg.norm(V, axis=1)) < 1 - 1e-9:
        raise CertificateError("the polytope around the ball of biases is not what it should be")
    return V


def jacobian_change_enclosure(bound: float, vehicle: Vehicle) -> tuple[np.ndarray, np.ndarray]:
    """An enclosure of the biased Jacobian changes J(y_s(d)) − J(y_e), ‖d‖ <= ``bound``, that keeps
    the correlation of the entries (all driven by the same three numbers, and ‖d‖ <= d̄ rather than a
    box of them): returns (L, R) with every change in {L z : z ∈ Z} ⊕ {|R'| <= R}, Z a polytope
    containing the ball ‖z‖ <= d̄ (its vertices: :func:`_ball_polytope`), L = D·G (:func:`_jacobian_taylor`),
    G the map z = (gθ, −gφ, ΔT) ↦ Δy.  Why: a_0(y_s) = −d, and a_0(y) = (T cφ sθ, −T sφ,
    T cφ cθ − g) = z + ε with |ε| <= (d̄ sin θ̄ + g((1 − cos φ̄) sin θ̄ + θ̄ − sin θ̄),
    d̄ sin φ̄ + g(φ̄ − sin φ̄), T_max(1 − cos φ̄ cos θ̄)) on the box of :func:`steady_state_box`, so
    z ∈ Ball(d̄) ⊕ box(ε) and Δy = G z; with the Taylor remainder r of J,
    J(y_s) − J(y_e) ∈ L·Ball(d̄) ⊕ box(|L| ε + r).  Returns (vertices of L·Z (n, 3, 3), R (3, 3))."""
    g, b = vehicle.g, bound
    box = steady_state_box(vehicle, b)
    D, half, r = _jacobian_taylor(box, g)
    _, T_hi, p, t = box
    eps = np.array([b * math.sin(t) + g * ((1 - math.cos(p)) * math.sin(t) + t - math.sin(t)),
                    b * math.sin(p) + g * (p - math.sin(p)),
                    T_hi * (1 - math.cos(p) * math.cos(t))])
    G = np.array([[0.0, 0.0, 1.0], [0.0, -1.0 / g, 0.0], [1.0 / g, 0.0, 0.0]])   # Δy = (ΔT, φ, θ) = G z
    L = np.einsum("ija,ab->ijb", D, G)
    Z = b * _ball_polytope()
    return np.einsum("ijb,vb->vij", L, Z), np.abs(L) @ eps + r


def _enclosure_vertices(lin: np.ndarray, R: np.ndarray, enumerate_entries: int = 9) -> tuple[np.ndarray, np.ndarray]:
    """The vertices (n, 3, 3) of conv(lin) ⊕ {|R'_ij| <= R_ij} over the ``enumerate_entries``
    largest entries of R (a superset of the extreme points of that set: enough for the maximum of
    a convex function), and the rest of R (3, 3), which :func:`_vertex_maxima` bounds by norms."""
    order = np.argsort(R.ravel())[::-1]
    keep = np.zeros(9, bool)
    keep[order[:enumerate_entries]] = True
    keep &= R.ravel() > 0
    Rk = np.where(keep.reshape(3, 3), R, 0.0)
    rv = _box_vertices(-Rk, Rk)                                        # (2^m, 3, 3)
    return (lin[:, None] + rv[None]).reshape(-1, 3, 3), R - Rk


@dataclass(frozen=True, eq=False)
class LinearMargin:
    """The linear part of the decrease condition over the biased steady states, measured against
    ℓ(e, Ke) = eᵀQ*e (module doc): ``mu`` = −max_E λmax(Q*^-½ (A_Eᵀ P A_E − P + Q*) Q*^-½) and
    ``g`` (6,) with g_i = max_E ‖P^-½ A_Eᵀ P E_i‖ (E_i the i-th position/velocity unit vector), over
    the vertices E of a convex set containing every J(y_s) − J(y_e), A_E = A_K + Σ_n W_n E N_n.
    Both are convex in E, so their vertex maxima bound the whole set.  Two enclosures are used,
    and each number is the better of the two bounds: the entrywise box
    (:func:`jacobian_change_intervals`) and the image of the ball of biases with a remainder box
    (:func:`jacobian_change_enclosure`).  At d = 0, μ = κ − 1 exactly.

    Per node n and component i of a_0, the remainder's multiplier in the decrease is the linear form
    e ↦ a_{n,i,E}ᵀe, a_{n,i,E} = 2 A_Eᵀ P (c_n E_{p,i} + b_n E_{v,i}) (:func:`node_directions`):
    ``a0`` (M, 3, nz) is it at E = 0 (d = 0), ``a_radius`` (M, 3) bounds ‖a_{n,i,E} − a0‖_{P⁻¹} and
    ``g_node`` (M, 3) bounds ‖a_{n,i,E}‖_{P⁻¹} over the enclosure (convex in E: vertex maxima, the
    better enclosure of the two)."""

    mu: float
    g: np.ndarray
    vertices: int
    a0: np.ndarray | None = None
    a_radius: np.ndarray | None = None
    g_node: np.ndarray | None = None


def node_directions(st: LinearStructure, P: np.ndarray, A_E: np.ndarray) -> np.ndarray:
    """a_{n,i} = 2 A_Eᵀ P (c_n E_{p,i} + b_n E_{v,i}) (..., M, 3, nz) for closed-loop matrices A_E
    (..., nz, nz): 2φ₂ᵀ P A_E e = Σ_{n,i} r_{n,i} a_{n,i}ᵀ e with φ₂ = Σ_n W_n r_n (module doc)."""
    c, b = st.W[:, 0, 0], st.W[:, 3, 0]
    PA = P @ A_E                                               # rows E_jᵀ P A_E
    return 2 * (c[:, None, None] * PA[..., None, :3, :] + b[:, None, None] * PA[..., None, 3:6, :])


def biased_closed_loop(st: LinearStructure, K: np.ndarray, E: np.ndarray) -> np.ndarray:
    """A_E = A_K + Σ_n W_n E N_n (..., nz, nz) for Jacobian changes E (..., 3, 3): the closed loop
    linearised at a biased steady state (module doc, point 3 (ii))."""
    N = st.Mz + st.Ms @ K
    A_K = st.A + st.B @ K
    nz = A_K.shape[0]
    basis = np.einsum("nij,nkl->jkil", st.W, N).reshape(9, nz * nz)   # Σ_jk E_jk B_jk
    E = np.asarray(E, float)
    return A_K + (E.reshape(-1, 9) @ basis).reshape(*E.shape[:-2], nz, nz)


def output_jacobian(y) -> np.ndarray:
    """J(y) = ∂a_0/∂(T, φ, θ) of (3) at ψ = 0 (..., 3, 3) at outputs y (..., 3), from
    :data:`JACOBIAN_ENTRIES` (numpy, vectorised)."""
    y = np.asarray(y, float)
    T, p, t = y[..., 0], y[..., 1], y[..., 2]
    f = {"s": np.sin, "c": np.cos, "1": np.ones_like}
    J = np.zeros(y.shape[:-1] + (3, 3))
    for i in range(3):
        for j in range(3):
            c, a, F_, G_ = JACOBIAN_ENTRIES[i][j]
            if c:
                J[..., i, j] = c * T**a * f[F_](p) * f[G_](t)
    return J


def _vertex_maxima(st: LinearStructure, K, P, Q_star, V, rest=None) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """(max λmax(Q*^-½ (A_Eᵀ P A_E − P + Q*) Q*^-½), max row norms g, max ‖a_{n,i,E} − a0‖_{P⁻¹},
    max ‖a_{n,i,E}‖_{P⁻¹}) over E ∈ conv(V) ⊕ {|R'| <= rest} (class doc of LinearMargin): the maxima
    over the vertices V (n, 3, 3), and for the entries of ``rest`` a perturbation bound — with
    Δ = Σ_ij R'_ij B_ij (B_ij the model's matrix of entry ij) and
    ρ = Σ_ij rest_ij ‖P^½ B_ij Q*^-½ᵀ‖ >= ‖P^½ Δ Q*^-½ᵀ‖, λmax grows by at most
    2ρ‖P^½ A_E Q*^-½ᵀ‖ + ρ² (Weyl's inequality), g_i by Σ_ij rest_ij ‖P^-½ B_ijᵀ P e_i‖ and the
    node directions by Σ_ij rest_ij ‖a_{n,i}(B_ij)‖_{P⁻¹} (the directions are linear in A_E)."""
    Lq = np.linalg.inv(np.linalg.cholesky(Q_star))           # Q*^-½ (a congruence: same λmax sign)
    Ph = scipy.linalg.sqrtm(P).real
    Pmh = np.linalg.inv(Ph)
    N = st.Mz + st.Ms @ K
    A_K = st.A + st.B @ K
    a0 = node_directions(st, P, A_K)
    M = len(st.W)
    rho, grow, grow_a = 0.0, np.zeros(6), np.zeros((M, 3))
    if rest is not None:
        for i, j in zip(*np.nonzero(rest)):
            E = np.zeros((3, 3))
            E[i, j] = 1.0
            Bij = np.einsum("nab,bc,ncd->ad", st.W, E, N)
            rho += rest[i, j] * np.linalg.norm(Ph @ Bij @ Lq.T, 2)
            grow += rest[i, j] * np.linalg.norm((P @ Bij)[:6] @ Pmh, axis=1)
            grow_a += rest[i, j] * np.linalg.norm(node_directions(st, P, Bij) @ Pmh, axis=2)
    worst, gmax = -np.inf, np.zeros(6)
    amax, arad = np.zeros((M, 3)), np.zeros((M, 3))
    for chunk in np.array_split(V, max(1, len(V) // 512)):
        A_E = biased_closed_loop(st, K, chunk)
        Mx = Lq @ (np.swapaxes(A_E, 1, 2) @ P @ A_E - P + Q_star) @ Lq.T
        lam = np.linalg.eigvalsh(0.5 * (Mx + np.swapaxes(Mx, 1, 2)))[:, -1]
        if rho > 0:
            lam = lam + 2 * rho * np.linalg.norm(Ph @ A_E @ Lq.T, 2, axis=(1, 2)) + rho * rho
        worst = max(worst, float(lam.max()))
        G = (P @ A_E)[:, :6]                                  # rows E_iᵀ P A_E, i = p, v
        gmax = np.maximum(gmax, np.linalg.norm(G @ Pmh, axis=2).max(axis=0))
        a = node_directions(st, P, A_E)                       # (v, M, 3, nz)
        amax = np.maximum(amax, np.linalg.norm(a @ Pmh, axis=3).max(axis=0))
        arad = np.maximum(arad, np.linalg.norm((a - a0) @ Pmh, axis=3).max(axis=0))
    return worst, gmax + grow, arad + grow_a, amax + grow_a


def linear_margin(st: LinearStructure, K: np.ndarray, P: np.ndarray, Q_star: np.ndarray,
                  vehicle: Vehicle, bias_bound: float) -> LinearMargin:
    """:class:`LinearMargin` over the biases ‖d‖ <= ``bias_bound``."""
    lo, hi = jacobian_change_intervals(steady_state_box(vehicle, bias_bound), vehicle.g)
    V1 = _box_vertices(lo, hi)
    V2, rest = _enclosure_vertices(*jacobian_change_enclosure(bias_bound, vehicle))
    w1, g1, r1, n1 = _vertex_maxima(st, K, P, Q_star, V1)
    w2, g2, r2, n2 = _vertex_maxima(st, K, P, Q_star, V2, rest)
    a0 = node_directions(st, P, st.A + st.B @ K)
    return LinearMargin(float(-min(w1, w2)), np.minimum(g1, g2), len(V1) + len(V2),
                        a0=a0, a_radius=np.minimum(r1, r2), g_node=np.minimum(n1, n2))


def hessian_intervals(box: tuple[float, float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Entrywise intervals [lo, hi] (3, 3, 3) of the second derivatives ∂²a_i/∂y² of a_0(T, φ, θ) (3)
    at ψ = 0 over the box T ∈ [T_lo, T_hi], |φ| <= φ̄, |θ| <= θ̄ (<= π/2), by interval arithmetic on
    the closed forms (sin ∈ [−sin b, sin b], cos ∈ [cos b, 1]):
    a_x: Tφ −sφ sθ, Tθ cφ cθ, φφ −T cφ sθ, φθ −T sφ cθ, θθ −T cφ sθ;
    a_y: Tφ −cφ, φφ T sφ;  a_z: Tφ −sφ cθ, Tθ −cφ sθ, φφ −T cφ cθ, φθ T sφ sθ, θθ −T cφ cθ (the rest 0)."""
    T_lo, T_hi, pb, tb = box
    pb, tb = min(pb, math.pi / 2), min(tb, math.pi / 2)

    def mul(*xs):
        lo, hi = xs[0]
        for a, b in xs[1:]:
            p = (lo * a, lo * b, hi * a, hi * b)
            lo, hi = min(p), max(p)
        return lo, hi

    def neg(x):
        return -x[1], -x[0]

    T = (T_lo, T_hi)
    sp, cp = (-math.sin(pb), math.sin(pb)), (math.cos(pb), 1.0)
    s_t, ct = (-math.sin(tb), math.sin(tb)), (math.cos(tb), 1.0)
    entries = ({(0, 1): neg(mul(sp, s_t)), (0, 2): mul(cp, ct), (1, 1): neg(mul(T, cp, s_t)),
                (1, 2): neg(mul(T, sp, ct)), (2, 2): neg(mul(T, cp, s_t))},
               {(0, 1): neg(cp), (1, 1): mul(T, sp)},
               {(0, 1): neg(mul(sp, ct)), (0, 2): neg(mul(cp, s_t)), (1, 1): neg(mul(T, cp, ct)),
                (1, 2): mul(T, sp, s_t), (2, 2): neg(mul(T, cp, ct))})
    lo, hi = np.zeros((3, 3, 3)), np.zeros((3, 3, 3))
    for i, ent in enumerate(entries):
        for (a, b), (l, h) in ent.items():
            lo[i, a, b] = lo[i, b, a] = l
            hi[i, a, b] = hi[i, b, a] = h
    return lo, hi


#: relative allowance on the eigenvalue computations of the directional remainder bound (floating point)
EIG_ALLOWANCE = 1e-9


def directional_constant(a: np.ndarray, Mt: np.ndarray, P: np.ndarray, Q_star: np.ndarray,
                         intervals: int = 16, multipliers: int = 13) -> float:
    """A proved C >= sup over ‖v‖_P = 1 of |aᵀv| · vᵀM̃v / vᵀQ*v, M̃ ⪰ 0 (``Mt``).

    The range [0, ‖a‖_{P⁻¹}] of |aᵀv| on the P-sphere is cut into ``intervals`` pieces [t1, t2].
    On a piece, |aᵀv| vᵀM̃v <= t2 vᵀM̃v, and the piece is {(aᵀv)² >= t1² vᵀPv}; by the S-procedure,
    for any λ >= 0, t2 vᵀM̃v − C vᵀQ*v <= −λ((aᵀv)² − t1² vᵀPv) <= 0 there whenever
    t2 M̃ + λ(aaᵀ − t1²P) ⪯ C Q*, i.e. C = λmax(Q*^-½ (t2 M̃ + λ(aaᵀ − t1²P)) Q*^-½).  Every λ
    gives a valid C; the smallest over a grid of ``multipliers`` values (and λ = 0) is kept per
    piece, the largest over the pieces returned (times 1 + :data:`EIG_ALLOWANCE`).  This keeps the
    alignment of the multiplier aᵀv with the quadratic form — e.g. a vertical multiplier against a
    quadratic form of the attitude (horizontal) — which the product of the two maxima
    ‖a‖_{P⁻¹} λmax(Q*^-½M̃Q*^-½) loses (λ = 0 on the single piece [0, ‖a‖] is that product)."""
    Ci = np.linalg.inv(np.linalg.cholesky(Q_star))
    Mq = Ci @ Mt @ Ci.T
    Mq = 0.5 * (Mq + Mq.T)
    aq = Ci @ a
    Aq = np.outer(aq, aq)
    Pq = Ci @ P @ Ci.T
    Pq = 0.5 * (Pq + Pq.T)
    tmax = math.sqrt(max(float(a @ np.linalg.solve(P, a)), 0.0))
    lam_M = float(np.linalg.eigvalsh(Mq)[-1])
    if tmax == 0.0 or lam_M <= 0.0:
        return 0.0
    t = np.linspace(0.0, tmax, intervals + 1)
    t1, t2 = t[:-1], t[1:]
    # the multiplier's scale: where λ t1² P is of the order of t2 M̃ (and λ aaᵀ of C Q*)
    scale = t2 * lam_M / np.maximum(t1 * t1 * float(np.linalg.eigvalsh(Pq)[0]), 1e-300 + t2 * lam_M / (tmax * tmax) * 1e-6)
    base = Aq[None] - (t1 * t1)[:, None, None] * Pq                       # (K, n, n)

    def value(lam):                                                       # λmax per piece, lam (K, J)
        X = t2[:, None, None, None] * Mq + lam[..., None, None] * base[:, None]
        return np.linalg.eigvalsh(X)[..., -1]

    expo = np.linspace(-4.0, 1.0, multipliers)
    vals = value(scale[:, None] * 10.0 ** expo[None, :])
    best = np.minimum(vals.min(axis=1), value(np.zeros((intervals, 1)))[:, 0])
    # golden-section refinement of log λ around each piece's best grid point (any λ is valid)
    j = np.argmin(vals, axis=1)
    step = expo[1] - expo[0]
    lo, hi = expo[j] - step, expo[j] + step
    gr = (math.sqrt(5) - 1) / 2
    for _ in range(6):
        x1, x2 = hi - gr * (hi - lo), lo + gr * (hi - lo)
        f = value(scale[:, None] * 10.0 ** np.c_[x1, x2])
        best = np.minimum(best, f.min(axis=1))
        left = f[:, 0] < f[:, 1]
        hi, lo = np.where(left, x2, hi), np.where(left, lo, x1)
    return float(best.max() * (1 + EIG_ALLOWANCE))


def remainder_bound(delta: float, st: LinearStructure, K: np.ndarray, P: np.ndarray, Q_star: np.ndarray,
                    steady_box: tuple[float, float, float, float], lin: "LinearMargin | None" = None) -> RemainderBound:
    """The bounds of the second-order remainder φ₂ on X_f = {eᵀPe <= δ} for every steady state of
    ``steady_box`` (module doc, point 3 (ii); the proof is in ``docs/flight-certificates.md``).

    At node n the inner-loop outputs deviate by Δy_n = N_n e, N_n = Mz_n + Ms_n K, and
    φ₂(e) = Σ_n W_n r_n, r_n = a_0(y_s + Δy_n) − a_0(y_s) − J(y_s)Δy_n.  Taylor's theorem with
    Lagrange remainder, component by component, on the segment [y_s, y_s + Δy_n] inside the box
    B(δ) of outputs (|Δy_n,j| <= β_n,j √δ, β_n,j = sqrt(N_n,j P⁻¹ N_n,jᵀ), the support function of
    X_f): r_n,i = ½ Δy_nᵀ H_i(ξ) Δy_n with H_i(ξ) in the interval matrix [H_lo, H_hi] of
    :func:`hessian_intervals` over B(δ).  Two bounds of |r_n,i| by a quadratic form eᵀM̃_n,i e,
    M̃ ⪰ 0, the one with the smaller λmax(Q*^-½M̃Q*^-½) =: h_n,i kept:
    (a) |Δy|ᵀH̄_i|Δy| <= β'_nᵀH̄_iβ'_n eᵀQ*e (Cauchy–Schwarz, β'_n,j = sqrt(N_n,j Q*⁻¹ N_n,jᵀ),
        H̄ = max(|H_lo|, |H_hi|)): M̃ = (β'ᵀH̄β') Q*;
    (b) with H_c, H_r the interval's centre and radius, |Δyᵀ H Δy| <= |eᵀN_nᵀH_cN_n e| +
        |Δy|ᵀH_r|Δy| <= eᵀ(|N_nᵀH_cN_n|_{Q*} + m N_nᵀN_n)e, |·|_{Q*} the matrix absolute value in
        the Q* metric, m = λmax(H_r) (H_r >= 0 entrywise), or (β'ᵀH_rβ') Q* for the last term.
    φ₂ = (Σ_n c_n r_n, Σ_n b_n r_n, 0) with c_n, b_n >= 0, so |φ₂,i| <= ½ γ_i eᵀQ*e componentwise,
    γ = (Σ_n c_n h_n, Σ_n b_n h_n).

    With ``lin`` (the node directions of :class:`LinearMargin`), also the directional bound of the
    cross term: |2φ₂ᵀPA_E e| <= Σ_{n,i} |r_n,i| |a_{n,i,E}ᵀe| <= √δ ℓ(e, Ke) · ``cross`` on X_f, with
    ``cross`` = Σ_{n,i} ½ min(g_node h, :func:`directional_constant` (a0, M̃) + a_radius h)
    (homogeneity: for ‖e‖_P = s <= √δ, |a0ᵀe| eᵀM̃e <= C s eᵀQ*e; |(a_E − a0)ᵀe| <= a_radius s).
    Without it ``cross`` is nan and the decrease uses the componentwise product γ·g.

    Returns γ (6,) in ``gamma``, Γ₂ = max over the 64 sign vertices σ of ‖σ∘γ/2‖²_P (the largest
    φ₂ᵀPφ₂/(eᵀQ*e)² on the box: a convex function) in ``Gamma2``, ``cross`` and the box."""
    Pinv = np.linalg.inv(P)
    Qinv = np.linalg.inv(Q_star)
    Ci = np.linalg.inv(np.linalg.cholesky(Q_star))
    C = np.linalg.cholesky(Q_star)
    N = st.Mz + st.Ms @ K                                     # (M, 3, nz)
    beta = np.sqrt(np.einsum("nij,jk,nik->ni", N, Pinv, N))    # (M, 3)
    beta_q = np.sqrt(np.einsum("nij,jk,nik->ni", N, Qinv, N))  # (M, 3)
    r = math.sqrt(delta)
    T_lo, T_hi, p_s, t_s = steady_box
    bT, bp, bt = beta.max(axis=0)
    box = (T_lo - bT * r, T_hi + bT * r, p_s + bp * r, t_s + bt * r)
    H_lo, H_hi = hessian_intervals(box)
    Hbar = np.maximum(np.abs(H_lo), np.abs(H_hi))
    Hc, Hr = 0.5 * (H_lo + H_hi), 0.5 * (H_hi - H_lo)
    M_nodes = len(st.W)
    h = np.zeros((M_nodes, 3))
    cross = 0.0 if lin is not None and lin.a0 is not None else float("nan")
    for n in range(M_nodes):
        Nn = N[n]
        lam_N = float(np.linalg.eigvalsh(Nn @ Qinv @ Nn.T)[-1])
        for i in range(3):
            h_a = float(beta_q[n] @ Hbar[i] @ beta_q[n])
            Mc = Ci @ Nn.T @ Hc[i] @ Nn @ Ci.T
            w, U = np.linalg.eigh(0.5 * (Mc + Mc.T))
            Mabs = C @ (U * np.abs(w)) @ U.T @ C.T
            r_eig, r_cs = float(np.linalg.eigvalsh(Hr[i])[-1]) * lam_N, float(beta_q[n] @ Hr[i] @ beta_q[n])
            Mb = Mabs + (float(np.linalg.eigvalsh(Hr[i])[-1]) * Nn.T @ Nn if r_eig < r_cs else r_cs * Q_star)
            h_b = float(np.linalg.eigvalsh(Ci @ Mb @ Ci.T)[-1]) * (1 + EIG_ALLOWANCE)
            Mt, h[n, i] = (Mb, h_b) if h_b < h_a else (h_a * Q_star, h_a)
            if lin is not None and lin.a0 is not None and h[n, i] > 0:
                direc = directional_constant(lin.a0[n, i], Mt, P, Q_star) + lin.a_radius[n, i] * h[n, i]
                cross += 0.5 * min(lin.g_node[n, i] * h[n, i], direc)
    c = st.W[:, 0, 0]                                         # position weights c_n
    b = st.W[:, 3, 0]                                         # velocity weights b_n
    gamma = np.r_[c @ h, b @ h]                               # (6,)
    signs = _box_vertices(-np.ones(6), np.ones(6))
    Pe = P[:6, :6]
    half = 0.5 * signs * gamma
    Gamma2 = float(np.einsum("vi,ij,vj->v", half, Pe, half).max())
    return RemainderBound(float(delta), gamma, Gamma2, tuple(float(v) for v in box), float(cross))


def decrease_excess(delta: float, st: LinearStructure, K: np.ndarray, P: np.ndarray, Q_star: np.ndarray,
                    steady_box, lin: LinearMargin) -> float:
    """Upper bound of (F(e⁺) − F(e) + ℓ(e, Ke)) / ℓ(e, Ke) over X_f = {eᵀPe <= δ} and the biased
    steady states: −μ + √δ min(Σ_i γ_i g_i, cross) + λmax(P^-½ Q* P^-½) δ Γ₂ (<= 0: the decrease
    holds; ``cross`` the directional bound of :func:`remainder_bound`)."""
    rem = remainder_bound(delta, st, K, P, Q_star, steady_box, lin)
    Pmh = np.linalg.inv(scipy.linalg.sqrtm(P).real)
    lam_l = eig_max(Pmh @ Q_star @ Pmh)
    return float(-lin.mu + math.sqrt(delta) * rem.cross_term(lin.g) + lam_l * delta * rem.Gamma2)


def _largest_level(ok, hi: float, iters: int = 60) -> float:
    """Largest δ in (0, hi] with ok(δ), ok true below a threshold and false above; 0 if none
    above 1e-16 hi.  Bisection after a decade search."""
    if ok(hi):
        return hi
    lo = hi
    while not ok(lo):
        hi, lo = lo, lo / 10
        if lo < 1e-16 * hi:
            return 0.0
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def remainder_level(st: LinearStructure, K: np.ndarray, P: np.ndarray, Q_star: np.ndarray, steady_box,
                    lin: LinearMargin, start: float, margin: float = 1e-9, refine: int = 10) -> float:
    """A proved level of the remainder condition: a δ with excess(δ) <= −``margin``
    (:func:`decrease_excess`), as large as a short search finds.  The bound's constants S (the
    cross term) and Γ₂ computed on the output box B(δ_b) hold for every δ <= δ_b (B(δ) ⊆ B(δ_b) and
    the interval bounds only grow with the box), so the root δ* of −μ + √δ S + λ_ℓ δ Γ₂ = −margin
    is proved whenever δ* <= δ_b: one evaluation at δ_b gives a proved level, and a bisection
    between it and δ_b (each step a full evaluation) refines it.  Starting at ``start`` (δ_input:
    larger levels are not used), levels ×10 above it are tried while they hold."""
    Pmh = np.linalg.inv(scipy.linalg.sqrtm(P).real)
    lam_l = eig_max(Pmh @ Q_star @ Pmh)

    def root(db: float) -> float:
        rem = remainder_bound(db, st, K, P, Q_star, steady_box, lin)
        S, G = rem.cross_term(lin.g), rem.Gamma2
        c = lin.mu - margin                       # solve λ_ℓ Γ₂ x² + S x − c = 0, x = √δ
        if c <= 0:
            return 0.0
        a = lam_l * G
        x = c / S if a <= 0 else (2 * c) / (S + math.sqrt(S * S + 4 * a * c)) if S > 0 else math.sqrt(c / a)
        return x * x

    db = start
    r = root(db)
    if r >= db:                                   # holds at the start: try larger levels
        lo = db
        for _ in range(6):
            if root(10 * lo) < 10 * lo:
                break
            lo *= 10
        else:
            return lo
        hi = 10 * lo
    else:
        lo, hi = min(r, db), db
    if lo <= 0:
        return 0.0
    for _ in range(refine):                       # bisection in log δ: mid is proved when root(mid) >= mid
        mid = math.sqrt(lo * hi)
        r = root(mid)
        lo, hi = (mid, hi) if r >= mid else (max(lo, r), mid)
    return lo


def rate_levels(spec: FlightSpec, K: np.ndarray, P: np.ndarray) -> np.ndarray:
    """The largest levels δ_j for which |(K − S)_j e| <= r_j on {eᵀPe <= δ}: r_j² / ((K − S)_j P⁻¹
    (K − S)_jᵀ) (support function; inf for a channel without a limit).  (K − S) e = s − s_prev is
    the local controller's set-point change (the bias cancels)."""
    if spec.rate_limit is None:
        return np.full(3, np.inf)
    G = K - spec.selector
    return spec.rate_limit**2 / np.einsum("ij,jk,ik->i", G, np.linalg.inv(P), G)


def input_margins(spec: FlightSpec, steady_box) -> np.ndarray:
    """Distance of the target set-points s_s = y_s / k to the bounds of U (4), the worst over the
    steady states of ``steady_box``: (thrust, roll, pitch)."""
    veh, k = spec.vehicle, spec.loop.gains
    T_lo, T_hi, p, t = steady_box
    lo, up = veh.u_lower, veh.u_upper
    return np.array([min(T_lo / k[0] - lo[0], up[0] - T_hi / k[0]),
                     min(up[1] - p / k[1], p / k[1] - lo[1]) if lo[1] < 0 else up[1] - p / k[1],
                     min(up[2] - t / k[2], t / k[2] - lo[2]) if lo[2] < 0 else up[2] - t / k[2]])


def certify_flight(spec: FlightSpec, gamma_horizon: int = 2000) -> FlightDesign:
    """Compute the terminal ingredients and the u-NMPC horizon certificate of ``spec`` (module doc).
    Raises :class:`CertificateError` when no positive level exists (e.g. a bias bound so large that
    the Jacobian's change alone exceeds the margin κ)."""
    veh, lay = spec.vehicle, spec.layout
    st = linear_structure(spec.loop, lay, veh.dt, veh.g)
    A, B, nz = st.A, st.B, lay.nz
    W = spec.cost_matrix()                                   # ℓ(e, σ) with its cross term (rate cost)
    Qt, Nt, Rt = W[:nz, :nz], W[:nz, nz:], W[nz:, nz:]
    try:
        P_lqr = scipy.linalg.solve_discrete_are(A, B, Qt, Rt, s=Nt)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise CertificateError(f"{spec.name}: the LQR Riccati equation has no stabilising solution: {exc}") from None
    P_lqr = 0.5 * (P_lqr + P_lqr.T)
    K = -np.linalg.solve(Rt + B.T @ P_lqr @ B, B.T @ P_lqr @ A + Nt.T)
    A_K = A + B @ K
    IK = np.vstack([np.eye(nz), K])
    Q_star = IK.T @ W @ IK
    Q_star = 0.5 * (Q_star + Q_star.T)
    residual = float(np.max(np.abs(A_K.T @ P_lqr @ A_K - P_lqr + Q_star)))
    P = spec.kappa * P_lqr
    Pmh = np.linalg.inv(scipy.linalg.sqrtm(P).real)
    q = eig_min(Pmh @ Q_star @ Pmh)
    box_s = steady_state_box(veh, spec.disturbance_bound)
    margins = input_margins(spec, box_s)
    if np.any(margins <= 0):
        raise CertificateError(f"{spec.name}: the target set-points of the biases ‖d‖ <= {spec.disturbance_bound:g} "
                               f"reach the bounds of U (margins {margins.tolist()}); lower disturbance_bound")
    Pinv = np.linalg.inv(P)
    delta_rate = float(np.min(rate_levels(spec, K, P)))
    delta_in = float(min(np.min(margins**2 / np.einsum("ij,jk,ik->i", K, Pinv, K)), delta_rate))
    lin = linear_margin(st, K, P, Q_star, veh, spec.disturbance_bound)
    if not lin.mu > 0:
        raise CertificateError(
            f"{spec.name}: over the steady states of the biases ‖d‖ <= {spec.disturbance_bound:g} the linear part "
            f"of the decrease condition fails (μ = {lin.mu:.4g} <= 0); raise kappa or lower disturbance_bound")
    excess = lambda dl: decrease_excess(dl, st, K, P, Q_star, box_s, lin)  # noqa: E731
    delta_rem = remainder_level(st, K, P, Q_star, box_s, lin, max(delta_in, 1e-12))
    delta = min(delta_in, delta_rem)
    if not delta > 0:
        raise CertificateError(f"{spec.name}: no positive terminal level satisfies the remainder condition")
    binding = ("rate limits" if delta_rate <= delta_in else "inputs") if delta_in <= delta_rem else "remainder"
    rem = remainder_bound(delta, st, K, P, Q_star, box_s, lin)
    excess_at = excess(delta)
    rho = 1.0 - q
    # u-NMPC: γ_k on X_f (module doc, point 4), against ℓ*(e) >= eᵀQ_ℓe
    Lq = np.linalg.inv(np.linalg.cholesky(spec.least_cost_matrix()))
    lam_PQ = eig_max(Lq @ P @ Lq.T)
    lam_l = eig_max(Pmh @ Q_star @ Pmh)
    k = np.arange(1, max(gamma_horizon, spec.N) + 1)
    gam = lam_PQ * np.minimum(1.0, lam_l * (1 - rho**k) / (1 - rho))
    gam[0] = 1.0
    N_min = smallest_horizon(lambda n: gam[:n], N_max=len(gam))
    alpha = alpha_lp(gam[:spec.N]) if spec.N >= 2 else float("nan")
    return FlightDesign(spec=spec, structure=st, K=K, P_lqr=P_lqr, Q_star=Q_star, q=float(q), linear=lin,
                        delta=float(delta), delta_input=delta_in, delta_remainder=float(delta_rem), binding=binding,
                        remainder=rem, excess=excess_at, steady_box=box_s, rho=float(rho), lqr_residual=residual, gammas=gam,
                        N_min=N_min, alpha=float(alpha), sublevel=float(delta / lam_PQ), delta_rate=delta_rate)


def flight_verdict(d: FlightDesign, audit=None, N: int | None = None) -> tuple[bool, str]:
    """(certified, text): NMPC-t is certified by the terminal ingredients (for any N); u-NMPC when
    α_N > 0 at the horizon N (default the spec's); a failed audit withdraws either."""
    s = d.spec
    N = s.N if N is None else N
    if s.scheme == "nmpc-t":
        ok, text = True, (f"CERTIFIED (quasi-infinite horizon: F(e⁺) − F(e) + ℓ <= 0 on X_f, δ = {d.delta:.4g}, "
                          f"‖d‖ <= {s.disturbance_bound:g})")
    else:
        alpha = alpha_lp(d.gammas[:N]) if N >= 2 and N <= len(d.gammas) else float("nan")
        ok = bool(alpha > 0)
        text = (f"CERTIFIED (relaxed DP: α_{N} = {alpha:.3g} > 0, for V_N <= {d.sublevel:.3g})" if ok else
                f"NOT CERTIFIED by relaxed DP: N = {N} < N_min = {d.N_min} (α_N = {alpha:.3g})")
    if audit is not None and not audit.passed:
        ok, text = False, text + "; AUDIT FAILED"
    return ok, text


def certify_spec(spec):
    """The certificate of any design kind's spec: ``spec.certify()`` (:mod:`.design_kind`)."""
    if not isinstance(spec, DesignSpec):
        raise ParameterError(f"spec={spec!r} must be a design spec (ControllerSpec, FlightSpec, ...)")
    return spec.certify()
