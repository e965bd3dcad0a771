"""``thrust-nmpc run`` (and ``python -m thrust_nmpc.scenarios``): what the file says is what runs,
the command line overrides only what it names, every run's settings are checked before the first
run, options that mean nothing are refused, the files it writes, exit codes, Ctrl-C."""
import json
import signal
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from clitools import cli, no_figures, scenario_file, sigint_default, sigint_is_not_ignored  # noqa: F401

from thrust_nmpc.cli import main as nmpc_main
from thrust_nmpc.io import load_scenario
from thrust_nmpc.nmpc import Controller, ControllerSettings
from thrust_nmpc.errors import ParameterError
from thrust_nmpc.scenarios import main

STATE = ["x", "y", "z", "vx", "vy", "vz"]


@pytest.fixture(autouse=True)
def quick(no_figures, sigint_is_not_ignored):  # noqa: F811
    """No figures (one test draws them); Ctrl-C seen even in a background suite."""


@pytest.fixture
def settings_seen(monkeypatch):
    """The ControllerSettings of every closed loop the command runs, in order."""
    from thrust_nmpc.reports import runs
    seen = []
    real = runs.run_closed_loop

    def spy(sc, *a, **k):
        seen.append(sc.settings)
        return real(sc, *a, **k)

    monkeypatch.setattr(runs, "run_closed_loop", spy)
    return seen


# ---------------------------------------------------------------- the files it writes
def test_writes_every_csv_table_and_figure(tmp_path, capsys, monkeypatch):
    monkeypatch.undo()                                  # this one draws Figures 3-6
    rc = main(["1", "4", "--steps", "8", "--out", str(tmp_path), "--quiet", "--mode", "persistent",
               "--solver-option", "tol=1e-8"])
    assert rc == 0
    for f in ["scenario1.csv", "scenario1-paper-table.csv", "scenario4.csv", "table_v.csv", "table_v.md",
              "fig3.png", "fig4.png", "fig5.png", "fig6.png"]:
        assert (tmp_path / f).stat().st_size > 0, f
    t = pd.read_csv(tmp_path / "table_v.csv")
    assert list(t["scenario"]) == ["Scenario 1", "Scenario 1 (printed P, delta)", "Scenario 4"]
    assert t["paper_convergence_s"].tolist() == [1.8, 1.8, 2.1]
    assert (t["max_input_violation"] == 0).all()
    assert "| Scenario 1 |" in (tmp_path / "table_v.md").read_text()
    log = pd.read_csv(tmp_path / "scenario1.csv")
    assert "prepare_s" in log.columns and "build_s" not in log.columns


def test_thrust_nmpc_run_is_python_m_thrust_nmpc_scenarios(tmp_path):
    assert nmpc_main(["run", "4", "--steps", "3", "--out", str(tmp_path), "--quiet"]) == 0
    assert (tmp_path / "scenario4.csv").exists()


def test_an_unknown_scenario_is_refused(tmp_path, capsys):
    assert main(["7", "--out", str(tmp_path)]) == 2
    assert "scenario '7' is neither a file nor a packaged scenario" in capsys.readouterr().err


def test_help_and_options_before_the_positionals(tmp_path, capsys):
    rc, out, _ = cli(capsys, "run", "--help")
    assert rc == 0 and "--out" in out and "--on-failure" in out
    rc, _, _ = cli(capsys, "run", "--out", tmp_path, "4", "--steps", 2, "--quiet")
    assert rc == 0 and (tmp_path / "scenario4.csv").exists()


# ---------------------------------------------------------------- what the file says is what runs
FILE_SETTINGS = """base = "scenario1.toml"
steps = 2
[settings]
mode = "persistent"
solver = "casadi_ipopt"
on_failure = "shift"
solver_options = {tol = 1e-6}
"""


def test_the_files_settings_are_what_runs(tmp_path, capsys, settings_seen):
    """A file's [settings] (mode, solver, policy, options) run as written: the command's defaults
    (once rebuild, cyipopt, stop) no longer overwrite them."""
    f = scenario_file(tmp_path, "mine.toml", FILE_SETTINGS)
    rc, _, err = cli(capsys, "run", f, "--out", tmp_path / "o")
    assert rc == 0, err
    (st,) = settings_seen
    assert (st.mode, st.solver, st.on_failure, st.solver_options) == ("persistent", "casadi_ipopt", "shift",
                                                                        {"tol": 1e-6})
    assert "[nmpc-t, N=5, persistent, casadi_ipopt]" in err


