"""The SQP paths (casadi_sqp converged, casadi_sqp_rti one real-time iteration per step): their
closed loops against the reference paths, the RTI status under the success rule, forced failures,
state constraints and yaw, and a prediction model with an extra state (nx-generic)."""
from dataclasses import dataclass

import numpy as np
import pytest

from thrust_nmpc.certificates.design_kind import CertifiedDesign
from thrust_nmpc.certificates.ellipsoid import Ellipsoid
from thrust_nmpc.errors import ParameterError, SolveError
from thrust_nmpc.io import load_scenario, scenario_path
from thrust_nmpc.model.dynamics import acceleration
from thrust_nmpc.model.local_controller import u_loc
from thrust_nmpc.nmpc import Controller, NMPCProblem, NMPCSolver, StateConstraints
from thrust_nmpc.nmpc.backends.casadi_rti import RtiBackend
from thrust_nmpc.nmpc.backends.casadi_sqp import qp_options
from thrust_nmpc.nmpc.backends.fastcall import FastCall
from thrust_nmpc.nmpc.backends.hpipm import hpipm_status
from thrust_nmpc.nmpc.backends.kkt import kkt_violation
from thrust_nmpc.nmpc.defaults import HPIPM, HPIPM_HOT_ITER_MAX
from thrust_nmpc.nmpc.prediction import TRANSLATIONAL_STATES, PredictionModel
from thrust_nmpc.nmpc.result import RTI, STATUSES, SUCCESS, succeeded
from thrust_nmpc.simulation import RunOptions, Scenario, run_closed_loop


@pytest.fixture(scope="module")
def scen():
    return {k: load_scenario(scenario_path(k))[0] for k in ["1", "3"]}


@pytest.fixture(scope="module")
def converged(scen):
    """The converged SQP closed loops (equal to the reference within 1e-6: test_solve_paths)."""
    return {k: run_closed_loop(scen[k].with_settings(solver="casadi_sqp"), options=RunOptions(steps=25))
            for k in scen}


def test_rti_status_counts_only_on_a_realtime_backend():
    assert RTI in STATUSES and RTI not in SUCCESS
    assert not succeeded(RTI) and succeeded(RTI, realtime=True)
    assert succeeded("optimal") and not succeeded("max_iterations", realtime=True)
    assert [hpipm_status(c) for c in (0, 1, 2, 3, 7, None)] == [
        "optimal", "max_iterations", "numerical_error", "numerical_error", "error", "error"]


@pytest.mark.parametrize("key,bound", [("1", 5e-3), ("3", 1e-3)])
def test_rti_closed_loop(scen, converged, key, bound):
    """RTI: every step after the first is one QP (status "rti") unless its plan's linearisation is
    off by more than rti.max_defect (Scenario 1's first steps, where the roll switches between its
    bounds: a converged solve then); inputs in U; the loop converges and stays within ``bound`` of
    the converged loop (measured: 1.3e-3 and 4.5e-5 over 60 steps, results/benchmark.md)."""
    r = run_closed_loop(scen[key].with_settings(solver="casadi_sqp_rti"), options=RunOptions(steps=25))
    ref = converged[key]
    assert r.completed, r.stopped
    L = r.log.iloc[:-1]
    assert L["status"].iloc[0] == "optimal"                     # the first step converges
    assert set(L["status"]) <= {"rti", "optimal"} and (L["status"] == "rti").sum() >= 15
    assert (L.loc[L["status"] == "rti", "iterations"] == 1).all()
    assert scen[key].design.spec.vehicle.contains_input(r.inputs, tol=1e-9).all()
    dev = float(np.abs(r.states - ref.states).max())
    assert 0 < dev < bound, dev
    assert np.linalg.norm(r.states[-1, :3]) < 0.5 * np.linalg.norm(r.states[0, :3])   # converging


