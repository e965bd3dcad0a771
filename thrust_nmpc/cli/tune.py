"""``thrust-nmpc tune ...``: Section V (grid, Tables I-II, Figures 1-2) and the horizon certificates."""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from .common import (EXIT_FAILED, EXIT_OK, OutputDir, check_size, finite_float, float_at_least, int_at_least,
                     json_text, nonnegative_float, output_file, positive_float, positive_int, report_stale, seed_arg,
                     size_arg, text_arg)

X0 = [0.0, 0.15, -0.1, 0.0, 0.0, 0.0]
DELTA_CHOICES = {"exact": "exact", "eq34": "eq34", "prop1": "eq34"}   # "prop1": the former name of eq34


#: memory a point of the tuning grid takes (the arrays of (65) and the CSV's frame; measured
#: about 60 bytes a point on large grids): grids that would not fit are refused
GRID_POINT_BYTES = 256
#: memory of a horizon certificate per N² (its relaxed-DP linear program; measured 97 N² bytes)
HORIZON_BYTES_PER_N2 = 128


def _axis_size(spec: list[str], name: str) -> int:
    """NUM of START STOP NUM (an integer >= 1; errors name the option)."""
    from ..checks import cli_type, integer
    from ..errors import ParameterError
    try:
        return cli_type(integer, low=1)(spec[2])
    except argparse.ArgumentTypeError as exc:
        raise ParameterError(f"--{name} START STOP NUM: NUM {exc}") from None


def _axis(spec: list[str], name: str) -> np.ndarray:
    """START STOP NUM -> a 1-D grid; errors name the option."""
    from ..checks import cli_type, number
    from ..errors import ParameterError
    start, stop, _ = spec
    try:
        a, b = (cli_type(number)(v) for v in (start, stop))
    except argparse.ArgumentTypeError as exc:
        raise ParameterError(f"--{name} START STOP NUM: START and STOP must be finite numbers: {exc}") from None
    return np.round(np.linspace(a, b, _axis_size(spec, name)), 12)


def horizon_arg(low: int):
    """An argparse type: a horizon N >= ``low`` whose certificate (an N × N linear program) fits
    in memory."""
    as_int = int_at_least(low)

    def parse(text: str) -> int:
        from ..errors import ParameterError
        n = as_int(text)
        try:
            check_size("value", n, HORIZON_BYTES_PER_N2 * float(n), "horizon steps (an N x N linear program)")
        except ParameterError as exc:
            raise argparse.ArgumentTypeError(str(exc)[len("value: "):]) from None
        return n

    parse.__name__ = "integer"
    return parse


def cmd_grid(a) -> int:
    from ..certificates.design import check_saturation_limits
    from ..certificates.tuning import grid_search
    from ..errors import ParameterError
    from ..model.vehicle import Vehicle
    sizes = [_axis_size(getattr(a, n), n) for n in ("k1", "k2", "m2", "m3")]
    check_size("--k1 × --k2 × --m2 × --m3", math.prod(sizes), GRID_POINT_BYTES, "grid points")
    k1, k2, m2, m3 = (_axis(getattr(a, n), n) for n in ("k1", "k2", "m2", "m3"))
    if np.any(k1 >= 0):
        raise ParameterError(f"--k1: every k1 must be < 0 by (26), got {k1[k1 >= 0].tolist()}")
    if np.any(k2 >= 0):
        raise ParameterError(f"--k2: every k2 must be < 0 by (26), got {k2[k2 >= 0].tolist()}")
    check_saturation_limits(a.U, Vehicle())
    out = output_file(a.out)
    t0 = time.perf_counter()
    res = grid_search(k1, k2, m2, m3, q1=a.q, q2=a.q, lam_max_R=a.R, U=a.U)
    dt = time.perf_counter() - t0
    if not np.isfinite(res.N0).any():
        raise ParameterError("no point of the grid satisfies (26) and (56) (m2 > m3²): nothing to rank")
    res.to_frame().to_csv(out, index=False)
    print(f"grid {len(k1)}x{len(k2)} (k1, k2) x {len(m2)}x{len(m3)} (m2, m3) = {res.gamma2.size} points in "
          f"{dt * 1e3:.1f} ms -> {out}")
    for r in res.best(a.top):
        if math.isfinite(r["N0"]):
            print("  k1={k1:g} k2={k2:g} m3={m3:g} m2={m2:g}  gamma2*={gamma2:.4f} gamma={gamma:.4f} "
                  "N0={N0:.2f} c={c:.4f}".format(**r))
    return EXIT_OK


