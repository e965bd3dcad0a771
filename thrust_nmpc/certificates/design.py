"""Stability certificates of Sections III-IV: Propositions 1-4 and Procedures 1-2.

Every quantity of the paper's certificates is a pure function here:

* Proposition 1 — saturation limits U_q, conditions (27)-(29), Γ (31);
* Proposition 2 — P from the Lyapunov equation (32), r² and δ (34), ρ (36), X_f (33);
* Proposition 3 — Q* (40) and the check M ⪰ Q* (NMPC-t, Assumption 1);
* Proposition 4 — c, γ (43), γ1, γ2 (50), N0 (20) and N_U (u-NMPC, Assumption 2).

:class:`ControllerSpec` holds what the user chooses (Procedure steps 1-4 and the horizon);
:func:`procedure_1` / :func:`procedure_2` return a frozen :class:`Design` holding every
certificate quantity.  A spec may carry ``P_given`` / ``delta_given`` (numbers typed in from a
table): the design then uses them in place of (32)/(34), so that :mod:`.audit` can check the
printed values themselves.  The two classes are the paper's design kind
(:mod:`.design_kind`: ``spec.certify()``, the audit, the verdict, the certificate's text, ...).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import scipy.linalg

from ..checks import integer, number
from ..errors import CertificateError, ParameterError
from ..linalg import eig_max, eig_min, matrix, require_definite, vector3
from ..model.local_controller import FeedbackGains, closed_loop_matrix
from ..model.vehicle import Vehicle
from .design_kind import CertifiedDesign, DesignSpec
from .ellipsoid import Ellipsoid

SCHEMES = ("nmpc-t", "u-nmpc")


# ---------------------------------------------------------------- Proposition 1 ----------------
def saturation_margins(U, vehicle: Vehicle) -> dict[str, float]:
    """Margins of (27)-(29) for saturation limits U = (U_x, U_y, U_z); all must be >= 0
    ((27) strictly > 0).

    (27): g − U_z;  (28): (g − U_z)² tan²ε_c − U_x² − U_y²;
    (29): T_limit − sqrt(U_x² + U_y² + (U_z + g)²).
    """
    Ux, Uy, Uz = vector3("U", U)
    g = vehicle.g
    return {
        "(27)": g - Uz,
        "(28)": (g - Uz) ** 2 * math.tan(vehicle.eps_c) ** 2 - Ux**2 - Uy**2,
        "(29)": vehicle.T_limit - math.sqrt(Ux**2 + Uy**2 + (Uz + g) ** 2),
    }


def check_saturation_limits(U, vehicle: Vehicle) -> np.ndarray:
    """Validate U against Proposition 1 and return it as an array; raise :class:`ParameterError`
    naming the broken condition."""
    U = vector3("U", U)
    if np.any(U <= 0):
        raise ParameterError(f"U={U.tolist()} must be positive (Proposition 1)")
    m = saturation_margins(U, vehicle)
    Ux, Uy, Uz = U
    g, eps = vehicle.g, vehicle.eps_c
    if m["(27)"] <= 0:
        raise ParameterError(f"U_z={Uz:g} violates (27): need U_z < g = {g:g}")
    if m["(28)"] < 0:
        raise ParameterError(
            f"U=({Ux:g}, {Uy:g}, {Uz:g}) violates (28): need U_x²+U_y² = {Ux**2 + Uy**2:.6g} <= "
            f"(g-U_z)² tan²ε_c = {(g - Uz) ** 2 * math.tan(eps) ** 2:.6g}")
    if m["(29)"] < 0:
        raise ParameterError(
            f"U=({Ux:g}, {Uy:g}, {Uz:g}) violates (29): need sqrt(U_x²+U_y²+(U_z+g)²) = "
            f"{math.sqrt(Ux**2 + Uy**2 + (Uz + g) ** 2):.6g} <= T_limit = {vehicle.T_limit:g}")
    return U


def largest_equal_saturation(vehicle: Vehicle) -> tuple[float, str]:
    """Largest U = U_x = U_y = U_z admissible in (27)-(29), and the condition that binds.

    (28) with equal limits: √2 U <= (g − U) tan ε_c  ⇔  U <= g tan ε_c / (√2 + tan ε_c);
    (29): 3U² + 2gU + g² <= T_limit²  ⇔  U <= (−g + sqrt(3 T_limit² − 2 g²)) / 3;
    (27): U < g (never binding: (28) gives U < g already).
    """
    g, t = vehicle.g, math.tan(vehicle.eps_c)
    u28 = g * t / (math.sqrt(2.0) + t)
    u29 = (-g + math.sqrt(3 * vehicle.T_limit**2 - 2 * g**2)) / 3
    return (u28, "(28)") if u28 <= u29 else (u29, "(29)")


def gamma_matrix(gains: FeedbackGains, U_z: float, g: float) -> np.ndarray:
    """Γ of (31): K_xyᵀ K_xy / (g − U_z)², K_xy = [diag(K1x, K1y, 0) diag(K2x, K2y, 0)]."""
    Kxy = gains.K.copy()
    Kxy[2, :] = 0.0
    return Kxy.T @ Kxy / (g - U_z) ** 2


# ---------------------------------------------------------------- Proposition 2 ----------------
def lyapunov_P(A_cl: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Unique P solving A_clᵀ P A_cl = P − M (32) for Schur A_cl."""
    P = scipy.linalg.solve_discrete_lyapunov(A_cl.T, M)
    return 0.5 * (P + P.T)


