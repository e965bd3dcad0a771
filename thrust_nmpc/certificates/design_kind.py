"""The design-kind protocol: what every layer above asks of a design, so that none of them
dispatches on the design's class.

A *design kind* is a pair of classes: a spec (:class:`DesignSpec`: what the designer chooses) and
the certified design it gives (:class:`CertifiedDesign`: the spec and its certificate).  The
built-in kinds are the paper's (:class:`~.design.ControllerSpec` -> :class:`~.design.Design`,
Propositions 1-4) and the inner-loop-aware one (:class:`~.flight.FlightSpec` ->
:class:`~.flight.FlightDesign`).  The NMPC layer, the closed loops, the reports, the campaigns and
the analyses use only the members below; a new kind is one spec class and one design class that
implement them (and, if it certifies a new prediction model, that model's class in
:mod:`thrust_nmpc.nmpc`).

:class:`DesignSpec` — ``scheme`` ("nmpc-t" or "u-nmpc"), ``vehicle``, ``N``, ``name``,
``replace(**changes)``, :meth:`DesignSpec.certify`, and ``paper_bounds`` (whether the paper's horizon
bounds of :mod:`.horizon` and :mod:`.optimize` apply to it).

:class:`CertifiedDesign` —

* data: ``spec``; ``P`` and ``delta`` (the terminal cost F = eᵀPe (9) and X_f = {eᵀPe <= δ} (33)
  in the prediction model's deviation coordinates), ``terminal_set``, ``horizon_certified``,
  ``to_dict()``;
* :attr:`~CertifiedDesign.prediction_model` — the ``"module:Class"`` of the prediction model the
  design is certified for; :mod:`thrust_nmpc.nmpc.problem` builds it by ``Class.from_design(design)``
  (the name is data here: the certificates layer imports nothing of the NMPC layer);
* :attr:`~CertifiedDesign.inner_loop` — the inner attitude/thrust loop the prediction model
  includes (an :class:`~thrust_nmpc.model.inner_loop.InnerLoop`), None when the model takes the
  attitude to follow its set-point instantly (the paper's);
* :attr:`~CertifiedDesign.default_solver` — the solver campaigns run the design with when the user
  says ``--solver auto``: the fastest converged persistent path for the kind;
* :meth:`~CertifiedDesign.check_state_constraints` — refuse state constraints X (21) the
  certificate cannot honour (Remark 1's X_f ⊆ X for the paper's NMPC-t; none at all for a kind
  whose X_f moves with an estimated bias);
* :meth:`~CertifiedDesign.audit`, :meth:`~CertifiedDesign.verdict`,
  :meth:`~CertifiedDesign.certificate_text` — the numerical audit, the certified-or-not verdict and
  the text of ``thrust-nmpc certify``;
* :attr:`~CertifiedDesign.carries_horizon_certificate` and
  :meth:`~CertifiedDesign.horizon_certificate` — a kind whose certificate includes its own u-NMPC
  horizon certificate (relaxed dynamic programming on its own γ_k) gives it at any N; the paper's
  designs do not: the bounds of :mod:`.horizon` and :mod:`.optimize` (growth, optimized, paper)
  are computed from their spec.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

__all__ = ["DesignSpec", "CertifiedDesign", "SublevelCertificate", "fingerprint"]


def fingerprint(value) -> tuple:
    """A hashable value that is equal for two specs exactly when their fields are (arrays by
    dtype, shape and bytes; dataclasses field by field, with their class): the key under which a
    certificate, a pure function of its spec, is remembered."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return (type(value).__qualname__,) + tuple(
            (f.name, fingerprint(getattr(value, f.name))) for f in dataclasses.fields(value))
    if isinstance(value, np.ndarray):
        return ("ndarray", value.dtype.str, value.shape, value.tobytes())
    if isinstance(value, (list, tuple)):
        return (type(value).__name__,) + tuple(fingerprint(v) for v in value)
    if isinstance(value, dict):
        return ("dict",) + tuple(sorted((k, fingerprint(v)) for k, v in value.items()))
    if isinstance(value, np.generic):
        return (value.dtype.str, value.item())
    hash(value)                                   # anything else must be an immutable scalar
    return (type(value).__name__, value)


@dataclass(frozen=True)
class SublevelCertificate:
    """A u-NMPC horizon certificate at horizon ``N``: V_N decreases on {V_N <= level} (``level``
    None when N is not certified), ``alpha`` α_N of relaxed dynamic programming, the smallest
    certified horizon ``N_min`` (None above the search range), and where it comes from."""

    N: int
    level: float | None
    alpha: float
    N_min: int | None
    source: str


class DesignSpec(ABC):
    """What the designer chooses for one design kind (module doc)."""

    #: the paper's horizon bounds (:mod:`.horizon`, :mod:`.optimize`: growth, Lyapunov, (43)-(49),
    #: all built on u_loc (22) of model (1)) apply to this spec; a kind with a prediction model of
    #: its own certifies its horizon itself (:attr:`CertifiedDesign.carries_horizon_certificate`)
    paper_bounds: ClassVar[bool] = False

    @abstractmethod
    def certify(self) -> "CertifiedDesign":
        """The certified design of this spec (no pass/fail: :meth:`CertifiedDesign.verdict` says)."""


class CertifiedDesign(ABC):
    """A spec and its certificate, for one design kind (module doc)."""

    #: "module:Class" of the prediction model (a :class:`thrust_nmpc.nmpc.prediction.PredictionModel`
    #: with a ``from_design`` constructor) the certificate is about
    prediction_model: ClassVar[str]
    #: the solver of ``--solver auto`` in campaigns (the fastest converged persistent path)
    default_solver: ClassVar[str]
    #: the design carries its own u-NMPC horizon certificate (:meth:`horizon_certificate`)
    carries_horizon_certificate: ClassVar[bool] = False

    @property
    def inner_loop(self):
        """The inner loop the prediction model includes, or None (module doc)."""
        return None

    @abstractmethod
    def check_state_constraints(self, X) -> None:
        """Raise :class:`~thrust_nmpc.errors.ParameterError` when the certificate cannot honour the
        state constraints ``X`` (an object with ``H``, ``h``: X = {x : Hx <= h} (21)) on the
        prediction model's state."""

    @abstractmethod
    def audit(self, **sizes):
        """The numerical audit of the certificate (an
        :class:`~thrust_nmpc.certificates.audit.AuditReport`); ``sizes``: its sampling sizes."""

    @abstractmethod
    def verdict(self, audit=None, N: int | None = None) -> tuple[bool, str]:
        """(certified, text) at horizon ``N`` (default the spec's); a failed ``audit`` withdraws it."""

    @abstractmethod
    def certificate_text(self, audit=None) -> str:
        """The human-readable certificate (``thrust-nmpc certify``), with the audit when given."""

    def horizon_certificate(self, N: int) -> SublevelCertificate:
        """The design's own u-NMPC horizon certificate at ``N`` (only when
        :attr:`carries_horizon_certificate`)."""
        raise NotImplementedError(f"{type(self).__name__} carries no horizon certificate of its own: the bounds "
                                  "of thrust_nmpc.certificates.horizon apply to its spec")
