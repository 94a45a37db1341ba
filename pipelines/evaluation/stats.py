"""Small-sample statistics for success rates: Wilson score intervals and the exact McNemar test."""

from __future__ import annotations

import math
from statistics import NormalDist


def _count(name: str, value) -> int:
    """value as a non-negative int, else a ValueError naming it."""
    if isinstance(value, bool) or int(value) != value or value < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    return int(value)


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval (fractions in [0, 1]) of successes out of n; (nan, nan) when n == 0."""
    k, n = _count("successes", successes), _count("n", n)
    if k > n:
        raise ValueError(f"successes ({k}) exceed trials ({n})")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    if n == 0:
        return math.nan, math.nan
    z = NormalDist().inv_cdf(0.5 + confidence / 2)
    p, z2 = k / n, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    lo = 0.0 if k == 0 else max(0.0, centre - half)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return lo, hi


def mcnemar_exact(ref_only: int, other_only: int) -> float:
    """Exact two-sided McNemar p-value, min(1, 2 P[X <= min(b, c)]), X ~ Bin(b + c, 1/2)."""
    b, c = _count("ref_only", ref_only), _count("other_only", other_only)
    n = b + c
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, k) for k in range(min(b, c) + 1))
    return min(1.0, 2 * tail / 2**n)
