"""Propositions 1-4 against Tables III and IV, and bad-input errors."""
import math

import numpy as np
import pytest

from thrust_nmpc.certificates import (ControllerSpec, check_saturation_limits, design, horizon_bound,
                                      largest_equal_saturation, lyapunov_P, procedure_1, procedure_2,
                                      saturation_margins)
from thrust_nmpc.errors import CertificateError, ParameterError
from thrust_nmpc.io import load_spec, spec_from_dict
from thrust_nmpc.model import FeedbackGains

IV = dict(scheme="u-nmpc", Q=1.0, R=0.01, U=1.0875, gains=FeedbackGains.uniform(-1.2, -0.8), M=1.0, N=153)


def test_proposition_1(vehicle):
    m = saturation_margins(1.0875, vehicle)
    assert all(v >= 0 for v in m.values())
    U, binding = largest_equal_saturation(vehicle)
    assert binding == "(28)"
    assert U == pytest.approx(9.81 * math.tan(math.radians(10)) / (math.sqrt(2) + math.tan(math.radians(10))))
    assert 1.0875 < U < 1.0876   # the paper's U = 1.0875 is the largest value at 4 decimals
    assert saturation_margins(U, vehicle)["(28)"] == pytest.approx(0, abs=1e-12)
    with pytest.raises(ParameterError, match=r"violates \(28\)"):
        check_saturation_limits(1.09, vehicle)
    with pytest.raises(ParameterError, match=r"U_z=10 violates \(27\)"):
        check_saturation_limits([0.1, 0.1, 10], vehicle)
    from thrust_nmpc.model import Vehicle
    low = Vehicle(T_limit=10.5, eps_c=math.radians(40))
    with pytest.raises(ParameterError, match=r"violates \(29\)"):
        check_saturation_limits([2, 2, 1], low)
    assert largest_equal_saturation(low)[1] == "(29)"


def test_table_iv_printed_values(table_iv):
    """Table IV: P (2 decimals), rho, c (printed precision), gamma 40.96."""
    d = table_iv
    a, b, c = d.P[0, 0], d.P[0, 3], d.P[3, 3]
    assert (round(a, 2), round(b, 2), round(c, 2)) == (18.22, 4.02, 12.22)
    np.testing.assert_allclose(d.P, np.kron([[a, b], [b, c]], np.eye(3)), atol=1e-12)
    assert round(d.rho, 2) == 0.95
    assert round(d.c, 2) == 0.29 and round(d.c, 3) == 0.287   # Table II prints 0.287
    assert round(d.gamma, 2) == 40.96
    assert d.gamma == pytest.approx(d.gamma1 * d.gamma2, rel=1e-12)


def test_table_iv_delta_and_N0_ours(table_iv):
    """delta: ours lambda_min(P) r^2 = 5.805 (printed 5.78); N0: (20) gives 151.22 — the printed
    152.22 is (20) plus one (docs/reproduction.md)."""
    d = table_iv
    assert d.r2 == pytest.approx(1.0875**2 / (1.2**2 + 0.8**2))
    assert d.delta == pytest.approx(np.linalg.eigvalsh(d.P)[0] * d.r2)
    assert round(d.delta, 3) == 5.805
    assert round(d.N0, 2) == 151.22 and d.N_min == 152
    g = d.gamma
    assert round(2 + math.log(g) / (math.log(g) - math.log(g - 1)), 2) == 152.22


def test_table_iii(table_iii):
    d = table_iii
    assert d.assumption_1_holds and d.M_minus_Qstar == pytest.approx(20 - 6.131437, abs=1e-5)
    assert round(d.P[0, 0], 2) == 228.07 and round(d.P[0, 3], 2) == 16.67 and round(d.P[3, 3], 2) == 30.04
    assert round(d.delta, 4) == 0.6777


