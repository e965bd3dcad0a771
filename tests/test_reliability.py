"""Issue 11, items 1-17: each reproduced as the issue describes it (the CLI in-process, or a
subprocess where a real signal is needed), asserting the fixed behaviour: exit code, a message
naming the parameter and the condition, no traceback, the files."""
import json
import os
import signal
import subprocess
import sys
import threading

import numpy as np
import pandas as pd
import pytest

from thrust_nmpc.cli import main
from thrust_nmpc.cli.run import main as scenarios_main
from thrust_nmpc.errors import ParameterError
from thrust_nmpc.io import load_scenario
from thrust_nmpc.nmpc import Controller, ControllerSettings, NMPCProblem, NMPCSolver
from thrust_nmpc.simulation import RunOptions, run_closed_loop

STATE = ["x", "y", "z", "vx", "vy", "vz"]


def cli(capsys, *argv, entry=main):
    """(exit code, stdout, stderr) of a command run in-process; argparse's exits included.  No
    command may print a traceback."""
    try:
        rc = entry([str(a) for a in argv])
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err, err[-3000:]
    return rc, out, err


@pytest.fixture(autouse=True)
def no_figures(monkeypatch):
    """Figures 3-9 (tested in test_scenarios_cli and test_experiment) are most of a short run's time."""
    import thrust_nmpc.cli.run as run
    import thrust_nmpc.reports.figures as figures
    monkeypatch.setattr(run, "_figures", lambda *a, **k: None)
    for name in ("fig4_positions", "fig5_inputs", "fig6_compute"):
        monkeypatch.setattr(figures, name, lambda *a, **k: None)


@pytest.fixture(autouse=True)
def sigint_is_not_ignored():
    """A suite started in the background of a non-interactive shell (``make test &``, ``nohup``)
    inherits SIGINT ignored, so Python installs no KeyboardInterrupt handler: the Ctrl-C tests
    restore Python's own handler for their duration (and their subprocesses reset it, below)."""
    prev = signal.getsignal(signal.SIGINT)
    if prev == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    if prev == signal.SIG_IGN:
        signal.signal(signal.SIGINT, prev)


