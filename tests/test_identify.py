"""Inner-loop identification: the discretisations (I2) and (I3) are exact, the fits recover known
first- and second-order systems and choose the order the data support, they match what rotorpy's
parameters imply on a rotorpy step response, a closed-loop log of the package's plants gives the
plant's own values (and a log one row late is detected), nonsense fits are refused, ``thrust-nmpc
identify`` prints/writes the [inner_loop] snippet and the files to fly, and bad logs (fuzzed)
exit 2 with one line."""
import math
from pathlib import Path
import tomllib

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from thrust_nmpc.analysis.identification import (check_fit, fit_first_order, fit_second_order, identify,
                                                 identify_log, prepare_log, simulate_first_order,
                                                 simulate_second_order, step_times, write_identified)
from thrust_nmpc.cli import main
from thrust_nmpc.errors import ParameterError
from thrust_nmpc.simulation.plant import PlantSettings, second_order_step
from thrust_nmpc.simulation.rotorpy_plant import RotorpyPlant, attitude_transfer_function, inner_loop_log


def _fopdt_step(t, t_step, tau, K, L):
    """Analytic response of τ ẏ = −y + K u(t − L) to a unit step at t_step, from rest."""
    s = np.clip(t - t_step - L, 0.0, None)
    return K * (1.0 - np.exp(-s / tau))


@settings(max_examples=12, deadline=None)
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
    from thrust_nmpc.model.inner_loop import InnerLoop
    keys = {"tau_roll", "gain_roll", "tau_pitch", "gain_pitch", "tau_thrust", "gain_thrust"}
    if "delay_attitude" in InnerLoop.__dataclass_fields__:     # a prediction model with dead times: the fits with L
        keys |= {"delay_attitude", "delay_thrust"}
        assert 0.02 < table["delay_attitude"] < 0.05 and 0.12 < table["tau_roll"] < 0.16
    assert set(table) == keys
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
    (lambda d: d.assign(phi_meas=np.where(d.index == 7, np.nan, d.phi_meas)), "'phi_meas' is blank, NaN or infinite at row 7 (CSV line 9"),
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
    u = np.where(np.arange(n) >= 5, 0.1, 0.0)
    df = pd.DataFrame({"t": np.arange(n) * 0.01, "phi_cmd": u, "phi_meas": rng.normal(0, 0.05, n)})
    df.to_csv(tmp_path / "noise.csv", index=False)
    assert main(["identify", str(tmp_path / "noise.csv")]) == 2            # noise: no inner loop to fit
    assert "refusing the fit" in capsys.readouterr().err
    df["phi_meas"] = simulate_first_order(u, 0.0, 0.1, 1.0, 0.0, 0.01) + rng.normal(0, 0.03, n)
    df.to_csv(tmp_path / "noisy.csv", index=False)
    assert main(["identify", str(tmp_path / "noisy.csv")]) == 1            # a plausible fit, R² below --min-r2
    assert "explains less than" in capsys.readouterr().err
    assert main(["identify", str(tmp_path / "noise.csv"), "--axes", "thrust"]) == 2
    assert "axis thrust: the log needs a command column (T_cmd or T)" in capsys.readouterr().err
    with pytest.raises(ParameterError, match="at least 10"):
        fit_first_order(np.r_[0, 1, 1], np.r_[0, 0.5, 0.7], 0.01)



# ---------------------------------------------------------------- second order (I3), the order the data support
@settings(max_examples=8, deadline=None)
@given(st.floats(0.3, 2.0), st.floats(8.0, 40.0), st.floats(0.8, 1.2), st.floats(0.0, 0.06))
def test_discretisation_I3_is_exact_and_the_second_order_fit_recovers_it(zeta, omega, K, L):
    dt, n = 0.01, 150
    t = np.arange(n) * dt
    u = (np.arange(n) >= 5).astype(float)
    y = K * second_order_step(np.clip(t - 5 * dt - L, 0.0, None), zeta, omega)
    np.testing.assert_allclose(simulate_second_order(u, 0.0, zeta, omega, K, L, dt), y, atol=1e-10)
    f = fit_second_order(u, y, dt, delay=True, max_delay_s=0.08)
    assert f.zeta == pytest.approx(zeta, rel=1e-3) and f.omega == pytest.approx(omega, rel=1e-3)
    assert f.gain == pytest.approx(K, rel=1e-4) and f.delay == pytest.approx(L, abs=1e-4) and f.r2 > 1 - 1e-8


