"""Chi-square tail probabilities and quantiles (the outlier tests and the coverage
checks need a few; scipy would be a large dependency for them)."""

from __future__ import annotations

import math
from functools import lru_cache


def _lower_regularised_gamma(a: float, x: float) -> float:
    """P(a, x) = gamma(a, x) / Gamma(a): a series below a + 1, a continued fraction above."""
    if x <= 0:
        return 0.0
    log_front = a * math.log(x) - x - math.lgamma(a)
    if x < a + 1:
        term = total = 1.0 / a
        n = a
        while abs(term) > 1e-16 * abs(total):
            n += 1
            term *= x / n
            total += term
        return min(1.0, total * math.exp(log_front))
    # Lentz's continued fraction for Q(a, x).
    tiny = 1e-300
    b = x + 1 - a
    c = 1 / tiny
    d = 1 / b
    h = d
    for i in range(1, 1000):
        an = -i * (i - a)
        b += 2
        d = an * d + b
        d = tiny if abs(d) < tiny else d
        c = b + an / c
        c = tiny if abs(c) < tiny else c
        d = 1 / d
        delta = d * c
        h *= delta
        if abs(delta - 1) < 1e-15:
            break
    return max(0.0, 1.0 - h * math.exp(log_front))


def chi2_cdf(x: float, dof: int) -> float:
    """P(chi-square(dof) <= x)."""
    return _lower_regularised_gamma(dof / 2.0, x / 2.0)


@lru_cache(maxsize=4096)
def chi2_quantile(p: float, dof: int) -> float:
    """The x with P(chi-square(dof) <= x) = p, by bisection (to 1e-12 relative)."""
    if not 0 < p < 1:
        raise ValueError(f"probability must be in (0, 1), got {p}")
    low, high = 0.0, max(1.0, float(dof))
    while chi2_cdf(high, dof) < p:
        high *= 2
    for _ in range(200):
        mid = 0.5 * (low + high)
        if chi2_cdf(mid, dof) < p:
            low = mid
        else:
            high = mid
        if high - low <= 1e-12 * high:
            break
    return 0.5 * (low + high)


def chi2_isf(alpha: float, dof: int) -> float:
    """The x with P(chi-square(dof) > x) = alpha."""
    return chi2_quantile(1.0 - alpha, dof)
