"""``thrust-nmpc tune``: grid, tables, optimize, horizon."""
import json

import pandas as pd
import pytest

from thrust_nmpc.cli import main


def test_tune_grid_csv(tmp_path, capsys):
    out = tmp_path / "g.csv"
    assert main(["tune", "grid", "--k1", "-1.3", "-1.1", "3", "--k2", "-1.0", "-0.8", "3", "--out", str(out)]) == 0
    df = pd.read_csv(out)
    assert len(df) == 9 and set(df.columns) >= {"k1", "k2", "m2", "m3", "gamma2", "N0", "c"}
    best = df.loc[df["N0"].idxmin()]
    assert (best["k1"], best["k2"], best["m2"], best["m3"]) == (-1.2, -0.8, 1.0, 0.0)
    assert "535" not in capsys.readouterr().out


def test_tune_tables(tmp_path):
    assert main(["tune", "tables", "--out", str(tmp_path)]) == 0
    for f in ["table_i.csv", "table_i.md", "table_ii.csv", "table_ii.md", "fig1.png", "fig2.png"]:
        assert (tmp_path / f).stat().st_size > 0
    t1 = pd.read_csv(tmp_path / "table_i.csv")
    assert len(t1) == 5 and t1["N0_paper"].tolist() == [3121, 2786, 176.1, 154.1, 153.1]
    assert len(pd.read_csv(tmp_path / "table_ii.csv")) == 8


