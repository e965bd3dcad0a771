"""Monte-Carlo closed loops: x0, ψ and the plant mismatch drawn per sample from seeded
distributions, one closed loop per sample.

Sample i draws from ``numpy.random.default_rng([seed, i])`` (so a sample does not depend on which
worker runs it, nor on the order):

* x0 = the scenario's x0 + (U(−0.1, 0.1) m per position, U(−0.2, 0.2) m/s per velocity);
* ψ ~ U(−π, π) (the plant's initial yaw, held constant);
* attitude lag τ ~ U(0, 0.1) s, thrust gain ~ U(0.9, 1.1), input delay ∈ {0, 1} step (each 1/2);
  no noise.  The controller is the scenario's, uncompensated (the paper's).

A sample has ``converged`` as :func:`thrust_nmpc.simulation.metrics.assess` says it stabilized
(completed, inputs in U, settled over the last 2 s; an offset is allowed and reported).
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..errors import ParameterError
from .cache import cached_controller
from .engine import Campaign, Task

POSITION_SPREAD, VELOCITY_SPREAD = 0.1, 0.2
TAU_RANGE, GAIN_RANGE, DELAYS = (0.0, 0.1), (0.9, 1.1), (0, 1)


def draw(x0, seed: int, i: int) -> dict:
    """The draws of sample ``i`` (module doc)."""
    rng = np.random.default_rng([int(seed), int(i)])
    dx = np.r_[rng.uniform(-POSITION_SPREAD, POSITION_SPREAD, 3), rng.uniform(-VELOCITY_SPREAD, VELOCITY_SPREAD, 3)]
    return {"x0": np.asarray(x0, float) + dx, "psi": float(rng.uniform(-math.pi, math.pi)),
            "attitude_tau": float(rng.uniform(*TAU_RANGE)), "thrust_gain": float(rng.uniform(*GAIN_RANGE)),
            "delay_steps": int(rng.choice(DELAYS))}


def montecarlo_point(scenario, seed: int, i: int, steps: int) -> dict:
    """One sample: its draws, a closed loop on the mismatched plant, the assessment."""
    from ..simulation.closed_loop import STATE_COLUMNS, RunOptions, run_closed_loop
    from ..simulation.metrics import assess, convergence_time
    from ..simulation.plant import PlantSettings
    t0 = time.perf_counter()
    d = draw(scenario.x0, seed, i)
    plant = PlantSettings(tau_roll=d["attitude_tau"], tau_pitch=d["attitude_tau"], gain_thrust=d["thrust_gain"],
                          delay_steps=d["delay_steps"], yaw0=d["psi"])
    r = run_closed_loop(scenario.replace(x0=d["x0"], psi=d["psi"]), options=RunOptions(steps=steps, plant=plant),
                        controller=cached_controller(scenario))
    a = assess(r, scenario.design.spec.vehicle)
    return {"sample": int(i), **{c: float(v) for c, v in zip(STATE_COLUMNS, d["x0"])}, "psi": d["psi"],
            "attitude_tau": d["attitude_tau"], "thrust_gain": d["thrust_gain"], "delay_steps": d["delay_steps"],
            "converged": a["stabilized"], "status": "completed" if r.completed else f"stopped: {r.stopped}",
            "inputs_in_U": a["inputs_in_U"], "offset_m": a["offset_m"], "amplitude_m": a["amplitude_m"],
            "convergence_s": convergence_time(r), "seconds": time.perf_counter() - t0}


def montecarlo_campaign(scenario, samples: int, seed: int = 0, steps: int | None = None,
                        name: str = "montecarlo") -> Campaign:
    """``samples`` Monte-Carlo closed loops of ``scenario`` (module doc)."""
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise ParameterError(f"samples={samples!r} must be an integer >= 1")
    steps = scenario.steps if steps is None else steps
    tasks = [Task(f"sample{i:07d}", montecarlo_point, (scenario, seed, i, steps)) for i in range(samples)]
    spec = {"scenario": scenario.name, "controller": scenario.controller, "horizon": scenario.horizon, "seed": seed,
            "steps": steps, "x0": scenario.x0.tolist(), "position_spread": POSITION_SPREAD,
            "velocity_spread": VELOCITY_SPREAD, "tau": TAU_RANGE, "gain": GAIN_RANGE, "delays": DELAYS}
    return Campaign(name, tasks, spec)
