"""Feasibility of the NMPC-t problem from a given state: Remark 2 (Procedure 1, step 6), and the
classification of a state as inside or outside the feasible set X_N (the region of attraction of
NMPC-t by recursive feasibility), telling "infeasible" from "the solver failed".

* :func:`minimal_feasible_horizon` — the smallest N_T for which the NMPC-t problem (6)-(7) from x0
  is solved (the success rule of :mod:`thrust_nmpc.nmpc.result`): Remark 2's procedure;
* :func:`terminal_reachability` — min over admissible inputs of x(N)ᵀPx(N) (the phase-1 problem of
  the terminal constraint (7c), with the state constraints kept): x0 is N-step feasible exactly
  when this minimum is <= δ.  It has no terminal constraint and is well conditioned, so it
  cross-checks the first (the NMPC-t optimum at the smallest feasible horizon has its terminal
  constraint active, and IPOPT then needs hundreds of iterations);
* :func:`classify_feasibility` — ``feasible`` (a plan re-simulated with the model: inputs in U,
  x(N) ∈ X_f), ``infeasible`` (proved by the reachability bound of
  :mod:`thrust_nmpc.nmpc.reachability`, or on an inner-loop model by the dual separation of
  :mod:`thrust_nmpc.nmpc.dual_separation`; no NLP solver involved), or ``unknown`` (the phase-1 minimum
  found is above δ but it is a local minimum of a non-convex problem, or the solver failed): the
  reason says which;
* :class:`FeasibilityOracle` — the same verdicts, fast enough for campaigns (a 101 × 101 slice of
  X_N in well under a minute): the phase-1 problem solved by single shooting over the inputs
  (L-BFGS-B on the box U (4), gradients by batched central differences of the prediction model's
  step — in the matrix form of :func:`~thrust_nmpc.nmpc.reachability.affine_structure` when the
  model has one, in closed form for model (1) —, state constraints as a quadratic penalty) from
  the plan of the previous state of a grid line or ray (``hint``), from the cold start and from
  perturbed starts; the plan found is re-simulated and checked exactly as above.  Infeasibility is
  proved by the reachability bound of :class:`~thrust_nmpc.nmpc.reachability.SeparationBound`
  (model (1) and the inner-loop-aware model), tried first with the direction that proved the
  previous state, then with the normal of X_f at x(N) of the phase-1 minimiser, then by a short
  search from the starts of :func:`~thrust_nmpc.nmpc.reachability.infeasibility_certificate`.
  On a model with an inner loop (outputs that are not the inputs themselves) three more steps:
  the **dual separation** of :mod:`thrust_nmpc.nmpc.dual_separation` (the neighbour's (h, μ)
  first, then its LP search), which keeps the coupling between set-points, lag states and node
  accelerations; the phase-1 search from more starts (the dual relaxation's plan, seeded
  bang-bang and uniform plans), by the exact-Jacobian Gauss-Newton of
  :mod:`thrust_nmpc.nmpc.lifted_phase1` when there are no state constraints; last, the
  **bisection** of the set-point box until every box has a dual separation proof
  (:func:`~thrust_nmpc.nmpc.dual_separation.branch_and_bound`, ``branch_nodes`` boxes at most).
  What is proved and what is not is the same as for :func:`classify_feasibility`.

X_f and the terminal cost are measured by the prediction model's deviation e_x
(:func:`terminal_values`: x − x_e for model (1), from the offset-free target in the yaw frame for
the inner-loop-aware model), as the Pyomo problem does.
"""

from __future__ import annotations

import contextlib
import time
import zlib
from dataclasses import dataclass

import numpy as np

from ..checks import integer
from ..errors import ParameterError
from ..model.dynamics import acceleration_array
from ..nmpc.problem import NMPCProblem, check_measurement
from ..nmpc.dual_separation import DualSeparation, branch_and_bound, horizon_structure
from ..nmpc.lifted_phase1 import LiftedPhase1
from ..nmpc.reachability import SeparationBound, affine_structure, infeasibility_certificate
from ..nmpc.solver import NMPCSolver
from ..nmpc.warmstart import cold_start, perturbed_start
from ..simulation.scenario import Scenario

