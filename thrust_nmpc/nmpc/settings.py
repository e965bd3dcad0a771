"""Settings of a :class:`~thrust_nmpc.nmpc.controller.Controller`: a frozen dataclass, each field
documented below it, validated on construction (errors name the field and the condition).

In a scenario file they are the ``[settings]`` table; ``Controller.from_file(path, **overrides)``
and :meth:`ControllerSettings.replace` override single fields.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

from ..checks import choice, integer, number, text
from ..errors import ParameterError
from .estimator import estimator_settings
from .registry import MODES

LAWS = ("nmpc", "local")
POLICIES = ("raise", "local", "shift")


@dataclass(frozen=True)
class ControllerSettings:
    """How a controller computes its output (the what — Q, R, N, P, δ — is the design's)."""

    law: str = "nmpc"
    """``"nmpc"``: the design's scheme, NMPC-t (6)-(10) or u-NMPC (14)-(17); ``"local"``: the
    feedback-linearisation law u_loc (22) alone (saturated onto U where it leaves it)."""

    solver: str = "cyipopt"
    """Solver name: a backend of :mod:`thrust_nmpc.nmpc.registry` (``cyipopt``, ``ipopt``,
    ``ripopt``, ``casadi_ipopt``, ``casadi_fatrop``, ``casadi_sqp``, ``casadi_sqp_rti``, or one a
    user registered; docs/solvers.md) or any other name ``pyomo.environ.SolverFactory`` knows.  A
    name neither knows is refused when the controller is built
    (:func:`~thrust_nmpc.nmpc.registry.check_solver`)."""

    mode: str = "persistent"
    """``"persistent"``: one model per controller, measurements written into it, warm-started
    from the shifted previous plan (real time); ``"rebuild"``: a new Pyomo model every step (the
    paper's way, kept to compare with its computing times).  The one default mode of every solve
    path (:class:`~thrust_nmpc.nmpc.solver.NMPCSolver` takes it from here)."""

    solver_options: dict = field(default_factory=dict)
    """Solver options merged over thrust_nmpc's defaults (:mod:`thrust_nmpc.nmpc.defaults`), e.g.
    ``{"tol": 1e-10}``; fatrop's are named ``fatrop.NAME``, the SQP paths' ``sqp.NAME``,
    ``hpipm.NAME`` and their own (docs/solvers.md); checked when the controller is built."""

    on_failure: str = "raise"
    """What a step does when the solve fails (:mod:`thrust_nmpc.nmpc.result`): ``"raise"`` a
    :class:`~thrust_nmpc.errors.SolveError`; ``"local"``: apply u_loc (22) when the state is in
    X_f (33), where it is admissible, else raise; ``"shift"``: apply the next input of the last
    converged plan while one is left, else raise.  An unconverged input is never returned."""

    input_tolerance: float = 1e-7
    """A converged input outside U (4) by at most this much (interior-point solvers may relax
    bounds by ~1e-8, e.g. fatrop) is projected onto U and the distance reported in
    ``last.u_projection``; farther outside, the solve counts as failed."""

    delay_steps: int = 0
    """Input delay d in sampling periods: the output of ``make_step`` at k reaches the vehicle at
    k + d (Section VII-A: d = 1).  With d > 0 the controller solves from the state predicted by the
    model through its own d queued outputs, not from the measurement itself (0: the paper's
    uncompensated controller)."""

    horizon: int | None = None
    """Prediction horizon N; ``None``: the design's ``N``."""

    restarts: int = 2
    """Cold restarts of a failed solve from perturbed starts before the failure policy acts
    (:mod:`thrust_nmpc.nmpc.solver`): a symmetric start can sit on a saddle of the NLP."""

    estimator: dict = field(default_factory=dict)
    """Noise levels of the state estimator of inner-loop-aware designs (:mod:`.estimator`:
    ``position_std``, ``velocity_std``, ``acceleration_std``, ``disturbance_std``), over its
    defaults; must stay empty for the paper's model, whose state is the measurement."""

    def __post_init__(self):
        choice("law", self.law, LAWS)
        text("solver", self.solver)
        choice("mode", self.mode, MODES)
        if not isinstance(self.solver_options, dict) or not all(isinstance(k, str) for k in self.solver_options):
            raise ParameterError(f"solver_options={self.solver_options!r} must be a mapping of option names to values")
        object.__setattr__(self, "solver_options", dict(self.solver_options))
        if not isinstance(self.estimator, dict):
            raise ParameterError(f"estimator={self.estimator!r} must be a mapping of noise levels")
        estimator_settings(self.estimator)               # validates keys and values
        object.__setattr__(self, "estimator", dict(self.estimator))
        choice("on_failure", self.on_failure, POLICIES)
        object.__setattr__(self, "input_tolerance", number("input_tolerance", self.input_tolerance, low=0.0))
        object.__setattr__(self, "delay_steps", integer("delay_steps", self.delay_steps, low=0))
        object.__setattr__(self, "restarts", integer("restarts", self.restarts, low=0))
        if self.horizon is not None:
            try:
                object.__setattr__(self, "horizon", integer("horizon", self.horizon, low=1))
            except ParameterError as exc:
                raise ParameterError(f"{exc} (or None: the design's N)") from None

    def replace(self, **changes) -> "ControllerSettings":
        """A copy with some fields changed (validated again); an unknown field is an error."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ParameterError(f"unknown controller settings {sorted(unknown)}; "
                                 f"allowed: {sorted(f.name for f in fields(self))}")
        return replace(self, **changes)


def settings_from_dict(data: dict, source: str = "settings", base: ControllerSettings | None = None) -> ControllerSettings:
    """:class:`ControllerSettings` from a ``[settings]`` table (over ``base``, default the defaults)."""
    if not isinstance(data, dict):
        raise ParameterError(f"{source}: settings must be a table, got {type(data).__name__}")
    try:
        return (base or ControllerSettings()).replace(**data)
    except ParameterError as exc:
        raise ParameterError(f"{source}: {exc}") from None
