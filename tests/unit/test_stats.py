"""harness.core.stats: the Wilson score interval against published values, and percentiles."""

from __future__ import annotations

import math

import pytest

from harness.core.stats import Z975, percentiles, wilson_interval

# (k, n): (low, high, half a unit of the last digit given).
# Newcombe, "Two-sided confidence intervals for the single proportion: comparison of seven methods",
# Statistics in Medicine 17 (1998), Table I, method 3 (Wilson score, no continuity correction):
NEWCOMBE = {(81, 263): (0.2553, 0.3662, 5e-5), (15, 148): (0.0624, 0.1605, 5e-5), (0, 20): (0.0, 0.1611, 5e-5),
            (1, 29): (0.0061, 0.1718, 5e-5)}  # fmt: skip
# The closed form by hand at z = 1.96 (k = 0: [0, z^2 / (n + z^2)]; k = n / 2: 1/2 -+ z sqrt(n + z^2) / 2 / (n + z^2);
# k = n: [n / (n + z^2), 1]):
BY_HAND = {(0, 10): (0.0, 0.2775, 5e-5), (5, 10): (0.2366, 0.7634, 5e-5), (1000, 1000): (0.99617, 1.0, 5e-6),
           (0, 1000): (0.0, 0.0038268, 5e-8)}  # fmt: skip


@pytest.mark.parametrize(("k", "n"), [*NEWCOMBE, *BY_HAND])
def test_wilson_matches_the_reference_table(k: int, n: int) -> None:
    low, high, tol = {**NEWCOMBE, **BY_HAND}[(k, n)]
    assert wilson_interval(k, n) == pytest.approx((low, high), abs=tol)


def test_wilson_is_exact_at_the_ends_and_matches_scipy() -> None:
    for n in range(1, 2001):  # exactly, never 0.9999999999999999 or 1.0000000000000002 (n = 9, 10, 11, ...)
        assert wilson_interval(0, n)[0] == 0.0 and wilson_interval(n, n)[1] == 1.0, n
    assert abs(Z975 - 1.959963984540054) < 1e-15
    stats = pytest.importorskip("scipy.stats")
    for k, n in [(0, 1), (1, 1), (3, 7), (0, 1000), (7, 1000), (999, 1000), (12345, 100000)]:
        ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        low, high = wilson_interval(k, n)
        assert abs(low - ci.low) < 1e-12 and abs(high - ci.high) < 1e-12, (k, n)


def test_wilson_refuses_what_is_not_a_proportion() -> None:
    assert all(math.isnan(x) for x in wilson_interval(0, 0))
    for k, n in [(-1, 10), (11, 10), (0, -1)]:
        with pytest.raises(ValueError):
            wilson_interval(k, n)


def test_percentiles_interpolate_between_order_statistics() -> None:
    values = [0.001 * i for i in range(21, 0, -1)]  # 0.021 .. 0.001, unsorted
    q = percentiles(values, (5, 50, 95, 100))
    assert q == pytest.approx({"p5": 0.002, "median": 0.011, "p95": 0.020, "max": 0.021})
    assert percentiles([], (5,)) == {"p5": None}
