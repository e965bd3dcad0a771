"""An inner ellipsoid of X_N: {e_xᵀPe_x <= λ} (X_f's shape on the rays' subspace) fitted to the
radii of the rays (:func:`inner_ellipsoid_level`, an estimate from samples) and verified by
sampling it (:func:`ellipsoid_campaign`, half of the samples on its boundary).

A level is **verified** only when every one of its samples was verified feasible (a plan
re-simulated); a sample proved infeasible, or undecided, or an error row, withdraws it
(:func:`ellipsoid_check`, :func:`verified_level`).  :func:`shrunk_level` gives the level to
sample next when one is withdrawn (``thrust-nmpc campaign rays --ellipsoid-rounds``): what is
reported verified is a level whose own samples all passed, never the level of a failed round."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ...campaigns.engine import Campaign, Task
from ...checks import integer, number
from ...checks import seed as _seed
from ...nmpc.problem import NMPCProblem
from ..feasibility import terminal_values
from .feasible_set import feasibility_points
from .geometry import ray_subspace
from .records import campaign_spec


def inner_ellipsoid_level(rays: pd.DataFrame, problem: NMPCProblem) -> float:
    """The largest λ with {e_xᵀPe_x <= λ} (X_f's shape, in the rays' subspace) inside the star of
    the ray radii: δ · min_i (radius_i / Xf_radius_i)² (an estimate from samples;
    :func:`ellipsoid_campaign` verifies it)."""
    r = rays["radius"].to_numpy() / rays["Xf_radius"].to_numpy()
    return float(problem.delta * np.min(r ** 2))


def ellipsoid_samples(P, level: float, n: int, seed: int = 0, rest=None, E=None) -> np.ndarray:
    """``n`` states in {cᵀPc <= level}, x = rest + E c (E = I by default): half on its boundary,
    half uniform inside."""
    from ...certificates.ellipsoid import Ellipsoid
    Ell = Ellipsoid(np.asarray(P, float), level)
    rng = np.random.default_rng(seed)
    C = np.concatenate([Ell.sample_boundary(n - n // 2, rng), Ell.sample_interior(n // 2, rng)])
    X = C if E is None else C @ np.asarray(E, float).T
    return X + (0 if rest is None else np.asarray(rest, float))


def ellipsoid_campaign(problem: NMPCProblem, level: float, samples: int = 1000, seed: int = 0, psi: float = 0.0,
                       batch: int = 50, name: str = "ellipsoid", states=None) -> Campaign:
    """Verify {e_xᵀPe_x <= level} ⊆ X_N on the subspace of ``states`` (default all; other states
    at x_e) by sampling (:func:`ellipsoid_samples`), ``batch`` states per task."""
    level = number("level", level, low=0.0, low_open=True)
    samples = integer("samples", samples, low=1)
    seed = _seed("seed", seed)
    batch = integer("batch", batch, low=1)
    states = tuple(problem.model.state_names if states is None else states)
    E, P_S = ray_subspace(problem, states, psi)
    X = ellipsoid_samples(P_S, level, samples, seed, problem.model.x_e, E)
    tasks = [Task(f"batch{k:05d}", feasibility_points, (problem, psi, X[k:k + batch]), {"start": k})
             for k in range(0, len(X), batch)]
    return Campaign(name, tasks, campaign_spec(problem, level=level, samples=samples, seed=seed, psi=psi, states=list(states)))


@dataclass(frozen=True)
class EllipsoidCheck:
    """What the samples of {e_xᵀPe_x <= ``level``} (one :func:`ellipsoid_campaign`) showed:
    ``samples`` states, of which ``feasible`` were verified feasible (a plan re-simulated),
    ``infeasible`` proved outside X_N, ``unknown`` undecided, ``errors`` error rows (tasks that
    raised); ``smallest_failed`` the smallest e_xᵀPe_x of a sample that was not verified (None when
    every sample was)."""

    level: float
    samples: int
    feasible: int
    infeasible: int
    unknown: int
    errors: int
    smallest_failed: float | None

    @property
    def verified(self) -> bool:
        """Every sample of the level verified feasible (and there were samples)."""
        return self.samples > 0 and self.feasible == self.samples

    def to_dict(self) -> dict:
        return {"level": self.level, "samples": self.samples, "feasible": self.feasible,
                "infeasible": self.infeasible, "unknown": self.unknown, "errors": self.errors,
                "smallest_failed_level": self.smallest_failed, "verified": self.verified}


def ellipsoid_check(samples: pd.DataFrame, problem: NMPCProblem, level: float) -> EllipsoidCheck:
    """The outcome of an ellipsoid campaign's table (:class:`EllipsoidCheck`).  A row without a
    verdict (an error row: its task raised) counts as not verified."""
    level = number("level", level, low=0.0, low_open=True)
    n = len(samples)
    verdict = samples["verdict"] if "verdict" in samples else pd.Series([None] * n, index=samples.index)
    err = (samples["error"] != "") if "error" in samples else pd.Series(False, index=samples.index)
    feasible = samples["feasible"].fillna(False).astype(bool) if "feasible" in samples else pd.Series(False, index=samples.index)
    ok = feasible & ~err
    smallest = None
    if (~ok).any():
        names = list(problem.model.state_names)
        bad = samples[~ok]
        have = bad[names].notna().all(axis=1) if set(names) <= set(bad.columns) else pd.Series(False, index=bad.index)
        values = [terminal_values(problem, x, p) for x, p in
                  zip(bad.loc[have, names].to_numpy(float), bad.loc[have, "psi"].to_numpy(float))]
        smallest = float(min(values)) if values else 0.0
    return EllipsoidCheck(level=level, samples=n, feasible=int(ok.sum()),
                          infeasible=int(((verdict == "infeasible") & ~err).sum()),
                          unknown=int(((verdict == "unknown") & ~err).sum()), errors=int(err.sum()),
                          smallest_failed=smallest)


def verified_level(samples: pd.DataFrame, problem: NMPCProblem, level: float) -> float | None:
    """``level`` when every one of its samples was verified feasible, else None: a level with a
    sample proved infeasible (or undecided) is not verified, whatever its other samples say."""
    check = ellipsoid_check(samples, problem, level)
    return check.level if check.verified else None


#: the factor applied to the smallest failed sample's level to get the next level to sample
SHRINK = 0.8


def shrunk_level(check: EllipsoidCheck, shrink: float = SHRINK) -> float:
    """The level to sample after a withdrawn one: ``shrink`` × the smallest level at which a
    sample failed (strictly inside every failed sample: the next ellipsoid's boundary passes
    below them), or ``shrink`` × ``level`` when the failures are not located (error rows)."""
    shrink = number("shrink", shrink, low=0.0, high=1.0, low_open=True, high_open=True)
    base = check.smallest_failed if check.smallest_failed else check.level
    return float(shrink * min(base, check.level))
