"""Formulations, the receding-horizon runner and the scenarios of Section VI."""
import numpy as np
import pandas as pd
import pyomo.environ as pyo
import pytest

from thrust_nmpc.analysis import minimal_feasible_horizon
from thrust_nmpc.errors import ParameterError, SolveError
from thrust_nmpc.io import load_scenario, scenario_path
from thrust_nmpc.model import closed_loop_matrix, stage_cost, step
from thrust_nmpc.nmpc import NMPCProblem, NMPCSolver, StateConstraints, build_model, check_terminal_set_in
from thrust_nmpc.nmpc.solverfactory import get_solver
from thrust_nmpc.simulation import ClosedLoopResult, RunOptions, Scenario, convergence_time, run_closed_loop


@pytest.fixture(scope="module")
def scen():
    return {k: load_scenario(scenario_path(k))[0] for k in ["1", "2", "3", "4", "1-paper-table"]}


@pytest.fixture(scope="module")
def runs(scen):
    rb = lambda s: s.with_settings(mode="rebuild")  # noqa: E731
    return {
        "1": run_closed_loop(rb(scen["1"])),
        "1p": run_closed_loop(scen["1"]),
        "1-paper-table": run_closed_loop(scen["1-paper-table"]),
        "2": run_closed_loop(scen["2"], options=RunOptions(steps=40)),
        "3": run_closed_loop(rb(scen["3"])),
        "3p": run_closed_loop(scen["3"]),
        "4": run_closed_loop(scen["4"], options=RunOptions(steps=150)),
    }


def test_scenario_files(scen):
    s1, s3 = scen["1"], scen["3"]
    np.testing.assert_array_equal(s1.x0, [0, 0.15, -0.1, 0, 0, 0])
    assert s1.controller == "nmpc-t" and s1.design.spec.N == 5 and s1.steps == 60 and s1.psi == 0
    assert s3.design.spec.N == 10 and scen["2"].design.spec.N == 153
    assert scen["1-paper-table"].design.P_source == "given"
    assert scen["4"].controller == "local" and scen["4"].settings.law == "local"
    assert s1.settings.mode == "persistent" and s1.settings.on_failure == "raise"   # ControllerSettings defaults


@pytest.mark.parametrize("key", ["1", "1-paper-table", "2", "3", "4"])
def test_all_scenarios_converge(runs, key):
    r = runs[key]
    assert r.completed
    assert np.isfinite(convergence_time(r, rule="stays"))
    assert np.linalg.norm(r.states[-1]) < 0.05 * np.linalg.norm(r.states[0])


@pytest.mark.parametrize("key", ["1", "1-paper-table", "2", "3", "4"])
def test_inputs_satisfy_4(runs, scen, key):
    veh = scen["1"].design.spec.vehicle
    assert veh.contains_input(runs[key].inputs, tol=1e-9).all()


@pytest.mark.parametrize("key", ["1", "1-paper-table"])
def test_recursive_feasibility_and_value_decrease(runs, scen, key):
    """Theorem 1: the terminal constraint holds at every step and V(x_{k+1}) <= V(x_k) − ℓ(x_k, μ(x_k))."""
    r, d = runs[key], scen[key].design
    L = r.log[r.log["action"] == "mpc"]
    assert len(L) == 60
    assert (L["terminal_value"] <= d.delta * (1 + 1e-7)).all()
    V = L["V"].to_numpy()
    X = L[["x", "y", "z", "vx", "vy", "vz"]].to_numpy()
    U = L[["T", "phi", "theta"]].to_numpy()
    ell = stage_cost(X, U, d.spec.Q, d.spec.R, d.spec.vehicle.u_e)
    assert np.all(V[1:] <= V[:-1] - ell[:-1] + 1e-7)


@pytest.mark.parametrize("a,b", [("1", "1p"), ("3", "3p")])
def test_rebuild_and_persistent_agree(runs, a, b):
    np.testing.assert_allclose(runs[a].states, runs[b].states, atol=1e-6)
    assert runs[a].backend == "rebuild" and runs[b].backend == "pynumero-cyipopt"


def test_local_controller_is_linear_closed_loop(runs, scen):
    """Scenario 4: inside Prop. 1's region u_loc linearises exactly: x_{k+1} = A_cl x_k."""
    r, d = runs["4"], scen["4"].design
    X = r.states
    assert (r.log["action"].iloc[:-1] == "local").all()
    np.testing.assert_allclose(X[1:], X[:-1] @ closed_loop_matrix(d.spec.gains, 0.1).T, atol=1e-12)


def test_prediction_matches_plant(scen):
    s = scen["3"]
    solver = NMPCSolver(NMPCProblem(s.design))
    res = solver.solve(s.x0, 0.3)
    assert res.success
    np.testing.assert_allclose(res.x[1], step(s.x0, res.u[0], 0.3, s.design.spec.vehicle), atol=1e-8)
    np.testing.assert_allclose(res.x[-1], step(res.x[-2], res.u[-1], 0.3, s.design.spec.vehicle), atol=1e-8)


