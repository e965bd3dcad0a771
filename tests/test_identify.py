"""Inner-loop identification: the discretisation (I2) is exact, the fit recovers known first-order
systems, it matches what rotorpy's parameters imply on a rotorpy step response, and
``thrust-nmpc identify`` prints/writes the [inner_loop] snippet and rejects bad logs (exit 2)."""
import math
import tomllib

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from thrust_nmpc.analysis.identification import (fit_first_order, identify, prepare_log, simulate_first_order,
                                                 step_times)
from thrust_nmpc.cli import main
from thrust_nmpc.errors import ParameterError
from thrust_nmpc.simulation.plant import PlantSettings
from thrust_nmpc.simulation.rotorpy_plant import RotorpyPlant, attitude_transfer_function, inner_loop_log


def _fopdt_step(t, t_step, tau, K, L):
    """Analytic response of τ ẏ = −y + K u(t − L) to a unit step at t_step, from rest."""
    s = np.clip(t - t_step - L, 0.0, None)
    return K * (1.0 - np.exp(-s / tau))


@settings(max_examples=40, deadline=None)
@given(st.floats(0.02, 1.0), st.floats(0.5, 1.5), st.floats(0.0, 0.1), st.sampled_from([0.002, 0.01, 0.05]))
def test_discretisation_I2_is_exact_and_the_fit_recovers_it(tau, K, L, dt):
    n = max(40, int(round(6 * tau / dt)) + 30)
    t = np.arange(n) * dt
    u = (np.arange(n) >= 5).astype(float)
    y = _fopdt_step(t, 5 * dt, tau, K, L)
    np.testing.assert_allclose(simulate_first_order(u, 0.0, tau, K, L, dt), y, atol=1e-12)
    f = fit_first_order(u, y, dt, delay=True, max_delay_s=0.12)
    assert f.tau == pytest.approx(tau, rel=1e-3, abs=1e-5)
    assert f.gain == pytest.approx(K, rel=1e-4)
    assert f.delay == pytest.approx(L, abs=max(1e-4, 1e-3 * tau))
    assert f.r2 > 1 - 1e-8