def _sigint_default() -> None:
    """preexec_fn of a subprocess that must see Ctrl-C: SIGINT back to its default disposition."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def scenario_file(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def s3():
    return load_scenario("3")[0]


# ---------------------------------------------------------------- 1. rebuild mode with the CasADi plugins
def test_1_casadi_plugins_in_rebuild_mode_move_the_vehicle(tmp_path, capsys):
    """``scenarios 3 --solver casadi_ipopt --steps 3`` (here 2): the solution is loaded (the vehicle moves),
    the same closed loop as cyipopt."""
    ref = None
    for solver in ["cyipopt", "casadi_ipopt", "casadi_fatrop"]:
        out = tmp_path / solver
        rc, _, err = cli(capsys, "3", "--solver", solver, "--steps", 2, "--out", out, "--quiet", entry=scenarios_main)
        assert rc == 0, err
        log = pd.read_csv(out / "scenario3.csv")
        assert (log["status"].iloc[:-1] == "optimal").all()
        X = log[STATE].to_numpy()
        assert np.linalg.norm(X[-1] - X[0]) > 0.01                      # it moved
        assert not np.allclose(log[["phi"]].iloc[:-1], 0.0)              # not the hover input
        if ref is None:
            ref = X
        np.testing.assert_allclose(X, ref, atol=1e-6)


# ---------------------------------------------------------------- 2. safe default output, stale files said
def test_2_default_output_is_out_and_stale_files_are_listed(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "results").mkdir()
    rc, _, err = cli(capsys, "4", "--steps", 2, "--quiet", entry=scenarios_main)
    assert rc == 0
    assert not any((tmp_path / "results").iterdir())                  # nothing next to committed results
    first = tmp_path / "out" / "scenarios"
    assert {"scenario4.csv", "table_v.csv", "table_v.md", "thrust_nmpc-manifest.json"} <= {p.name for p in first.iterdir()}
    assert "stale" not in err
    rc, _, err = cli(capsys, "run", "3", "--steps", 2, "--quiet", "--mode", "persistent")
    assert rc == 0
    assert "this run did not write" in err and "scenario4.csv" in err       # the earlier run's CSV is named
    man = json.loads((first / "thrust_nmpc-manifest.json").read_text())
    assert man["stale_after_last_run"] == ["scenario4.csv"]
    assert man["files"]["scenario3.csv"]["status"] == "complete" and man["files"]["scenario4.csv"]["command"] == "run 4"
    assert pd.read_csv(first / "table_v.csv")["scenario"].tolist() == ["Scenario 3"]
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    assert "/out/" in open(os.path.join(root, ".gitignore")).read().split()


# ---------------------------------------------------------------- 3. Ctrl-C stops the command, keeps what was computed
def _interrupt_at(monkeypatch, n_call):
    """make_step raises KeyboardInterrupt at its n-th call (counted over the whole command)."""
    from thrust_nmpc.nmpc import controller as ctl
    calls = {"n": 0, "names": []}
    orig = ctl.Controller.make_step

    def make_step(self, x, psi=0.0):
        calls["n"] += 1
        if calls["n"] == n_call:
            raise KeyboardInterrupt
        return orig(self, x, psi)

    monkeypatch.setattr(ctl.Controller, "make_step", make_step)
    return calls


def test_3_ctrl_c_stops_the_whole_command_in_process(tmp_path, capsys, monkeypatch):
    """``run 4 1 3``: Scenario 4 finishes (5 steps), Ctrl-C at Scenario 1's step k = 2; Scenario 1's
    variant and Scenario 3 never start; exit 130; the partial CSV is marked; the table holds the
    finished run."""
    calls = _interrupt_at(monkeypatch, 5 + 3)
    rc, _, err = cli(capsys, "run", "4", "1", "3", "--steps", 5, "--out", tmp_path, "--mode", "persistent", "--quiet")
    assert rc == 130 and "interrupted" in err and "1 finished run(s)" in err
    assert calls["n"] == 8                                           # nothing ran after the interrupt
    assert "running Scenario 3" not in err and "printed P" not in err
    part = pd.read_csv(tmp_path / "scenario1.csv")
    assert part["k"].tolist() == [0, 1, 2] and part["status"].iloc[-1] == "interrupted"       # k = 2 interrupted
    assert pd.read_csv(tmp_path / "table_v.csv")["scenario"].tolist() == ["Scenario 4"]
    assert not (tmp_path / "scenario3.csv").exists()
    man = json.loads((tmp_path / "thrust_nmpc-manifest.json").read_text())
    assert man["runs"][-1]["status"] == "interrupted"


@pytest.fixture()
def threads_campaign(monkeypatch):
    """The sweep's campaigns on an in-process Dask client (threads): spies and injected Ctrl-C in
    this process reach the tasks.  Returns the campaigns the command ran."""
    from distributed import Client

    from thrust_nmpc.campaigns import engine
    real = engine.run_campaign
    seen = []
    client = Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=":0")

    def run(campaign, out, **kw):
        seen.append(campaign)
        kw.pop("scheduler", None), kw.pop("workers", None)
        return real(campaign, out, client=client, **kw)

    monkeypatch.setattr(engine, "run_campaign", run)
    yield seen
    client.close()


def test_3_ctrl_c_in_the_sweep_is_not_a_failed_point(tmp_path, capsys, monkeypatch, threads_campaign):
    """Ctrl-C inside the robustness sweep (here: after its second point is in): the finished points
    are written (marked), the interrupted point is not recorded as "not stabilized", no summary is
    written, exit 130."""
    from thrust_nmpc.campaigns import engine
    from thrust_nmpc.simulation import robustness
    pts = robustness.sweep_points()[:2]
    monkeypatch.setattr(robustness, "sweep_points", lambda *a, **k: pts)
    real = engine.run_campaign

    def interrupting(campaign, out, progress=None, **kw):
        def prog(p):
            if progress is not None:
                progress(p)
            if p.done >= 2:
                raise KeyboardInterrupt
        return real(campaign, out, progress=prog, window=1, **kw)

    monkeypatch.setattr(engine, "run_campaign", interrupting)
    rc, _, err = cli(capsys, "run", "experiment", "--sweep", "--steps", 3, "--out", tmp_path, "--mode",
                     "persistent")
    assert rc == 130, err
    done = pd.read_csv(tmp_path / "robustness_points.csv")
    assert 2 <= len(done) < 4 and done["interrupted_sweep"].all() and done["stabilized"].notna().all()
    assert not (tmp_path / "robustness.csv").exists() and not (tmp_path / "robustness.md").exists()
    assert (tmp_path / "experiment_table.csv").exists()


def test_3_sigint_to_the_command(tmp_path):
    """A real SIGINT to ``thrust-nmpc run 4 1 3`` once Scenario 1's progress appears (300 steps in
    rebuild mode, several seconds: the interrupt lands inside Scenario 1 even when this process
    reads the progress late on a loaded machine)."""
    exe = [sys.executable, "-m", "thrust_nmpc.cli", "run", "4", "1", "3", "--out", str(tmp_path), "--steps", "300"]
    p = subprocess.Popen(exe, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_sigint_default)
    seen = []
    for line in p.stderr:
        seen.append(line)
        if line.startswith("[Scenario 1] k=  2"):
            p.send_signal(signal.SIGINT)
            break
    out, err = p.communicate(timeout=120)
    err = "".join(seen) + err
    assert p.returncode == 130, err[-2000:]
    assert "Traceback" not in err and "interrupted" in err
    assert "running Scenario 3" not in err
    part = pd.read_csv(tmp_path / "scenario1.csv")
    assert part["status"].iloc[-1] == "interrupted" and 3 <= part["k"].iloc[-1] < 300, part.tail(3)
    assert pd.read_csv(tmp_path / "table_v.csv")["scenario"].tolist() == ["Scenario 4"]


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
def test_3_sigint_inside_a_casadi_solve_is_not_lost(capfd, solver):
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


def test_3_a_ctrl_c_lost_in_a_del_is_raised_later_without_a_traceback():
    """Python cannot raise from ``__del__`` and prints "Exception ignored in ..." with a traceback;
    under the CLI's interrupt watch the lost Ctrl-C prints nothing and is raised at the next safe
    point (``check``).  In a subprocess: pytest's own unraisable hook is not there."""
    r = subprocess.run([sys.executable, "-c", LOST_IN_DEL], capture_output=True, text=True, timeout=60,
                       preexec_fn=_sigint_default)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split("\n")[:2] == ["recorded", "raised at the safe point"]
    assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr, r.stderr


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")   # the drop this test is about
def test_3_sigint_in_rebuild_mode_is_not_lost(capfd):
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
    assert len(info.value.partial.log) < 30
    assert "Traceback" not in "".join(capfd.readouterr())


