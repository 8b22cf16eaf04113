"""Chi-square tail probabilities and quantiles (the outlier tests and the coverage
checks need a few; scipy would be a large dependency for them)."""

from __future__ import annotations

import math
from functools import lru_cache


def _series(a: float, x: float) -> float:
    """P(a, x) by its power series (converges fast for x < a + 1)."""
    term = total = 1.0 / a
    n = a
    while abs(term) > 1e-17 * abs(total):
        n += 1
        term *= x / n
        total += term
    return min(1.0, total * math.exp(a * math.log(x) - x - math.lgamma(a)))


def _continued_fraction(a: float, x: float) -> float:
    """Q(a, x) by Lentz's continued fraction (converges fast for x > a + 1)."""
    tiny = 1e-300
    b = x + 1 - a
    c, d = 1 / tiny, 1 / b
    h = d
    for i in range(1, 1000):
        an = -i * (i - a)
        b += 2
        d = an * d + b
        d = tiny if abs(d) < tiny else d
        c = b + an / c
        c = tiny if abs(c) < tiny else c
        d = 1 / d
        h *= d * c
        if abs(d * c - 1) < 1e-16:
            break
    return h * math.exp(a * math.log(x) - x - math.lgamma(a))


def chi2_cdf(x: float, dof: int) -> float:
    """P(chi-square(dof) <= x)."""
    a, h = dof / 2.0, x / 2.0
    if h <= 0:
        return 0.0
    return _series(a, h) if h < a + 1 else 1.0 - _continued_fraction(a, h)


def chi2_sf(x: float, dof: int) -> float:
    """P(chi-square(dof) > x), accurate also far below 1e-16."""
    a, h = dof / 2.0, x / 2.0
    if h <= 0:
        return 1.0
    return 1.0 - _series(a, h) if h < a + 1 else _continued_fraction(a, h)


def _invert(function, target: float, dof: int, increasing: bool) -> float:
    low, high = 0.0, max(1.0, float(dof))
    while (function(high, dof) < target) == increasing:
        high *= 2
    for _ in range(200):
        mid = 0.5 * (low + high)
        if (function(mid, dof) < target) == increasing:
            low = mid
        else:
            high = mid
        if high - low <= 1e-13 * high:
            break
    return 0.5 * (low + high)


@lru_cache(maxsize=4096)
def chi2_quantile(p: float, dof: int) -> float:
    """The x with P(chi-square(dof) <= x) = p."""
    if not 0 < p < 1:
        raise ValueError(f"probability must be in (0, 1), got {p}")
    return _invert(chi2_cdf, p, dof, increasing=True)


@lru_cache(maxsize=4096)
def chi2_isf(alpha: float, dof: int) -> float:
    """The x with P(chi-square(dof) > x) = alpha (by the upper tail: small alphas too)."""
    if not 0 < alpha < 1:
        raise ValueError(f"tail probability must be in (0, 1), got {alpha}")
    return _invert(chi2_sf, alpha, dof, increasing=False)
