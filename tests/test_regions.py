"""Regions of attraction: the fast feasibility oracle against the reference classification, slices
cross-checked, rays, the inner ellipsoid, genericity in the prediction model, the CLI's input checks."""
from types import SimpleNamespace

import numpy as np
import pytest

from thrust_nmpc.analysis import regions as R
from thrust_nmpc.analysis.feasibility import FeasibilityOracle, verify_plan
from thrust_nmpc.io import load_scenario
from thrust_nmpc.nmpc import NMPCProblem
from thrust_nmpc.nmpc.prediction import PredictionModel, TranslationalModel


@pytest.fixture(scope="module")
def p1():
    return NMPCProblem(load_scenario("1")[0].design)


def test_oracle_agrees_with_the_reference_classification(p1):
    """The verdicts test_feasibility checks for classify_feasibility (the reference)."""
    for N, x, verdict in [(5, [0, 0.15, -0.1, 0, 0, 0], "feasible"), (3, [0, 0.15, -0.1, 0, 0, 0], "infeasible"),
                          (5, [0, 0.2, 0, 0, 0, 0], "feasible"), (4, [0, 0.2, 0, 0, 0, 0], "infeasible"),
                          (5, [0, 5, 0, 0, 0, 0], "infeasible")]:
        pr = NMPCProblem(p1.design, N=N)
        f = FeasibilityOracle(pr).classify(x)
        assert f.verdict == verdict, (N, x, f.reason)
        if verdict == "feasible":
            assert verify_plan(pr, x, 0.0, f.inputs)[0] and f.method == "plan"
        else:
            assert f.method == "proof" and f.margin > 0


def test_slice_rows_are_cross_checked(p1):
    grid = R.SliceGrid.around(p1.model.state_names, ("y", "vy"), (9, 5), {"y": 0.4, "vy": 1.0})
    import pandas as pd
    rows = sum((R.feasibility_line(p1, 0.0, X) for X in grid.lines(p1.model.state_names, p1.model.x_e)), [])
    t = pd.DataFrame(rows)
    assert list(t.columns[:7]) == ["x", "y", "z", "vx", "vy", "vz", "psi"]
    assert len(t) == 45 and t["feasible"].dtype == bool and {"verdict", "status", "seconds"} <= set(t.columns)
    assert t.loc[(t.y == 0) & (t.vy == 0), "feasible"].all()            # the equilibrium
    assert (t["in_Xf"] <= t["feasible"]).all()                           # X_f ⊆ X_N
    chk = R.cross_check(t, p1, grid)
    assert chk["passed"] and chk["feasible"] >= 3 and chk["infeasible"] >= 10
    bad = t.copy()                                                       # a wrong plan is caught
    i = int(np.flatnonzero(bad["feasible"])[0])
    bad.at[i, "plan"] = list(np.tile([0.0, 0.0, 0.0], p1.N))
    assert not R.cross_check(bad, p1, grid)["passed"]


def test_ray_bisection_brackets_the_boundary(p1):
    d = np.zeros(6)
    d[1] = 1.0                                                           # along +y
    r = R.feasibility_ray(p1, 0.0, d, 2.0, 0.01)
    assert r["radius"] < r["radius_out"] <= r["radius"] + 0.01
    assert r["Xf_radius"] < r["radius"]                                  # X_f is inside X_N
    o = FeasibilityOracle(p1)
    assert o.classify(r["radius"] * d).feasible and not o.classify(r["radius_out"] * d, warm=False).feasible
    level = R.inner_ellipsoid_level(__import__("pandas").DataFrame([r]), p1.P, p1.model.state_names)
    assert level == pytest.approx(r["radius"] ** 2 * p1.P[1, 1])


class EightStates(PredictionModel):
    """The paper's model with two extra states that decay by half each step (as an inner loop's
    attitude error would): a synthetic augmented model."""

    name = "synthetic 8-state"
    nx = 8
    state_names = ("x", "y", "z", "vx", "vy", "vz", "a1", "a2")

    def __init__(self, base: TranslationalModel):
        self.base, self.vehicle = base, base.vehicle

    def step(self, x, u, psi):
        x = np.asarray(x, float)
        return np.concatenate([self.base.step(x[..., :6], u, psi), 0.5 * x[..., 6:]], axis=-1)

    def local_input(self, x, psi):
        return self.base.local_input(np.asarray(x)[..., :6], psi)


def test_regions_are_generic_in_the_prediction_model(p1):
    """A slice in the plane of an extra state: columns named like the model's states, the other
    states at the model's rest value, feasible points verified with the model, no proof claimed
    (the reachability bound is written for (1)-(3) only)."""
    d = p1.design
    P8 = np.zeros((8, 8))
    P8[:6, :6], P8[6:, 6:] = d.P, np.eye(2)
    Q8 = np.eye(8)
    design = SimpleNamespace(spec=SimpleNamespace(N=3, scheme="nmpc-t", Q=Q8, R=d.spec.R, vehicle=d.spec.vehicle,
                                                  name="synthetic"), P=P8, delta=d.delta)
    model = EightStates(TranslationalModel(d.spec.vehicle, d.spec.gains))
    pr = NMPCProblem(design, N=3, model=model)
    grid = R.SliceGrid.around(model.state_names, ("y", "a1"), (5, 3), {"y": 0.3, "a1": 0.5})
    rows = R.feasibility_line(pr, 0.0, grid.lines(model.state_names, model.x_e)[1])
    assert list(rows[0])[:9] == [*model.state_names, "psi"]
    assert all(r["a2"] == 0.0 and r["x"] == 0.0 for r in rows)
    assert {r["verdict"] for r in rows} <= {"feasible", "unknown"}
    feas = [r for r in rows if r["feasible"]]
    assert feas and all(verify_plan(pr, [r[n] for n in model.state_names], 0.0,
                                    np.reshape(r["plan"], (3, 3)))[0] for r in feas)
    with pytest.raises(Exception, match="'w' is not a state of the model"):
        R.SliceGrid.around(model.state_names, ("y", "w"), (3, 3))


def test_campaign_cli_rejects_bad_input(capsys):
    from thrust_nmpc.cli import main
    assert main(["campaign", "roa", "1", "--slice", "y,speed", "--out", "unused"]) == 2
    assert "--slice: 'speed' is not a state of the model" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["campaign", "roa", "1", "--grid", "1x5"])
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        main(["campaign", "montecarlo", "3", "--samples", "0"])
    assert e.value.code == 2
    assert main(["campaign", "rays", "no_such_scenario", "--out", "unused"]) == 2


def test_campaign_cli_roa_writes_every_point(tmp_path):
    from thrust_nmpc.cli import main
    import pandas as pd
    rc = main(["campaign", "roa", "1", "--grid", "3x3", "--workers", "1", "--out", str(tmp_path), "--quiet"])
    assert rc == 0
    t = pd.read_csv(tmp_path / "X_N" / "roa-y-vy.csv")
    assert len(t) == 9 and (tmp_path / "y-vy.png").exists()
    import json
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["cross_check"]["passed"] and s["X_N_share"] == pytest.approx(t["feasible"].mean())
