"""The filter's input checks the review of issue 13 named, each against an independent statement:
IMU stamps that jump back are dropped until time catches up (a brute-force running maximum), and
the initial position takes only a fix and a depth sample near the IMU's start."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gins.errors import InputError
from gins.io.streams import Log
from gins.nav.filters import INIT_FIX_WINDOW_S, Options, _initial_position
from gins.nav.inputs import ImuCleaner
from gins.units import DEG, NS


def _brute_force(t):
    """Kept: the first sample, then every sample later than all before it."""
    keep, latest = [], None
    for v in t:
        keep.append(latest is None or v > latest)
        latest = v if latest is None else max(latest, v)
    return np.array(keep)


def test_a_backward_clock_jump_is_dropped_until_time_catches_up():
    t = np.array([0, 1, 2, 3, 1, 2, 3, 4, 5]) * NS
    keep = ImuCleaner().keep(t, np.zeros((len(t), 6)))
    assert keep.tolist() == [True, True, True, True, False, False, False, True, True]


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.lists(st.integers(0, 50), min_size=1, max_size=60), st.integers(1, 60))
def test_cleaner_by_blocks_equals_brute_force(stamps, block):
    """Any stamps, fed in blocks of any size: the kept samples are the brute force's."""
    t = np.array(stamps, dtype=np.int64) * NS
    cl = ImuCleaner()
    keep = np.concatenate([cl.keep(t[i:i + block], np.zeros((len(t[i:i + block]), 6)))
                           for i in range(0, len(t), block)])
    assert keep.tolist() == _brute_force(t).tolist()
    assert cl.dropped == int((~keep).sum())


def _log(t0, fix_dt_s, depth_dt_s=None):
    lg = Log(source="test")
    lg.add("gps", pd.DataFrame({"t": [t0 + int(fix_dt_s * NS)], "lat": [10.0], "lon": [20.0], "alt": [5.0],
                                "h_std": [2.0]}))
    if depth_dt_s is not None:
        lg.add("depth", pd.DataFrame({"t": [t0 + int(depth_dt_s * NS)], "depth": [12.0]}))
    return lg


@pytest.mark.parametrize("dt_s", [-100.0, 100.0])
def test_initial_position_takes_a_fix_near_the_start(dt_s):
    t0 = 1_700_000_000 * NS
    lg = _log(t0, dt_s)
    lat, lon, h, std, h_std = _initial_position(lg, Options(), lg["gps"], t0)
    assert (lat, lon, h, std) == (pytest.approx(10.0 * DEG), pytest.approx(20.0 * DEG), 5.0, 2.0)


def test_initial_position_refuses_a_fix_far_from_the_start():
    t0 = 1_700_000_000 * NS
    lg = _log(t0, INIT_FIX_WINDOW_S + 80.0)
    with pytest.raises(InputError, match="no GPS fix within"):
        _initial_position(lg, Options(), lg["gps"], t0)


@pytest.mark.parametrize(("depth_dt_s", "h", "h_std"), [(30.0, -12.0, 1.0), (INIT_FIX_WINDOW_S + 30.0, 0.0, None)])
def test_initial_height_from_a_depth_sample_near_the_start_only(depth_dt_s, h, h_std):
    """A log with depth takes its height from the depth sample near the start (std 1 m), never from
    the fix; a depth sample far from it gives h = 0 and leaves the std to the caller."""
    t0 = 1_700_000_000 * NS
    lg = _log(t0, 10.0, depth_dt_s)
    _, _, h_got, _, h_std_got = _initial_position(lg, Options(), lg["gps"], t0)
    assert h_got == h and h_std_got == h_std