def test_csv_columns(runs, tmp_path):
    p = tmp_path / "s.csv"
    runs["1"].to_csv(p)
    df = pd.read_csv(p)
    for c in ["k", "t", "x", "y", "z", "vx", "vy", "vz", "T", "phi", "theta", "status", "iterations",
              "solve_s", "total_s", "prepare_s", "V", "terminal_value", "action", "u_projection"]:
        assert c in df.columns
    assert len(df) == 61 and df["status"].iloc[0] == "optimal" and df["action"].iloc[-1] == "final"


def test_min_horizon_remark_2(scen):
    """Smallest N_T feasible from x0: 4 for Procedure 1's P (the paper uses 5), 3 for the printed P;
    the phase-1 problem min x(N)ᵀPx(N) agrees: <= δ at that N, > δ one step shorter."""
    from thrust_nmpc.analysis import terminal_reachability
    for key, n in (("1", 4), ("1-paper-table", 3)):
        d = scen[key].design
        assert minimal_feasible_horizon(scen[key]) == n
        reach, _ = terminal_reachability(d, scen[key].x0, 0.0, n)
        shorter, _ = terminal_reachability(d, scen[key].x0, 0.0, n - 1)
        assert reach < d.delta < shorter
    assert terminal_reachability(scen["1"].design, scen["1"].x0, 0.0, 4)[0] == pytest.approx(0.5102, abs=1e-4)


def _far(scen, **settings):
    d = scen["1"].design
    return Scenario("far", d, x0=[1.0, 1.0, 1.0, 0, 0, 0], steps=5).with_settings(horizon=1, **settings)


def test_failure_policy_stop(scen, tmp_path):
    r = run_closed_loop(_far(scen))
    assert not r.completed and "solve failed at step 0" in r.stopped
    assert list(r.log["action"]) == ["stop (solve failed)"] and r.inputs.shape == (0, 3)
    r.to_csv(tmp_path / "f.csv")
    assert len(pd.read_csv(tmp_path / "f.csv")) == 1


def test_failure_policy_local(scen):
    """Solver made to fail (max_iter=0): u_loc is applied while x ∈ X_f, and only then."""
    d = scen["1"].design
    x0 = 0.9 * d.terminal_set.sample_boundary(1, np.random.default_rng(3))[0]
    sc = Scenario("in Xf", d, x0=x0, steps=4).with_settings(on_failure="local", solver_options={"max_iter": 0})
    r = run_closed_loop(sc)
    assert r.completed and (r.log["action"].iloc[:-1] == "local (solve failed)").all()
    assert (r.log["status"].iloc[:-1] == "max_iterations").all()
    np.testing.assert_allclose(r.states[1], closed_loop_matrix(d.spec.gains, 0.1) @ x0, atol=1e-12)
    r2 = run_closed_loop(_far(scen, on_failure="local"))
    assert not r2.completed and r2.inputs.shape == (0, 3)
    assert "'local' policy cannot act: the state is outside X_f" in r2.stopped


def test_failure_policy_shift(scen, monkeypatch):
    """After a converged plan, failed solves apply its next inputs, then the run stops saying why."""
    sc = Scenario("s3", scen["3"].design, x0=scen["3"].x0, steps=15).with_settings(on_failure="shift")
    orig = NMPCSolver.solve
    calls = {"n": 0}

    def flaky(self, x, psi=0.0):
        calls["n"] += 1
        res = orig(self, x, psi)
        if calls["n"] == 1:
            flaky.plan = res.u.copy()
            return res
        return res.failed("max_iterations", "forced failure")
    monkeypatch.setattr(NMPCSolver, "solve", flaky)
    r = run_closed_loop(sc)
    acts = list(r.log["action"])
    assert acts[0] == "mpc" and acts[1:10] == ["shift (solve failed)"] * 9 and acts[10] == "stop (solve failed)"
    np.testing.assert_allclose(r.inputs[1:10], flaky.plan[1:10])
    assert not r.completed and "'shift' policy cannot act" in r.stopped


@pytest.mark.parametrize("mode", ["rebuild", "persistent"])
def test_state_constraints(scen, mode):
    d3 = scen["3"].design
    X = StateConstraints.box([-np.inf, -0.01, -np.inf, -np.inf, -0.05, -np.inf], [np.inf] * 6)
    sc = Scenario("box", d3, x0=scen["3"].x0, steps=20, state_constraints=X).with_settings(mode=mode)
    r = run_closed_loop(sc)
    assert r.completed and (r.log["y"] >= -0.01 - 1e-7).all() and (r.log["vy"] >= -0.05 - 1e-7).all()
    free = run_closed_loop(sc.replace(state_constraints=None))
    assert free.log["vy"].min() < -0.09         # the constraint is active: without it v_y reaches -0.096
    with pytest.raises(ParameterError, match="X_f is not inside"):
        check_terminal_set_in(scen["1"].design, StateConstraints.box([-0.01] * 6, [0.01] * 6))
    with pytest.raises(ParameterError, match="must be > 0"):
        StateConstraints(np.eye(6), -np.ones(6))