def test_the_command_line_overrides_only_what_it_names(tmp_path, capsys, settings_seen):
    f = scenario_file(tmp_path, "mine.toml", FILE_SETTINGS)
    rc, _, err = cli(capsys, "run", f, "--out", tmp_path / "o", "--solver-option", "max_iter=50", "--quiet")
    assert rc == 0, err
    rc, _, err = cli(capsys, "run", f, "--out", tmp_path / "o", "--on-failure", "stop", "--mode", "rebuild", "--quiet")
    assert rc == 0, err
    rc, _, err = cli(capsys, "run", f, "--out", tmp_path / "o", "--solver", "casadi_fatrop", "--quiet")
    assert rc == 0, err
    a, b, c = settings_seen
    assert (a.mode, a.solver, a.on_failure, a.solver_options) == ("persistent", "casadi_ipopt", "shift",
                                                                 {"tol": 1e-6, "max_iter": 50})
    assert (b.mode, b.solver, b.on_failure, b.solver_options) == ("rebuild", "casadi_ipopt", "raise", {"tol": 1e-6})
    # another solver: the file's options were the file's solver's (tol is not a fatrop option): dropped, said
    assert (c.solver, c.solver_options, c.on_failure) == ("casadi_fatrop", {}, "shift")
    assert "its solver_options {'tol': 1e-06} are for 'casadi_ipopt'; not passed to --solver casadi_fatrop" in err


def test_one_default_mode_persistent(tmp_path, capsys, settings_seen):
    """Without a mode in the file or on the command line: persistent, ControllerSettings' default
    (Scenario 3's file says nothing), and the experiment's flight controllers as their files say."""
    assert ControllerSettings().mode == "persistent"
    rc, _, err = cli(capsys, "run", "3", "--steps", 1, "--out", tmp_path / "a", "--quiet")
    assert rc == 0, err
    rc, _, err = cli(capsys, "run", "experiment", "--steps", 1, "--out", tmp_path / "b", "--quiet")
    assert rc == 0, err
    assert [s.mode for s in settings_seen] == ["persistent"] * 3
    flight = load_scenario("experiment-nmpc-t")[0].settings
    assert settings_seen[1] == flight


def test_an_unknown_solver_in_the_file_is_refused_before_any_run(tmp_path, capsys):
    bad = scenario_file(tmp_path, "bad.toml", 'base = "scenario3.toml"\n[settings]\nsolver = "nosuch"\n')
    out = tmp_path / "o"
    rc, _, err = cli(capsys, "run", "4", bad, "--out", out, "--steps", 2)
    assert rc == 2 and f"{bad} [settings]: solver='nosuch' is not a known solver" in err, err
    assert "running" not in err and not out.exists()               # not even Scenario 4 ran


def test_an_unknown_solver_on_the_command_line_is_one_line(tmp_path, capsys):
    """No Pyomo warning, no traceback: the name is refused before Pyomo is asked to build it."""
    for argv in (["run", "1", "--solver", "nosuch"], ["run", "3", "--mode", "rebuild", "--solver", "nosuch"]):
        rc, _, err = cli(capsys, *argv, "--out", tmp_path, "--steps", 2)
        assert rc == 2 and "solver='nosuch' is not a known solver" in err and "error: --solver" in err, err
        assert "Failed to create solver" not in err and "running" not in err
    rc, _, err = cli(capsys, "run", "1", "--mode", "rebuild", "--solver", "casadi_sqp_rti", "--out", tmp_path)
    assert rc == 2 and "runs in persistent mode only" in err and "use mode = \"persistent\" (--mode persistent)" in err
    assert "install" not in err
    rc, _, err = cli(capsys, "run", "3", "--out", tmp_path, "--solver", "nope_solver")
    assert rc == 2 and "nope_solver" in err
    rc, _, err = cli(capsys, "run", "4", "--out", tmp_path, "--solver", "nosuch")      # u_loc: still checked
    assert rc == 2 and "--solver: solver='nosuch' is not a known solver" in err


