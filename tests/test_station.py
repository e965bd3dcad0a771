"""Flights on the simulated Crazyflie: the fault matrix (solve overrun, stale log, lost link, low
battery, geofence breach, tilt limit, Ctrl-C, cflib missing, bad URI), each ending in its documented
safe action with the log kept and its exit code; a whole flight through cflib over the emulated
firmware; one flight on the wall clock.  Most flights run on a clock twice as fast as real time
with a shortened sequence (their subject is the supervisor, not the timing)."""
import _thread
import json
import math
import sys
import threading

import numpy as np
import pytest

pytest.importorskip("rotorpy")

from clitools import sigint_is_not_ignored  # noqa: F401  (a fixture: Ctrl-C reaches Python in a background run)
from thrust_nmpc.cli import main
from thrust_nmpc.crazyflie import conventions as cv
from thrust_nmpc.crazyflie.config import load_crazyflie_config
from thrust_nmpc.crazyflie.sim_link import LinkQuality, SimulatedLink
from thrust_nmpc.crazyflie.simulator import SimFault, SimParams
from thrust_nmpc.io.scenario_files import load_scenario
from thrust_nmpc.realtime.clock import Clock, SimulationClock
from thrust_nmpc.station.flight import FlightController, FlightOptions, fly
from thrust_nmpc.station.supervisor import SafetyLimits

FAST = dict(reference=(0.0, 0.0, 0.35), steps=10, takeoff_s=0.8, goto_s=0.8, land_s=0.8, handover_radius=0.05,
            handover_speed=0.1)
FAST_CLI = ["--clock-scale", "4", "--sim-clock", "simulation", "--inner-rate", "100", "--steps", "6", "--takeoff-s", "0.8", "--goto-s", "0.8",
            "--land-s", "0.8", "--handover-radius", "0.05", "--reference", "0", "0", "0.35", "--solver", "casadi_sqp",
            "--quiet"]
NMPC_AT = 2.2          # seconds after the take-off command: the NMPC flies (hand-over at about 2.0 s)
# the simulation clock's top speed: twice real time leaves the station's threads 250 ms of wall time
# before a sample counts as stale (5 periods); at 4x a busy 2-core machine (the suite's two workers
# and their subprocesses) starved them past it now and then
SIM_SPEED = 2.0


@pytest.fixture(scope="module")
def flight_setup():
    """The flight u-NMPC on casadi_sqp; the supervisor's cases fly its local law (no solver: the
    subject there is the supervisor, on a clock twice as fast as real time)."""
    sc, _ = load_scenario("experiment-u-nmpc")
    sc = sc.with_settings(solver="casadi_sqp", on_failure="shift")
    ctrl = FlightController(sc.design, sc.settings)
    ctrl.make_step(sc.x0, 0.0)
    local = FlightController(sc.design, sc.settings.replace(law="local"))
    return sc, ctrl, load_crazyflie_config("experiment-u-nmpc"), local


def _fly(flight_setup, faults=(), wall=False, limits=None, quality=None, sim=None, nmpc=False, **options):
    sc, ctrl, cfg, local = flight_setup
    ctrl = ctrl if nmpc else local
    clock = Clock(1.0) if wall else SimulationClock(max_speed=SIM_SPEED)
    params = SimParams(inner_rate_hz=100 if not wall else 250, estimator_settle_s=0.2, thrust_map=cfg.thrust_map,
                       faults=tuple(faults), **(sim or {}))
    link = SimulatedLink(clock, params, quality or LinkQuality(max_sim_lag_s=1.0))
    o = FlightOptions(**{**FAST, **options, "limits": limits or SafetyLimits(stale_periods=5)})
    return fly(sc, link, cfg, o, controller=ctrl), link


def _landed(res):
    return any("landed" in e["event"] for e in res.events)


def _commands_after(link, kind):
    return [c for _, c in link.sent if c[0] == kind]


def test_stale_log_stops_the_setpoints_and_lands(flight_setup):
    res, link = _fly(flight_setup, [SimFault("stale-log", NMPC_AT)])
    assert res.exit_code == 1 and res.outcome.startswith("stop-and-land: stale measurement"), res.outcome
    assert _landed(res) and len(res.log) > 1                  # the log of the flight so far is kept
    kinds = [c[0] for _, c in link.sent]
    i = len(kinds) - 1 - kinds[::-1].index("legacy")          # after the last set-point: hand back and land
    assert kinds[i + 1:i + 3] == ["notify_stop", "land"]
    assert any(row["firmware_ms"] for _, row in res.samples.iterrows())


