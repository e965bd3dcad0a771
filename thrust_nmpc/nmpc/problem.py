"""Description of the two NMPC problems, apart from the objects that solve them (as acados keeps
``AcadosOcp`` apart from ``AcadosOcpSolver``).  numpy only.

* NMPC-t (6)-(9): min Σ_{i<N} ℓ(x(i), u(i)) + F(x(N))  s.t. (7a) dynamics (1), (7b) u(i) ∈ U (4),
  (7c) x(0) = x_k and x(N) ∈ X_f = {xᵀPx <= δ} (33).
* u-NMPC (14)-(16): min Σ_{i<N} ℓ(x(i), u(i))  s.t. (15a)-(15c) (no terminal ingredients).

Both optionally carry state constraints x(i) ∈ X (21), i = 1..N, with X a box or a polyhedron
{x : H x <= h}; the design says whether its certificate honours them
(:meth:`~thrust_nmpc.certificates.design_kind.CertifiedDesign.check_state_constraints`: for the
paper's NMPC-t, X_f ⊆ X, Remark 1).  A problem accepts any design kind
(:mod:`thrust_nmpc.certificates.design_kind`) and predicts with the model the design is certified
for (:func:`model_for_design`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..certificates.design import require_terminal_set_inside
from ..certificates.design_kind import CertifiedDesign
from ..checks import integer, number, vector
from .._lazy import import_reference
from ..errors import ParameterError
from ..linalg import as_finite_array
from ..model.costs import terminal_cost
from .prediction import PredictionModel

#: the designs a problem (and a controller) accepts: every design kind
DESIGNS = (CertifiedDesign,)


def model_for_design(design: CertifiedDesign) -> PredictionModel:
    """The prediction model a design is certified for: the class its kind names
    (``design.prediction_model``, e.g. the paper's (1)-(3) with the design's gains, or the
    inner-loop-aware model with its LQR gain), built by ``from_design(design)``."""
    if not isinstance(design, CertifiedDesign):
        raise ParameterError(f"design={design!r} must be a certified design (Design, FlightDesign, ...)")
    return import_reference(design.prediction_model).from_design(design)


@dataclass(frozen=True, eq=False)
class StateConstraints:
    """X = {x : H x <= h} of (21).  Build a box with :meth:`box`."""

    H: np.ndarray
    h: np.ndarray

    def __post_init__(self):
        H = as_finite_array("H", self.H)
        if H.ndim != 2 or H.shape[0] < 1:
            raise ParameterError(f"H has shape {H.shape}: expected (m, nx) with m >= 1 rows")
        h = as_finite_array("h", self.h, (H.shape[0],))
        if np.any(h <= 0):
            raise ParameterError(f"h={h.tolist()} must be > 0 so that X contains x_e = 0 in its interior (Remark 1)")
        object.__setattr__(self, "H", H)
        object.__setattr__(self, "h", h)

    @property
    def nx(self) -> int:
        return self.H.shape[1]

    @classmethod
    def box(cls, lower, upper) -> "StateConstraints":
        """lower <= x <= upper (vectors of the state's length; ±inf entries are dropped)."""
        lo, up = np.asarray(lower, float).ravel(), np.asarray(upper, float).ravel()
        if lo.shape != up.shape or np.isnan(lo).any() or np.isnan(up).any():
            raise ParameterError(f"box lower={lo.tolist()} and upper={up.tolist()} must be vectors of one length, no nan")
        if np.any(lo >= up):
            raise ParameterError(f"box lower={lo.tolist()} must be < upper={up.tolist()}")
        n = len(lo)
        rows, rhs = [], []
        for i in range(n):
            if np.isfinite(up[i]):
                rows.append(np.eye(n)[i]); rhs.append(up[i])
            if np.isfinite(lo[i]):
                rows.append(-np.eye(n)[i]); rhs.append(-lo[i])
        if not rows:
            raise ParameterError("box: every bound is infinite (no constraint)")
        return cls(np.array(rows), np.array(rhs))

    def contains(self, x, tol: float = 1e-9) -> np.ndarray:
        return np.all(np.asarray(x) @ self.H.T <= self.h + tol, axis=-1)


def check_terminal_set_in(design: CertifiedDesign, X: StateConstraints) -> None:
    """Raise unless X_f ⊆ X (Remark 1): max_{x ∈ X_f} H_j x = sqrt(δ H_j P⁻¹ H_jᵀ) <= h_j
    (:func:`~thrust_nmpc.certificates.design.require_terminal_set_inside`)."""
    require_terminal_set_inside(design.terminal_set, X)


@dataclass(frozen=True, eq=False)
class NMPCProblem:
    """Description of one NMPC problem (6)-(9) or (14)-(16).

    Attributes
    ----------
    design : CertifiedDesign
        Certificate (P, δ) and spec (scheme, Q, R, vehicle, N) of any design kind; its matrices
        have the prediction model's state dimension.
    N : int
        Prediction horizon (defaults to ``design.spec.N``).
    state_constraints : StateConstraints or None
        X of (21), imposed on x(1..N).
    model : PredictionModel or None
        The prediction model (:mod:`.prediction`); None: the design's (:func:`model_for_design`).
    """

    design: CertifiedDesign
    N: int | None = None
    state_constraints: StateConstraints | None = None
    model: PredictionModel | None = None

    def __post_init__(self):
        if not isinstance(self.design, CertifiedDesign):
            raise ParameterError(f"design={self.design!r} must be a certified design (Design, FlightDesign, ...)")
        N = self.design.spec.N if self.N is None else self.N
        object.__setattr__(self, "N", integer("N", N, low=1))
        if self.model is None:
            object.__setattr__(self, "model", model_for_design(self.design))
        nx = self.model.nx
        for name, mat in (("Q", self.Q), ("P", self.P)):
            if mat.shape != (nx, nx):
                raise ParameterError(f"design {name} has shape {mat.shape}; the prediction model "
                                     f"{self.model.name!r} has {nx} states")
        X = self.state_constraints
        if X is not None:
            if X.nx != nx:
                raise ParameterError(f"state_constraints act on {X.nx} states; the prediction model has {nx}")
            self.design.check_state_constraints(X)

    @property
    def terminal(self) -> bool:
        """True for NMPC-t (terminal cost (9) and constraint (7c))."""
        return self.design.spec.scheme == "nmpc-t"

    @property
    def nx(self) -> int:
        return self.model.nx

    @property
    def vehicle(self):
        return self.design.spec.vehicle

    @property
    def Q(self) -> np.ndarray:
        """Stage-cost state weight of (8)."""
        return self.design.spec.Q

    @property
    def R(self) -> np.ndarray:
        """Stage-cost input weight of (8)."""
        return self.design.spec.R

    @property
    def P(self) -> np.ndarray:
        """Terminal weight of (9) and shape of X_f (33)."""
        return self.design.P

    @property
    def delta(self) -> float:
        """Level of X_f (33)."""
        return self.design.delta

    def terminal_value(self, x_N, psi: float) -> float:
        """F (9) of the prediction model's deviation at x(N): e(x_N)ᵀ P e(x_N) for NMPC-t (for the
        paper's model e = x − x_e; the inner-loop model measures it from its offset-free target);
        NaN for u-NMPC (no terminal cost).  The one definition of the reported terminal value."""
        if not self.terminal:
            return float("nan")
        return float(terminal_cost(self.model.deviation(x_N, psi), self.P))


def check_measurement(x, psi, nx: int = 6) -> tuple[np.ndarray, float]:
    """Validate a measurement (x_k, ψ_k): x a real finite vector of ``nx`` states (a complex or a
    boolean array is refused, not cast: :func:`~thrust_nmpc.checks.vector`), ψ a real finite angle
    in [−π, π] (Section II-A; a string or a bool is not an angle: :func:`~thrust_nmpc.checks.number`).
    Returns a copy of x as floats and ψ as a float; raises :class:`ParameterError` naming what is
    wrong.  The usual case — a float64 array of the right shape, a float yaw in range — is accepted
    without the general checks' conversions (it is what they would accept; ~1 µs instead of ~12 µs,
    twice a step on the real-time paths); anything else goes through them."""
    if type(x) is np.ndarray and x.dtype == np.float64 and x.shape == (nx,) and np.isfinite(x).all():
        arr = x.copy()
    else:
        try:
            arr = vector("x", x, (nx,))
        except ParameterError as exc:
            if "shape" not in str(exc) or nx != 6:
                raise
            raise ParameterError(f"{exc} = [x, y, z, vx, vy, vz]") from None
    if type(psi) is float and -math.pi <= psi <= math.pi:        # NaN fails the comparison
        return arr, psi
    try:
        p = number("psi", psi)
    except ParameterError:
        raise ParameterError(f"psi={psi!r} must be a real number: a finite yaw angle in [-π, π] rad") from None
    if not -math.pi <= p <= math.pi:
        raise ParameterError(f"psi={psi!r} must be a finite yaw angle in [-π, π] rad")
    return arr, p