def test_table_iii_printed_P_reconstructed(table_iii):
    """The printed P of Table III solves (32) for M = Q + λmax(R)(3 + 2/(g−U_z)²) KᵀK, not 20 I."""
    s = table_iii.spec
    K = s.gains.K
    M = np.eye(6) + 0.1 * (3 + 2 / (9.81 - 1.0875) ** 2) * K.T @ K
    P = lyapunov_P(table_iii.A_cl, M)
    for (i, j), v in {(0, 0): 22.02, (0, 3): 10.92, (3, 3): 12.68, (2, 2): 22.02, (2, 5): 10.92}.items():
        assert round(P[i, j], 2) == v


def test_procedure_1_rejects_small_M(vehicle):
    spec = ControllerSpec(vehicle=vehicle, **{**IV, "scheme": "nmpc-t"})
    with pytest.raises(CertificateError, match=r"M ⪰ Q\* \(40\).*λmin\(M − Q\*\) = -0.0213"):
        procedure_1(spec)
    d = procedure_2(spec)
    assert d.spec.scheme == "u-nmpc" and d.horizon_certified


def test_horizon_bound():
    assert horizon_bound(2.0) == 2.0
    with pytest.raises(CertificateError, match="γ > 1"):
        horizon_bound(1.0)
    assert horizon_bound(40.9637) == pytest.approx(151.22, abs=0.01)


def test_given_P_and_delta(root):
    d = design(load_spec(root / "scenarios" / "table_iv_u_nmpc_printed.toml"))
    assert d.P_source == "given" and d.delta == 5.78
    assert d.lyapunov_residual < 2e-3     # printed P is the rounded solution of (32)


@pytest.mark.parametrize("field,value,match", [
    ("Q", np.diag([1, 1, 1, 1, 1, -1.0]), r"Q must be positive definite: lambda_min\(Q\) = -1"),
    ("Q", 0.0, "Q must be positive definite"),
    ("R", -0.01, r"R must be positive semi-definite: lambda_min\(R\) = -0.01"),
    ("M", [[1, 2], [2, 1]], r"M must be positive definite: lambda_min\(M\) = -1"),
    ("M", np.ones((5, 5)), r"M has shape \(5, 5\)"),
    ("Q", [[1, 2], [0, 1]], "Q must be symmetric"),
    ("R", [0.1, float("nan"), 0.1], "R=.*non-finite"),
    ("U", 1.2, r"violates \(28\)"),
    ("U", [1, 1], r"U has shape \(2,\)"),
    ("N", 0, "N=0 must be an integer >= 1"),
    ("N", 2.5, "N=2.5 must be an integer"),
    ("scheme", "mpc", "scheme='mpc' is not one of"),
    ("gains", FeedbackGains.uniform(-5, -25), r"violate \(26\)"),
])
def test_bad_inputs(vehicle, field, value, match):
    kw = {**IV, "vehicle": vehicle, field: value}
    with pytest.raises(ParameterError, match=match):
        ControllerSpec(**kw)


def test_bad_design_files(tmp_path, root):
    base = (root / "scenarios" / "table_iv_u_nmpc.toml").read_text()
    veh = (root / "models" / "crazyflie2.toml").as_posix()
    p = tmp_path / "d.toml"
    p.write_text(base.replace("../models/crazyflie2.toml", veh).replace("N = 153", "N = 153\nhorizon = 3"))
    with pytest.raises(ParameterError, match=r"unknown keys \['horizon'\]"):
        load_spec(p)
    p.write_text(base.replace("../models/crazyflie2.toml", veh).replace("K2 = -0.8", "K2 = -25"))
    with pytest.raises(ParameterError, match=r"K2_x=-25 must be > -2/Δt"):
        load_spec(p)
    p.write_text(base.replace("../models/crazyflie2.toml", veh).replace("M = 1.0 ", "M = nan "))
    with pytest.raises(ParameterError, match="non-finite"):
        load_spec(p)
    with pytest.raises(ParameterError, match="missing keys"):
        spec_from_dict({"scheme": "u-nmpc"})
    with pytest.raises(ParameterError, match="does not exist"):
        load_spec(tmp_path / "nope.toml")
