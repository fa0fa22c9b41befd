"""The geomagnetic model behind one function: IGRF-14 (ppigrf), evaluated offline."""

from __future__ import annotations

import datetime as dt
import functools
import warnings

import numpy as np

from gins.errors import InputError


def parse_date(date: str | dt.date | dt.datetime) -> dt.datetime:
    if isinstance(date, dt.datetime):
        return date
    if isinstance(date, dt.date):
        return dt.datetime(date.year, date.month, date.day)
    try:
        return dt.datetime.fromisoformat(str(date))
    except ValueError:
        raise InputError(f"date {date!r} is not YYYY-MM-DD") from None


def field_enu(lat_deg: float, lon_deg: float, h_m: float, date) -> np.ndarray:
    """Main geomagnetic field [T] in ENU (east, north, up) at a geodetic position and date.

    Evaluated at the position rounded to 0.001 deg and 1 m and at the date's day (the field changes by
    about 0.1 nT and 1e-4 deg of declination over such a step), and remembered: ppigrf re-reads and
    re-interpolates its coefficient file at every call (0.1 s), and a mission asks for the same place
    and day many times."""
    d = parse_date(date)
    if not (1900 <= d.year <= 2030):
        raise InputError(f"date {d.date()} is outside the IGRF-14 model (1900-2030)")
    if not (-90 <= lat_deg <= 90):
        raise InputError(f"latitude {lat_deg} is outside [-90, 90] deg")
    return np.array(_field(round(float(lat_deg), 3), round(float(lon_deg), 3), round(float(h_m)), d.date()))


@functools.lru_cache(maxsize=4096)
def _field(lat_deg: float, lon_deg: float, h_m: float, day: dt.date) -> tuple[float, float, float]:
    from gins import igrf

    date = dt.datetime(day.year, day.month, day.day)
    field = igrf.field_nT(lon_deg, lat_deg, h_m / 1000.0, date)   # ppigrf's numbers without pandas
    if field is None:
        import ppigrf

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            field = ppigrf.igrf(lon_deg, lat_deg, h_m / 1000.0, date)
    be, bn, bu = field
    return float(np.ravel(be)[0]) * 1e-9, float(np.ravel(bn)[0]) * 1e-9, float(np.ravel(bu)[0]) * 1e-9


def declination_deg(b_enu: np.ndarray) -> float:
    """Magnetic declination [deg, east positive] of a field vector in ENU."""
    return float(np.degrees(np.arctan2(b_enu[0], b_enu[1])))


def inclination_deg(b_enu: np.ndarray) -> float:
    """Magnetic inclination (dip) [deg, positive down]."""
    return float(np.degrees(np.arctan2(-b_enu[2], np.hypot(b_enu[0], b_enu[1]))))
