"""The public contract: Controller.from_file(path, **overrides), make_step(x, psi), last, reset()."""
import re

import numpy as np
import pytest

from thrust_nmpc import Controller, ControllerSettings
from thrust_nmpc.errors import ParameterError, SolveError
from thrust_nmpc.io import load_scenario, scenario_path
from thrust_nmpc.model import step
from thrust_nmpc.simulation import RunOptions, run_closed_loop

X0 = np.array([0.0, 0.15, -0.1, 0.0, 0.0, 0.0])


def _plain_loop(ctrl, x0, psi, steps):
    """The loop of the README example: measure, make_step, apply to the model (1)."""
    x, X = np.asarray(x0, float), [np.asarray(x0, float)]
    for _ in range(steps):
        u = ctrl.make_step(x, psi)
        x = step(x, u, psi, ctrl.vehicle)
        X.append(x)
    return np.array(X)


def test_readme_example_runs(root):
    """The README's "use it in your own loop" block (at most 6 lines) runs as printed."""
    text = (root / "README.md").read_text()
    block = re.search(r"<!-- own-loop -->\s*```python\n(.*?)```", text, re.S)
    assert block, "README has no own-loop example"
    code = block.group(1)
    assert len(code.strip().splitlines()) <= 6
    import os
    cwd = os.getcwd()
    try:
        os.chdir(root)
        env = {}
        exec(compile(code, "README.md", "exec"), env)
    finally:
        os.chdir(cwd)
    assert np.linalg.norm(env["x"][:3]) < 0.05 * np.linalg.norm(X0[:3])
    assert env["ctrl"].last.status == "optimal"


@pytest.mark.parametrize("key,steps", [("1", 60), ("1-paper-table", 60), ("2", 15), ("3", 60), ("4", 60)])
def test_from_file_reproduces_each_scenario(key, steps):
    """Controller.from_file + the plain loop = the scenario's closed loop (rebuild mode, the paper's
    reference) to 1e-6, for every scenario file."""
    path = scenario_path(key)
    sc, _ = load_scenario(path)
    ref = run_closed_loop(sc.with_settings(mode="rebuild") if key != "2" else sc, options=RunOptions(steps=steps))
    assert ref.completed
    ctrl = Controller.from_file(path)
    assert ctrl.settings.mode == "persistent" and ctrl.scheme == sc.controller
    X = _plain_loop(ctrl, sc.x0, sc.psi, steps)
    np.testing.assert_allclose(X, ref.states, atol=1e-6)


def test_overrides_and_design_files(root):
    ctrl = Controller.from_file(root / "scenarios" / "scenario1.toml", solver="casadi_fatrop", mode="rebuild",
                                on_failure="shift", delay_steps=1)
    s = ctrl.settings
    assert (s.solver, s.mode, s.on_failure, s.delay_steps) == ("casadi_fatrop", "rebuild", "shift", 1)
    assert ctrl.backend == "rebuild" and len(ctrl.pending) == 1
    d = Controller.from_file(root / "scenarios" / "table_iii_nmpc_t.toml")      # a design file
    assert d.scheme == "nmpc-t" and d.problem.N == 5 and d.backend == "pynumero-cyipopt"
    assert Controller.from_file("table_iii_nmpc_t").problem.N == 5               # a packaged name
    with pytest.raises(ParameterError, match=r"unknown controller settings \['solvr'\]"):
        Controller.from_file("scenario1", solvr="x")
    with pytest.raises(ParameterError, match="on_failure='retry' is not one of"):
        Controller.from_file("scenario1", on_failure="retry")
    with pytest.raises(ParameterError, match="delay_steps=-1 must be an integer >= 0"):
        Controller.from_file("scenario1", delay_steps=-1)


def test_controller_from_objects(table_iii):
    a = Controller(table_iii, ControllerSettings(horizon=6))
    b = Controller(table_iii.spec)                       # a spec is certified first
    assert a.problem.N == 6 and b.problem.N == 5 and b.design.delta == pytest.approx(table_iii.delta)
    with pytest.raises(ParameterError, match="must be a Design"):
        Controller("scenario1.toml")
    with pytest.raises(ParameterError, match="settings=.* must be a ControllerSettings"):
        Controller(table_iii, {"mode": "rebuild"})


