"""gins.igrf against ppigrf: the same field to rounding (it replaces ppigrf's pandas time
interpolation by np.interp over the same numbers; bit-identical to ppigrf 2.1.0, whose 2.2.0
reorders some arithmetic: 3.6e-12 nT, 4e-15 relative at most over these cases)."""

from __future__ import annotations

import datetime as dt
import subprocess
import sys
import warnings

import numpy as np
import pytest

from gins import igrf

ppigrf = pytest.importorskip("ppigrf")


def _cases():
    rng = np.random.default_rng(14)
    days = [dt.datetime(2024, 5, 1), dt.datetime(2025, 1, 1), dt.datetime(1900, 1, 1), dt.datetime(2030, 1, 1),
            dt.datetime(2029, 12, 31), dt.datetime(1987, 2, 28), dt.datetime(2000, 2, 29), dt.datetime(2030, 6, 1)]
    days += [dt.datetime(1900, 1, 1) + dt.timedelta(days=int(d)) for d in rng.integers(0, 47_480, 150)]
    out = []
    for i, d in enumerate(days):
        lat = float(rng.uniform(-89.9, 89.9)) if i > 3 else (0.0, 45.0, -89.5, 89.5)[i]
        out.append((float(rng.uniform(-180, 360)), lat, float(rng.choice([0.0, -1.2, 0.35, 3.0])), d))
    return out


def test_field_identical_to_ppigrf_to_rounding():
    for lon, lat, h, d in _cases():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = ppigrf.igrf(lon, lat, h, d)
        got = igrf.field_nT(lon, lat, h, d)
        assert got is not None
        for a, b in zip(got, ref, strict=True):
            a, b = np.ravel(a)[0], np.ravel(b)[0]
            assert abs(a - b) <= 1e-14 * max(abs(b), 1000.0), (lon, lat, h, d, a - b)


def test_declination_without_pandas():
    """The geomagnetic field of gins.geomag imports neither pandas nor ppigrf."""
    code = ("import sys, datetime; from gins import geomag; "
            "geomag.field_enu(50.0, -4.0, 0.0, datetime.date(2024, 5, 1)); "
            "print(sorted(m for m in ('pandas', 'ppigrf') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"


def test_constants_are_wgs84():
    """ppigrf's literals (kept for its bits) are gins.earth's WGS84 to their printed digits."""
    from gins import earth, igrf

    assert igrf.WGS84_A * 1000.0 == earth.A
    assert abs(igrf.WGS84_E2 - earth.E2) < 5e-15   # half the last of its 14 printed decimals
