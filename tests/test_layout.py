"""The package's architecture: no import cycles, no Pyomo behind ``import thrust_nmpc`` or
``certify``, packaged data found from an installed wheel, installable with a fresh venv's pip."""
import ast
import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from sources import parse

PKG = Path(__file__).resolve().parents[1] / "thrust_nmpc"


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in PKG.rglob("*.py")}


def _resolve(mod: str, is_pkg: bool, level: int, name: str | None) -> str:
    if level == 0:
        return name or ""
    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([name] if name else []))


def _import_graph() -> dict[str, set[str]]:
    """Edges mod -> imported thrust_nmpc module, for every import statement (module level and inside
    functions); ``from pkg import name`` counts as an import of the submodule ``pkg.name`` when it
    exists, else of ``pkg``."""
    mods = _modules()
    graph = {}
    for mod, path in mods.items():
        is_pkg = path.name == "__init__.py"
        edges = set()
        for node in ast.walk(parse(path)):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(mod, is_pkg, node.level, node.module)
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
            else:
                continue
            edges |= {t for t in targets if t.split(".")[0] == "thrust_nmpc" and t in mods and t != mod}
        graph[mod] = edges
    return graph


def test_no_import_cycles():
    graph = _import_graph()
    state, stack, cycles = {}, [], []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for n in graph.get(m, ()):
            if state.get(n) == 1:
                cycles.append(stack[stack.index(n):] + [n])
            elif n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in graph:
        if m not in state:
            visit(m)
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_internal_modules_do_not_import_facades():
    """Only the package facades re-export; modules import the module that defines a name."""
    graph = _import_graph()
    facades = {m for m, p in _modules().items() if p.name == "__init__.py"}
    offenders = {m: sorted(graph[m] & facades) for m, p in _modules().items()
                 if p.name != "__init__.py" and p.name != "__main__.py" and graph[m] & facades}
    assert not offenders, offenders


def test_subpackages_show_the_architecture():
    subs = {p.name for p in PKG.iterdir() if (p / "__init__.py").exists()}
    assert {"model", "certificates", "nmpc", "simulation", "io", "reports", "cli", "analysis"} <= subs
    flat = sorted(p.name for p in PKG.glob("*.py"))
    assert flat == ["__init__.py", "__main__.py", "_lazy.py", "checks.py", "errors.py", "linalg.py", "scenarios.py"]
    import thrust_nmpc
    for name in thrust_nmpc.__all__:
        assert getattr(thrust_nmpc, name) is not None


def _run(code: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=cwd, timeout=300)


def test_import_and_certify_load_no_pyomo(root):
    code = ("import sys, thrust_nmpc\n"
            "from thrust_nmpc import Vehicle, certify, load_spec, ControllerSettings\n"
            "assert not [m for m in sys.modules if m.startswith(('pyomo', 'cyipopt', 'casadi'))], 'import'\n"
            "from thrust_nmpc.cli import main\n"
            f"rc = main(['certify', '--samples', '200', '--psi', '3', {str(root / 'scenarios' / 'table_iv_u_nmpc.toml')!r}])\n"
            "bad = [m for m in sys.modules if m.startswith(('pyomo', 'cyipopt', 'casadi'))]\n"
            "assert rc == 0 and not bad, (rc, bad[:5])\n")
    r = _run(code)
    assert r.returncode == 0, r.stderr[-3000:]


@pytest.mark.parametrize("cls", ["Design", "ControllerSpec", "Ellipsoid", "SolveResult", "HorizonCertificate",
                                 "Scenario", "StateConstraints", "FeedbackGains"])
def test_array_dataclasses_compare_by_identity(table_iv, cls):
    """Frozen dataclasses holding arrays use eq=False: ``a == b`` is identity, it never raises."""
    from thrust_nmpc.certificates import horizon_certificate
    from thrust_nmpc.nmpc import SolveResult, StateConstraints
    from thrust_nmpc.simulation import Scenario
    make = {
        "Design": lambda: table_iv, "ControllerSpec": lambda: table_iv.spec,
        "Ellipsoid": lambda: table_iv.terminal_set,
        "SolveResult": lambda: SolveResult(True, "optimal", 1, np.zeros((2, 3)), np.zeros((3, 6)), value=0.0),
        "HorizonCertificate": lambda: horizon_certificate(table_iv.spec.replace(N=12)),
        "Scenario": lambda: Scenario("s", table_iv, np.zeros(6)),
        "StateConstraints": lambda: StateConstraints(np.eye(6), np.ones(6)),
        "FeedbackGains": lambda: table_iv.spec.gains,
    }[cls]
    a, b = make(), make()
    assert (a == a) and (a != b or a is b)


