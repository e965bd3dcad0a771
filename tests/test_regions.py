"""Regions of attraction: the fast feasibility oracle against the reference classification, slices
cross-checked, rays and their bisection, the inner ellipsoid, genericity in the prediction model
(a synthetic 8-state model and the inner-loop-aware flight model: its reachability proof, X_f
from the offset-free target), closed loops on the region plant (controller reuse, early settling,
the fallback solve path), the certified sets of the horizon certificates (multistart values), the
CLI's input checks and outputs."""
import json
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from thrust_nmpc.analysis import regions as R
from thrust_nmpc.analysis.feasibility import FeasibilityOracle, terminal_values, verify_plan
from thrust_nmpc.errors import ParameterError
from thrust_nmpc.io import load_scenario, scenario_path
from thrust_nmpc.nmpc import NMPCProblem
from thrust_nmpc.nmpc.prediction import PredictionModel, TranslationalModel
from thrust_nmpc.nmpc.reachability import SeparationBound, affine_structure


@pytest.fixture(scope="module")
def p1():
    return NMPCProblem(load_scenario("1")[0].design)


def _untuned(sc, Q_p, R, N, kappa):
    """The experiment file's scenario with its design and settings as they were before the
    robustness tuning (no set-point rate cost: 12 states; cyipopt, the default estimator) — the
    design these region tests were written and checked for."""
    from thrust_nmpc.certificates.flight import certify_flight
    spec = sc.design.spec.replace(Q_state=np.diag([Q_p] * 3 + [1.0] * 3 + [0.1, 0.1, 0.01]), R=R, N=N, kappa=kappa,
                                  rate_weight=np.zeros((3, 3)))
    return sc.replace(design=certify_flight(spec)).with_settings(solver="cyipopt", on_failure="raise", restarts=2,
                                                                 estimator={})


@pytest.fixture(scope="module")
def flight():
    """The flight NMPC-t problem (12 states: p, v, φ, θ, T, bias) and the flight u-NMPC scenario."""
    t = _untuned(load_scenario(scenario_path("experiment-nmpc-t"))[0], 10.0, 0.1, 8, 2.0)
    u = _untuned(load_scenario(scenario_path("experiment-u-nmpc"))[0], 10.0, 0.01, 24, 1.3)
    return SimpleNamespace(problem=NMPCProblem(t.design), scenario_t=t, scenario_u=u)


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


def test_regions_are_generic_in_the_prediction_model(p1):
    """A slice in the plane of an extra state of a model without an affine structure: columns
    named like the model's states, the other states at the model's rest value, feasible points
    verified with the model, no proof claimed (no reachability bound for that model)."""
    d = p1.design
    P8 = np.zeros((8, 8))
    P8[:6, :6], P8[6:, 6:] = d.P, np.eye(2)
    Q8 = np.eye(8)
    design = SimpleNamespace(spec=SimpleNamespace(N=3, scheme="nmpc-t", Q=Q8, R=d.spec.R, vehicle=d.spec.vehicle,
                                                  name="synthetic"), P=P8, delta=d.delta)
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


# ---------------------------------------------------------------- the inner-loop-aware (flight) model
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


def test_flight_rays_live_on_the_translational_states(flight):
    """Rays over x..vz embedded in the 12-state model: X_f's radius along y is the one of its
    P-block in the yaw frame (rotated with ψ), and a bias direction is refused for rays."""
    pr = flight.problem
    names = pr.model.state_names
    D = R.embed_directions(np.eye(6)[[1]], ("x", "y", "z", "vx", "vy", "vz"), names)
    assert D.shape == (1, 12) and D[0, 1] == 1
    assert R.terminal_set_radius(pr, D[0], 0.0) == pytest.approx(np.sqrt(pr.delta / pr.P[1, 1]))
    # at ψ = π/2 the world y axis is the yaw frame's −x axis
    assert R.terminal_set_radius(pr, D[0], np.pi / 2) == pytest.approx(np.sqrt(pr.delta / pr.P[0, 0]))
    E, P_S = R.ray_subspace(pr, ("x", "y", "vx"), 0.0)
    np.testing.assert_allclose(P_S, pr.P[np.ix_([0, 1, 3], [0, 1, 3])])
    with pytest.raises(ParameterError, match="not an ellipsoid"):
        R.terminal_set_radius(pr, np.eye(12)[10], 0.0)


