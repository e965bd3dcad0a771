"""What every command shares (``thrust_nmpc/cli/common.py``, ``startup.py``): output folders and
their manifest, ``--out`` that cannot be used, strict JSON, the argument types built on
``thrust_nmpc.checks``, memory-sized requests refused under ``ulimit -v``, Ctrl-C during start-up."""
import json
import math
import os
import subprocess
import sys

import pandas as pd
import pytest
from clitools import ROOT, cli, limited_memory, no_figures, sigint_default  # noqa: F401

from thrust_nmpc.cli import common
from thrust_nmpc.cli.run import main as scenarios_main
from thrust_nmpc.errors import ParameterError


# ---------------------------------------------------------------- output folders
def test_default_output_is_out_and_stale_files_are_listed(tmp_path, capsys, monkeypatch, no_figures):  # noqa: F811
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
    assert "/out/" in (ROOT / ".gitignore").read_text().split()


def test_an_out_that_cannot_be_used_is_refused_before_any_computation(tmp_path, capsys):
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


@pytest.mark.parametrize("argv", [["run", "4"], ["tune", "grid"], ["tune", "tables"], ["campaign", "roa", "1"],
                                  ["campaign", "rays", "1"], ["campaign", "montecarlo", "4"]])
def test_an_empty_out_is_refused_not_taken_for_the_default(tmp_path, capsys, argv, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, _, err = cli(capsys, *argv, "--out", "")
    assert rc == 2 and "argument --out: '' must be a non-empty string" in err
    assert not (tmp_path / "out").exists()
    with pytest.raises(ParameterError, match="--out '' must name a folder"):
        common.OutputDir("", "test")
    with pytest.raises(ParameterError, match="--out '' must name a file"):
        common.output_file("")


# ---------------------------------------------------------------- JSON that is JSON
def test_json_text_writes_null_for_nan_and_inf():
    import numpy as np
    obj = {"a": float("nan"), "b": [1.0, float("inf"), -float("inf")], "c": np.float64(2.5), "d": np.int64(3),
           "e": np.array([1.0, np.nan]), "f": np.bool_(True), "g": None, "h": "x"}
    text = common.json_text(obj)
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"a": None, "b": [1.0, None, None], "c": 2.5, "d": 3, "e": [1.0, None], "f": True,
                                "g": None, "h": "x"}


# ---------------------------------------------------------------- argument types
def test_argument_types_go_through_the_checks():
    import argparse
    assert common.positive_int("12") == 12 and common.positive_int("1_000") == 1000
    for bad, words in [("0", "must be an integer >= 1"), ("2.5", "is not an integer"), ("1e3", "is not an integer"),
                       ("", "is not an integer"), ("x", "is not an integer")]:
        with pytest.raises(argparse.ArgumentTypeError, match=words):
            common.positive_int(bad)
    assert common.finite_float("-1.5e-3") == -1.5e-3
    for bad, words in [("nan", "must be a finite number"), ("inf", "must be a finite number"),
                       ("1e309", "must be a finite number"), ("1+2j", "is not a number"), ("abc", "is not a number")]:
        with pytest.raises(argparse.ArgumentTypeError, match=words):
            common.finite_float(bad)
    with pytest.raises(argparse.ArgumentTypeError, match="must be a number > 0"):
        common.positive_float("0")
    assert common.seed_arg(str(2**63 - 1)) == 2**63 - 1
    for bad in ("-1", str(2**63), "1.0"):
        with pytest.raises(argparse.ArgumentTypeError):
            common.seed_arg(bad)
    with pytest.raises(argparse.ArgumentTypeError, match="would need about"):
        common.size_arg(1024, "things")(str(10**15))
    assert common.float_in(-math.pi, math.pi)("3.14") == 3.14
    with pytest.raises(argparse.ArgumentTypeError, match="<= 3.14159"):
        common.float_in(-math.pi, math.pi)("3.2")


