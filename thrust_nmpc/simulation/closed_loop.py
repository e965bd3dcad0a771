"""Receding-horizon closed loops (11) and (18), and u_loc alone (Scenario 4): a thin loop over any
plant that follows the plant protocol (:mod:`.plant`)::

    for k in range(steps):
        x, psi = plant.measure(k)
        u = controller.make_step(x, psi)       # thrust_nmpc.Controller
        plant.advance(k, u)
        log(controller.last)

:func:`run_closed_loop` is a pure function of (scenario, x0, options) — all picklable data — that
builds its own controller and (unless one is given) its own plant, and returns a
:class:`ClosedLoopResult`: a pandas DataFrame with one row per step k (the true state at t = kΔt,
the input applied from t, V(x_k), x*(N|k)ᵀPx*(N|k), the solver status and iterations, the wall
times and the action taken) and a last row with the final state.  A failed solve that the
controller's policy cannot handle stops the run (``stopped`` says why; the log is kept); Ctrl-C
raises :class:`~thrust_nmpc.errors.RunInterrupted` carrying the partial result.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import pandas as pd

from . import interrupts
from ..checks import flag, integer, memory_request, number
from ..errors import ParameterError, RunInterrupted, SimulationError, SolveError
from ..linalg import as_finite_array
from ..nmpc.controller import Controller, StepInfo
from .plant import PlantSettings, make_plant
from .scenario import Scenario

log = logging.getLogger(__name__)

STATE_COLUMNS = ["x", "y", "z", "vx", "vy", "vz"]
INPUT_COLUMNS = ["T", "phi", "theta"]
#: memory a simulated step takes (its log row, the plant's records; measured about 2.5 kB): a run
#: of more steps than fit in memory is refused before it starts
STEP_BYTES = 4096


@dataclass(frozen=True)
class RunOptions:
    """Settings of :func:`run_closed_loop` that are not the controller's (those are
    ``Scenario.settings``; change them with :meth:`Scenario.with_settings`).

    Attributes
    ----------
    steps : int or None
        Override of ``Scenario.steps`` (an integer >= 1).
    progress : bool
        Log one INFO line per step (logger ``thrust_nmpc.simulation.closed_loop``).
    plant : PlantSettings or None
        Override of ``Scenario.plant`` (None keeps the scenario's).
    settle : (float, float) or None
        (tol, seconds): end the run early, as complete, once every true state has stayed within
        ``tol`` of hover (0) over the last ``seconds`` (a region-of-attraction campaign then
        simulates a converging run only until it has converged).  None: run every step.
    """

    steps: int | None = None
    progress: bool = False
    plant: PlantSettings | None = None
    settle: tuple | None = None

    def __post_init__(self):
        if self.steps is not None:
            object.__setattr__(self, "steps", integer("steps", self.steps, low=1))
        object.__setattr__(self, "progress", flag("progress", self.progress))
        if self.plant is not None and not isinstance(self.plant, PlantSettings):
            raise ParameterError(f"plant={self.plant!r} must be PlantSettings or None")
        if self.settle is not None:
            if isinstance(self.settle, (str, bytes)) or not hasattr(self.settle, "__len__") or len(self.settle) != 2:
                raise ParameterError(f"settle={self.settle!r} must be (tol, seconds) or None")
            tol = number("settle tol", self.settle[0], low=0.0, low_open=True)
            sec = number("settle seconds", self.settle[1], low=0.0, low_open=True)
            object.__setattr__(self, "settle", (tol, sec))


class LoggedRun:
    """What a run with a ``log`` (one row per step, the columns of :data:`STATE_COLUMNS` and
    :data:`INPUT_COLUMNS`) offers: a simulated closed loop, a flight."""

    @property
    def states(self) -> np.ndarray:
        return self.log[STATE_COLUMNS].to_numpy()

    @property
    def inputs(self) -> np.ndarray:
        """Applied inputs (rows with an input)."""
        return self.log[INPUT_COLUMNS].dropna().to_numpy()

    def to_csv(self, path) -> None:
        self.log.to_csv(path, index=False)


@dataclass(frozen=True, eq=False)
class ClosedLoopResult(LoggedRun):
    """Log of a closed-loop run.

    ``log`` columns: k, t, x, y, z, vx, vy, vz (true state at t), T, phi, theta (command applied
    from t), psi (yaw used by the controller), V, terminal_value, delta, status, iterations,
    action, prepare_s, solve_s, total_s, u_projection; with a detailed plant log (the simulated
    plant of Section VII, or any plant without ``detailed_log = False``) also x_meas … vz_meas,
    T_computed, phi_computed, theta_computed (the controller's output at k, applied by the plant
    after its own latency), the plant's extra columns (yaw_true, delay_steps) and
    ``compensated_steps`` (the controller's own delay model).  ``stopped`` is None for a complete
    run, else the reason; a run stopped by Ctrl-C (the partial result of
    :class:`~thrust_nmpc.errors.RunInterrupted`) ends with a row marked ``interrupted`` holding
    the state at which it stopped.  ``scheme`` is the controller's scheme (``controller`` is its
    former name).  ``setup_s`` is the one-off set-up of the solver, before the first step;
    ``backend`` names the solve path."""

    scenario: str
    scheme: str
    log: pd.DataFrame
    stopped: str | None = None
    setup_s: float = 0.0
    backend: str = ""

    @property
    def completed(self) -> bool:
        return self.stopped is None

    @property
    def controller(self) -> str:
        """The former name of :attr:`scheme` ("nmpc-t", "u-nmpc" or "local")."""
        return self.scheme



def _row(k: int, dt: float, x_true, applied, info: StepInfo | None, delta: float, detailed: bool,
         extra: dict) -> dict:
    r = {"k": k, "t": k * dt, **dict(zip(STATE_COLUMNS, map(float, x_true)))}
    r.update(dict(zip(INPUT_COLUMNS, map(float, applied))) if applied is not None
             else {c: np.nan for c in INPUT_COLUMNS})
    if info is None:                                     # the final row
        r.update(psi=np.nan, V=np.nan, terminal_value=np.nan, delta=delta, status="final", iterations=0,
                 action="final", prepare_s=0.0, solve_s=0.0, total_s=0.0, u_projection=0.0)
    else:
        r.update(psi=info.psi, V=info.value, terminal_value=info.terminal_value, delta=delta,
                 status=info.status, iterations=info.iterations, action=info.action,
                 prepare_s=info.prepare_s, solve_s=info.solve_s, total_s=info.total_s,
                 u_projection=info.u_projection)
    if detailed:
        xm = info.x_measured if info is not None else np.full(6, np.nan)
        r.update({f"{c}_meas": float(v) for c, v in zip(STATE_COLUMNS, xm)})
        u = info.u if info is not None else np.full(3, np.nan)
        r.update({f"{c}_computed": float(v) for c, v in zip(INPUT_COLUMNS, u)})
        r.update(extra)
    return r


def _interrupted_row(rows: list, k: int, x_start, dt: float, plant, delta: float, detailed: bool, extra) -> dict:
    """The last row of a run stopped by Ctrl-C: at the step that was under way (k, the state it
    started from: nothing of it is logged as applied), or, when step k's row was already written,
    at k + 1 with the plant's state then; no input, marked ``interrupted``."""
    if len(rows) > k:                          # step k finished: the run stopped before k + 1
        k += 1
    if x_start is not None and len(rows) == k:
        x = np.asarray(x_start, float)
    else:
        try:
            x = np.array(plant.state, float)
        except Exception:                      # a plant that cannot say: the state is not known
            x = np.full(6, np.nan)
    try:
        more = extra(k)
    except Exception:
        more = {}
    r = _row(k, dt, x, None, None, delta, detailed, more)
    r.update(status="interrupted", action="interrupted")
    return r


def run_closed_loop(scenario: Scenario, x0=None, options: RunOptions | None = None, *,
                    plant=None, controller: Controller | None = None) -> ClosedLoopResult:
    """Simulate ``scenario`` from ``x0`` (default ``scenario.x0``) under ``options``.

    ``plant``: any object following the plant protocol (:mod:`.plant`); default: the package's
    plant for ``options.plant`` or ``scenario.plant`` (the nominal model (1) when both are None).
    ``controller``: a :class:`~thrust_nmpc.nmpc.controller.Controller` of the scenario's design
    and settings to reuse (it is reset first, so the run is the one a new controller gives; a
    campaign of many closed loops then compiles its solver once per worker); default: a new one."""
    if not isinstance(scenario, Scenario):
        raise ParameterError(f"scenario={scenario!r} must be a Scenario")
    opts = options or RunOptions()
    if not isinstance(opts, RunOptions):
        raise ParameterError(f"options={opts!r} must be RunOptions")
    d = scenario.design
    veh = d.spec.vehicle
    x_init = scenario.x0 if x0 is None else as_finite_array("x0", x0, (6,))
    steps = scenario.steps if opts.steps is None else opts.steps
    memory_request("steps", steps, STEP_BYTES, what="closed-loop steps")
    if plant is None:
        plant = make_plant(opts.plant if opts.plant is not None else scenario.plant, veh, scenario.psi, steps)
    if controller is None:
        ctrl = Controller(d, scenario.settings, state_constraints=scenario.state_constraints)
    else:
        if not isinstance(controller, Controller):
            raise ParameterError(f"controller={controller!r} must be a Controller")
        if controller.settings != scenario.settings:
            raise ParameterError("controller= has other settings than the scenario's; build it with "
                                 "Controller(scenario.design, scenario.settings)")
        ctrl = controller
        ctrl.reset()
    detailed = bool(getattr(plant, "detailed_log", True))
    columns = getattr(plant, "log_columns", None)
    plant.reset(x_init)
    rows, stopped = [], None

    def extra(k):
        out = dict(columns(k)) if columns is not None else {}
        out["compensated_steps"] = ctrl.settings.delay_steps
        return out

    k, calm, settled, x_step = 0, 0, False, None   # x_step: the state step k started from, until its row is in
    tol, need = (opts.settle[0], max(1, int(round(opts.settle[1] / veh.dt)))) if opts.settle else (0.0, 0)
    try:
        for k in range(steps):
            x_true = x_step = np.array(plant.state, float)
            if opts.settle:
                calm = calm + 1 if np.max(np.abs(x_true)) <= tol else 0
                if calm >= need:                 # converged: the last `need` states are within tol
                    settled = True
                    break
            x_meas, psi = plant.measure(k)
            try:
                u = ctrl.make_step(x_meas, psi)
                applied = plant.advance(k, u)
            except (SolveError, SimulationError) as exc:    # the log keeps the step that stopped the run
                rows.append(_row(k, veh.dt, x_true, None, ctrl.last, d.delta, detailed, extra(k)))
                stopped = str(exc)
                break
            info = ctrl.last
            rows.append(_row(k, veh.dt, x_true, applied, info, d.delta, detailed, extra(k)))
            x_step = None
            if opts.progress:
                log.info("[%s] k=%3d t=%5.1fs |p|=%.4f %s it=%d %.1f ms", scenario.name, k, k * veh.dt,
                         np.linalg.norm(x_true[:3]), info.status, info.iterations, info.total_s * 1e3)
            interrupts.check()                    # a Ctrl-C whose exception was lost (:mod:`.interrupts`)
        else:
            k = steps
            settled = True
        if settled:
            rows.append(_row(k, veh.dt, np.array(plant.state, float), None, None, d.delta, detailed, extra(k)))
    except KeyboardInterrupt:
        interrupts.clear()
        rows.append(_interrupted_row(rows, k, x_step, veh.dt, plant, d.delta, detailed, extra))
        partial = ClosedLoopResult(scenario.name, scenario.scheme, pd.DataFrame(rows),
                                   f"interrupted at k={k}", ctrl.setup_s, ctrl.backend_name)
        raise RunInterrupted(f"{scenario.name}: interrupted at k={k}", partial) from None
    if stopped is not None:
        log.warning("[%s] stopped: %s", scenario.name, stopped)
    return ClosedLoopResult(scenario.name, scenario.scheme, pd.DataFrame(rows), stopped,
                            ctrl.setup_s, ctrl.backend_name)
