"""Every solve path gives the same closed loop: each (mode, solver) pair of the registry — rebuild
through SolverFactory, persistent PyNumero/cyipopt, the compiled CasADi backend (IPOPT, fatrop),
the SQP with HPIPM (casadi_sqp) and another NL solver (ripopt); the registry itself: test_registry.py."""
import numpy as np
import pyomo.environ as pyo
import pytest

from thrust_nmpc.errors import ParameterError
from thrust_nmpc.io import load_scenario, scenario_path
from thrust_nmpc.nmpc import Controller, ControllerSettings, NMPCProblem, SolveResult, build_model, plan, set_measurement
from thrust_nmpc.nmpc.backends.casadi_plugins import CasadiSolver
from thrust_nmpc.nmpc.registry import SolverBackend, register_backend
from thrust_nmpc.simulation import RunOptions, run_closed_loop

SOLVERS = ["cyipopt", "casadi_ipopt", "casadi_fatrop", "casadi_sqp", "ripopt"]


@pytest.fixture(scope="module")
def scen():
    return {k: load_scenario(scenario_path(k))[0] for k in ["1", "2", "3"]}


@pytest.fixture(scope="module")
def reference(scen):
    return {k: run_closed_loop(scen[k].with_settings(mode="rebuild"), options=RunOptions(steps=25)) for k in ["1", "3"]}


@pytest.mark.parametrize("key", ["1", "3"])
@pytest.mark.parametrize("mode", ["rebuild", "persistent"])
@pytest.mark.parametrize("solver", SOLVERS)
def test_every_mode_and_solver_gives_the_same_closed_loop(scen, reference, key, mode, solver):
    if (mode, solver, key) == ("rebuild", "cyipopt", "3"):
        pytest.skip("this is the reference")
    steps = 25 if mode == "persistent" else 8          # rebuild recompiles every step: fewer steps
    r = run_closed_loop(scen[key].with_settings(mode=mode, solver=solver), options=RunOptions(steps=steps))
    assert r.completed, r.stopped
    assert (r.log["status"].iloc[:-1] == "optimal").all()
    np.testing.assert_allclose(r.states, reference[key].states[:steps + 1], atol=1e-6)
    assert np.linalg.norm(r.states[-1, :3] - r.states[0, :3]) > 0.02     # the vehicle moved
    assert scen[key].design.spec.vehicle.contains_input(r.inputs, tol=0.0).all()
    assert (r.log["u_projection"] <= 1e-7).all()           # fatrop relaxes bounds by ~1e-8


def test_persistent_long_horizon(scen):
    """Scenario 2 (N = 153): PyNumero persistent path and fatrop agree with each other."""
    a = run_closed_loop(scen["2"], options=RunOptions(steps=12))
    b = run_closed_loop(scen["2"].with_settings(solver="casadi_fatrop"), options=RunOptions(steps=12))
    np.testing.assert_allclose(a.states, b.states, atol=1e-6)
    assert (a.log["iterations"].iloc[2:-1] <= 3).all()      # warm starts: a few iterations


def test_casadi_backend_through_solverfactory(scen):
    """Plain SolverFactory use: results loaded into the model (also by load_from), termination checked,
    the same plan as SolverFactory('cyipopt')."""
    sc = scen["3"]
    m = build_model(NMPCProblem(sc.design), sc.x0, 0.0)
    opt = pyo.SolverFactory("casadi_ipopt")
    assert opt.available()
    res = opt.solve(m)
    assert res.solver.termination_condition == pyo.TerminationCondition.optimal
    X, U = plan(m)
    np.testing.assert_allclose(X[0], sc.x0, atol=1e-12)
    ref_model = build_model(NMPCProblem(sc.design), sc.x0, 0.0)
    ref = pyo.SolverFactory("cyipopt", options={"tol": 1e-9, "print_level": 0}).solve(ref_model)
    assert ref.solver.termination_condition == pyo.TerminationCondition.optimal
    Xr, Ur = plan(ref_model)
    np.testing.assert_allclose(U, Ur, atol=1e-6)
    np.testing.assert_allclose(X, Xr, atol=1e-6)
    set_measurement(m, 0.5 * sc.x0, 0.2)          # new parameters, same compiled NLP
    m2 = build_model(NMPCProblem(sc.design), 0.5 * sc.x0, 0.2)
    res2 = opt.solve(m2, load_solutions=False)    # the results carry the solution: load_from works
    assert res2.solver.termination_condition == pyo.TerminationCondition.optimal
    m2.solutions.load_from(res2)
    np.testing.assert_allclose(plan(m2)[0][0], 0.5 * sc.x0, atol=1e-12)
    assert opt.solve(m).solver.termination_condition == pyo.TerminationCondition.optimal
    np.testing.assert_allclose(plan(m)[0][0], 0.5 * sc.x0, atol=1e-12)
    np.testing.assert_allclose(plan(m)[1], plan(m2)[1], atol=1e-7)


def test_casadi_plugin_cache_is_bounded(scen):
    """A new model every solve (rebuild mode) does not grow the plugin's cache."""
    opt = pyo.SolverFactory("casadi_ipopt")
    for k in range(5):
        opt.solve(build_model(NMPCProblem(scen["3"].design), scen["3"].x0 * (1 + 0.1 * k), 0.0))
    assert len(opt._cache) == CasadiSolver.CACHE_SIZE


