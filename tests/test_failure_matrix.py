"""The solver-failure matrix: forced failures (iteration limit, NaN in the NLP's evaluation, solver
not installed, solver crashing with an exception) × every solve path (rebuild and persistent ×
cyipopt, casadi_ipopt, casadi_fatrop, ripopt) × every failure policy (raise, local, shift).  In each
cell the run stops or recovers as its policy says, the log says what happened, and no unconverged
input is ever applied: every output is u*(0) of a successful solve, u_loc (22) at a state in X_f, or
the next input of the last converged plan."""
import logging
import sys

import numpy as np
import pyomo.environ as pyo
import pytest

from thrust_nmpc.errors import SolveError
from thrust_nmpc.io import load_scenario
from thrust_nmpc.nmpc import Controller, ControllerSettings
from thrust_nmpc.nmpc.result import SUCCESS

PATHS = [(m, s) for m in ("rebuild", "persistent") for s in ("cyipopt", "casadi_ipopt", "casadi_fatrop", "ripopt")]
POLICIES = ["raise", "local", "shift"]
FAILURES = ["iteration_limit", "nan", "not_installed", "crash"]
Y_POISON = 0.12          # the NaN cells: NaN in the objective once the measured y is below this
CRASH_AT = 2             # the crash cells: the solver raises from this step on


@pytest.fixture(scope="module")
def s3():
    return load_scenario("3")[0]


# ---------------------------------------------------------------- injections
def _poison(monkeypatch):
    """Every backend's model gets 1e-30·sqrt(x(0)_y − 0.12) in its objective: NaN as soon as the
    measured y < 0.12 (from step 4 of Scenario 3's flight), for every evaluation of every solver."""
    import thrust_nmpc.nmpc.backends.casadi as cs
    import thrust_nmpc.nmpc.backends.pynumero as pn
    import thrust_nmpc.nmpc.backends.pyomo_persistent as pp
    import thrust_nmpc.nmpc.backends.rebuild as rb
    from thrust_nmpc.nmpc import pyomo_model
    orig = pyomo_model.build_model

    def build(problem, x0, psi=0.0, **kw):
        m = orig(problem, x0, psi, **kw)
        m.cost.set_value(m.cost.expr + 1e-30 * pyo.sqrt(m.x[0, 1] - Y_POISON))
        return m

    for mod in (rb, pn, cs, pp):
        monkeypatch.setattr(mod, "build_model", build)


def _not_installed(monkeypatch, mode, solver):
    """The solver's library is missing: SolverFactory does not have it; for the persistent cyipopt
    path, ``import cyipopt`` fails."""
    import thrust_nmpc.nmpc.solverfactory as sf
    real = sf.pyo.SolverFactory

    class Missing:
        def available(self, exception_flag=False):
            return False

    monkeypatch.setattr(sf.pyo, "SolverFactory", lambda name, **kw: Missing() if name == solver else real(name, **kw))
    if (mode, solver) == ("persistent", "cyipopt"):
        monkeypatch.setitem(sys.modules, "cyipopt", None)
        monkeypatch.delitem(sys.modules, "thrust_nmpc.nmpc.backends.pynumero", raising=False)


class _Crashing:
    """Delegates to the real solver object, but its call raises from the ``CRASH_AT``-th step on."""

    def __init__(self, real, method):
        self._real, self._method, self.calls = real, method, 0

    def __getattr__(self, name):
        if name == self._method:
            return self._call
        return getattr(self._real, name)

    def _call(self, *a, **k):
        self.calls += 1
        if self.calls > CRASH_AT:
            raise RuntimeError("injected solver crash")
        return getattr(self._real, self._method)(*a, **k)

    def __call__(self, *a, **k):               # a CasADi Function is called directly
        return self._call(*a, **k)


def _crash(ctrl):
    b = ctrl.solver.backend
    if hasattr(b, "compiled"):                 # CasADi, compiled once (its solver called through a buffer)
        b.compiled = _Crashing(b.compiled, "solve")
    elif hasattr(b, "prob"):                   # PyNumero + cyipopt
        b.prob = _Crashing(b.prob, "solve")
    else:                                      # SolverFactory (rebuild, pyomo-persistent)
        b.opt = _Crashing(b.opt, "solve")