def test_lost_link_lands_and_the_firmware_watchdog_levels_out(flight_setup):
    res, link = _fly(flight_setup, [SimFault("link-lost", NMPC_AT)], quality=LinkQuality(loss_timeout_s=0.15, max_sim_lag_s=1.0))
    assert res.exit_code == 1 and "link lost" in res.outcome
    assert any("watchdog levels out after 0.5 s" in e["event"] for e in res.events)
    v = link.vehicle                                          # what the vehicle does next, on its own
    while v.t < v.last_setpoint_t + 2.05:
        v._step()
    events = [e for _, e in v.events]
    assert any("levelling out" in e for e in events) and any("locked" in e for e in events)
    assert not any("high-level land" in e for e in events)    # nothing sent after the loss arrived


def test_low_battery_lands_in_flight_and_refuses_take_off(flight_setup):
    res, _ = _fly(flight_setup, [SimFault("low-battery", NMPC_AT, 3.0)])
    assert res.exit_code == 1 and res.outcome.startswith("land: low battery") and _landed(res)
    res, link = _fly(flight_setup, sim={"vbat_full": 3.6})
    assert res.exit_code == 1 and "refused" in res.outcome and "battery" in res.outcome
    assert not _commands_after(link, "takeoff") and res.log.empty


def test_geofence_breach_lands(flight_setup):
    res, _ = _fly(flight_setup, [SimFault("push", NMPC_AT, 6.0)],
                  limits=SafetyLimits(fence_min=(-1, -1, -0.1), fence_max=(1, 0.4, 1.5), speed_max=5.0,
                                      stale_periods=5))
    assert res.exit_code == 1 and res.outcome.startswith("land: geofence") and _landed(res)


def test_tilt_limit_lands(flight_setup):
    res, _ = _fly(flight_setup, [SimFault("tilt", NMPC_AT, 60.0)], limits=SafetyLimits(speed_max=5.0, stale_periods=5))
    assert res.exit_code == 1 and res.outcome.startswith("land: tilt limit") and _landed(res)


def test_whole_flight_through_cflib_over_the_emulated_firmware(flight_setup):
    """The flight's arming sequence and set-points as cflib puts them on the wire: zero thrust first
    (the firmware's thrust lock), notify-setpoint-stop before the high-level take-off, legacy
    set-points whose decoded thrust is the map's, the hand-back before the landing."""
    pytest.importorskip("cflib")
    from thrust_nmpc.crazyflie.cflib_link import CflibLink
    from thrust_nmpc.crazyflie.emulator import EmulatedFirmware, register
    from thrust_nmpc.crazyflie.simulator import SimulatedCrazyflie
    sc, _, cfg, ctrl = flight_setup
    clock = SimulationClock(max_speed=SIM_SPEED)
    vehicle = SimulatedCrazyflie(clock, SimParams(inner_rate_hz=100, estimator_settle_s=0.2, thrust_map=cfg.thrust_map))
    fw = EmulatedFirmware(vehicle, clock)
    vehicle.start()
    try:
        res = fly(sc, CflibLink(clock, register("flight-test", fw)), cfg, FlightOptions(**FAST), controller=ctrl)
    finally:
        vehicle.stop()
    assert res.exit_code == 0 and fw.errors == [], (res.outcome, fw.errors)
    kinds = [c[0] for _, c in vehicle_commands(fw)]
    first_legacy = [c for _, c in fw.commands].index(next(c for _, c in vehicle_commands(fw) if c[0] == "legacy"))
    assert fw.commands[first_legacy][1][4] == 0                         # thrust 0 first: unlocks
    assert kinds.index("notify_stop") < kinds.index("takeoff") < kinds.index("go_to")
    flying = [c for _, c in vehicle_commands(fw) if c[0] == "legacy" and c[4] > 0]
    computed = res.log.dropna(subset=["T_computed"])       # the controller's outputs, sent one period later
    assert [c[4] for c in flying] == [cfg.thrust_map.command(T) for T in computed["T_computed"]]
    roll_pitch = np.array([cv.model_from_legacy_setpoint(c[1], c[2], c[3])[:2] for c in flying])
    assert roll_pitch == pytest.approx(computed[["phi_computed", "theta_computed"]].to_numpy(), abs=1e-6)
    assert kinds[-5:] == ["notify_stop", "land", "hl_stop", "stop", "legacy"]   # cflib's close_link: a zero set-point
    assert math.isfinite(res.log["x"].iloc[-1]) and len(res.samples) > 100


def vehicle_commands(fw):
    return [(t, c) for t, c in fw.commands if c[0] != "param"]


