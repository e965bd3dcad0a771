"""thrust_nmpc.checks: the one module of value checks (library, TOML readers, command line)."""

import argparse
import resource
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from thrust_nmpc import checks
from thrust_nmpc.errors import ParameterError


@pytest.mark.parametrize("value", [True, False, np.bool_(True), 1.0, 2.5, "3", None, 1 + 0j])
def test_integer_refuses_non_integers(value):
    with pytest.raises(ParameterError, match="steps=.* must be an integer"):
        checks.integer("steps", value)


def test_integer_bounds_and_numpy():
    assert checks.integer("n", np.int64(5), low=1) == 5 and type(checks.integer("n", np.int64(5))) is int
    with pytest.raises(ParameterError, match=r"n=0 must be an integer >= 1"):
        checks.integer("n", 0, low=1)
    with pytest.raises(ParameterError, match=r"<= 10"):
        checks.integer("n", 11, high=10)


@pytest.mark.parametrize("value", [True, "0", 1j, None, [1.0], float("nan"), float("inf")])
def test_number_refuses(value):
    with pytest.raises(ParameterError, match="psi="):
        checks.number("psi", value)


def test_number_bounds_open_and_overflow():
    assert checks.number("x", 3) == 3.0
    assert checks.number("x", float("inf"), finite=False) == float("inf")
    with pytest.raises(ParameterError, match=r"> 0"):
        checks.number("tau", 0.0, low=0.0, low_open=True)
    with pytest.raises(ParameterError, match="too large"):
        checks.number("x", 10**400)


def test_flag_choice_text():
    assert checks.flag("f", np.bool_(False)) is False
    for bad in (0, 1, "true", None):
        with pytest.raises(ParameterError, match="must be true or false"):
            checks.flag("f", bad)
    assert checks.choice("mode", "a", ("a", "b")) == "a"
    with pytest.raises(ParameterError, match=r"mode='c' is not one of \('a', 'b'\)"):
        checks.choice("mode", "c", ("a", "b"))
    with pytest.raises(ParameterError, match="non-empty string"):
        checks.text("solver", "  ")


@pytest.mark.parametrize("value, kind", [(np.array([1 + 1j, 2]), "complex"), (np.array([True, False]), "booleans"),
                                          (["a", "b"], "strings"), ([[1, 2], [3]], "ragged"), ("12", "str")])
def test_vector_refuses_non_real(value, kind):
    with pytest.raises(ParameterError, match="must be real numbers|not an array"):
        checks.vector("x", value)


def test_vector_shape_and_finite():
    assert checks.vector("x", [1, 2, 3], (3,)).dtype == float
    with pytest.raises(ParameterError, match=r"shape \(2,\), expected \(3,\)"):
        checks.vector("x", [1, 2], (3,))
    with pytest.raises(ParameterError, match="non-finite"):
        checks.vector("x", [1, np.nan])


@pytest.mark.parametrize("value", [-1, 2**63, True, 1.0])
def test_seed(value):
    with pytest.raises(ParameterError, match="seed="):
        checks.seed("seed", value)


def test_memory_request_names_the_bytes():
    assert checks.memory_request("grid", 1000, 8) == 1000
    with pytest.raises(ParameterError, match=r"grid: 10,000,000,000 points would need about 74.5 GiB"):
        checks.memory_request("grid", 10**10, 8, what="points")


def test_memory_request_under_ulimit():
    """Under ``ulimit -v`` the limit is the address space left, not the machine's memory."""
    code = ("import resource; resource.setrlimit(resource.RLIMIT_AS, (2 * 1024**3, resource.RLIM_INFINITY));"
            "from thrust_nmpc import checks; print(checks.usable_memory() < 2 * 1024**3);"
            "checks.memory_request('grid', 2 * 10**8, 8)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.stdout.startswith("True") and "ParameterError" in r.stderr and "would need about 1.49 GiB" in r.stderr


def test_cli_type():
    t = checks.cli_type(checks.integer, "--samples", low=1)
    assert t("1_000") == 1000
    for bad, msg in (("1e11", "is not an integer"), ("0", "--samples=0 must be an integer >= 1")):
        with pytest.raises(argparse.ArgumentTypeError, match=msg):
            t(bad)
    f = checks.cli_type(checks.number, low=0.0)
    with pytest.raises(argparse.ArgumentTypeError, match="^nan must be a finite number"):
        f("nan")
    p = argparse.ArgumentParser()
    p.add_argument("--seed", type=checks.cli_type(checks.seed, "--seed"))
    with pytest.raises(SystemExit) as e:
        p.parse_args(["--seed", "-1"])
    assert e.value.code == 2


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.one_of(st.integers(), st.floats(allow_nan=True), st.booleans(), st.complex_numbers(), st.text(max_size=3),
                 st.none()))
def test_number_accepts_exactly_the_finite_reals(v):
    real = isinstance(v, (int, float)) and not isinstance(v, bool)
    finite = real and abs(v) < 1e308 and v == v and not (isinstance(v, float) and abs(v) == float("inf"))
    if finite and not (isinstance(v, int) and abs(v) > 1e308):
        assert checks.number("v", v) == float(v)
    else:
        with pytest.raises(ParameterError):
            checks.number("v", v)
