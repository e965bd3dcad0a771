"""Property-based fuzz of what a user hands the package: design files, scenario files (random keys,
types, shapes and values, written as TOML), command lines, every numeric argument at its extremes
(sizes, seeds, int64 and float overflow, non-real spellings), scheduler addresses (malformed, a
closed loopback port, loopback servers that are not Dask's; nothing off this machine), and
non-real values handed to the library.  Every case ends with exit code 0, 1 or 2 and a message —
never a traceback, never another exception.  Derandomised: the same cases every run."""
import json
import math
import os
import tempfile
from pathlib import Path

import pytest
from clitools import SilentServer, closed_port, no_figures  # noqa: F401  (no_figures: a fixture)
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from thrust_nmpc.cli import main
from thrust_nmpc.errors import ThrustNMPCError
from thrust_nmpc.io.designs import DESIGN_KEYS
from thrust_nmpc.io.scenario_files import SCENARIO_KEYS, load_scenario

FUZZ_SCALE = float(os.environ.get("THRUST_NMPC_FUZZ_SCALE", "1"))


def fuzz(n: int):
    """Reproducible examples (derandomized), no deadline (solves), ``n`` of them — times the
    environment's ``THRUST_NMPC_FUZZ_SCALE`` (default 1; e.g. 10 for a long fuzz run)."""
    return settings(max_examples=max(1, round(n * FUZZ_SCALE)), deadline=None, derandomize=True, suppress_health_check=list(HealthCheck),
                    database=None)


# ---------------------------------------------------------------- a small TOML writer (tomllib only reads)
def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def toml_text(d: dict) -> str:
    return "".join(f"{json.dumps(k)} = {toml_value(v)}\n" for k, v in d.items())


# ---------------------------------------------------------------- value strategies
numbers = st.one_of(st.integers(-5, 60), st.floats(allow_nan=True, allow_infinity=True, width=64),
                    st.sampled_from([0, 1, -1, 0.5, 1e-12, 1e12, 2 ** 40, 1.0875, 10.0]))
scalars = st.one_of(numbers, st.booleans(), st.text(max_size=8),
                    st.sampled_from(["u-nmpc", "nmpc-t", "local", "crazyflie2", "table_iv_u_nmpc.toml",
                                     "persistent", "rebuild", "shift", "cyipopt", "casadi_fatrop"]))
shaped = st.one_of(st.lists(numbers, max_size=7),
                   st.lists(st.lists(numbers, min_size=1, max_size=6), min_size=1, max_size=6),
                   st.lists(scalars, max_size=3))
values = st.one_of(scalars, shaped, st.dictionaries(st.text(max_size=6), scalars, max_size=3))
#: per key, values of the right kind that are often admissible: the fuzz also reaches the solvers
f = st.floats
PLAUSIBLE = {
    "Q": st.one_of(f(0.1, 5), st.lists(f(0.1, 5), min_size=6, max_size=6)), "R": f(0.0, 0.5),
    "U": st.one_of(f(0.1, 1.2), st.lists(f(0.1, 1.2), min_size=3, max_size=3)),
    "K1": st.one_of(f(-2.5, 0.2), st.lists(f(-2, -0.1), min_size=3, max_size=3)), "K2": f(-2.5, 0.2),
    "M": st.one_of(f(0.5, 30), st.lists(st.lists(f(-2, 8), min_size=2, max_size=2), min_size=2, max_size=2)),
    "N": st.one_of(st.integers(-1, 8), st.integers(100, 300)), "delta": f(0.01, 20), "scheme": st.sampled_from(["u-nmpc", "nmpc-t"]),
    "P": st.lists(st.lists(f(-5, 30), min_size=2, max_size=2), min_size=2, max_size=2),
    "x0": st.lists(f(-6, 6), min_size=6, max_size=6), "psi": f(-4, 4), "steps": st.integers(-1, 5),
    "controller": st.sampled_from(["u-nmpc", "nmpc-t", "local"]), "delay_compensation": st.booleans(),
    # [settings]
    "law": st.sampled_from(["nmpc", "local"]), "mode": st.sampled_from(["rebuild", "persistent"]),
    "solver": st.sampled_from(["cyipopt", "casadi_ipopt", "casadi_fatrop", "ripopt"]),
    "solver_options": st.dictionaries(st.sampled_from(["tol", "max_iter", "fatrop.tol", "mu_init", "nosuch"]),
                                      st.one_of(f(1e-12, 1), st.integers(0, 40), st.just("abc")), max_size=2),
    "on_failure": st.sampled_from(["raise", "local", "shift"]), "input_tolerance": f(0, 1e-6),
    "horizon": st.integers(1, 6), "restarts": st.integers(0, 3),
    # [plant]; [state_constraints]
    "tau_roll": f(0, 0.3), "gain_thrust": f(0.5, 1.5), "delay_steps": st.integers(0, 2),
    "yaw_model": st.sampled_from(["constant", "random_walk", "sinusoid"]), "yaw_rate_std": f(0, 0.1),
    "noise_std": st.lists(f(0, 0.02), min_size=3, max_size=3), "seed": st.integers(0, 5),
    "lower": st.lists(st.one_of(f(-10, -0.01), st.just(-math.inf)), min_size=6, max_size=6),
    "upper": st.lists(st.one_of(f(0.01, 10), st.just(math.inf)), min_size=6, max_size=6),
}

