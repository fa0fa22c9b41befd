"""The white noise of an aiding record and the rms rate of its signal, from the record itself."""

from __future__ import annotations

import numpy as np
import pytest

from gins.calib.aiding_noise import second_difference_correlation, white_std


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


def test_second_differences_of_white_noise_correlate_minus_two_thirds():
    """Independent: d_i = x_{i+1} - 2 x_i + x_{i-1} and d_{i+1} share x_i, x_{i+1} with weights
    (-2, 1) and (1, -2): covariance -4 sigma^2 over the variance 6 sigma^2. Measured over 20
    records of 4000: -0.663 +- 0.009 (sd), at most 0.021 from -2/3."""
    rng = np.random.default_rng(7)
    rho = [second_difference_correlation(*_glider_depth(rng)) for _ in range(20)]
    assert np.all(np.abs(np.array(rho) + 2 / 3) < 0.045), rho


def test_white_std_refuses_a_filtered_record():
    """A record whose noise is smoothed (a flight model's speed, a filtered depth) is not white
    noise on a signal: its second differences measure the filter, not a sensor's noise (a
    second-order low-pass at a fifth of the Nyquist rate, forward and back: lag-1 correlation
    +0.75, measured)."""
    from scipy.signal import butter, filtfilt

    rng = np.random.default_rng(3)
    t, x = _glider_depth(rng)
    smooth = filtfilt(*butter(2, 0.2), x - np.median(x)) + np.median(x)
    assert second_difference_correlation(t, smooth) > 0.5
    assert white_std(t, smooth) is None
    assert white_std(t, x) is not None     # the same record before smoothing


def test_white_std_refuses_the_seaglider_flight_model_speed(realdata):
    """SG167 dive 93's speed is the basestation's flight model (smooth: lag-1 correlation of its
    second differences +0.007, measured; white noise -0.67): before the check white_std said
    0.48 mm/s, which the INS filter would have taken as the speed noise."""
    from gins.io.importers.seaglider import read_dive

    f = realdata / "seaglider-sg167" / "p1670093.nc"
    if not f.is_file():
        pytest.skip(f"{f} not present")
    sp = read_dive(f)["speed"]
    t, x = sp["t"].to_numpy(), sp["speed"].to_numpy(float)
    assert abs(second_difference_correlation(t, x) + 2 / 3) > 0.5
    assert white_std(t, x) is None
