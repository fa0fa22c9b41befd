"""White-noise level of an aiding sensor (speed log, pressure depth) from its own record.

A slowly varying quantity sampled at a regular interval: the second difference of the record,
d_i = x_{i+1} - 2 x_i + x_{i-1}, cancels the signal to first order (a constant rate leaves
nothing, an acceleration a leaves a dt^2) and leaves white noise of std sigma with variance
6 sigma^2. The signal's own second differences (a glider's inflections, a vehicle's start) are
few and large: the median absolute deviation ignores them, sigma = 1.4826 MAD(d) / sqrt(6).
Only triples of samples two regular intervals apart count (a gap or a doubled stamp would make
the difference a different thing).
"""

from __future__ import annotations

import numpy as np

MIN_TRIPLES = 20      # fewer regular triples: no estimate
REGULAR = 0.1         # an interval within 10% of the median is regular


def white_std(t_ns: np.ndarray, x: np.ndarray) -> float | None:
    """The white-noise std of the record x (k,) [its unit] at stamps t_ns (k,) [ns], or None when
    it cannot be told: fewer than ``MIN_TRIPLES`` regular triples of finite samples, or a record
    whose second differences are mostly exactly zero (a quantized, constant reading)."""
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
    d2 = (x[2:] - 2 * x[1:-1] + x[:-2])[both]
    if len(d2) < MIN_TRIPLES:
        return None
    mad = float(np.median(np.abs(d2 - np.median(d2))))
    if mad <= 0:
        return None
    return 1.4826 * mad / np.sqrt(6.0)

