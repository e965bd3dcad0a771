"""The link to the simulated Crazyflie (:mod:`.simulator`), behind the same interface as the radio
(:class:`~.link.CrazyflieLink`), with what a radio adds: latency, jitter and loss.

* **uplink** (station → vehicle): every command arrives ``latency_s`` later, or is lost with
  probability ``loss``;
* **downlink** (vehicle → station): every log packet arrives ``latency_s`` + U(0, ``jitter_s``)
  later (jitter only delays: a radio does not deliver early), or is lost with probability ``loss``;
  packets of one block keep their order (a later packet is never delivered before an earlier one);
* ``connect`` fails with a :class:`~.link.LinkError` for a URI that is not ``sim://...``;
* a simulated vehicle that falls more than ``max_sim_lag_s`` behind the clock (a machine too busy to
  simulate it in real time) makes the link report itself lost, saying so: the supervisor lands, and
  no timing number of such a run is taken for real;
* the faults ``link-lost`` (nothing passes either way, the link reports it lost after
  ``loss_timeout_s`` without a packet, as cflib's radio driver does after its retries) and
  ``stale-log`` (the log stops, the link stays up) act here; the others in the vehicle.

The packets' *content* is what the wire carries: :meth:`SimulatedLink.send_setpoint` forwards the
legacy packet's floats as cflib packs them (pitch negated), and the vehicle decodes them as the
firmware does (:func:`.conventions.model_from_legacy_setpoint`).
"""

from __future__ import annotations

import heapq
import threading
from dataclasses import dataclass

import numpy as np

from .. import checks
from .link import CrazyflieLink, LinkError
from .simulator import SimParams, SimulatedCrazyflie

__all__ = ["LinkQuality", "SimulatedLink"]


@dataclass(frozen=True)
class LinkQuality:
    """Latency [s], downlink jitter [s], loss probability per packet, how long the link goes without
    a packet before it is declared lost [s], and how far the simulated vehicle may fall behind the
    clock before the link declares itself lost (a simulation that cannot keep real time would make
    every timing number meaningless) [s]."""

    latency_s: float = 0.004
    jitter_s: float = 0.002
    loss: float = 0.0
    loss_timeout_s: float = 0.5
    seed: int = 0
    max_sim_lag_s: float = 0.25

    def __post_init__(self):
        checks.number("latency_s", self.latency_s, low=0.0, high=1.0)
        checks.number("jitter_s", self.jitter_s, low=0.0, high=1.0)
        checks.number("loss", self.loss, low=0.0, high=1.0, high_open=True)
        checks.number("loss_timeout_s", self.loss_timeout_s, low=0.0, low_open=True)
        checks.seed("seed", self.seed)
        checks.number("max_sim_lag_s", self.max_sim_lag_s, low=0.0, low_open=True)


