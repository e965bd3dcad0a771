"""The covering horizon (analysis/covering.py, ``tune optimize --cover``, ``tune horizon --cover``):
Section VI's x0 under each certificate of Table IV, the optimised growth certificate (N = 6, not
10), the inner-loop design (not covered, proved), and the proofs checked independently: a plan's
cost recomputed by the model's own rollout, the lower bounds below every plan's cost."""
import json

import numpy as np
import pytest

from thrust_nmpc.analysis.covering import (FlightFamily, PaperFamily, certificate_family, covering_horizon, plan_cost,
                                           value_enclosure)
from thrust_nmpc.cli import main
from thrust_nmpc.errors import ParameterError
from thrust_nmpc.model import stage_cost
from thrust_nmpc.model.dynamics import simulate

X0 = [0.0, 0.15, -0.1, 0.0, 0.0, 0.0]


@pytest.fixture(scope="module")
def flight_design(root):
    from thrust_nmpc.certificates import certify_flight
    from thrust_nmpc.io import load_spec
    return certify_flight(load_spec(root / "scenarios" / "flight_u_nmpc.toml"))


def test_table_iv_certificates_cover_x0(table_iv):
    """Table IV's own gains and M: the growth certificate covers x0 at its N_min = 12, the Lyapunov
    one at 61 (both on {V_N <= 1.3746}, the proved X_f level); the paper's (c = 0.2869) at no N:
    V_152(x0) >= 0.36455 proved, and V_N is nondecreasing in N."""
    got = {b: covering_horizon(certificate_family(table_iv.spec, b), X0) for b in ("growth", "lyapunov", "paper")}
    assert got["growth"].N == 12 and got["lyapunov"].N == 61
    for b in ("growth", "lyapunov"):
        h = got[b].covering
        assert h.verdict == "covered" and h.level.level == pytest.approx(1.37465, abs=1e-4)
        e = h.enclosures[0]
        assert e.lower <= e.upper <= h.level.level and e.upper - e.lower < 1e-9
    assert got["growth"].covering.enclosures[0].upper == pytest.approx(0.2970826, abs=1e-6)
    p = got["paper"]
    assert p.N is None and p.proved_never and len(p.history) == 1 and p.history[0].N == 152
    e = p.history[0].enclosures[0]
    assert e.lower > p.history[0].level.level == pytest.approx(0.286871, abs=1e-6)
    assert e.lower == pytest.approx(0.3645525, abs=1e-6)


def test_several_states_and_a_far_one(table_iv):
    fam = certificate_family(table_iv.spec, "growth")
    both = covering_horizon(fam, [X0, [0.02, 0, 0, 0, 0.05, 0]])
    assert both.N == 12 and len(both.covering.enclosures) == 2
    far = covering_horizon(fam, [X0, [0.0, 3.0, 0, 0, 0, 0]])     # V_12 >= 9 >> 1.37: never, proved
    assert far.N is None and far.proved_never and far.history[-1].verdict == "not covered"
    assert far.history[-1].enclosures[1].lower > 1.37465


def test_plan_cost_is_the_models_rollout(table_iv):
    """The upper bound recomputed independently (simulate + stage_cost); inputs outside U are projected."""
    fam = PaperFamily(table_iv.spec, "growth")
    e = value_enclosure(fam, 12, X0)
    v = table_iv.spec.vehicle
    X = simulate(np.array(X0), e.plan_u, 0.0, v)
    J = sum(float(stage_cost(X[k], e.plan_u[k], table_iv.spec.Q, table_iv.spec.R, v.u_e)) for k in range(12))
    assert e.upper == pytest.approx(J, rel=1e-11) and e.upper >= J
    assert e.solver_value == pytest.approx(J, abs=1e-8)
    prob = fam.problem(12)
    wild = np.tile([30.0, 1.0, -1.0], (12, 1))                      # far outside U
    Jw, Uw = plan_cost(prob, X0, 0.0, wild)
    assert v.contains_input(Uw).all() and np.allclose(Uw[0], [v.T_limit, v.eps_c, -v.eps_c])
    Xw = simulate(np.array(X0), Uw, 0.0, v)
    assert Jw == pytest.approx(sum(float(stage_cost(Xw[k], Uw[k], table_iv.spec.Q, table_iv.spec.R, v.u_e))
                                   for k in range(12)), rel=1e-11)
    assert Jw >= e.lower


def test_flight_u_nmpc_does_not_cover_x0(flight_design):
    """The inner-loop design's certificate ({V_N <= c_ℓ} at its N_min, whatever the files' tuning;
    the numbers are in docs/reproduction.md) does not contain x0, at any N: V_N(x0) >= ℓ*(x0) (the
    first stage, proved) is thousands of times the level, and the plan's cost bounds it above."""
    fam = certificate_family(flight_design)
    N_min = flight_design.N_min
    assert isinstance(fam, FlightFamily) and fam.N_min == N_min and fam.nx == flight_design.spec.layout.nx
    r = covering_horizon(fam, X0)
    assert r.N is None and r.proved_never and [h.N for h in r.history] == [N_min]
    h = r.history[0]
    e = h.enclosures[0]
    assert h.level.level == pytest.approx(flight_design.sublevel, rel=1e-12)
    assert e.lower > 1000 * h.level.level and e.lower <= e.upper
    assert e.lower > fam.design.sublevel_cap         # beyond any certificate around its local controller
    np.testing.assert_allclose(e.x[:6], X0)                   # completed with hover, no bias
    np.testing.assert_allclose(e.x[6:9], [0.0, 0.0, 9.81])
    with pytest.raises(ParameterError, match="inner-loop model takes 6"):
        fam.state([0.0] * 7)
    with pytest.raises(ParameterError, match="no tuning to optimise"):
        certificate_family(flight_design, optimize=True)


