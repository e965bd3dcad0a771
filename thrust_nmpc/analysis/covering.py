"""The smallest u-NMPC horizon whose certified region provably contains given states, with the
certificate that shows it (``thrust-nmpc tune optimize --cover``, ``tune horizon --cover``).

**What is certified.**  A relaxed-DP certificate of horizon N (:mod:`thrust_nmpc.certificates.horizon`,
:mod:`thrust_nmpc.certificates.flight`) proves stability on a sublevel set {V_N <= c_N} of the
u-NMPC value (14)-(16).  A state x is covered at N when V_N(x) <= c_N; the covering horizon of
states x_1..x_m is the smallest N at which all of them are.

**Proof that a state is covered: a feasible plan.**  The inputs of a solve, projected onto U (4),
are rolled out through the prediction model (numpy, not the solver's model) and their cost
J = Σ_{i<N} ℓ(x(i), u(i)) is computed; V_N(x) is a minimum over such plans, so V_N(x) <= J: a plan
whose cost is <= c_N proves x ∈ {V_N <= c_N}, whatever the solver's accuracy or whether it found
the global minimum.  J is inflated by a relative 1e-12 for the floating-point rollout and sum.

**Proof that a state is not covered: a lower bound.**  For the paper's model, the Lagrangian dual
bound of :mod:`thrust_nmpc.certificates.value_bounds` (tight to ~1e-12 at Section VI's x0: the
plan is then proved globally optimal); for other models (the inner-loop-aware one) the first
stage, V_N(x) >= e(x)ᵀQe(x).  A lower bound above c_N proves x ∉ {V_N <= c_N}.  Since the stage
costs are >= 0, V_N(x) is nondecreasing in N (cutting the last stage of a plan of N + 1 gives a plan
of N), so a lower bound at N holds at every N' >= N: a family whose certified level does not depend
on N (a fixed tuning, the inner-loop design) covers x at no N' >= N once that bound exceeds its level.

**The search** (:func:`covering_horizon`) is an outer loop over N from the family's smallest
certified horizon: at each N the family's certified level c_N (for an optimised family: the
largest level over the tunings at N, :func:`~thrust_nmpc.certificates.optimize.largest_level` —
V_N does not depend on the tuning, so this is the joint search over the tuning and N), then, unless
a lower bound already found exceeds c_N, a solve from each state (the lowest value over the cold
start and perturbed starts) and its enclosure [lower, upper] of V_N.  Each horizon's verdict is
"covered" (every upper <= c_N: proved), "not covered" (some lower > c_N: proved, for that family's
certificate at N), or "undecided" (lower <= c_N < upper).  For an optimised family the level c_N is
the best a local search found, so "not covered at N" is proved for the certificate found, not for
every tuning.

A **certificate family** (:class:`CertificateFamily`) is what a design kind gives the search: its
smallest certified horizon, its level at N with the certificate, the u-NMPC problem of V_N, the
embedding of a user's state and a lower bound of V_N.  One class per kind, registered in
:data:`FAMILIES` by the type of the design or spec (:func:`certificate_family`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from ..certificates.design import ControllerSpec, Design, certify
from ..certificates.flight import FlightDesign, FlightSpec, certify_flight
from ..certificates.horizon import BOUNDS, DELTA_RULES, HorizonCertificate, alpha_lp, horizon_certificate
from ..checks import choice, integer, number, vector
from ..errors import ParameterError, SolveError
from ..nmpc.problem import NMPCProblem
from ..nmpc.solver import NMPCSolver

log = logging.getLogger(__name__)

__all__ = ["LevelAtN", "CertificateFamily", "PaperFamily", "OptimizedFamily", "FlightFamily", "FAMILIES",
           "certificate_family", "ValueEnclosure", "plan_cost", "value_enclosure", "HorizonVerdict",
           "CoverResult", "covering_horizon"]


# ---------------------------------------------------------------- families of certificates
@dataclass(frozen=True, eq=False)
class LevelAtN:
    """A family's certificate at horizon N: ``level`` c_N of the certified set {V_N <= c_N} (None:
    α_N <= 0, N not certified), ``alpha`` = α_N, ``certificate`` the object that shows it and
    ``summary`` its JSON-ready description."""

    N: int
    level: float | None
    alpha: float
    certificate: object
    summary: dict

    @property
    def certified(self) -> bool:
        return self.level is not None


class CertificateFamily:
    """Interface of a family of u-NMPC horizon certificates (module doc).  Subclasses set
    ``name``, ``fixed_level`` (the level does not depend on N), ``N_min`` and ``nx`` and implement
    :meth:`level`, :meth:`problem`, :meth:`state` and :meth:`lower_bound`."""

    name: str = "family"
    fixed_level: bool = True
    N_min: int | None = None
    nx: int = 6

    def level(self, N: int) -> LevelAtN:
        raise NotImplementedError

    def problem(self, N: int) -> NMPCProblem:
        """The u-NMPC problem whose value V_N the certified set is a sublevel set of."""
        raise NotImplementedError

    def state(self, x) -> np.ndarray:
        """A user's state as a state of the prediction model (checked)."""
        return vector("state", x, (self.nx,))

    def lower_bound(self, problem: NMPCProblem, x: np.ndarray, psi: float, plan_u) -> tuple[float, str]:
        """(a proved lower bound of V_N(x), how it was obtained).  Default: the first stage,
        V_N(x) >= e(x)ᵀQe(x) (every stage cost is >= 0, and the first state is x)."""
        e = problem.model.deviation(x, psi)
        v = float(e @ problem.Q @ e)
        return v * (1 - 1e-12), "first stage: V_N(x) >= e(x)ᵀQe(x)"


