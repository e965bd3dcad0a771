"""An inner ellipsoid of X_N (``thrust_nmpc/analysis/regions/inner_ellipsoid.py``): a level is
reported verified only when every one of its samples was verified feasible; a withdrawn level is
shrunk inside its failed samples and sampled again."""
import numpy as np
import pandas as pd
import pytest

from thrust_nmpc.analysis import regions as R
from thrust_nmpc.analysis.feasibility import terminal_values
from thrust_nmpc.errors import ParameterError
from thrust_nmpc.io import load_scenario
from thrust_nmpc.nmpc import NMPCProblem

STATES = ("x", "y", "z", "vx", "vy", "vz")


@pytest.fixture(scope="module")
def p1():
    return NMPCProblem(load_scenario("1")[0].design)


@pytest.fixture(scope="module")
def fitted(p1):
    """Scenario 1's design, 5 random directions (seed 0): the inner level fitted to the rays is
    19.13 δ; of 10 samples of that ellipsoid (5 on its boundary) one is proved infeasible and one
    undecided (`campaign rays 1 --directions 5 --ellipsoid-samples 10`)."""
    D = R.embed_directions(R.random_directions(5, 6, 0), STATES, p1.model.state_names)
    rays = pd.DataFrame([R.feasibility_ray(p1, 0.0, d, 2.0, 0.01, index=i) for i, d in enumerate(D)])
    level = R.inner_ellipsoid_level(rays, p1)
    E, P_S = R.ray_subspace(p1, STATES, 0.0)
    X = R.ellipsoid_samples(P_S, level, 10, 0, p1.model.x_e, E)
    return level, pd.DataFrame(R.feasibility_points(p1, 0.0, X))


def test_samples_lie_in_the_ellipsoid_half_on_its_boundary(p1, fitted):
    level, t = fitted
    X = t[list(p1.model.state_names)].to_numpy()
    v = np.array([terminal_values(p1, x, 0.0) for x in X])
    assert np.all(v <= level * (1 + 1e-9)) and np.sum(np.isclose(v, level, rtol=1e-9)) == 5


def test_a_level_with_a_sample_proved_infeasible_is_not_verified(p1, fitted):
    level, t = fitted
    assert level / p1.delta == pytest.approx(19.13, abs=0.01)
    check = R.ellipsoid_check(t, p1, level)
    assert (check.samples, check.feasible, check.infeasible, check.unknown, check.errors) == (10, 8, 1, 1, 0)
    assert not check.verified and R.verified_level(t, p1, level) is None
    assert check.smallest_failed == pytest.approx(level, rel=1e-9)      # the failures are on the boundary
    nxt = R.shrunk_level(check)
    assert nxt == pytest.approx(R.SHRINK * level) and nxt < level
    ok = t[t["feasible"]]
    assert R.verified_level(ok, p1, level) == level and R.ellipsoid_check(ok, p1, level).verified


def test_error_rows_and_an_empty_table_verify_nothing(p1, fitted):
    level, t = fitted
    rows = t.astype({"feasible": object}).assign(error="")
    rows.loc[0, ["error", "feasible", "verdict"]] = ["ValueError: injected", np.nan, np.nan]   # a task that raised
    check = R.ellipsoid_check(rows, p1, level)
    assert check.errors == 1 and not check.verified and check.feasible == 7
    assert not R.ellipsoid_check(t.iloc[:0], p1, level).verified
    with pytest.raises(ParameterError, match="level=0.0 must be a number > 0"):
        R.ellipsoid_check(t, p1, 0.0)
    with pytest.raises(ParameterError, match="shrink=1.0"):
        R.shrunk_level(R.ellipsoid_check(t, p1, level), shrink=1.0)


def test_campaign_arguments_are_checked(p1):
    for kw, words in [({"samples": 0}, "samples=0"), ({"seed": -1}, "seed=-1"), ({"batch": 0}, "batch=0")]:
        with pytest.raises(ParameterError, match=words):
            R.ellipsoid_campaign(p1, 0.5, **{"samples": 4, **kw})
    with pytest.raises(ParameterError, match="level=-1"):
        R.ellipsoid_campaign(p1, -1.0, 4)
