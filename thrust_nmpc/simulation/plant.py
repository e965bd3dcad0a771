"""Plants: what :func:`~thrust_nmpc.simulation.closed_loop.run_closed_loop` drives.

**The plant protocol** (:class:`Plant`): any object with

* ``reset(x0)`` — start from the state x0;
* ``measure(k) -> (x, psi)`` — the measured state and yaw at t = kΔt;
* ``advance(k, u) -> u_applied`` — take the command ``u`` computed at step k and move the vehicle
  to t = (k+1)Δt; return the command it actually received over [kΔt, (k+1)Δt) (a vehicle with an
  input latency receives an earlier one);
* ``state`` — the true state now (what the log records; a real vehicle gives its estimate);
* optionally ``log_columns(k) -> dict`` (extra columns of the log at step k) and
  ``detailed_log`` (False: no measured/computed columns, as for the nominal model).

Another simulator plugs in by implementing these (``run_closed_loop(scenario, plant=my_plant)``);
a plant built by the package from data is picklable, so a closed loop can run on a worker.

:class:`NominalPlant` is the model (1) itself.  :class:`SimulatedPlant` is richer, for the
experimental conditions of Section VII in simulation.  Between samples the continuous translational dynamics behind (1)-(3),

    ṗ = v,   v̇ = a_ψ(t)(T_a, φ_a, θ_a)      (a_ψ from :func:`thrust_nmpc.dynamics.acceleration`),

are integrated with ``scipy.integrate.solve_ivp``, where

* the inner attitude loop tracks the commanded roll and pitch as first-order lags with a gain
  per axis, τ_φ φ̇_a = k_φ φ_c − φ_a and τ_θ θ̇_a = k_θ θ_c − θ_a (``attitude_tau``, one value or
  [roll, pitch]; 0 = ideal tracking; ``attitude_gain``, one value or [roll, pitch]);
* the thrust is T_a = ``thrust_gain`` · T_c (a thrust-coefficient or mass error; 1 = none),
  reached through a first-order motor lag τ_T Ṫ_a = thrust_gain · T_c − T_a (``thrust_tau``;
  0 = at once);
* a constant acceleration ``disturbance`` (world frame, m/s²: a steady wind) adds to a_ψ;
* the yaw ψ(t) is not constant: a seeded random walk sampled at the sampling instants and
  linearly interpolated in between (``yaw_model="random_walk"``, ``yaw_rate_std`` in rad/√s), or
  ψ(t) = ψ0 + A sin(2πt/period) (``"sinusoid"``), or constant;
* the measurement adds seeded Gaussian noise (``noise_std``: position, velocity, yaw); with
  ``measure_attitude`` it also returns the inner loop's roll and pitch (with the yaw's noise level);
* the input computed from x_k is applied from k + ``delay_steps`` (Section VII-A: one step;
  before the first computed input arrives the vehicle hovers, u = u_e).

``PlantSettings.kind = "rotorpy"`` selects instead the third-party simulator rotorpy
(:class:`~thrust_nmpc.simulation.rotorpy_plant.RotorpyPlant`, optional extra ``rotorpy``): a rigid
body with its own 500 Hz attitude loop and motor dynamics, driven through its thrust-and-attitude
command; of these settings it honours ``delay_steps``, ``thrust_gain``, ``yaw0`` (the commanded
yaw), ``noise_std`` and ``seed``.  :func:`plant_of_kind` is the ``--plant model|simulated|rotorpy``
choice of the command line.

Commands are held constant over a sample.  With every mismatch at zero the integration of the
first two equations over Δt with constant acceleration is exactly (1) (the paper obtained (1) by
RK4, which is exact here); :func:`zero_mismatch` settings reproduce (1) to the integration
tolerance (tested).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Protocol, runtime_checkable

import numpy as np
from scipy.integrate import solve_ivp


from ..errors import ParameterError, SimulationError
from ..model.dynamics import acceleration, step
from ..model.vehicle import Vehicle
from .measurement import measurement_noise

YAW_MODELS = ("constant", "random_walk", "sinusoid")
PLANT_KINDS = ("simulated", "rotorpy")


@runtime_checkable
class Plant(Protocol):
    """The plant protocol (module doc)."""

    state: np.ndarray

    def reset(self, x0) -> None: ...

    def measure(self, k: int) -> tuple[np.ndarray, float]: ...

    def advance(self, k: int, u_command) -> np.ndarray: ...


@dataclass(frozen=True)
class PlantSettings:
    """Mismatches of the simulated vehicle (all zero = the nominal model (1)).

    Attributes
    ----------
    attitude_tau : float or (float, float)
        Time constant [s] of the inner attitude loop (first-order lag on φ, θ; one value or
        [roll, pitch]); 0 = ideal.
    attitude_gain : float or (float, float)
        Steady-state roll / roll set-point and pitch / pitch set-point (1 = exact tracking).
    thrust_gain : float
        Applied thrust / commanded thrust (1 = no mismatch; 0.97 = a 3 % thrust-coefficient error
        or a 3 % heavier vehicle).
    thrust_tau : float
        Motor (thrust) time constant [s]; 0 = the thrust follows at once.
    disturbance : (float, float, float)
        Constant acceleration [m/s²] in the world frame added to a_ψ (a steady wind).
    measure_attitude : bool
        ``measure`` returns [x, y, z, vx, vy, vz, φ, θ] (the inner loop's attitude) instead of the 6 states.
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
    noise_std : tuple(float, float, float)
        Standard deviations of the measurement noise on position [m], velocity [m/s], yaw [rad].
    seed : int
        Seed of the yaw random walk and of the measurement noise.
    rtol, atol : float
        Tolerances of ``solve_ivp``.
    kind : {"simulated", "rotorpy"}
        Which simulator: :class:`SimulatedPlant` (this module) or rotorpy
        (:mod:`.rotorpy_plant`, which honours only the fields it names).
    """

    attitude_tau: float | tuple = 0.0
    thrust_gain: float = 1.0
    delay_steps: int = 0
    attitude_gain: float | tuple = 1.0
    thrust_tau: float = 0.0
    disturbance: tuple = (0.0, 0.0, 0.0)
    measure_attitude: bool = False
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

    def __post_init__(self):
        if self.kind not in PLANT_KINDS:
            raise ParameterError(f"kind={self.kind!r} is not one of {PLANT_KINDS}")
        for name in ("attitude_tau", "attitude_gain"):
            v = getattr(self, name)
            pair = tuple(v) if isinstance(v, (list, tuple, np.ndarray)) else (v,)
            if len(pair) not in (1, 2) or any(isinstance(a, bool) or not isinstance(a, (int, float, np.floating))
                                              or not math.isfinite(a) for a in pair):
                raise ParameterError(f"{name}={v!r} must be a finite number or a pair [roll, pitch]")
            if name == "attitude_tau" and min(pair) < 0:
                raise ParameterError(f"attitude_tau={v!r} must be >= 0")
            if name == "attitude_gain" and min(pair) <= 0:
                raise ParameterError(f"attitude_gain={v!r} must be > 0")
            object.__setattr__(self, name, float(pair[0]) if len(pair) == 1 else tuple(float(a) for a in pair))
        for name in ("thrust_gain", "thrust_tau", "yaw0", "yaw_rate_std", "yaw_amplitude", "yaw_period", "rtol", "atol"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise ParameterError(f"{name}={v!r} must be a finite number")
        if self.thrust_tau < 0:
            raise ParameterError(f"thrust_tau={self.thrust_tau} must be >= 0")
        dist = np.asarray(self.disturbance, float).ravel() if not isinstance(self.disturbance, str) else None
        if dist is None or dist.shape != (3,) or not np.all(np.isfinite(dist)):
            raise ParameterError(f"disturbance={self.disturbance!r} must be three finite accelerations [m/s²]")
        object.__setattr__(self, "disturbance", tuple(float(a) for a in dist))
        if not isinstance(self.measure_attitude, bool):
            raise ParameterError(f"measure_attitude={self.measure_attitude!r} must be true or false")
        if self.thrust_gain <= 0:
            raise ParameterError(f"thrust_gain={self.thrust_gain} must be > 0")
        if isinstance(self.delay_steps, bool) or not isinstance(self.delay_steps, (int, np.integer)) or self.delay_steps < 0:
            raise ParameterError(f"delay_steps={self.delay_steps!r} must be an integer >= 0")
        if self.yaw_model not in YAW_MODELS:
            raise ParameterError(f"yaw_model={self.yaw_model!r} is not one of {YAW_MODELS}")
        if self.yaw_rate_std < 0 or self.yaw_period <= 0:
            raise ParameterError("yaw_rate_std must be >= 0 and yaw_period > 0")
        ns = tuple(float(v) for v in np.broadcast_to(np.asarray(self.noise_std, float), (3,)))
        if any(v < 0 or not math.isfinite(v) for v in ns):
            raise ParameterError(f"noise_std={self.noise_std!r} must be three finite numbers >= 0")
        object.__setattr__(self, "noise_std", ns)
        object.__setattr__(self, "delay_steps", int(self.delay_steps))

    @property
    def taus(self) -> tuple[float, float]:
        """(τ_φ, τ_θ)."""
        a = self.attitude_tau
        return (a, a) if isinstance(a, float) else a

    @property
    def gains(self) -> tuple[float, float]:
        """(k_φ, k_θ)."""
        a = self.attitude_gain
        return (a, a) if isinstance(a, float) else a

    @property
    def nominal(self) -> bool:
        return (self.kind == "simulated" and max(self.taus) == 0 and self.gains == (1.0, 1.0) and self.thrust_gain == 1
                and self.thrust_tau == 0 and not any(self.disturbance) and self.delay_steps == 0
                and self.yaw_model == "constant" and not any(self.noise_std))


def zero_mismatch(yaw0: float = 0.0) -> PlantSettings:
    return PlantSettings(yaw0=yaw0)


class SimulatedPlant:
    """The simulated vehicle of Section VII (module doc), following the plant protocol."""

    detailed_log = True

    def __init__(self, vehicle: Vehicle, settings: PlantSettings, steps: int):
        self.vehicle, self.s = vehicle, settings
        self.rng_yaw = np.random.default_rng([settings.seed, 1])
        self.rng_noise = np.random.default_rng([settings.seed, 2])
        dt = vehicle.dt
        t = np.arange(steps + 2) * dt
        if settings.yaw_model == "random_walk":
            inc = self.rng_yaw.normal(0.0, settings.yaw_rate_std * math.sqrt(dt), steps + 1)
            self.yaw_samples = settings.yaw0 + np.r_[0.0, np.cumsum(inc)]
        elif settings.yaw_model == "sinusoid":
            self.yaw_samples = settings.yaw0 + settings.yaw_amplitude * np.sin(2 * np.pi * t / settings.yaw_period)
        else:
            self.yaw_samples = np.full(steps + 2, settings.yaw0)
        self.pending: list[np.ndarray] = []

    def reset(self, x0) -> None:
        self.state = np.asarray(x0, float).copy()
        #: the inner loop's actual (T, φ, θ): hovering level before the flight (u_e commanded)
        self.out = np.array([self.s.thrust_gain * self.vehicle.g, 0.0, 0.0])
        self.pending = [self.vehicle.u_e.copy() for _ in range(self.s.delay_steps)]

    def log_columns(self, k: int) -> dict:
        return {"yaw_true": self.yaw(k * self.vehicle.dt), "delay_steps": self.s.delay_steps,
                "T_true": float(self.out[0]), "phi_true": float(self.out[1]), "theta_true": float(self.out[2])}

    def yaw(self, t: float) -> float:
        """True yaw at time t (linear between samples for the random walk)."""
        dt = self.vehicle.dt
        if self.s.yaw_model == "sinusoid":
            return float(self.s.yaw0 + self.s.yaw_amplitude * math.sin(2 * math.pi * t / self.s.yaw_period))
        k = min(int(t // dt), len(self.yaw_samples) - 2)
        w = t / dt - k
        return float((1 - w) * self.yaw_samples[k] + w * self.yaw_samples[k + 1])

    def measure(self, k: int) -> tuple[np.ndarray, float]:
        """Measured state (and attitude, with ``measure_attitude``) and yaw at sample k (seeded noise)."""
        noise, yaw_noise = measurement_noise(self.rng_noise, self.s.noise_std)
        x = self.state + noise
        if self.s.measure_attitude:
            sy = self.s.noise_std[2]
            x = np.r_[x, self.out[1:] + (self.rng_noise.normal(0, sy, 2) if sy else 0.0)]
        return x, self.yaw(k * self.vehicle.dt) + yaw_noise

    def advance(self, k: int, u_command) -> np.ndarray:
        """Queue ``u_command`` (computed at k), apply the command due at k over [kΔt, (k+1)Δt)
        and return that command (what the vehicle's inner loop received; it then produces the
        thrust thrust_gain·T_c and the attitude k·(φ_c, θ_c) through the lags)."""
        self.pending.append(np.asarray(u_command, float).copy())
        u = self.pending.pop(0)
        veh, s = self.vehicle, self.s
        kr, kp = s.gains
        goal = np.array([s.thrust_gain * u[0], kr * u[1], kp * u[2]])
        taus = np.array([s.thrust_tau, *s.taus])
        lag = taus > 0
        out = np.where(lag, self.out, goal)                  # channels without a lag jump to their goal
        dist = s.disturbance
        t0, t1 = k * veh.dt, (k + 1) * veh.dt
        idx = np.flatnonzero(lag)

        def rhs(t, z):
            y = out.copy()
            y[idx] = z[6:]
            a = acceleration(y[0], y[1], y[2], self.yaw(t), veh.g, sin=math.sin, cos=math.cos)
            return [z[3], z[4], z[5], a[0] + dist[0], a[1] + dist[1], a[2] + dist[2],
                    *((goal[idx] - z[6:]) / taus[idx])]
        sol = solve_ivp(rhs, (t0, t1), np.r_[self.state, out[idx]], method="DOP853", rtol=s.rtol, atol=s.atol)
        if not sol.success:
            raise SimulationError(f"plant integration failed at k={k}: {sol.message}")
        z = sol.y[:, -1]
        self.state = z[:6].copy()
        out[idx] = z[6:]
        self.out = out
        return u.copy()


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
    return SimulatedPlant(vehicle, settings, steps)


def plant_of_kind(settings: PlantSettings | None, kind: str, psi: float = 0.0) -> PlantSettings | None:
    """The plant of a scenario whose file says ``settings`` when the user asks for ``kind``
    (``--plant``): ``"model"`` the nominal model (1) (None); ``"simulated"`` :class:`SimulatedPlant`
    with the file's settings (without any: no mismatch, yaw ``psi``, the scenario's constant yaw);
    ``"rotorpy"`` rotorpy's vehicle
    under the file's experimental conditions — input delay, measurement noise, seed, yaw — while
    the file's emulation of the vehicle (attitude lag, thrust mismatch, yaw drift) is dropped:
    rotorpy simulates the vehicle itself.  A file whose plant is already rotorpy keeps its settings."""
    if kind == "model":
        return None
    base = settings if settings is not None else PlantSettings(yaw0=float(psi))
    if kind == "simulated":
        return base if base.kind == "simulated" else replace(base, kind="simulated")
    if kind == "rotorpy":
        if base.kind == "rotorpy":
            return base
        return PlantSettings(kind="rotorpy", delay_steps=base.delay_steps, yaw0=base.yaw0,
                             noise_std=base.noise_std, seed=base.seed)
    raise ParameterError(f"plant kind {kind!r} is not one of ('model',) + {PLANT_KINDS}")