def _horizon_summary(c: HorizonCertificate, family: str) -> dict:
    d = c.to_dict()
    d["family"] = family
    return d


class PaperFamily(CertificateFamily):
    """The paper's u-NMPC (model (1)-(3)) with the certificate ``bound`` of :mod:`.horizon`
    for the design's own gains and M (a fixed tuning: the level does not depend on N)."""

    fixed_level = True

    def __init__(self, spec: ControllerSpec, bound: str = "growth", delta_rule: str = "exact"):
        self.spec = spec.replace(scheme="u-nmpc")
        self.bound = choice("bound", bound, BOUNDS)
        self.delta_rule = choice("delta_rule", delta_rule, DELTA_RULES)
        self.name = f"{bound} bound, the design's gains and M"
        self._levels: dict[int, LevelAtN] = {}
        first = horizon_certificate(self.spec.replace(N=max(2, self.spec.N)), self.bound, self.delta_rule)
        self.N_min = first.N_min

    def _certificate(self, N: int) -> HorizonCertificate:
        return horizon_certificate(self.spec.replace(N=N), self.bound, self.delta_rule)

    def level(self, N: int) -> LevelAtN:
        if N not in self._levels:
            c = self._certificate(N)
            self._levels[N] = LevelAtN(N, c.sublevel if c.certified else None, float(c.alpha_lp), c,
                                       _horizon_summary(c, self.name))
        return self._levels[N]

    def problem(self, N: int) -> NMPCProblem:
        return NMPCProblem(certify(self.spec.replace(N=N)))

    def lower_bound(self, problem, x, psi, plan_u):
        from ..certificates.value_bounds import value_lower_bound
        s = self.spec
        lb = value_lower_bound(x, problem.N, s.Q, s.R, s.vehicle, psi, plan_u=plan_u, gains=s.gains)
        first = float(x @ s.Q @ x) * (1 - 1e-12)
        if lb.value >= first:
            return lb.value, "Lagrangian dual at the plan's costates (certificates/value_bounds.py)"
        return first, "first stage: V_N(x) >= xᵀQx"


