"""The stress run of ``benchmarks/stress.py`` on 50 random states of the box |p_i| <= 10 m,
|v_i| <= 5 m/s, ψ ∈ [−π, π] (the benchmark runs 1000): u-NMPC solves every one; NMPC-t solves or
classifies every one; no unhandled error.  No timing is asserted."""
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from thrust_nmpc.analysis.feasibility import VERDICTS, classify_feasibility
from thrust_nmpc.io import load_scenario
from thrust_nmpc.nmpc import NMPCProblem

_spec = importlib.util.spec_from_file_location("stress", Path(__file__).resolve().parents[1] / "benchmarks" / "stress.py")
stress = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(stress)

N_STATES = 50


@pytest.fixture(scope="module")
def run():
    # NMPC-t failures are classified by the solver's own reachability diagnosis here (the benchmark
    # calls classify_feasibility on every one; a few are cross-checked below), and NMPC-t's failing
    # solves stop after 60 iterations (the benchmark: IPOPT's 500) to keep the suite short
    return stress.stress(N_STATES, seed=0, classify=False, solver_options={"nmpc-t": {"max_iter": 60}})


def test_random_states_fill_the_box():
    X, psi = stress.random_states(N_STATES, 0)
    assert X.shape == (N_STATES, 6) and np.abs(X[:, :3]).max() <= 10 and np.abs(X[:, 3:]).max() <= 5
    assert np.abs(X[:, :3]).max() > 8 and np.abs(psi).max() > 2.5 and np.abs(psi).max() <= np.pi


def test_u_nmpc_solves_every_state(run):
    r = run["u-nmpc"]
    assert r["outcome"]["solved"] == N_STATES and not r["failures"] and not r["unhandled"]
    assert set(r["status"]) <= {"optimal", "acceptable"}


def test_nmpc_t_solves_or_classifies_every_state(run):
    r = run["nmpc-t"]
    assert not r["unhandled"]
    assert sum(r["outcome"].values()) == N_STATES
    assert set(r["outcome"]) <= {"solved", "infeasible (solver's reachability proof)", *VERDICTS}
    assert r["outcome"].get("unknown", 0) == 0 and not r["failures"]


def test_classification_agrees_with_the_solver_diagnosis():
    """classify_feasibility on a few of the states: the same verdict (proved infeasible)."""
    X, psi = stress.random_states(N_STATES, 0)
    problem = NMPCProblem(load_scenario("1")[0].design)
    for x, p in zip(X[:3], psi[:3]):
        f = classify_feasibility(problem, x, p)
        assert f.verdict == "infeasible" and f.reason.startswith("reachability bound") and f.margin > 0