def test_options_that_mean_nothing_are_refused(tmp_path, capsys):
    cases = [(["run", "1", "--sweep"], "--sweep applies to 'thrust-nmpc run experiment' only"),
             (["run", "1", "--paper"], "--paper applies to 'thrust-nmpc run experiment' only"),
             (["run", "experiment", "--no-variant"], "--no-variant applies to scenario 1's runs"),
             (["run", "experiment", "--min-horizon"], "--min-horizon applies to scenario runs"),
             (["run", "1", "--min-horizon", "--steps", "3"], "--min-horizon runs no closed loop: --steps"),
             (["run", "experiment", "1"], "'experiment' runs on its own"),
             (["run", "4", "--out", ""], "argument --out: '' must be a non-empty string"),
             (["run", "4", "--out", "   "], "argument --out: '   ' must be a non-empty string")]
    for argv, words in cases:
        rc, _, err = cli(capsys, *argv)
        assert rc == 2 and words in err, (argv, err)
        assert "running" not in err


def test_min_horizon_prints_remark_2s_horizon(capsys):
    rc, out, _ = cli(capsys, "run", "1", "4", "--min-horizon", "--no-variant")
    assert rc == 0 and "Scenario 1: smallest feasible N_T from x0" in out and "is 4" in out   # docs/reproduction.md
    assert "Scenario 4: local has no terminal constraint" in out


# ---------------------------------------------------------------- solve paths and failures
def test_casadi_plugins_in_rebuild_mode_move_the_vehicle(tmp_path, capsys):
    """``run 3 --mode rebuild --solver casadi_ipopt --steps 2``: the solution is loaded (the vehicle
    moves), the same closed loop as cyipopt."""
    ref = None
    for solver in ["cyipopt", "casadi_ipopt", "casadi_fatrop"]:
        out = tmp_path / solver
        rc, _, err = cli(capsys, "3", "--mode", "rebuild", "--solver", solver, "--steps", 2, "--out", out, "--quiet",
                         entry=main)
        assert rc == 0, err
        log = pd.read_csv(out / "scenario3.csv")
        assert (log["status"].iloc[:-1] == "optimal").all()
        X = log[STATE].to_numpy()
        assert np.linalg.norm(X[-1] - X[0]) > 0.01                      # it moved
        assert not np.allclose(log[["phi"]].iloc[:-1], 0.0)              # not the hover input
        if ref is None:
            ref = X
        np.testing.assert_allclose(X, ref, atol=1e-6)


def test_u_nmpc_from_5_m_solves(tmp_path, capsys):
    """u-NMPC (Scenario 3's design) from y = 5 m: solved at k = 0 (a restart from a perturbed start
    leaves the saddle of the symmetric cold start); the failure policy is never needed."""
    far3 = scenario_file(tmp_path, "far3.toml", 'base = "scenario3.toml"\nx0 = [0.0, 5.0, 0.0, 0.0, 0.0, 0.0]\n')
    rc, _, err = cli(capsys, "run", far3, "--steps", 2, "--out", tmp_path, "--mode", "persistent", "--quiet")
    assert rc == 0, err
    log = pd.read_csv(tmp_path / "far3.csv")
    assert (log["action"].iloc[:-1] == "mpc").all() and log["status"].iloc[0] in ("optimal", "acceptable")


@pytest.mark.parametrize("policy", ["stop", "local", "shift"])
def test_nmpc_t_from_5_m_says_why_it_stops(tmp_path, capsys, policy):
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


def test_steps_must_be_positive_integers_that_fit(tmp_path, capsys):
    for bad in ["0", "-5", "2.5", "x", "1e3"]:
        rc, _, err = cli(capsys, "run", "3", "--steps", bad, "--out", tmp_path)
        assert rc == 2 and "argument --steps" in err
    rc, _, err = cli(capsys, "run", "4", "--steps", 10 ** 18, "--out", tmp_path)
    assert rc == 2 and "--steps: 1,000,000,000,000,000,000 closed-loop steps would need about" in err


PATHS = [(m, s) for m in ("rebuild", "persistent") for s in ("cyipopt", "casadi_ipopt", "casadi_fatrop", "ripopt")]