DESIGN = {"scheme": "u-nmpc", "vehicle": "crazyflie2", "Q": 1.0, "R": 0.01, "U": 1.0875, "K1": -1.2, "K2": -0.8,
          "M": 1.0, "N": 160}
design_keys = st.sampled_from(sorted(DESIGN_KEYS) + ["base", "foo", "q", "n"])


@st.composite
def mutated(draw, base: dict, keys, nested: dict | None = None):
    """``base`` with one to three changes: a key set to an arbitrary value, a key set to a value of
    its kind (:data:`PLAUSIBLE`), a key removed, or (``nested``) a sub-table's key set."""
    d = json.loads(json.dumps(base))

    def value(key):
        return draw(PLAUSIBLE[key]) if key in PLAUSIBLE and draw(st.integers(0, 3)) else draw(values)

    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["set", "del"] + (["nested", "nested"] if nested else ["set"])))
        if op == "set":
            k = draw(keys)
            d[k] = value(k)
        elif op == "del" and d:
            d.pop(draw(st.sampled_from(sorted(d))))
        elif op == "nested":
            name = draw(st.sampled_from(sorted(nested)))
            table = d.get(name) if isinstance(d.get(name), dict) else {}
            k = draw(st.sampled_from(nested[name]))
            table[k] = value(k)
            d[name] = table
    return d


def run_cli(argv, capsys):
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:              # argparse
        rc = exc.code
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err, err[-3000:]
    assert rc in (0, 1, 2), (rc, argv, err[-2000:])
    if rc == 2:
        assert "error:" in err, err
    else:
        assert (out + err).strip(), "no message"
    return rc


_TMP = Path(tempfile.mkdtemp(prefix="thrust_nmpc_fuzz_"))


def write(name: str, d: dict) -> Path:
    p = _TMP / name
    p.write_text(toml_text(d))
    return p


# ---------------------------------------------------------------- design files -> certify
@fuzz(100)
@given(mutated(DESIGN, design_keys))
def test_fuzz_design_files(capsys, d):
    path = write("design.toml", d)
    event(f"exit {run_cli(['certify', '--samples', 2, '--psi', 1, path], capsys)}")


# ---------------------------------------------------------------- scenario files -> load, then run one step
SCENARIO = {"name": "fuzz", "controller": "u-nmpc", "x0": [0.0, 0.15, -0.1, 0.0, 0.0, 0.0], "psi": 0.0, "steps": 2,
            "design": {"base": "table_iv_u_nmpc.toml", "N": 3}}
NESTED = {"design": sorted(DESIGN_KEYS) + ["base"],
          "settings": ["law", "solver", "mode", "solver_options", "on_failure", "input_tolerance", "delay_steps",
                       "horizon", "restarts", "foo"],
          "plant": ["tau_roll", "gain_thrust", "delay_steps", "yaw_model", "yaw_rate_std", "noise_std", "seed",
                    "foo"],
          "state_constraints": ["lower", "upper", "foo"],
          "paper": ["convergence_s", "compute_mean_ms", "foo"]}
scenario_keys = st.sampled_from(sorted(SCENARIO_KEYS) + ["foo", "base"])


def _small(d: dict) -> bool:
    """Keep the runs short: horizons and steps a fuzz case may ask for are bounded here."""
    des = d.get("design") if isinstance(d.get("design"), dict) else {}
    sett = d.get("settings") if isinstance(d.get("settings"), dict) else {}
    for v in (des.get("N", 3), sett.get("horizon", 3), sett.get("restarts", 0)):
        if isinstance(v, int) and not isinstance(v, bool) and v > 12:
            return False
    return True


