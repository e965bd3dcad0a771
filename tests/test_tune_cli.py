"""``thrust-nmpc tune``: grid, tables, optimize, horizon."""
import json

import pandas as pd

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