def cmd_tables(a) -> int:
    from ..certificates.tuning import FIG2_K1, FIG2_K2, FIG2_M2, FIG2_M3, grid_search
    from ..reports import figures
    from ..reports.markdown import markdown
    from ..reports.tables import table_i, table_ii, table_ii_linear
    out = OutputDir(a.out, "tune tables", expect=["table_i.csv", "table_i.md", "table_ii.csv", "table_ii.md",
                                                  "table_ii_linear.csv", "fig1.png", "fig2.png"])
    t1 = table_i()
    t1.to_csv(out.file("table_i.csv"), index=False)
    out.file("table_i.md").write_text(
        "Table I recomputed (Procedure 2, U = 1.0875). N0 by (20) as printed; the paper's N0 equal "
        "N0 + 1; its c equal ours × (1.085/1.0875)² (docs/reproduction.md).\n\n" + markdown(t1))
    grid = grid_search(FIG2_K1, FIG2_K2, FIG2_M2, FIG2_M3)
    t2 = table_ii(grid)
    t2.to_csv(out.file("table_ii.csv"), index=False)
    lin = table_ii_linear()
    out.file("table_ii.md").write_text(
        "Table II: the paper's four rows recomputed, then the four best (k1, k2) of our grid "
        "(Figure 2's mesh: k1, k2 ∈ {−1.6, …, −0.1}, m2 ∈ [1, 6] × 51, m3 ∈ [−2, 2] × 41; Q = I6, R = 0.01 I3).\n\n"
        + markdown(t2)
        + "\nLinear-controller rows (method of the paper's [16]): the paper's values beside what the "
          "linearised model with the linear controller Δu = G⁻¹Kx gives under the same Propositions "
          "(M = I6), and our feedback-linearisation design for the same gains. The printed rows cannot be "
          "reconstructed from this paper (docs/reproduction.md).\n\n" + markdown(lin))
    lin.to_csv(out.file("table_ii_linear.csv"), index=False)
    figures.fig1_gamma2([(-0.1, -0.1), (-1.0, -1.0)], FIG2_M2, FIG2_M3, out.file("fig1.png"))
    figures.fig2_maps(grid, out.file("fig2.png"))
    print((out.path / "table_i.md").read_text())
    print((out.path / "table_ii.md").read_text())
    print(f"wrote table_i.csv/md, table_ii.csv/md, table_ii_linear.csv, fig1.png, fig2.png in {out.path}")
    report_stale(out, "complete")
    return EXIT_OK


def _load(path):
    from ..io.designs import load_spec
    return load_spec(path)


def _state_arg(text: str):
    """One state of --cover: comma-separated numbers, e.g. 0,0.15,-0.1,0,0,0."""
    import argparse

    from ..checks import vector
    from ..errors import ParameterError
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a state: give comma-separated numbers, "
                                         "e.g. 0,0.15,-0.1,0,0,0") from None
    try:
        return vector("--cover state", values).tolist()
    except ParameterError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _delta_note(c: dict) -> str:
    """', proved; gridded estimate ... (relative gap ...)' for an exact X_f level."""
    if c.get("delta_gridded") is None:
        return ""
    return f", proved; gridded estimate {c['delta_gridded']:.10g}, relative gap {c['delta_gap_to_gridded']:.1e}"


def _cover_progress(row) -> None:
    import sys
    lv = f"level {row.level.level:.4g}" if row.level.certified else "not certified"
    print(f"  N = {row.N}: {lv}: {row.verdict} ({row.reason})", file=sys.stderr, flush=True)


def _cover_text(res) -> list[str]:
    """Lines describing a covering search (:class:`~thrust_nmpc.analysis.covering.CoverResult`)."""
    lines = [f"{res.family}: " + (f"smallest covering horizon N = {res.N}" if res.N is not None else
                                  f"NO covering horizon found ({res.reason})")]
    for h in res.history:
        lv = f"level c_N = {h.level.level:.6g}, alpha_N = {h.level.alpha:.3g}" if h.level.certified else \
            f"not certified (alpha_N = {h.level.alpha:.3g})"
        lines.append(f"  N = {h.N}: {lv}: {h.verdict.upper()}")
        for i, e in enumerate(h.enclosures):
            lines.append(f"    state {i}: {e.lower:.9g} <= V_N <= {e.upper:.9g}")
        if h.enclosures:
            lines.append(f"    (upper: cost of a feasible plan, a proof; lower: {h.enclosures[0].lower_method})")
        if not h.enclosures:
            lines.append(f"    {h.reason}")
    cov = res.covering
    if cov is not None:
        c = cov.level.summary
        if "k1" in c:
            lines.append(f"  certificate at N = {res.N}: {c['bound']} bound, k1 = {c['k1']:.6g}, k2 = {c['k2']:.6g}, "
                         f"M = {np.round(c['M'], 6).tolist()}, X_f level delta = {c['delta']:.10g} ({c['delta_rule']}"
                         + _delta_note(c) + f"), alpha_N = {c['alpha']:.4g}, "
                         f"covers V_N <= {c['sublevel']:.6g}")
        else:
            lines.append(f"  certificate at N = {res.N}: alpha_N = {c['alpha']:.4g}, covers V_N <= {c['sublevel']:.4g}")
    return lines


