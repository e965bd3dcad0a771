"""What a plant's sensors add: the seeded measurement noise shared by the package's plants
(:mod:`.plant`, :mod:`.rotorpy_plant`, :mod:`.firmware_plant`), and the measurement they compose from it."""

from __future__ import annotations

import numpy as np


def measurement_noise(rng: np.random.Generator, noise_std) -> tuple[np.ndarray, float]:
    """One draw of the measurement noise: (state noise (6,), yaw noise); ``noise_std`` = standard
    deviations on position [m], velocity [m/s] and yaw [rad] (a zero draws nothing)."""
    sp, sv, sy = noise_std
    noise = np.r_[rng.normal(0, sp, 3) if sp else np.zeros(3), rng.normal(0, sv, 3) if sv else np.zeros(3)]
    return noise, (float(rng.normal(0, sy)) if sy else 0.0)


def attitude_noise(rng: np.random.Generator, std: float, n: int) -> np.ndarray:
    """``n`` draws of the noise of a measured attitude (or thrust) of standard deviation ``std``
    (zeros, drawing nothing, when ``std`` is 0).  Plants draw it from a stream of its own, so that
    the position, velocity and yaw noise do not depend on whether the attitude is measured."""
    return rng.normal(0.0, std, n) if std else np.zeros(n)


def measurement(settings, state: np.ndarray, phi_theta, thrust: float, rng_noise: np.random.Generator,
                rng_attitude: np.random.Generator) -> tuple[np.ndarray, float]:
    """What a plant with ``settings`` (a :class:`~.plant.PlantSettings`) measures: (x, yaw noise),
    x = the true ``state`` (6,) plus noise, then with ``measure_attitude`` the true (φ, θ) plus their
    noise, then with ``measure_thrust`` the true thrust plus its noise."""
    noise, yaw_noise = measurement_noise(rng_noise, settings.noise_std)
    x = np.asarray(state, float) + noise
    if settings.measure_attitude:
        x = np.r_[x, np.asarray(phi_theta, float) + attitude_noise(rng_attitude, settings.attitude_noise_std, 2)]
        if settings.measure_thrust:
            x = np.r_[x, thrust + attitude_noise(rng_attitude, settings.thrust_noise_std, 1)]
    return x, yaw_noise