def test_bad_input():
    from thrust_nmpc.certificates import ControllerSpec
    with pytest.raises(ParameterError, match="not a design or spec"):
        certificate_family("table_iv")
    assert ControllerSpec in __import__("thrust_nmpc.analysis.covering", fromlist=["FAMILIES"]).FAMILIES


def test_cli_optimize_cover(capsys):
    """Section VI's x0 is covered at N = 6 by the optimised growth certificate (not 10); N = 5 is not
    (V_5(x0) >= 0.15680 > 0.07604, proved)."""
    assert main(["tune", "optimize", "--bound", "growth", "--cover", "0,0.15,-0.1,0,0,0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["N"] == 6 and out["covered"] and [h["N"] for h in out["history"]] == [5, 6]
    h5, h6 = out["history"]
    assert h5["verdict"] == "not covered" and h5["level"] == pytest.approx(0.0760408, rel=1e-5)
    assert h5["states"][0]["V_lower"] == pytest.approx(0.1567977, abs=1e-6)
    assert h6["verdict"] == "covered" and h6["level"] == pytest.approx(0.341010, rel=1e-5)
    assert h6["states"][0]["V_upper"] == pytest.approx(0.1839725, abs=1e-6)
    c = out["certificate"]
    assert c["N"] == 6 and c["alpha"] >= 1e-4 * (1 - 1e-6) and c["delta_rule"] == "exact"


def test_cli_horizon_cover_and_errors(root, capsys):
    f = str(root / "scenarios" / "table_iv_u_nmpc.toml")
    assert main(["tune", "horizon", f, "--cover", "0,0.15,-0.1,0,0,0"]) == 0
    text = capsys.readouterr().out
    assert "growth bound, the design's gains and M: smallest covering horizon N = 12" in text
    assert "paper bound, the design's gains and M: NO covering horizon" in text
    for argv, words in [
        (["optimize", "--cover", "0,0.15,-0.1,0,0,0", "--horizon", "6"], "--horizon fixes it"),
        (["optimize", "--cover", "0,0.15,-0.1,0,0,0", "--optimize-q"], "--optimize-q"),
        (["optimize", "--cover", "0,0.15,-0.1,0,0,0", "--x0", "0", "0", "0", "0", "0", "0"], "put the state in --cover"),
        (["optimize", "--cover", "0,0.15,x"], "is not a state"),
        (["optimize", "--cover", "0,0.15,-0.1"], "expected (6,)"),
        (["optimize", "--cover", "0,0.15,nan,0,0,0"], "non-finite"),
        (["horizon", f, "--cover", "0,0,0,0,0,0", "--max-horizon", "1"], "--max-horizon"),
        (["horizon", f, "--cover", "0,0,0,0,0,0", "--psi", "4"], "--psi"),
        (["horizon", f, "--cover", "0,0,0,0,0,0", "--N", "12"], "give --cover alone"),
        (["optimize", "--design", str(root / "scenarios" / "flight_u_nmpc.toml"), "--cover", "0,0.15,-0.1,0,0,0"],
         "no tuning to optimise"),
        (["optimize", "--design", str(root / "scenarios" / "flight_u_nmpc.toml")], "is not one"),
        (["horizon", str(root / "scenarios" / "flight_u_nmpc.toml")], "is not one of the paper's designs"),
    ]:
        try:
            rc = main(["tune", *argv])
        except SystemExit as exc:          # argparse's own exit
            rc = exc.code
        err = capsys.readouterr().err
        assert rc == 2 and words in err and "Traceback" not in err, (argv, err)


def test_search_logic_with_a_new_family(table_iv):
    """A new kind is one class: a family whose level grows with N (0.1 N − 0.45: N = 4 not certified)
    and whose lower bound is the first stage.  Section VI's x0 (V_N ≈ 0.16–0.30 for N = 5..12):
    N = 5, 6 undecided (lower 0.0325 <= level < upper), covered at N = 7 (level 0.25 >= V_7 = 0.21)."""
    from thrust_nmpc.analysis.covering import CertificateFamily, LevelAtN

    class Growing(CertificateFamily):
        name, fixed_level, N_min, nx = "toy", False, 4, 6

        def __init__(self):
            self.paper = PaperFamily(table_iv.spec, "growth")

        def level(self, N):
            lv = 0.1 * N - 0.45
            return LevelAtN(N, lv if lv > 0 else None, lv, None, {"N": N, "alpha": lv, "sublevel": lv})

        def problem(self, N):
            return self.paper.problem(N)

    rows = []
    r = covering_horizon(Growing(), X0, progress=rows.append)
    assert [h.verdict for h in r.history] == ["not certified", "undecided", "undecided", "covered"] and r.N == 7
    assert rows == list(r.history) and r.covering is r.history[-1]
    e = r.covering.enclosures[0]
    assert e.upper <= r.covering.level.level == pytest.approx(0.25) and e.lower == pytest.approx(0.0325)
    short = covering_horizon(Growing(), X0, N_max=5)
    assert short.N is None and not short.proved_never and "N_max = 5" in short.reason