def _cover(family, a):
    from ..analysis.covering import covering_horizon
    return covering_horizon(family, a.cover, a.psi, N_max=a.max_horizon, progress=_cover_progress)


def cmd_optimize_cover(a) -> int:
    from ..analysis.covering import certificate_family
    from ..errors import ParameterError
    if a.horizon is not None:
        raise ParameterError("--cover searches the horizon and --horizon fixes it: give one of them")
    if a.x0 is not None:
        raise ParameterError("--x0 checks one state against the certificate found, --cover searches the horizon "
                             "for states: put the state in --cover")
    if a.optimize_q:
        raise ParameterError("--cover with --optimize-q: scaling Q changes the controller (its V_N), so the states "
                             "would be covered for another controller; give one of them")
    spec = _load(a.design)
    t0 = time.perf_counter()
    fam = certificate_family(spec, a.bound, optimize=True, delta_rule=DELTA_CHOICES[a.delta])
    res = _cover(fam, a)
    out = res.to_dict()
    out["seconds"] = time.perf_counter() - t0
    if a.validate and res.N is not None:
        from ..analysis.horizon_validation import validate_horizon_certificate
        out["validation"] = validate_horizon_certificate(res.covering.level.certificate, n_states=a.validate,
                                                         seed=a.seed).to_dict()
    if a.json:
        print(json_text(out, indent=2))
    else:
        print("\n".join(_cover_text(res)))
        if "validation" in out:
            v = out["validation"]
            print(f"  validation on {v['n_states']} states: worst relaxed-DP margin {v['worst_rdp_margin']:.3g}, "
                  f"worst growth margin {v['worst_growth_margin']:.3g} -> " + ("passed" if v["passed"] else "FAILED"))
    ok = res.N is not None and ("validation" not in out or out["validation"]["passed"])
    return EXIT_OK if ok else EXIT_FAILED


def cmd_optimize(a) -> int:
    if a.cover is not None:
        return cmd_optimize_cover(a)
    from ..analysis.horizon_validation import covers, validate_horizon_certificate
    from ..certificates.optimize import optimize_certificate
    spec = _load(a.design)
    t0 = time.perf_counter()
    res = optimize_certificate(spec, a.bound, horizon=a.horizon, delta_rule=DELTA_CHOICES[a.delta],
                               optimize_q=a.optimize_q, q_bounds=(1.0, a.q_max))
    out = res.to_dict()
    out["seconds"] = time.perf_counter() - t0
    cert = res.certificate
    if a.x0 is not None:
        inside, V = covers(cert, a.x0)
        out["x0"] = {"x0": a.x0, "V_N": V, "covered": inside}
    if a.validate:
        out["validation"] = validate_horizon_certificate(cert, n_states=a.validate, seed=a.seed).to_dict()
    if a.json:
        print(json_text(out, indent=2))
    else:
        print(f"bound {a.bound}: N_min = {out['N_min']}, alpha_N = {out['alpha']:.4g}, "
              f"covers V_N <= {out['sublevel']:.4g}")
        print(f"  k1 = {out['k1']:.4f}, k2 = {out['k2']:.4f}, M = {np.round(out['M'], 4).tolist()}, "
              f"Q = {out['Q_scale']:.4g} I6, delta = {out['delta']:.4g} ({out['delta_rule']}{_delta_note(out)})")
        if "N0" in out:
            print(f"  N0 = {out['N0']:.3f} (grid best {res.grid_best['N0']:.3f})")
        if "x0" in out:
            print(f"  x0 = {a.x0}: V_N(x0) = {out['x0']['V_N']:.4f} -> " + ("covered" if out["x0"]["covered"] else "NOT covered"))
        if "validation" in out:
            v = out["validation"]
            print(f"  validation on {v['n_states']} states: worst relaxed-DP margin {v['worst_rdp_margin']:.3g}, "
                  f"worst growth margin {v['worst_growth_margin']:.3g} -> " + ("passed" if v["passed"] else "FAILED"))
        if not cert.certified:
            print(f"  NOT CERTIFIED at N = {cert.N}: alpha_{cert.N} = {cert.alpha_lp:.4g} <= 0 "
                  f"(the {a.bound} bound certifies N >= {cert.N_min})")
    ok = cert.certified and ("validation" not in out or out["validation"]["passed"])
    return EXIT_OK if ok else EXIT_FAILED