class OptimizedFamily(PaperFamily):
    """The paper's u-NMPC with the certificate ``bound`` whose gains and M are optimised at each N
    for the largest certified level (:func:`~thrust_nmpc.certificates.optimize.optimize_certificate`
    with ``horizon=N``); the level grows with N."""

    fixed_level = False

    def __init__(self, spec: ControllerSpec, bound: str = "growth", delta_rule: str = "exact",
                 alpha_min: float = 1e-4):
        from ..certificates.optimize import optimize_certificate
        self.spec = spec.replace(scheme="u-nmpc")
        self.bound = choice("bound", bound, BOUNDS)
        self.delta_rule = choice("delta_rule", delta_rule, DELTA_RULES)
        self.alpha_min = number("alpha_min", alpha_min, low=0.0, low_open=True)
        self.name = f"{bound} bound, gains and M optimised at each N"
        self._levels = {}
        first = optimize_certificate(self.spec, self.bound, delta_rule=self.delta_rule, alpha_min=self.alpha_min).certificate
        self.N_min = first.N
        if self.bound == "growth":        # already the largest level at N_min (optimize_certificate's stage 2)
            self._levels[first.N] = LevelAtN(first.N, first.sublevel if first.certified else None,
                                             float(first.alpha_lp), first, _horizon_summary(first, self.name))

    def _certificate(self, N: int) -> HorizonCertificate:
        from ..certificates.optimize import optimize_certificate
        return optimize_certificate(self.spec, self.bound, horizon=int(N), delta_rule=self.delta_rule,
                                    alpha_min=self.alpha_min).certificate


class FlightFamily(CertificateFamily):
    """The inner-loop-aware u-NMPC (:mod:`thrust_nmpc.certificates.flight`): its relaxed-DP
    certificate around the LQR, on {V_N <= δ / λmax(Q^-½ P Q^-½)} (the level does not depend on N).
    States: the model's full state, or [x, y, z, vx, vy, vz] completed with hover (level
    attitude, thrust g, no bias)."""

    fixed_level = True

    def __init__(self, design: FlightDesign):
        if design.spec.scheme != "u-nmpc":
            design = certify_flight(design.spec.replace(scheme="u-nmpc"))
        self.design = design
        self.name = "relaxed DP around the LQR (inner-loop model)"
        self.N_min = design.N_min
        self.nx = design.spec.layout.nx
        self._x_e = self.problem(max(2, design.spec.N)).model.x_e

    def level(self, N: int) -> LevelAtN:
        d = self.design
        alpha = alpha_lp(d.gammas[:N]) if 2 <= N <= len(d.gammas) else float("nan")
        ok = bool(alpha > 0)
        summary = {"family": self.name, "N": N, "N_min": d.N_min, "alpha": alpha, "sublevel": d.sublevel,
                   "delta": d.delta, "delta_input": d.delta_input, "delta_remainder": d.delta_remainder,
                   "gamma_2": float(d.gammas[1]), "gamma_max": float(d.gammas.max())}
        return LevelAtN(N, d.sublevel if ok else None, float(alpha), d, summary)

    def problem(self, N: int) -> NMPCProblem:
        return NMPCProblem(self.design, N=N)

    def state(self, x) -> np.ndarray:
        x = vector("state", x)
        if x.shape == (6,):
            full = self._x_e.copy()
            full[:6] = x
            return full
        if x.shape == (self.nx,):
            return x
        raise ParameterError(f"state has {x.size} values; the inner-loop model takes 6 ([x, y, z, vx, vy, vz], "
                             f"the rest at hover) or its {self.nx} states")


def _paper(design, bound, optimize, delta_rule, alpha_min):
    spec = getattr(design, "spec", design)          # a certified design, or its spec
    if optimize:
        return OptimizedFamily(spec, bound, delta_rule, alpha_min)
    return PaperFamily(spec, bound, delta_rule)


def _flight(design, bound, optimize, delta_rule, alpha_min):
    if optimize:
        raise ParameterError("the inner-loop design's certificate has no tuning to optimise here (its LQR, κ and "
                             "δ are fixed by the design file): take its own certificate (optimize=False; "
                             "thrust-nmpc tune horizon FILE --cover)")
    return FlightFamily(design if hasattr(design, "spec") else design.certify())   # a spec is certified first


#: the certificate family of each kind of design or spec (one registration per kind)
FAMILIES = {ControllerSpec: _paper, Design: _paper, FlightSpec: _flight, FlightDesign: _flight}


def certificate_family(design, bound: str = "growth", *, optimize: bool = False, delta_rule: str = "exact",
                       alpha_min: float = 1e-4) -> CertificateFamily:
    """The certificate family of a design or spec (:data:`FAMILIES`): ``bound`` and ``optimize``
    choose among the paper's certificates (ignored by kinds that have one certificate)."""
    for kind, make in FAMILIES.items():
        if isinstance(design, kind):
            return make(design, bound, optimize, delta_rule, alpha_min)
    raise ParameterError(f"design={design!r} is not a design or spec of a known kind "
                         f"({', '.join(k.__name__ for k in FAMILIES)})")