def test_rti_preparation_and_feedback(scen):
    """prepare() before the measurement moves the linearisation out of the step: the step that
    follows only does the feedback (prepare_s ~ 0), and gives the same input as a step that
    prepares itself."""
    sc = scen["3"]
    a = NMPCSolver(NMPCProblem(sc.design), "casadi_sqp_rti", mode="persistent")
    b = NMPCSolver(NMPCProblem(sc.design), "casadi_sqp_rti", mode="persistent")
    assert a.prepare() == 0.0                        # nothing to prepare before the first solve
    ra, rb = a.solve(sc.x0), b.solve(sc.x0)
    assert ra.status == rb.status == "optimal"
    x = sc.x0 + 0.01
    assert a.prepare() > 0
    ra, rb = a.solve(x), b.solve(x)
    assert ra.status == rb.status == "rti" and ra.success
    assert ra.prepare_s < 0.5 * rb.prepare_s
    np.testing.assert_allclose(ra.u, rb.u, atol=1e-12)
    assert "HPIPM status 0" in ra.message and "NLP infeasibility" in ra.message
    assert set(a.backend.timings) >= {"feedback: QP (HPIPM)", "feedback: QP set-up (Python)"}


def _bad_conic(backend):
    """CasADi's HPIPM interface on the RTI's linearisation, limited to one interior-point iteration."""
    import casadi as ca
    lin = backend._lin.f                                  # the linearisation: H and J are its outputs 0, 2
    bad = FastCall(ca.conic("bad", "hpipm", {"h": lin.sparsity_out(0), "a": lin.sparsity_out(2)},
                            qp_options(backend.compiled.nlp, {**backend.compiled.hpipm_opts, "iter_max": 1})))
    bad.bind_arg(2, backend._qp.arg[2])
    return bad


@pytest.mark.parametrize("direct", [True, False])
def test_rti_failed_qp_is_a_failure(scen, direct):
    """A QP that HPIPM does not solve fails the RTI step (HPIPM's status normalised), the
    controller's failure policy acts, and the next step is a converged solve.  Direct path: its QP
    limited to no interior-point iteration, then CasADi's interface (the fallback) to one."""
    sc = scen["3"]
    ctrl = Controller(sc.design, sc.settings.replace(solver="casadi_sqp_rti", restarts=0, on_failure="shift",
                                                     solver_options={"direct": direct}))
    u0 = ctrl.make_step(sc.x0)
    backend = ctrl.solver.backend
    assert isinstance(backend, RtiBackend) and ctrl.last.status == "optimal" and backend.direct is direct
    good, sw = backend._qp, backend.compiled.stagewise
    backend._qp = _bad_conic(backend)
    if direct:
        sw.hot_iter_max = sw.cold_iter_max = 0
    u1 = ctrl.make_step(sc.x0)
    assert ctrl.last.status == "max_iterations" and not ctrl.last.success
    assert ctrl.last.action == "shift (solve failed)"
    assert ("the direct HPIPM QP: status 1" in ctrl.last.message) is direct
    np.testing.assert_allclose(u1, ctrl.vehicle.saturate(backend._U[1]), atol=0)
    backend._qp = good
    if direct:
        sw.hot_iter_max, sw.cold_iter_max = HPIPM_HOT_ITER_MAX, HPIPM["iter_max"]
    ctrl.make_step(sc.x0)
    assert ctrl.last.status == "optimal" and ctrl.last.iterations > 1   # converged after a failure
    ctrl.make_step(sc.x0)
    assert ctrl.last.status == "rti" and ("(direct, hot-started)" in ctrl.last.message) is direct
    assert not np.allclose(u0, u1)


def test_rti_direct_failure_goes_to_casadi_interface(scen):
    """A direct QP that HPIPM does not solve is solved through CasADi's interface on the same
    linearisation; that QP solved, the step is an RTI step, and its message says both."""
    sc = scen["3"]
    s = NMPCSolver(NMPCProblem(sc.design), "casadi_sqp_rti", mode="persistent")
    first = s.solve(sc.x0)
    ref = NMPCSolver(NMPCProblem(sc.design), "casadi_sqp_rti", {"direct": False}, mode="persistent")
    ref.solve(sc.x0)
    sw = s.backend.compiled.stagewise
    sw.hot_iter_max = sw.cold_iter_max = 0
    x = s.problem.model.step(sc.x0, first.u[0], sc.psi) + 1e-3
    r, rr = s.solve(x), ref.solve(x)
    assert r.success and r.status == "rti"
    assert "through CasADi's HPIPM interface" in r.message and "the direct HPIPM QP: status 1" in r.message
    np.testing.assert_allclose(r.u, rr.u, atol=1e-12)


