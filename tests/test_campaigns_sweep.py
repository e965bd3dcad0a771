"""The robustness sweep as a campaign (``thrust_nmpc/campaigns/sweep.py``): task keys, rows equal
to the simulation's pure function, and the layers' direction (simulation never imports campaigns)."""
import ast
from pathlib import Path

import pytest

from thrust_nmpc.campaigns.engine import run_campaign
from sources import parse


@pytest.fixture(scope="module")
def client(dask_client):
    dask_client.wait_for_workers(2, timeout=60)
    return dask_client


def test_sweep_points_as_tasks(client, tmp_path):
    from thrust_nmpc.campaigns.sweep import sweep_campaign
    from thrust_nmpc.io.scenario_files import load_scenario
    from thrust_nmpc.simulation.robustness import sweep_point, sweep_points
    sc4 = load_scenario("4")[0]
    camp = sweep_campaign([sc4], steps=40, grid={"tau_roll_pitch": [0.0, 0.05]})
    assert camp.keys == ["Scenario 4/tau_roll_pitch/0.0", "Scenario 4/tau_roll_pitch/0.05"]
    sw = run_campaign(camp, tmp_path / "sweep", client=client)
    axis, v, ps, comp = sweep_points({"tau_roll_pitch": [0.05]})[0]
    assert sw.complete and sw.table["amplitude_m"].iloc[1] == pytest.approx(
        sweep_point(sc4, axis, v, ps, comp, 40)["amplitude_m"])


def test_simulation_imports_no_campaign_code():
    """The layers go one way: campaigns are built on simulation, never the reverse."""
    sim = Path(__file__).resolve().parents[1] / "thrust_nmpc" / "simulation"
    for path in sim.glob("*.py"):
        for node in ast.walk(parse(path)):
            if isinstance(node, ast.ImportFrom) and node.module:
                assert "campaigns" not in node.module, f"{path.name} imports {node.module}"
            if isinstance(node, ast.Import):
                assert not any("campaigns" in a.name for a in node.names), path.name