def test_step_info(table_iii):
    ctrl = Controller(table_iii)
    u = ctrl.make_step(X0, 0.0)
    L = ctrl.last
    assert L.k == 0 and L.action == "mpc" and L.success and L.status == "optimal" and L.iterations > 0
    assert L.x_plan.shape == (6, 6) and L.u_plan.shape == (5, 3)
    np.testing.assert_array_equal(L.u, u)
    np.testing.assert_allclose(L.u_plan[0], L.u_solver)
    assert L.terminal_value <= table_iii.delta * (1 + 1e-9) and np.isfinite(L.value)
    assert 0 <= L.prepare_s and 0 < L.solve_s <= L.total_s
    np.testing.assert_array_equal(L.x_measured, X0)
    ctrl.make_step(step(X0, u, 0.0, ctrl.vehicle), 0.0)
    assert ctrl.last.k == 1 and ctrl.last.iterations < L.iterations        # warm-started
    ctrl.reset()
    assert ctrl.last is None
    ctrl.make_step(X0, 0.0)
    assert ctrl.last.k == 0 and ctrl.last.iterations == L.iterations       # cold again after reset


@pytest.mark.parametrize("settings", [dict(), dict(mode="rebuild"), dict(solver="casadi_ipopt"),
                                      dict(solver="casadi_fatrop"), dict(solver="ripopt"), dict(law="local")])
def test_bad_measurements_on_every_path(table_iii, settings):
    ctrl = Controller(table_iii, ControllerSettings(**settings))
    bad = [(np.zeros(5), 0.0, r"x has shape \(5,\)"), ([0, 0, np.nan, 0, 0, 0], 0.0, "non-finite"),
           (["a"] * 6, 0.0, "not a numeric"), (X0, 4.0, r"psi=4.0 must be a finite yaw angle in \[-π, π\]"),
           (X0, float("nan"), "psi=nan"), (X0, "north", "psi='north' is not a number")]
    for x, psi, match in bad:
        with pytest.raises(ParameterError, match=match):
            ctrl.make_step(x, psi)
    assert ctrl.last is None                 # nothing was done
    u = ctrl.make_step(X0, np.pi)            # the interval is closed
    assert ctrl.vehicle.contains_input(u)


def test_raise_policy_returns_nothing(table_iii):
    """A failed solve under the 'raise' policy raises SolveError with the status; nothing is returned."""
    ctrl = Controller(table_iii, ControllerSettings(horizon=1))
    with pytest.raises(SolveError, match="solve failed at step 0: infeasible"):
        ctrl.make_step([1.0, 1.0, 1.0, 0, 0, 0])
    assert ctrl.last.action == "stop (solve failed)" and not ctrl.last.success and np.isnan(ctrl.last.u).all()


def test_delay_compensation_unit(table_iii):
    """With d = 1 the controller solves from f(x_k, q) — q its own queued output (u_e before the
    first) — and returns what a delay-free controller returns from that state."""
    d1 = Controller(table_iii, ControllerSettings(delay_steps=1))
    d0 = Controller(table_iii, ControllerSettings(delay_steps=0))
    veh = d1.vehicle
    np.testing.assert_array_equal(d1.pending[0], veh.u_e)
    x = X0.copy()
    for k in range(4):
        queued = d1.pending[0]
        u = d1.make_step(x, 0.1)
        x_hat = step(x, queued, 0.1, veh)
        np.testing.assert_allclose(d1.last.x_solved, x_hat, atol=1e-15)
        np.testing.assert_allclose(u, d0.make_step(x_hat, 0.1), atol=1e-7)
        d0.reset()
        np.testing.assert_array_equal(d1.pending[0], u)      # the output joins the queue
        x = step(x, queued, 0.1, veh)                        # the plant applies the queued one
    d1.reset(pending=[np.array([9.0, 0.01, -0.01])])
    np.testing.assert_array_equal(d1.pending[0], [9.0, 0.01, -0.01])
    with pytest.raises(ParameterError, match="pending has 2 inputs; the controller's delay is 1"):
        d1.reset(pending=[veh.u_e, veh.u_e])


def test_delay_compensated_closed_loop_matches_delay_free_model():
    """On a plant with a one-step delay, the compensating controller's closed loop is the delay-free
    closed loop shifted by one step (the nominal model predicts exactly)."""
    from thrust_nmpc.simulation import PlantSettings
    sc, _ = load_scenario("3")
    delayed = run_closed_loop(sc.with_settings(delay_steps=1), options=RunOptions(plant=PlantSettings(delay_steps=1),
                                                                                 steps=30))
    x1 = step(sc.x0, sc.design.spec.vehicle.u_e, 0.0, sc.design.spec.vehicle)
    free = run_closed_loop(sc, x0=x1, options=RunOptions(steps=29))
    np.testing.assert_allclose(delayed.states[1:], free.states, atol=1e-6)
