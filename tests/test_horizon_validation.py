"""The numerical validation of horizon certificates (``thrust_nmpc/analysis/horizon_validation.py``)
uses the global (multistart) value of V_N, not the first KKT point found."""
import numpy as np
import pytest

from thrust_nmpc.errors import ParameterError
from thrust_nmpc.io import load_scenario


def test_validation_uses_the_multistart_value():
    from thrust_nmpc.analysis.horizon_validation import _Values, covers, validate_horizon_certificate
    from thrust_nmpc.certificates.horizon import horizon_certificate
    s3 = load_scenario("3")[0]
    cert = horizon_certificate(s3.design.spec, "growth", N=10)
    x = np.array([0, 0, 0, 0, 0, 1.138])
    vals = _Values(cert, "cyipopt", None)
    single = vals.solve(10, x, 0.0).value
    best = vals.value(10, x, 0.0).value
    assert single == pytest.approx(2.199757, abs=2e-6)               # the symmetric KKT point
    assert best == pytest.approx(2.190760, abs=2e-6)                 # the minimum the checks now use
    assert vals.lowered == 1
    assert covers(cert, x)[1] == pytest.approx(2.190760, abs=2e-6)
    with pytest.raises(ParameterError, match="starts=-1 must be an integer >= 0"):
        validate_horizon_certificate(cert, n_states=1, starts=-1)
