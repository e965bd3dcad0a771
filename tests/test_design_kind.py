"""The design-kind protocol (thrust_nmpc/certificates/design_kind.py): no layer dispatches on a
design's class; both built-in kinds answer every member; a new kind is one spec class and one
design class, and runs through the Controller, the closed loop and the reports unchanged."""
import ast
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from thrust_nmpc.certificates.design import Design
from thrust_nmpc.certificates.design_kind import CertifiedDesign, DesignSpec, SublevelCertificate
from thrust_nmpc.certificates.flight import FlightDesign, certify_spec
from thrust_nmpc.errors import ParameterError
from thrust_nmpc.io import load_scenario
from thrust_nmpc.nmpc import Controller, ControllerSettings, NMPCProblem, StateConstraints
from thrust_nmpc.nmpc.inner_loop_model import InnerLoopModel
from thrust_nmpc.nmpc.prediction import TranslationalModel
from thrust_nmpc.reports.certificate import audit, certificate_text, verdict
from thrust_nmpc.simulation import RunOptions, Scenario, run_closed_loop
from sources import parse

PKG = Path(__file__).resolve().parents[1] / "thrust_nmpc"
KINDS = {"Design", "FlightDesign", "ControllerSpec", "FlightSpec", "DESIGNS"}


@pytest.fixture(scope="module")
def flight():
    return load_scenario("experiment-u-nmpc")[0].design


def test_no_isinstance_dispatch_on_design_kinds():
    """``isinstance(x, FlightDesign)`` and the like, anywhere in the package (there were 13 such
    sites in 8 modules): every layer asks the protocol instead."""
    sites = []
    for path in PKG.rglob("*.py"):
        for node in ast.walk(parse(path)):
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "isinstance" and len(node.args) == 2:
                names = {n.id for n in ast.walk(node.args[1]) if isinstance(n, ast.Name)}
                if names & KINDS:
                    sites.append(f"{path.relative_to(PKG)}:{node.lineno}")
    assert not sites, sites


def test_both_kinds_answer_the_protocol(table_iii, flight):
    assert isinstance(table_iii, CertifiedDesign) and isinstance(table_iii.spec, DesignSpec)
    assert isinstance(flight, CertifiedDesign) and isinstance(flight.spec, DesignSpec)
    # the prediction model each names
    assert isinstance(NMPCProblem(table_iii).model, TranslationalModel)
    m = NMPCProblem(flight).model
    assert isinstance(m, InnerLoopModel) and m.nx == flight.P.shape[0]
    # campaigns' --solver auto, the inner loop, spec.certify()
    assert (table_iii.default_solver, flight.default_solver) == ("casadi_sqp", "casadi_ipopt")
    assert table_iii.inner_loop is None and flight.inner_loop is flight.spec.loop
    assert table_iii.spec.certify().delta == pytest.approx(table_iii.delta)
    assert flight.spec.certify().delta == pytest.approx(flight.delta)
    assert certify_spec(flight.spec).N_min == flight.N_min
    with pytest.raises(ParameterError, match="must be a design spec"):
        certify_spec("scenario1.toml")
    # state constraints: Remark 1 for the paper's NMPC-t, none for the inner-loop design
    with pytest.raises(ParameterError, match="X_f is not inside the state constraints X"):
        table_iii.check_state_constraints(StateConstraints.box([-0.01] * 6, [0.01] * 6))
    table_iii.check_state_constraints(StateConstraints.box([-10] * 6, [10] * 6))
    with pytest.raises(ParameterError, match="not supported with an inner-loop design"):
        NMPCProblem(flight, state_constraints=StateConstraints(np.eye(flight.P.shape[0])[:1], [1.0]))
    # audit, verdict and the certificate's text, through the reports' one door
    for d in (table_iii, flight):
        rep = audit(d, n_states=200, n_psi=3)
        ok, text = verdict(d, rep)
        assert ok and text.startswith("CERTIFIED") and rep.passed
        assert certificate_text(d, rep).startswith(f"Certificate: {d.spec.name}") and text in certificate_text(d, rep)
    # the u-NMPC horizon certificate a kind carries (the flight design's relaxed DP)
    assert not table_iii.carries_horizon_certificate and flight.carries_horizon_certificate
    c = flight.horizon_certificate(flight.spec.N)
    assert isinstance(c, SublevelCertificate) and c.level == pytest.approx(flight.sublevel) and c.alpha > 0
    assert flight.horizon_certificate(2).level is None
    with pytest.raises(NotImplementedError, match="bounds of thrust_nmpc.certificates.horizon"):
        table_iii.horizon_certificate(12)


