"""Monte-Carlo closed loops as a campaign (``thrust_nmpc/campaigns/montecarlo.py``): seeded draws
in their ranges, the rows of the engine equal to the pure function's, seeds and counts checked."""
import numpy as np
import pytest

from thrust_nmpc.campaigns.engine import run_campaign
from thrust_nmpc.errors import ParameterError


@pytest.fixture(scope="module")
def client(dask_client):
    """The session's two-worker LocalCluster (conftest.py)."""
    dask_client.wait_for_workers(2, timeout=60)
    return dask_client


def test_montecarlo_draws_are_seeded_and_in_their_ranges():
    from thrust_nmpc.campaigns import montecarlo as mc
    x0 = np.array([0, 0.15, -0.1, 0, 0, 0])
    a, b, c = mc.draw(x0, 7, 3), mc.draw(x0, 7, 3), mc.draw(x0, 7, 4)
    np.testing.assert_array_equal(a["x0"], b["x0"])
    assert a["psi"] == b["psi"] and not np.allclose(a["x0"], c["x0"])
    draws = [mc.draw(x0, 0, i) for i in range(200)]
    dx = np.array([d["x0"] - x0 for d in draws])
    assert np.abs(dx[:, :3]).max() <= mc.POSITION_SPREAD and np.abs(dx[:, 3:]).max() <= mc.VELOCITY_SPREAD
    assert {d["delay_steps"] for d in draws} == {0, 1}
    assert all(0.9 <= d["thrust_gain"] <= 1.1 and 0 <= d["attitude_tau"] <= 0.1 for d in draws)


def test_a_negative_seed_is_refused_not_an_error_row_per_sample():
    """numpy refuses a negative seed inside each task: the campaign is refused when it is made."""
    from thrust_nmpc.campaigns.montecarlo import draw, montecarlo_campaign
    from thrust_nmpc.io.scenario_files import load_scenario
    sc4 = load_scenario("4")[0]
    for bad, words in [(-1, "seed=-1 must be an integer >= 0"), (1.5, "seed=1.5 must be an integer"),
                       (True, "seed=True must be an integer"), (2**63, "<= 9223372036854775807")]:
        with pytest.raises(ParameterError, match=words):
            montecarlo_campaign(sc4, 3, seed=bad)
    with pytest.raises(ParameterError, match="samples=0 must be an integer >= 1"):
        montecarlo_campaign(sc4, 0)
    with pytest.raises(ParameterError, match="seed=-1"):
        draw(sc4.x0, -1, 0)


def test_montecarlo_rows_are_the_pure_functions(client, tmp_path):
    """Scenario 4 (u_loc) from perturbed x0 on mismatched plants through the engine: the rows are
    those of montecarlo_point."""
    from thrust_nmpc.campaigns.montecarlo import montecarlo_campaign, montecarlo_point
    from thrust_nmpc.io.scenario_files import load_scenario
    sc4 = load_scenario("4")[0]
    res = run_campaign(montecarlo_campaign(sc4, 3, seed=1, steps=30), tmp_path / "mc", client=client)
    assert res.complete and res.errors == 0
    direct = montecarlo_point(sc4, 1, 2, 30)
    row = res.table.iloc[2]
    assert row["converged"] == direct["converged"] and row["psi"] == pytest.approx(direct["psi"])
    assert res.table["inputs_in_U"].all()