def test_tune_optimize_json(capsys):
    assert main(["tune", "optimize", "--bound", "paper", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"N_min", "alpha", "sublevel", "k1", "k2", "M", "N0"} <= set(out)
    assert out["N_min"] == 152 and out["alpha"] > 0
    assert main(["tune", "optimize", "--bound", "growth", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"N_min", "alpha", "sublevel", "k1", "k2", "M"} <= set(out) and out["N_min"] <= 10 and out["alpha"] > 0


def test_tune_horizon(root, capsys):
    assert main(["tune", "horizon", str(root / "scenarios" / "table_iv_u_nmpc.toml"), "--json"]) == 0
    rows = {r["bound"]: r for r in json.loads(capsys.readouterr().out)}
    assert rows["paper"]["N_min"] == 152 and rows["lyapunov"]["N_min"] == 61 and rows["growth"]["N_min"] == 12


def test_bad_arguments_exit_2_naming_the_argument(capsys, root):
    from clitools import cli
    cases = [
        (["grid", "--k1", "0.5", "1", "3"], "--k1: every k1 must be < 0 by (26)"),
        (["grid", "--U", "5"], "violates (28)"),
        (["grid", "--q", "-1"], "argument --q: -1.0 must be a number > 0"),
        (["grid", "--q", "nan"], "argument --q: nan must be a finite number"),
        (["grid", "--R", "-1"], "argument --R: -1.0 must be a number >= 0"),
        (["grid", "--k1", "-1", "-0.1", "0"], "--k1 START STOP NUM: NUM 0 must be an integer >= 1"),
        (["grid", "--k1", "-1", "-0.1", "2.5"], "--k1 START STOP NUM: NUM '2.5' is not an integer"),
        (["grid", "--k1", "-1", "inf", "2"], "--k1 START STOP NUM: START and STOP must be finite numbers"),
        (["grid", "--k1", "-1.6", "-0.1", "100", "--k2", "-1.6", "-0.1", "100", "--m2", "1", "6", "100", "--m3", "-2",
          "2", "100"], "--k1 × --k2 × --m2 × --m3: 100,000,000 grid points would need about"),
        (["grid", "--top", "0"], "argument --top: 0 must be an integer >= 1"),
        (["optimize", "--horizon", "0"], "argument --horizon: 0 must be an integer >= 2"),
        (["optimize", "--horizon", "1000000"], "argument --horizon: 1,000,000 horizon steps"),
        (["optimize", "--optimize-q", "--q-max", "0.5"], "argument --q-max: 0.5 must be a number >= 1"),
        (["optimize", "--seed", "-1"], "argument --seed: -1 must be an integer >= 0"),
        (["optimize", "--validate", "-1"], "argument --validate: -1 must be an integer >= 0"),
        (["horizon", root / "scenarios" / "table_iv_u_nmpc.toml", "--N", "0"], "argument --N: 0 must be an integer >= 2"),
        (["horizon", "table_iv_u_nmpc", "--N", "100000"], "argument --N: 100,000 horizon steps (an N x N linear "
                                                          "program) would need about"),
        (["horizon", "table_iv_u_nmpc", "--x0", "0", "0", "0", "0", "0", "nan"], "argument --x0: nan must be a finite"),
    ]
    for argv, words in cases:
        rc, out, err = cli(capsys, "tune", *argv, "--out", "unused.csv") if argv[0] == "grid" else cli(capsys, "tune", *argv)
        assert rc == 2 and "error:" in err and words in err, (argv, err)
        assert " M" not in err.split("error:")[-1].split(":")[0]           # --horizon 0 does not blame M
        assert "nan" not in out.lower()


def test_optimize_an_uncertifiable_horizon_exits_1(capsys):
    from clitools import cli
    rc, out, _ = cli(capsys, "tune", "optimize", "--bound", "paper", "--horizon", "2")
    assert rc == 1 and "NOT CERTIFIED at N = 2" in out


def test_horizon_x0_is_evaluated_at_the_horizon_it_reports(capsys, monkeypatch):
    """``tune horizon --N 20 --x0 ...``: V_N(x0) at N = 20, the N each row reports (covered only
    where N = 20 is certified: growth), and separately at each certificate's N_min; V at N is
    solved once for the three bounds (it does not depend on the bound) and is V_20(x0) itself.
    (The values at N_min = 152, 61, 12 are stubbed: which N is asked for is what is tested.)"""
    from thrust_nmpc.analysis import horizon_validation
    from thrust_nmpc.certificates.horizon import horizon_certificate
    from thrust_nmpc.io import load_spec
    x0 = ["0", "0.15", "-0.1", "0", "0", "0"]
    real, asked = horizon_validation.covers, []

    def covers(cert, x, *a, **k):
        asked.append(cert.N)
        return real(cert, x, *a, **k) if cert.N == 20 else (True, 0.1 * cert.N)

    monkeypatch.setattr(horizon_validation, "covers", covers)
    assert main(["tune", "horizon", "table_iv_u_nmpc", "--N", "20", "--x0", *x0, "--json"]) == 0
    rows = {r["bound"]: r for r in json.loads(capsys.readouterr().out)}
    assert sorted(asked) == [12, 20, 61, 152]                       # V_20 once, then each N_min once
    spec = load_spec("table_iv_u_nmpc").replace(scheme="u-nmpc", N=20)
    v20 = real(horizon_certificate(spec, "growth"), [float(v) for v in x0])[1]
    for b, r in rows.items():
        assert r["N"] == 20 and r["x0"]["N"] == 20 and r["x0"]["V_N"] == pytest.approx(v20, rel=1e-6)
        assert r["x0"]["covered"] == (r["certified_at_N"] and v20 <= r["sublevel"])
        assert r["x0_at_N_min"]["N"] == r["N_min"] != 20
        assert r["x0_at_N_min"]["V_N"] == pytest.approx(0.1 * r["N_min"])
    assert rows["growth"]["certified_at_N"] and rows["growth"]["x0"]["covered"]
    assert not rows["paper"]["certified_at_N"] and not rows["paper"]["x0"]["covered"]
    assert rows["growth"]["x0_at_N_min"]["N"] == 12
    assert main(["tune", "horizon", "table_iv_u_nmpc", "--N", "20", "--x0", *x0]) == 0
    text = capsys.readouterr().out
    assert "V_20(x0) = " in text and "(not covered: N = 20 is not certified)" in text and "at N_min: V_12(x0)" in text