@pytest.mark.parametrize("key", ["1", "3"])
def test_rti_direct_qp_is_the_casadi_qp(scen, key):
    """On one prepared linearisation, the direct feedback QP (StagewiseSQP's stage-wise QP, its
    persistent HPIPM workspace hot-started, the embedding added in place) gives the plan and the
    multipliers of CasADi's HPIPM interface on the same QP (the embedding through ∂g/∂p and
    ∂(∇_w L)/∂p); both the measurement and the yaw moved from the prepared ones."""
    sc = scen[key]
    s = NMPCSolver(NMPCProblem(sc.design), "casadi_sqp_rti", {"hpipm.res_g_max": 1e-12, "hpipm.res_b_max": 1e-12,
                                                              "hpipm.res_d_max": 1e-12, "hpipm.res_m_max": 1e-12},
                   mode="persistent")
    be = s.backend
    assert be.direct
    first = s.solve(sc.x0, sc.psi)
    assert first.success and be.prepare(sc.psi) > 0
    x = s.problem.model.step(sc.x0, first.u[0], sc.psi) + np.r_[2e-3, -1e-3, 1e-3, 5e-3, 0.0, -5e-3]
    dp = be._parameters(x, sc.psi + 0.02) - be._p_lin
    assert np.abs(dp).max() > 1e-3
    st, _, w, lam_g, lam_x = be._feedback_direct(dp)
    assert st["success"] and st["iter_count"] >= 1
    be._prepare_conic(be._w_lin, be._p_lin, be._lam_lin[0])
    stc, _, wc, lam_gc, lam_xc = be._feedback_conic(dp)
    assert stc["success"] and not stc["stand_in"]
    assert np.abs(w - be._w_lin).max() > 1e-4                        # a real step
    np.testing.assert_allclose(w, wc, atol=1e-8)
    np.testing.assert_allclose(lam_g, lam_gc, atol=1e-8)
    np.testing.assert_allclose(lam_x, lam_xc, atol=1e-8)


@pytest.mark.parametrize("options,direct", [({}, True), ({"hessian": "gauss-newton"}, True),
                                            ({"direct": False}, False), ({"hessian": "convexified"}, False)])
def test_rti_direct_path_and_its_fallback(scen, options, direct):
    """The direct feedback QP exists where the direct SQP does; otherwise (direct=False, the
    convexified Hessian) CasADi's HPIPM interface solves every feedback QP; the RTI steps are the
    same either way."""
    sc = scen["3"]
    s = NMPCSolver(NMPCProblem(sc.design), "casadi_sqp_rti", options, mode="persistent")
    assert s.backend.direct is direct
    assert (s.backend.compiled.stagewise is not None) is direct
    first = s.solve(sc.x0)
    r = s.solve(s.problem.model.step(sc.x0, first.u[0], sc.psi))
    assert r.status == "rti" and ("(direct, hot-started)" in r.message) is direct
    keys = set(s.backend.timings)
    assert ("feedback: QP call overhead (CasADi interface)" in keys) is not direct


@pytest.mark.parametrize("options,status,words", [
    ({"sqp.max_iter": 1}, "max_iterations", "Maximum_Iterations_Exceeded"),
    ({"hpipm.iter_max": 1, "sqp.max_iter": 10}, "max_iterations", "Maximum_Iterations_Exceeded"),
    ({"tol_compl": 1e-30}, "numerical_error", "KKT check failed"),
])
def test_forced_sqp_failure(scen, options, status, words):
    """A solve that does not reach the tolerance (iteration limit; QPs that HPIPM does not solve,
    here by its iteration limit; a failed KKT check) is a failed solve: the failure policy acts
    (here: raise)."""
    sc = scen["1"]
    s = NMPCSolver(NMPCProblem(sc.design), "casadi_sqp", options, mode="persistent")
    res = s.solve(sc.x0)
    assert not res.success and res.status == status and words in res.message
    assert "convexified Hessian" in res.message           # the exact Hessian's fallback was tried too
    ctrl = Controller(sc.design, sc.settings.replace(solver="casadi_sqp", solver_options=options, restarts=0))
    with pytest.raises(SolveError, match=status):
        ctrl.make_step(sc.x0)
    assert ctrl.last.action == "stop (solve failed)" and np.isnan(ctrl.last.u).all()