VERDICTS = ("feasible", "infeasible", "unknown")


def _check_N(name: str, N) -> int:
    return integer(name, N, low=1)


def minimal_feasible_horizon(scenario: Scenario, N_max: int = 50, solver: str = "cyipopt",
                             solver_options: dict | None = None) -> int | None:
    """Procedure 1 step 6 / Remark 2: smallest N_T (1..N_max) for which the first NMPC-t problem
    from ``scenario.x0`` is solved; None if none is."""
    if scenario.design.spec.scheme != "nmpc-t":
        raise ParameterError("minimal_feasible_horizon applies to NMPC-t designs (Remark 2)")
    N_max = _check_N("N_max", N_max)
    for N in range(1, N_max + 1):
        res = NMPCSolver(NMPCProblem(scenario.design, N=N), solver, dict(solver_options or {})).solve(
            scenario.x0, scenario.psi)
        if res.success:
            return N
    return None


def terminal_values(problem: NMPCProblem, X, psi: float) -> np.ndarray:
    """e_xᵀ P e_x of the states X (..., nx): the terminal cost (9) and the function of X_f (33),
    with e_x the prediction model's deviation (x − x_e for model (1); from the offset-free target
    in the yaw frame for the inner-loop-aware model)."""
    e = problem.model.deviation(np.asarray(X, float), psi)
    return np.einsum("...i,ij,...j->...", e, problem.P, e)


def _phase1(problem: NMPCProblem, x0, psi: float, guess):
    """One phase-1 solve from ``guess``: (value of the re-simulated plan or nan, U, status)."""
    import pyomo.environ as pyo

    from ..nmpc.pyomo_model import build_model, plan, warm_start
    from ..nmpc.solverfactory import get_solver, solve_model
    m = build_model(problem, x0, psi)
    warm_start(m, *guess)
    m.terminal.deactivate()
    m.cost.deactivate()
    m.reach = pyo.Objective(expr=m.terminal_value)
    ok, status, _, _ = solve_model(get_solver("cyipopt", {"tol": 1e-10}), "cyipopt", m)
    if not ok:
        return float("nan"), None, status
    _, U = plan(m)
    veh = problem.vehicle
    U = veh.saturate(U)
    X = problem.model.rollout_inputs(x0, U, psi)
    if problem.state_constraints is not None and not problem.state_constraints.contains(X[1:]).all():
        return float("nan"), None, "state_constraints_violated"
    return float(terminal_values(problem, X[-1], psi)), U, status


def terminal_reachability(design, x0, psi: float, N: int, starts: int = 0) -> tuple[float, np.ndarray]:
    """min_u x(N)ᵀPx(N) s.t. the model from x0 and u(i) ∈ U (4) (from the cold start and
    ``starts`` perturbed starts): (value, the minimising inputs (N, 3)); the value is re-computed
    by simulating the inputs with the model.  NaN when every solve failed."""
    problem = design if isinstance(design, NMPCProblem) else NMPCProblem(design, N=_check_N("N", N))
    if not problem.terminal:
        raise ParameterError("terminal_reachability needs an NMPC-t design (a terminal set X_f)")
    x0, psi = check_measurement(x0, psi, problem.nx)
    best, best_U = float("nan"), np.full((problem.N, 3), np.nan)
    guesses = [cold_start(problem, x0, psi)] + [perturbed_start(problem, x0, psi, a) for a in range(1, starts + 1)]
    for g in guesses:
        v, U, _ = _phase1(problem, x0, psi, g)
        if U is not None and not (v >= best):
            best, best_U = v, U
    return best, best_U


