"""A closed-loop experiment as data: which controller (design and settings), from where, on which
plant, for how long.  Frozen and picklable, so that a run can be shipped to a worker."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..certificates.design_kind import CertifiedDesign
from ..checks import integer, number
from ..errors import ParameterError
from ..linalg import as_finite_array
from ..nmpc.problem import StateConstraints
from ..nmpc.settings import ControllerSettings
from .plant import PlantSettings


@dataclass(frozen=True, eq=False)
class Scenario:
    """A closed-loop experiment.

    Attributes
    ----------
    name : str
    design : CertifiedDesign
        Certificate and spec (scheme, Q, R, N, P, δ) of any design kind
        (:mod:`thrust_nmpc.certificates.design_kind`); the design names its prediction model (a
        FlightDesign the inner-loop-aware one).
    x0 : array (6,)
    psi : float
        Yaw ψ [rad] of the nominal plant, constant (Section II-A).
    steps : int
        Number of sampling periods simulated.
    settings : ControllerSettings
        How the controller computes (law, solver, mode, failure policy, input delay, ...).
    state_constraints : StateConstraints or None
        X of (21).
    plant : PlantSettings or None
        The simulated vehicle (Section VII conditions); None = the nominal model (1).
    description : str
    """

    name: str
    design: CertifiedDesign
    x0: np.ndarray
    psi: float = 0.0
    steps: int = 60
    settings: ControllerSettings = field(default_factory=ControllerSettings)
    state_constraints: StateConstraints | None = None
    plant: PlantSettings | None = None
    description: str = ""

    def __post_init__(self):
        if not isinstance(self.design, CertifiedDesign):
            raise ParameterError(f"design={self.design!r} must be a certified design (Design, FlightDesign, ...)")
        object.__setattr__(self, "x0", as_finite_array("x0", self.x0, (6,)))
        object.__setattr__(self, "steps", integer("steps", self.steps, low=1))
        try:
            object.__setattr__(self, "psi", number("psi", self.psi, low=-math.pi, high=math.pi))
        except ParameterError:
            raise ParameterError(f"psi={self.psi!r} must be a yaw angle in [-π, π] rad") from None
        if not isinstance(self.settings, ControllerSettings):
            raise ParameterError(f"settings={self.settings!r} must be a ControllerSettings")
        if self.plant is not None and not isinstance(self.plant, PlantSettings):
            raise ParameterError(f"plant={self.plant!r} must be PlantSettings or None")

    @property
    def scheme(self) -> str:
        """``"nmpc-t"``, ``"u-nmpc"`` or ``"local"`` (u_loc (22) alone): the scheme of the
        scenario's controller, the same name and value as :attr:`Controller.scheme
        <thrust_nmpc.nmpc.controller.Controller.scheme>`."""
        return "local" if self.settings.law == "local" else self.design.spec.scheme

    @property
    def controller(self) -> str:
        """The former name of :attr:`scheme` (kept for code written against it; a scenario file
        still says ``controller = "..."``)."""
        return self.scheme

    @property
    def horizon(self) -> int:
        """The prediction horizon N the controller uses (0 for u_loc)."""
        if self.settings.law == "local":
            return 0
        return self.settings.horizon if self.settings.horizon is not None else self.design.spec.N

    def with_settings(self, **changes) -> "Scenario":
        """A copy with some controller settings changed (e.g. ``mode="persistent"``)."""
        return replace(self, settings=self.settings.replace(**changes))

    def replace(self, **changes) -> "Scenario":
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)