def test_bad_options(scen):
    with pytest.raises(ParameterError, match="not an option of the SQP paths"):
        NMPCSolver(NMPCProblem(scen["3"].design), "casadi_sqp", {"tol": 1e-8}, mode="persistent")
    with pytest.raises(ParameterError, match="hessian='newton' is not one of"):
        NMPCSolver(NMPCProblem(scen["3"].design), "casadi_sqp", {"hessian": "newton"}, mode="persistent")


def test_kkt_violation_measures_what_it_says(scen):
    nlp = NMPCSolver(NMPCProblem(scen["3"].design), "casadi_sqp", mode="persistent").backend.compiled.nlp
    w = np.zeros(len(nlp.vars))
    w[nlp.iu[:, 0]] = 9.81
    g = np.zeros(len(nlp.lbg))
    lam_g, lam_x = np.zeros_like(g), np.zeros_like(w)
    assert kkt_violation(nlp, w, g, lam_g, lam_x, 1e4) == (0.0, 0.0)
    w[nlp.iu[2, 1]] = nlp.ubx[nlp.iu[2, 1]] + 0.5            # a bound violated by 0.5
    lam_x[nlp.iu[3, 2]] = 1e-3                               # a multiplier on an inactive upper bound
    pr, co = kkt_violation(nlp, w, g, lam_g, lam_x, 1e4)
    assert pr == pytest.approx(0.5) and co == pytest.approx(1e-3 * nlp.ubx[nlp.iu[3, 2]])


@pytest.mark.parametrize("solver", ["casadi_sqp", "casadi_sqp_rti"])
def test_state_constraints_and_yaw(scen, solver):
    """State constraints (21) as stage constraints of the QPs, with ψ ≠ 0: the converged SQP gives
    the persistent cyipopt closed loop, RTI stays close to it; the constraints hold (RTI's to its
    linearisation error: the true x(1) differs from the linearised prediction by ~1e-6)."""
    d3 = scen["3"].design
    X = StateConstraints.box([-np.inf, -0.01, -np.inf, -np.inf, -0.05, -np.inf], [np.inf] * 6)
    sc = Scenario("box", d3, x0=scen["3"].x0, psi=0.6, steps=15, state_constraints=X)
    ref = run_closed_loop(sc)
    r = run_closed_loop(sc.with_settings(solver=solver))
    tol = 1e-7 if solver == "casadi_sqp" else 1e-5
    assert r.completed and (r.log["y"] >= -0.01 - tol).all() and (r.log["vy"] >= -0.05 - tol).all()
    assert r.log["vy"].min() < -0.045                          # the constraint is active
    np.testing.assert_allclose(r.states, ref.states, atol=1e-6 if solver == "casadi_sqp" else 2e-3)
    assert r.backend == ("casadi-sqp" if solver == "casadi_sqp" else "casadi-sqp-rti")
    nlp = Controller(d3, sc.settings.replace(solver=solver), state_constraints=X).solver.backend.compiled.nlp
    assert nlp.stage_rows == [0] + [2] * 10 and nlp.stage_nx == [0] + [6] * 10   # x(0) eliminated; (21) in 1..N


def test_nmpc_t_terminal_and_state_constraints_are_last_stage_rows(scen):
    """NMPC-t with state constraints: the terminal constraint (7c) and x(N)'s state constraints
    are the last stage's rows; the plan equals IPOPT's."""
    d1 = scen["1"].design
    H = np.array([[0.0, 1, 0, 0, 0, 0], [0, 0, 0, 0, -1, 0]])
    X = StateConstraints(H, np.maximum(1.05 * d1.terminal_set.support(H), [0.2, 0.3]))
    pr = NMPCProblem(d1, state_constraints=X)
    a = NMPCSolver(pr, "casadi_sqp", mode="persistent")
    b = NMPCSolver(pr, "casadi_ipopt", mode="persistent")
    nlp = a.backend.compiled.nlp
    assert nlp.stage_rows == [0, 2, 2, 2, 2, 3] and nlp.tags[-1] == ("terminal", 5, 0)
    x = scen["1"].x0
    ra, rb = a.solve(x), b.solve(x)
    assert ra.success and rb.success
    np.testing.assert_allclose(ra.u, rb.u, atol=1e-6)
    assert pr.terminal_value(ra.x[-1], 0.0) <= d1.delta + 1e-9 and (ra.x[1:] @ H.T <= X.h + 1e-9).all()