def _log(y_of_u, n=300, dt=0.01, noise=0.0005, seed=0):
    rng = np.random.default_rng(seed)
    u = np.where((np.arange(n) // 60) % 2 == 1, 0.1, 0.0)          # a square wave of 0.1 rad
    y = y_of_u(u, dt) + rng.normal(0, noise, n)
    return pd.DataFrame({"t": np.arange(n) * dt, "phi_cmd": u, "phi_meas": y})


def test_order_choice_second_order_data_and_first_order_data():
    ringing = identify_log(_log(lambda u, dt: simulate_second_order(u, 0.0, 0.4, 20.0, 1.0, 0.0, dt)))
    r = ringing.axes["roll"]
    assert r.order == 2 and "BIC lower by" in r.reason
    assert r.second_delay.zeta == pytest.approx(0.4, rel=0.05) and r.second_delay.omega == pytest.approx(20.0, rel=0.05)
    lag = identify_log(_log(lambda u, dt: simulate_first_order(u, 0.0, 0.13, 1.0, 0.0, dt)))
    r = lag.axes["roll"]
    assert r.order == 1 and r.first.tau == pytest.approx(0.13, rel=0.02)
    # the snippet: order 2 only where the prediction model has an 'order' key (the package's today: say so)
    from thrust_nmpc.model.inner_loop import InnerLoop
    values, notes = ringing.inner_loop()
    if "order" not in InnerLoop.__dataclass_fields__:
        assert "order" not in values and "tau_roll" in values and "first order" in notes[0]
    future = {"order", "tau_roll", "tau_pitch", "gain_roll", "gain_pitch", "zeta_roll", "omega_roll", "zeta_pitch",
              "omega_pitch", "tau_thrust", "gain_thrust"}
    v2, _ = ringing.inner_loop(accepted=future)
    assert v2["order"] == 2 and v2["omega_roll"] == pytest.approx(20.0, rel=0.05) and "tau_roll" not in v2
    assert "order = 2" in ringing.snippet(accepted=future) and "omega_roll = " in ringing.snippet(accepted=future)


# ---------------------------------------------------------------- closed-loop logs of the package's plants
@pytest.fixture(scope="module")
def closed_loop_log():
    """u_loc (22) on the simulated plant (τ 0.13 s, motor lag 0.1 s, 3 % thrust error, one-step
    delay): a closed-loop log as `thrust-nmpc run` writes it."""
    from thrust_nmpc.io import load_scenario
    from thrust_nmpc.simulation.closed_loop import RunOptions, run_closed_loop
    sc = load_scenario("4")[0]
    ps = PlantSettings(tau_roll=0.13, tau_pitch=0.13, tau_thrust=0.1, gain_thrust=0.97, delay_steps=1)
    return run_closed_loop(sc, [0.1, 0.15, -0.1, 0.0, 0.0, 0.0], RunOptions(steps=40, plant=ps)).log


def test_closed_loop_log_gives_the_plants_own_values(closed_loop_log):
    r = identify_log(closed_loop_log)
    assert not r.notes
    for axis, tau, K in (("roll", 0.13, 1.0), ("pitch", 0.13, 1.0), ("thrust", 0.1, 0.97)):
        f = r.axes[axis].first
        assert f.tau == pytest.approx(tau, rel=1e-4) and f.gain == pytest.approx(K, rel=1e-4) and f.r2 > 1 - 1e-9
        assert r.axes[axis].order == 1


def test_a_log_one_row_late_is_detected_and_a_drifting_response_refused(closed_loop_log):
    late = closed_loop_log.copy()
    for c in ("phi_true", "theta_true", "T_true"):          # the response logged after the step (the old plant)
        late[c] = late[c].shift(-1)
    late = late.iloc[:-1]
    r = identify_log(late)
    assert len(r.notes) == 3 and "leads its command 'theta' by one sample" in r.notes[1]
    assert r.axes["pitch"].first.tau == pytest.approx(0.13, rel=1e-4) and r.axes["pitch"].first.lead_samples == 1
    u = closed_loop_log["theta"].to_numpy()[:-1]
    with pytest.raises(ParameterError, match="axis pitch .*refusing the fit"):
        check_fit(fit_first_order(u, np.cumsum(u), 0.1, delay=False, axis="pitch", command="theta",
                                  response="theta_true"), 4.0)
    deg = closed_loop_log.assign(phi_true=np.degrees(closed_loop_log["phi_true"]))
    r = identify_log(deg)                               # roll refused, the other axes fitted
    assert r.refused == ("roll",) and list(r.axes) == ["pitch", "thrust"]
    assert any("axis roll" in n and "gain 57" in n and "far from 1" in n and "same unit" in n for n in r.notes)
    with pytest.raises(ParameterError, match="axis roll .*gain 57.* far from 1.*same unit"):
        identify_log(deg, axes=["roll"])                # asked for: the log is refused
    neg = closed_loop_log.assign(phi_true=-closed_loop_log["phi_true"])
    with pytest.raises(ParameterError, match="axis roll .*not positive"):
        identify_log(neg, axes=["roll", "thrust"])


def test_identify_writes_files_that_fly(closed_loop_log, tmp_path, capsys):
    """--write: a vehicle file with the identified [inner_loop] and the nominal pair re-targeted to
    it; both load (certified) and carry the identified values; a design with its own [inner_loop]
    gets it replaced too."""
    from thrust_nmpc.io import load_scenario
    log = tmp_path / "flight.csv"
    closed_loop_log.assign(phi_true=closed_loop_log["phi_true"] * 0.9 / 1.0).to_csv(log, index=False)
    assert main(["identify", str(log), "--write", str(tmp_path / "id")]) == 0
    out = capsys.readouterr().out
    assert "fly it: thrust-nmpc run" in out and "supported: order 1" in out
    for name in ("experiment-nmpc-t", "experiment-u-nmpc"):
        sc = load_scenario(tmp_path / "id" / f"{name}.toml")[0]
        loop = sc.design.spec.loop
        assert loop.gain_roll == pytest.approx(0.9, rel=1e-3) and loop.tau_pitch == pytest.approx(0.13, rel=1e-3)
        assert loop.gain_thrust == pytest.approx(0.97, rel=1e-3) and sc.name.endswith("(identified)")
        assert sc.plant.delay_steps == 1                       # the scenario's conditions are kept
    own = tmp_path / "own.toml"
    own.write_text('base = "experiment-nmpc-t.toml"\n[design]\n[design.inner_loop]\ntau_roll = 0.2\ntau_pitch = 0.2\n')
    files = write_identified(identify_log(closed_loop_log), tmp_path / "id2", scenarios=[str(own)])
    assert load_scenario(files["scenarios"][0])[0].design.spec.loop.tau_roll == pytest.approx(0.13, rel=1e-3)


def test_a_loop_three_times_slower_gets_a_larger_kappa_and_flies(tmp_path):
    """A roll/pitch loop of τ = 0.37 s (rotorpy's kd_att × 2; the packaged files' model has 0.13 s)
    with a 20 ms dead time: no κ certifies its dead-time model, so the fit without dead time is
    written (its τ takes the dead time in), with a note; the file's κ = 6 leaves μ <= 0 for that
    fit too (checked here independently), so --write raises κ to the first of 2κ, 4κ, 8κ that
    certifies and says so in the file.  The files get the identified bias level (0.04).  The
    identified NMPC-t flies that plant to within 5 % of ‖p(0)‖ by 2.5 s (the issue's target)."""
    from thrust_nmpc.errors import CertificateError
    from thrust_nmpc.io import load_scenario
    from thrust_nmpc.simulation.closed_loop import RunOptions, run_closed_loop
    ps = PlantSettings(tau_roll=0.37, tau_pitch=0.37, tau_thrust=0.1, delay_steps=1, delay_attitude=0.02)
    log = run_closed_loop(load_scenario("4")[0], [0.1, 0.15, -0.1, 0.0, 0.0, 0.0], RunOptions(steps=40, plant=ps)).log
    report = identify_log(log)
    assert report.axes["roll"].first_delay.delay == pytest.approx(0.02, abs=1e-6)
    files = write_identified(report, tmp_path / "id", scenarios=["experiment-nmpc-t"])
    out = Path(files["scenarios"][0])
    assert files["kappas"] == {str(out): 12.0}
    text = out.read_text()
    assert "kappa = 12.0" in text and "the file's κ = 6 is not certified" in text
    sc = load_scenario(out)[0]
    loop = sc.design.spec.loop
    assert sc.design.spec.kappa == 12.0
    assert loop.delay_attitude == 0.0 and loop.tau_roll == pytest.approx(0.395, abs=0.005)   # τ takes L in
    assert any("cannot be certified with the fitted dead times" in n for n in files["notes"])
    six = tmp_path / "six.toml"                        # the same file at the packaged κ: refused
    six.write_text(text.replace("kappa = 12.0", "kappa = 6.0"))
    with pytest.raises(CertificateError, match="μ = .* <= 0"):
        load_scenario(six)
    # the bias level of identified files (the nominal file's 0.02 guards against an unknown loop)
    nominal = load_scenario("experiment-nmpc-t")[0].settings.estimator
    assert sc.settings.estimator["disturbance_std"] == 0.04 and nominal["disturbance_std"] == 0.02
    assert sc.settings.estimator["attitude_std"] == nominal["attitude_std"]
    r = run_closed_loop(sc, options=RunOptions(steps=40, plant=ps))
    p = np.linalg.norm(r.states[:, :3], axis=1)
    assert r.completed and p[25:].max() <= 0.05 * p[0]


def test_identified_bias_level_is_raised_never_lowered():
    """write_identified's estimator lines: the level replaces a lower one (the whole table written,
    since a base file's tables merge key by key), a file at or above it and None keep the file's,
    and a design without a bias writes nothing."""
    from thrust_nmpc.analysis.identification import _estimator_lines
    lines, why = _estimator_lines({"settings": {"estimator": {"disturbance_std": 0.02, "attitude_std": 0.0035}}}, 0.04)
    assert lines[0] == "[settings]" and lines[-1] == "estimator = { disturbance_std = 0.04, attitude_std = 0.0035 }"
    assert "the file's 0.02" in why
    assert _estimator_lines({"settings": {"estimator": {"disturbance_std": 0.05}}}, 0.04) == ([], "")
    assert _estimator_lines({}, 0.04) == ([], "")       # the estimator's default level (0.05) is above it
    assert _estimator_lines({"settings": {"estimator": {"disturbance_std": 0.02}}}, None) == ([], "")
    assert _estimator_lines({"settings": {"estimator": {"disturbance_std": 0.02}}, "design": {"offset_free": False}}, 0.04) == ([], "")


# ---------------------------------------------------------------- fuzzed CSV logs: exit 0, 1 or 2, one line
_CELL = st.one_of(st.floats(-1e3, 1e3, allow_nan=False), st.just(""), st.just("nan"), st.just("inf"), st.just("abc"),
                  st.integers(-5, 5))
_COLS = st.lists(st.sampled_from(["t", "phi_cmd", "phi_meas", "phi", "phi_true", "T", "T_true", "theta_cmd", "x"]),
                 min_size=0, max_size=5, unique=True)


@settings(max_examples=20, deadline=None)
@given(_COLS, st.integers(0, 25), st.data())
def test_fuzzed_csv_logs_exit_cleanly(tmp_path_factory, cols, rows, data):
    import csv
    path = tmp_path_factory.mktemp("fuzz") / "log.csv"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        if cols:
            w.writerow(cols)
        for i in range(rows):
            w.writerow([(0.01 * i if c == "t" and data.draw(st.booleans()) else data.draw(_CELL)) for c in cols])
    import contextlib
    import io
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(["identify", str(path)])
    assert rc in (0, 1, 2)
    if rc == 2:
        lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("thrust-nmpc: error: ") and "Traceback" not in err.getvalue()


@pytest.mark.parametrize("text, message", [("t,phi_cmd,phi_meas\n", "a header but no rows"),
                                           ("", "not a readable CSV table"),
                                           ("t,phi_cmd,phi_meas\n" + "".join(f"{0.01 * i},{int(i > 4) * 0.1},\n" for i in range(20)),
                                            "'phi_meas' is blank, NaN or infinite at row 0")])
def test_header_only_and_blank_cells_exit_2(tmp_path, capsys, text, message):
    path = tmp_path / "log.csv"
    path.write_text(text)
    assert main(["identify", str(path)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_identify_then_fly_on_a_rotorpy_variant(tmp_path, vehicle):
    """The workflow, light: a closed-loop log on rotorpy with half its attitude gains (u_loc (22),
    3 s), identify, write the files, fly the identified NMPC-t on the same variant for 1 s.  The
    identified time constants are within 20 % (roll) and 5 % (thrust) of the 63 % step times
    measured open loop on the variant."""
    from thrust_nmpc.campaigns.flight_matrix import Cell, step_response_times
    from thrust_nmpc.io import load_scenario
    from thrust_nmpc.simulation.closed_loop import RunOptions, run_closed_loop
    variant = {"kp_att": 155.0, "kd_att": 28.5}
    plant = PlantSettings(kind="rotorpy", rotorpy_params=variant, delay_steps=1)
    log = run_closed_loop(load_scenario("4")[0], [0.1, 0.15, -0.1, 0.0, 0.0, 0.0], RunOptions(steps=30, plant=plant)).log
    report = identify_log(log)
    # the packaged u-NMPC's relaxed-DP certificate does not hold for this slow loop's dead-time model with
    # the file's tuning (docs/flight-certificates.md §4): the fit without dead time is written, and says so
    u = write_identified(report, tmp_path / "u", scenarios=["experiment-u-nmpc"], source="rotorpy kp/kd x 0.5")
    assert any("cannot be certified with the fitted dead times" in n for n in u["notes"])
    u_loop = load_scenario(u["scenarios"][0])[0].design.spec.loop
    assert u_loop.delay_attitude == 0.0 and u_loop.tau_roll > report.axes["roll"].first_delay.tau
    files = write_identified(report, tmp_path, scenarios=["experiment-nmpc-t"], source="rotorpy kp/kd x 0.5")
    measured = step_response_times(Cell("rotorpy", "kp_att & kd_att", 0.5, "", {"rotorpy_params": variant}), vehicle)
    loop = load_scenario(files["scenarios"][0])[0].design.spec.loop
    # with the rate-cost designs the fit with dead time is written: its 63 % time is L + τ
    assert loop.delay_attitude + loop.tau_roll == pytest.approx(measured["t63_roll_s"], rel=0.2)
    assert loop.tau_thrust == pytest.approx(measured["t63_thrust_s"], rel=0.05)
    sc = load_scenario(files["scenarios"][0])[0]
    r = run_closed_loop(sc, options=RunOptions(steps=10, plant=plant))
    assert r.completed and sc.design.spec.vehicle.contains_input(r.inputs, tol=1e-9).all()
    p = np.linalg.norm(r.states[:, :3], axis=1)
    assert p[-1] < 0.7 * p[0]


def test_second_order_log_writes_order_2_or_says_why(tmp_path):
    """A ringing loop (ζ 0.5, ω 15.4 rad/s) logged at 10 Hz: order 2 is supported; --write gives the
    designs a Q for the rate states when the model has them, and falls back to the first-order fit
    with a note when the files' tuning cannot be certified with it."""
    from thrust_nmpc.io import load_scenario
    from thrust_nmpc.model.inner_loop import InnerLoop
    dt, n = 0.1, 80
    u = np.where((np.arange(n) // 10) % 2 == 1, 0.1, 0.0)
    y = simulate_second_order(u, 0.0, 0.5, 15.4, 1.0, 0.0, dt)
    report = identify_log(pd.DataFrame({"t": np.arange(n) * dt, "phi": u, "phi_true": y, "theta": u, "theta_true": y}))
    assert all(r.order == 2 for r in report.axes.values())
    files = write_identified(report, tmp_path, scenarios=["experiment-nmpc-t", "experiment-u-nmpc"])
    loops = [load_scenario(f)[0].design.spec.loop for f in files["scenarios"]]
    if "order" in InnerLoop.__dataclass_fields__ and files["inner_loop"].get("order") == 2:
        assert all(lp.order == 2 and lp.omega_roll == pytest.approx(15.4, rel=1e-3) for lp in loops)
    else:       # the first-order fit, with its dead time when every design has a rate cost (the packaged pair)
        roll = report.axes["roll"]
        fit = roll.first_delay if "delay_attitude" in files["inner_loop"] else roll.first
        assert all(lp.tau_roll == pytest.approx(fit.tau, abs=1e-4) for lp in loops)
        assert any("second-order" in n for n in files["notes"])