# ---------------------------------------------------------------- 4. one success rule
def test_4_acceptable_counts_the_same_on_every_path(s3):
    """Forced to end at IPOPT's acceptable level (tol unreachable, acceptable after one iteration):
    a success on the rebuild and both persistent IPOPT paths alike, the same closed loop."""
    from thrust_nmpc.nmpc.backends.ipopt import ipopt_status, status_from_name
    from thrust_nmpc.nmpc.result import SUCCESS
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


# ---------------------------------------------------------------- 5. delay compensation on and off
def test_5_delay_compensation_can_be_switched_off_and_on(tmp_path, capsys):
    on = scenario_file(tmp_path, "on.toml", 'base = "experiment-u-nmpc-paper.toml"\ndelay_compensation = true\nsteps = 2\n')
    off = scenario_file(tmp_path, "off.toml", 'base = "experiment-u-nmpc-paper.toml"\nsteps = 2\n')
    cases = [(on, [], 1), (on, ["--no-delay-compensation"], 0), (off, [], 0), (off, ["--delay-compensation"], 1)]
    for f, flags, expect in cases:
        out = tmp_path / f"o-{f.stem}-{len(flags)}"
        rc, _, err = cli(capsys, "run", f, *flags, "--out", out, "--quiet")
        assert rc == 0, err
        log = pd.read_csv(out / f"{f.stem}.csv")
        assert (log["compensated_steps"] == expect).all(), (f.name, flags)
    with pytest.raises(TypeError):
        RunOptions(delay_compensation=False)                          # the runner no longer overrides it