# ---------------------------------------------------------------------- nx-generic
class LagModel(PredictionModel):
    """The translational model (1) with a first-order lag of the thrust: a 7th state s, the
    realised thrust's deviation from g, s⁺ = (1 − α) s + α (T − g); the acceleration uses g + s
    (so the dynamics are nonlinear in the state too).  Local controller: u_loc (22) of the
    translational part."""

    name = "translational + thrust lag"
    nx = 7
    state_names = TRANSLATIONAL_STATES + ("s",)

    def __init__(self, vehicle, gains, alpha=0.6):
        self.vehicle, self.gains, self.alpha = vehicle, gains, alpha

    def _next(self, x, u, psi, sin, cos):
        veh, a = self.vehicle, self.alpha
        acc = acceleration(veh.g + x[6], u[1], u[2], psi, veh.g, sin=sin, cos=cos)
        dt = veh.dt
        return ([x[j] + dt * x[3 + j] + 0.5 * dt**2 * acc[j] for j in range(3)]
                + [x[3 + j] + dt * acc[j] for j in range(3)] + [(1 - a) * x[6] + a * (u[0] - veh.g)])

    def step(self, x, u, psi):
        x, u = np.asarray(x, float), np.asarray(u, float)
        out = self._next(np.moveaxis(x, -1, 0), np.moveaxis(u, -1, 0), psi, np.sin, np.cos)
        return np.stack(np.broadcast_arrays(*out), axis=-1)

    def local_input(self, x, psi):
        return u_loc(np.asarray(x)[..., :6], self.gains, psi, self.vehicle)

    def pyomo_dynamics(self, m):
        import pyomo.environ as pyo
        m.dynamics = pyo.Constraint(m.Iu, m.J, rule=lambda m_, i, j: m_.x[i + 1, j] == self._next(
            [m_.x[i, q] for q in range(7)], [m_.u[i, l] for l in range(3)], m_.psi, pyo.sin, pyo.cos)[j])


@dataclass(frozen=True, eq=False)
class _Spec:
    scheme: str
    vehicle: object
    Q: np.ndarray
    R: np.ndarray
    gains: object
    N: int


@dataclass(frozen=True, eq=False)
class _Design(CertifiedDesign):
    """A design kind of its own (the protocol's members), for a 7-state model; not certified."""
    spec: _Spec
    P: np.ndarray
    delta: float
    prediction_model = "tests.test_sqp:LagModel"
    default_solver = "casadi_sqp"

    @property
    def terminal_set(self):
        return Ellipsoid(self.P, self.delta)

    def check_state_constraints(self, X):
        pass

    def audit(self, **sizes):
        raise NotImplementedError("no audit for the test model")

    def verdict(self, audit=None, N=None):
        return False, "NOT CERTIFIED (a test model)"

    def certificate_text(self, audit=None):
        return "a 7-state test design"


def _lag_problem(design, N):
    s = design.spec
    pad = lambda M, v: np.block([[M, np.zeros((6, 1))], [np.zeros((1, 6)), v * np.ones((1, 1))]])  # noqa: E731
    d7 = _Design(_Spec(s.scheme, s.vehicle, pad(s.Q, 1.0), s.R, s.gains, N), pad(design.P, design.P[0, 0]),
                 design.delta)
    return NMPCProblem(d7, model=LagModel(s.vehicle, s.gains))


