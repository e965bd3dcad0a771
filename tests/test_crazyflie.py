"""The Crazyflie side: conventions, thrust map, log blocks, the simulated vehicle's signs, and the wire
format — cflib's real commander, high-level commander, parameters and log configuration driven over
a cflib link driver that emulates the firmware, each packet decoded with the firmware's struct
layouts (thrust_nmpc/crazyflie/firmware.py, transcribed from crazyflie-firmware with citations)."""
import math
import struct
import time

import numpy as np
import pytest

from thrust_nmpc.crazyflie import conventions as cv
from thrust_nmpc.crazyflie.config import CrazyflieConfig, ThrustMap, load_crazyflie_config
from thrust_nmpc.crazyflie.firmware import (LOG_MAX_LEN, decode_generic, decode_high_level, decode_legacy_setpoint,
                                            decode_log_control, encode_log_data)
from thrust_nmpc.crazyflie.log_blocks import (CONVERGENCE_VARIABLES, STATE_VARIABLES, LogVariable, SampleAssembler,
                                              split_blocks)
from thrust_nmpc.errors import ParameterError
from thrust_nmpc.realtime.clock import WallClock


# ---------------------------------------------------------------- conventions and the thrust map
def test_legacy_setpoint_units_and_signs():
    roll, pitch, yawrate, thrust = cv.legacy_setpoint(math.radians(5), math.radians(-8), math.radians(10), 40000)
    assert (roll, pitch, yawrate, thrust) == pytest.approx((5.0, -8.0, -10.0, 40000))
    # the firmware's side of the same packet: cflib packs -pitch, the firmware inverts the yaw rate
    phi, theta, rate = cv.model_from_legacy_setpoint(roll, -pitch, yawrate)
    assert (phi, theta, rate) == pytest.approx((math.radians(5), math.radians(-8), math.radians(10)))


def test_estimate_round_trip_and_legacy_pitch():
    est = cv.estimate_from_state([1, 2, 3], [4, 5, 6], 0.1, 0.2, 0.3)
    assert est["stateEstimate.pitch"] == pytest.approx(-math.degrees(0.2))      # legacy: pitch inverted
    assert cv.state_from_estimate(est) == pytest.approx([1, 2, 3, 4, 5, 6])
    assert cv.attitude_from_estimate(est) == pytest.approx((0.1, 0.2, 0.3))


def test_yaw_rate_hold_returns_to_reference():
    assert cv.yaw_rate_hold(0.2, 0.0, gain=1.0) == pytest.approx(-0.2)
    assert cv.yaw_rate_hold(3.1, -3.1, gain=1.0) == pytest.approx(-cv.wrap_angle(6.2))   # the short way round
    assert abs(cv.yaw_rate_hold(2.0, 0.0, gain=10.0)) == pytest.approx(math.radians(30))


def test_thrust_map_inverse_and_limits():
    m = ThrustMap((0.5, 12.0, 3.0))
    for T in (2.0, 9.81, 12.5):
        c = m.command(T)
        assert abs(m.thrust(c) - T) <= (m.thrust(c + 1) - m.thrust(c))       # within one command step
    assert m.command(100.0) == cv.LEGACY_MAX_THRUST and m.command(-1.0) == cv.LEGACY_MIN_THRUST
    assert m.thrust(500) == 0.0                                              # below 1000: motors off
    with pytest.raises(ParameterError, match="increase"):
        ThrustMap((10.0, -5.0))
    with pytest.raises(ParameterError, match="thrust_map"):
        ThrustMap((1.0, 2.0, 3.0, 4.0, 5.0))