def _options(solver, failure):
    if failure != "iteration_limit":
        return {}
    return {"fatrop.max_iter": 0} if solver == "casadi_fatrop" else {"max_iter": 0}


# ---------------------------------------------------------------- one flight and its checks
def _fly(ctrl, x0, steps):
    """A user's loop on the model (1): returns (StepInfos, the SolveError that stopped it or None)."""
    infos, x = [], np.array(x0, float)
    for _ in range(steps):
        try:
            u = ctrl.make_step(x, 0.0)
        except SolveError as exc:
            infos.append(ctrl.last)
            return infos, exc
        infos.append(ctrl.last)
        np.testing.assert_array_equal(u, ctrl.last.u)
        x = ctrl.model.step(x, u, 0.0)
    return infos, None


def _check(ctrl, infos, error, policy, fails_from):
    """The documented behaviour, step by step."""
    veh, E = ctrl.vehicle, ctrl.design.terminal_set
    plan, used = None, 0
    for info in infos:
        if info.k < fails_from:
            assert info.action == "mpc" and info.success and info.status in SUCCESS, info
        if info.action == "mpc":
            assert info.success and info.status in SUCCESS
            np.testing.assert_allclose(info.u, veh.saturate(info.u_solver), atol=0)
            plan, used = info.u_plan, 1
            continue
        assert not info.success and info.status not in SUCCESS and info.k >= fails_from
        if info.action == "local (solve failed)":
            assert policy == "local" and E.contains(info.x_solved)
            np.testing.assert_allclose(info.u, ctrl.model.local_input(info.x_solved, info.psi), atol=1e-12)
        elif info.action == "shift (solve failed)":
            assert policy == "shift" and plan is not None and used < len(plan)
            np.testing.assert_allclose(info.u, veh.saturate(plan[used]), atol=0)
            used += 1
        else:
            assert info.action == "stop (solve failed)" and np.isnan(info.u).all()
            assert info is infos[-1] and error is not None and f"solve failed at step {info.k}: {info.status}" in str(error)
            if policy == "local":
                assert not E.contains(info.x_solved) and "the 'local' policy cannot act" in str(error)
            if policy == "shift":
                assert "the 'shift' policy cannot act" in str(error)
            continue
        assert veh.contains_input(info.u, tol=0.0)
    if error is None:
        assert infos[-1].action != "stop (solve failed)"


@pytest.mark.parametrize("policy", POLICIES)
@pytest.mark.parametrize("failure", FAILURES)
@pytest.mark.parametrize("mode,solver", PATHS)
def test_failure_matrix(s3, monkeypatch, caplog, mode, solver, failure, policy):
    settings = ControllerSettings(mode=mode, solver=solver, on_failure=policy, restarts=0,
                                  solver_options=_options(solver, failure))
    if failure == "not_installed":
        _not_installed(monkeypatch, mode, solver)
        with pytest.raises(SolveError, match=f"solver '{solver}'.* not available"):
            Controller(s3.design, settings)
        return
    if failure == "nan":
        _poison(monkeypatch)
    caplog.set_level(logging.WARNING, logger="thrust_nmpc")
    ctrl = Controller(s3.design, settings)
    if failure == "crash":
        _crash(ctrl)
    steps = {"iteration_limit": 3, "nan": 6, "crash": 4}[failure]
    infos, error = _fly(ctrl, s3.x0, steps)
    fails_from = {"iteration_limit": 0, "nan": 4, "crash": CRASH_AT}[failure]
    assert len(infos) > fails_from and not infos[fails_from].success       # the failure happened where forced
    _check(ctrl, infos, error, policy, fails_from)
    status = infos[fails_from].status
    expected = {"iteration_limit": {"max_iterations"}, "crash": {"crashed", "error"},
                "nan": {"numerical_error", "crashed", "error", "restoration_failed"}}[failure]
    assert status in expected, (status, infos[fails_from].message)
    if failure == "crash":
        assert "injected solver crash" in infos[fails_from].message
    # the log says what happened at the first failure, and what the policy did
    first = [r.getMessage() for r in caplog.records if f"solve failed at step {fails_from}" in r.getMessage()]
    assert first, [r.getMessage() for r in caplog.records]
    action = infos[fails_from].action
    assert {"local (solve failed)": "applying the local controller", "shift (solve failed)": "applying the next input",
            "stop (solve failed)": "solve failed"}[action] in first[0]