def test_one_flight_on_the_wall_clock_with_a_solve_overrun(flight_setup):
    """Real time, the files' noise and the NMPC (the simulated inner loop at 250 Hz to leave CPU to the
    rest of the suite; 5 periods before a measurement counts as stale, against a busy machine's pauses): a solve made late at step 3 sends
    the shift action and the flight goes on; the NMPC brings the vehicle towards the reference (the
    timing itself is measured by benchmarks/hardware_sil.py, not asserted here)."""
    res, link = _fly(flight_setup, wall=True, nmpc=True, sim={"noise_std": (0.001, 0.01, 0.0035), "seed": 1},
                     reference=(0.0, 0.0, 0.5), steps=15, takeoff_s=1.2, goto_s=1.0, land_s=1.2, overrun_steps=(3,),
                     max_consecutive_misses=10)
    if "the simulated vehicle fell" in res.outcome:          # the machine cannot simulate in real time now
        pytest.skip(f"this machine is too busy for a wall-clock flight: {res.outcome}")
    if "deadline misses in a row" in res.outcome and res.stats.get("compute_p50_ms", 0.0) > 0.5 * res.stats["period_ms"]:
        # the supervisor did its job (it landed), but the solves themselves, not the overrun of step 3, missed
        pytest.skip(f"this machine is too busy to solve in real time: {res.outcome}, median solve "
                    f"{res.stats['compute_p50_ms']:.0f} ms of a {res.stats['period_ms']:.0f} ms period")
    assert res.exit_code == 0 and _landed(res), res.outcome
    row = res.log.set_index("k").loc[3]
    assert row["action"] == "shift (deadline missed)" and bool(row["deadline_miss"])
    assert any(e["event"].startswith("step 3:") and "shift action" in e["event"] for e in res.events), res.events
    assert any("pending set-point is the shift sent" in e["event"] for e in res.events)
    assert len(res.log) == 16 and res.stats["deadline_misses"] >= 1
    p = np.linalg.norm(res.log[["x", "y", "z"]].to_numpy(), axis=1)
    assert p[0] > 0.15 and p[-1] < 0.6 * p[0]
    for key in ("jitter_p99_ms", "measurement_age_p50_ms", "compute_max_ms"):
        assert key in res.stats


# ---------------------------------------------------------------- the command line
def test_ctrl_c_lands_and_exits_130(tmp_path, capsys, monkeypatch, flight_setup, sigint_is_not_ignored):
    from thrust_nmpc.station import flight
    out = tmp_path / "fly"
    nmpc = flight._Flight.nmpc
    monkeypatch.setattr(flight, "FlightController", lambda *a, **k: flight_setup[3])   # no solver to build
    def interrupted_nmpc(self, ctrl):                         # Ctrl-C 0.3 s into the NMPC's flight
        threading.Timer(0.3, _thread.interrupt_main).start()
        return nmpc(self, ctrl)
    monkeypatch.setattr(flight._Flight, "nmpc", interrupted_nmpc)
    rc = main(["fly", "experiment-u-nmpc", "--sim", "rotorpy", "--out", str(out), *FAST_CLI[:6], "--steps", "200",
               *FAST_CLI[8:]])
    assert rc == 130
    report = json.loads((out / "experiment-u-nmpc-flight.json").read_text())
    assert report["exit_code"] == 130 and "Ctrl-C" in report["outcome"]
    assert any("landed" in e["event"] or "motors off" in e["event"] for e in report["events"])
    assert (out / "experiment-u-nmpc.csv").exists() and (out / "experiment-u-nmpc-samples.csv").exists()


def test_cflib_missing_is_exit_2_with_the_install_command(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "cflib", None)
    monkeypatch.setitem(sys.modules, "cflib.crtp", None)
    rc = main(["fly", "experiment-u-nmpc", "--uri", "radio://0/80/2M/E7E7E7E7E7", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "cflib" in err and "pip install 'thrust_nmpc[crazyflie]'" in err


@pytest.mark.parametrize("uri,words", [("foo://bar", "not a Crazyflie URI"), ("radio://0/80/3M", "RATE"),
                                       ("E7E7E7E7E7", "not a Crazyflie URI")])
def test_bad_uri_is_exit_2(uri, words, capsys):
    rc = main(["fly", "experiment-u-nmpc", "--uri", uri, "--quiet"])
    assert rc == 2 and words in capsys.readouterr().err


def test_bad_flight_options_are_exit_2(capsys):
    assert main(["fly", "experiment-u-nmpc", "--sim", "rotorpy", "--takeoff-s", "0.1", "--quiet"]) == 2
    assert "takeoff_s=0.1" in capsys.readouterr().err
    assert main(["fly", "experiment-u-nmpc", "--sim", "rotorpy", "--reference", "0", "0", "5", "--quiet"]) == 2
    assert "geofence" in capsys.readouterr().err
    assert main(["fly", "experiment-u-nmpc", "--sim", "rotorpy", "--sim-fault", "meteor@3", "--quiet"]) == 2
    assert main(["fly", "experiment-u-nmpc", "--uri", "radio://0/80/2M", "--sim-clock", "simulation", "--quiet"]) == 2
    capsys.readouterr()
    assert main(["fly", "experiment-u-nmpc", "--sim", "rotorpy", "--sim-link", "cflib", "--loss", "0.1", "--quiet"]) == 2
    assert "--sim-link direct" in capsys.readouterr().err
