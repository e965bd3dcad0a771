"""X_N of NMPC-t (``thrust_nmpc/analysis/regions/feasible_set.py``, ``bisection.py``): the fast
feasibility oracle against the reference classification, slices cross-checked, rays and their
bisection, genericity in the prediction model (a synthetic 8-state model and the inner-loop-aware
flight model: its reachability proof, X_f from the offset-free target)."""
from types import SimpleNamespace

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pandas as pd
import pytest

from thrust_nmpc.analysis import regions as R
from thrust_nmpc.certificates.design_kind import CertifiedDesign
from thrust_nmpc.io import load_scenario
from thrust_nmpc.nmpc import NMPCProblem
from thrust_nmpc.analysis.feasibility import FeasibilityOracle, terminal_values, verify_plan
from thrust_nmpc.nmpc.prediction import PredictionModel, TranslationalModel
from thrust_nmpc.nmpc.reachability import SeparationBound, affine_structure


@pytest.fixture(scope="module")
def p1():
    return NMPCProblem(load_scenario("1")[0].design)

@pytest.fixture(scope="module")
def flight(flight_reference):
    """The flight NMPC-t problem (12 states: p, v, φ, θ, T, bias) and the flight u-NMPC scenario
    (conftest: the designs before the files' robustness tuning)."""
    return flight_reference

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
    assert r["Xf_radius"] == pytest.approx(np.sqrt(p1.delta / p1.P[1, 1])) and r["Xf_radius"] < r["radius"]
    o = FeasibilityOracle(p1)
    assert o.classify(r["radius"] * d).feasible and not o.classify(r["radius_out"] * d, warm=False).feasible
    level = R.inner_ellipsoid_level(pd.DataFrame([r]), p1)
    assert level == pytest.approx(r["radius"] ** 2 * p1.P[1, 1])

@settings(max_examples=40, deadline=None)
@given(rho=st.floats(1e-5, 3.0), r_max=st.floats(0.5, 4.0), tol=st.floats(1e-3, 0.1))
def test_bisect_radius_brackets_any_star_shaped_radius(rho, r_max, tol):
    """For member(r) = r <= ρ: lo <= ρ < hi, hi − lo <= min(tol, 2 % of hi) (regions far smaller
    than tol are resolved relatively), or lo = r_max when r_max is inside."""
    lo, hi, n = R.bisect_radius(lambda r: r <= rho, r_max, tol)
    if rho >= r_max:
        assert lo == r_max and np.isnan(hi) and n == 1
    else:
        assert lo <= rho < hi and hi - lo <= min(tol, 0.02 * hi) + 1e-15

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

class _SyntheticDesign(CertifiedDesign):
    """A design kind of its own (the protocol's members) for the 8-state model; not certified."""
    prediction_model, default_solver = "tests.test_regions_feasible_set:EightStates", "casadi_ipopt"

    def __init__(self, spec, P, delta):
        self.spec, self.P, self.delta = spec, P, delta

    def check_state_constraints(self, X):
        pass

    def audit(self, **sizes):
        raise NotImplementedError

    def verdict(self, audit=None, N=None):
        return False, "synthetic"

    def certificate_text(self, audit=None):
        return "synthetic"


def test_regions_are_generic_in_the_prediction_model(p1):
    """A slice in the plane of an extra state of a model without an affine structure: columns
    named like the model's states, the other states at the model's rest value, feasible points
    verified with the model, no proof claimed (no reachability bound for that model)."""
    d = p1.design
    P8 = np.zeros((8, 8))
    P8[:6, :6], P8[6:, 6:] = d.P, np.eye(2)
    Q8 = np.eye(8)
    design = _SyntheticDesign(SimpleNamespace(N=3, scheme="nmpc-t", Q=Q8, R=d.spec.R, vehicle=d.spec.vehicle,
                                              name="synthetic"), P8, d.delta)
    model = EightStates(TranslationalModel(d.spec.vehicle, d.spec.gains))
    pr = NMPCProblem(design, N=3, model=model)
    assert affine_structure(model) is None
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

@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_flight_affine_structure_is_the_model_step(flight, seed):
    """x⁺ = A x + B s + Σ W_n a_ψ(Mx_n x + Ms_n s) equals the inner-loop model's own step at any
    state (attitude, thrust and bias off rest), set-point in U and yaw."""
    m = flight.problem.model
    st_ = affine_structure(m)
    rng = np.random.default_rng(seed)
    x = m.x_e + np.r_[rng.normal(0, 0.5, 6), rng.uniform(-0.2, 0.2, 2), rng.uniform(-2, 2), rng.normal(0, 0.3, 3)]
    s = rng.uniform(m.vehicle.u_lower, m.vehicle.u_upper)
    psi = rng.uniform(-np.pi, np.pi)
    np.testing.assert_allclose(st_.step(x[None], s[None], psi, m.vehicle.g)[0], m.step(x, s, psi), atol=1e-12)
    assert st_.nz == 9 and st_.lag_index == (8, 6, 7)

def test_flight_X_N_is_decided_on_the_augmented_state(flight):
    """X_f is measured from the offset-free target (rest: T = g, so x_e ∈ X_f though x_eᵀPx_e ≫ δ);
    rest and Section VI's x0 (attitude at rest) are feasible with verified plans; far states are
    proved infeasible by the reachability bound of the inner-loop model; a verified plan is
    never contradicted by a proof (soundness); the cross-check re-verifies all of it."""
    pr = flight.problem
    m = pr.model
    assert m.x_e @ pr.P @ m.x_e > 1e3 * pr.delta and terminal_values(pr, m.x_e, 0.3) == pytest.approx(0.0)
    X = np.repeat(m.x_e[None], 4, axis=0)
    X[1, :6] = [0, 0.15, -0.1, 0, 0, 0]
    X[2, 1], X[3, 4] = 3.0, 1.5
    rows = R.feasibility_line(pr, 0.0, X)
    assert [r["verdict"] for r in rows] == ["feasible", "feasible", "infeasible", "infeasible"]
    assert rows[0]["in_Xf"] and not rows[1]["in_Xf"]
    assert list(rows[0])[:13] == [*m.state_names, "psi"]
    b = SeparationBound(pr, 0.0)
    for x in X[:2]:
        assert not b.certificate(x, maxiter=300).proven
    chk = R.cross_check(pd.DataFrame(rows), pr)
    assert chk["passed"] and chk["feasible_verified"] == 2 and chk["infeasible_proved"] == 2
