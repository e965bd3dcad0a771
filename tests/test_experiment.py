"""Section VII in simulation: the richer plant, yaw updates, delay, mismatch, noise, sweep; the
experiment files (the flight controllers and the paper's uncompensated ones on the same plant)."""
import numpy as np
import pandas as pd
import pytest

from thrust_nmpc.errors import ParameterError
from thrust_nmpc.io import load_scenario, scenario_path
from thrust_nmpc.model import step
from thrust_nmpc.scenarios import main
from thrust_nmpc.simulation import PlantSettings, RunOptions, SimulatedPlant, assess, robustness_sweep, run_closed_loop


KEYS = ["experiment-nmpc-t", "experiment-u-nmpc", "experiment-nmpc-t-paper", "experiment-u-nmpc-paper"]


@pytest.fixture(scope="module")
def exp():
    return {k: load_scenario(scenario_path(k))[0] for k in KEYS}


def test_zero_mismatch_plant_is_model_1(vehicle):
    rng = np.random.default_rng(4)
    for _ in range(20):
        psi = rng.uniform(-np.pi, np.pi)
        pl = SimulatedPlant(vehicle, PlantSettings(yaw0=psi), steps=2)
        x = rng.normal(size=6)
        u = rng.uniform([5, -0.17, -0.17], [15, 0.17, 0.17])
        pl.reset(x)
        pl.advance(0, u)
        np.testing.assert_allclose(pl.state, step(x, u, psi, vehicle), atol=1e-9)


def test_zero_mismatch_reproduces_nominal_closed_loop(exp):
    for sc in (exp["experiment-nmpc-t-paper"], exp["experiment-u-nmpc-paper"]):
        nominal = run_closed_loop(sc, options=RunOptions(plant=PlantSettings(), steps=30))
        ref = run_closed_loop(sc.replace(plant=None), options=RunOptions(steps=30))
        np.testing.assert_allclose(nominal.states, ref.states, atol=1e-8)


def test_experiment_files(exp):
    """The flight files: inner-loop-aware, offset-free, delay-aware designs; the paper files: Tables
    III/IV on model (1), uncompensated; all four on the same plant (the Crazyflie's inner loop)."""
    from thrust_nmpc.certificates.flight import FlightDesign
    for key in KEYS:
        p = exp[key].plant
        assert (p.delay_steps, p.taus, p.tau_thrust, p.gain_thrust, p.yaw_model) == (
            1, (0.13, 0.13), 0.1, 0.97, "random_walk")
    for key in ("experiment-nmpc-t", "experiment-u-nmpc"):
        s = exp[key]
        assert isinstance(s.design, FlightDesign) and s.design.spec.offset_free
        assert s.settings.delay_steps == 1          # delay_compensation = true
        assert s.design.spec.loop.tau_roll == 0.13 and s.design.spec.loop.tau_thrust == 0.1
    assert exp["experiment-u-nmpc"].design.spec.N == exp["experiment-u-nmpc"].design.N_min == 78
    assert exp["experiment-u-nmpc-paper"].design.spec.N == 10
    for key in ("experiment-nmpc-t-paper", "experiment-u-nmpc-paper"):
        assert exp[key].settings.delay_steps == 0   # delay_compensation = false: the paper's controller


@pytest.mark.parametrize("key", ["experiment-nmpc-t-paper", "experiment-u-nmpc-paper"])
def test_delay_and_lag_stabilized_with_compensation(exp, key):
    """Documented range: one-step delay with compensation and a 0.05 s attitude lag."""
    sc = exp[key].with_settings(delay_steps=1)
    r = run_closed_loop(sc, options=RunOptions(plant=PlantSettings(tau_roll=0.05, tau_pitch=0.05, delay_steps=1), steps=100))
    a = assess(r, sc.design.spec.vehicle)
    assert a["stabilized"] and a["inputs_in_U"]
    assert np.linalg.norm(r.states[-1, :3]) < 0.01


