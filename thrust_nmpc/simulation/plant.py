"""Plants: what :func:`~thrust_nmpc.simulation.closed_loop.run_closed_loop` drives.

**The plant protocol** (:class:`Plant`): any object with

* ``reset(x0)`` — start from the state x0;
* ``measure(k) -> (x, psi)`` — the measured state and yaw at t = kΔt (x has 6 entries, or 8 / 9
  with a measured attitude [φ, θ] and thrust T appended);
* ``advance(k, u) -> u_applied`` — take the command ``u`` computed at step k and move the vehicle
  to t = (k+1)Δt; return the command it actually received over [kΔt, (k+1)Δt) (a vehicle with an
  input latency receives an earlier one);
* ``state`` — the true state now (what the log records; a real vehicle gives its estimate);
* optionally ``log_columns(k) -> dict`` (extra columns of the log at step k) and
  ``detailed_log`` (False: no measured/computed columns, as for the nominal model).

**The log convention** (every plant of the package): row k of a closed-loop log holds the true
state *and* the true inner-loop outputs (``phi_true``, ``theta_true``, ``T_true``) at t_k = kΔt,
before the command of row k acts, and the command the vehicle received over [t_k, t_{k+1}) —
the convention of :mod:`thrust_nmpc.analysis.identification` (row k's command acts over
[t_k, t_{k+1}), row k's measurement is taken at t_k).

Another simulator plugs in by implementing these (``run_closed_loop(scenario, plant=my_plant)``);
a plant built by the package from data is picklable, so a closed loop can run on a worker.

:class:`NominalPlant` is the model (1) itself.  :class:`SimulatedPlant` is the package's family of
vehicles for the experimental conditions of Section VII.  Between samples the continuous
translational dynamics behind (1)-(3),

    ṗ = v,   v̇ = a_ψ(t)(T_a, φ_a, θ_a) + d      (a_ψ of (3): :func:`thrust_nmpc.model.dynamics.acceleration`),

are integrated with ``scipy.integrate.solve_ivp`` (DOP853, ``rtol``/``atol``), where the true
vehicle's inner loop — named with the keys of the vehicle files' ``[inner_loop]`` table, the
prediction model's vocabulary (:mod:`thrust_nmpc.model.inner_loop`) — turns the set-points
(T_c, φ_c, θ_c) it receives into (T_a, φ_a, θ_a):

* roll and pitch (``order = 1``): first-order lags τ_φ φ̇_a = k_φ φ_c(t − L_a) − φ_a and the same
  for θ (``tau_roll``, ``tau_pitch``; 0 = ideal tracking; ``gain_roll``, ``gain_pitch``);
* roll and pitch (``order = 2``): φ̈_a + 2ζ_φ ω_φ φ̇_a + ω_φ² φ_a = ω_φ² k_φ φ_c(t − L_a), and the same
  for θ (``zeta_roll``, ``omega_roll`` [rad/s], ``zeta_pitch``, ``omega_pitch``): a loop that rings
  (ζ < 1) or is over-damped; :func:`second_order_omega` gives the ω_n of a wanted 63 % step time;
* thrust: τ_T Ṫ_a = k_T T_c(t − L_T) − T_a (``tau_thrust``, the motor lag, 0 = at once;
  ``gain_thrust`` = produced / commanded: a thrust-coefficient or mass error);
* dead times L_a = ``delay_attitude``, L_T = ``delay_thrust`` [s] (any value, not only whole
  samples: the command a channel sees switches at t_k + L; before the first command the vehicle
  receives hover, u_e);
* a constant acceleration ``disturbance`` (world frame, m/s²: a steady wind) adds to a_ψ;
* the yaw ψ(t) is not constant: a seeded random walk sampled at the sampling instants and
  linearly interpolated in between (``yaw_model="random_walk"``, ``yaw_rate_std`` in rad/√s), or
  ψ(t) = ψ0 + A sin(2πt/period) (``"sinusoid"``), or constant;
* the measurement adds seeded Gaussian noise (``noise_std``: position [m], velocity [m/s], yaw
  [rad] — exactly three values); with ``measure_attitude`` it appends the vehicle's *true* roll
  and pitch (φ_a, θ_a: what its attitude estimator reports, not what a prediction model
  predicts) with their own noise ``attitude_noise_std`` [rad], with ``measure_thrust`` also T_a
  (``thrust_noise_std``, m/s²); the attitude noise has its own seeded stream, so a run with and
  one without the measured attitude see the same position, velocity and yaw noise;
* the input computed from x_k is applied from k + ``delay_steps`` (Section VII-A: one step;
  before the first computed input arrives the vehicle hovers, u = u_e).

``PlantSettings.kind = "rotorpy"`` selects instead the third-party simulator rotorpy
(:class:`~thrust_nmpc.simulation.rotorpy_plant.RotorpyPlant`, optional extra ``rotorpy``): a rigid
body with its own 500 Hz attitude loop and motor dynamics, driven through its thrust-and-attitude
command; ``rotorpy_vehicle`` and ``rotorpy_params`` (overrides of its ``quad_params``, e.g.
``kp_att``, ``kd_att``, ``tau_m``) choose the vehicle; of the other settings it honours the
experimental conditions (:data:`~thrust_nmpc.simulation.rotorpy_plant.HONOURED`).
``kind = "firmware"`` selects a firmware-style Crazyflie
(:class:`~thrust_nmpc.simulation.firmware_plant.FirmwarePlant`: the firmware's attitude PID cascade
at 500 Hz, its power distribution and a motor model on a rigid body; ``firmware_params``).
:func:`plant_of_kind` is the ``--plant model|simulated|rotorpy|firmware`` choice of the command line.

Commands are held constant over a sample.  With every mismatch at zero the integration of the
first two equations over Δt with constant acceleration is exactly (1) (the paper obtained (1) by
RK4, which is exact here); :func:`zero_mismatch` settings reproduce (1) to the integration
tolerance (tested).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields, replace
from typing import Protocol, runtime_checkable

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from .. import checks
from ..errors import ParameterError, SimulationError
from ..model.dynamics import acceleration, step
from ..model.vehicle import Vehicle
from .measurement import measurement

YAW_MODELS = ("constant", "random_walk", "sinusoid")
PLANT_KINDS = ("simulated", "rotorpy", "firmware")
#: the inner loop's fields, named as the ``[inner_loop]`` keys of vehicle files
INNER_LOOP_FIELDS = ("order", "tau_roll", "tau_pitch", "zeta_roll", "zeta_pitch", "omega_roll", "omega_pitch",
                     "gain_roll", "gain_pitch", "tau_thrust", "gain_thrust", "delay_attitude", "delay_thrust")
#: keys of earlier versions -> the keys that replaced them (an old key is an error naming them)
RENAMED = {"attitude_tau": ("tau_roll", "tau_pitch"), "attitude_gain": ("gain_roll", "gain_pitch"),
           "thrust_tau": ("tau_thrust",), "thrust_gain": ("gain_thrust",)}


@runtime_checkable
class Plant(Protocol):
    """The plant protocol (module doc)."""

    state: np.ndarray

    def reset(self, x0) -> None: ...

    def measure(self, k: int) -> tuple[np.ndarray, float]: ...

    def advance(self, k: int, u_command) -> np.ndarray: ...


def renamed_key_message(key: str) -> str:
    """What to say about a key of an earlier version (:data:`RENAMED`)."""
    new = RENAMED[key]
    return (f"{key} is no longer a plant setting: the plant's inner loop uses the keys of the vehicle files' "
            f"[inner_loop] table; write {' and '.join(new)} instead"
            + (" (one value each, roll and pitch)" if len(new) == 2 else ""))


def _refuse_renamed(cls):
    """Wrap the dataclass' ``__init__`` so that an old keyword (:data:`RENAMED`) is a
    ParameterError naming its replacement, not a bare TypeError."""
    init = cls.__init__

    @functools.wraps(init)
    def __init__(self, *args, **kwargs):
        old = [k for k in kwargs if k in RENAMED]
        if old:
            raise ParameterError(renamed_key_message(old[0]))
        init(self, *args, **kwargs)
    cls.__init__ = __init__
    return cls


@_refuse_renamed
@dataclass(frozen=True)
class PlantSettings:
    """The simulated vehicle (all at defaults = the nominal model (1)); module doc for the model.

    Attributes (inner loop: the keys of the vehicle files' ``[inner_loop]``)
    ----------
    order : {1, 2}
        Order of the roll/pitch responses.
    tau_roll, tau_pitch : float
        First-order time constants [s] (``order = 1``); 0 = ideal tracking.
    zeta_roll, zeta_pitch : float
        Damping ratios ζ > 0 (``order = 2``; 1 = critically damped).
    omega_roll, omega_pitch : float
        Natural frequencies ω_n [rad/s] (``order = 2``, required there).
    gain_roll, gain_pitch : float
        Steady-state attitude / attitude set-point (1 = exact tracking).
    tau_thrust : float
        Motor (thrust) time constant [s]; 0 = the thrust follows at once.
    gain_thrust : float
        Produced thrust / commanded thrust (1 = no mismatch; 0.97 = a 3 % thrust-coefficient error
        or a 3 % heavier vehicle).
    delay_attitude, delay_thrust : float
        Dead times [s] of the roll/pitch and thrust responses (inside the vehicle; the radio
        link's whole-sample latency is ``delay_steps``).
    disturbance : (float, float, float)
        Constant acceleration [m/s²] in the world frame added to a_ψ (a steady wind).
    measure_attitude : bool
        ``measure`` returns [x, y, z, vx, vy, vz, φ, θ] (the vehicle's true attitude, noisy).
    measure_thrust : bool
        ... and T (the produced thrust per mass) after them (needs ``measure_attitude``).
    attitude_noise_std : float
        Standard deviation [rad] of the measured roll and pitch.
    thrust_noise_std : float
        Standard deviation [m/s²] of the measured thrust.
    delay_steps : int
        Input delay in sampling periods (Section VII-A: 1).
    yaw_model : {"constant", "random_walk", "sinusoid"}
        How the true yaw evolves.
    yaw0 : float
        Initial yaw [rad].
    yaw_rate_std : float
        Random-walk intensity [rad/√s].
    yaw_amplitude, yaw_period : float
        Sinusoid amplitude [rad] and period [s].
    noise_std : (float, float, float)
        Standard deviations of the measurement noise on position [m], velocity [m/s], yaw [rad]
        (exactly three values: a single value would have to mean one unit for all three).
    seed : int
        Seed of the yaw random walk and of the measurement noise.
    rtol, atol : float
        Tolerances of ``solve_ivp``.
    kind : {"simulated", "rotorpy", "firmware"}
        Which simulator: :class:`SimulatedPlant` (this module), rotorpy (:mod:`.rotorpy_plant`) or
        the firmware-style Crazyflie (:mod:`.firmware_plant`); the last two honour only the fields
        they name (the experimental conditions) and simulate the vehicle themselves.
    rotorpy_vehicle : {"crazyflie", "crazyfliebrushless"}
        rotorpy's parameter set (``rotorpy.vehicles.<name>_params``); rotorpy only.
    rotorpy_params : dict
        Overrides of that parameter set's numeric entries (e.g. ``{"kp_att": 155.0}``); rotorpy only.
    firmware_params : dict
        Overrides of the firmware-style plant's parameters (PID gains, vehicle, motors:
        :data:`~thrust_nmpc.simulation.firmware_plant.FIRMWARE_DEFAULTS`); ``kind = "firmware"`` only.
    """

    order: int = 1
    tau_roll: float = 0.0
    tau_pitch: float = 0.0
    zeta_roll: float = 1.0
    zeta_pitch: float = 1.0
    omega_roll: float = 0.0
    omega_pitch: float = 0.0
    gain_roll: float = 1.0
    gain_pitch: float = 1.0
    tau_thrust: float = 0.0
    gain_thrust: float = 1.0
    delay_attitude: float = 0.0
    delay_thrust: float = 0.0
    delay_steps: int = 0
    disturbance: tuple = (0.0, 0.0, 0.0)
    measure_attitude: bool = False
    measure_thrust: bool = False
    attitude_noise_std: float = 0.0
    thrust_noise_std: float = 0.0
    yaw_model: str = "constant"
    yaw0: float = 0.0
    yaw_rate_std: float = 0.0
    yaw_amplitude: float = 0.0
    yaw_period: float = 4.0
    noise_std: tuple = (0.0, 0.0, 0.0)
    seed: int = 0
    rtol: float = 1e-10
    atol: float = 1e-12
    kind: str = "simulated"
    rotorpy_vehicle: str = "crazyflie"
    rotorpy_params: tuple = ()
    firmware_params: tuple = ()

    def __post_init__(self):
        put = functools.partial(object.__setattr__, self)
        checks.choice("kind", self.kind, PLANT_KINDS)
        put("order", checks.integer("order", self.order, low=1, high=2))
        for name in ("tau_roll", "tau_pitch", "tau_thrust", "delay_attitude", "delay_thrust", "omega_roll",
                     "omega_pitch", "attitude_noise_std", "thrust_noise_std", "yaw_rate_std"):
            put(name, checks.number(name, getattr(self, name), low=0.0))
        for name in ("zeta_roll", "zeta_pitch", "gain_roll", "gain_pitch", "gain_thrust", "yaw_period", "rtol",
                     "atol"):
            put(name, checks.number(name, getattr(self, name), low=0.0, low_open=True))
        for name in ("yaw0", "yaw_amplitude"):
            put(name, checks.number(name, getattr(self, name)))
        if self.order == 1:
            for name in ("zeta_roll", "zeta_pitch", "omega_roll", "omega_pitch"):
                default = 1.0 if name.startswith("zeta") else 0.0
                if getattr(self, name) != default:
                    raise ParameterError(f"{name}={getattr(self, name)!r} describes a second-order response: "
                                         f"set order = 2 (with order = 1 the roll/pitch time constants are "
                                         f"tau_roll, tau_pitch)")
        else:
            for axis in ("roll", "pitch"):
                if getattr(self, f"tau_{axis}") != 0.0:
                    raise ParameterError(f"tau_{axis}={getattr(self, f'tau_{axis}')!r} is the first-order time "
                                         f"constant; with order = 2 give omega_{axis} and zeta_{axis}")
                if getattr(self, f"omega_{axis}") <= 0.0:
                    raise ParameterError(f"omega_{axis}={getattr(self, f'omega_{axis}')!r}: order = 2 needs the "
                                         f"natural frequency omega_{axis} > 0 [rad/s] "
                                         "(second_order_omega gives it from a 63 % step time)")
        if isinstance(self.disturbance, (str, bytes)) or np.size(self.disturbance) != 3:
            raise ParameterError(f"disturbance={self.disturbance!r} must be three accelerations [m/s²] (world x, y, z)")
        dist = checks.vector("disturbance", self.disturbance, (3,))
        put("disturbance", tuple(float(a) for a in dist))
        put("measure_attitude", checks.flag("measure_attitude", self.measure_attitude))
        put("measure_thrust", checks.flag("measure_thrust", self.measure_thrust))
        if self.measure_thrust and not self.measure_attitude:
            raise ParameterError("measure_thrust=true needs measure_attitude=true (the measurement is "
                                 "[p, v, roll, pitch, thrust])")
        put("delay_steps", checks.integer("delay_steps", self.delay_steps, low=0))
        checks.choice("yaw_model", self.yaw_model, YAW_MODELS)
        ns = self.noise_std
        if isinstance(ns, (str, bytes)) or np.ndim(ns) != 1 or np.size(ns) != 3:
            raise ParameterError(f"noise_std={ns!r} must be three standard deviations [position m, velocity "
                                 "m/s, yaw rad] (one value would mix the units; the measured attitude has "
                                 "attitude_noise_std)")
        ns = checks.vector("noise_std", ns, (3,))
        if np.any(ns < 0):
            raise ParameterError(f"noise_std={ns.tolist()} must be >= 0")
        put("noise_std", tuple(float(v) for v in ns))
        put("seed", checks.seed("seed", self.seed))
        if self.kind == "rotorpy" or self.rotorpy_vehicle != "crazyflie":
            from .rotorpy_plant import ROTORPY_VEHICLES          # rotorpy_plant does not import this module
            checks.choice("rotorpy_vehicle", self.rotorpy_vehicle, ROTORPY_VEHICLES)
        put("rotorpy_params", _param_overrides(self.rotorpy_params, "rotorpy_params"))
        if self.kind != "rotorpy" and (self.rotorpy_vehicle != "crazyflie" or self.rotorpy_params):
            raise ParameterError("rotorpy_vehicle and rotorpy_params choose rotorpy's vehicle: they need "
                                 "kind = 'rotorpy'")
        put("firmware_params", _param_overrides(self.firmware_params, "firmware_params"))
        if self.kind != "firmware" and self.firmware_params:
            raise ParameterError("firmware_params configure the firmware-style plant: they need kind = 'firmware'")

    # ---------------------------------------------------------------- construction
    @classmethod
    def from_table(cls, table, source: str = "[plant]") -> "PlantSettings":
        """Settings from a table (a scenario file's ``[plant]``): lists become tuples, an unknown key
        is an error listing the allowed ones, an old key an error naming its replacement."""
        if not isinstance(table, dict):
            raise ParameterError(f"{source}: must be a table, got {type(table).__name__}")
        allowed = [f.name for f in fields(cls)]
        for key in table:
            if key in RENAMED:
                raise ParameterError(f"{source}: {renamed_key_message(key)}")
            if key not in allowed:
                raise ParameterError(f"{source}: unknown key {key!r}; allowed: {', '.join(allowed)}")
        try:
            return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in table.items()})
        except ParameterError as exc:
            raise ParameterError(f"{source}: {exc}") from None

    @classmethod
    def from_inner_loop(cls, loop, **settings) -> "PlantSettings":
        """A plant whose inner loop is ``loop`` (any object with some of :data:`INNER_LOOP_FIELDS`
        as attributes, e.g. :class:`~thrust_nmpc.model.inner_loop.InnerLoop`), with ``settings``
        for the rest (they win over the loop's); the other order's parameters of the loop are
        ignored (a second-order loop's τ, a first-order loop's ζ and ω)."""
        values = {n: getattr(loop, n) for n in INNER_LOOP_FIELDS if hasattr(loop, n)}
        values.update(settings)
        unused = ("tau_roll", "tau_pitch") if values.get("order", 1) == 2 else (
            "zeta_roll", "zeta_pitch", "omega_roll", "omega_pitch")
        for n in unused:                    # a loop may keep the other order's values at their defaults
            if n not in settings:
                values.pop(n, None)
        return cls(**values)

    # ---------------------------------------------------------------- views
    @property
    def taus(self) -> tuple[float, float]:
        """(τ_φ, τ_θ) of a first-order loop."""
        return (self.tau_roll, self.tau_pitch)

    @property
    def gains(self) -> tuple[float, float]:
        """(k_φ, k_θ)."""
        return (self.gain_roll, self.gain_pitch)

    def step_time_63(self, axis: str = "roll") -> float:
        """Time [s] to 63 % of a step of the roll (or pitch) set-point, dead time included."""
        checks.choice("axis", axis, ("roll", "pitch"))
        if self.order == 1:
            core = getattr(self, f"tau_{axis}")
        else:
            core = second_order_t63(getattr(self, f"zeta_{axis}"), getattr(self, f"omega_{axis}"))
        return self.delay_attitude + core


def _param_overrides(value, name: str) -> tuple:
    """Parameter overrides (``rotorpy_params``, ``firmware_params``) as a sorted tuple of
    (key, float) pairs (a dict or pairs given)."""
    if isinstance(value, dict):
        items = list(value.items())
    else:
        try:
            items = [tuple(p) for p in value]
        except TypeError:
            raise ParameterError(f"{name}={value!r} must be a table of parameter overrides") from None
        if any(len(p) != 2 for p in items):
            raise ParameterError(f"{name}={value!r} must be a table of parameter overrides")
    out = {}
    for k, v in items:
        checks.text(f"{name} key", k)
        out[k] = checks.number(f"{name}.{k}", v)
    return tuple(sorted(out.items()))


def zero_mismatch(yaw0: float = 0.0) -> PlantSettings:
    return PlantSettings(yaw0=yaw0)


# ---------------------------------------------------------------- second-order responses
def second_order_step(t, zeta: float, omega: float):
    """Unit-step response of ÿ + 2ζω ẏ + ω² y = ω² u from rest (any ζ > 0)."""
    t = np.asarray(t, float)
    s = omega * t
    if zeta < 1.0:
        wd = math.sqrt(1.0 - zeta * zeta)
        return 1.0 - np.exp(-zeta * s) * (np.cos(wd * s) + zeta / wd * np.sin(wd * s))
    if zeta == 1.0:
        return 1.0 - np.exp(-s) * (1.0 + s)
    r = math.sqrt(zeta * zeta - 1.0)
    p1, p2 = zeta - r, zeta + r                       # poles −ω p1, −ω p2
    return 1.0 - (p2 * np.exp(-p1 * s) - p1 * np.exp(-p2 * s)) / (p2 - p1)


@functools.lru_cache(maxsize=64)
def _t63_times_omega(zeta: float) -> float:
    level = 1.0 - math.exp(-1.0)
    hi = 1.0
    while second_order_step(hi, zeta, 1.0) < level:
        hi *= 2.0
    return brentq(lambda s: float(second_order_step(s, zeta, 1.0)) - level, 0.0, hi, xtol=1e-14)


def second_order_t63(zeta: float, omega: float) -> float:
    """Time [s] to 63 % (1 − e⁻¹) of a step of the second-order response (first crossing)."""
    zeta = checks.number("zeta", zeta, low=0.0, low_open=True)
    omega = checks.number("omega", omega, low=0.0, low_open=True)
    return _t63_times_omega(zeta) / omega


def second_order_omega(zeta: float, t63: float) -> float:
    """The natural frequency ω_n [rad/s] whose second-order response with damping ζ reaches 63 %
    of a step at ``t63`` [s]."""
    zeta = checks.number("zeta", zeta, low=0.0, low_open=True)
    t63 = checks.number("t63", t63, low=0.0, low_open=True)
    return _t63_times_omega(zeta) / t63


# ---------------------------------------------------------------- the simulated vehicle
def _split_delay(delay: float, dt: float) -> tuple[int, float]:
    """L = mΔt + ε with 0 <= ε < Δt (ε below 1e-9 Δt is taken as 0)."""
    m = int(math.floor(delay / dt + 1e-9))
    eps = delay - m * dt
    return m, (0.0 if eps < 1e-9 * dt else eps)


class SimulatedPlant:
    """The package's simulated vehicle (module doc), following the plant protocol."""

    detailed_log = True

    def __init__(self, vehicle: Vehicle, settings: PlantSettings, steps: int):
        if not isinstance(settings, PlantSettings) or settings.kind != "simulated":
            raise ParameterError(f"settings={settings!r} must be PlantSettings(kind='simulated', ...)")
        self.vehicle, self.s = vehicle, settings
        s, dt = settings, vehicle.dt
        self.rng_yaw = np.random.default_rng([s.seed, 1])
        t = np.arange(steps + 2) * dt
        if s.yaw_model == "random_walk":
            inc = self.rng_yaw.normal(0.0, s.yaw_rate_std * math.sqrt(dt), steps + 1)
            self.yaw_samples = s.yaw0 + np.r_[0.0, np.cumsum(inc)]
        elif s.yaw_model == "sinusoid":
            self.yaw_samples = s.yaw0 + s.yaw_amplitude * np.sin(2 * np.pi * t / s.yaw_period)
        else:
            self.yaw_samples = np.full(steps + 2, s.yaw0)
        # the channels (thrust, roll, pitch): 0 = static, 1 = first order, 2 = second order
        self.kinds = [1 if s.tau_thrust > 0 else 0] + [
            (2 if s.order == 2 else (1 if getattr(s, f"tau_{a}") > 0 else 0)) for a in ("roll", "pitch")]
        self.goal_gain = np.array([s.gain_thrust, s.gain_roll, s.gain_pitch])
        self.delays = [_split_delay(s.delay_thrust, dt)] + [_split_delay(s.delay_attitude, dt)] * 2
        self.pending: list[np.ndarray] = []
        self.reset(np.zeros(6))

    def reset(self, x0) -> None:
        self.state = np.asarray(x0, float).copy()
        #: the inner loop's actual outputs (T, φ, θ) and the roll/pitch rates of a second-order loop:
        #: hovering level before the flight (u_e commanded)
        self.out = np.array([self.s.gain_thrust * self.vehicle.g, 0.0, 0.0])
        self.rates = np.zeros(3)
        self.pending = [self.vehicle.u_e.copy() for _ in range(self.s.delay_steps)]
        self.received: list[np.ndarray] = []           # command received over [jΔt, (j+1)Δt), j = 0, 1, ...
        self.rng_noise = np.random.default_rng([self.s.seed, 2])
        self.rng_attitude = np.random.default_rng([self.s.seed, 3])
        self._snapshot: tuple[int, np.ndarray] | None = None

    def log_columns(self, k: int) -> dict:
        """Extra log columns at step k: the true inner-loop outputs at t = kΔt, before the
        step's command acts (module doc: the log convention), the true yaw and the delay."""
        out = self._snapshot[1] if self._snapshot is not None and self._snapshot[0] == k else self.out
        return {"yaw_true": self.yaw(k * self.vehicle.dt), "delay_steps": self.s.delay_steps,
                "T_true": float(out[0]), "phi_true": float(out[1]), "theta_true": float(out[2])}

    def yaw(self, t: float) -> float:
        """True yaw at time t (linear between samples for the random walk)."""
        dt = self.vehicle.dt
        if self.s.yaw_model == "sinusoid":
            return float(self.s.yaw0 + self.s.yaw_amplitude * math.sin(2 * math.pi * t / self.s.yaw_period))
        k = min(int(t // dt), len(self.yaw_samples) - 2)
        w = t / dt - k
        return float((1 - w) * self.yaw_samples[k] + w * self.yaw_samples[k + 1])

    def attitude(self) -> dict:
        """The vehicle's true roll, pitch [rad] and thrust per mass [m/s²] now."""
        return {"phi": float(self.out[1]), "theta": float(self.out[2]), "T": float(self.out[0])}

    def measure(self, k: int) -> tuple[np.ndarray, float]:
        """Measured state (and the true attitude and thrust, with ``measure_attitude`` /
        ``measure_thrust``) and yaw at sample k (seeded noise)."""
        x, yaw_noise = measurement(self.s, self.state, self.out[1:], self.out[0], self.rng_noise, self.rng_attitude)
        return x, self.yaw(k * self.vehicle.dt) + yaw_noise

    def _seen(self, channel: int, j: int) -> float:
        """The set-point that channel (0 thrust, 1 roll, 2 pitch) of the vehicle's inner loop acts
        on during the j-th sample of its dead-time-shifted input (hover before the first)."""
        u = self.received[j] if j >= 0 else self.vehicle.u_e
        return float(u[channel])

    def advance(self, k: int, u_command) -> np.ndarray:
        """Queue ``u_command`` (computed at k), apply the command due at k over [kΔt, (k+1)Δt)
        and return that command (what the vehicle's inner loop received; it then produces the
        thrust and the attitude through its responses and dead times)."""
        self._snapshot = (k, self.out.copy())
        self.pending.append(np.asarray(u_command, float).copy())
        u = self.pending.pop(0)
        while len(self.received) < k:                    # a plant advanced from k > 0 without history
            self.received.append(self.vehicle.u_e.copy())
        self.received.append(u.copy())
        veh = self.vehicle
        dt = veh.dt
        t0, t1 = k * dt, (k + 1) * dt
        # the segments of [t0, t1] where every channel's delayed set-point is constant
        cuts = sorted({t0 + eps for _, eps in self.delays if eps > 0.0} | {t0, t1})
        for a, b in zip(cuts[:-1], cuts[1:]):
            goal = np.empty(3)
            for c, (m, eps) in enumerate(self.delays):
                j = k - m - (1 if a < t0 + eps - 1e-12 * dt else 0)
                goal[c] = self.goal_gain[c] * self._seen(c, j)
            self._integrate(a, b, goal, k)
        return u.copy()

    def _integrate(self, t0: float, t1: float, goal: np.ndarray, k: int) -> None:
        s, veh = self.s, self.vehicle
        kinds = self.kinds
        out = self.out.copy()
        for c in range(3):
            if kinds[c] == 0:                             # channels without dynamics jump to their goal
                out[c] = goal[c]
        tau = (s.tau_thrust, s.tau_roll, s.tau_pitch)
        zeta = (0.0, s.zeta_roll, s.zeta_pitch)
        omega = (0.0, s.omega_roll, s.omega_pitch)
        # z = [p (3), v (3), then per dynamic channel: y (and ẏ for second order)]
        slots = []
        z0 = [*self.state]
        for c in range(3):
            if kinds[c] >= 1:
                slots.append((c, len(z0)))
                z0.append(out[c])
                if kinds[c] == 2:
                    z0.append(self.rates[c])
        dist = s.disturbance
        g = veh.g

        def rhs(t, z):
            y = out.copy()
            dz = [z[3], z[4], z[5], 0.0, 0.0, 0.0]
            for c, i in slots:
                y[c] = z[i]
                if kinds[c] == 1:
                    dz.append((goal[c] - z[i]) / tau[c])
                else:
                    w = omega[c]
                    dz.append(z[i + 1])
                    dz.append(w * w * (goal[c] - z[i]) - 2.0 * zeta[c] * w * z[i + 1])
            a = acceleration(y[0], y[1], y[2], self.yaw(t), g, sin=math.sin, cos=math.cos)
            dz[3], dz[4], dz[5] = a[0] + dist[0], a[1] + dist[1], a[2] + dist[2]
            return dz
        if t1 <= t0:
            return
        sol = solve_ivp(rhs, (t0, t1), np.asarray(z0, float), method="DOP853", rtol=s.rtol, atol=s.atol)
        if not sol.success:
            raise SimulationError(f"plant integration failed at k={k}: {sol.message}")
        z = sol.y[:, -1]
        self.state = z[:6].copy()
        for c, i in slots:
            out[c] = z[i]
            if kinds[c] == 2:
                self.rates[c] = z[i + 1]
        self.out = out


class NominalPlant:
    """The discrete model (1) itself, with constant yaw and exact measurements."""

    detailed_log = False

    def __init__(self, vehicle: Vehicle, psi: float):
        self.vehicle, self.psi = vehicle, float(psi)

    def reset(self, x0) -> None:
        self.state = np.asarray(x0, float).copy()

    def measure(self, k: int) -> tuple[np.ndarray, float]:
        return self.state.copy(), self.psi

    def advance(self, k: int, u_command) -> np.ndarray:
        u = np.asarray(u_command, float)
        self.state = step(self.state, u, self.psi, self.vehicle)
        return u.copy()


def make_plant(settings: PlantSettings | None, vehicle: Vehicle, psi: float, steps: int):
    """The package's plant for ``settings``: the nominal model (1) with constant yaw ``psi`` when
    None, else :class:`SimulatedPlant` (``steps`` sizes its yaw record), or rotorpy's vehicle
    when ``settings.kind == "rotorpy"`` (a ParameterError saying how to install it when missing)."""
    if settings is None:
        return NominalPlant(vehicle, psi)
    if not isinstance(settings, PlantSettings):
        raise ParameterError(f"plant={settings!r} must be PlantSettings or None")
    if settings.kind == "rotorpy":
        from .rotorpy_plant import RotorpyPlant
        return RotorpyPlant(vehicle, settings)
    if settings.kind == "firmware":
        from .firmware_plant import FirmwarePlant
        return FirmwarePlant(vehicle, settings)
    return SimulatedPlant(vehicle, settings, steps)


#: what a rotorpy run keeps of a file's simulated plant: the experimental conditions, not the vehicle
CONDITIONS = ("delay_steps", "yaw0", "noise_std", "seed", "measure_attitude", "measure_thrust", "attitude_noise_std",
              "thrust_noise_std")


def plant_of_kind(settings: PlantSettings | None, kind: str, psi: float = 0.0) -> PlantSettings | None:
    """The plant of a scenario whose file says ``settings`` when the user asks for ``kind``
    (``--plant``): ``"model"`` the nominal model (1) (None); ``"simulated"`` :class:`SimulatedPlant`
    with the file's settings (without any: no mismatch, yaw ``psi``, the scenario's constant yaw);
    ``"rotorpy"`` rotorpy's vehicle under the file's experimental conditions (:data:`CONDITIONS`:
    input delay, measurement noise and what is measured, seed, yaw) while the file's emulation of
    the vehicle (inner loop, thrust mismatch, yaw drift) is dropped: rotorpy simulates the vehicle
    itself.  A file whose plant is already rotorpy keeps its settings."""
    if kind == "model":
        return None
    base = settings if settings is not None else PlantSettings(yaw0=float(psi))
    if kind == "simulated":
        if base.kind == "simulated":
            return base
        return replace(base, kind="simulated", rotorpy_vehicle="crazyflie", rotorpy_params=(), firmware_params=())
    if kind in ("rotorpy", "firmware"):
        if base.kind == kind:
            return base
        return PlantSettings(kind=kind, **{n: getattr(base, n) for n in CONDITIONS})
    raise ParameterError(f"plant kind {kind!r} is not one of ('model',) + {PLANT_KINDS}")