def test_fit_with_noise_and_without_dead_time():
    rng = np.random.default_rng(0)
    dt, n = 0.01, 300
    u = np.where((np.arange(n) // 60) % 2 == 1, 0.1, 0.0)          # a square wave of 0.1 rad
    y = simulate_first_order(u, 0.0, 0.15, 0.92, 0.0, dt) + rng.normal(0, 0.002, n)
    f = fit_first_order(u, y, dt, delay=False)
    assert f.tau == pytest.approx(0.15, rel=0.05) and f.gain == pytest.approx(0.92, rel=0.02)
    assert f.delay == 0.0 and f.rmse == pytest.approx(0.002, rel=0.2) and f.r2 > 0.98


# ---------------------------------------------------------------- on rotorpy
@pytest.fixture(scope="module")
def rotorpy_log(vehicle):
    """rotorpy's Crazyflie, steps at t = 0.05 s: roll 0 -> 5°, pitch 0 -> −4°, thrust g -> 1.1 g;
    logged every 10 ms for 0.8 s."""
    pl = RotorpyPlant(vehicle, PlantSettings(kind="rotorpy"), integrator="RK23")
    n = 80
    c = np.tile(vehicle.u_e, (n, 1))
    c[5:] = [1.1 * vehicle.g, math.radians(5), math.radians(-4)]
    return inner_loop_log(pl, c, 0.01), pl


def test_rotorpy_step_response_numbers(rotorpy_log):
    """The issue's measurements of a Crazyflie simulator's inner loop: 63 % of a roll step in
    0.12-0.15 s, 95 % in 0.33-0.42 s, motor lag 0.07-0.14 s; rotorpy's: 0.145 s, 0.418 s, 0.073 s;
    and the vehicle moves as model (1) says (roll + -> −y, pitch − -> −x, more thrust -> up)."""
    df, _ = rotorpy_log
    roll = step_times(df.t, df.phi_cmd, df.phi_meas)
    pitch = step_times(df.t, df.theta_cmd, df.theta_meas)
    thrust = step_times(df.t, df.T_cmd, df.T_meas)
    assert 0.12 <= roll["t63_s"] <= 0.15 and 0.33 <= roll["t95_s"] <= 0.42
    assert pitch["t63_s"] == pytest.approx(roll["t63_s"], abs=2e-3)
    assert thrust["t63_s"] == pytest.approx(0.072, rel=0.05)        # τ_m of crazyflie_params
    last = df.iloc[-1]
    assert last.y < 0 and last.x < 0 and last.z > 0


def test_identified_inner_loop_matches_rotorpy_parameters(rotorpy_log):
    """The fit on rotorpy's log agrees with the fit on the response that rotorpy's parameters imply
    (the linearised loop k_p / (τ_m s³ + s² + k_d s + k_p) under the same held commands), and the
    thrust's time constant is the motor's τ_m with gain 1."""
    df, pl = rotorpy_log
    fits = identify(df, delay=False)
    num, den = attitude_transfer_function(pl.params)
    sysd = signal.cont2discrete(signal.tf2ss(num, den), 0.01, method="zoh")
    _, y_lin, _ = signal.dlsim(sysd, df.phi_cmd.to_numpy())
    lin = fit_first_order(df.phi_cmd.to_numpy(), y_lin[:, 0], 0.01, delay=False)
    for axis in ("roll", "pitch"):
        assert fits[axis].tau == pytest.approx(lin.tau, rel=0.03)
        assert fits[axis].gain == pytest.approx(lin.gain, rel=0.01)
        assert 0.15 < fits[axis].tau < 0.2 and fits[axis].r2 > 0.97
    assert fits["thrust"].tau == pytest.approx(pl.params["tau_m"], rel=0.03)
    assert fits["thrust"].gain == pytest.approx(1.0, abs=2e-3) and fits["thrust"].r2 > 0.999
    dead = identify(df, delay=True)
    assert 0.02 < dead["roll"].delay < 0.05 and dead["roll"].r2 > fits["roll"].r2


def test_cli_identify_prints_and_writes_the_snippet(rotorpy_log, tmp_path, capsys):
    df, _ = rotorpy_log
    log = tmp_path / "step.csv"
    df.to_csv(log, index=False)
    snippet = tmp_path / "inner.toml"
    assert main(["identify", str(log), "--out", str(snippet)]) == 0
    out = capsys.readouterr().out
    assert "[inner_loop]" in out and "dead time" in out
    table = tomllib.loads(snippet.read_text())["inner_loop"]
    assert set(table) == {"tau_roll", "gain_roll", "tau_pitch", "gain_pitch", "tau_thrust", "gain_thrust"}
    assert table["tau_thrust"] == pytest.approx(0.072, rel=0.03)
    # the snippet pastes into a vehicle file in place of its [inner_loop] table
    from thrust_nmpc.io.designs import load_inner_loop, load_vehicle
    from thrust_nmpc.io.resources import packaged_file
    base = packaged_file("models", "crazyflie2.toml").read_text().split("[inner_loop]")[0]
    vehicle = tmp_path / "my-crazyflie.toml"
    vehicle.write_text(base + snippet.read_text())
    load_vehicle(vehicle)
    loop = load_inner_loop(vehicle)
    assert loop.tau_roll == pytest.approx(table["tau_roll"]) and loop.gain_thrust == pytest.approx(table["gain_thrust"])
    assert loop.tau_thrust == pytest.approx(table["tau_thrust"]) and loop.substeps == 2     # InnerLoop's default
    assert main(["identify", str(log), "--axes", "roll", "--json"]) == 0
    assert '"tau"' in capsys.readouterr().out


def test_closed_loop_log_columns_are_accepted(tmp_path, capsys):
    """A closed-loop log (applied command phi, the plant's phi_true, a final row without command)."""
    dt, n = 0.1, 40
    u = np.where(np.arange(n) >= 3, 0.1, 0.0)
    y = simulate_first_order(u, 0.0, 0.15, 1.0, 0.0, dt)
    df = pd.DataFrame({"t": np.arange(n + 1) * dt, "phi": np.r_[u, np.nan], "phi_true": np.r_[y, 0.1],
                       "theta": np.r_[np.zeros(n), np.nan], "theta_true": 0.0})
    data, step, axes = prepare_log(df)
    assert len(data) == n and step == pytest.approx(dt)
    assert axes == {"roll": ("phi", "phi_true"), "pitch": ("theta", "theta_true")}
    fits = identify(df, delay=False)                     # pitch never moves: skipped
    assert list(fits) == ["roll"] and fits["roll"].tau == pytest.approx(0.15, rel=1e-6)
    with pytest.raises(ParameterError, match=r"pitch \(theta\) never changes"):
        identify(df, axes=["pitch"])
    df.to_csv(tmp_path / "closed.csv", index=False)
    assert main(["identify", str(tmp_path / "closed.csv")]) == 0
    assert "axis pitch skipped: its command never changes" in capsys.readouterr().err


@pytest.mark.parametrize("change, message", [
    (lambda d: d.drop(columns=["t"]), "no time column 't'"),
    (lambda d: d.drop(columns=["phi_meas"]), "no command/response column pair"),
    (lambda d: d.iloc[:6], "too short: 6 usable rows"),
    (lambda d: d.assign(phi_meas=np.where(d.index == 7, np.nan, d.phi_meas)), "'phi_meas' is NaN or infinite at row 7"),
    (lambda d: d.assign(t=d.t * np.where(d.index > 20, 1.5, 1.0)), "not uniformly sampled"),
    (lambda d: d.assign(phi_cmd=0.1), "no command of the log changes (phi_cmd)"),
    (lambda d: d.assign(phi_cmd=d.phi_cmd.astype(object).where(d.index != 3, "abc")), "row 3: 'abc' is not a number"),
])
def test_bad_logs_exit_2_naming_the_problem(tmp_path, capsys, change, message):
    n = 40
    u = np.where(np.arange(n) >= 5, 0.1, 0.0)
    good = pd.DataFrame({"t": np.arange(n) * 0.01, "phi_cmd": u,
                         "phi_meas": simulate_first_order(u, 0.0, 0.1, 1.0, 0.0, 0.01)})
    path = tmp_path / "log.csv"
    change(good).to_csv(path, index=False)
    assert main(["identify", str(path)]) == 2
    assert message in capsys.readouterr().err


def test_missing_axis_file_and_poor_fit(tmp_path, capsys):
    assert main(["identify", str(tmp_path / "none.csv")]) == 2
    assert "no such file" in capsys.readouterr().err
    rng = np.random.default_rng(1)
    n = 60
    df = pd.DataFrame({"t": np.arange(n) * 0.01, "phi_cmd": np.where(np.arange(n) >= 5, 0.1, 0.0),
                       "phi_meas": rng.normal(0, 0.05, n)})
    df.to_csv(tmp_path / "noise.csv", index=False)
    assert main(["identify", str(tmp_path / "noise.csv")]) == 1            # R² below --min-r2
    assert "explains less than" in capsys.readouterr().err
    assert main(["identify", str(tmp_path / "noise.csv"), "--axes", "thrust"]) == 2
    assert "axis thrust: the log needs a command column (T_cmd or T)" in capsys.readouterr().err
    with pytest.raises(ParameterError, match="at least 10"):
        fit_first_order(np.r_[0, 1, 1], np.r_[0, 0.5, 0.7], 0.01)