def test_crazyflie_table_of_the_packaged_vehicle(tmp_path):
    cfg = load_crazyflie_config("experiment-u-nmpc")
    assert cfg.thrust_map.coefficients == pytest.approx((0.0, 14.545, 0.0))
    assert cfg.thrust_map.command(9.81) == pytest.approx(9.81 / 14.545 * 65535, abs=1)
    bad = tmp_path / "v.toml"
    bad.write_text('g = 9.81\ndt = 0.1\nT_limit = 19.62\neps_c_deg = 10\n[crazyflie]\nthrust_mapp = [0, 14]\n')
    with pytest.raises(ParameterError, match="unknown keys.*thrust_mapp"):
        load_crazyflie_config(bad)
    with pytest.raises(ParameterError, match="battery_land_v"):
        CrazyflieConfig(battery_takeoff_v=3.0, battery_land_v=3.5)


def test_log_blocks_fit_one_packet():
    blocks = split_blocks("state", STATE_VARIABLES, 10)
    assert [b.size for b in blocks] == [24, 24] and all(b.size <= LOG_MAX_LEN for b in blocks)
    assert [v.name for b in blocks for v in b.variables] == [v.name for v in STATE_VARIABLES]
    assert len(split_blocks("x", [LogVariable(f"g.v{i}", "uint16_t") for i in range(14)], 10)) == 2   # 13 + 1
    asm = SampleAssembler(blocks)
    assert asm.add("state0", {"stateEstimate.x": 1.0}, 100, 5.0) is None                 # one block is not a sample
    s = asm.add("state1", {"pm.vbat": 4.0}, 110, 5.004)
    assert s.arrival == 5.0 and s.skew_ms == 10 and s.values["pm.vbat"] == 4.0


def test_log_data_packet_as_log_c_builds_it():
    pk = encode_log_data(3, 0x123456, [(7, 1.5), (2, 513)])
    assert pk[:4] == bytes([3, 0x56, 0x34, 0x12])
    assert struct.unpack("<fH", pk[4:]) == (1.5, 513)
    with pytest.raises(ValueError, match="LOG_MAX_LEN"):
        encode_log_data(1, 0, [(7, 0.0)] * 7)


# ---------------------------------------------------------------- the simulated vehicle's signs
@pytest.fixture(scope="module")
def sim_vehicle():
    pytest.importorskip("rotorpy")
    from thrust_nmpc.crazyflie.simulator import SimParams, SimulatedCrazyflie

    def make():
        v = SimulatedCrazyflie(WallClock(), SimParams(pad=(0, 0, 1.0)))
        v.emit = lambda *a: None
        v.rp["rotor_speeds"][:] = 1786.0
        return v
    return make


@pytest.mark.parametrize("phi,theta,axis,sign", [(0.0, 0.1, 0, 1), (0.1, 0.0, 1, -1)])
def test_simulated_vehicle_follows_the_model_signs(sim_vehicle, phi, theta, axis, sign):
    """A positive pitch θ of the model accelerates towards +x, a positive roll towards −y (model (3)
    at ψ = 0), sent as cflib sends them and decoded as the firmware does."""
    v = sim_vehicle()
    roll, pitch, yawrate, thrust = cv.legacy_setpoint(phi, theta, 0.0, v.p.thrust_map.command(9.81 / math.cos(0.1)))
    v._handle(("legacy", 0.0, 0.0, 0.0, 0))
    v._handle(("legacy", roll, -pitch, yawrate, thrust))      # cflib's packing
    for _ in range(150):
        v._step()
    assert sign * v.rp["v"][axis] > 0.08                      # ≈ g tan(0.1) (0.3 s − the attitude lag)
    assert abs(v.rp["v"][1 - axis]) < 0.01
    assert abs(v.rp["v"][2]) < 0.05                           # the thrust map holds the altitude