def test_base_cycle_and_packaged_names(tmp_path):
    from thrust_nmpc.errors import ParameterError
    from thrust_nmpc.io import load_spec, read_toml
    (tmp_path / "a.toml").write_text('base = "b.toml"\nN = 3\n')
    (tmp_path / "b.toml").write_text('base = "a.toml"\nN = 4\n')
    with pytest.raises(ParameterError, match=r"'base' files form a cycle: .*a\.toml -> .*b\.toml -> .*a\.toml"):
        read_toml(tmp_path / "a.toml")
    (tmp_path / "self.toml").write_text('base = "self.toml"\n')
    with pytest.raises(ParameterError, match="cycle"):
        read_toml(tmp_path / "self.toml")
    # a user's file anywhere can start from a packaged design and name a packaged vehicle
    (tmp_path / "mine.toml").write_text('base = "table_iv_u_nmpc.toml"\nvehicle = "crazyflie2"\nN = 12\n')
    s = load_spec(tmp_path / "mine.toml")
    assert s.N == 12 and s.vehicle.name == "Crazyflie 2.0"
    (tmp_path / "bad.toml").write_text('base = "no_such_design.toml"\n')
    with pytest.raises(ParameterError, match="base='no_such_design.toml' names no file"):
        read_toml(tmp_path / "bad.toml")


def test_wheel_installs_and_runs_outside_the_repo(tmp_path, root):
    """A wheel built from the repo, installed into a fresh venv outside it, finds its packaged data:
    ``thrust-nmpc certify`` on a packaged design and ``thrust-nmpc run 4 --steps 2`` elsewhere."""
    wheels = tmp_path / "wheels"
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                        "-w", str(wheels), str(root)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    whl = next(wheels.glob("thrust_nmpc-*.whl"))
    venv = tmp_path / "venv"
    # a venv without a pip of its own (ensurepip takes seconds): the test environment's pip, which
    # tools/setup_env.sh leaves at the version a fresh venv gets, installs into it (pip --python)
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=300)
    py = venv / "bin" / "python"
    _check_pip_accepts_dependencies(py, tmp_path, root)
    r = subprocess.run(_pip(py) + ["install", "-q", "--no-deps", "--no-index", str(whl)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    # the dependencies come from the test environment (a plain path entry: its editable hooks stay off)
    site = next((venv / "lib").glob("python*/site-packages"))
    deps = next(p for p in sys.path if p.endswith("site-packages") and Path(p, "numpy").exists())
    (site / "zz_deps.pth").write_text(deps + "\n")
    work = tmp_path / "elsewhere"
    work.mkdir()
    where = subprocess.run([str(py), "-c", "import thrust_nmpc; print(thrust_nmpc.__file__)"], cwd=work,
                           capture_output=True, text=True, timeout=120)
    assert str(venv) in where.stdout, where.stdout + where.stderr
    exe = venv / "bin" / "thrust-nmpc"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    c = subprocess.run([str(exe), "certify", "table_iv_u_nmpc", "--samples", "200", "--psi", "3", "--json"],
                       cwd=work, capture_output=True, text=True, timeout=300, env=env)
    assert c.returncode == 0, c.stderr[-3000:]
    assert json.loads(c.stdout)["N_min"] == 152
    run = subprocess.run([str(exe), "run", "4", "--steps", "2", "--out", "o", "--quiet"], cwd=work,
                         capture_output=True, text=True, timeout=300, env=env)
    assert run.returncode == 0, run.stderr[-3000:]
    assert (work / "o" / "scenario4.csv").exists() and (work / "o" / "table_v.md").exists()


def _fake_wheel(folder: Path, name: str, version: str) -> None:
    """A minimal valid wheel of ``name`` ``version`` (for pip's resolver, offline)."""
    import zipfile
    dist = f"{name.replace('-', '_')}-{version}"
    files = {f"{dist}.dist-info/METADATA": f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n",
             f"{dist}.dist-info/WHEEL": "Wheel-Version: 1.0\nGenerator: test\nRoot-Is-Purelib: true\nTag: py3-none-any\n"}
    files[f"{dist}.dist-info/RECORD"] = "".join(f"{k},,\n" for k in files) + f"{dist}.dist-info/RECORD,,\n"
    with zipfile.ZipFile(folder / f"{dist}-py3-none-any.whl", "w") as z:
        for k, v in files.items():
            z.writestr(k, v)


def _pip(py: Path) -> list[str]:
    """pip acting on the environment of the interpreter ``py`` (the test environment's pip)."""
    return [sys.executable, "-m", "pip", "--python", str(py)]


def _check_pip_accepts_dependencies(py: Path, tmp_path: Path, root: Path) -> None:
    """The pip a fresh venv gets (23.x for Python 3.11) resolves our cyipopt-wheels specifier against an
    index whose only release is 1.7.0.dev0 (as PyPI's), and refuses the old ``>=1.5``."""
    from packaging.requirements import Requirement
    index = tmp_path / "index"
    index.mkdir()
    _fake_wheel(index, "cyipopt-wheels", "1.7.0.dev0")
    deps = tomllib.loads((root / "pyproject.toml").read_text())["project"]["dependencies"]
    ours = next(d for d in deps if Requirement(d).name == "cyipopt-wheels")
    pip = _pip(py) + ["install", "--dry-run", "--no-deps", "--no-index", "--find-links", str(index)]
    version = subprocess.run(_pip(py) + ["--version"], capture_output=True, text=True).stdout
    ok = subprocess.run(pip + [ours], capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, (version, ok.stdout + ok.stderr)
    old = subprocess.run(pip + ["cyipopt-wheels>=1.5"], capture_output=True, text=True, timeout=120)
    if version.startswith("pip 23."):
        assert old.returncode != 0 and "No matching distribution" in old.stderr, (version, old.stderr)