def cmd_horizon_cover(a) -> int:
    from ..analysis.covering import certificate_family
    from ..certificates.horizon import BOUNDS
    from ..errors import ParameterError
    if a.N is not None or a.x0 is not None:
        raise ParameterError("--cover searches the horizon for its states; --N fixes the horizon and --x0 checks a "
                             "state at it: give --cover alone (put the state in --cover)")
    spec = _load(a.design)
    bounds = BOUNDS if spec.paper_bounds else (None,)
    results = [_cover(certificate_family(spec, b or "growth", delta_rule=DELTA_CHOICES[a.delta]), a) for b in bounds]
    if a.json:
        print(json_text([r.to_dict() for r in results], indent=2))
    else:
        for r in results:
            print("\n".join(_cover_text(r)))
    return EXIT_OK if any(r.N is not None for r in results) else EXIT_FAILED


def cmd_horizon(a) -> int:
    """The three certificates at the horizon N examined (``--N``, default the design's, at least 2),
    each with its N_min; with ``--x0``, V_N(x0) at that same N (covered when the certificate
    certifies N and V_N(x0) <= c_ℓ) and, when N_min differs, V at N_min (covered there)."""
    from ..analysis.horizon_validation import covers
    from ..certificates.horizon import BOUNDS, horizon_certificate
    if a.cover is not None:
        return cmd_horizon_cover(a)
    spec = _load(a.design).replace(scheme="u-nmpc")
    rule = DELTA_CHOICES[a.delta]
    N = a.N or max(2, spec.N)
    check_size("--N", N, HORIZON_BYTES_PER_N2 * float(N), "horizon steps (an N x N linear program)")
    values: dict[int, float] = {}              # V_N(x0) per N: it does not depend on the bound

    def at(cert) -> dict:
        if cert.N not in values:
            values[cert.N] = covers(cert, a.x0)[1]
        v = values[cert.N]
        return {"N": cert.N, "V_N": v, "sublevel": cert.sublevel, "certified": cert.certified,
                "covered": bool(cert.certified and v <= cert.sublevel)}

    rows = []
    for b in BOUNDS:
        c = horizon_certificate(spec.replace(N=N), b, rule)
        r = {"bound": b, "N": c.N, "alpha_at_N": c.alpha_lp, "certified_at_N": c.certified, "N_min": c.N_min,
             "sublevel": c.sublevel, "delta": c.delta, "delta_rule": c.delta_rule}
        if a.x0 is not None:
            r["x0"] = at(c)
            if c.N_min is not None and c.N_min != c.N:
                r["x0_at_N_min"] = at(horizon_certificate(spec.replace(N=c.N_min), b, rule))
        if c.level is not None:
            r.update(delta_gridded=c.level.gridded, delta_gap_to_gridded=c.level.grid_gap)
        rows.append(r)
    if a.json:
        print(json_text(rows, indent=2))
    else:
        for r in rows:
            line = (f"{r['bound']:>9}: N_min = {r['N_min']}, alpha_{r['N']} = {r['alpha_at_N']:.4g} "
                    f"({'certifies' if r['certified_at_N'] else 'does not certify'} N = {r['N']}), "
                    f"covers V_N <= {r['sublevel']:.4g}; X_f level delta = {r['delta']:.10g} "
                    f"({r['delta_rule']}{_delta_note(r)})")
            for key in ("x0", "x0_at_N_min"):
                if key in r:
                    x = r[key]
                    what = ("covered" if x["covered"] else
                            "not covered" + ("" if x["certified"] else f": N = {x['N']} is not certified"))
                    line += ("; at N_min: " if key == "x0_at_N_min" else "; ") + f"V_{x['N']}(x0) = {x['V_N']:.4f} ({what})"
            print(line)
    return EXIT_OK


def _cover_options(p, what: str) -> None:
    from ..checks import cli_type, integer, number
    p.add_argument("--cover", nargs="+", type=_state_arg, default=None, metavar="X0",
                   help=f"{what}; each X0 is comma-separated numbers (6 states; an inner-loop design also takes "
                        "its full state), e.g. --cover 0,0.15,-0.1,0,0,0. Proved: V_N(X0) <= the cost of a feasible "
                        "plan; not covered: a lower bound of V_N(X0) above the level. Exit 1 if no horizon covers")
    p.add_argument("--max-horizon", type=cli_type(integer, "--max-horizon", low=2), default=400,
                   help="largest horizon the --cover search examines (default 400)")
    p.add_argument("--psi", type=cli_type(number, "--psi", low=-math.pi, high=math.pi), default=0.0,
                   help="yaw of the --cover states, in [-pi, pi] (default 0)")


