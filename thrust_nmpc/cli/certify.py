"""``thrust-nmpc certify FILE``: Propositions 1-4 and the numerical audit of a design.  Loads no
Pyomo module (numpy/scipy only)."""

from __future__ import annotations

import json

from .common import EXIT_FAILED, EXIT_OK, int_at_least, positive_int


def run(args) -> int:
    from ..io.designs import load_spec
    from ..reports.certificate import audit, certificate_text, verdict

    spec = load_spec(args.file)
    d = spec.certify()
    rep = None if args.no_audit else audit(d, n_states=args.samples, n_psi=args.psi, seed=args.seed)
    ok, _ = verdict(d, rep)
    if args.json:
        out = d.to_dict()
        out["audit"] = None if rep is None else rep.to_dict()
        out["certified"] = bool(ok)
        print(json.dumps(out, indent=2))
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
    c.add_argument("file", help="design file (e.g. scenarios/table_iv_u_nmpc.toml), scenario file, or the "
                                "name of a packaged one")
    c.add_argument("--json", action="store_true", help="print a JSON object instead of text")
    c.add_argument("--samples", type=int_at_least(2), default=10_000,
                   help="states sampled in X_f, half on its boundary (default 10000, at least 2)")
    c.add_argument("--psi", type=positive_int, default=13, help="yaw angles on the grid over [-pi, pi] (default 13)")
    c.add_argument("--seed", type=int, default=0, help="random seed of the sampling (default 0)")
    c.add_argument("--no-audit", action="store_true", help="skip the numerical audit")
    c.set_defaults(func=run)
