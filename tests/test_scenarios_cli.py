"""``python -m thrust_nmpc.scenarios``: the files it writes and its exit codes."""
import pandas as pd

from thrust_nmpc.cli import main as nmpc_main
from thrust_nmpc.scenarios import main


def test_scenarios_cli_writes_outputs(tmp_path, capsys):
    rc = main(["1", "4", "--steps", "8", "--out", str(tmp_path), "--quiet", "--mode", "persistent",
               "--solver-option", "tol=1e-8"])
    assert rc == 0
    for f in ["scenario1.csv", "scenario1-paper-table.csv", "scenario4.csv", "table_v.csv", "table_v.md",
              "fig3.png", "fig4.png", "fig5.png", "fig6.png"]:
        assert (tmp_path / f).stat().st_size > 0, f
    t = pd.read_csv(tmp_path / "table_v.csv")
    assert list(t["scenario"]) == ["Scenario 1", "Scenario 1 (printed P, delta)", "Scenario 4"]
    assert t["paper_convergence_s"].tolist() == [1.8, 1.8, 2.1]
    assert (t["max_input_violation"] == 0).all()
    assert "| Scenario 1 |" in (tmp_path / "table_v.md").read_text()


def test_scenarios_cli_bad_input(tmp_path, capsys):
    assert main(["7", "--out", str(tmp_path)]) == 2
    assert "scenario '7' is neither a file nor a packaged scenario" in capsys.readouterr().err
    assert main(["3", "--out", str(tmp_path), "--solver", "nope_solver"]) == 2
    assert "solver='nope_solver' is not a known solver" in capsys.readouterr().err


def test_thrust_nmpc_run_delegates(tmp_path):
    assert nmpc_main(["run", "4", "--steps", "3", "--out", str(tmp_path), "--quiet"]) == 0
    assert (tmp_path / "scenario4.csv").exists()