@fuzz(40)
@given(mutated(SCENARIO, scenario_keys, NESTED).filter(_small))
def test_fuzz_scenario_files(capsys, no_figures, d):
    path = write("scenario.toml", d)
    try:
        load_scenario(path)
    except ThrustNMPCError:
        pass                                   # a clear error; anything else fails the test
    event(f"exit {run_cli(['run', path, '--steps', 1, '--out', _TMP / 'out', '--quiet', '--no-variant'], capsys)}")


# ---------------------------------------------------------------- command lines
WORDS = ["0", "1", "-1", "2", "3", "-5", "0.5", "-0.1", "nan", "inf", "abc", "", "1e-9", "5", "-1.3"]
NUM = st.sampled_from(WORDS)
OPTIONS = {   # option -> strategy of its argument list (plausible and not)
    ("certify",): {"--json": st.just([]), "--no-audit": st.just([]), "--seed": st.lists(NUM, max_size=1),
                   "--samples": st.lists(st.sampled_from(["2", "5", "0", "-5", "x"]), max_size=1),
                   "--psi": st.lists(st.sampled_from(["1", "3", "0", "nan"]), max_size=1)},
    ("tune", "grid"): {**{f"--{n}": st.lists(NUM, min_size=2, max_size=3).map(lambda v: v + ["2"])
                          for n in ("k1", "k2", "m2", "m3")},
                       "--q": st.lists(NUM, max_size=1), "--R": st.lists(NUM, max_size=1),
                       "--U": st.lists(st.sampled_from(["1.0875", "0.5", "5", "0", "-1", "nan"]), max_size=1),
                       "--top": st.lists(NUM, max_size=1)},
    ("tune", "horizon"): {"--delta": st.lists(st.sampled_from(["exact", "eq34", "prop1", "x"]), max_size=1),
                          "--N": st.lists(st.sampled_from(["2", "5", "12", "0", "1", "-3", "x"]), max_size=1),
                          "--json": st.just([]), "--x0": st.lists(NUM, min_size=5, max_size=7)},
    ("run",): {"--steps": st.lists(st.sampled_from(["1", "2", "0", "-5", "2.5"]), max_size=1),
               "--mode": st.lists(st.sampled_from(["rebuild", "persistent", "fast"]), max_size=1),
               "--solver": st.lists(st.sampled_from(["cyipopt", "casadi_ipopt", "casadi_fatrop", "ripopt", "nope"]),
                                    max_size=1),
               "--solver-option": st.lists(st.sampled_from(["tol=1e-8", "max_iter=abc", "nosuch=1", "fatrop.tol=1e-9",
                                                            "tol", "=3", "max_iter=0"]), max_size=1),
               "--on-failure": st.lists(st.sampled_from(["stop", "local", "shift", "never"]), max_size=1),
               "--quiet": st.just([]), "--no-variant": st.just([]), "--delay-compensation": st.just([]),
               "--no-delay-compensation": st.just([])},
}
POSITIONAL = {("certify",): ["table_iv_u_nmpc", "table_iii_nmpc_t", "scenarios", "nosuchfile.toml", "3"],
              ("tune", "grid"): [], ("tune", "horizon"): ["table_iv_u_nmpc", "table_iii_nmpc_t", "nosuch"],
              ("run",): ["4", "3", "7", "scenario4", "experiment"]}


@st.composite
def command_lines(draw):
    cmd = draw(st.sampled_from(sorted(OPTIONS)))
    argv = list(cmd)
    if POSITIONAL[cmd]:
        argv += draw(st.lists(st.sampled_from(POSITIONAL[cmd]), max_size=2))
    for opt in draw(st.lists(st.sampled_from(sorted(OPTIONS[cmd])), max_size=4)):
        argv += [opt] + draw(OPTIONS[cmd][opt])
    if draw(st.booleans()):
        argv.insert(draw(st.integers(len(cmd), len(argv))), draw(NUM))     # a stray token
    # bounded cost: small grids, few samples, short runs, outputs in the fuzz folder
    if cmd == ("certify",) and "--samples" not in argv:
        argv += ["--samples", "2", "--psi", "1"]
    if cmd == ("run",):
        argv += ["--steps", "1", "--out", str(_TMP / "r")]
    if cmd == ("tune", "grid"):
        for n in ("k1", "k2", "m2", "m3"):
            if f"--{n}" not in argv:
                argv += [f"--{n}", *{"k1": ["-1.3", "-1.1"], "k2": ["-1.0", "-0.8"], "m2": ["1", "2"], "m3": ["0", "0.5"]}[n], "2"]
        argv += ["--out", str(_TMP / "g.csv")]
    return argv


