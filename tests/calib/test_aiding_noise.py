"""The white noise of an aiding record and the rms rate of its signal, from the record itself."""

from __future__ import annotations

import numpy as np

from gins.calib.aiding_noise import white_std


def _glider_depth(rng, n=4000, sigma=0.02):
    """A 1 Hz sawtooth of 0.13 m/s dives and climbs (inflections every 1500 s), a 3 s gap and a
    doubled stamp, plus white noise of std ``sigma``."""
    t = np.arange(n, dtype=float)
    t[2000:] += 3.0
    t = np.insert(t, 1200, t[1200])
    phase = (t % 3000) / 1500
    depth = 195 * np.where(phase < 1, phase, 2 - phase)
    return (t * 1e9).astype(np.int64), depth + sigma * rng.standard_normal(len(t))


def test_white_std_of_a_sawtooth_over_seeds():
    """Within 8% of the true std on each of 20 records of 4000 samples, the mean within 2%
    (measured: 0.958-1.054, spread 2.4%: the second differences are correlated, the MAD of
    them spreads more than of white samples)."""
    rng = np.random.default_rng(1)
    est = [white_std(*_glider_depth(rng)) for _ in range(20)]
    print("white_std / truth:", np.round(np.array(est) / 0.02, 3))
    r = np.array(est) / 0.02
    assert np.all(np.abs(r - 1) < 0.08) and abs(r.mean() - 1) < 0.02


def test_white_std_refuses_what_it_cannot_tell():
    t = (np.arange(100) * 1e9).astype(np.int64)
    assert white_std(t[:15], np.zeros(15)) is None          # too few
    assert white_std(t, np.round(np.linspace(0, 1, 100), 0)) is None   # quantized constant runs
    assert white_std(t, np.full(100, np.nan)) is None