# ---------------------------------------------------------------- enclosures of V_N(x)
def plan_cost(problem: NMPCProblem, x, psi: float, U) -> tuple[float, np.ndarray]:
    """(J, U_admissible): the cost Σ_{i<N} ℓ(x(i), u(i)) of the inputs ``U`` (N, nu) projected onto
    U (4), along the prediction model's own numpy rollout from x, inflated by a relative 1e-12
    (rounding).  V_N(x) <= J (module doc)."""
    m = problem.model
    U = problem.vehicle.saturate(np.asarray(U, float)[:problem.N])
    X = m.rollout_inputs(np.asarray(x, float), U, psi)[:problem.N]
    e = m.deviation(X, psi)
    eu = m.input_deviation(X, U, psi)
    J = float(np.einsum("ki,ij,kj->", e, problem.Q, e) + np.einsum("ki,ij,kj->", eu, problem.R, eu))
    if not math.isfinite(J):
        raise SolveError(f"the plan's cost is not finite at x={np.asarray(x).tolist()}")
    return J * (1 + 1e-12), U


@dataclass(frozen=True, eq=False)
class ValueEnclosure:
    """lower <= V_N(x) <= upper, both proved (module doc): ``upper`` the cost of the verified plan
    ``plan_u``, ``lower`` by ``lower_method``; ``solver_value`` the solver's own objective."""

    x: np.ndarray
    N: int
    upper: float
    lower: float
    lower_method: str
    solver_value: float
    plan_u: np.ndarray

    def verdict(self, level: float) -> str:
        """"covered" (upper <= level), "not covered" (lower > level) or "undecided"."""
        if self.upper <= level:
            return "covered"
        return "not covered" if self.lower > level else "undecided"

    def to_dict(self) -> dict:
        return {"x": self.x.tolist(), "N": self.N, "V_upper": self.upper, "V_lower": self.lower,
                "lower_method": self.lower_method, "solver_value": self.solver_value}


def value_enclosure(family: CertificateFamily, N: int, x, psi: float = 0.0, solver: str = "cyipopt",
                    starts: int = 4, solver_obj: NMPCSolver | None = None) -> ValueEnclosure:
    """An enclosure of V_N(x) for the family's u-NMPC (module doc): the lowest-value solve over the
    cold start and ``starts`` perturbed starts gives the plan; its verified cost the upper bound."""
    x = family.state(x)
    s = solver_obj or NMPCSolver(family.problem(N), solver, mode="persistent")
    best, _ = s.solve_multistart(x, psi, starts=starts)
    if not best.success:
        raise SolveError(f"V_{N} solve failed at x={x.tolist()} from the cold start and {starts} perturbed starts: "
                         f"{best.status}")
    upper, U = plan_cost(s.problem, x, psi, best.u)
    lower, how = family.lower_bound(s.problem, x, psi, U)
    return ValueEnclosure(x, int(N), upper, min(lower, upper), how, float(best.value), U)


# ---------------------------------------------------------------- the search
@dataclass(frozen=True, eq=False)
class HorizonVerdict:
    """One horizon of the search: the family's certificate at N, the enclosures of the states
    (empty when a lower bound found earlier already exceeds the level) and the verdict."""

    N: int
    level: LevelAtN
    enclosures: tuple[ValueEnclosure, ...]
    verdict: str
    reason: str

    def to_dict(self) -> dict:
        return {"N": self.N, "certified": self.level.certified, "level": self.level.level, "alpha": self.level.alpha,
                "verdict": self.verdict, "reason": self.reason, "states": [e.to_dict() for e in self.enclosures]}


@dataclass(frozen=True, eq=False)
class CoverResult:
    """The covering horizon of ``states`` for ``family``: ``N`` (None when none was found up to
    ``N_max``, or when none can exist: ``reason``), the certificate at N (``history[-1]`` when
    covered) and every horizon examined."""

    family: str
    states: np.ndarray
    psi: float
    N: int | None
    history: tuple[HorizonVerdict, ...]
    reason: str
    N_max: int
    proved_never: bool = False
    extra: dict = field(default_factory=dict)

    @property
    def covering(self) -> HorizonVerdict | None:
        return self.history[-1] if self.N is not None else None

    def to_dict(self) -> dict:
        cov = self.covering
        return {"family": self.family, "states": self.states.tolist(), "psi": self.psi, "N": self.N,
                "covered": self.N is not None, "proved_never": self.proved_never, "reason": self.reason,
                "N_max": self.N_max,
                "certificate": cov.level.summary if cov is not None else None,
                "history": [h.to_dict() for h in self.history]}