@fuzz(40)
@given(command_lines())
def test_fuzz_command_lines(capsys, no_figures, argv):
    event(f"exit {run_cli(argv, capsys)}")


@pytest.mark.parametrize("argv", [["run"], ["tune"], ["certify"], [], ["frobnicate"], ["run", "--steps"]])
def test_incomplete_command_lines(capsys, argv):
    assert run_cli(argv, capsys) == 2


# ---------------------------------------------------------------- gains near the limits of (26)
_mag = st.one_of(st.floats(1e-300, 1e-3), st.floats(1e-3, 40), st.floats(19.0, 20.0))


@fuzz(150)
@given(_mag, _mag, st.one_of(st.floats(1e-300, 1e-6), st.floats(0.01, 1e6)))
def test_fuzz_degenerate_gains(a, b, m):
    """K1 = −a, K2 = −b and M = m I anywhere (found by this fuzz: K1 = −6.8e−279 overflowed γ2):
    every certificate quantity is finite, or a ParameterError says the design is degenerate."""
    from thrust_nmpc.certificates.design import certify
    from thrust_nmpc.io import load_spec
    from thrust_nmpc.model.local_controller import FeedbackGains
    try:
        d = certify(load_spec("table_iv_u_nmpc").replace(gains=FeedbackGains(-a, -b), M=m))
    except ThrustNMPCError as exc:
        event("clear error")
        assert "K1=" in str(exc) or "K2" in str(exc) or "M" in str(exc)
        return
    event("certificate")
    assert all(math.isfinite(v) for v in (d.c, d.gamma, d.gamma2, d.N0, d.delta, d.rho))


# ---------------------------------------------------------------- what the fuzz found, kept as plain cases
@pytest.mark.parametrize("extra,words", [
    ({"design": {"base": "table_iv_u_nmpc.toml", "N": 3, "K1": -6.844954836732937e-279}}, "numerically degenerate"),
    ({"plant": {"seed": 2.5}}, "seed=2.5 must be an integer >= 0"),
    ({"plant": {"seed": -1}}, "seed=-1 must be an integer >= 0"),
    ({"plant": {"noise_std": "abc"}}, "[plant]"),
    ({"plant": {"noise_std": [0.1, 0.2]}}, "[plant]"),
    ({"plant": {"rtol": 0}}, "[plant]: rtol=0.0 must be a number > 0"),
    ({"plant": {"yaw_model": "local"}}, "[plant]: yaw_model='local' is not one of"),
])
def test_fuzz_findings(capsys, no_figures, extra, words):
    path = write("finding.toml", {**SCENARIO, **extra})
    assert run_cli(["run", path, "--steps", 1, "--out", _TMP / "f", "--quiet"], capsys) == 2
    try:
        load_scenario(path)
    except ThrustNMPCError as exc:
        assert words in str(exc), str(exc)
    else:
        raise AssertionError("accepted")


# ---------------------------------------------------------------- numeric arguments at their extremes
#: integers at and past every bound (seeds, sizes, int64 and float overflow), numbers that are not
#: finite or not real, spellings Python's int() and float() accept (underscores, other scripts' digits)
EXTREMES = ["0", "1", "2", "-1", "-0", "3.0", "2.5", "1e3", "1e11", "1e308", "1e309", "-1e309", "nan", "inf", "-inf",
            "9223372036854775807", "9223372036854775808", "-9223372036854775809", "1" + "0" * 30, "1_0", " 2 ",
            "0x10", "1+2j", "2j", "١", "２", "", "abc", "+3", "--2"]
