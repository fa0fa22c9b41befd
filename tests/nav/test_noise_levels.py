"""Where each measurement noise of a run comes from, with the estimated profile: the magnetometer's
from its calibration, the heading's systematic part as a state, the speed's, the depth's and the
tilt's acceleration allowance from the log."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np
import pytest

from gins import geomag, profile
from gins.io import read_log
from gins.nav import filters
from gins.nav.aiding import heading_bias_std, heading_noise
from gins.nav.filters import Options
from gins.units import DEG

ROOT = Path(__file__).resolve().parents[2]
GLIDER = ROOT / "sample_logs" / "glider-sawtooth.mcap"


@pytest.fixture(scope="module")
def glider():
    return read_log(GLIDER)


def _bh(lg, lat, lon) -> float:
    day = dt.datetime.fromtimestamp(lg.t0() / 1e9, dt.UTC).replace(tzinfo=None)
    B = geomag.field_enu(lat, lon, 0.0, day)
    return float(np.hypot(B[0], B[1]))


def test_heading_white_noise_is_the_field_noise_alone(glider):
    """noise_T / B_h, without the former 0.1 deg floor (which made the bundled glider's heading
    NIS 0.17: 0.172 deg of R for 0.070 deg of noise); a profile with only the calibration's
    residual gets it from norm_residual_pct of field_norm_T."""
    lat, lon = 15.0, 88.0
    bh = _bh(glider, lat, lon)
    est = profile.load(ROOT / "calibration" / "estimated.toml")
    got = heading_noise(glider, est, np.radians(lat), np.radians(lon))
    assert got == pytest.approx(est["mag"]["noise_T"] / bh, rel=1e-9)
    assert 0.06 < np.degrees(got) < 0.09         # 0.074 deg; the simulated 5e-8 T gives 0.070
    only_residual = {"mag": {k: v for k, v in est["mag"].items() if k != "noise_T"}}
    want = est["mag"]["norm_residual_pct"] / 100 * est["mag"]["field_norm_T"] / bh
    assert heading_noise(glider, only_residual, np.radians(lat), np.radians(lon)) == pytest.approx(want, rel=1e-9)


def test_heading_bias_prior_from_the_calibration(glider):
    lat, lon = np.radians(15.0), np.radians(88.0)
    est = profile.load(ROOT / "calibration" / "estimated.toml")
    bh = _bh(glider, 15.0, 88.0)
    assert heading_bias_std(glider, est, lat, lon) == pytest.approx(est["mag"]["field_error_T"] / bh, rel=1e-9)
    assert heading_bias_std(glider, {"mag": {}}, lat, lon) == pytest.approx(0.1 * DEG)
    assert heading_bias_std(glider, {"aiding": {"heading_bias_std_deg": 0.3}}, lat, lon) == pytest.approx(0.3 * DEG)
    # what a calibration cannot see, the field model's declination and the mount's yaw, add to its
    # own error in quadrature (hand-computed: 0.3 and 0.4 deg with the calibration's part)
    cal = est["mag"]["field_error_T"] / bh
    more = {"mag": {**est["mag"], "mount_yaw_std_deg": 0.4}, "aiding": {"declination_std_deg": 0.3}}
    assert heading_bias_std(glider, more, lat, lon) == pytest.approx(np.sqrt(cal**2 + (0.3 * DEG) ** 2
                                                                             + (0.4 * DEG) ** 2), rel=1e-9)
    # the whole of it, when given, is the whole
    more["aiding"]["heading_bias_std_deg"] = 0.2
    assert heading_bias_std(glider, more, lat, lon) == pytest.approx(0.2 * DEG)
    # the simulator's own profile knows its calibration exactly: no block
    truth = profile.load(ROOT / "calibration" / "sim-truth.toml")
    assert heading_bias_std(glider, truth, lat, lon) == 0.0
    for prof, on in ((est, True), (truth, False)):
        lay = filters._layout(Options(), glider, prof, True, heading_bias_std(glider, prof, lat, lon) > 0)
        assert lay.has("HEADING_BIAS") is on


def test_speed_and_depth_noise_from_the_log(glider):
    """Simulated: speed 0.01 m/s, depth 0.02 m; the option and the profile come first."""
    opts, src = filters._with_log_noise(Options(), glider, {})
    assert opts.speed_std == pytest.approx(0.01, rel=0.05) and opts.depth_std == pytest.approx(0.02, rel=0.05)
    assert all(v.startswith("estimated from the log") for v in src.values()), src
    opts, src = filters._with_log_noise(Options(speed_std=0.05), glider, {"depth_std": 0.07})
    assert (opts.speed_std, opts.depth_std) == (0.05, None)
    assert src["speed_std"] == "option" and src["depth_std"] == "profile [aiding]"


def test_recovery_never_frees_the_heading_bias():
    """The gating recovery inflates the states a rejected sensor sees, but not its own systematic
    error: a random constant inflated once stays free, and the heading with it (the README's
    two-dive mission: 26 deg of heading error, 0.90 with the bias kept out of the recovery)."""
    from gins.nav.measurements import BY_NAME
    from gins.nav.state import ins_layout

    lay = ins_layout(15, ("HEADING_BIAS",))
    touch = filters._touch_matrix(lay)
    hb, att = lay.e("HEADING_BIAS"), lay.e("ATT")
    assert touch[BY_NAME["heading"].code, att].all()
    assert not touch[:, hb].any()
