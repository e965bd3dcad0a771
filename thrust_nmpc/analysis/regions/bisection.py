"""Bisection of a region's radius along a ray (every kind of region: X_N, the empirical region of
closed loops, a certified sublevel set), assuming the region is star-shaped from the ray's origin."""

from __future__ import annotations


def bisect_radius(member, r_max: float, tol: float, rel_tol: float = 0.02) -> tuple[float, float, int]:
    """The largest r in [0, r_max] with ``member(r)`` (assuming the region is star-shaped from the
    origin of the ray), bisected until hi − lo <= min(tol, rel_tol·hi) (the relative tolerance
    resolves regions much smaller than ``tol``): (lo, hi, calls); hi = nan when r_max is inside."""
    calls = 1
    if member(r_max):
        return r_max, float("nan"), calls
    lo, hi = 0.0, r_max
    while hi - lo > min(tol, rel_tol * hi) and hi > 1e-12:
        mid = 0.5 * (lo + hi)
        calls += 1
        if member(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi, calls
