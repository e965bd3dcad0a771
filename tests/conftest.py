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


def _untuned(sc, Q_p, R, N, kappa):
    """A flight scenario with its design and settings as they were before the robustness tuning
    (no set-point rate cost: 12 states; cyipopt, the default estimator)."""
    import numpy as np

    from thrust_nmpc.certificates.flight import certify_flight
    spec = sc.design.spec.replace(Q_state=np.diag([Q_p] * 3 + [1.0] * 3 + [0.1, 0.1, 0.01]), R=R, N=N, kappa=kappa,
                                  rate_weight=np.zeros((3, 3)))
    return sc.replace(design=certify_flight(spec)).with_settings(solver="cyipopt", on_failure="raise", restarts=2,
                                                                 estimator={})


@pytest.fixture(scope="session")
def flight_reference():
    """The reference flight problems of the region and proof tests: the packaged experiment files'
    scenarios with their designs as they were before the files' robustness tuning (12 states: p, v,
    φ, θ, T, bias; NMPC-t Q_p 10, R 0.1, N 8, κ 2; u-NMPC Q_p 10, R 0.01, N 24, κ 1.3) — the designs
    these tests' numbers were derived for.  The oracle on the tuned files' rate-cost model is tested
    on its own (tests/test_feasibility.py, a second-order loop with a dead time and a rate cost)."""
    from types import SimpleNamespace

    from thrust_nmpc.io import scenario_path
    from thrust_nmpc.io.scenario_files import load_scenario
    from thrust_nmpc.nmpc import NMPCProblem
    t = _untuned(load_scenario(scenario_path("experiment-nmpc-t"))[0], 10.0, 0.1, 8, 2.0)
    u = _untuned(load_scenario(scenario_path("experiment-u-nmpc"))[0], 10.0, 0.01, 24, 1.3)
    return SimpleNamespace(problem=NMPCProblem(t.design), scenario_t=t, scenario_u=u)
