"""``thrust-nmpc certify``: text, JSON keys, exit codes."""
import json
import subprocess
import sys


from thrust_nmpc.cli import main

KEYS = {"P", "delta", "r2", "rho", "Gamma", "Q_star", "c", "gamma", "gamma1", "gamma2", "N0", "N_min", "audit",
        "delta_box_max"}


def test_certify_json_table_iv(root, capsys):
    rc = main(["certify", "--json", "--samples", "2000", "--psi", "5", str(root / "scenarios" / "table_iv_u_nmpc.toml")])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and KEYS <= set(out)
    assert round(out["gamma"], 2) == 40.96 and out["N_min"] == 152 and out["certified"]
    assert out["audit"]["input_admissible"]["passed"] and out["audit"]["n_states"] == 2000


def test_certify_text_table_iii(root, capsys):
    rc = main(["certify", "--samples", "1000", "--psi", "3", str(root / "scenarios" / "table_iii_nmpc_t.toml")])
    text = capsys.readouterr().out
    assert rc == 0 and "CERTIFIED (Theorem 1)" in text and "228.0702 I3" in text


def test_certify_failing_audit_exit_1(root, capsys):
    rc = main(["certify", "--samples", "1000", "--psi", "3", str(root / "scenarios" / "table_iii_nmpc_t_printed.toml")])
    assert rc == 1 and "AUDIT FAILED" in capsys.readouterr().out


def test_certify_bad_file_exit_2(tmp_path, capsys):
    p = tmp_path / "x.toml"
    p.write_text("scheme = 'u-nmpc'\n")
    assert main(["certify", str(p)]) == 2
    assert "missing keys" in capsys.readouterr().err


def test_console_script_help():
    r = subprocess.run([sys.executable, "-m", "thrust_nmpc.cli", "certify", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "--json" in r.stdout


def test_bad_arguments_exit_2_naming_the_argument(capsys, root):
    from clitools import cli
    for argv, words in [(["--samples", "0"], "argument --samples: 0 must be an integer >= 2"),
                        (["--samples", "-5"], "argument --samples: -5 must be an integer >= 2"),
                        (["--samples", "1e11"], "argument --samples: '1e11' is not an integer"),
                        (["--psi", "0"], "argument --psi: 0 must be an integer >= 1"),
                        (["--psi", "1e10"], "argument --psi: '1e10' is not an integer"),
                        (["--seed", "-1"], "argument --seed: -1 must be an integer >= 0"),
                        (["--seed", str(2**63)], "must be an integer >= 0 and <= 9223372036854775807"),
                        (["--seed", "0.5"], "argument --seed: '0.5' is not an integer")]:
        rc, _, err = cli(capsys, "certify", *argv, "table_iv_u_nmpc")
        assert rc == 2 and words in err, (argv, err)
    rc, _, err = cli(capsys, "certify", root / "scenarios")
    assert rc == 2 and "is a directory, not a TOML file" in err
    rc, _, err = cli(capsys, "certify", "table_iv_u_nmpc", "--samples", 10**11)
    assert rc == 2 and "--samples × --psi: 1,300,000,000,000 audited (state, yaw) pairs would need about" in err


def test_a_base_cycle_is_an_error(tmp_path, capsys):
    from clitools import cli, scenario_file
    scenario_file(tmp_path, "a.toml", 'base = "b.toml"\nN = 3\n')
    scenario_file(tmp_path, "b.toml", 'base = "a.toml"\n')
    scenario_file(tmp_path, "self.toml", 'base = "self.toml"\n')
    for f in ["a.toml", "self.toml"]:
        rc, _, err = cli(capsys, "certify", tmp_path / f)
        assert rc == 2 and "'base' files form a cycle" in err


def test_json_is_strict_json(capsys):
    """No NaN or Infinity in the JSON: a quantity that is not a finite number is null."""
    assert main(["certify", "--json", "--samples", "20", "--psi", "2", "flight_u_nmpc"]) in (0, 1)
    text = capsys.readouterr().out
    json.loads(text, parse_constant=lambda c: (_ for _ in ()).throw(AssertionError(f"{c} in the JSON")))
