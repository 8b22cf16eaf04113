"""Chi-square and F tail probabilities and quantiles (the outlier tests, the coverage
checks and the test of the robot's error need a few; scipy would be a large dependency
for them)."""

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


def _beta_fraction(a: float, b: float, x: float) -> float:
    """The continued fraction of the incomplete beta function (Lentz)."""
    tiny = 1e-300
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1)
    d = 1 / (tiny if abs(d) < tiny else d)
    h = d
    for m in range(1, 1000):
        for numerator in (m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m)),
                          -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1))):
            d = 1 + numerator * d
            d = 1 / (tiny if abs(d) < tiny else d)
            c = 1 + numerator / c
            c = tiny if abs(c) < tiny else c
            h *= d * c
        if abs(d * c - 1) < 1e-16:
            break
    return h


def beta_regularized(a: float, b: float, x: float) -> float:
    """I_x(a, b), the regularized incomplete beta function."""
    if x <= 0:
        return 0.0
    if x >= 1:
        return 1.0
    front = math.exp(math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b)
                     + a * math.log(x) + b * math.log1p(-x))
    if x < (a + 1) / (a + b + 2):
        return front * _beta_fraction(a, b, x) / a
    return 1.0 - front * _beta_fraction(b, a, 1 - x) / b


def f_sf(x: float, dof1: int, dof2: int) -> float:
    """P(F(dof1, dof2) > x)."""
    if x <= 0:
        return 1.0
    return beta_regularized(dof2 / 2.0, dof1 / 2.0, dof2 / (dof2 + dof1 * x))