def covering_horizon(family: CertificateFamily, states, psi: float = 0.0, *, N_max: int = 400,
                     solver: str = "cyipopt", starts: int = 4, progress=None) -> CoverResult:
    """The smallest horizon N <= ``N_max`` of ``family`` whose certified set provably contains
    every state of ``states`` (module doc).  ``progress(row)`` is called with each
    :class:`HorizonVerdict` as it is decided."""
    raw = vector("states", states)
    if raw.ndim == 1:
        raw = raw[None]
    if raw.ndim != 2 or len(raw) == 0:
        raise ParameterError(f"states has shape {raw.shape}: give one state or a list of states of equal length")
    X = np.array([family.state(x) for x in raw], float)
    psi = number("psi", psi, low=-math.pi, high=math.pi)
    N_max = integer("N_max", N_max, low=2)
    starts = integer("starts", starts, low=0)
    if family.N_min is None:
        return CoverResult(family.name, X, psi, None, (), "the family certifies no horizon", N_max, True)
    history: list[HorizonVerdict] = []
    floor = 0.0                      # a proved lower bound of V_N(x_i) for some i, valid at every larger N
    floor_N = None

    def done(row, N, reason, never=False):
        history.append(row)
        if progress is not None:
            progress(row)
        return CoverResult(family.name, X, psi, N, tuple(history), reason, N_max, never)

    for N in range(max(2, family.N_min), N_max + 1):
        lv = family.level(N)
        if not lv.certified:
            row = HorizonVerdict(N, lv, (), "not certified", f"α_{N} = {lv.alpha:.3g} <= 0")
        elif floor > lv.level:
            row = HorizonVerdict(N, lv, (), "not covered",
                                 f"V_{N} >= V_{floor_N} >= {floor:.6g} > level {lv.level:.6g} (proved at N = {floor_N})")
        else:
            solver_obj = NMPCSolver(family.problem(N), solver, mode="persistent")
            enc = tuple(value_enclosure(family, N, x, psi, solver, starts, solver_obj) for x in X)
            verdicts = [e.verdict(lv.level) for e in enc]
            lows = [e.lower for e in enc]
            if max(lows) > floor:
                floor, floor_N = max(lows), N
            if all(v == "covered" for v in verdicts):
                worst = max(e.upper for e in enc)
                return done(HorizonVerdict(N, lv, enc, "covered",
                                           f"max V_{N} <= {worst:.6g} <= level {lv.level:.6g} (plan costs: proved)"),
                            N, f"covered at N = {N}")
            if "not covered" in verdicts:
                i = verdicts.index("not covered")
                row = HorizonVerdict(N, lv, enc, "not covered",
                                     f"state {i}: V_{N} >= {enc[i].lower:.6g} > level {lv.level:.6g} (proved)")
            else:
                row = HorizonVerdict(N, lv, enc, "undecided",
                                     f"lower <= level {lv.level:.6g} < upper for some state")
        history.append(row)
        if progress is not None:
            progress(row)
        log.info("covering search N = %d: %s (%s)", N, row.verdict, row.reason)
        if family.fixed_level and lv.certified and floor > lv.level:
            return CoverResult(family.name, X, psi, None, tuple(history),
                               f"no horizon: the level {lv.level:.6g} does not depend on N and V_N' >= "
                               f"{floor:.6g} for every N' >= {floor_N} (V_N is nondecreasing in N)", N_max, True)
        if family.fixed_level and lv.certified and row.verdict == "undecided":
            return CoverResult(family.name, X, psi, None, tuple(history),
                               f"undecided at N = {N}: a larger N cannot cover what N does not (fixed level, "
                               "V_N nondecreasing in N)", N_max, False)
    return CoverResult(family.name, X, psi, None, tuple(history), f"not covered up to N_max = {N_max}", N_max, False)
