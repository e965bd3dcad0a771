"""``thrust-nmpc campaign roa|rays|montecarlo``: input checks (exit 2 naming the argument, before
any task), the file's settings with the campaign's solve path, strict JSON summaries, honest
verified levels, scheduler addresses that fail fast, and Ctrl-C from the terminal."""
import json
import os
import signal
import subprocess
import sys

import pandas as pd
import pytest
from clitools import ROOT, cli, own_group_sigint_default, scenario_file

from thrust_nmpc.cli import main


def strict_json(text: str):
    """``json.loads`` that refuses NaN and Infinity (not JSON)."""
    def refuse(c):
        raise AssertionError(f"{c} in the JSON")
    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def addr(dask_client):
    return ["--scheduler", dask_client.scheduler.address, "--quiet"]


def test_bad_input_is_refused_before_any_task(capsys, tmp_path):
    assert main(["campaign", "roa", "1", "--slice", "y,speed", "--out", str(tmp_path / "u")]) == 2
    assert "--slice: 'speed' is not a state of the model" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["campaign", "roa", "1", "--grid", "1x5"])
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        main(["campaign", "montecarlo", "3", "--samples", "0"])
    assert e.value.code == 2
    assert main(["campaign", "rays", "no_such_scenario", "--out", str(tmp_path / "u")]) == 2
    assert main(["campaign", "rays", "3", "--states", "y,phi", "--out", str(tmp_path / "u")]) == 2
    assert "--states: 'phi' is not a state" in capsys.readouterr().err
    out = tmp_path / "o"
    cases = [
        (["roa", "1", "--solver", "nosuch"], "--solver: solver='nosuch' is not a known solver"),
        (["rays", "3", "--solver", "nosuch"], "--solver: solver='nosuch' is not a known solver"),
        (["montecarlo", "3", "--solver", "nosuch"], "--solver: solver='nosuch' is not a known solver"),
        (["roa", "3", "--settle", "100", "--steps", "5"], "--settle 100 s is longer than the closed loops (--steps 5"),
        (["rays", "3", "--settle", "2", "--steps", "10"], "--settle 2 s is longer than the closed loops"),
        (["roa", "1", "--grid", "100000x100000"], "'100000x100000': 10,000,000,000 grid points would need about"),
        (["roa", "1", "--grid", "3x3x3"], "must be NAxNB"),
        (["roa", "1", "--grid", "ax3"], "must be NAxNB, each an integer >= 2"),
        (["roa", "1", "--half-width", "y=0"], "the half-width 0.0 must be a number > 0"),
        (["roa", "1", "--half-width", "y=nan"], "the half-width nan must be a finite number"),
        (["roa", "1", "--psi", "4"], "argument --psi: 4.0 must be a number >= -3.14159 and <= 3.14159"),
        (["rays", "1", "--seed", "-1"], "argument --seed: -1 must be an integer >= 0"),
        (["rays", "1", "--r-max", "1e9"], "argument --r-max: 1000000000.0 must be a number > 0 and <= 1e+06"),
        (["rays", "1", "--ellipsoid-rounds", "0"], "argument --ellipsoid-rounds: 0 must be an integer >= 1"),
        (["rays", "1", "--directions", "1e3"], "argument --directions: '1e3' is not an integer"),
        (["montecarlo", "4", "--seed", "-1"], "argument --seed: -1 must be an integer >= 0"),
        (["montecarlo", "4", "--samples", str(10**12)], "samples would need about"),
        (["montecarlo", "4", "--psi", "0.5"], "unrecognized arguments: --psi"),   # ψ is drawn per sample
        (["roa", "1", "--workers", "100000"], "--workers: 100,000 worker processes would need about"),
        (["roa", "1", "--horizon", str(10**9)], "horizon stages would need about"),
    ]
    for argv, words in cases:
        rc, _, err = cli(capsys, "campaign", *argv, "--out", out)
        assert rc == 2 and words in err, (argv, err)
    assert not (out / "X_N").exists() and not (out / "empirical").exists()


def test_an_unknown_solver_in_the_file_is_refused_and_the_files_solver_runs(tmp_path, capsys, addr):
    bad = scenario_file(tmp_path, "bad.toml", 'base = "scenario1.toml"\n[settings]\nsolver = "nosuch"\n')
    rc, _, err = cli(capsys, "campaign", "roa", bad, "--grid", "2x2", "--out", tmp_path / "b", *addr)
    assert rc == 2 and f"{bad} [settings]: solver='nosuch' is not a known solver" in err
    mine = scenario_file(tmp_path, "mine.toml", 'base = "scenario1.toml"\n[settings]\nsolver = "casadi_ipopt"\n'
                                                'mode = "rebuild"\n')
    rc, out, err = cli(capsys, "campaign", "roa", mine, "--grid", "2x2", "--out", tmp_path / "m", *addr)
    assert rc == 0 and strict_json(out)["solver"] == "casadi_ipopt"          # the file's, not the default
    assert 'says mode = "rebuild"; a campaign solves in persistent mode' in err
    rc, out, _ = cli(capsys, "campaign", "roa", mine, "--grid", "2x2", "--out", tmp_path / "n", "--solver",
                     "casadi_sqp", *addr)
    assert rc == 0 and strict_json(out)["solver"] == "casadi_sqp"