@dataclass(frozen=True, eq=False)
class Feasibility:
    """Whether x0 ∈ X_N (the feasible set of NMPC-t with horizon N and X_f).

    ``verdict`` ∈ {"feasible", "infeasible", "unknown"}; ``reason`` says on what it rests;
    ``margin``: δ − x(N)ᵀPx(N) of the verified plan (feasible), the separation gap of the
    reachability proof (infeasible), or δ − the lowest phase-1 value found (unknown, NaN when no
    solve succeeded); ``inputs``: the verified plan's inputs (feasible) or None; ``seconds``;
    ``method``: ``plan`` (verified plan), ``proof`` (reachability bound), ``local-minimum`` or
    ``solver-failure`` (unknown); ``h``: the separating direction of a proof (else None);
    ``mu``: the multipliers (K, 3) of a dual separation proof
    (:mod:`~thrust_nmpc.nmpc.dual_separation`), None for the plain reachability bound; ``tree``:
    the :class:`~thrust_nmpc.nmpc.dual_separation.BranchProof` of a proof by bisection of the
    set-points (then h and mu are None)."""

    verdict: str
    reason: str
    margin: float
    inputs: np.ndarray | None
    seconds: float
    method: str = ""
    h: np.ndarray | None = None
    mu: np.ndarray | None = None
    tree: object | None = None

    @property
    def feasible(self) -> bool:
        return self.verdict == "feasible"


def classify_feasibility(problem: NMPCProblem, x0, psi: float = 0.0, starts: int = 2) -> Feasibility:
    """Classify x0 for the NMPC-t problem ``problem`` (module doc)."""
    if not problem.terminal:
        raise ParameterError("classify_feasibility applies to NMPC-t problems (u-NMPC is feasible everywhere)")
    t0 = time.perf_counter()
    x0, psi = check_measurement(x0, psi, problem.nx)
    cert = infeasibility_certificate(problem, x0, psi)
    if cert is not None and cert.proven:
        return Feasibility("infeasible", "reachability bound: " + cert.explain(), cert.gap, None,
                           time.perf_counter() - t0, "proof", cert.h)
    st = affine_structure(problem.model)
    if (cert is not None and st is not None and not st.direct
            and horizon_structure(problem.model, problem.N, problem.vehicle.u_lower, problem.vehicle.u_upper)):
        dual = DualSeparation(problem, psi).search(x0)
        if dual.proven:
            return Feasibility("infeasible", "dual separation bound: " + dual.explain(), dual.gap, None,
                               time.perf_counter() - t0, "proof", dual.h, dual.mu)
    delta = problem.delta
    best, statuses = float("nan"), []
    guesses = [cold_start(problem, x0, psi)] + [perturbed_start(problem, x0, psi, a) for a in range(1, starts + 1)]
    for g in guesses:
        v, U, status = _phase1(problem, x0, psi, g)
        statuses.append(status)
        if U is not None and v <= delta:
            return Feasibility("feasible", f"plan verified by simulation: x(N)ᵀPx(N) = {v:.6g} <= δ = {delta:.6g}",
                               delta - v, U, time.perf_counter() - t0, "plan")
        if U is not None and not (v >= best):
            best = v
    if np.isfinite(best):
        reason = (f"phase-1 minimum found x(N)ᵀPx(N) = {best:.6g} > δ = {delta:.6g} from {len(guesses)} starts "
                  "(a local minimum: likely infeasible, not a proof)")
    else:
        reason = f"the phase-1 solves failed ({', '.join(statuses)})"
    return Feasibility("unknown", reason, delta - best, None, time.perf_counter() - t0,
                       "local-minimum" if np.isfinite(best) else "solver-failure")


def verify_plan(problem: NMPCProblem, x0, psi: float, U) -> tuple[bool, float, str]:
    """Re-simulate the inputs U (N, nu) with the prediction model from x0: (inputs in U (4), the
    state constraints (21) hold on x(1..N) and x(N)ᵀPx(N) <= δ; x(N)ᵀPx(N); what failed)."""
    veh = problem.vehicle
    U = np.asarray(U, float)
    if U.shape != (problem.N, problem.model.nu) or not np.all(np.isfinite(U)):
        return False, float("nan"), f"the plan has shape {U.shape} or non-finite inputs"
    if not veh.contains_input(U).all():
        return False, float("nan"), "an input lies outside U (4)"
    X = problem.model.rollout_inputs(np.asarray(x0, float), U, psi)
    v = float(terminal_values(problem, X[-1], psi))
    if problem.state_constraints is not None and not problem.state_constraints.contains(X[1:]).all():
        return False, v, "a predicted state violates the state constraints (21)"
    if not v <= problem.delta:
        return False, v, f"x(N)ᵀPx(N) = {v:.6g} > δ = {problem.delta:.6g}"
    return True, v, ""