@pytest.mark.parametrize("key,N,rti_bound", [("3", 8, 5e-3), ("1", 5, 5e-2)])
def test_any_prediction_model(scen, key, N, rti_bound):
    """A 7-state prediction model: HPIPM's stage dimensions come from the model, and the SQP
    closed loop equals IPOPT's on the same problem; RTI stays close to it (measured: 3e-4 for the
    u-NMPC design, 2.3e-2 for the NMPC-t design, whose roll switches between its bounds and whose
    RTI steps often fall back to converged solves)."""
    pr = _lag_problem(scen[key].design, N)
    model = pr.model
    solvers = {s: NMPCSolver(pr, s, mode="persistent") for s in ("casadi_ipopt", "casadi_sqp", "casadi_sqp_rti")}
    nlp = solvers["casadi_sqp"].backend.compiled.nlp
    assert (nlp.nx, nlp.nu, nlp.N) == (7, 3, N)
    assert qp_options(nlp, {})["nx"] == [0] + [7] * N and nlp.ix.shape == (N, 7)
    x0 = np.r_[scen[key].x0, 0.0]
    xs = {s: x0.copy() for s in solvers}
    traj = {s: [x0] for s in solvers}
    statuses = []
    for k in range(10):
        for s, solver in solvers.items():
            r = solver.solve(xs[s], 0.3)
            assert r.success, (s, k, r.status, r.message)
            if s == "casadi_sqp_rti":
                statuses.append(r.status)
            xs[s] = model.step(xs[s], model.vehicle.saturate(r.u[0]), 0.3)
            traj[s].append(xs[s])
    X = {s: np.array(t) for s, t in traj.items()}
    np.testing.assert_allclose(X["casadi_sqp"], X["casadi_ipopt"], atol=1e-6)
    assert np.abs(X["casadi_sqp_rti"] - X["casadi_sqp"]).max() < rti_bound
    assert "rti" in statuses
    assert np.abs(X["casadi_sqp"][:, 6]).max() > 0.005         # the lag state moves


def test_rti_yaw_enters_through_the_embedding(scen):
    """A yaw that differs from the one the QP was prepared at enters the feedback through the
    parameter sensitivities: the input moves, linearly in the yaw difference."""
    sc = scen["3"]
    pr = NMPCProblem(sc.design)
    us = {}
    for dpsi in (0.0, 0.01, 0.02):
        s = NMPCSolver(pr, "casadi_sqp_rti", mode="persistent")
        first = s.solve(sc.x0, 0.6)
        s.prepare(0.6)
        r = s.solve(pr.model.step(sc.x0, first.u[0], 0.6), 0.6 + dpsi)
        assert r.status == "rti"
        us[dpsi] = r.u
    d1, d2 = us[0.01] - us[0.0], us[0.02] - us[0.0]
    assert np.abs(d1).max() > 1e-5
    np.testing.assert_allclose(d2, 2 * d1, atol=0.02 * np.abs(d2).max())


# ---------------------------------------------------------------------- the direct HPIPM SQP of warm steps
def _warm(key, scen, options=None, steps=2):
    """A casadi_sqp solver after ``steps`` closed-loop solves, and the next warm start (w0, p, λ_g, λ_x)."""
    sc = scen[key]
    s = NMPCSolver(NMPCProblem(sc.design), "casadi_sqp", options, mode="persistent")
    x = sc.x0.copy()
    for _ in range(steps):
        r = s.solve(x, sc.psi)
        assert r.success
        x = s.problem.model.step(x, sc.design.spec.vehicle.saturate(r.u[0]), sc.psi)
    be = s.backend
    pval = be._parameters(x, sc.psi).copy()
    w0, lg0, lx0 = be._start(x, sc.psi)
    return s, (w0, pval, lg0, lx0)


@pytest.mark.parametrize("key", ["1", "3"])
def test_direct_qp_is_the_casadi_qp(scen, key):
    """One QP of the direct path (HPIPM called directly, only the real bounds, hot-started) has the
    step and the multipliers of the same QP solved by CasADi's HPIPM interface (every variable
    bounded, stand-ins for infinite bounds); HPIPM's own accessor reads the solution the in-place
    view reads, and the absent side of the terminal row (7c) has no multiplier."""
    import casadi as ca
    s, (w0, pval, lg0, lx0) = _warm(key, scen)
    c = s.backend.compiled
    nlp, sw = c.nlp, c.stagewise
    sw.max_qp = 1
    one = sw.solve(w0, pval, lg0, lx0)
    assert one.iterations == 1 and len(one.stats["kkt_errors"]) == 2
    lam = ca.SX.sym("lam", nlp.g.shape[0])
    H = ca.hessian(nlp.f + ca.dot(lam, nlp.g), nlp.w)[0]
    J = ca.jacobian(nlp.g, nlp.w)
    lin = ca.Function("lin", [nlp.w, nlp.p, lam], [H, ca.gradient(nlp.f, nlp.w), J, nlp.g])
    Hv, gv, Jv, g0 = lin(w0, pval, lg0)
    qp = ca.conic("q", "hpipm", {"h": H.sparsity(), "a": J.sparsity()}, qp_options(nlp, c.hpipm_opts))
    ref = qp(h=Hv, g=gv, a=Jv, lba=nlp.lbg - g0, uba=nlp.ubg - g0, lbx=nlp.lbx - w0, ubx=nlp.ubx - w0)
    np.testing.assert_allclose(one.w - w0, np.array(ref["x"]).ravel(), atol=1e-7)
    np.testing.assert_allclose(one.lam_g, np.array(ref["lam_a"]).ravel(), atol=1e-6)
    np.testing.assert_allclose(one.lam_x, np.array(ref["lam_x"]).ravel(), atol=1e-6)
    hp = sw.qp
    sol = hp.solution()
    for f in ("u", "x", "pi", "lam_lb", "lam_ub", "lam_lg", "lam_ug"):
        np.testing.assert_array_equal(hp.flat[hp.index(f)], sol[f])
    if key == "1":                                  # NMPC-t: F(x(N)) <= delta, one-sided (masked below)
        assert hp.dims.ng[-1] == 1 and sol["lam_lg"][-1] == 0.0