# ---------------------------------------------------------------- 6. the sweep honours the command line
def test_6_sweep_uses_the_command_line_settings(tmp_path, capsys, monkeypatch, threads_campaign):
    from thrust_nmpc.simulation import robustness
    pts = robustness.sweep_points()[:1]
    monkeypatch.setattr(robustness, "sweep_points", lambda *a, **k: pts)
    seen = []
    orig = robustness.run_closed_loop

    def spy(sc, x0=None, options=None, **kw):
        seen.append((sc.settings, options.steps))
        return orig(sc, x0, options, **kw)

    monkeypatch.setattr(robustness, "run_closed_loop", spy)
    rc, _, err = cli(capsys, "run", "experiment", "--sweep", "--steps", 4, "--out", tmp_path, "--mode",
                     "persistent", "--solver-option", "tol=1e-8", "--on-failure", "shift")
    assert rc == 0, err
    assert len(threads_campaign) == 1 and len(threads_campaign[0].tasks) == 2 and len(seen) == 2
    for settings, steps in seen:
        assert steps == 4 and settings.mode == "persistent" and settings.solver == "cyipopt"
        assert settings.solver_options == {"tol": 1e-8} and settings.on_failure == "shift"
    assert sum(ln.startswith("[sweep ") for ln in err.splitlines()) >= 2          # a progress line per point
    assert len(pd.read_csv(tmp_path / "robustness_points.csv")) == 2


# ---------------------------------------------------------------- 7. solves from far away, or says why not
def test_7_u_nmpc_from_5_m_solves(tmp_path, capsys):
    """u-NMPC (Scenario 3's design) from y = 5 m: solved at k = 0 (a restart from a perturbed start
    leaves the saddle of the symmetric cold start); the failure policy is never needed."""
    far3 = scenario_file(tmp_path, "far3.toml", 'base = "scenario3.toml"\nx0 = [0.0, 5.0, 0.0, 0.0, 0.0, 0.0]\n')
    rc, _, err = cli(capsys, "run", far3, "--steps", 2, "--out", tmp_path, "--mode", "persistent", "--quiet")
    assert rc == 0, err
    log = pd.read_csv(tmp_path / "far3.csv")
    assert (log["action"].iloc[:-1] == "mpc").all() and log["status"].iloc[0] in ("optimal", "acceptable")


@pytest.mark.parametrize("policy", ["stop", "local", "shift"])
def test_7_nmpc_t_from_5_m_says_why(tmp_path, capsys, policy):
    """NMPC-t from y = 5 m: the message says that x0 is outside its feasible set (a reachability
    proof, not an opaque "maxIterations"), and why the policy cannot act; nothing is applied.
    (max_iter 60 only makes the failing solve short.)"""
    far1 = scenario_file(tmp_path, "far1.toml", 'base = "scenario1.toml"\nx0 = [0.0, 5.0, 0.0, 0.0, 0.0, 0.0]\n')
    rc, _, err = cli(capsys, "run", far1, "--steps", 1, "--on-failure", policy, "--out", tmp_path, "--mode",
                     "persistent", "--quiet", "--no-variant", "--solver-option", "max_iter=60")
    assert rc == 1
    assert "the state is outside the feasible set of NMPC-t for N = 5 and X_f" in err
    why = {"stop": "STOPPED", "local": "the 'local' policy cannot act: the state is outside X_f",
           "shift": "the 'shift' policy cannot act: no input of a converged plan is left"}[policy]
    assert why in err
    log = pd.read_csv(tmp_path / "far1.csv")
    assert log["action"].iloc[0] == "stop (solve failed)" and np.isnan(log["T"].iloc[0])   # nothing applied


def test_7_classify_feasibility_at_5_m():
    from thrust_nmpc.analysis.feasibility import classify_feasibility
    s1 = load_scenario("1")[0]
    f = classify_feasibility(NMPCProblem(s1.design), [0, 5, 0, 0, 0, 0], 0.0)
    assert f.verdict == "infeasible" and "reachability bound" in f.reason and f.margin > 0


# ---------------------------------------------------------------- 8. the horizon validation uses the global value
def test_8_validation_uses_the_multistart_value(s3):
    from thrust_nmpc.analysis.horizon_validation import _Values, covers, validate_horizon_certificate
    from thrust_nmpc.certificates.horizon import horizon_certificate
    cert = horizon_certificate(s3.design.spec, "growth", N=10)
    x = np.array([0, 0, 0, 0, 0, 1.138])
    vals = _Values(cert, "cyipopt", None)
    single = vals.solve(10, x, 0.0).value
    best = vals.value(10, x, 0.0).value
    assert single == pytest.approx(2.199757, abs=2e-6)               # the symmetric KKT point
    assert best == pytest.approx(2.190760, abs=2e-6)                 # the minimum the checks now use
    assert vals.lowered == 1
    assert covers(cert, x)[1] == pytest.approx(2.190760, abs=2e-6)
    with pytest.raises(ParameterError, match="starts=-1 must be an integer >= 0"):
        validate_horizon_certificate(cert, n_states=1, starts=-1)


