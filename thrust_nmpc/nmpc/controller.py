"""The controller object for a user's own loop: measure, ``make_step``, apply.

.. code-block:: python

    from thrust_nmpc import Controller
    ctrl = Controller.from_file("scenarios/scenario1.toml")   # a scenario file or a design file
    u = ctrl.make_step(x, psi)      # ndarray (3,) = [T, phi, theta], always inside U (4)
    ctrl.last                       # StepInfo: what the step did
    ctrl.reset()                    # drop warm start and pending commands (new flight)

One step (:meth:`Controller.make_step`):

1. the measurement (x_k, ψ_k) is validated (:class:`~thrust_nmpc.errors.ParameterError` otherwise);
2. the prediction model's state at k is the measurement itself for the paper's model (1); for an
   inner-loop-aware design the estimator of :mod:`.estimator` builds it from the measured position
   and velocity (and attitude, when given: ``x`` may be [p, v, φ, θ(, T)]) and the set-points the
   controller itself sent (the lag states; the bias d of offset-free designs);
   with an input delay of d steps (``settings.delay_steps``), the state the vehicle will be in when
   this step's output arrives is then predicted by the prediction model through the controller's
   **own** d queued outputs: x̂ = F(…F(x_k, q_1)…, q_d) (before the first outputs, the queue holds
   the hover input u_e, the vehicle's state before a flight); d = 0 solves from x_k (the paper);
3. the law gives the output: NMPC-t (6)-(10) or u-NMPC (14)-(17) solved from x̂ — the first input
   u*(0) of a successful solve (:mod:`.result`), projected onto U (4) when it is outside by at most
   ``settings.input_tolerance`` — or the model's local controller (u_loc (22) for the paper's
   model) for ``law="local"``;
4. a failed solve goes to the failure policy (``settings.on_failure``): ``raise``
   (:class:`~thrust_nmpc.errors.SolveError`), ``local`` (u_loc when x̂ ∈ X_f (33), where it is
   admissible), ``shift`` (the next input of the last converged plan); a policy that cannot act
   raises :class:`SolveError` saying why.  An unconverged input is never returned;
5. the output joins the queue; :attr:`Controller.last` holds a :class:`StepInfo`.

A controller accepts any design kind (:mod:`thrust_nmpc.certificates.design_kind`: the paper's
:class:`~thrust_nmpc.certificates.design.Design`, the inner-loop-aware
:class:`~thrust_nmpc.certificates.flight.FlightDesign`, or their specs, certified first) and can
be copied (``copy.deepcopy``) and pickled (see :class:`Controller`).
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..certificates.design_kind import CertifiedDesign, DesignSpec
from ..errors import ParameterError, SolveError
from . import controller_files
from .estimator import make_estimator
from .prediction import PredictionModel
from .problem import NMPCProblem, StateConstraints, check_measurement, model_for_design
from .registry import backend_entry
from .settings import ControllerSettings

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class StepInfo:
    """What one :meth:`Controller.make_step` did.

    Attributes
    ----------
    k : int
        Step counter since the last :meth:`~Controller.reset`.
    action : str
        ``"mpc"``, ``"local"`` (law u_loc), ``"local-saturated"``, ``"local (solve failed)"``,
        ``"shift (solve failed)"`` or ``"stop (solve failed)"`` (the step raised).
    status : str
        The solve's normalised status (:mod:`.result`); ``"n/a"`` for ``law="local"``.
    success : bool
        The solve succeeded (False for the local law and for failed solves).
    iterations : int
    value, terminal_value : float
        V_N(x̂) and x*(N)ᵀPx*(N) of the solve (NaN when it failed or there is none).
    u : ndarray (3,)
        The output (NaN when the step raised).
    u_solver : ndarray (3,)
        The solver's u*(0) before projection onto U (NaN without a successful solve).
    u_projection : float
        max |u − u_solver| (the projection onto U).
    x_measured : ndarray (6,) (or longer, with a measured attitude)
        The measurement x_k.
    x_solved : ndarray (nx,)
        The state the problem was solved from: x_k (or its estimate), or the prediction x̂ through
        the queued outputs.
    psi : float
    prepare_s, solve_s, total_s : float
        Wall times: before the solver call, the solver call, the whole step.
    x_plan, u_plan : ndarrays (N+1, nx), (N, 3)
        The predicted plan of the solve (empty for the local law).
    message : str
        The solver's words, or why a policy could not act.
    """

    k: int
    action: str
    status: str
    success: bool
    iterations: int
    value: float
    terminal_value: float
    u: np.ndarray
    u_solver: np.ndarray
    u_projection: float
    x_measured: np.ndarray
    x_solved: np.ndarray
    psi: float
    prepare_s: float
    solve_s: float
    total_s: float
    x_plan: np.ndarray
    u_plan: np.ndarray
    message: str = ""


_NAN3 = np.full(3, np.nan)


class Controller:
    """NMPC-t, u-NMPC or u_loc for one vehicle (module doc for what a step does).

    A controller can be copied (``copy.deepcopy``) and pickled, after any number of steps.  The
    copy keeps the step counter, the queued outputs, the last applied input, the estimator's
    state, the rest of the last converged plan (for the ``shift`` policy) and :attr:`last`; it
    builds its own solver (:class:`~.solver.NMPCSolver` is rebuilt from the same problem and
    settings: compiled Pyomo/CasADi objects and C pointers cannot be copied), which has no warm
    start: the copy's next solve starts cold (the local-controller rollout, as after
    :meth:`reset`) and converges to the same solution within the solver's tolerance; on the
    real-time backend its next step is a converged solve.

    Parameters
    ----------
    design : CertifiedDesign or DesignSpec
        The certified design of any kind (:mod:`thrust_nmpc.certificates.design_kind`: a
        :class:`~thrust_nmpc.certificates.design.Design`, a
        :class:`~thrust_nmpc.certificates.flight.FlightDesign`, ...); a spec is certified first
        (``spec.certify()``).
    settings : ControllerSettings, optional
        Solver, mode, failure policy, input delay, ... (defaults: :class:`ControllerSettings`).
        The solver's name and mode are checked here (:func:`~.registry.check_solver`): a name no
        backend and no ``SolverFactory`` knows is a :class:`ParameterError`.
    state_constraints : StateConstraints, optional
        X of (21) on x(1..N).
    model : PredictionModel, optional
        The prediction model (:mod:`.prediction`); default the design's
        (:func:`~.problem.model_for_design`: (1)-(3), or the inner-loop-aware model).
    """

    def __init__(self, design: CertifiedDesign | DesignSpec, settings: ControllerSettings | None = None, *,
                 state_constraints: StateConstraints | None = None, model: PredictionModel | None = None):
        if isinstance(design, DesignSpec):
            design = design.certify()
        if not isinstance(design, CertifiedDesign):
            raise ParameterError(f"design={design!r} must be a certified design (Design, FlightDesign, ...) or a "
                                 "spec to certify")
        settings = ControllerSettings() if settings is None else settings
        if not isinstance(settings, ControllerSettings):
            raise ParameterError(f"settings={settings!r} must be a ControllerSettings")
        backend_entry(settings.solver)             # a name nothing knows is refused, whatever the law
        self.design, self.settings = design, settings
        self.vehicle = design.spec.vehicle
        self.problem: NMPCProblem | None = None
        self.solver = None
        if model is None:
            model = model_for_design(design)
        self.model = model
        self.estimator = make_estimator(model, settings.estimator)
        if settings.law == "nmpc":
            from .solver import NMPCSolver
            self.problem = NMPCProblem(design, N=settings.horizon, state_constraints=state_constraints, model=model)
            self.solver = NMPCSolver(self.problem, settings.solver, settings.solver_options, settings.mode,
                                     settings.restarts)
        self.last: StepInfo | None = None
        self.reset()

    # ------------------------------------------------------------------ construction from files
    @classmethod
    def from_file(cls, path: str | Path, **overrides) -> "Controller":
        """The controller of a scenario file (its ``controller``, ``[design]`` and ``[settings]``)
        or of a design file (the design's scheme, default settings); keyword arguments override
        settings fields, e.g. ``solver="casadi_fatrop"``, ``mode="rebuild"``, ``on_failure="shift"``,
        ``delay_steps=1``.  The file is read by the io layer's reader (:mod:`.controller_files`)."""
        design, settings, constraints = controller_files.read(path)
        return cls(design, settings.replace(**overrides), state_constraints=constraints)

    # ------------------------------------------------------------------ state
    @property
    def scheme(self) -> str:
        """``"nmpc-t"``, ``"u-nmpc"`` or ``"local"``."""
        return "local" if self.settings.law == "local" else self.design.spec.scheme

    @property
    def backend_name(self) -> str:
        """Name of the solve path (e.g. ``pynumero-cyipopt``), or ``"u_loc"``."""
        return self.solver.name if self.solver is not None else "u_loc"

    @property
    def backend(self) -> str:
        """Deprecated: :attr:`backend_name` (``backend`` is the solve-path object,
        ``controller.solver.backend``)."""
        warnings.warn("Controller.backend is deprecated: use Controller.backend_name (the solve path's name)",
                      DeprecationWarning, stacklevel=2)
        return self.backend_name

    @property
    def setup_s(self) -> float:
        """One-off set-up of the solver (before the first measurement)."""
        return self.solver.setup_s if self.solver is not None else 0.0

    @property
    def pending(self) -> tuple[np.ndarray, ...]:
        """Outputs sent but not yet applied (oldest first), ``settings.delay_steps`` of them."""
        return tuple(u.copy() for u in self._queue)

    def reset(self, pending=None) -> None:
        """Start a new flight: drop the warm start, the last plan and the queued outputs.
        ``pending`` (d inputs, oldest first) says what is in flight; default: hover u_e."""
        d = self.settings.delay_steps
        if pending is None:
            queue = [self.model.u_e.copy() for _ in range(d)]
        else:
            queue = [np.asarray(u, float).reshape(3).copy() for u in pending]
            if len(queue) != d:
                raise ParameterError(f"pending has {len(queue)} inputs; the controller's delay is {d} step(s)")
        self._queue = queue
        self._applied = queue[0].copy() if queue else self.model.u_e.copy()
        if self.estimator is not None:
            self.estimator.reset()
        self._tail = np.empty((0, 3))
        self._k = 0
        self.last = None
        if self.solver is not None:
            self.solver.reset()

    # ------------------------------------------------------------------ the step
    @property
    def nx(self) -> int:
        """Dimension of the measurement ``make_step`` expects (6 = [x, y, z, vx, vy, vz]; the
        prediction model's state may be larger: ``model.nx``)."""
        return self.model.measurement_sizes[0]

    def predict(self, x: np.ndarray, psi: float) -> np.ndarray:
        """The state when the next output arrives: x propagated by the prediction model through the
        queued outputs."""
        for u in self._queue:
            x = self.model.step(x, u, psi)
        return x

    def make_step(self, x, psi: float = 0.0) -> np.ndarray:
        """The output for the measurement (x_k, ψ_k): [T, φ, θ] ∈ U (4) (module doc)."""
        t0 = time.perf_counter()
        sizes = self.model.measurement_sizes
        try:
            x, psi = check_measurement(x, psi, np.size(x) if np.size(x) in sizes else sizes[0])
        except ParameterError as exc:
            if len(sizes) == 1:
                raise
            raise ParameterError(f"{exc} (or one of the lengths {sizes}: {self.model.name} measurements with "
                                 f"the attitude {self.model.state_names[6:max(sizes)]})") from None
        x_now = x if self.estimator is None else self.estimator.update(x, psi, self._applied)
        x_hat = self.predict(x_now, psi)
        veh = self.vehicle
        info = dict(status="n/a", success=False, iterations=0, value=np.nan, terminal_value=np.nan,
                    u_solver=_NAN3, u_projection=0.0, prepare_s=0.0, solve_s=0.0,
                    x_plan=np.empty((0, self.model.nx)), u_plan=np.empty((0, 3)), message="")
        if self.solver is None:
            u = self.model.local_input(x_hat, psi)
            action = "local"
            if not veh.contains_input(u, tol=1e-12):
                u, action = veh.saturate(u), "local-saturated"
        else:
            u, action = self._solve(x_hat, psi, info, t0, x)
        self._applied = (self._queue[0] if self._queue else u).copy()   # what acts over [t_k, t_k+1)
        self._queue.append(u.copy())
        self._queue.pop(0)
        self.last = StepInfo(self._k, action, u=u.copy(), x_measured=x, x_solved=x_hat, psi=psi,
                             total_s=time.perf_counter() - t0, **info)
        self._k += 1
        return u.copy()

    def _solve(self, x_hat, psi, info, t0, x):
        veh, s = self.vehicle, self.settings
        res = self.solver.solve(x_hat, psi)
        term = self.problem.terminal_value(res.x[-1], psi) if res.success else float("nan")   # F (9)
        info.update(status=res.status, iterations=res.iterations, value=res.value,
                    terminal_value=term, prepare_s=res.prepare_s, solve_s=res.solve_s,
                    x_plan=res.x, u_plan=res.u, message=res.message)
        if res.success:
            u_raw = res.u[0]
            gap = float(max(0.0, -np.min(veh.input_margin(u_raw))))
            if gap > s.input_tolerance:
                res = res.failed("input_outside_U", f"{res.status}, but u*(0) is outside U by {gap:.3g} "
                                 f"> input_tolerance = {s.input_tolerance:g}")
                info.update(status=res.status, message=res.message, value=np.nan, terminal_value=np.nan)
            else:
                u = veh.saturate(u_raw)
                info.update(success=True, u_solver=u_raw.copy(), u_projection=float(np.max(np.abs(u - u_raw))))
                self._tail = res.u[1:].copy()
                return u, "mpc"
        # the solve failed: the policy decides, or says why it cannot
        why = f"solve failed at step {self._k}: {res.status}" + (f" ({res.message})" if res.message else "")
        if s.on_failure == "local":
            E, e = self.design.terminal_set, self.model.deviation(x_hat, psi)
            if E.contains(e):
                log.warning("%s; applying the local controller (x in X_f)", why)
                return self.model.local_input(x_hat, psi), "local (solve failed)"
            why += (f"; the 'local' policy cannot act: the state is outside X_f "
                    f"(eᵀPe = {float(E.value(e)):.4g} > δ = {E.level:.4g})")
        elif s.on_failure == "shift":
            if len(self._tail):
                u, self._tail = veh.saturate(self._tail[0]), self._tail[1:]
                log.warning("%s; applying the next input of the last converged plan (%d left)", why, len(self._tail))
                return u, "shift (solve failed)"
            why += "; the 'shift' policy cannot act: no input of a converged plan is left"
        info["message"] = why
        self.last = StepInfo(self._k, "stop (solve failed)", u=_NAN3.copy(), x_measured=x, x_solved=x_hat, psi=psi,
                             total_s=time.perf_counter() - t0, **info)
        log.error("%s", why)
        raise SolveError(why)
