"""Interval estimates over seeds: a mean with its t interval, a rate with Wilson's.

Ten seeds decide nothing about a 4 % event: every rate and mean reported over seeds
carries its 95 % interval and its number of seeds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

Z95 = 1.959963984540054  # two-sided 95 % normal quantile


@dataclass(frozen=True)
class Estimate:
    n: int
    value: float  # the mean or the rate
    low: float
    high: float
    std: float | None = None  # sample standard deviation (means only)


def mean_ci(values: Sequence[float], confidence: float = 0.95) -> Estimate:
    """Mean with the Student-t interval; for n = 1 the interval is unbounded."""
    from scipy.stats import t as student_t

    n = len(values)
    if n == 0:
        raise ValueError("mean_ci: no values")
    mean = math.fsum(values) / n
    if n == 1:
        return Estimate(1, mean, -math.inf, math.inf, None)
    std = math.sqrt(math.fsum((v - mean) ** 2 for v in values) / (n - 1))
    half = float(student_t.ppf(0.5 + confidence / 2, n - 1)) * std / math.sqrt(n)
    return Estimate(n, mean, mean - half, mean + half, std)


def wilson(k: int, n: int, z: float = Z95) -> Estimate:
    """Rate k/n with the Wilson score interval (sensible at k = 0 and k = n)."""
    if n <= 0 or not 0 <= k <= n:
        raise ValueError(f"wilson: need 0 <= k <= n and n > 0, got k={k}, n={n}")
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return Estimate(n, p, max(0.0, centre - half), min(1.0, centre + half))


__all__ = ["Estimate", "mean_ci", "wilson", "Z95"]
