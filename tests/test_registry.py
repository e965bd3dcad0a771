"""The solver registry (thrust_nmpc/nmpc/registry.py): every backend one self-describing entry,
check_solver for a (solver, mode) pair, options checked (integers range-checked) before a run, one
default mode, and a new backend added the documented way (docs/examples/slsqp_backend.py)."""
import importlib.util
import sys

import numpy as np
import pytest

from thrust_nmpc.errors import ParameterError, SolveError
from thrust_nmpc.io import load_scenario
from thrust_nmpc.nmpc import Controller, ControllerSettings, NMPCProblem, NMPCSolver
from thrust_nmpc.nmpc.registry import (MODES, SOLVERFACTORY, SolverBackend, backend_entry, check_solver, describe,
                                       check_solver_options, register_backend, registered_backends)
from thrust_nmpc.nmpc.result import STATUSES

BUILT_IN = ("cyipopt", "ipopt", "ripopt", "casadi_ipopt", "casadi_fatrop", "casadi_sqp", "casadi_sqp_rti")


@pytest.fixture(scope="module")
def s1():
    return load_scenario("1")[0]


def test_every_built_in_backend_describes_itself():
    """Modes and their factories, install hint, options check, defaults and status map: all in
    the entry, and all usable (the factories import, the defaults are dicts, the statuses are
    normalised ones)."""
    reg = registered_backends()
    assert set(BUILT_IN) <= set(reg)
    samples = {"cyipopt": (0, 1, -1, 2, 99), "casadi_ipopt": ("Solve_Succeeded", "Maximum_Iterations_Exceeded"),
               "casadi_fatrop": (0, 1, "9", 42), "casadi_sqp": (0, 1, 3, "Solve_Succeeded", "Infeasible_Problem_Detected"),
               "casadi_sqp_rti": (0, 2)}
    for name in BUILT_IN:
        e = reg[name]
        assert e.name == name and e.summary and e.install_hint and set(e.modes) <= set(MODES) and e.modes
        for mode in e.modes:
            assert callable(e.factory(mode))
            assert isinstance(e.default_options(mode), dict)
        for code in samples.get(name, ()):
            assert e.status(code) in STATUSES
    assert reg["cyipopt"].status(1) == "acceptable" and reg["cyipopt"].status(-1) == "max_iterations"
    assert reg["casadi_fatrop"].status(3) == "error"           # fatrop's own acceptable point is no success
    assert reg["casadi_sqp"].status(1) == "max_iterations" and reg["casadi_sqp"].status(4) == "infeasible"
    assert reg["casadi_sqp_rti"].modes == ("persistent",)
    assert reg["cyipopt"].default_options("persistent")["warm_start_init_point"] == "yes"
    assert "warm_start_init_point" not in reg["cyipopt"].default_options("rebuild")
    assert reg["casadi_fatrop"].default_options("persistent")["fatrop.tol"] == 1e-9
    assert reg["casadi_sqp"].default_options("persistent")["hpipm.mode"] == "robust"
    # any other SolverFactory name: the generic entry, under that name
    glpk = backend_entry("glpk")
    assert glpk.name == "glpk" and glpk.paths == SOLVERFACTORY.paths
    text = describe()
    assert all(f"{n} " in text for n in BUILT_IN) and "casadi_sqp_rti   persistent " in text


def test_one_modes_and_one_default_mode():
    """MODES is defined once; the settings' default mode (persistent) is every path's default."""
    from thrust_nmpc.nmpc import settings
    from thrust_nmpc.nmpc.backends import hpipm
    assert settings.MODES is MODES and ControllerSettings().mode == "persistent"
    assert not hasattr(hpipm, "MODES") and not hasattr(hpipm, "STATUS")      # HPIPM's are IPM_MODES, RETURN_STATUS
    s = NMPCSolver(NMPCProblem(load_scenario("3")[0].design))
    assert s.mode == "persistent" and s.solver_name == "cyipopt" and s.name == "pynumero-cyipopt"


def test_check_solver():
    with pytest.raises(ParameterError, match=r"solver='nosuch' is not a known solver: the registered backends are "
                                             r"casadi_fatrop, casadi_ipopt, casadi_sqp, casadi_sqp_rti, cyipopt"):
        check_solver("nosuch", "persistent")
    with pytest.raises(ParameterError, match=r"mode='fast' is not one of \('persistent', 'rebuild'\)"):
        check_solver("cyipopt", "fast")
    with pytest.raises(ParameterError) as e:
        check_solver("casadi_sqp_rti", "rebuild")
    assert 'mode = "persistent" (--mode persistent)' in str(e.value) and "install" not in str(e.value)
    with pytest.raises(SolveError, match=r"solver 'ipopt' is not available .*no ipopt executable on PyPI"):
        check_solver("ipopt", "rebuild")                    # known, not installed here: its install hint
    for name in ("cyipopt", "casadi_ipopt", "casadi_fatrop", "casadi_sqp", "ripopt"):
        for mode in MODES:
            assert check_solver(name, mode) is None
    check_solver("casadi_sqp_rti", "persistent")
    with pytest.raises(ParameterError, match="solver=3 must be a non-empty string"):
        check_solver(3, "persistent")