@pytest.mark.parametrize("solver", ["cyipopt", "casadi_ipopt", "casadi_fatrop", "casadi_sqp"])
def test_yaw_is_honoured_on_every_path(scen, solver):
    """ψ ≠ 0 enters every path as a measurement: the plan equals the rebuild path's."""
    sc = scen["3"]
    fast = Controller(sc.design, ControllerSettings(solver=solver))
    ref = Controller(sc.design, ControllerSettings(mode="rebuild"))
    for psi in (0.0, 0.7, -2.5, np.pi):
        a, b = fast.make_step(sc.x0, psi), ref.make_step(sc.x0, psi)
        np.testing.assert_allclose(a, b, atol=1e-6)
        np.testing.assert_allclose(fast.last.u_plan, ref.last.u_plan, atol=1e-6)
        fast.reset()
        ref.reset()
    # the yaw rotates the roll/pitch split (22): at ψ = π/2 the y-error is corrected by pitch, not roll
    u0 = ref.make_step(sc.x0, 0.0)
    u90 = ref.make_step(sc.x0, np.pi / 2)
    assert abs(u0[1]) > 0.05 and abs(u0[2]) < 1e-6 and abs(u90[2]) > 0.05 and abs(u90[1]) < 1e-6


class _OutsideU:
    """A deterministic backend whose converged first input lies outside U by ``gap``."""

    name = "stub"
    setup_s = 0.0
    gap = 0.0

    def __init__(self, problem, solver, options):
        self.problem = problem

    def reset(self):
        pass

    def solve(self, x, psi, guess=None):
        N = self.problem.N
        u = np.tile(self.problem.design.spec.vehicle.u_e, (N, 1))
        u[0, 1] = self.problem.design.spec.vehicle.eps_c + type(self).gap
        return SolveResult(True, "optimal", 1, u, np.zeros((N + 1, 6)), value=0.0)


@pytest.mark.parametrize("gap,tolerance,expect", [(5e-8, 1e-7, "projected"), (5e-8, 0.0, "failed"),
                                                  (2e-7, 1e-7, "failed"), (0.0, 0.0, "exact")])
def test_input_tolerance(scen, gap, tolerance, expect):
    """A converged input outside U by at most input_tolerance is projected onto U (and the distance
    logged); farther out, the solve counts as failed and nothing is returned."""
    from thrust_nmpc.errors import SolveError
    _OutsideU.gap = gap
    register_backend(SolverBackend(name="stub_outside_U", summary="a converged input outside U",
                                   paths={"persistent": _OutsideU}), replace=True)
    ctrl = Controller(scen["3"].design, ControllerSettings(solver="stub_outside_U", input_tolerance=tolerance))
    eps = scen["3"].design.spec.vehicle.eps_c
    if expect == "failed":
        with pytest.raises(SolveError, match="outside U by"):
            ctrl.make_step(scen["3"].x0)
        assert ctrl.last.action == "stop (solve failed)" and ctrl.last.status == "input_outside_U"
        assert np.isnan(ctrl.last.u).all()
    else:
        u = ctrl.make_step(scen["3"].x0)
        assert u[1] == pytest.approx(eps, abs=0) and ctrl.last.u_projection == pytest.approx(gap, abs=1e-15)
        assert ctrl.last.u_solver[1] == pytest.approx(eps + gap, abs=1e-15)


def test_casadi_ipopt_build_via_preload(scen, tmp_path):
    """THRUST_NMPC_IPOPT=casadi re-executes with CasADi's libipopt preloaded: same closed loop."""
    import json
    import os
    import subprocess
    import sys
    code = (
        "import json, os\n"
        "from thrust_nmpc.nmpc.ipopt_library import ensure_ipopt_library, casadi_ipopt_library\n"
        "ensure_ipopt_library()\n"
        "from thrust_nmpc.io import load_scenario, scenario_path\n"
        "from thrust_nmpc.simulation import run_closed_loop, RunOptions\n"
        "sc, _ = load_scenario(scenario_path('3'))\n"
        "r = run_closed_loop(sc, options=RunOptions(steps=10))\n"
        "print(json.dumps({'preload': os.environ.get('LD_PRELOAD', ''), 'lib': casadi_ipopt_library(),"
        " 'states': r.states.tolist()}))\n"
    )
    script = tmp_path / "preload_child.py"
    script.write_text(code)
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         env={**os.environ, "THRUST_NMPC_IPOPT": "casadi"}, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["lib"] and res["lib"] in res["preload"]
    ref = run_closed_loop(scen["3"], options=RunOptions(steps=10))
    np.testing.assert_allclose(np.array(res["states"]), ref.states, atol=1e-6)


def test_bad_ipopt_choice(monkeypatch):
    from thrust_nmpc.nmpc.ipopt_library import ensure_ipopt_library
    monkeypatch.setenv("THRUST_NMPC_IPOPT", "fastest")
    with pytest.raises(ParameterError, match="THRUST_NMPC_IPOPT='fastest' must be one of"):
        ensure_ipopt_library()