@pytest.mark.parametrize("mode,solver", PATHS)
def test_bad_solver_options_are_refused_before_the_run_on_every_path(tmp_path, capsys, mode, solver):
    pre = "fatrop." if solver == "casadi_fatrop" else ""
    for opt, words in [(f"{pre}nosuchoption=1", f"{pre}nosuchoption"), (f"{pre}tol=abc", f"{pre}tol='abc'")]:
        rc, _, err = cli(capsys, "run", "3", "--mode", mode, "--solver", solver, "--solver-option", opt,
                         "--out", tmp_path, "--steps", 2)
        assert rc == 2 and "solver option" in err and words in err, err
        assert "--solver-option" in err                    # where the bad value came from
        assert "running" not in err and "solve failed" not in err
    with pytest.raises(ParameterError, match=f"solver option '?{pre}nosuchoption"):
        Controller(load_scenario("3")[0].design,
                   ControllerSettings(mode=mode, solver=solver, solver_options={f"{pre}nosuchoption": 1}))


def test_a_mistyped_option_names_the_type(tmp_path, capsys):
    rc, _, err = cli(capsys, "run", "3", "--solver-option", "max_iter=2.5", "--out", tmp_path)
    assert rc == 2 and "max_iter=2.5" in err and "Integer" in err
    bad = scenario_file(tmp_path, "opt.toml", 'base = "scenario3.toml"\n[settings]\nsolver_options = {nosuch = 1}\n')
    rc, _, err = cli(capsys, "run", bad, "--out", tmp_path, "--steps", 2)
    assert rc == 2 and f"{bad} [settings]" in err and "nosuch" in err


def test_an_uncertified_design_runs_with_a_warning(tmp_path, capsys):
    f = scenario_file(tmp_path, "m_eye.toml", 'base = "scenario1.toml"\n[design]\nM = 1.0\n')
    rc, _, err = cli(capsys, "run", f, "--steps", 2, "--out", tmp_path / "o", "--mode", "persistent", "--quiet")
    assert rc == 0
    assert "warning:" in err and "NOT CERTIFIED: M ⪰ Q* fails" in err
    assert pd.read_csv(tmp_path / "o" / "table_v.csv")["certificate"].iloc[0].startswith("NOT CERTIFIED")


# ---------------------------------------------------------------- delay compensation
def test_delay_compensation_can_be_switched_off_and_on(tmp_path, capsys):
    from thrust_nmpc.simulation import RunOptions
    on = scenario_file(tmp_path, "on.toml", 'base = "experiment-u-nmpc-paper.toml"\ndelay_compensation = true\nsteps = 2\n')
    off = scenario_file(tmp_path, "off.toml", 'base = "experiment-u-nmpc-paper.toml"\nsteps = 2\n')
    cases = [(on, [], 1), (on, ["--no-delay-compensation"], 0), (off, [], 0), (off, ["--delay-compensation"], 1)]
    for f, flags, expect in cases:
        out = tmp_path / f"o-{f.stem}-{len(flags)}"
        rc, _, err = cli(capsys, "run", f, *flags, "--out", out, "--quiet")
        assert rc == 0, err
        log = pd.read_csv(out / f"{f.stem}.csv")
        assert (log["compensated_steps"] == expect).all(), (f.name, flags)
        assert "changes nothing" not in err
    with pytest.raises(TypeError):
        RunOptions(delay_compensation=False)                          # the runner no longer overrides it


def test_delay_compensation_that_changes_nothing_says_so(tmp_path, capsys, monkeypatch):
    """The flight controllers already predict through the plant's delay: the flag is said to change
    nothing for them (and with --paper it compensates the paper's controllers).  The notes come
    before any run; the runs themselves are stubbed here."""
    from thrust_nmpc.reports import runs
    seen = []

    def stub(named, out_file, **kw):
        seen.extend(named)
        return runs.BatchResult([], pd.DataFrame(columns=runs.EXPERIMENT_COLUMNS))

    monkeypatch.setattr(runs, "run_experiment", stub)
    rc, _, err = cli(capsys, "run", "experiment", "--paper", "--delay-compensation", "--out", tmp_path, "--quiet")
    assert rc == 0, err
    for name in ("Experiment NMPC-t (flight)", "Experiment u-NMPC (flight)"):
        assert (f"note: {name}: --delay-compensation changes nothing (it already predicts through the plant's "
                "1 delayed input(s))") in err
    assert "paper): --delay-compensation" not in err
    assert [r.scenario.settings.delay_steps for r in seen] == [1, 1, 1, 1]        # the paper's now compensated
    rc, _, err = cli(capsys, "run", "4", "--delay-compensation", "--steps", 2, "--out", tmp_path / "b", "--quiet")
    assert rc == 0 and "changes nothing" not in err                  # u_loc alone: nothing to compensate