@pytest.mark.parametrize("key", ["experiment-nmpc-t-paper", "experiment-u-nmpc-paper"])
def test_delay_without_compensation_is_a_bounded_limit_cycle(exp, key):
    """The paper's way (input of x_k applied at k+1, no compensation): practically stable, inputs in
    U, but a limit cycle of about 2-2.5 cm remains (docs/reproduction.md)."""
    sc = exp[key]
    r = run_closed_loop(sc, options=RunOptions(plant=PlantSettings(delay_steps=1), steps=100))
    a = assess(r, sc.design.spec.vehicle)
    assert r.completed and a["inputs_in_U"] and not a["stabilized"]
    assert 0.005 < a["amplitude_m"] < 0.03 and np.abs(r.states[-20:, :3]).max() < 0.05


def test_nmpc_t_with_lag_and_uncompensated_delay_loses_feasibility(exp):
    """Attitude lag 0.05 s + one-step delay, no compensation: the NMPC-t problem (N_T = 5) becomes
    infeasible at k = 6; the run stops and keeps its log; the ``shift`` policy bridges the step."""
    sc = exp["experiment-nmpc-t-paper"]
    ps = PlantSettings(tau_roll=0.05, tau_pitch=0.05, delay_steps=1)
    r = run_closed_loop(sc, options=RunOptions(plant=ps, steps=100))
    assert not r.completed and "solve failed at step 6" in r.stopped and len(r.log) == 7
    r2 = run_closed_loop(sc.with_settings(on_failure="shift"), options=RunOptions(plant=ps, steps=100))
    assert r2.completed and (r2.log["action"] == "shift (solve failed)").sum() >= 1
    assert sc.design.spec.vehicle.contains_input(r2.inputs, tol=1e-9).all()


@pytest.mark.parametrize("key", ["experiment-u-nmpc-paper", "experiment-nmpc-t"])
def test_yaw_is_measured_and_updated_each_step(exp, key):
    r = run_closed_loop(exp[key], options=RunOptions(steps=30))
    L = r.log.iloc[:-1]
    assert L["yaw_true"].nunique() > 20 and L["psi"].nunique() > 20
    # the controller's yaw is the measured one: true yaw plus the seeded noise of std 0.0035 rad
    err = (L["psi"] - L["yaw_true"]).to_numpy()
    assert 0.0005 < err.std() < 0.01
    assert (L["delay_steps"] == 1).all()
    # the command applied at k is the one computed at k - 1
    np.testing.assert_allclose(L["T"].to_numpy()[1:], L["T_computed"].to_numpy()[:-1])
    assert L["T"].iloc[0] == pytest.approx(9.81)


def test_noise_reproducible_from_seed(exp):
    sc = exp["experiment-nmpc-t"]
    a = run_closed_loop(sc, options=RunOptions(steps=15))
    b = run_closed_loop(sc, options=RunOptions(steps=15))
    pd.testing.assert_frame_equal(a.log.drop(columns=["prepare_s", "solve_s", "total_s"]),
                                  b.log.drop(columns=["prepare_s", "solve_s", "total_s"]))
    from dataclasses import replace
    c = run_closed_loop(sc, options=RunOptions(steps=15, plant=replace(sc.plant, seed=7)))
    assert np.abs(c.log["y_meas"].to_numpy()[:-1] - a.log["y_meas"].to_numpy()[:-1]).max() > 1e-4


