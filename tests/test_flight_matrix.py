"""The flight robustness matrix (thrust_nmpc/campaigns/flight_matrix.py): every factor at every
level, the plant of a run, the set-point metrics on logs whose answer is known, the summary's
targets and the report (heat map, Markdown).  The closed loops themselves run in
benchmarks/flight_matrix.py."""
import math

import numpy as np
import pandas as pd
import pytest

from thrust_nmpc.campaigns import flight_matrix as fm
from thrust_nmpc.io import load_scenario
from thrust_nmpc.simulation.closed_loop import ClosedLoopResult
from thrust_nmpc.simulation.metrics import setpoint_rate_rms, setpoint_reversals, tail_max_position
from thrust_nmpc.simulation.plant import second_order_t63


def test_every_factor_at_every_level_and_unique_keys():
    own, rp = fm.own_cells(), fm.rotorpy_cells()
    by = {}
    for c in own + rp:
        by.setdefault((c.family, c.factor), set()).add(round(c.level, 6))
    assert by[("own", "tau")] | {0.13} == {0.06, 0.1, 0.13, 0.18, 0.25}
    for z in fm.ZETAS:
        assert by[("own", f"order 2, ζ {z:g}")] == set(fm.T63S)
    assert by[("own", "dead time")] == {0.02, 0.04} and by[("own", "attitude gain")] == {0.9, 1.1}
    assert by[("own", "motor lag")] == {0.05, 0.15} and by[("own", "thrust gain")] == {0.95, 1.05}
    assert {("rotorpy", f) for f in ("kp_att & kd_att", "kp_att", "kd_att", "tau_m", "brushless")} <= set(by)
    keys = [c.key for c in own + rp]
    assert len(keys) == len(set(keys))
    for c in own:                                   # the second-order cells give their 63 % time
        if c.factor.startswith("order 2"):
            assert second_order_t63(c.settings["zeta_roll"], c.settings["omega_roll"]) == pytest.approx(c.level)
    fw = fm.firmware_cells()
    assert {c.factor for c in fw} == {"nominal", "attitude PID", "tau_m", "wind"}
    camp = fm.matrix_campaign("all")
    assert len(camp.tasks) == 2 * len(own + rp + fw) and camp.tasks[0].key == "own/nominal/0.13/experiment-nmpc-t"


def test_plant_of_a_run():
    sc = load_scenario("experiment-nmpc-t")[0]
    cell = next(c for c in fm.own_cells() if c.factor == "dead time" and c.level == 0.04)
    clean = fm.plant_settings(cell, sc.plant, measured=False, noisy=False)
    assert (clean.tau_roll, clean.tau_thrust, clean.delay_attitude, clean.delay_steps) == (0.13, 0.1, 0.04, 1)
    assert clean.noise_std == (0, 0, 0) and clean.yaw_model == "constant" and not clean.measure_attitude
    noisy = fm.plant_settings(cell, sc.plant, measured=True, noisy=True)
    assert noisy.noise_std == sc.plant.noise_std and noisy.yaw_model == "random_walk" and noisy.measure_attitude
    assert noisy.attitude_noise_std == sc.plant.attitude_noise_std > 0 and noisy.gain_thrust == 1.0
    rp = next(c for c in fm.rotorpy_cells() if c.factor == "tau_m" and c.level == 2.0)
    p = fm.plant_settings(rp, sc.plant, measured=False, noisy=True)
    assert p.kind == "rotorpy" and dict(p.rotorpy_params) == {"tau_m": pytest.approx(0.144)} and p.yaw_model == "constant"
    f = fm.plant_settings(fm.firmware_cells()[3], sc.plant, measured=True, noisy=False)
    assert f.kind == "firmware" and dict(f.firmware_params) == {"tau_m": pytest.approx(0.144)} and f.measure_attitude


def _result(phi_deg, theta_deg=None, p=None, dt=0.1):
    n = len(phi_deg)
    theta_deg = np.zeros(n) if theta_deg is None else theta_deg
    p = np.zeros((n + 1, 3)) if p is None else p
    log = pd.DataFrame({"k": range(n + 1), "t": dt * np.arange(n + 1), "x": p[:, 0], "y": p[:, 1], "z": p[:, 2],
                        "vx": 0.0, "vy": 0.0, "vz": 0.0, "T": np.r_[np.full(n, 9.81), np.nan],
                        "phi": np.r_[np.radians(phi_deg), np.nan], "theta": np.r_[np.radians(theta_deg), np.nan]})
    return ClosedLoopResult("s", "nmpc-t", log)