def test_simulated_vehicle_watchdog_and_thrust_lock(sim_vehicle):
    v = sim_vehicle()
    v._handle(("legacy", 0.0, 0.0, 0.0, 40000))               # no zero set-point first: the thrust stays locked
    assert v.setpoint[3] == 0 and v.mode == "idle"
    v._handle(("legacy", 0.0, 0.0, 0.0, 0))
    v._handle(("legacy", 0.0, 0.0, 0.0, 40000))
    assert v.mode == "rpyt" and v.setpoint[3] == 40000
    v.last_setpoint_t = v.t - 0.51
    v._step()
    assert v.mode == "level"                                  # 0.5 s without a set-point: level out
    v.last_setpoint_t = v.t - 2.01
    v._step()
    assert v.mode == "locked"                                 # 2 s: motors off, locked
    v._handle(("legacy", 0.0, 0.0, 0.0, 0))
    v._handle(("legacy", 0.0, 0.0, 0.0, 40000))
    assert v.mode == "locked"                                 # until reboot


def test_midpoint_integration_matches_rotorpys_step(sim_vehicle):
    v, ref = sim_vehicle(), sim_vehicle()
    cmd = v.p.thrust_map.command(10.0)
    v._handle(("legacy", 0.0, 0.0, 0.0, 0))
    v._handle(("legacy", 3.0, -4.0, 0.0, cmd))
    st = {k: np.array(x, float) for k, x in ref.rp.items()}
    T = v.p.thrust_map.thrust(cmd)
    for _ in range(200):                                      # 0.4 s, inside the watchdog's 0.5 s
        v._step()
        st = ref.vehicle.step(st, {"cmd_thrust": v.mass * T, "cmd_q": v._quat(math.radians(3), math.radians(4), 0.0)},
                              v.h)
    assert np.abs(np.r_[v.rp["x"], v.rp["v"]] - np.r_[st["x"], st["v"]]).max() < 2e-3


# ---------------------------------------------------------------- the wire format through cflib
@pytest.fixture(scope="module")
def cflib_over_emulator():
    pytest.importorskip("cflib")
    from thrust_nmpc.crazyflie.cflib_link import CflibLink
    from thrust_nmpc.crazyflie.emulator import EmulatedFirmware, register
    clock = WallClock()
    fw = EmulatedFirmware(clock=clock)
    link = CflibLink(clock, register("wire-test", fw))
    link.connect(timeout=20)
    yield link, fw
    link.close()


def _packets(fw, port, since):
    return [(ch, d) for p, ch, d in fw.sent[since:] if p == port]


def test_cflib_connects_to_the_emulated_firmware(cflib_over_emulator):
    link, fw = cflib_over_emulator
    assert fw.errors == []
    assert link.cf.platform.get_protocol_version() == 12
    assert link.get_param("stabilizer.controller") == "1"
    n = len(fw.sent)
    link.set_param("kalman.resetEstimation", 1)
    time.sleep(0.2)
    ch, data = _packets(fw, 2, n)[-1]
    assert ch == 2 and struct.unpack("<HB", data) == (fw.param_toc.index("kalman.resetEstimation"), 1)
    link.set_param("kalman.resetEstimation", 0)


def test_legacy_setpoint_on_the_wire(cflib_over_emulator):
    """cflib's send_setpoint as struct CommanderCrtpLegacyValues (crtp_commander_rpyt.c) on port 3:
    the firmware acts on the model's φ, θ and yaw rate (module conventions) and the mapped thrust."""
    link, fw = cflib_over_emulator
    thrust_map = ThrustMap()
    phi, theta, rate, T = math.radians(4.0), math.radians(-7.0), math.radians(12.0), 10.3
    n = len(fw.sent)
    link.send_setpoint(*cv.legacy_setpoint(phi, theta, rate, thrust_map.command(T)))
    (ch, data), = _packets(fw, 3, n)
    assert ch == 0 and len(data) == 14
    s = decode_legacy_setpoint(data)
    assert cv.model_from_legacy_setpoint(s.roll, s.pitch, s.yaw) == pytest.approx((phi, theta, rate), abs=1e-6)
    assert s.pitch == pytest.approx(7.0)                      # the legacy pitch set-point is −θ
    assert thrust_map.thrust(s.thrust) == pytest.approx(T, abs=2e-3)


