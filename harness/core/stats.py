"""Summaries of many values, one definition each: percentiles, and the Wilson score interval of a
proportion (a crash rate over many flights)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from statistics import NormalDist

import numpy as np

Z975 = NormalDist().inv_cdf(0.975)  # the standard normal's 97.5 % quantile: 1.959963984540054


def percentiles(values: Sequence[float] | np.ndarray, qs: Sequence[float] = (50, 99)) -> dict[str, float | None]:
    """{'median' | 'pNN': value} for each q (None for an empty input); 'max' when 100 is asked."""
    v = np.asarray(values, dtype=float)
    out: dict[str, float | None] = {}
    for q in qs:
        key = "median" if q == 50 else ("max" if q == 100 else f"p{q:g}")
        out[key] = float(np.percentile(v, q)) if v.size else None
    return out


def wilson_interval(k: int, n: int, z: float = Z975) -> tuple[float, float]:
    """The Wilson score interval of the proportion k / n (two-sided; z = Z975: 95 %), in closed form:
    (k + z^2/2 -+ z sqrt(k (n - k) / n + z^2/4)) / (n + z^2). Its lower end is exactly 0 for k = 0 and
    its upper end exactly 1 for k = n (0 of 1000: 0 to 0.38 %); (nan, nan) for n = 0."""
    if n < 0 or not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n (got k={k}, n={n})")
    if n == 0:
        return math.nan, math.nan
    z2 = z * z
    centre = (k + z2 / 2) / (n + z2)
    half = z * math.sqrt(k * (n - k) / n + z2 / 4) / (n + z2)
    # k = n: centre + half is 1 only up to rounding (0.9999999999999999 for a quarter of the n); k = 0 is exact
    return (0.0 if k == 0 else centre - half), (1.0 if k == n else centre + half)
