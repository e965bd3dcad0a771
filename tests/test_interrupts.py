"""Ctrl-C that is never lost (``thrust_nmpc/simulation/interrupts.py``): inside a CasADi solve (which
catches it), in a ``__del__`` (where Python drops it), in rebuild mode's Pyomo model building; one
Ctrl-C raises once."""
import os
import signal
import subprocess
import sys
import threading

import pytest
from clitools import sigint_default, sigint_is_not_ignored  # noqa: F401

from thrust_nmpc.io import load_scenario
from thrust_nmpc.nmpc import NMPCProblem, NMPCSolver
from thrust_nmpc.simulation import RunOptions, run_closed_loop


@pytest.fixture(autouse=True)
def _sees_ctrl_c(sigint_is_not_ignored):  # noqa: F811
    pass


def _sigint_during(call, delay: float):
    """Run ``call`` with a SIGINT sent to this process after ``delay`` s if it is still running
    (never after it returned: a stray Ctrl-C would stop the test session)."""
    running = threading.Event()
    running.set()
    lock = threading.Lock()

    def fire():
        with lock:
            if running.is_set():
                os.kill(os.getpid(), signal.SIGINT)

    timer = threading.Timer(delay, fire)
    timer.start()
    try:
        return call()
    finally:
        with lock:
            running.clear()
        timer.cancel()


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
@pytest.mark.parametrize("solver", ["casadi_ipopt", "casadi_fatrop"])
def test_sigint_inside_a_casadi_solve_is_not_lost(capfd, solver):
    """CasADi catches Ctrl-C inside its solvers (IPOPT ends as NonIpopt_Exception_Thrown, fatrop goes
    on iterating): here it is a KeyboardInterrupt, not a failed step.  A long solve: Scenario 2's
    N = 153 from y = 5 m (fatrop runs to its iteration limit, about 2 s, before it returns)."""
    sc = load_scenario("2")[0]
    opt = {"fatrop.max_iter": 400} if "fatrop" in solver else {"max_iter": 5000}
    s = NMPCSolver(NMPCProblem(sc.design), solver, opt, mode="persistent", restarts=0)
    with pytest.raises(KeyboardInterrupt):
        _sigint_during(lambda: s.solve([0, 5, 0, 0, 0, 0], 0.0), 0.2)
    assert "Traceback" not in "".join(capfd.readouterr())


LOST_IN_DEL = """
import signal
from thrust_nmpc.simulation import interrupts

class LosesCtrlC:
    def __del__(self):
        interrupts._handler(signal.SIGINT, None)      # what SIGINT does when it lands here

with interrupts.watching():
    obj = LosesCtrlC()
    del obj
    print("recorded" if interrupts.requested() else "lost")
    try:
        interrupts.check()
    except KeyboardInterrupt:
        print("raised at the safe point")
"""


def test_a_ctrl_c_lost_in_a_del_is_raised_later_without_a_traceback():
    """Python cannot raise from ``__del__`` and prints "Exception ignored in ..." with a traceback;
    under the CLI's interrupt watch the lost Ctrl-C prints nothing and is raised at the next safe
    point (``check``).  In a subprocess: pytest's own unraisable hook is not there."""
    r = subprocess.run([sys.executable, "-c", LOST_IN_DEL], capture_output=True, text=True, timeout=60,
                       preexec_fn=sigint_default)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split("\n")[:2] == ["recorded", "raised at the safe point"]
    assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr, r.stderr


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")   # the drop this test is about
def test_sigint_in_rebuild_mode_is_not_lost(capfd):
    """Rebuild mode builds a Pyomo model every step: a SIGINT that lands in one of its weakref
    callbacks is dropped by Python ("Exception ignored"), and Pyomo's cyipopt interface logs a
    traceback for one inside the solve.  Under the CLI's interrupt watch the closed loop stops at the
    next step with the partial result, and no traceback is printed."""
    from thrust_nmpc.errors import RunInterrupted
    from thrust_nmpc.simulation import interrupts
    sc = load_scenario("2")[0].with_settings(mode="rebuild")
    with interrupts.watching():
        with pytest.raises(RunInterrupted) as info:
            _sigint_during(lambda: run_closed_loop(sc, options=RunOptions(steps=30)), 0.5)
        assert not interrupts.requested()                          # handled once
    part = info.value.partial.log
    assert len(part) < 31 and part["status"].iloc[-1] == "interrupted"
    assert part[["x", "y", "z", "vx", "vy", "vz"]].iloc[-1].notna().all()      # the state it stopped at
    assert "Traceback" not in "".join(capfd.readouterr())