#: one numeric slot per template ({}), everything else small: a valid value runs for a moment
TEMPLATES = [
    ["certify", "table_iv_u_nmpc", "--samples", "{}", "--psi", "1"],
    ["certify", "table_iv_u_nmpc", "--samples", "2", "--psi", "{}"],
    ["certify", "table_iv_u_nmpc", "--samples", "2", "--psi", "1", "--seed", "{}"],
    ["tune", "horizon", "table_iv_u_nmpc", "--N", "{}"],
    ["tune", "horizon", "table_iv_u_nmpc", "--N", "3", "--x0", "0", "0.1", "{}", "0", "0", "0"],
    ["tune", "grid", "--k1", "-1.3", "-1.1", "{}", "--k2", "-1.0", "-0.8", "2", "--m2", "1", "2", "2", "--m3", "0",
     "0.5", "2", "--out", "{tmp}/g.csv"],
    ["tune", "grid", "--k1", "-1.3", "{}", "2", "--k2", "-1.0", "-0.8", "2", "--m2", "1", "2", "2", "--m3", "0",
     "0.5", "2", "--out", "{tmp}/g.csv"],
    ["tune", "grid", "--q", "{}", "--k1", "-1.3", "-1.1", "2", "--k2", "-1.0", "-0.8", "2", "--m2", "1", "2", "2",
     "--m3", "0", "0.5", "2", "--out", "{tmp}/g.csv"],
    ["tune", "grid", "--top", "{}", "--k1", "-1.3", "-1.1", "2", "--k2", "-1.0", "-0.8", "2", "--m2", "1", "2", "2",
     "--m3", "0", "0.5", "2", "--out", "{tmp}/g.csv"],
    ["tune", "optimize", "--horizon", "{}", "--q-max", "0.5", "--optimize-q"],       # refused before optimising
    ["run", "4", "--steps", "{}", "--out", "{tmp}/r", "--quiet"],
    ["campaign", "roa", "1", "--grid", "{}x2", "{sched}", "--out", "{tmp}/roa", "--restart"],
    ["campaign", "roa", "1", "--grid", "2x2", "--psi", "{}", "{sched}", "--out", "{tmp}/roa", "--restart"],
    ["campaign", "rays", "1", "--directions", "1", "--seed", "{}", "--r-max", "0.05", "--ray-tol", "0.05", "{sched}",
     "--out", "{tmp}/rays", "--restart"],
    ["campaign", "rays", "1", "--directions", "1", "--r-max", "{}", "--ray-tol", "0.5", "{sched}", "--out",
     "{tmp}/rays", "--restart"],
    ["campaign", "montecarlo", "4", "--samples", "{}", "--steps", "2", "{sched}", "--out", "{tmp}/mc", "--restart"],
    ["campaign", "montecarlo", "4", "--samples", "1", "--seed", "{}", "--steps", "2", "{sched}", "--out", "{tmp}/mc",
     "--restart"],
    ["campaign", "roa", "1", "--grid", "2x2", "--workers", "{}", "--out", "{tmp}/w"],  # refused, or a scheduler below
]
#: where a valid value would make a long run (V_N solved at N_min = 152; rays searched far): a
#: valid value is replaced there by one of the same kind that stays short (the argument's checks are
#: the same; what the run does with such values is tested elsewhere)
_SHORT = {4: "nan", 14: "0.05"}


def _finite(value: str) -> bool:
    try:
        return math.isfinite(float(value))
    except ValueError:
        return False


def _expand(template, value, sched):
    out = []
    for a in template:
        if a == "{sched}":
            out += ["--scheduler", sched, "--quiet"]
        else:
            out.append(a.replace("{}", value).replace("{tmp}", str(_TMP)))
    return out


@fuzz(36)
@given(st.integers(0, len(TEMPLATES) - 1), st.sampled_from(EXTREMES))
def test_fuzz_numeric_arguments_at_their_extremes(capsys, no_figures, dask_client, i, value):
    """Every numeric argument at and past its bounds: exit 0, 1 or 2 with a message, never a
    traceback, an OverflowError or an allocation the machine cannot make (a huge size is refused
    naming the memory it would need)."""
    if i in _SHORT and _finite(value):
        value = _SHORT[i] if i != 14 or not 0 < float(value) <= 0.1 else value
    argv = _expand(TEMPLATES[i], value, dask_client.scheduler.address)
    if "--workers" in argv:                    # never start a LocalCluster here: only refusals
        try:
            from thrust_nmpc.cli.common import positive_int
            positive_int(value)
            argv += ["--scheduler", dask_client.scheduler.address, "--quiet"]
        except Exception:
            pass
    rc = run_cli(argv, capsys)
    event(f"{TEMPLATES[i][0]} {TEMPLATES[i][1]}: exit {rc}")


# ---------------------------------------------------------------- scheduler addresses (this machine only)
@pytest.fixture(scope="module")
def loopback():
    """Ports on this machine: closed, served by a silent server, served by a non-Dask one."""
    silent, http = SilentServer(), SilentServer(b"HTTP/1.1 400 Bad Request\r\n\r\n")
    yield {"closed": closed_port(), "silent": silent.port, "http": http.port}
    silent.close()
    http.close()