def _one_blas_thread():
    """A context limiting BLAS to one thread (threadpoolctl, when installed; else nothing)."""
    global _CONTROLLER
    if _CONTROLLER is None:
        try:
            from threadpoolctl import ThreadpoolController
            _CONTROLLER = ThreadpoolController()
        except ImportError:
            _CONTROLLER = False
    return _CONTROLLER.limit(limits=1, user_api="blas") if _CONTROLLER else contextlib.nullcontext()


_CONTROLLER = None


class _Reached(Exception):
    def __init__(self, u, value):
        super().__init__()
        self.u, self.value = u, value


class FeasibilityOracle:
    """Fast classification of states for one NMPC-t problem and yaw (module doc).

    :meth:`classify` returns a :class:`Feasibility`; it remembers the last verified plan and the
    last separating direction and tries them first on the next state (``warm=True``), which is
    what makes grid lines and bisections cheap.  Deterministic for a given sequence of states."""

    def __init__(self, problem: NMPCProblem, psi: float = 0.0, starts: int = 2, penalty: float = 1e4,
                 fd_step: float = 1e-6, random_starts: int = 2, branch_nodes: int = 500):
        if not problem.terminal:
            raise ParameterError("FeasibilityOracle applies to NMPC-t problems (u-NMPC is feasible everywhere)")
        _, psi = check_measurement(np.zeros(problem.nx), psi, problem.nx)
        self.problem, self.psi, self.starts = problem, psi, int(starts)
        self.model, veh = problem.model, problem.vehicle
        self.N, self.nu = problem.N, problem.model.nu
        self.lo, self.hi = veh.u_lower, veh.u_upper
        self.bounds = [(float(self.lo[l]), float(self.hi[l])) for _ in range(self.N) for l in range(self.nu)]
        self.penalty, self.fd = float(penalty), float(fd_step)
        st = affine_structure(problem.model)
        self.bound = SeparationBound(problem, psi) if st is not None else None
        # the dual separation where the outputs are not the inputs themselves (model (1)'s
        # plain bound is already the exact support of its acceleration set)
        self.dual = (DualSeparation(problem, psi) if st is not None and not st.direct
                     and horizon_structure(problem.model, self.N, self.lo, self.hi) is not None else None)
        self.random_starts, self.branch_nodes = int(random_starts), int(branch_nodes)
        self.lifted = (LiftedPhase1(self.dual.hs, self.dual.P, psi, veh.g)
                       if self.dual is not None and problem.state_constraints is None else None)
        n = self.N * self.nu
        self._E = np.concatenate([np.zeros((1, n)), np.eye(n) * self.fd, -np.eye(n) * self.fd])
        self.reset()

    def reset(self) -> None:
        """Forget the hints (last plan, last separating direction)."""
        self._U = None
        self._h = None
        self._hmu = None
        self._tree = None

    # ------------------------------------------------------------------ phase 1 by single shooting
    def _values(self, x0, Ub: np.ndarray) -> np.ndarray:
        """Phase-1 objective for a batch of input sequences Ub (B, N, nu)."""
        Xc = self.problem.state_constraints
        if self.bound is not None and self.bound.Bs is not None and Xc is None:
            # the paper's model: x(N) = A^N x0 + Σ B_i a_ψ(u_i), X_f centred at x_e = 0
            a = acceleration_array(Ub, self.psi, self.problem.vehicle.g)
            XN = self.bound.AN @ x0 + np.einsum("nij,bnj->bi", self.bound.Bs, a)
            return np.einsum("bi,ij,bj->b", XN, self.bound.P, XN)
        X = np.repeat(x0[None], len(Ub), axis=0)
        pen = np.zeros(len(Ub))
        st, g = (self.bound.st if self.bound is not None else None), self.problem.vehicle.g
        for i in range(self.N):
            X = st.step(X, Ub[:, i], self.psi, g) if st is not None else self.model.step(X, Ub[:, i], self.psi)
            if Xc is not None:
                viol = np.maximum(0.0, X @ Xc.H.T - Xc.h)
                pen += (viol ** 2).sum(axis=1)
        return terminal_values(self.problem, X, self.psi) + self.penalty * pen

    def _fun(self, x0, target: float):
        def f(u):
            v = self._values(x0, (u[None] + self._E).reshape(-1, self.N, self.nu))
            if v[0] <= target:                   # deep enough inside: stop (the plan is verified next)
                raise _Reached(u.copy(), float(v[0]))
            n = len(u)
            return float(v[0]), (v[1:n + 1] - v[n + 1:]) / (2 * self.fd)
        return f

    def _shoot(self, x0, U0) -> tuple[float, np.ndarray]:
        """Phase-1 by single shooting from U0; stops early once x(N)ᵀPx(N) <= δ/2 (so that the plan
        handed to the next state has a margin).  On a model with a lifted prediction and no state
        constraints: the bounded Gauss-Newton of :mod:`~thrust_nmpc.nmpc.lifted_phase1` (exact
        Jacobian) instead."""
        if self.lifted is not None:
            return self.lifted.solve(x0, self.dual.sep.center(x0), U0)
        from scipy.optimize import minimize
        u0 = np.clip(np.asarray(U0, float), self.lo, self.hi).ravel()
        try:
            r = minimize(self._fun(x0, 0.5 * self.problem.delta), u0, jac=True, method="L-BFGS-B",
                         bounds=self.bounds, options={"maxiter": 80, "ftol": 1e-12, "gtol": 1e-9})
            u, v = r.x, float(r.fun)
        except _Reached as hit:
            u, v = hit.u, hit.value
        return v, np.clip(u.reshape(self.N, self.nu), self.lo, self.hi)

    # ------------------------------------------------------------------ proofs
    def _prove(self, x0, candidates, search: bool):
        if self.bound is None:
            return None
        for h in candidates:
            if h is not None and self.bound.gap(x0, h) > 1e-9:
                return np.asarray(h, float) / np.linalg.norm(h), self.bound.gap(x0, h)
        if search:
            cert = self.bound.certificate(x0, [h for h in candidates if h is not None], maxiter=400)
            if cert.proven:
                return cert.h, cert.gap
        return None

    def classify(self, x0, warm: bool = True) -> Feasibility:
        """The verdict for x0 (module doc); ``warm=False`` ignores the hints.  BLAS runs on one
        thread meanwhile (L-BFGS-B's tiny products are many times slower with a threaded BLAS on
        a busy machine)."""
        with _one_blas_thread():
            return self._classify(x0, warm)

    def _classify(self, x0, warm: bool) -> Feasibility:
        t0 = time.perf_counter()
        x0, _ = check_measurement(x0, self.psi, self.problem.nx)
        pr, delta, psi = self.problem, self.problem.delta, self.psi

        def done(verdict, reason, margin, method, U=None, h=None, mu=None, tree=None):
            if U is not None:
                self._U = U
            if h is not None and mu is None:
                self._h = h
            if mu is not None:
                self._hmu = (h, mu)
            if tree is not None:
                self._tree = tree
            return Feasibility(verdict, reason, float(margin), U, time.perf_counter() - t0, method, h, mu, tree)

        def feasible(v, U, how):
            return done("feasible", f"plan verified by simulation{how}: x(N)ᵀPx(N) = {v:.6g} <= δ = {delta:.6g}",
                        delta - v, "plan", U=U)

        def proved(p, how):
            return done("infeasible", f"reachability bound{how}: gap {p[1]:.3g} > 0", p[1], "proof", h=p[0])

        def tree_proved(t):
            return done("infeasible", f"dual separation by bisection of the set-points: {t.leaves} boxes, smallest "
                        f"gap {t.min_gap:.3g} > 0", t.min_gap, "proof-tree", tree=t)

        def dual_proved(c, how):
            return done("infeasible", f"dual separation bound{how}: gap {c.gap:.3g} > 0 (net of a rounding "
                        f"allowance {c.allowance:.2g})", c.gap, "proof", h=c.h, mu=c.mu)

        if warm and self._h is not None:                      # 1. the neighbour's proof
            p = self._prove(x0, [self._h], search=False)
            if p is not None:
                return proved(p, " (direction of a neighbouring state)")
        if warm and self.dual is not None and self._hmu is not None:
            c = self.dual.certificate(x0, *self._hmu)
            if c.proven:
                return dual_proved(c, " (multipliers of a neighbouring state)")
        if warm and self.dual is not None and self._tree is not None:   # the neighbour's tree, followed
            t = branch_and_bound(self.dual, x0, self._tree.leaves + 20, hint=self._tree)
            if t is not None:
                return tree_proved(t)
        if warm and self._U is not None:                      # 2. the neighbour's plan as it is
            ok, v, _ = verify_plan(pr, x0, psi, self._U)
            if ok:
                return feasible(v, self._U, " (plan of a neighbouring state)")
        guesses = ([self._U] if (warm and self._U is not None) else []) + [cold_start(pr, x0, psi)[1]]
        best, best_U = np.inf, None
        for G in guesses:                                     # 3. phase 1 from the hint and the cold start
            v, U = self._shoot(x0, G)
            ok, vv, _ = verify_plan(pr, x0, psi, U)
            if ok:
                return feasible(vv, U, "")
            if v < best:
                best, best_U = v, U
        h0 = self._h_from(x0, best_U)
        # 4. a proof, searched (on an inner-loop model the dual search below supersedes the plain one's)
        p = self._prove(x0, [h0, self._h if warm else None], search=self.dual is None)
        if p is not None:
            return proved(p, "")
        relaxed = None
        if self.dual is not None:                             # 4b. the dual separation, searched
            c = self.dual.search(x0, starts=[self._hmu] if (warm and self._hmu is not None) else ())
            if c.proven:
                return dual_proved(c, "")
            relaxed = c.relaxed_plan
        starts = [(f"perturbed start {a}", perturbed_start(pr, x0, psi, a)[1]) for a in range(1, self.starts + 1)]
        if relaxed is not None:                               # the convexified problem's plan
            starts.append(("the dual relaxation's plan", relaxed))
        rng = np.random.default_rng(zlib.crc32(np.ascontiguousarray(x0).tobytes()))
        for a in range(self.random_starts if self.dual is not None else 0):   # bang-bang / uniform random plans
            R = rng.random((self.N, self.nu))
            starts.append((f"random start {a + 1}", self.lo + (self.hi - self.lo) * (np.round(R) if a % 2 == 0 else R)))
        for how, G in starts:                                 # 5. the other starts
            v, U = self._shoot(x0, G)
            ok, vv, _ = verify_plan(pr, x0, psi, U)
            if ok:
                return feasible(vv, U, f" ({how})")
            best = min(best, v)
        if self.dual is not None and self.branch_nodes > 0:    # 6. bisection of the set-points
            t = branch_and_bound(self.dual, x0, self.branch_nodes, self._hmu if warm else None,
                                 hint=self._tree if warm else None)
            if t is not None:
                return tree_proved(t)
        return done("unknown", f"phase-1 minimum found x(N)ᵀPx(N) = {best:.6g} > δ = {delta:.6g} from "
                    f"{len(guesses) + len(starts)} starts and no reachability proof (a local minimum, or a state "
                    "near the boundary of X_N)", delta - best, "local-minimum")

    def _h_from(self, x0, U):
        """P·x(N) of the phase-1 minimiser: the normal of X_f's level set at the closest point found."""
        if U is None:
            return None
        if self.bound is None:
            return None
        X = self.model.rollout_inputs(x0, U, self.psi)
        return self.bound.normal(X[-1], x0)
