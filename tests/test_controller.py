"""The public contract: Controller.from_file(path, **overrides), make_step(x, psi), last, reset()."""
import re

import numpy as np
import pytest

from thrust_nmpc import Controller, ControllerSettings
from thrust_nmpc.errors import ParameterError, SolveError
from thrust_nmpc.io import load_scenario, scenario_path
from thrust_nmpc.model import step
from thrust_nmpc.simulation import RunOptions, run_closed_loop
from sources import parse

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
    assert ctrl.backend_name == "rebuild" and len(ctrl.pending) == 1
    with pytest.warns(DeprecationWarning, match="backend_name"):
        assert ctrl.backend == "rebuild"                                         # the old name, deprecated
    d = Controller.from_file(root / "scenarios" / "table_iii_nmpc_t.toml")      # a design file
    assert d.scheme == "nmpc-t" and d.problem.N == 5 and d.backend_name == "pynumero-cyipopt"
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
    with pytest.raises(ParameterError, match="must be a certified design"):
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
                                      dict(solver="casadi_fatrop"), dict(solver="ripopt"), dict(solver="casadi_sqp"),
                                      dict(solver="casadi_sqp_rti"), dict(law="local")])
def test_bad_measurements_on_every_path(table_iii, settings):
    ctrl = Controller(table_iii, ControllerSettings(**settings))
    bad = [(np.zeros(5), 0.0, r"x has shape \(5,\)"), ([0, 0, np.nan, 0, 0, 0], 0.0, "non-finite"),
           (["a"] * 6, 0.0, "must be real numbers, not strings"),
           (X0, 4.0, r"psi=4.0 must be a finite yaw angle in \[-π, π\]"),
           (X0, float("nan"), "psi=nan"), (X0, "north", "psi='north' must be a real number"),
           # not cast silently: the imaginary part, booleans, a numeric string, a bool yaw
           (X0 + 1e-3j, 0.0, "must be real numbers, not complex numbers"),
           (np.zeros(6, bool), 0.0, "must be real numbers, not booleans"),
           (X0, "0", "psi='0' must be a real number"), (X0, True, "psi=True must be a real number"),
           (X0, np.bool_(False), "psi=.*False_? must be a real number"), (X0, 0.1 + 0j, "psi=.* must be a real number")]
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


# ---------------------------------------------------------------- the solver is checked when built
@pytest.mark.parametrize("law", ["nmpc", "local"])
def test_unknown_solver_is_refused_at_construction(table_iii, tmp_path, law):
    """A name no backend and no SolverFactory plugin knows: a ParameterError naming the known ones,
    from the objects and from a file that says it (which used to run)."""
    with pytest.raises(ParameterError, match=r"solver='nosuch' is not a known solver: .*casadi_sqp.*cyipopt"):
        Controller(table_iii, ControllerSettings(solver="nosuch", law=law))
    f = tmp_path / "s.toml"
    f.write_text('controller = "nmpc-t"\nx0 = [0, 0.15, -0.1, 0, 0, 0]\n[design]\nbase = "table_iii_nmpc_t.toml"\n'
                 '[settings]\nsolver = "nosuch"\n')
    with pytest.raises(ParameterError, match="solver='nosuch' is not a known solver"):
        Controller.from_file(f)


def test_rti_in_rebuild_mode_says_use_persistent(table_iii):
    with pytest.raises(ParameterError, match=r'persistent mode only .*mode = "persistent" \(--mode persistent\)') as e:
        Controller(table_iii, ControllerSettings(solver="casadi_sqp_rti", mode="rebuild"))
    assert "install" not in str(e.value)