ADDRESSES = st.one_of(
    st.sampled_from(["notanaddress", "tcp://", "tcp://127.0.0.1", "tcp://127.0.0.1:", "tcp://127.0.0.1:0",
                     "tcp://127.0.0.1:65536", "tcp://127.0.0.1:-1", "tcp://:8786", "127.0.0.1:abc", "udp://127.0.0.1:1",
                     "tcp://no-such-host.invalid:8786", "tcp://[::1", " ", "tcp://127.0.0.1:8786/extra",
                     "{closed}", "{silent}", "{http}", "{dask}"]),
    st.text(max_size=12))


def _scheduler_case(capsys, monkeypatch, dask_client, loopback, address):
    from thrust_nmpc.campaigns import engine
    monkeypatch.setattr(engine, "PROBE_TIMEOUT_S", 0.5)
    address = {"{closed}": f"tcp://127.0.0.1:{loopback['closed']}", "{silent}": f"tcp://127.0.0.1:{loopback['silent']}",
               "{http}": f"tcp://127.0.0.1:{loopback['http']}", "{dask}": dask_client.scheduler.address}.get(address, address)
    if address.startswith("-"):
        address = " " + address                # argparse would take it for an option
    rc = run_cli(["campaign", "montecarlo", "4", "--samples", "1", "--steps", "2", "--scheduler", address, "--quiet",
                  "--out", _TMP / "sched", "--restart"], capsys)
    assert rc == (0 if address == dask_client.scheduler.address else 2), (address, rc)
    return rc


@fuzz(25)
@given(ADDRESSES)
def test_fuzz_scheduler_addresses(capsys, monkeypatch, dask_client, loopback, address):
    """Malformed addresses, a closed loopback port, loopback servers that are not Dask schedulers,
    random text, and the real scheduler: exit 2 with a message (or 0 for the real one), at once or
    within the probe's timeout — never a traceback or a hang past it."""
    event(f"exit {_scheduler_case(capsys, monkeypatch, dask_client, loopback, address)}")


@pytest.mark.parametrize("address", ["{closed}", "{silent}", "{http}", "{dask}"])
def test_scheduler_addresses_on_loopback(capsys, monkeypatch, dask_client, loopback, address):
    """Each loopback case for sure (the fuzz above draws among them)."""
    _scheduler_case(capsys, monkeypatch, dask_client, loopback, address)


# ---------------------------------------------------------------- non-real values handed to the library
NON_REAL = st.one_of(st.complex_numbers(allow_nan=True, allow_infinity=True), st.booleans(), st.none(),
                     st.text(max_size=4), st.integers(-2**70, 2**70), st.floats(allow_nan=True, allow_infinity=True),
                     st.lists(st.complex_numbers(max_magnitude=3), min_size=6, max_size=6),
                     st.lists(st.booleans(), min_size=6, max_size=6), st.just([1.0] * 6), st.just(()))


@pytest.fixture(scope="module")
def sc4():
    return load_scenario("4")[0]


@fuzz(120)
@given(st.integers(0, 9), NON_REAL)
def test_fuzz_non_real_values_in_the_library(sc4, which, v):
    """What the CLI hands the library, handed non-real or odd values directly: a ParameterError
    naming the parameter, or a result — never a TypeError, an OverflowError or a silently dropped
    imaginary part."""
    import numpy as np

    from thrust_nmpc.analysis import regions as R
    from thrust_nmpc.campaigns.montecarlo import draw, montecarlo_campaign
    from thrust_nmpc.simulation import RunOptions, run_closed_loop
    calls = [lambda: RunOptions(steps=v), lambda: RunOptions(settle=v), lambda: RunOptions(settle=(v, 1.0)),
             lambda: R.SliceGrid(("y", "vy"), ((-1, 1), (-1, 1)), (2, 2), psi=v),
             lambda: R.SliceGrid(("y", "vy"), ((-1, v), (-1, 1)), (2, 2)),
             lambda: R.random_directions(v, 3), lambda: montecarlo_campaign(sc4, 1, seed=v, steps=1),
             lambda: draw(sc4.x0, v, 0), lambda: R.check_settle(10, v, 0.1),
             lambda: run_closed_loop(sc4, x0=v, options=RunOptions(steps=1))]
    try:
        out = calls[which]()
    except ThrustNMPCError as exc:
        event("ParameterError")
        assert str(exc)
        return
    event("accepted")
    if which == 9:                              # a run from x0 = v: v was six real numbers
        assert np.isrealobj(out.states) and np.all(np.isfinite(out.states[0]))