# ---------------------------------------------------------------- huge requests under a memory limit
LIMIT = 2 * 2**30          # ulimit -v 2 GiB: enough to import the package, never for the requests below
HUGE = [
    ["certify", "table_iv_u_nmpc", "--samples", "100000000000"],
    ["tune", "horizon", "table_iv_u_nmpc", "--N", "100000"],
    ["tune", "grid", "--k1", "-1.6", "-0.1", "100", "--k2", "-1.6", "-0.1", "100", "--m2", "1", "6", "100",
     "--m3", "-2", "2", "100", "--out", "{out}/g.csv"],
    ["campaign", "roa", "1", "--grid", "100000x100000", "--out", "{out}"],
    ["run", "4", "--steps", "10000000000", "--out", "{out}"],
]
UNDER_LIMIT = """
import contextlib, io, json, sys
from thrust_nmpc.cli import main
out = []
for argv in json.loads(sys.argv[1]):
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            rc = main(argv)
        except SystemExit as exc:
            rc = exc.code
    out.append([rc, err.getvalue()])
print(json.dumps(out))
"""


def test_a_huge_request_fails_fast_with_exit_2_under_ulimit(tmp_path):
    """Under ``ulimit -v`` (an address-space limit) each request is refused with exit 2 and a
    message naming the memory it would need — never a MemoryError traceback, never the kernel's
    kill (one process runs the five commands: the limit holds for all of them)."""
    argvs = [[a.format(out=tmp_path / "o") for a in argv] for argv in HUGE]
    r = subprocess.run([sys.executable, "-c", UNDER_LIMIT, json.dumps(argvs)], capture_output=True, text=True,
                       timeout=300, preexec_fn=limited_memory(LIMIT), cwd=ROOT)
    assert r.returncode == 0, r.stderr[-3000:]
    for argv, (rc, err) in zip(HUGE, json.loads(r.stdout)):
        assert rc == 2, (argv, err[-2000:])
        assert "would need about" in err and "ask for fewer" in err and "Traceback" not in err, (argv, err[-2000:])


# ---------------------------------------------------------------- Ctrl-C while the command starts
START_UP_INTERRUPT = """
import builtins, sys
real = builtins.__import__
def imp(name, *a, **k):
    if name == {target!r} or name.startswith({target!r} + "."):
        raise KeyboardInterrupt                    # what a Ctrl-C during this import does
    return real(name, *a, **k)
builtins.__import__ = imp
from {entry} import main
sys.exit(main({argv!r}))
"""


@pytest.mark.parametrize("entry,target", [("thrust_nmpc.cli", "numpy"), ("thrust_nmpc.cli", "pandas"),
                                          ("thrust_nmpc.scenarios", "numpy"), ("thrust_nmpc.cli", "argparse")])
def test_ctrl_c_during_the_start_up_imports_is_one_line_and_exit_130(tmp_path, entry, target):
    """A Ctrl-C while the command imports its modules (numpy, pandas, ...: the start-up takes a
    second) ends with exit 130 and one line, never a KeyboardInterrupt traceback; importing the
    entry points themselves imports none of those."""
    argv = (["run"] if entry == "thrust_nmpc.cli" else []) + ["4", "--steps", "2", "--out", str(tmp_path)]
    code = START_UP_INTERRUPT.format(target=target, entry=entry, argv=argv)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       preexec_fn=sigint_default, cwd=ROOT)
    assert r.returncode == 130, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "interrupted" in r.stderr


def test_the_entry_points_import_nothing_heavy():
    code = ("import sys\nimport thrust_nmpc.cli, thrust_nmpc.scenarios, thrust_nmpc.cli.run\n"
            "heavy = [m for m in ('numpy', 'pandas', 'pyomo', 'scipy', 'matplotlib') if m in sys.modules]\n"
            "print(heavy)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT,
                       env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"})
    assert r.returncode == 0 and r.stdout.strip() == "[]", r.stdout + r.stderr