# ---------------------------------------------------------------- closed loops
def test_region_plant_is_the_prediction_model(flight):
    """Paper designs: the nominal model (1); the flight designs: the simulated vehicle with the
    design's own lags and gains and the scenario's (compensated) delay, inner loop at rest."""
    assert R.region_plant(load_scenario("3")[0], 0.2) is None
    sc = flight.scenario_u
    L = sc.design.spec.loop
    p = R.region_plant(sc, 0.2)
    assert p.taus == (L.tau_roll, L.tau_pitch) and p.tau_thrust == L.tau_thrust and p.gain_thrust == L.gain_thrust
    assert p.delay_steps == sc.settings.delay_steps == 1 and p.yaw0 == 0.2 and p.noise_std == (0.0, 0.0, 0.0)


def test_reused_controller_and_early_settling(p1):
    """run_closed_loop(controller=) gives the run of a new controller; settle= ends a converged
    run early, complete, its last second within tol; a controller of other settings is refused."""
    from thrust_nmpc.nmpc.controller import Controller
    from thrust_nmpc.simulation.closed_loop import RunOptions, run_closed_loop
    sc = load_scenario("3")[0].with_settings(mode="persistent", solver="casadi_sqp")
    ctrl = Controller(sc.design, sc.settings)
    x0 = [0.4, -0.3, 0.2, 0.1, 0.3, -0.2]
    a = run_closed_loop(sc, x0, RunOptions(steps=20))
    run_closed_loop(sc, [1, 1, 1, 0, 0, 0], RunOptions(steps=5), controller=ctrl)      # leave a warm start behind
    b = run_closed_loop(sc, x0, RunOptions(steps=20), controller=ctrl)
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.inputs, b.inputs)
    c = run_closed_loop(sc, x0, RunOptions(steps=400, settle=(0.01, 1.0)), controller=ctrl)
    assert c.completed and 20 < len(c.log) - 1 < 400
    assert np.abs(c.states[-10:]).max() <= 0.01 and np.abs(c.states[-11]).max() > 0.01
    with pytest.raises(ParameterError, match="other settings"):
        run_closed_loop(sc.with_settings(horizon=5), x0, RunOptions(steps=2), controller=ctrl)
    with pytest.raises(ParameterError, match="settle"):
        RunOptions(settle=(0.0, 1.0))


def test_closed_loop_points_fast_path_and_fallback():
    """u-NMPC N = 10 from an off-nominal state: casadi_sqp gives IPOPT's closed loop; where the
    fast path fails (here forced by an SQP iteration limit of 1) the point is decided by the
    fallback IPOPT with its own options, and the row says so."""
    from thrust_nmpc.simulation.closed_loop import RunOptions, run_closed_loop
    sc = load_scenario("3")[0].with_settings(mode="persistent")
    x0 = np.array([0.5, -1.0, 0.3, 0.2, 0.5, -0.4])
    a, b = (run_closed_loop(sc.with_settings(solver=s), x0, RunOptions(steps=25)) for s in ("casadi_sqp", "casadi_ipopt"))
    np.testing.assert_allclose(a.states, b.states, atol=1e-7)
    f = R.closed_loop_point(sc.with_settings(solver="casadi_sqp", solver_options={"sqp.max_iter": 1}),
                            [0, 0.05, 0, 0, 0, 0], 0.0, 60)
    assert "Maximum_Iterations_Exceeded" in f["first_failure"] and f["backend"] == "casadi-compiled"
    assert f["converged"] and f["inputs_in_U"]


def test_u_loc_region_bounds_its_velocity():
    """Scenario 4 (u_loc saturated onto U) comes back from 10 m but not from 6 m/s (measured)."""
    sc = load_scenario("4")[0]
    ok = R.closed_loop_point(sc, [0, 10, 0, 0, 0, 0], 0.0, 300)
    bad = R.closed_loop_point(sc, [0, 0, 0, 0, 6, 0], 0.0, 300)
    assert ok["converged"] and ok["inputs_in_U"] and not bad["converged"] and bad["final_distance"] > 100


