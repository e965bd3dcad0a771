"""Certified regions of u-NMPC (``thrust_nmpc/analysis/regions/certified.py``): the certified sets
of the horizon certificates, membership by the multistart value of V_N."""

import numpy as np
import pytest

from thrust_nmpc.analysis import regions as R
from thrust_nmpc.errors import ParameterError
from thrust_nmpc.io import load_scenario
from thrust_nmpc.nmpc import NMPCProblem


@pytest.fixture(scope="module")
def flight(flight_reference):
    """The flight NMPC-t problem (12 states: p, v, φ, θ, T, bias) and the flight u-NMPC scenario
    (conftest: the designs before the files' robustness tuning)."""
    return flight_reference

def test_certified_sets_of_the_horizon_certificates(flight):
    """Table IV's growth certificate: N = 10 not certified, N_min = 12 with c_ℓ = 1.3746; the
    optimised one at N = 10: c_ℓ = 2.2111 (tune optimize --bound growth --horizon 10); the
    flight u-NMPC: c_ℓ of its relaxed-DP certificate at N_min = 24, none at N = 10."""
    d3 = load_scenario("3")[0].design
    g10, g12 = R.certified_set(d3, 10), R.certified_set(d3, 12)
    assert not g10.certified and g10.alpha < 0 and g10.N_min == 12
    assert g12.certified and g12.level == pytest.approx(1.37465, abs=1e-4)
    o10 = R.certified_set(d3, 10, "optimized")
    assert o10.certified and o10.level == pytest.approx(2.2111, abs=1e-3) and o10.alpha > 0
    fd = flight.scenario_u.design
    f24 = R.certified_set(fd, 24)
    assert f24.certified and f24.level == fd.sublevel and not R.certified_set(fd, 10).certified
    with pytest.raises(ParameterError, match="certificate="):
        R.certified_set(d3, 12, "best")

def test_certified_membership_uses_the_global_value():
    """u-NMPC N = 10 at v_z = 1.138 m/s: the cold start ends on a saddle (V = 2.19976), the
    perturbed starts find the minimum 2.19076 (docs/reproduction.md); with c_ℓ between them the
    state is certified only by the multistart value."""
    pr = NMPCProblem(load_scenario("3")[0].design, N=10)
    r = R.value_points(pr, 0.0, [[0, 0, 0, 0, 0, 1.138]], 2.195)[0]
    assert r["V_cold"] == pytest.approx(2.19976, abs=1e-4) and r["V"] == pytest.approx(2.19076, abs=1e-4)
    assert r["certified"] and r["starts_ok"] == 5
    ray = R.value_ray(pr, 0.0, np.eye(6)[1], 2.2111, 4.0, 0.005)
    assert 0.50 < ray["radius"] < 0.53 and ray["radius_out"] - ray["radius"] <= 0.005