def test_unavailable_library_says_how_to_get_it(monkeypatch):
    reg = registered_backends()
    missing = SolverBackend(name="casadi_sqp", summary="x", paths=reg["casadi_sqp"].paths, requires=("no_such_module_x",),
                            install_hint=reg["casadi_sqp"].install_hint)
    monkeypatch.setitem(sys.modules["thrust_nmpc.nmpc.registry"]._REGISTRY, "casadi_sqp", missing)
    with pytest.raises(SolveError, match=r"solver 'casadi_sqp' is not available \(no_such_module_x cannot be "
                                         r"imported\): install the casadi extra"):
        check_solver("casadi_sqp", "persistent")


@pytest.mark.parametrize("solver,options,words", [
    ("cyipopt", {"max_iter": 99999999999999}, r"solver option max_iter=99999999999999 must be an integer >= -2147483648"),
    ("casadi_ipopt", {"max_iter": 2**40}, r"solver option max_iter=1099511627776 must be an integer"),
    ("casadi_fatrop", {"fatrop.max_iter": 2**40}, r"solver option fatrop.max_iter=1099511627776 must be an integer"),
    ("casadi_sqp", {"hpipm.iter_max": 2**31}, r"solver option hpipm.iter_max=2147483648 must be an integer"),
    ("casadi_sqp", {"sqp.max_iter": 2**70}, r"solver option sqp.max_iter=1180591620717411303424 must be an integer"),
    ("casadi_sqp_rti", {"direct.hot_iter_max": 2**33}, r"direct.hot_iter_max=8589934592 must be an integer"),
    ("casadi_sqp", {"sqp.nosuch": 1}, r"solver option sqp.nosuch=1 is rejected by CasADi's sqpmethod"),
    ("casadi_sqp", {"hpipm.mode": "fastest"}, r"hpipm.mode='fastest' is not one of"),
])
def test_integer_options_are_range_checked(solver, options, words):
    """Integers beyond what the solver stores (IPOPT's, fatrop's and HPIPM's C ints, sqpmethod's int64)
    are a ParameterError naming the option — not an OverflowError, not a silent wrap-around."""
    with pytest.raises(ParameterError, match=words):
        check_solver_options(solver, options)
    assert check_solver_options("cyipopt", {"tol": 10**20}) == {"tol": 1e20}       # a Number option given a big int
    assert check_solver_options("cyipopt", {"max_iter": 3000.0}) == {"max_iter": 3000}


def test_register_backend_api():
    with pytest.raises(ParameterError, match="already registered for solver='cyipopt'"):
        register_backend(SolverBackend(name="cyipopt", summary="x", paths={"persistent": object}))
    with pytest.raises(ParameterError, match=r"paths=\{'realtime': .*\} must map some of \('persistent', 'rebuild'\)"):
        SolverBackend(name="x", summary="x", paths={"realtime": object})
    with pytest.raises(ParameterError, match="register_backend takes a SolverBackend"):
        register_backend(("persistent", "x", object))


def _load_example(root):
    spec = importlib.util.spec_from_file_location("slsqp_backend", root / "docs" / "examples" / "slsqp_backend.py")
    if "slsqp_backend" not in sys.modules:
        mod = importlib.util.module_from_spec(spec)
        sys.modules["slsqp_backend"] = mod
        spec.loader.exec_module(mod)
    return sys.modules["slsqp_backend"]


def test_a_new_backend_the_documented_way(root, s1):
    """docs/solvers.md's worked example: one module (SciPy's SLSQP by single shooting) and one
    register_backend line; a Controller runs on it, its options are checked, its statuses are
    normalised, and its closed loop on Scenario 1 (NMPC-t) follows IPOPT's to SLSQP's accuracy
    (finite-difference gradients) with the terminal constraint held."""
    mod = _load_example(root)
    entry = registered_backends()["slsqp"]
    assert entry is mod.ENTRY and entry.modes == ("persistent",) and entry.status(9) == "max_iterations"
    check_solver("slsqp", "persistent")
    with pytest.raises(ParameterError, match=r"runs in persistent mode only: use mode = \"persistent\""):
        check_solver("slsqp", "rebuild")
    with pytest.raises(ParameterError, match="'eps' is not an SLSQP option"):
        Controller(s1.design, ControllerSettings(solver="slsqp", solver_options={"eps": 1e-3}))
    a = Controller(s1.design, ControllerSettings(solver="slsqp"))
    b = Controller(s1.design, ControllerSettings(solver="cyipopt"))
    assert a.backend_name == "scipy-slsqp"
    xa, xb = s1.x0.copy(), s1.x0.copy()
    for _ in range(4):
        ua, ub = a.make_step(xa), b.make_step(xb)
        assert a.last.success and a.last.status == "optimal" and a.last.terminal_value <= s1.design.delta * (1 + 1e-6)
        assert s1.design.spec.vehicle.contains_input(ua, tol=0.0)
        xa, xb = a.model.step(xa, ua, 0.0), b.model.step(xb, ub, 0.0)
        assert a.last.value == pytest.approx(b.last.value, rel=1e-3)
    assert np.max(np.abs(xa - xb)) < 5e-3 and np.linalg.norm(xa[:3]) < 0.5 * np.linalg.norm(s1.x0[:3])
