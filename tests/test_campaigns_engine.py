"""The campaign engine (``thrust_nmpc/campaigns/engine.py``) on a real two-worker LocalCluster:
rows, error rows, resume after Ctrl-C, a killed worker, an existing scheduler by address; a
scheduler address where no Dask scheduler answers fails fast (malformed, a closed loopback port, a
loopback server that is not Dask's).  (A LocalCluster's workers leave Ctrl-C to the command:
test_cli_campaign.py, with a real SIGINT to the process group.)"""
import os
import signal

import numpy as np
import pytest

from clitools import SilentServer, closed_port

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


# ---------------------------------------------------------------- scheduler addresses (this machine only)
@pytest.mark.parametrize("address,words", [
    ("notanaddress", "is not a scheduler address"), ("tcp://127.0.0.1", "is not a scheduler address"),
    ("tcp://127.0.0.1:0", "a port in 1..65535"), ("tcp://127.0.0.1:99999", "a port in 1..65535"), ("tcp://127.0.0.1:abc", "is not a scheduler address"),
    ("ucx://127.0.0.1:8786", "protocol 'ucx' is not supported"), ("", "must be a non-empty string"),
    ("tcp://no-such-host.invalid:8786", "does not resolve")])
def test_a_malformed_scheduler_address_is_refused(address, words):
    from thrust_nmpc.campaigns.engine import connect
    with pytest.raises(ParameterError, match=words):
        with connect(address):
            pass


def test_a_closed_loopback_port_is_refused_at_once():
    from thrust_nmpc.campaigns.engine import probe_scheduler
    port = closed_port()
    with pytest.raises(ParameterError, match=f"connection refused \\(nothing listens on 127.0.0.1:{port}"):
        probe_scheduler(f"tcp://127.0.0.1:{port}")


@pytest.mark.parametrize("send", [b"", b"HTTP/1.1 400 Bad Request\r\n\r\n" + b"x" * 64])
def test_a_loopback_server_that_is_not_dask_is_refused_within_the_probe_timeout(send):
    """A server that accepts and stays silent, or answers what is not Dask's protocol: refused
    (``distributed.Client`` alone waits on the first past its 20 s connect timeout)."""
    from thrust_nmpc.campaigns.engine import probe_scheduler
    srv = SilentServer(send)
    try:
        with pytest.raises(ParameterError, match="is not a Dask scheduler"):
            probe_scheduler(srv.address, timeout=1.0)
    finally:
        srv.close()


def test_a_real_scheduler_passes_the_probe(client):
    from thrust_nmpc.campaigns.engine import probe_scheduler
    probe_scheduler(client.scheduler.address)


def test_workers_that_would_not_fit_in_memory_are_refused():
    from thrust_nmpc.campaigns.engine import connect
    with pytest.raises(ParameterError, match="workers: 100,000 worker processes would need about"):
        with connect(workers=100_000):
            pass
    with pytest.raises(ParameterError, match="workers=0 must be an integer >= 1"):
        with connect(workers=0):
            pass
