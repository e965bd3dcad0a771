"""The one Markdown table writer of the reports."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd


def cell(v, floatfmt: str = "{:.4g}") -> str:
    """A value as a table cell: NaN and None empty, floats with ``floatfmt``, the rest as text."""
    if v is None or (isinstance(v, (float, np.floating)) and math.isnan(v)):
        return ""
    if isinstance(v, (float, np.floating)):
        return floatfmt.format(v)
    return str(v)


def markdown(df: pd.DataFrame, floatfmt: str = "{:.4g}", formats: dict[str, str] | None = None) -> str:
    """``df`` as a Markdown table; ``formats`` gives per-column float formats."""
    formats = formats or {}
    cols = list(df.columns)
    out = ["| " + " | ".join(map(str, cols)) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        out.append("| " + " | ".join(cell(r[c], formats.get(c, floatfmt)) for c in cols) + " |")
    return "\n".join(out) + "\n"
