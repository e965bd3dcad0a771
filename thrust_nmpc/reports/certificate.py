"""Human-readable text of a certificate (used by ``thrust-nmpc certify``)."""

from __future__ import annotations

import weakref

import numpy as np

from ..certificates.audit import AuditReport, audit_design
from ..certificates.design import Design, largest_equal_saturation, saturation_margins
from ..certificates.flight import FlightDesign, flight_verdict
from ..certificates.flight_audit import audit_flight_design
from ..linalg import eig_max, eig_min


def _blocks(P: np.ndarray) -> str:
    """P as the paper prints it when it has the block form [[a I3, b I3], [c I3, d I3]]."""
    a, b, d = P[0, 0], P[0, 3], P[3, 3]
    if np.allclose(P, np.kron([[a, b], [b, d]], np.eye(3)), atol=1e-9 * max(1, abs(P).max())):
        return f"[[{a:.4f} I3, {b:.4f} I3], [{b:.4f} I3, {d:.4f} I3]]"
    return np.array2string(P, precision=4, suppress_small=True)


def flight_certificate_text(d: FlightDesign, audit: AuditReport | None = None) -> str:
    """The certificate of an inner-loop-aware design (:mod:`thrust_nmpc.certificates.flight`)."""
    s = d.spec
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
    lines.append(f"  verdict      {verdict(d, audit)[1]}")
    return "\n".join(lines)


def _exact_level_line(d: Design) -> str:
    """The largest admissible X_f level (u_loc ∈ U for every ψ): proved, with the gridded estimate."""
    from ..certificates.terminal_set import admissible_level
    lv = admissible_level(d.P, d.spec.gains, d.spec.vehicle)
    return (f"  δ* exact     {lv.delta:.10g}   proved (trust-region duals, exact arithmetic; {lv.binding} bind): the "
            f"largest level with u_loc ∈ U (4) for every ψ; gridded estimate {lv.gridded:.10g} (gap {lv.grid_gap:.1e})")


def certificate_text(d: Design | FlightDesign, audit: AuditReport | None = None) -> str:
    if isinstance(d, FlightDesign):
        return flight_certificate_text(d, audit)
    s = d.spec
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
        f"  P ({d.P_source})  {_blocks(d.P)}   λ(P) ∈ [{eig_min(d.P):.4f}, {eig_max(d.P):.4f}]",
        f"               Lyapunov residual |A_clᵀPA_cl − P + M| = {d.lyapunov_residual:.3g}",
        f"  r² (34)      {d.r2:.6f}",
        f"  δ {d.delta_source:<10} {d.delta:.6f}   (largest δ inside Prop. 1's box: {d.delta_box_max:.6f})",
        _exact_level_line(d),
        f"  ρ (36)       {d.rho:.6f}   (exact contraction on X_f: {d.rho_effective:.6f})",
        f"  Γ (31)       λmax = {eig_max(d.Gamma):.6f}",
        f"  Q* (40)      λmax = {eig_max(d.Q_star):.6f}",
        f"  M ⪰ Q*       λmin(M − Q*) = {d.M_minus_Qstar:.6f}: "
        + ("holds (Proposition 3, Assumption 1)" if d.assumption_1_holds else "FAILS (Proposition 3 not applicable)"),
        f"  c, γ (43)    c = {d.c:.6f}, γ = {d.gamma:.6f}  (γ1 = {d.gamma1:.6f}, γ2 = {d.gamma2:.6f}, (50))",
        f"  N0 (20)      {d.N0:.4f}  ->  smallest certified horizon {d.N_min}; horizon N = {s.N} "
        + ("reaches it" if d.horizon_certified else "does not reach it"),
    ]
    if audit is not None:
        lines.append(f"  audit        {audit.n_states} states of X_f × {audit.n_psi} yaw angles ψ ∈ [−π, π], "
                     "worst margins:")
        for c in audit.checks:
            tag = "ok " if c.passed else ("FAIL" if c.required else "info")
            lines.append(f"    [{tag}] {c.statement:<46} {c.worst_margin: .4e}  at ψ = {c.worst_psi:+.3f}")
    lines.append(f"  verdict      {verdict(d, audit)[1]}")
    return "\n".join(lines)


def verdict(d: Design | FlightDesign, audit: AuditReport | None = None, N: int | None = None) -> tuple[bool, str]:
    """(certified, text) of a design at horizon ``N`` (default the spec's): NMPC-t needs M ⪰ Q*
    (Proposition 3, Theorem 1); u-NMPC needs N >= N0 of (20) (Proposition 4, Theorem 2); a failed
    audit (when given) withdraws either.  Inner-loop-aware designs: :func:`~thrust_nmpc.certificates.flight.flight_verdict`."""
    if isinstance(d, FlightDesign):
        return flight_verdict(d, audit, N)
    s = d.spec
    N = s.N if N is None else N
    if s.scheme == "nmpc-t":
        ok = d.assumption_1_holds
        text = ("CERTIFIED (Theorem 1)" if ok else
                f"NOT CERTIFIED: M ⪰ Q* fails (λmin(M − Q*) = {d.M_minus_Qstar:.4g} < 0, Proposition 3)")
    else:
        ok = N >= d.N0
        text = ("CERTIFIED (Theorem 2, for V_N(x0) <= cγ)" if ok
                else f"NOT CERTIFIED by (20): N = {N} < N0 = {d.N0:.2f}")
    if audit is not None and not audit.passed:
        failed = ", ".join(c.statement for c in audit.checks if c.required and not c.passed)
        ok, text = False, f"NOT CERTIFIED: AUDIT FAILED on {failed} (as computed: {text})"
    return ok, text


_AUDITS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def audit(d: Design | FlightDesign, **kwargs) -> AuditReport:
    """The numerical audit that fits the design: Propositions 1-4's (:func:`audit_design`) or the
    inner-loop design's (:func:`audit_flight_design`); ``kwargs`` are their sampling sizes.  The
    audits are seeded, hence deterministic: a design (frozen) audited twice with the same sizes
    (a run's verdict, then its Table V row) is audited once."""
    memo = _AUDITS.setdefault(d, {})
    key = tuple(sorted(kwargs.items()))
    if key not in memo:
        memo[key] = audit_flight_design(d, **kwargs) if isinstance(d, FlightDesign) else audit_design(d, **kwargs)
    return memo[key]
