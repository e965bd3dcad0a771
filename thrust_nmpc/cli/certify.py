"""``thrust-nmpc certify FILE``: Propositions 1-4 and the numerical audit of a design.  Loads no
Pyomo module (numpy/scipy only)."""

from __future__ import annotations

from .common import EXIT_FAILED, EXIT_OK, check_size, int_at_least, json_text, positive_int, seed_arg, text_arg

#: states and yaws of the probe that measures the audit's memory per (state, yaw) pair
_PROBE = (256, 2)


def audit_bytes_per_pair(d) -> float:
    """The audit's peak memory per (state, yaw) pair for design ``d``, measured on a small audit
    (the inner-loop design's audit also spans a grid of biases: about 20 × the paper's)."""
    import tracemalloc

    from ..reports.certificate import audit
    n, k = _PROBE
    started = not tracemalloc.is_tracing()
    if started:
        tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        audit(d, n_states=n, n_psi=k, seed=1)
        peak = tracemalloc.get_traced_memory()[1] - base
    finally:
        if started:
            tracemalloc.stop()
    return 1.5 * max(peak, 1) / (n * k) + 64.0


def run(args) -> int:
    from ..io.designs import load_spec
    from ..reports.certificate import audit, certificate_text, verdict

    spec = load_spec(args.file)
    d = spec.certify()
    if not args.no_audit:                # refused before allocating, naming the memory it would need
        check_size("--samples × --psi", args.samples * args.psi, audit_bytes_per_pair(d), "audited (state, yaw) pairs")
    rep = None if args.no_audit else audit(d, n_states=args.samples, n_psi=args.psi, seed=args.seed)
    ok, _ = verdict(d, rep)
    if args.json:
        out = d.to_dict()
        out["audit"] = None if rep is None else rep.to_dict()
        out["certified"] = bool(ok)
        print(json_text(out, indent=2))
    else:
        print(certificate_text(d, rep))
    return EXIT_OK if ok else EXIT_FAILED


def add_parser(sub) -> None:
    c = sub.add_parser("certify", help="compute and audit the stability certificate of a design file",
                       description="Compute P, δ, ρ, Γ, Q*, c, γ, N0 (Propositions 1-4) for a design or "
                                   "scenario file and audit them on the nonlinear model (for an inner-loop "
                                   "design, model = \"inner-loop\": the LQR terminal ingredients, δ, the "
                                   "relaxed-DP horizon, audited on the inner-loop model). Exit code 1 "
                                   "when the design is not certified or the audit fails, 2 on bad input.")
    c.add_argument("file", type=text_arg, help="design file (e.g. scenarios/table_iv_u_nmpc.toml), scenario file, or the "
                                "name of a packaged one")
    c.add_argument("--json", action="store_true", help="print a JSON object instead of text")
    c.add_argument("--samples", type=int_at_least(2), default=10_000,
                   help="states sampled in X_f, half on its boundary (default 10000, at least 2)")
    c.add_argument("--psi", type=positive_int, default=13, help="yaw angles on the grid over [-pi, pi] (default 13)")
    c.add_argument("--seed", type=seed_arg, default=0, help="random seed of the sampling, in [0, 2**63 - 1] (default 0)")
    c.add_argument("--no-audit", action="store_true", help="skip the numerical audit")
    c.set_defaults(func=run)
