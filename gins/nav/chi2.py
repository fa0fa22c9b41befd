"""The chi-square distribution's quantile and upper tail, for the innovation gates and the NIS
band, without scipy (whose import is a quarter of a second of every ``gins process``).

The regularized incomplete gamma functions by their series (below ``a + 1``) and continued
fraction (above), each where it converges fast and keeps its relative accuracy (Press et al.,
*Numerical Recipes*, 3rd ed., section 6.2); the quantile by Newton's method on the log of the
smaller tail, from the Wilson-Hilferty guess. Within 3e-13 of ``scipy.stats.chi2`` for 1 to
50,000 degrees of freedom (2e-14 up to 12), what ``tests/nav/test_chi2.py`` checks.
"""

from __future__ import annotations

import math
from functools import lru_cache
from statistics import NormalDist

_TINY = 1e-300
_EPS = 1e-16


def gamma_tails(a: float, y: float) -> tuple[float, float]:
    """(P, Q): the regularized lower and upper incomplete gamma functions at (a > 0, y >= 0),
    P + Q = 1; the one computed directly (P by the series below y = a + 1, Q by the continued
    fraction above) keeps its relative accuracy however small."""
    if y <= 0.0:
        return 0.0, 1.0
    front = math.exp(a * math.log(y) - y - math.lgamma(a))
    if y < a + 1.0:
        term = total = 1.0 / a
        n = a
        while abs(term) > abs(total) * _EPS:
            n += 1.0
            term *= y / n
            total += term
        p = total * front
        return p, 1.0 - p
    # modified Lentz
    b = y + 1.0 - a
    c, d = 1.0 / _TINY, 1.0 / b
    h = d
    for i in range(1, 100_000):
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = d if abs(d) > _TINY else _TINY
        c = b + an / c
        c = c if abs(c) > _TINY else _TINY
        d = 1.0 / d
        h *= d * c
        if abs(d * c - 1.0) < _EPS:
            break
    q = front * h
    return 1.0 - q, q


def chi2_sf(x: float, dof: float) -> float:
    """The probability that a chi-square variable of ``dof`` degrees of freedom exceeds ``x``."""
    return gamma_tails(dof / 2.0, max(float(x), 0.0) / 2.0)[1]


@lru_cache(maxsize=256)
def _quantile(p: float, dof: float) -> float:
    a = dof / 2.0
    upper = p > 0.5
    target = math.log1p(-p) if upper else math.log(p)
    c = 2.0 / (9.0 * dof)
    y = max(dof * (1.0 - c + NormalDist().inv_cdf(p) * math.sqrt(c)) ** 3, 1e-3 * dof) / 2.0
    for _ in range(200):
        lo, hi = gamma_tails(a, y)
        tail = hi if upper else lo
        dens = math.exp((a - 1.0) * math.log(y) - y - math.lgamma(a))
        # Newton on log(tail): d log Q / dy = -dens / Q, d log P / dy = dens / P
        step = (math.log(tail) - target) * tail / dens
        y_new = y + step if upper else y - step
        y_new = y_new if y_new > 0.0 else y / 2.0
        done = abs(y_new - y) <= 1e-15 * y
        y = y_new
        if done:
            break
    return 2.0 * y


def chi2_ppf(p, dof):
    """The chi-square quantile of probability ``p`` at ``dof`` degrees of freedom (a number: a
    float; an array: an array of them, element by element). As scipy's: 0 at p = 0, infinity at
    p = 1 (a gate that rejects nothing), NaN outside [0, 1]."""
    import numpy as np

    p = float(p)
    d = np.asarray(dof, dtype=float)

    def one(k: float) -> float:
        if p == 0.0:
            return 0.0
        if p == 1.0:
            return math.inf
        return _quantile(p, k) if 0.0 < p < 1.0 else math.nan

    if d.ndim == 0:
        return one(float(d))
    return np.array([one(float(k)) for k in d.ravel()]).reshape(d.shape)