def _range(name, default):
    return dict(nargs=3, default=[str(v) for v in default], metavar=("START", "STOP", "NUM"),
                help=f"{name} grid: START STOP NUM (default {default[0]:g} {default[1]:g} {default[2]})")


def add_parser(sub) -> None:
    t = sub.add_parser("tune", help="u-NMPC tuning and horizon certificates (Section V)")
    ts = t.add_subparsers(dest="tune_command", required=True)
    g = ts.add_parser("grid", help="grid search (65) of Remark 6, vectorised; writes CSV")
    g.add_argument("--k1", **_range("k1 (< 0)", (-1.6, -0.1, 16)))
    g.add_argument("--k2", **_range("k2 (< 0)", (-1.6, -0.1, 16)))
    g.add_argument("--m2", **_range("m2", (1.0, 6.0, 51)))
    g.add_argument("--m3", **_range("m3", (-2.0, 2.0, 41)))
    g.add_argument("--q", type=positive_float, default=1.0, help="Q = q I6, q > 0 (default 1)")
    g.add_argument("--R", type=nonnegative_float, default=0.01, help="lambda_max(R) >= 0 (default 0.01)")
    g.add_argument("--U", type=positive_float, default=1.0875,
                   help="U_x = U_y = U_z, satisfying (27)-(29) (default 1.0875)")
    g.add_argument("--top", type=positive_int, default=4, help="rows to print (default 4)")
    g.add_argument("--out", type=text_arg, default="out/grid.csv", help="CSV file (default out/grid.csv)")
    g.set_defaults(func=cmd_grid)
    tb = ts.add_parser("tables", help="Tables I-II and Figures 1-2")
    tb.add_argument("--out", type=text_arg, default="out/tables", help="output folder (default out/tables)")
    tb.set_defaults(func=cmd_tables)
    o = ts.add_parser("optimize", help="continuous optimisation of a u-NMPC certificate over (k1, k2, M)")
    o.add_argument("--bound", choices=["paper", "lyapunov", "growth"], default="growth")
    o.add_argument("--design", default="table_iv_u_nmpc", help="design file giving Q, R, U, vehicle "
                                                              "(default: the packaged table_iv_u_nmpc)")
    o.add_argument("--horizon", type=horizon_arg(2), default=None,
                   help="horizon to certify, >= 2 (default: the smallest possible)")
    o.add_argument("--delta", choices=sorted(DELTA_CHOICES), default="exact",
                   help="X_f level: largest admissible (exact) or δ of (34) (eq34; 'prop1' is its old name); "
                        "the paper bound always uses (34)")
    o.add_argument("--optimize-q", action="store_true", help="also scale Q = q Q_base, q in [1, --q-max]")
    o.add_argument("--q-max", type=float_at_least(1.0), default=100.0,
                   help="largest scale q of Q with --optimize-q, >= 1 (default 100)")
    o.add_argument("--x0", nargs=6, type=finite_float, default=None, help="check whether x0 is covered (solves V_N(x0))")
    o.add_argument("--validate", type=size_arg(4096, "sampled states", low=0), default=0, metavar="N",
                   help="validate on N sampled states (solves u-NMPC)")
    _cover_options(o, "the smallest horizon whose optimised certificate (largest certified level at each N) "
                      "provably contains every given state")
    o.add_argument("--seed", type=seed_arg, default=0, help="seed of the validation's states (default 0)")
    o.add_argument("--json", action="store_true")
    o.set_defaults(func=cmd_optimize)
    h = ts.add_parser("horizon", help="the three horizon certificates of a design file")
    h.add_argument("design", help="design file (e.g. scenarios/table_iv_u_nmpc.toml) or a packaged name")
    h.add_argument("--delta", choices=sorted(DELTA_CHOICES), default="exact")
    h.add_argument("--N", type=horizon_arg(2), default=None, help="horizon to examine, >= 2 (default: the design's)")
    h.add_argument("--x0", nargs=6, type=finite_float, default=None,
                   help="a state: V_N(x0) at the N examined (and at each certificate's N_min), covered or not")
    _cover_options(h, "for each certificate of the design (its own gains and M; an inner-loop design: its one "
                      "certificate), the smallest horizon whose certified set provably contains every given state")
    h.add_argument("--json", action="store_true")
    h.set_defaults(func=cmd_horizon)