def test_setpoint_reversals_and_rms_on_known_logs():
    alt = 0.5 * (-1.0) ** np.arange(80)                        # ±0.5°: 59 reversals in the last 60 samples
    assert setpoint_reversals(_result(alt), 0.1) == (59, 0)
    small = 0.2 * (-1.0) ** np.arange(80)                      # within ±0.25°: none
    assert setpoint_reversals(_result(small), 0.1) == (0, 0)
    slow = np.r_[np.zeros(20), np.tile([0.3, 0.1, -0.3, -0.1], 15)]   # through the dead band: each crossing counts
    assert setpoint_reversals(_result(slow), 0.1)[0] == 29
    assert setpoint_rate_rms(_result(alt), 0.1)[0] == pytest.approx(1.0)   # every step changes by 1°
    ramp = np.r_[np.zeros(30), 0.1 * np.arange(50)]
    assert setpoint_rate_rms(_result(np.zeros(80), ramp), 0.1) == pytest.approx((0.0, 0.1))
    p = np.zeros((81, 3))
    p[-15, 1] = 0.002
    assert tail_max_position(_result(np.zeros(80), p=p), 0.1) == pytest.approx(0.002)


def _row(ctrl, scheme, cell, meas, noise, conv, res=0.0, rev=0, rms=0.0):
    return {"controller": ctrl, "controller_file": ctrl, "scheme": scheme, "variant": "nominal", "family": "own",
            "cell": cell, "measurement": meas, "noise": noise, "converged": math.isfinite(conv), "completed": True,
            "convergence_s": conv, "residual_m": res, "reversals": rev, "reversals_roll": rev, "reversals_pitch": 0,
            "setpoint_rms_deg": rms, "input_violation": 0.0, "median_ms": 5.0, "worst_ms": 20.0}


def test_summary_targets_and_report(tmp_path):
    from thrust_nmpc.reports.robustness import heatmap, matrix_markdown, with_marks
    pv, att = fm.MEASUREMENTS
    rows = []
    for i in range(10):                                        # 10 cells × 4 runs, one bad cell
        bad = i == 9
        rows += [_row("A", "nmpc-t", f"c{i}", pv, "clean", 3.0 if bad else 1.5),
                 _row("A", "nmpc-t", f"c{i}", att, "clean", 1.7 if bad else 1.6, res=0.002 if bad else 0.0),
                 _row("A", "nmpc-t", f"c{i}", pv, "noisy", 1.5, res=0.002, rms=1.0),
                 _row("A", "nmpc-t", f"c{i}", att, "noisy", float("nan") if bad else 1.5, res=0.002, rms=2.0, rev=20)]
    df = pd.DataFrame(rows)
    s = fm.summary(df).iloc[0]
    assert s["share <= 90 % target"] == pytest.approx(38 / 40) and s["meets 90 % target"]
    assert not s["all within all-runs target"]                 # one run did not converge
    assert s["clean residual <= 1 mm"] == pytest.approx(19 / 20) and s["noisy set-point RMS <= 1.5°"] == 0.5
    assert s["measured attitude not worse"] == pytest.approx(18 / 20)   # c9: +2 mm clean, not converged noisy
    assert s["worst cell"].startswith("c9 (p, v, φ, θ, noisy): not converged")
    m = with_marks(df, fm.TARGETS).set_index(["cell", "measurement", "noise"])["marks"]
    assert m[("c9", att, "clean")] == "RM" and m[("c9", att, "noisy")] == "×" and m[("c0", att, "noisy")] == "S"
    heatmap(df, tmp_path / "h.png", fm.TARGETS)
    assert (tmp_path / "h.png").stat().st_size > 10_000
    text = matrix_markdown(df, fm.summary(df), fm.TARGETS, head="# M")
    assert "## Summary per controller" in text and "| c9 | A | p, v, φ, θ | noisy | not converged" in text
