"""Solver options checked for the solver that receives them (``thrust_nmpc/nmpc/backends/options.py``),
and a bounded cache of compiled solvers in rebuild mode (``backends/casadi.py``)."""
import pytest

from thrust_nmpc.errors import ParameterError
from thrust_nmpc.io import load_scenario
from thrust_nmpc.nmpc import Controller, ControllerSettings


def test_an_option_for_another_solver_and_mistyped_options_are_refused():
    from thrust_nmpc.nmpc.backends.options import validated_options
    assert validated_options("cyipopt", {"tol": 1, "max_iter": 1e3}) == {"tol": 1.0, "max_iter": 1000}
    with pytest.raises(ParameterError, match="'fatrop.tol' is a fatrop option"):
        validated_options("cyipopt", {"fatrop.tol": 1e-9})
    with pytest.raises(ParameterError, match="'tol' is not a fatrop option"):
        validated_options("casadi_fatrop", {"tol": 1e-9})
    with pytest.raises(ParameterError, match="fatrop.max_iter=2.5 must be an integer"):
        validated_options("casadi_fatrop", {"fatrop.max_iter": 2.5})
    with pytest.raises(ParameterError, match=r"tol=-1 is rejected by IPOPT: .*not a valid setting"):
        validated_options("casadi_ipopt", {"tol": -1})


def test_rebuild_mode_keeps_a_bounded_cache_of_compiled_casadi_solvers():
    from thrust_nmpc.nmpc.backends.casadi_plugins import CasadiSolver
    s3 = load_scenario("3")[0]
    ctrl = Controller(s3.design, ControllerSettings(mode="rebuild", solver="casadi_ipopt"))
    x = s3.x0
    for _ in range(4):
        u = ctrl.make_step(x, 0.0)
        x = ctrl.model.step(x, u, 0.0)
    assert len(ctrl.solver.backend.opt._cache) <= CasadiSolver.CACHE_SIZE