# ---------------------------------------------------------------- certified sets
def test_certified_sets_of_the_horizon_certificates(flight):
    """Table IV's growth certificate: N = 10 not certified, N_min = 12 with c_ℓ = 1.3746; the
    optimised one at N = 10: c_ℓ = 2.2111 (tune optimize --bound growth --horizon 10); the
    flight u-NMPC: c_ℓ of its relaxed-DP certificate at N_min = 24, none at N = 10."""
    d3 = load_scenario("3")[0].design
    g10, g12 = R.certified_set(d3, 10), R.certified_set(d3, 12)
    assert not g10.certified and g10.alpha < 0 and g10.N_min == 12
    assert g12.certified and g12.level == pytest.approx(1.37465, abs=1e-4)
    o10 = R.certified_set(d3, 10, "optimized")
    assert o10.certified and o10.level == pytest.approx(2.2111, abs=1e-3) and o10.alpha > 0
    fd = flight.scenario_u.design
    f24 = R.certified_set(fd, 24)
    assert f24.certified and f24.level == fd.sublevel and not R.certified_set(fd, 10).certified
    with pytest.raises(ParameterError, match="certificate="):
        R.certified_set(d3, 12, "best")


def test_certified_membership_uses_the_global_value():
    """u-NMPC N = 10 at v_z = 1.138 m/s: the cold start ends on a saddle (V = 2.19976), the
    perturbed starts find the minimum 2.19076 (docs/reproduction.md); with c_ℓ between them the
    state is certified only by the multistart value."""
    pr = NMPCProblem(load_scenario("3")[0].design, N=10)
    r = R.value_points(pr, 0.0, [[0, 0, 0, 0, 0, 1.138]], 2.195)[0]
    assert r["V_cold"] == pytest.approx(2.19976, abs=1e-4) and r["V"] == pytest.approx(2.19076, abs=1e-4)
    assert r["certified"] and r["starts_ok"] == 5
    ray = R.value_ray(pr, 0.0, np.eye(6)[1], 2.2111, 4.0, 0.005)
    assert 0.50 < ray["radius"] < 0.53 and ray["radius_out"] - ray["radius"] <= 0.005


# ---------------------------------------------------------------- the command line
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
    assert main(["campaign", "rays", "3", "--states", "y,phi", "--out", "unused"]) == 2
    assert "--states: 'phi' is not a state" in capsys.readouterr().err


def test_campaign_cli_roa_writes_every_point(tmp_path, dask_client):
    from thrust_nmpc.cli import main
    addr = ["--scheduler", dask_client.scheduler.address, "--quiet"]
    rc = main(["campaign", "roa", "1", "--grid", "3x3", "--out", str(tmp_path / "t"), *addr])
    assert rc == 0
    t = pd.read_csv(tmp_path / "t" / "X_N" / "roa-y-vy.csv")
    assert len(t) == 9 and (tmp_path / "t" / "y-vy.png").exists()
    s = json.loads((tmp_path / "t" / "summary.json").read_text())
    assert s["cross_check"]["passed"] and s["X_N_share"] == pytest.approx(t["feasible"].mean())
    # u-NMPC at its certified horizon: closed loops and {V_N <= c_ℓ} on the same grid
    rc = main(["campaign", "roa", "3", "--horizon", "12", "--grid", "2x2", "--half-width", "y=0.05",
               "--half-width", "vy=0.05", "--steps", "60", "--out", str(tmp_path / "u"), *addr])
    s = json.loads((tmp_path / "u" / "summary.json").read_text())
    assert rc == 0 and s["empirical_share"] == 1.0 and s["certified_share"] == 1.0
    assert s["certificate_level"] == pytest.approx(1.37465, abs=1e-4) and s["solver"] == "casadi_sqp"
    c = pd.read_csv(tmp_path / "u" / "certified-growth" / "certified-y-vy.csv")
    assert list(c.columns[:7]) == ["task", "error", "task_s", "worker", "x", "y", "z"] and c["certified"].all()