# ---------------------------------------------------------------- a new kind: one spec, one design
@dataclass(frozen=True, eq=False)
class ShrunkSpec(DesignSpec):
    """A paper spec whose terminal set is shrunk by ``factor`` (a stricter NMPC-t constraint)."""
    base: object
    factor: float = 0.5

    scheme = property(lambda self: self.base.scheme)
    vehicle = property(lambda self: self.base.vehicle)
    N = property(lambda self: self.base.N)
    name = property(lambda self: f"{self.base.name}, X_f shrunk by {self.factor:g}")
    Q = property(lambda self: self.base.Q)
    R = property(lambda self: self.base.R)
    gains = property(lambda self: self.base.gains)

    def certify(self):
        return ShrunkDesign(self, self.base.certify())


@dataclass(frozen=True, eq=False)
class ShrunkDesign(CertifiedDesign):
    spec: ShrunkSpec
    inner: Design
    prediction_model = "thrust_nmpc.nmpc.prediction:TranslationalModel"
    default_solver = "casadi_fatrop"

    P = property(lambda self: self.inner.P)
    delta = property(lambda self: self.spec.factor * self.inner.delta)
    terminal_set = property(lambda self: self.inner.terminal_set.__class__(self.P, self.delta))
    horizon_certified = property(lambda self: self.inner.horizon_certified)

    def check_state_constraints(self, X):
        self.inner.check_state_constraints(X)

    def audit(self, **sizes):
        return self.inner.audit(**sizes)          # a subset of X_f: the same statements hold

    def verdict(self, audit=None, N=None):
        ok, text = self.inner.verdict(audit, N)
        return ok, f"{text}; on X_f shrunk by {self.spec.factor:g}"

    def certificate_text(self, audit=None):
        return f"Certificate: {self.spec.name}\n  δ = {self.delta:.6f}\n  verdict {self.verdict(audit)[1]}"


def test_a_new_design_kind_is_one_class(table_iii):
    """A kind the package does not know (one spec class, one design class) runs unchanged through
    the Controller (spec certified first), a Scenario and its closed loop, the reports; its
    terminal constraint is its own δ."""
    spec = ShrunkSpec(table_iii.spec, 0.5)
    ctrl = Controller(spec, ControllerSettings(solver="casadi_ipopt"))
    assert isinstance(ctrl.design, ShrunkDesign) and ctrl.problem.delta == pytest.approx(0.5 * table_iii.delta)
    x0 = np.array([0.0, 0.15, -0.1, 0.0, 0.0, 0.0])
    ctrl.make_step(x0)
    assert ctrl.last.success and ctrl.last.terminal_value <= 0.5 * table_iii.delta * (1 + 1e-7)
    r = run_closed_loop(Scenario("shrunk", ctrl.design, x0, steps=15, settings=ControllerSettings(solver="casadi_ipopt")),
                        options=RunOptions(steps=15))
    assert r.completed and np.abs(r.states[-1, :3]).max() < 0.05
    assert verdict(ctrl.design)[1].endswith("on X_f shrunk by 0.5")
    assert "X_f shrunk by 0.5" in certificate_text(ctrl.design)
    from thrust_nmpc.cli.campaign import _solver

    class Args:
        solver = "auto"
    assert _solver(Args(), ctrl.design) == "casadi_fatrop"


def test_a_certificate_is_computed_once_per_spec(flight, monkeypatch):
    """spec.certify() remembers its certificate by the spec's fingerprint: an equal spec (another
    object) reuses it and gets a design that carries *its* spec; a spec that differs in one field
    or in one array entry is certified anew."""
    from thrust_nmpc.certificates import flight as fl
    from thrust_nmpc.certificates.design_kind import fingerprint
    spec = flight.spec
    twin = spec.replace(name=spec.name)
    assert twin is not spec and fingerprint(twin) == fingerprint(spec)
    calls = []
    real = fl.certify_flight
    monkeypatch.setattr(fl, "certify_flight", lambda s, *a, **k: calls.append(s) or real(s, *a, **k))
    monkeypatch.setattr(fl, "_CERTIFIED", {})
    d1, d2 = spec.certify(), twin.certify()
    assert calls == [spec] and d1.spec is spec and d2.spec is twin
    assert d2.delta == d1.delta and d2.K is d1.K                  # the same certificate, not a recomputation
    assert d1.delta == pytest.approx(flight.delta, rel=1e-12)       # (BLAS may round the last bits otherwise)
    Q = spec.Q_state.copy()
    Q[0, 0] *= 1 + 1e-12
    nudged, other = spec.replace(Q_state=Q), spec.replace(kappa=spec.kappa + 0.1)
    assert fingerprint(nudged) != fingerprint(spec) != fingerprint(other)
    d3 = other.certify()
    assert calls == [spec, other] and d3.delta != d1.delta
    with pytest.raises(TypeError):
        fingerprint(object.__new__(type("Mutable", (), {"__hash__": None})))