# ---------------------------------------------------------------- the robustness sweep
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


def test_the_sweep_runs_with_the_command_lines_settings(tmp_path, capsys, monkeypatch, threads_campaign):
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
                     "persistent", "--solver", "cyipopt", "--solver-option", "tol=1e-8", "--on-failure", "shift")
    assert rc == 0, err
    assert len(threads_campaign) == 1 and len(threads_campaign[0].tasks) == 2 and len(seen) == 2
    for settings, steps in seen:
        assert steps == 4 and settings.mode == "persistent" and settings.solver == "cyipopt"
        assert settings.solver_options == {"tol": 1e-8} and settings.on_failure == "shift"
    assert sum(ln.startswith("[sweep ") for ln in err.splitlines()) >= 2          # a progress line per point
    assert len(pd.read_csv(tmp_path / "robustness_points.csv")) == 2


def test_ctrl_c_in_the_sweep_is_not_a_failed_point(tmp_path, capsys, monkeypatch, threads_campaign):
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


# ---------------------------------------------------------------- Ctrl-C
def _interrupt_at(monkeypatch, n_call):
    """make_step raises KeyboardInterrupt at its n-th call (counted over the whole command)."""
    from thrust_nmpc.nmpc import controller as ctl
    calls = {"n": 0}
    orig = ctl.Controller.make_step

    def make_step(self, x, psi=0.0):
        calls["n"] += 1
        if calls["n"] == n_call:
            raise KeyboardInterrupt
        return orig(self, x, psi)

    monkeypatch.setattr(ctl.Controller, "make_step", make_step)
    return calls


def test_ctrl_c_stops_the_whole_command_and_keeps_the_last_state(tmp_path, capsys, monkeypatch):
    """``run 4 1 3``: Scenario 4 finishes (5 steps), Ctrl-C at Scenario 1's step k = 2; Scenario 1's
    variant and Scenario 3 never start; exit 130; the partial CSV ends with a row marked
    ``interrupted`` that holds the state at k = 2 (the state of an uninterrupted run there); the
    table holds the finished run."""
    calls = _interrupt_at(monkeypatch, 5 + 3)
    rc, _, err = cli(capsys, "run", "4", "1", "3", "--steps", 5, "--out", tmp_path, "--mode", "persistent", "--quiet")
    assert rc == 130 and "interrupted" in err and "1 finished run(s)" in err
    assert calls["n"] == 8                                           # nothing ran after the interrupt
    assert "running Scenario 3" not in err and "printed P" not in err
    part = pd.read_csv(tmp_path / "scenario1.csv")
    assert part["k"].tolist() == [0, 1, 2] and part["status"].iloc[-1] == "interrupted"       # k = 2 interrupted
    assert part["action"].iloc[-1] == "interrupted" and part[STATE].notna().all().all()
    rc, _, _ = cli(capsys, "run", "1", "--no-variant", "--steps", 3, "--out", tmp_path / "ref", "--quiet")
    ref = pd.read_csv(tmp_path / "ref" / "scenario1.csv")
    np.testing.assert_allclose(part[STATE].iloc[-1], ref[STATE].iloc[2], atol=1e-9)
    assert pd.read_csv(tmp_path / "table_v.csv")["scenario"].tolist() == ["Scenario 4"]
    assert not (tmp_path / "scenario3.csv").exists()
    man = json.loads((tmp_path / "thrust_nmpc-manifest.json").read_text())
    assert man["runs"][-1]["status"] == "interrupted"


def test_sigint_to_the_command(tmp_path):
    """A real SIGINT to ``thrust-nmpc run 4 1 3`` once Scenario 1's progress appears (300 steps in
    rebuild mode, several seconds: the interrupt lands inside Scenario 1 even when this process
    reads the progress late on a loaded machine)."""
    exe = [sys.executable, "-m", "thrust_nmpc.cli", "run", "4", "1", "3", "--out", str(tmp_path), "--steps", "300",
           "--mode", "rebuild"]
    p = subprocess.Popen(exe, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=sigint_default)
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
    assert part[STATE].iloc[-1].notna().all()
    assert pd.read_csv(tmp_path / "table_v.csv")["scenario"].tolist() == ["Scenario 4"]