def test_warm_step_qp_count_is_what_the_check_says(scen):
    """The KKT check decides every iteration: a start that passes it costs no QP, a start one Newton
    step from the solution costs one QP, and a step whose check fails after the first QP continues
    (Scenario 3's warm steps: stationarity ~1e-5 after the first QP, below 1e-8 after the second)."""
    s, start = _warm("3", scen)
    c = s.backend.compiled
    sw = c.stagewise
    warm = c.solve(*start)
    errors = warm.stats["kkt_errors"]
    assert warm.ok and warm.iterations == 2 and "direct HPIPM SQP: 2 QPs" in warm.message
    assert errors[0] > errors[1] > 1e-8 >= errors[2]            # the check failed after one QP: continued
    w0, pval, lg0, lx0 = start
    again = c.solve(warm.w, pval, warm.lam_g, warm.lam_x)        # from the solution: no QP
    assert again.ok and again.iterations == 0 and again.status == "optimal"
    near = c.solve(warm.w + 1e-5, pval, warm.lam_g, warm.lam_x)  # one Newton step from it: one QP
    assert near.ok and near.iterations == 1 and near.stats["kkt_errors"][1] <= 1e-8
    np.testing.assert_allclose(near.w, warm.w, atol=1e-7)             # both within the tolerance of the KKT point
    assert sw.timings["QPs (HPIPM)"] > 0


def test_direct_path_falls_back_to_sqpmethod(scen):
    """A warm step the direct path does not converge (here: at most one QP, Scenario 3 needs two)
    is solved by sqpmethod from the same start; the message says both; the closed loop is the same."""
    ref = run_closed_loop(scen["3"].with_settings(solver="casadi_sqp"), options=RunOptions(steps=8))
    r = run_closed_loop(scen["3"].with_settings(solver="casadi_sqp", solver_options={"direct.max_qp": 1}),
                        options=RunOptions(steps=8))
    assert r.completed and (r.log["status"].iloc[:-1] == "optimal").all()
    np.testing.assert_allclose(r.states, ref.states, atol=1e-9)
    s, start = _warm("3", scen, {"direct.max_qp": 1})
    sol = s.backend.compiled.solve(*start)
    assert sol.ok and "not converged after 1 QPs" in sol.message and "sqpmethod from the same start" in sol.message
    off = NMPCSolver(NMPCProblem(scen["3"].design), "casadi_sqp", {"direct": False}, mode="persistent")
    assert off.backend.compiled.stagewise is None
    assert off.solve(scen["3"].x0).message == "Solve_Succeeded"


@pytest.mark.parametrize("options,words", [({"direct": 1}, "direct=1 must be true or false"),
                                           ({"direct.max_qp": 0}, "direct.max_qp=0 must be an integer >= 1"),
                                           ({"direct.hot_iter_max": 2.5}, "direct.hot_iter_max=2.5 must be")])
def test_direct_options(scen, options, words):
    with pytest.raises(ParameterError, match=words):
        NMPCSolver(NMPCProblem(scen["3"].design), "casadi_sqp", options, mode="persistent")
