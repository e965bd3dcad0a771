from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios"


@pytest.fixture(scope="session")
def root():
    return ROOT


@pytest.fixture(scope="session")
def vehicle():
    from thrust_nmpc.io import load_vehicle
    return load_vehicle(ROOT / "models" / "crazyflie2.toml")


@pytest.fixture(scope="session")
def table_iv():
    from thrust_nmpc.certificates import design
    from thrust_nmpc.io import load_spec
    return design(load_spec(SCEN / "table_iv_u_nmpc.toml"))


@pytest.fixture(scope="session")
def table_iii():
    from thrust_nmpc.certificates import design
    from thrust_nmpc.io import load_spec
    return design(load_spec(SCEN / "table_iii_nmpc_t.toml"))


@pytest.fixture(scope="session")
def dask_client():
    """One two-worker LocalCluster for every campaign test (the engine's and the CLI's, through
    ``--scheduler``): starting worker processes is the slow part of those tests."""
    from distributed import Client, LocalCluster
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                           silence_logs=50)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()
