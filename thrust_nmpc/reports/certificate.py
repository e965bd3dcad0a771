"""Human-readable text of a certificate (used by ``thrust-nmpc certify``), its verdict, and its
audit memoised per design.  Every design kind says these itself (:mod:`thrust_nmpc.certificates.
design_kind`: ``certificate_text``, ``verdict``, ``audit``); this module is the reports' one door
to them."""

from __future__ import annotations

import weakref

from ..certificates.design_kind import CertifiedDesign

__all__ = ["certificate_text", "verdict", "audit"]


def certificate_text(d: CertifiedDesign, audit=None) -> str:
    """The certificate of any design kind, with the audit's worst margins when given."""
    return d.certificate_text(audit)


def verdict(d: CertifiedDesign, audit=None, N: int | None = None) -> tuple[bool, str]:
    """(certified, text) of a design at horizon ``N`` (default the spec's); a failed audit (when
    given) withdraws it (the design kind's rule: Theorems 1-2 for the paper's designs,
    :func:`~thrust_nmpc.certificates.flight.flight_verdict` for the inner-loop-aware ones)."""
    return d.verdict(audit, N)


_AUDITS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def audit(d: CertifiedDesign, **kwargs):
    """The numerical audit that fits the design (its kind's); ``kwargs`` are its sampling sizes.
    The audits are seeded, hence deterministic: a design (frozen) audited twice with the same sizes
    (a run's verdict, then its Table V row) is audited once."""
    memo = _AUDITS.setdefault(d, {})
    key = tuple(sorted(kwargs.items()))
    if key not in memo:
        memo[key] = d.audit(**kwargs)
    return memo[key]