class SimulatedLink(CrazyflieLink):
    """``sim://rotorpy``: the simulated Crazyflie behind the link interface (module doc)."""

    def __init__(self, clock, params: SimParams | None = None, quality: LinkQuality | None = None,
                 uri: str = "sim://rotorpy"):
        super().__init__(clock)
        self.uri = uri
        self.quality = quality or LinkQuality()
        self.vehicle = SimulatedCrazyflie(clock, params)
        self.vehicle.emit = self._emit
        self.rng = np.random.default_rng([self.quality.seed, 7])
        self._down: list = []
        self._seq = 0
        self._cv = threading.Condition()
        self._blocks = []
        self._on_block = None
        self._stop = threading.Event()
        self._delivery: threading.Thread | None = None
        self._last_rx = None
        self._last_arrival: dict[str, float] = {}
        self.params_values = {"stabilizer.controller": "1", "stabilizer.estimator": "2", "kalman.resetEstimation": "0",
                              "flightmode.stabModeRoll": "1", "flightmode.stabModePitch": "1",
                              "flightmode.stabModeYaw": "0", "supervisor.infdmp": "0"}
        self.sent: list[tuple[float, tuple]] = []    # every command the station sent, with its time
        self.connected = False

    # ---------------------------------------------------------------- faults timed on the vehicle
    def _fault_on(self, kind: str) -> bool:
        f = self.vehicle.p.fault(kind)
        return f is not None and self.vehicle._elapsed() >= f.at_s

    # ---------------------------------------------------------------- connection
    def connect(self, timeout: float = 10.0) -> None:
        if not self.uri.startswith("sim://"):
            raise LinkError(f"--uri {self.uri!r}: the simulated link takes sim://rotorpy")
        self.vehicle.start()
        self._delivery = threading.Thread(target=self._deliver_loop, name="simulated-link", daemon=True)
        self._delivery.start()
        self.connected = True

    def close(self) -> None:
        self._stop.set()
        with self._cv:
            self._cv.notify_all()
        self.vehicle.stop()
        if self._delivery is not None:
            self._delivery.join(timeout=5)
        self.connected = False

    # ---------------------------------------------------------------- parameters and logs
    def get_param(self, name: str) -> str:
        self._check_up()
        if name not in self.params_values:
            raise LinkError(f"parameter {name!r} is not in the simulated Crazyflie's table")
        return self.params_values[name]

    def set_param(self, name: str, value) -> None:
        self.params_values[name] = str(value)
        self._up(("param", name, value))

    def start_logging(self, blocks, on_block) -> None:
        self._blocks = list(blocks)
        self._on_block = on_block

    def stop_logging(self) -> None:
        self._on_block = None

    def _emit(self, values: dict, firmware_ms: int) -> None:
        """From the vehicle's thread: one packet per block due at this tick."""
        if self._on_block is None or self._fault_on("link-lost") or self._fault_on("stale-log"):
            return
        q = self.quality
        now = self.vehicle.t
        for b in self._blocks:
            if (firmware_ms // 10) % max(1, b.period_ms // 10):
                continue
            if q.loss and self.rng.random() < q.loss:
                continue
            arrival = now + q.latency_s + (self.rng.uniform(0, q.jitter_s) if q.jitter_s else 0.0)
            payload = {v.name: values[v.name] for v in b.variables}
            with self._cv:
                self._seq += 1
                arrival = max(arrival, self._last_arrival.get(b.name, 0.0))
                self._last_arrival[b.name] = arrival
                heapq.heappush(self._down, (arrival, self._seq, b.name, payload, firmware_ms))
                self._cv.notify()

    def _deliver_loop(self) -> None:
        while not self._stop.is_set():
            if self._check_timeout():
                self.clock.sleep(0.05, self._stop)
                continue
            with self._cv:
                while not self._down and not self._stop.is_set():
                    if self._check_timeout():
                        break
                    self._cv.wait(0.05)
                if self._stop.is_set():
                    return
                if not self._down:
                    continue
                arrival, _, name, payload, fw = self._down[0]
            if self.clock.now() < arrival:
                self.clock.sleep_until(arrival, self._stop)
                continue
            with self._cv:
                heapq.heappop(self._down)
            self._last_rx = self.clock.now()
            cb = self._on_block
            if cb is not None:
                cb(name, payload, fw, self._last_rx)

    def _check_timeout(self) -> bool:
        lag = self.clock.now() - self.vehicle.t
        if self.vehicle._thread is not None and lag > self.quality.max_sim_lag_s:
            self.mark_lost(f"the simulated vehicle fell {lag:.2f} s behind the clock: this machine is too busy to "
                           f"simulate it at {self.vehicle.p.inner_rate_hz:g} Hz on a clock of scale {self.clock.scale:g} "
                           "(lower --inner-rate or --clock-scale, or free the CPU)")
            return True
        if self.vehicle.error is not None:
            self.mark_lost(f"the simulated vehicle stopped: {self.vehicle.error!r}")
            return True
        if self._fault_on("link-lost") and self._last_rx is not None and \
                self.clock.now() - self._last_rx > self.quality.loss_timeout_s:
            self.mark_lost(f"no packet for {self.quality.loss_timeout_s:g} s (radio link lost)")
            return True
        return False

    def truth(self):
        """The simulated vehicle's true [p, v] (lab frame) and (φ, θ, ψ) now (only a simulator has it)."""
        rp = self.vehicle.rp
        return np.r_[rp["x"], rp["v"]], self.vehicle.attitude()

    # ---------------------------------------------------------------- commands
    def _check_up(self) -> None:
        if not self.connected:
            raise LinkError("the link is not open")

    def _up(self, command: tuple) -> None:
        self.sent.append((self.clock.now(), command))
        if self.lost.is_set() or self._fault_on("link-lost"):
            return
        q = self.quality
        if q.loss and self.rng.random() < q.loss:
            return
        self.vehicle.deliver(self.clock.now() + q.latency_s, command)

    def send_setpoint(self, roll, pitch, yawrate, thrust) -> None:
        if not 0 <= int(thrust) <= 0xFFFF:
            raise ValueError("Thrust must be between 0 and 0xFFFF")     # as cflib's commander
        self._up(("legacy", float(roll), -float(pitch), float(yawrate), int(thrust)))

    def send_notify_setpoint_stop(self) -> None:
        self._up(("notify_stop",))

    def send_stop_setpoint(self) -> None:
        self._up(("stop",))

    def takeoff(self, height, duration) -> None:
        self._up(("takeoff", None, None, float(height), None, float(duration)))

    def go_to(self, x, y, z, yaw, duration) -> None:
        self._up(("go_to", float(x), float(y), float(z), float(yaw), float(duration)))

    def land(self, height, duration) -> None:
        self._up(("land", None, None, float(height), None, float(duration)))

    def hl_stop(self) -> None:
        self._up(("hl_stop",))

    def arm(self, armed: bool) -> None:
        self._up(("arm", bool(armed)))