def test_generic_and_high_level_commands_on_the_wire(cflib_over_emulator):
    link, fw = cflib_over_emulator
    n = len(fw.sent)
    link.send_notify_setpoint_stop()
    link.send_stop_setpoint()
    (c1, d1), (c2, d2) = _packets(fw, 7, n)
    assert (c1, decode_generic(c1, d1)[0]) == (1, "notify_setpoint_stop")
    assert (c2, decode_generic(c2, d2)) == (0, ("stop", {}))
    n = len(fw.sent)
    link.takeoff(0.9, 2.0)
    link.go_to(0.0, 0.15, 0.9, 0.0, 2.0)
    link.land(0.0, 2.5)
    link.hl_stop()
    decoded = [decode_high_level(d) for _, d in _packets(fw, 8, n)]
    assert [d[0] for d in decoded] == ["takeoff", "go_to", "land", "stop"]
    assert decoded[0][1]["height"] == pytest.approx(0.9) and decoded[0][1]["use_current_yaw"]
    assert decoded[1][1]["linear"] == 0 and (decoded[1][1]["y"], decoded[1][1]["duration"]) == pytest.approx((0.15, 2.0))
    assert decoded[2][1]["use_current_yaw"] and decoded[2][1]["duration"] == pytest.approx(2.5)
    n = len(fw.sent)
    link.arm(True)
    assert _packets(fw, 9, n) == [(1, bytes([1, 1]))]          # crtp_supervisor.c CMD_ARM_SYSTEM
    # what the emulated firmware hands its vehicle is what the simulated link hands it
    from thrust_nmpc.crazyflie.sim_link import SimulatedLink
    sim = SimulatedLink(WallClock())
    sim.connected, sim.vehicle.deliver = True, lambda t, c: None
    sim.send_setpoint(1.0, 2.0, 3.0, 4000)
    sim.send_notify_setpoint_stop()
    link.send_setpoint(1.0, 2.0, 3.0, 4000)
    link.send_notify_setpoint_stop()
    time.sleep(0.1)
    wire = [c for _, c in fw.target.commands if c[0] != "param"]    # cflib writes parameters from its own thread
    assert wire[-2:] == [c for _, c in sim.sent[-2:]]


def test_log_blocks_on_the_wire(cflib_over_emulator):
    """cflib's LogConfig blocks as log.c reads them: CREATE_BLOCK_V2 with ops_setting_v2 entries of
    the TOC ids and float type, at most LOG_MAX_LEN bytes each, started at the period; the data
    packets built as logRunBlock does come back as the values."""
    link, fw = cflib_over_emulator
    blocks = split_blocks("state", STATE_VARIABLES, 10) + split_blocks("var", CONVERGENCE_VARIABLES, 100)
    got = []
    n = len(fw.sent)
    link.start_logging(blocks, lambda *a: got.append(a))
    time.sleep(0.3)
    controls = [decode_log_control(d) for ch, d in _packets(fw, 5, n) if ch == 1]
    created = [f for c, f in controls if c == "create_v2"]
    started = {f["block"]: f["period_ms"] for c, f in controls if c in ("start", "start_v2")}
    assert len(created) == 3 and fw.errors == []
    for f, b in zip(created, blocks):
        assert [fw.log_toc[vid][1] for _, vid in f["ops"]] == [v.name for v in b.variables]
        assert {t for t, _ in f["ops"]} == {7}                                   # LOG_FLOAT
        assert 4 * len(f["ops"]) <= LOG_MAX_LEN
        assert started[f["block"]] == b.period_ms
    values = {v.name: 0.25 * i for i, v in enumerate(STATE_VARIABLES + CONVERGENCE_VARIABLES)}
    fw._emit(values, 1200)
    time.sleep(0.3)
    by_block = {name: (vals, ts) for name, vals, ts, _ in got}
    assert set(by_block) == {"state0", "state1", "var0"}
    for name, (vals, ts) in by_block.items():
        assert ts == 1200 and all(vals[k] == pytest.approx(values[k]) for k in vals)
    link.stop_logging()
