"""Percentile summaries, one definition."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def percentiles(values: Sequence[float] | np.ndarray, qs: Sequence[float] = (50, 99)) -> dict[str, float | None]:
    """{'median' | 'pNN': value} for each q (None for an empty input); 'max' when 100 is asked."""
    v = np.asarray(values, dtype=float)
    out: dict[str, float | None] = {}
    for q in qs:
        key = "median" if q == 50 else ("max" if q == 100 else f"p{q:g}")
        out[key] = float(np.percentile(v, q)) if v.size else None
    return out