def test_from_file_reads_through_the_registered_reader(tmp_path):
    """Controller.from_file without the NMPC layer importing the io layer: the reader the package
    root registered (the io layer's) reads the file; another reader can be plugged in."""
    import ast
    import inspect

    from thrust_nmpc.io.scenario_files import load_controller_config
    from thrust_nmpc.nmpc import controller, controller_files
    tree = parse(inspect.getsource(controller))
    imported = [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert not [m for m in imported if m.startswith(("io", ".io", "..io")) or ".io." in m], imported
    calls = []

    def reader(path):
        calls.append(path)
        return load_controller_config(path)
    previous = controller_files.set_reader(reader)
    try:
        ctrl = Controller.from_file("scenario3", mode="rebuild")
    finally:
        controller_files.set_reader(previous)
    assert calls == ["scenario3"] and ctrl.settings.mode == "rebuild" and ctrl.problem.N == 10


# ---------------------------------------------------------------- copies and pickles
COPY_CHILD = """
import copy, json, pickle, sys
import numpy as np
from thrust_nmpc import Controller
from thrust_nmpc.model import step
out = {}
for solver, mode in json.loads(sys.argv[1]):
    ctrl = Controller.from_file("scenario3", solver=solver, mode=mode, on_failure="shift", delay_steps=1)
    x = np.array([0.0, 0.15, -0.1, 0.0, 0.0, 0.0])
    for _ in range(2):
        u = ctrl.make_step(x, 0.1)
        x = step(x, u, 0.1, ctrl.vehicle)
    a, b = copy.deepcopy(ctrl), pickle.loads(pickle.dumps(ctrl))
    for c in (a, b):
        assert c is not ctrl and c.solver is not ctrl.solver and c.solver.backend is not ctrl.solver.backend
        assert c._k == ctrl._k == 2 and c.last.k == 1 and c.backend_name == ctrl.backend_name
        assert all(np.array_equal(p, q) for p, q in zip(c.pending, ctrl.pending)) and len(c.pending) == 1
        np.testing.assert_array_equal(c._tail, ctrl._tail)
    ua, ub, u0 = a.make_step(x, 0.1), b.make_step(x, 0.1), ctrl.make_step(x, 0.1)
    out[f"{solver}/{mode}"] = [float(np.max(np.abs(ua - u0))), float(np.max(np.abs(ub - u0))), a.last.k, b.last.k]
print(json.dumps(out))
"""
PATHS = [("cyipopt", "persistent"), ("cyipopt", "rebuild"), ("casadi_ipopt", "persistent"),
         ("casadi_ipopt", "rebuild"), ("casadi_fatrop", "persistent"), ("casadi_sqp", "persistent"),
         ("casadi_sqp_rti", "persistent"), ("ripopt", "persistent")]


def test_copy_and_pickle_after_a_step_on_every_path():
    """copy.deepcopy and pickle of a Controller that has stepped (it used to raise on a ctypes
    pointer, then segfault at exit; pickle failed on a lambda): the copies rebuild their solver,
    keep the step counter, the queued outputs and the shift policy's plan, and their next output
    equals the original's (cold-started: to the solver's tolerance).  In a subprocess, every solve
    path in one: rc 0 (no segfault at exit)."""
    import json
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-c", COPY_CHILD, json.dumps(PATHS)], capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert set(out) == {f"{s}/{m}" for s, m in PATHS}
    for key, (da, db, ka, kb) in out.items():
        assert da < 1e-5 and db < 1e-5 and ka == kb == 2, (key, da, db)


def test_copy_of_a_local_law_and_of_a_flight_controller():
    import copy
    import pickle
    ctrl = Controller.from_file("scenario1", law="local")
    ctrl.make_step(X0)
    assert pickle.loads(pickle.dumps(ctrl)).solver is None and copy.deepcopy(ctrl).last.k == 0
    fl = Controller.from_file("experiment-u-nmpc", solver="casadi_ipopt")
    fl.make_step(np.r_[X0], 0.0)
    c = pickle.loads(pickle.dumps(fl))
    assert c.estimator is not fl.estimator
    np.testing.assert_array_equal(c.estimator.x, fl.estimator.x)          # the estimator's state is kept
    np.testing.assert_allclose(c.make_step(X0, 0.0), fl.make_step(X0, 0.0), atol=1e-5)


def test_terminal_value_is_defined_once():
    """F (9) of the plan's last state is the problem's (of the prediction model's deviation: for the
    inner-loop model from its offset-free target, not x_Nᵀ P x_N); the backends no longer compute
    one that the Controller replaced."""
    ctrl = Controller.from_file("experiment-nmpc-t", solver="casadi_ipopt")
    ctrl.make_step(X0, 0.3)
    L, pr = ctrl.last, ctrl.problem
    e = ctrl.model.deviation(L.x_plan[-1], 0.3)
    assert L.terminal_value == pytest.approx(float(e @ pr.P @ e)) == pytest.approx(pr.terminal_value(L.x_plan[-1], 0.3))
    assert L.terminal_value <= pr.delta * (1 + 1e-7) and L.x_plan[-1] @ pr.P @ L.x_plan[-1] > 10 * pr.delta
    res = ctrl.solver.solve(L.x_solved, 0.3)
    assert not hasattr(res, "terminal_value")
    assert np.isnan(Controller.from_file("scenario3").problem.terminal_value(np.zeros(6), 0.0))   # u-NMPC: no F