def test_plant_lags_gains_and_wind_match_the_inner_loop_model(vehicle):
    """The plant (solve_ivp) and the inner-loop prediction model (exact lags, RK4) agree when their
    parameters do: per-axis attitude lags and gains, the motor lag, a thrust gain and a constant
    acceleration disturbance (the model's bias state)."""
    from thrust_nmpc.model.inner_loop import Discretisation, InnerLoop, Layout, step_array
    loop = InnerLoop(tau_roll=0.12, tau_pitch=0.16, gain_roll=0.92, gain_pitch=1.05, tau_thrust=0.08,
                     gain_thrust=0.97, substeps=8)
    lay = Layout(thrust=True, disturbance=True)
    disc = Discretisation.of(loop, vehicle.dt, lay)
    ps = PlantSettings(tau_roll=0.12, tau_pitch=0.16, gain_roll=0.92, gain_pitch=1.05, tau_thrust=0.08, gain_thrust=0.97,
                       disturbance=(0.3, -0.2, 0.1), yaw0=0.7)
    rng = np.random.default_rng(3)
    pl = SimulatedPlant(vehicle, ps, steps=3)
    pl.reset(rng.normal(size=6))
    for k in range(3):
        x = np.r_[pl.state, pl.out[1], pl.out[2], pl.out[0], ps.disturbance]
        u = rng.uniform([8, -0.17, -0.17], [12, 0.17, 0.17])
        pl.advance(k, u)
        xm = step_array(x, u, 0.7, loop, lay, disc, vehicle.g)
        np.testing.assert_allclose(pl.state, xm[:6], atol=1e-8)
        np.testing.assert_allclose(pl.out, [xm[8], xm[6], xm[7]], atol=1e-12)


def test_plant_measures_the_attitude_when_asked(vehicle):
    pl = SimulatedPlant(vehicle, PlantSettings(tau_roll=0.1, tau_pitch=0.1, measure_attitude=True), steps=2)
    pl.reset(np.zeros(6))
    pl.advance(0, [9.81, 0.1, -0.05])
    x, _ = pl.measure(1)
    assert x.shape == (8,)
    np.testing.assert_allclose(x[6:], 0.1 * (1 - np.exp(-1.0)) * np.array([1, -0.5]), rtol=1e-9)


def test_plant_settings_errors():
    with pytest.raises(ParameterError, match="tau_roll=-1"):
        PlantSettings(tau_roll=-1)
    with pytest.raises(ParameterError, match="delay_steps=1.5"):
        PlantSettings(delay_steps=1.5)
    with pytest.raises(ParameterError, match="yaw_model='spin'"):
        PlantSettings(yaw_model="spin")
    with pytest.raises(ParameterError, match="gain_pitch"):
        PlantSettings(gain_pitch=0.0)
    with pytest.raises(ParameterError, match="tau_thrust=-0.1"):
        PlantSettings(tau_thrust=-0.1)
    with pytest.raises(ParameterError, match="disturbance="):
        PlantSettings(disturbance=(0.1, 0.2))


def test_robustness_sweep_small_grid(exp):
    pts, summ = robustness_sweep(exp["experiment-nmpc-t-paper"], grid={"tau_roll_pitch": [0.0, 0.1, 0.3], "delay_steps": [0, 1]})
    s = summ.set_index("axis")["largest_stabilized"]
    assert s["tau_roll_pitch"] == 0.1 and s["delay_steps"] == 0 and s["delay_steps (compensated)"] == 1
    assert (pts["inputs_in_U"]).all()


def test_experiment_cli(tmp_path):
    assert main(["experiment", "--steps", "6", "--out", str(tmp_path), "--quiet", "--mode", "persistent",
                 "--paper"]) == 0
    for f in ["experiment-nmpc-t.csv", "experiment-u-nmpc.csv", "experiment-nmpc-t-paper.csv",
              "experiment-u-nmpc-paper.csv", "experiment_table.csv", "experiment_table.md",
              "fig7.png", "fig8.png", "fig9.png"]:
        assert (tmp_path / f).stat().st_size > 0, f
    df = pd.read_csv(tmp_path / "experiment-u-nmpc.csv")
    for c in ["k", "t", "x", "y", "z", "vx", "vy", "vz", "T", "phi", "theta", "status", "iterations", "solve_s",
              "total_s", "psi", "yaw_true", "delay_steps", "phi_true", "theta_true", "T_true"]:
        assert c in df.columns
    t = pd.read_csv(tmp_path / "experiment_table.csv")
    assert ((t["over_budget_share"] >= 0) & (t["over_budget_share"] <= 1)).all()
    assert t["paper_convergence_s"].tolist() == [1.5, 3.0, 1.5, 3.0]
    assert t["delay_compensation"].tolist() == [True, True, False, False]
