"""The [crazyflie] thrust map fitted from a flight log (thrust_nmpc/analysis/thrust_map.py,
``thrust-nmpc identify LOG.csv --thrust``): it recovers the simulated vehicle's map from its hover,
and refuses what a log cannot determine."""
import numpy as np
import pytest

from thrust_nmpc.cli import main

def _hover_log(gain: float, seconds: float = 2.0):
    """The samples of a simulated hover under the high-level commander, as thrust-nmpc fly logs them."""
    pytest.importorskip("rotorpy")
    import pandas as pd
    from thrust_nmpc.crazyflie.conventions import attitude_from_estimate
    from thrust_nmpc.crazyflie.simulator import SimParams, SimulatedCrazyflie
    from thrust_nmpc.realtime.clock import WallClock
    v = SimulatedCrazyflie(WallClock(), SimParams(inner_rate_hz=100, thrust_gain=gain, noise_std=(0.001, 0.01, 0.0)))
    rows = []

    def emit(values, ms):
        phi, theta, _ = attitude_from_estimate(values)
        rows.append({"t": ms / 1000, "thrust_cmd": values["stabilizer.thrust"], "az_g": values["stateEstimate.az"],
                     "z": values["stateEstimate.z"], "vz": values["stateEstimate.vz"],
                     "phi": phi, "theta": theta, "vbat": values["pm.vbat"]})
    v.emit = emit
    v._handle(("takeoff", None, None, 0.5, None, 1.0))
    while v.t < seconds:
        v._step()
    return pd.DataFrame(rows)


def test_thrust_map_fit_recovers_the_simulated_vehicles_map(tmp_path, capsys):
    log = _hover_log(gain=0.9)
    path = tmp_path / "hover-samples.csv"
    log.to_csv(path, index=False)
    rc = main(["identify", str(path), "--thrust", "--out", str(tmp_path / "cf.toml")])
    out = capsys.readouterr().out
    assert rc == 0 and "[crazyflie]" in out and "thrust_map = [" in out
    from thrust_nmpc.analysis.thrust_map import fit_thrust_map
    fit = fit_thrust_map(log)
    assert fit.coefficients[1] == pytest.approx(0.9 * 14.545, rel=0.02)        # the produced thrust, not the map's
    import tomllib
    assert tomllib.loads((tmp_path / "cf.toml").read_text())["crazyflie"]["thrust_map"][1] == pytest.approx(
        fit.coefficients[1], rel=1e-5)


def test_thrust_map_fit_refuses_what_a_log_cannot_determine(tmp_path, capsys):
    import pandas as pd
    hover = pd.DataFrame({"thrust_cmd": np.full(200, 44000.0), "T_true": 9.81 + 0.01 * np.sin(np.arange(200))})
    p = tmp_path / "h.csv"
    hover.to_csv(p, index=False)
    assert main(["identify", str(p), "--thrust", "affine"]) == 2
    assert "span" in capsys.readouterr().err
    hover.drop(columns=["thrust_cmd"]).to_csv(p, index=False)
    assert main(["identify", str(p), "--thrust"]) == 2
    assert "thrust_cmd" in capsys.readouterr().err