# ---------------------------------------------------------------- 9. --out that cannot be used
def test_9_bad_out(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    nowhere = "/proc/thrust_nmpc_no_such_place"            # cannot be created, root or not
    d = tmp_path / "d"
    (d / "table_v.csv").mkdir(parents=True)
    (d / "experiment_table.csv").mkdir()
    (d / "table_i.md").mkdir()
    gdir = tmp_path / "gdir"
    gdir.mkdir()
    cases = [
        (["run", "4", "--steps", 2, "--out", afile], "exists and is not a directory"),
        (["run", "4", "--steps", 2, "--out", nowhere], "cannot create the directory"),
        (["run", "4", "--steps", 2, "--out", d], "table_v.csv exists and is a directory"),
        (["run", "experiment", "--steps", 2, "--out", afile], "exists and is not a directory"),
        (["run", "experiment", "--steps", 2, "--out", nowhere], "cannot create the directory"),
        (["run", "experiment", "--steps", 2, "--out", d], "experiment_table.csv exists and is a directory"),
        (["tune", "grid", "--out", gdir], "is a directory; give a file name"),
        (["tune", "grid", "--out", f"{nowhere}/g.csv"], "cannot create"),
        (["tune", "grid", "--out", "/proc/g.csv"], "cannot be written"),
        (["tune", "grid", "--out", afile / "g.csv"], "cannot create"),
        (["tune", "tables", "--out", afile], "exists and is not a directory"),
        (["tune", "tables", "--out", nowhere], "cannot create the directory"),
        (["tune", "tables", "--out", d], "table_i.md exists and is a directory"),
    ]
    for argv, words in cases:
        rc, _, err = cli(capsys, *argv)
        assert rc == 2 and "error: --out" in err and words in err, (argv, err)
        assert "running" not in err                                    # before any computation


# ---------------------------------------------------------------- 10. --steps
def test_10_steps_must_be_positive_integers(tmp_path, capsys, s3):
    for bad in ["0", "-5", "2.5", "x"]:
        rc, _, err = cli(capsys, "run", "3", "--steps", bad, "--out", tmp_path)
        assert rc == 2 and "argument --steps" in err
    for bad in [2.5, 0, -5, True]:
        with pytest.raises(ParameterError, match="steps=.* must be an integer >= 1"):
            RunOptions(steps=bad)
    with pytest.raises(ParameterError, match="steps=2.5 must be an integer >= 1"):
        s3.replace(steps=2.5)


# ---------------------------------------------------------------- 11. solver options checked before the run
PATHS = [(m, s) for m in ("rebuild", "persistent") for s in ("cyipopt", "casadi_ipopt", "casadi_fatrop", "ripopt")]


@pytest.mark.parametrize("mode,solver", PATHS)
def test_11_bad_solver_options_on_every_path(tmp_path, capsys, mode, solver):
    pre = "fatrop." if solver == "casadi_fatrop" else ""
    for opt, words in [(f"{pre}nosuchoption=1", f"{pre}nosuchoption"), (f"{pre}tol=abc", f"{pre}tol='abc'")]:
        rc, _, err = cli(capsys, "run", "3", "--mode", mode, "--solver", solver, "--solver-option", opt,
                         "--out", tmp_path, "--steps", 2)
        assert rc == 2 and "error: solver option" in err and words in err, err
        assert "running" not in err and "solve failed" not in err
    with pytest.raises(ParameterError, match=f"solver option '?{pre}nosuchoption"):
        Controller(load_scenario("3")[0].design,
                   ControllerSettings(mode=mode, solver=solver, solver_options={f"{pre}nosuchoption": 1}))


def test_11_option_for_another_solver_and_types(capsys, tmp_path):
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
    rc, _, err = cli(capsys, "run", "3", "--solver-option", "max_iter=2.5", "--out", tmp_path)
    assert rc == 2 and "max_iter=2.5" in err and "Integer" in err


# ---------------------------------------------------------------- 12. certify's arguments
def test_12_certify_bad_arguments(capsys, root):
    for argv, words in [(["--samples", "0"], "argument --samples: 0 must be >= 2"),
                        (["--samples", "-5"], "argument --samples: -5 must be >= 2"),
                        (["--psi", "0"], "argument --psi: 0 must be >= 1")]:
        rc, _, err = cli(capsys, "certify", *argv, "table_iv_u_nmpc")
        assert rc == 2 and words in err
    rc, _, err = cli(capsys, "certify", root / "scenarios")
    assert rc == 2 and "is a directory, not a TOML file" in err


# ---------------------------------------------------------------- 13. tune's arguments
def test_13_tune_bad_arguments(capsys, root):
    cases = [
        (["grid", "--k1", "0.5", "1", "3"], "--k1: every k1 must be < 0 by (26)"),
        (["grid", "--U", "5"], "violates (28)"),
        (["grid", "--q", "-1"], "argument --q: -1 must be > 0"),
        (["grid", "--q", "nan"], "argument --q: 'nan' must be finite"),
        (["grid", "--R", "-1"], "argument --R: -1 must be >= 0"),
        (["grid", "--k1", "-1", "-0.1", "0"], "--k1: NUM=0 must be >= 1"),
        (["optimize", "--horizon", "0"], "argument --horizon: 0 must be >= 2"),
        (["optimize", "--optimize-q", "--q-max", "0.5"], "argument --q-max: 0.5 must be >= 1"),
        (["horizon", root / "scenarios" / "table_iv_u_nmpc.toml", "--N", "0"], "argument --N: 0 must be >= 2"),
    ]
    for argv, words in cases:
        rc, out, err = cli(capsys, "tune", *argv, "--out", "unused.csv") if argv[0] == "grid" else cli(capsys, "tune", *argv)
        assert rc == 2 and "error:" in err and words in err, (argv, err)
        assert " M" not in err.split("error:")[-1].split(":")[0]           # --horizon 0 does not blame M
        assert "nan" not in out.lower()


def test_13_optimize_an_uncertifiable_horizon_exits_1(capsys):
    rc, out, _ = cli(capsys, "tune", "optimize", "--bound", "paper", "--horizon", "2")
    assert rc == 1 and "NOT CERTIFIED at N = 2" in out


# ---------------------------------------------------------------- 14. run --help, options before the positionals
def test_14_run_help_and_option_order(tmp_path, capsys):
    rc, out, _ = cli(capsys, "run", "--help")
    assert rc == 0 and "--out" in out and "--on-failure" in out
    rc, _, _ = cli(capsys, "run", "--out", tmp_path, "4", "--steps", 2, "--quiet")
    assert rc == 0 and (tmp_path / "scenario4.csv").exists()


# ---------------------------------------------------------------- 15. base cycles
def test_15_base_cycle_is_an_error(tmp_path, capsys):
    scenario_file(tmp_path, "a.toml", 'base = "b.toml"\nN = 3\n')
    scenario_file(tmp_path, "b.toml", 'base = "a.toml"\n')
    scenario_file(tmp_path, "self.toml", 'base = "self.toml"\n')
    for f in ["a.toml", "self.toml"]:
        rc, _, err = cli(capsys, "certify", tmp_path / f)
        assert rc == 2 and "'base' files form a cycle" in err


# ---------------------------------------------------------------- 16. a design certify rejects runs with a warning
def test_16_uncertified_design_is_flagged(tmp_path, capsys):
    f = scenario_file(tmp_path, "m_eye.toml", 'base = "scenario1.toml"\n[design]\nM = 1.0\n')
    rc, _, err = cli(capsys, "run", f, "--steps", 2, "--out", tmp_path / "o", "--mode", "persistent", "--quiet")
    assert rc == 0
    assert "warning:" in err and "NOT CERTIFIED: M ⪰ Q* fails" in err
    assert pd.read_csv(tmp_path / "o" / "table_v.csv")["certificate"].iloc[0].startswith("NOT CERTIFIED")


# ---------------------------------------------------------------- 17. rebuild + casadi_ipopt keeps a bounded cache
def test_17_rebuild_casadi_cache_is_bounded(s3):
    from thrust_nmpc.nmpc.backends.casadi_plugins import CasadiSolver
    ctrl = Controller(s3.design, ControllerSettings(mode="rebuild", solver="casadi_ipopt"))
    x = s3.x0
    for _ in range(4):
        u = ctrl.make_step(x, 0.0)
        x = ctrl.model.step(x, u, 0.0)
    assert len(ctrl.solver.backend.opt._cache) <= CasadiSolver.CACHE_SIZE