def test_roa_writes_every_point(tmp_path, addr):
    rc = main(["campaign", "roa", "1", "--grid", "3x3", "--out", str(tmp_path / "t"), *addr])
    assert rc == 0
    t = pd.read_csv(tmp_path / "t" / "X_N" / "roa-y-vy.csv")
    assert len(t) == 9 and (tmp_path / "t" / "y-vy.png").exists()
    s = strict_json((tmp_path / "t" / "summary.json").read_text())
    assert s["cross_check"]["passed"] and s["X_N_share"] == pytest.approx(t["feasible"].mean())
    # u-NMPC at its certified horizon: closed loops and {V_N <= c_ℓ} on the same grid
    rc = main(["campaign", "roa", "3", "--horizon", "12", "--grid", "2x2", "--half-width", "y=0.05",
               "--half-width", "vy=0.05", "--steps", "60", "--out", str(tmp_path / "u"), *addr])
    s = strict_json((tmp_path / "u" / "summary.json").read_text())
    assert rc == 0 and s["empirical_share"] == 1.0 and s["certified_share"] == 1.0
    assert s["certificate_level"] == pytest.approx(1.37465, abs=1e-4) and s["solver"] == "casadi_sqp"
    c = pd.read_csv(tmp_path / "u" / "certified-growth" / "certified-y-vy.csv")
    assert list(c.columns[:7]) == ["task", "error", "task_s", "worker", "x", "y", "z"] and c["certified"].all()


def test_montecarlo_summary_is_strict_json(tmp_path, capsys, addr):
    """Runs too short to converge have no convergence time: the summary says null, not NaN."""
    rc, out, err = cli(capsys, "campaign", "montecarlo", "4", "--samples", 2, "--steps", 3, "--out", tmp_path, *addr)
    assert rc == 0, err
    for text in (out, (tmp_path / "summary.json").read_text()):
        s = strict_json(text)
        assert s["median_convergence_s"] is None and s["samples"] == 2 and s["errors"] == 0


def test_rays_report_a_verified_level_only_when_its_samples_all_passed(tmp_path, capsys, addr):
    """Scenario 1, 5 directions: the inner level fitted to the rays (19.13 δ) has a sample proved
    infeasible and one undecided among 10: it is not reported verified; the level reported
    verified (if any) is one whose own samples all passed, smaller than the fitted one."""
    rc, out, err = cli(capsys, "campaign", "rays", "1", "--directions", 5, "--ellipsoid-samples", 10,
                       "--ellipsoid-rounds", 2, "--out", tmp_path, *addr)
    assert rc == 0, err
    s = strict_json(out)
    first = s["ellipsoid_rounds"][0]
    assert s["inner_level_over_delta"] == pytest.approx(19.13, abs=0.01) and s["ellipsoid_feasible_share"] == 0.8
    assert not s["inner_level_verified"] and (first["infeasible"], first["unknown"]) == (1, 1)
    assert s["verified_level"] != s["inner_level"]
    verified = [r for r in s["ellipsoid_rounds"] if r["verified"]]
    if verified:
        assert s["verified_level"] == verified[0]["level"] < s["inner_level"] and verified[0]["feasible"] == 10
    else:
        assert s["verified_level"] is None and "no level verified" in s["note"]


# ---------------------------------------------------------------- schedulers (this machine only)
def test_scheduler_addresses_where_no_scheduler_answers_fail_fast(capsys, tmp_path, monkeypatch):
    """Exit 2 and one line, before any folder: a malformed address, a closed port, a silent server
    (the probe's timeout shortened here; tests/test_campaigns_engine.py holds the default)."""
    import socket
    import threading

    from thrust_nmpc.campaigns import engine
    monkeypatch.setattr(engine, "PROBE_TIMEOUT_S", 1.0)
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    closed = s.getsockname()[1]
    s.close()
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    conns = []
    threading.Thread(target=lambda: conns.append(srv.accept()), daemon=True).start()
    try:
        for address, words in [("notanaddress", "--scheduler: scheduler='notanaddress' is not a scheduler address"),
                               (f"tcp://127.0.0.1:{closed}", "connection refused"),
                               (f"tcp://127.0.0.1:{srv.getsockname()[1]}", "is not a Dask scheduler")]:
            rc, _, err = cli(capsys, "campaign", "roa", "1", "--grid", "2x2", "--scheduler", address, "--out",
                             tmp_path / "o")
            assert rc == 2 and words in err, (address, err)
            assert not (tmp_path / "o").exists()                  # refused before any folder is made
    finally:
        for c, _ in conns:
            c.close()
        srv.close()


def test_ctrl_c_from_the_terminal_stops_a_campaign_cleanly(tmp_path):
    """SIGINT to the whole process group (what a terminal's Ctrl-C does) once the first grid line is
    done: exit 130 and one line, what was computed kept; the LocalCluster's workers do not die with
    tracebacks and distributed prints nothing at exit."""
    exe = [sys.executable, "-m", "thrust_nmpc.cli", "campaign", "roa", "1", "--grid", "11x11", "--workers", "1",
           "--out", str(tmp_path)]
    p = subprocess.Popen(exe, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=own_group_sigint_default, cwd=ROOT)
    seen = []
    try:
        for line in p.stderr:
            seen.append(line)
            if line.startswith("X_N:"):
                os.killpg(p.pid, signal.SIGINT)
                break
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    err = "".join(seen) + err
    assert p.returncode == 130, err[-3000:]
    others = [ln for ln in err.splitlines() if not ln.startswith("X_N:")]
    assert len(others) == 1 and others[0].startswith("thrust-nmpc: interrupted: campaign roa-y-vy:"), err[-3000:]
    assert "kept in" in others[0]
    assert (tmp_path / "X_N" / "roa-y-vy.parquet").exists()
