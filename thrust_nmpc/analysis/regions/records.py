"""What a region campaign records beside its rows: its JSON description (which enters the
campaign's fingerprint, so that a folder never mixes two campaigns) and the share of a table's
points where a boolean column holds."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ...nmpc.problem import NMPCProblem
from .geometry import SliceGrid


def area_fraction(table: pd.DataFrame, column: str) -> float:
    """Share of the grid points where ``column`` is True."""
    return float(table[column].astype(bool).mean()) if len(table) else float("nan")


def campaign_spec(design_or_problem, **extra) -> dict:
    """The JSON description of a campaign (enters its fingerprint)."""
    p = design_or_problem
    design = p.design if isinstance(p, NMPCProblem) else p
    out = {"design": design.spec.name, "scheme": design.spec.scheme, "P": np.round(design.P, 12).tolist(),
           "delta": design.delta, "Q": design.spec.Q.tolist(), "R": design.spec.R.tolist()}
    if isinstance(p, NMPCProblem):
        out.update(N=p.N, model=p.model.name, states=list(p.model.state_names))
    for k, v in extra.items():
        out[k] = (np.round(v, 12).tolist() if isinstance(v, np.ndarray) else
                  {"states": v.states, "ranges": v.ranges, "shape": v.shape, "psi": v.psi} if isinstance(v, SliceGrid)
                  else v)
    return out
