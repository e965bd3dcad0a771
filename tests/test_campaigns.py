"""The campaign engine on a real two-worker LocalCluster: rows, error rows, resume after Ctrl-C,
a killed worker, an existing scheduler by address; the Monte-Carlo draws; the sweep as a campaign."""
import os
import signal

import numpy as np
import pytest

from thrust_nmpc.campaigns.engine import Campaign, Task, run_campaign
from thrust_nmpc.campaigns.probes import failing_task, sleep_task
from thrust_nmpc.errors import ParameterError, RunInterrupted


@pytest.fixture(scope="module")
def client(dask_client):
    """The session's two-worker LocalCluster (conftest.py)."""
    dask_client.wait_for_workers(2, timeout=60)
    return dask_client


def test_error_rows_interrupt_and_resume(client, tmp_path):
    camp = Campaign("probe", [Task(f"t{i:02d}", failing_task, (i,)) for i in range(12)], {"what": "probe"})
    seen = []

    def stop_after_five(p):
        seen.append(p.done)
        if p.done == 5:
            raise KeyboardInterrupt

    with pytest.raises(RunInterrupted) as exc:
        run_campaign(camp, tmp_path, client=client, progress=stop_after_five, window=2)
    part = exc.value.partial
    assert part.interrupted and part.computed == 5 and len(part.table) == 5
    res = run_campaign(camp, tmp_path, client=client, csv=True)
    assert res.complete and res.reused == 5 and res.computed == 7
    t = res.table
    assert list(t["task"]) == camp.keys                      # every task once, in task order
    bad = t["i"].isna()
    assert list(t.loc[bad, "task"]) == ["t00", "t03", "t06", "t09"]
    assert t.loc[bad, "error"].str.contains("ValueError: task 3 fails on purpose").sum() == 1
    ok = t[~bad]
    np.testing.assert_array_equal(ok["square"].to_numpy(), ok["i"].to_numpy() ** 2)
    assert (tmp_path / "probe.csv").exists() and (tmp_path / "probe.parquet").exists()
    # nothing left to do: nothing recomputed; errors re-run only on request
    again = run_campaign(camp, tmp_path, client=client)
    assert again.computed == 0 and again.reused == 12
    retry = run_campaign(camp, tmp_path, client=client, retry_errors=True)
    assert retry.computed == 4 and len(retry.table) == 12
    # another campaign in the same folder is refused unless restarted
    other = Campaign("probe", [Task("x", sleep_task, (1,))])
    with pytest.raises(ParameterError, match="holds another campaign"):
        run_campaign(other, tmp_path, client=client)
    assert run_campaign(other, tmp_path, client=client, restart=True).computed == 1


def test_a_killed_worker_loses_no_task(client, tmp_path):
    camp = Campaign("sleepers", [Task(f"s{i:02d}", sleep_task, (i, 0.2)) for i in range(12)])
    pids = client.run(os.getpid)
    killed = []

    def kill_one(p):
        if p.done == 3 and not killed:
            victim = sorted(pids.values())[0]
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)

    res = run_campaign(camp, tmp_path, client=client, progress=kill_one)
    t = res.table
    assert killed and res.complete and res.errors == 0
    assert sorted(t["i"].astype(int)) == list(range(12))
    victim_rows = t[t["pid"] == killed[0]]
    assert len(victim_rows) < 12 and res.workers == 2
    client.wait_for_workers(2, timeout=60)


def test_scheduler_address_runs_the_same_campaign(client, tmp_path):
    camp = Campaign("addr", [Task(f"a{i}", sleep_task, (i,)) for i in range(6)])
    res = run_campaign(camp, tmp_path, scheduler=client.scheduler.address)
    assert res.complete and sorted(res.table["square"]) == [i * i for i in range(6)]


def test_bad_campaigns_are_refused():
    with pytest.raises(ParameterError, match="not unique"):
        Campaign("c", [Task("k", sleep_task, (1,)), Task("k", sleep_task, (2,))])
    with pytest.raises(ParameterError, match="name"):
        Campaign("a/b", [])
    with pytest.raises(ParameterError, match="window"):
        run_campaign(Campaign("c", []), "unused", window=0)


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


def test_montecarlo_and_sweep_points_as_tasks(client, tmp_path):
    """Scenario 4 (u_loc) from perturbed x0 on mismatched plants, and a two-point robustness sweep,
    through the engine: the rows are those of the pure functions."""
    from thrust_nmpc.campaigns.montecarlo import montecarlo_campaign, montecarlo_point
    from thrust_nmpc.io.scenarios import load_scenario
    from thrust_nmpc.simulation.robustness import sweep_campaign
    sc4 = load_scenario("4")[0]
    res = run_campaign(montecarlo_campaign(sc4, 3, seed=1, steps=30), tmp_path / "mc", client=client)
    assert res.complete and res.errors == 0
    direct = montecarlo_point(sc4, 1, 2, 30)
    row = res.table.iloc[2]
    assert row["converged"] == direct["converged"] and row["psi"] == pytest.approx(direct["psi"])
    assert res.table["inputs_in_U"].all()
    camp = sweep_campaign([sc4], steps=40, grid={"tau_roll_pitch": [0.0, 0.05]})
    assert camp.keys == ["Scenario 4/tau_roll_pitch/0.0", "Scenario 4/tau_roll_pitch/0.05"]
    sw = run_campaign(camp, tmp_path / "sweep", client=client)
    from thrust_nmpc.simulation.robustness import sweep_point, sweep_points
    axis, v, ps, comp = sweep_points({"tau_roll_pitch": [0.05]})[0]
    assert sw.complete and sw.table["amplitude_m"].iloc[1] == pytest.approx(
        sweep_point(sc4, axis, v, ps, comp, 40)["amplitude_m"])
