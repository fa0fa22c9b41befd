"""White-noise level of an aiding sensor (speed log, pressure depth) from its own record.

A slowly varying quantity sampled at a regular interval: the second difference of the record,
d_i = x_{i+1} - 2 x_i + x_{i-1}, cancels the signal to first order (a constant rate leaves
nothing, an acceleration a leaves a dt^2) and leaves white noise of std sigma with variance
6 sigma^2. The signal's own second differences (a glider's inflections, a vehicle's start) are
few and large: the median absolute deviation ignores them, sigma = 1.4826 MAD(d) / sqrt(6).
Only triples of samples two regular intervals apart count (a gap or a doubled stamp would make
the difference a different thing).

The estimate holds only for a record that is a smooth signal plus white noise. The second
differences of white noise are correlated -2/3 with their neighbours (d_i and d_{i+1} share
x_i and x_{i+1}, with weights -2, 1 and 1, -2: covariance -4 sigma^2 over the variance 6 sigma^2);
a filtered or modelled record (a Seaglider's flight-model speed: +0.007 on SG167 dive 93; its
20 s depth: -0.24) is not white noise on a signal, and its second differences measure something
else (0.48 mm/s for the flight-model speed). Such a record gets no estimate.
"""

from __future__ import annotations

import numpy as np

MIN_TRIPLES = 20      # fewer regular triples: no estimate
REGULAR = 0.1         # an interval within 10% of the median is regular
WHITE_CORRELATION = -2.0 / 3.0
WHITE_TOLERANCE = 0.25   # |lag-1 correlation of the second differences + 2/3| beyond this: not white
                         # (sampling std ~0.03 at 330 triples; the simulated trolley's speed, whose
                         # corners add second differences of their own, -0.51 to -0.64 over seeds; the
                         # glider -0.672, -0.659; SG167 flight-model speed +0.007, 20 s depth -0.24)


def _second_differences(t_ns: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The second differences of the regular triples of finite samples, and whether each is
    followed by the next triple's (consecutive, for the lag-1 correlation); None if too few."""
    t = np.asarray(t_ns, dtype=np.int64)
    x = np.asarray(x, dtype=float)
    ok = np.isfinite(x)
    t, x = t[ok], x[ok]
    if len(t) < MIN_TRIPLES + 2:
        return None
    dt = np.diff(t).astype(float)
    med = float(np.median(dt))
    if med <= 0:
        return None
    reg = np.abs(dt - med) <= REGULAR * med
    both = reg[:-1] & reg[1:]
    d2 = x[2:] - 2 * x[1:-1] + x[:-2]
    if int(both.sum()) < MIN_TRIPLES:
        return None
    return d2, both


def second_difference_correlation(t_ns: np.ndarray, x: np.ndarray) -> float | None:
    """The lag-1 correlation of the record's second differences (consecutive regular triples,
    those within 5 robust sigma of the median): -2/3 for white noise on a smooth signal; None when
    it cannot be told."""
    sd = _second_differences(t_ns, x)
    if sd is None:
        return None
    d2, both = sd
    mad = float(np.median(np.abs(d2[both] - np.median(d2[both]))))
    if mad <= 0:
        return None
    inlier = both & (np.abs(d2 - np.median(d2[both])) < 5 * 1.4826 * mad)
    pair = inlier[:-1] & inlier[1:]
    if int(pair.sum()) < MIN_TRIPLES:
        return None
    a, b = d2[:-1][pair], d2[1:][pair]
    if np.std(a) == 0 or np.std(b) == 0:
        return None
    return float(np.corrcoef(a, b)[0, 1])


def white_std(t_ns: np.ndarray, x: np.ndarray) -> float | None:
    """The white-noise std of the record x (k,) [its unit] at stamps t_ns (k,) [ns], or None when
    it cannot be told: fewer than ``MIN_TRIPLES`` regular triples of finite samples, a record
    whose second differences are mostly exactly zero (a quantized, constant reading), or one that
    is not white noise on a smooth signal (``second_difference_correlation`` farther than
    ``WHITE_TOLERANCE`` from -2/3)."""
    sd = _second_differences(t_ns, x)
    if sd is None:
        return None
    d2 = sd[0][sd[1]]
    mad = float(np.median(np.abs(d2 - np.median(d2))))
    if mad <= 0:
        return None
    rho = second_difference_correlation(t_ns, x)
    if rho is None or abs(rho - WHITE_CORRELATION) > WHITE_TOLERANCE:
        return None
    return 1.4826 * mad / np.sqrt(6.0)

