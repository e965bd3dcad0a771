"""``make results`` (``tools/regenerate_results.py``): the one command that writes results/ — its
parts, the refusal to write truncated runs there, and the copy that leaves manifests and resumable
campaign parts behind.  (The full run is the lead's: minutes to hours.)"""
import importlib.util
import subprocess
import sys

import pytest
from clitools import ROOT

spec = importlib.util.spec_from_file_location("regenerate_results", ROOT / "tools" / "regenerate_results.py")
regen = importlib.util.module_from_spec(spec)
sys.modules["regenerate_results"] = regen          # its dataclasses look their module up
spec.loader.exec_module(regen)


def test_every_part_is_listed_with_its_command():
    r = subprocess.run([sys.executable, "tools/regenerate_results.py", "--list"], capture_output=True, text=True,
                       cwd=ROOT, timeout=60)
    assert r.returncode == 0
    for part in regen.PARTS:
        assert part.name in r.stdout
    assert "run all --mode rebuild" in r.stdout and "tune tables" in r.stdout and "run experiment --sweep" in r.stdout and "sweep" in r.stdout


def test_quick_runs_are_never_written_into_results():
    with pytest.raises(SystemExit) as e:
        regen.main(["--quick"])
    assert e.value.code == 2
    with pytest.raises(SystemExit):
        regen.main(["--quick", "--out", str(ROOT / "results")])


def test_the_copy_leaves_manifests_and_campaign_parts_behind(tmp_path):
    stage, dest = tmp_path / "stage", tmp_path / "dest"
    (stage / "robustness-campaign" / "parts").mkdir(parents=True)
    (stage / "sub").mkdir()
    for f in ["table_v.csv", "thrust_nmpc-manifest.json", "robustness-campaign/parts/p.parquet", "sub/fig.png"]:
        (stage / f).write_text("x")
    written = regen.copy_results(stage, dest)
    assert sorted(p.relative_to(dest).as_posix() for p in written) == ["sub/fig.png", "table_v.csv"]
    assert not (dest / "thrust_nmpc-manifest.json").exists() and not (dest / "robustness-campaign").exists()


def test_quick_forms_shorten_the_runs():
    cmd = regen.command_of(regen.BY_NAME["scenarios"], tmp := ROOT / "x", quick=True)
    assert cmd[-2:] == ["--steps", "3"] and str(tmp) in cmd
    stress = regen.command_of(regen.BY_NAME["stress"], ROOT / "x", quick=True)
    assert stress[stress.index("--states") + 1] == "4"
    assert regen.command_of(regen.BY_NAME["regions"], ROOT / "x", quick=True) is None
    assert regen.command_of(regen.BY_NAME["tables"], ROOT / "x", quick=True) == regen.command_of(
        regen.BY_NAME["tables"], ROOT / "x", quick=False)
