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
