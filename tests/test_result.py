"""One success rule on every solve path (``thrust_nmpc/nmpc/result.py``)."""
import numpy as np

from thrust_nmpc.io import load_scenario
from thrust_nmpc.simulation import RunOptions, run_closed_loop


def test_acceptable_counts_the_same_on_every_path():
    """Forced to end at IPOPT's acceptable level (tol unreachable, acceptable after one iteration):
    a success on the rebuild and both persistent IPOPT paths alike, the same closed loop."""
    from thrust_nmpc.nmpc.backends.ipopt import ipopt_status, status_from_name
    from thrust_nmpc.nmpc.result import SUCCESS
    s3 = load_scenario("3")[0]
    assert ipopt_status(1) == status_from_name("Solved_To_Acceptable_Level") == "acceptable" and "acceptable" in SUCCESS
    opts = {"tol": 1e-30, "acceptable_iter": 1}
    runs = {}
    for mode, solver in [("rebuild", "cyipopt"), ("persistent", "cyipopt"), ("persistent", "casadi_ipopt")]:
        r = run_closed_loop(s3.with_settings(mode=mode, solver=solver, solver_options=opts), options=RunOptions(steps=3))
        assert r.completed and (r.log["status"].iloc[:-1] == "acceptable").all(), (mode, solver, r.log["status"])
        runs[(mode, solver)] = r.states
    ref = runs[("rebuild", "cyipopt")]
    for X in runs.values():
        np.testing.assert_allclose(X, ref, atol=1e-5)