def test_unavailable_solver_message():
    with pytest.raises(ParameterError, match="solver='no_such_solver_xyz' is not a known solver"):
        get_solver("no_such_solver_xyz")
    with pytest.raises(SolveError, match="solver 'ipopt' is not available"):
        get_solver("ipopt")


def test_convergence_time_rules():
    t = np.arange(6) * 0.1
    y = np.array([1.0, 0.5, 0.04, 0.06, 0.03, 0.01])
    log = pd.DataFrame({"t": t, "x": 0 * t, "y": y, "z": 0 * t})
    r = ClosedLoopResult("syn", "local", log)
    assert convergence_time(r, rule="first") == pytest.approx(0.2)
    assert convergence_time(r, rule="stays") == pytest.approx(0.4)


def test_model_components(scen):
    m = build_model(NMPCProblem(scen["1"].design), scen["1"].x0, 0.0)
    assert hasattr(m, "terminal") and len(m.u) == 15 and len(m.x) == 36
    m3 = build_model(NMPCProblem(scen["3"].design), scen["3"].x0, 0.0)
    assert not hasattr(m3, "terminal")
    assert pyo.value(m3.u[0, 0].ub) == pytest.approx(19.62)


def test_run_is_a_picklable_pure_function(scen):
    """(scenario, x0, options) -> result can be shipped to another process (Dask/multiprocessing)."""
    import pickle
    from concurrent.futures import ProcessPoolExecutor
    opts = RunOptions(steps=5)
    sc = pickle.loads(pickle.dumps(scen["3"]))
    with ProcessPoolExecutor(max_workers=1) as pool:
        remote = pool.submit(run_closed_loop, sc, [0.0, 0.1, 0.0, 0.0, 0.0, 0.0], opts).result()
    local = run_closed_loop(scen["3"], [0.0, 0.1, 0.0, 0.0, 0.0, 0.0], opts)
    np.testing.assert_allclose(remote.states, local.states, atol=1e-12)


def test_run_options_validation(scen):
    for bad in (0, -5, 2.5, True):
        with pytest.raises(ParameterError, match="steps="):
            RunOptions(steps=bad)
    with pytest.raises(ParameterError, match="options="):
        run_closed_loop(scen["3"], options={"steps": 3})


def test_steps_and_settle_are_checked():
    """Steps are integers >= 1 (not 2.5, not True) that fit in memory; settle is (tol, seconds) > 0."""
    import pytest

    from thrust_nmpc.errors import ParameterError
    from thrust_nmpc.io import load_scenario
    from thrust_nmpc.simulation import RunOptions, run_closed_loop
    for bad in [2.5, 0, -5, True]:
        with pytest.raises(ParameterError, match="steps=.* must be an integer >= 1"):
            RunOptions(steps=bad)
    s3 = load_scenario("3")[0]
    with pytest.raises(ParameterError, match="steps=2.5 must be an integer >= 1"):
        s3.replace(steps=2.5)
    with pytest.raises(ParameterError, match="steps: 1,000,000,000,000,000 closed-loop steps would need about"):
        run_closed_loop(load_scenario("4")[0], options=RunOptions(steps=10**15))
    for bad in [(0.0, 1.0), (0.1, float("nan")), "ab", (1,)]:
        with pytest.raises(ParameterError, match="settle"):
            RunOptions(settle=bad)


def test_an_interrupted_run_ends_with_the_state_it_stopped_at(monkeypatch):
    """Ctrl-C inside step 2 (its solve) or just after step 1's row is written: either way the
    partial log has steps 0 and 1 and a row k = 2 marked interrupted, holding the state at k = 2
    (the state of an uninterrupted run there), never a repeated k or empty state columns."""
    import pytest

    from thrust_nmpc.errors import RunInterrupted
    from thrust_nmpc.io import load_scenario
    from thrust_nmpc.nmpc import controller as ctl
    from thrust_nmpc.simulation import RunOptions, interrupts, run_closed_loop
    sc = load_scenario("4")[0]
    ref = run_closed_loop(sc, options=RunOptions(steps=4)).log
    cols = ["x", "y", "z", "vx", "vy", "vz"]
    real_step, real_check = ctl.Controller.make_step, interrupts.check
    for where in ("inside step 2", "after step 1"):
        calls = {"n": 0}

        def make_step(self, x, psi=0.0):
            calls["n"] += 1
            if where == "inside step 2" and calls["n"] == 3:
                raise KeyboardInterrupt
            return real_step(self, x, psi)

        def check():
            if where == "after step 1" and calls["n"] == 2:
                raise KeyboardInterrupt
            real_check()

        monkeypatch.setattr(ctl.Controller, "make_step", make_step)
        monkeypatch.setattr(interrupts, "check", check)
        with pytest.raises(RunInterrupted) as info:
            run_closed_loop(sc, options=RunOptions(steps=4))
        part = info.value.partial.log
        assert part["k"].tolist() == [0, 1, 2] and part["status"].iloc[-1] == "interrupted", (where, part["k"])
        np.testing.assert_allclose(part[cols].iloc[-1], ref[cols].iloc[2], atol=1e-12)