def terminal_radius_sq(U, gains: FeedbackGains) -> float:
    """r² of (34): min_q U_q² / (K1_q² + K2_q²)."""
    U = vector3("U", U)
    return float(np.min(U**2 / (gains.K1**2 + gains.K2**2)))


def contraction_rate(P: np.ndarray, M: np.ndarray) -> float:
    """ρ of (36): 1 − λmin(M)/λmax(P)."""
    return 1.0 - eig_min(M) / eig_max(P)


def q_star(Q: np.ndarray, R: np.ndarray, gains: FeedbackGains, Gamma: np.ndarray) -> np.ndarray:
    """Q* of (40): Q + λmax(R)(KᵀK + 2Γ)."""
    K = gains.K
    return Q + eig_max(R) * (K.T @ K + 2 * Gamma)


def horizon_bound_array(gamma):
    """N0 of (20) as printed, 2 + ln(γ−1)/(ln γ − ln(γ−1)), vectorised; NaN where γ <= 1.

    ln γ − ln(γ−1) is evaluated as −log1p(−1/γ), accurate for large γ.  The paper's printed N0
    values equal this formula plus one (docs/reproduction.md, "N0")."""
    gamma = np.asarray(gamma, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = 2 + np.log(gamma - 1) / -np.log1p(-1.0 / gamma)
    return np.where(gamma > 1, out, np.nan)


def horizon_bound(gamma: float) -> float:
    """N0 of (20) for one γ > 1 (:func:`horizon_bound_array`); raises :class:`CertificateError`
    for γ <= 1."""
    if not gamma > 1:
        raise CertificateError(f"gamma={gamma:g} violates γ > 1 required by (20)")
    return float(horizon_bound_array(gamma))


def require_terminal_set_inside(terminal_set, X) -> None:
    """Raise unless X_f ⊆ X (Remark 1): max_{x ∈ X_f} H_j x = sqrt(δ H_j P⁻¹ H_jᵀ) <= h_j for every
    row of the state constraints X (``X.H``, ``X.h``)."""
    s = terminal_set.support(X.H)
    bad = np.flatnonzero(s > X.h)
    if bad.size:
        j = int(bad[0])
        raise ParameterError(
            f"X_f is not inside the state constraints X (Remark 1): row {j} of H gives "
            f"max over X_f of H_j x = {s[j]:.6g} > h_j = {X.h[j]:.6g}; decrease the gains or δ")


# ---------------------------------------------------------------- specs and designs ------------
@dataclass(frozen=True, eq=False)
class ControllerSpec(DesignSpec):
    """What the designer chooses (Procedures 1-2, steps 1-4) plus the horizon.

    Attributes
    ----------
    scheme : {"nmpc-t", "u-nmpc"}
        NMPC with terminal cost and constraint (6)-(9), or without (14)-(16).
    vehicle : Vehicle
        Model parameters and input set (4).
    Q, R : arrays (6, 6), (3, 3)
        Stage-cost weights of (8): Q positive definite, R positive semi-definite.
    U : array (3,)
        Saturation limits (U_x, U_y, U_z) of Proposition 1, satisfying (27)-(29).
    gains : FeedbackGains
        K1_q, K2_q of (23), satisfying (26).
    M : array (6, 6)
        Positive definite right-hand side of the Lyapunov equation (32).
    N : int
        Prediction horizon (N_T or N_U).
    P_given, delta_given : optional
        P and δ typed in (e.g. from a table) to be used instead of (32) and (34).
    name : str
        Label for reports.
    """

    paper_bounds: ClassVar[bool] = True    # the horizon bounds of .horizon and .optimize apply

    scheme: str
    vehicle: Vehicle
    Q: np.ndarray
    R: np.ndarray
    U: np.ndarray
    gains: FeedbackGains
    M: np.ndarray
    N: int
    P_given: np.ndarray | None = None
    delta_given: float | None = None
    name: str = "design"

    def __post_init__(self):
        if self.scheme not in SCHEMES:
            raise ParameterError(f"scheme={self.scheme!r} is not one of {SCHEMES}")
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("Q", require_definite("Q", matrix("Q", self.Q, 6)))
        set_("R", require_definite("R", matrix("R", self.R, 3), semi=True))
        set_("M", require_definite("M", matrix("M", self.M, 6)))
        if not isinstance(self.gains, FeedbackGains):
            raise ParameterError(f"gains={self.gains!r} must be a FeedbackGains")
        self.gains.check(self.vehicle.dt)
        set_("U", check_saturation_limits(self.U, self.vehicle))
        set_("N", integer("N", self.N, low=1))
        if self.P_given is not None:
            set_("P_given", require_definite("P_given", matrix("P_given", self.P_given, 6)))
        if self.delta_given is not None:
            set_("delta_given", number("delta_given", self.delta_given, low=0.0, low_open=True))

    def replace(self, **changes) -> "ControllerSpec":
        """A copy with some fields changed (validated again)."""
        from dataclasses import replace
        return replace(self, **changes)

    def certify(self) -> "Design":
        """Propositions 1-4 for this spec (:func:`certify`)."""
        return certify(self)


@dataclass(frozen=True, eq=False)
class Design(CertifiedDesign):
    """A controller spec together with every certificate quantity of Propositions 1-4.

    Attributes (equation numbers of the paper)
    ----------
    A_cl : (6, 6)   closed-loop matrix (24) (= (54); see local_controller).
    P : (6, 6)      (32), or ``spec.P_given``.
    r2 : float      r² of (34).
    delta : float   δ of (34) (= λmin(P) r²), or ``spec.delta_given``.
    rho : float     ρ of (36).
    Gamma : (6, 6)  Γ of (31).
    Q_star : (6, 6) Q* of (40).
    c, gamma : float  (43).  gamma1, gamma2 : float  (50), γ = γ1 γ2.
    N0 : float      (20).   N_min : int   smallest horizon certified by (20), the smallest integer >= N0
                    (the paper calls the horizon it then uses N_U; that one is ``spec.N``).
    M_minus_Qstar : float  λmin(M − Q*) (>= 0 is Proposition 3's condition).
    lyapunov_residual : float  max |A_clᵀ P A_cl − P + M| (0 when P solves (32)).
    rho_effective : float  the exact contraction max x⁺ᵀPx⁺/xᵀPx = λmax(P^-1 A_clᵀPA_cl) on X_f.
    delta_box_max : float  largest δ for which X_f lies in the box |u_q| <= U_q of Proposition 1
        (min_q U_q²/(K_q P⁻¹ K_qᵀ)); δ of (34) is a lower bound of it.
    """

    spec: ControllerSpec
    A_cl: np.ndarray
    P: np.ndarray
    r2: float
    delta: float
    rho: float
    Gamma: np.ndarray
    Q_star: np.ndarray
    c: float
    gamma: float
    gamma1: float
    gamma2: float
    N0: float
    N_min: int
    M_minus_Qstar: float
    lyapunov_residual: float
    rho_effective: float
    delta_box_max: float
    P_source: str = field(default="lyapunov (32)")
    delta_source: str = field(default="(34)")

    @property
    def terminal_set(self) -> Ellipsoid:
        """X_f = {x : xᵀPx <= δ} of (33)."""
        return Ellipsoid(self.P, self.delta)

    @property
    def assumption_1_holds(self) -> bool:
        """Proposition 3: M ⪰ Q* (NMPC-t terminal ingredients satisfy Assumption 1)."""
        return self.M_minus_Qstar >= -1e-12 * max(1.0, eig_max(self.spec.M))

    @property
    def horizon_certified(self) -> bool:
        """Proposition 4 / Theorem 2: the spec's horizon N >= N0 (20)."""
        return self.spec.N >= self.N0

    def to_dict(self) -> dict:
        """JSON-ready summary with the keys of ``thrust-nmpc certify --json``."""
        return {
            "name": self.spec.name, "scheme": self.spec.scheme, "N": self.spec.N,
            "P": self.P.tolist(), "P_source": self.P_source,
            "delta": self.delta, "delta_source": self.delta_source, "r2": self.r2,
            "rho": self.rho, "rho_effective": self.rho_effective,
            "Gamma": self.Gamma.tolist(), "Q_star": self.Q_star.tolist(),
            "c": self.c, "gamma": self.gamma, "gamma1": self.gamma1, "gamma2": self.gamma2,
            "N0": self.N0, "N_min": self.N_min,
            "M_minus_Q_star_min_eig": self.M_minus_Qstar,
            "assumption_1_holds": bool(self.assumption_1_holds),
            "horizon_certified": bool(self.horizon_certified),
            "lyapunov_residual": self.lyapunov_residual,
            "delta_box_max": self.delta_box_max,
            "delta_exact": self._admissible_level().to_dict(),   # the largest admissible X_f level, proved
        }

    def _admissible_level(self):
        from .terminal_set import admissible_level
        return admissible_level(self.P, self.spec.gains, self.spec.vehicle)

    # ------------------------------------------------------------ the design-kind protocol
    prediction_model = "thrust_nmpc.nmpc.prediction:TranslationalModel"
    default_solver = "casadi_sqp"

    def check_state_constraints(self, X) -> None:
        """Remark 1 for NMPC-t: X_f ⊆ X, i.e. max_{x ∈ X_f} H_j x = sqrt(δ H_j P⁻¹ H_jᵀ) <= h_j for
        every row (u-NMPC has no terminal set: any X)."""
        if self.spec.scheme == "nmpc-t":
            require_terminal_set_inside(self.terminal_set, X)

    def audit(self, **sizes):
        """Propositions 1-4's audit on the nonlinear model (:func:`~.audit.audit_design`)."""
        from .audit import audit_design
        return audit_design(self, **sizes)

    def verdict(self, audit=None, N: int | None = None) -> tuple[bool, str]:
        """(certified, text) at horizon ``N`` (default the spec's): NMPC-t needs M ⪰ Q*
        (Proposition 3, Theorem 1); u-NMPC needs N >= N0 of (20) (Proposition 4, Theorem 2); a
        failed audit withdraws either."""
        s = self.spec
        N = s.N if N is None else N
        if s.scheme == "nmpc-t":
            ok = self.assumption_1_holds
            text = ("CERTIFIED (Theorem 1)" if ok else
                    f"NOT CERTIFIED: M ⪰ Q* fails (λmin(M − Q*) = {self.M_minus_Qstar:.4g} < 0, Proposition 3)")
        else:
            ok = N >= self.N0
            text = ("CERTIFIED (Theorem 2, for V_N(x0) <= cγ)" if ok
                    else f"NOT CERTIFIED by (20): N = {N} < N0 = {self.N0:.2f}")
        if audit is not None and not audit.passed:
            failed = ", ".join(c.statement for c in audit.checks if c.required and not c.passed)
            ok, text = False, f"NOT CERTIFIED: AUDIT FAILED on {failed} (as computed: {text})"
        return ok, text

    def _exact_level_line(self) -> str:
        """The largest admissible X_f level (u_loc ∈ U for every ψ): proved, with the gridded estimate."""
        lv = self._admissible_level()
        return (f"  δ* exact     {lv.delta:.10g}   proved (trust-region duals, exact arithmetic; {lv.binding} bind): "
                f"the largest level with u_loc ∈ U (4) for every ψ; gridded estimate {lv.gridded:.10g} "
                f"(gap {lv.grid_gap:.1e})")

    def certificate_text(self, audit=None) -> str:
        """The certificate of Propositions 1-4, with the audit's worst margins when given."""
        s = self.spec
        v = s.vehicle
        U_max, binding = largest_equal_saturation(v)
        sm = saturation_margins(s.U, v)
        lines = [
            f"Certificate: {s.name}  [{s.scheme}, N = {s.N}]",
            f"  vehicle      {v.name}: g = {v.g} m/s², Δt = {v.dt} s, T_limit = {v.T_limit} m/s², "
            f"ε_c = {np.degrees(v.eps_c):.4g}°",
            f"  gains (26)   K1 = {s.gains.K1.tolist()}, K2 = {s.gains.K2.tolist()}: satisfied",
            f"  Prop. 1      U = {s.U.tolist()}; margins (27) {sm['(27)']:.4g}, (28) {sm['(28)']:.4g}, "
            f"(29) {sm['(29)']:.4g}; largest equal U = {U_max:.6f}, bound by {binding}",
            f"  P ({self.P_source})  {_blocks(self.P)}   λ(P) ∈ [{eig_min(self.P):.4f}, {eig_max(self.P):.4f}]",
            f"               Lyapunov residual |A_clᵀPA_cl − P + M| = {self.lyapunov_residual:.3g}",
            f"  r² (34)      {self.r2:.6f}",
            f"  δ {self.delta_source:<10} {self.delta:.6f}   (largest δ inside Prop. 1's box: {self.delta_box_max:.6f})",
            self._exact_level_line(),
            f"  ρ (36)       {self.rho:.6f}   (exact contraction on X_f: {self.rho_effective:.6f})",
            f"  Γ (31)       λmax = {eig_max(self.Gamma):.6f}",
            f"  Q* (40)      λmax = {eig_max(self.Q_star):.6f}",
            f"  M ⪰ Q*       λmin(M − Q*) = {self.M_minus_Qstar:.6f}: "
            + ("holds (Proposition 3, Assumption 1)" if self.assumption_1_holds
               else "FAILS (Proposition 3 not applicable)"),
            f"  c, γ (43)    c = {self.c:.6f}, γ = {self.gamma:.6f}  (γ1 = {self.gamma1:.6f}, γ2 = {self.gamma2:.6f}, (50))",
            f"  N0 (20)      {self.N0:.4f}  ->  smallest certified horizon {self.N_min}; horizon N = {s.N} "
            + ("reaches it" if self.horizon_certified else "does not reach it"),
        ]
        if audit is not None:
            lines.append(f"  audit        {audit.n_states} states of X_f × {audit.n_psi} yaw angles ψ ∈ [−π, π], "
                         "worst margins:")
            for c in audit.checks:
                tag = "ok " if c.passed else ("FAIL" if c.required else "info")
                lines.append(f"    [{tag}] {c.statement:<46} {c.worst_margin: .4e}  at ψ = {c.worst_psi:+.3f}")
        lines.append(f"  verdict      {self.verdict(audit)[1]}")
        return "\n".join(lines)


def _blocks(P: np.ndarray) -> str:
    """P as the paper prints it when it has the block form [[a I3, b I3], [c I3, d I3]]."""
    a, b, d = P[0, 0], P[0, 3], P[3, 3]
    if np.allclose(P, np.kron([[a, b], [b, d]], np.eye(3)), atol=1e-9 * max(1, abs(P).max())):
        return f"[[{a:.4f} I3, {b:.4f} I3], [{b:.4f} I3, {d:.4f} I3]]"
    return np.array2string(P, precision=4, suppress_small=True)


def certify(spec: ControllerSpec) -> Design:
    """Compute every certificate quantity of Propositions 1-4 for ``spec`` (no pass/fail).  Gains
    so close to the limits of (26) that the closed loop (22) is numerically marginal (P of (32)
    singular or overflowing) are a :class:`ParameterError`."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", scipy.linalg.LinAlgWarning)    # no digits left in P
            return _certify(spec)
    except (np.linalg.LinAlgError, scipy.linalg.LinAlgWarning) as exc:
        raise _degenerate(spec, f"the linear algebra failed: {exc}") from None


def _degenerate(spec: ControllerSpec, detail: str) -> ParameterError:
    g = spec.gains
    return ParameterError(f"gains K1={g.K1.tolist()}, K2={g.K2.tolist()} with M: the certificate is numerically "
                          f"degenerate ({detail}): the closed loop (22) is too close to marginal stability; move K1, "
                          "K2 away from the limits of (26)")


def _certify(spec: ControllerSpec) -> Design:
    veh, gains = spec.vehicle, spec.gains
    A_cl = closed_loop_matrix(gains, veh.dt)
    if spec.P_given is None:
        P, P_source = lyapunov_P(A_cl, spec.M), "lyapunov (32)"
    else:
        P, P_source = spec.P_given, "given"
    r2 = terminal_radius_sq(spec.U, gains)
    lam_min_P, lam_max_P = eig_min(P), eig_max(P)
    if spec.delta_given is None:
        delta, delta_source = lam_min_P * r2, "(34)"
    else:
        delta, delta_source = spec.delta_given, "given"
    rho = contraction_rate(P, spec.M)
    Gamma = gamma_matrix(gains, spec.U[2], veh.g)
    Qs = q_star(spec.Q, spec.R, gains, Gamma)
    lam_min_Q = eig_min(spec.Q)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):   # overflow -> inf, checked below
        lP, lp = np.float64(lam_max_P), np.float64(lam_min_P)
        c = delta * lam_min_Q / lP
        gamma1 = eig_max(Qs) / lam_min_Q
        gamma2 = lP**2 / (lp * eig_min(spec.M))
        gamma = eig_max(Qs) * lP / (lam_min_Q * lp * (np.float64(1.0) - rho))
    if not all(np.isfinite(v) for v in (lam_max_P, delta, c, gamma1, gamma2, gamma)) or not lam_min_P > 0:
        raise _degenerate(spec, f"λ(P) of (32) in [{lam_min_P:.3g}, {lam_max_P:.3g}], ρ (36) = {rho:.17g}, "
                                f"γ (43) = {float(gamma):.3g}")
    N0 = horizon_bound(gamma)
    L = np.linalg.cholesky(P)
    Linv = np.linalg.inv(L)
    rho_eff = eig_max(Linv @ A_cl.T @ P @ A_cl @ Linv.T)
    Pinv = np.linalg.inv(P)
    K = gains.K
    delta_box = float(np.min(spec.U**2 / np.einsum("ij,jk,ik->i", K, Pinv, K)))
    return Design(
        spec=spec, A_cl=A_cl, P=P, r2=r2, delta=float(delta), rho=rho, Gamma=Gamma, Q_star=Qs,
        c=float(c), gamma=float(gamma), gamma1=float(gamma1), gamma2=float(gamma2),
        N0=float(N0), N_min=int(math.ceil(N0 - 1e-12)),
        M_minus_Qstar=eig_min(spec.M - Qs),
        lyapunov_residual=float(np.max(np.abs(A_cl.T @ P @ A_cl - P + spec.M))),
        rho_effective=float(rho_eff), delta_box_max=delta_box,
        P_source=P_source, delta_source=delta_source,
    )


def procedure_1(spec: ControllerSpec) -> Design:
    """Procedure 1 (NMPC-t design), steps 1-5: validate, compute Q* (40), check M ⪰ Q*, solve
    (32) for P, δ from (34).  Raises :class:`CertificateError` if M ⪰ Q* fails."""
    if spec.scheme != "nmpc-t":
        spec = spec.replace(scheme="nmpc-t")
    d = certify(spec)
    if not d.assumption_1_holds:
        raise CertificateError(
            f"M does not satisfy M ⪰ Q* (40) of Proposition 3: λmin(M − Q*) = {d.M_minus_Qstar:.6g} < 0 "
            f"(λmax(Q*) = {eig_max(d.Q_star):.6g}); increase M or decrease R or the gains")
    return d


def procedure_2(spec: ControllerSpec) -> Design:
    """Procedure 2 (u-NMPC design), steps 1-6: P (32), δ (34), ρ (36), c and γ (43), N0 (20).
    The horizon the certificate asks for is ``design.N_min``; ``design.horizon_certified`` says
    whether the spec's N reaches it."""
    if spec.scheme != "u-nmpc":
        spec = spec.replace(scheme="u-nmpc")
    return certify(spec)


def design(spec: ControllerSpec) -> Design:
    """Procedure 1 or 2 according to ``spec.scheme``."""
    return procedure_1(spec) if spec.scheme == "nmpc-t" else procedure_2(spec)
