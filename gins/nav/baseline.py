"""Baselines a filter is scored beside: what a navigator gets without one.

``odometry_dead_reckoning`` is the naive track of a wheeled robot (the paper's Tables 3-4 set a
filter beside its dead reckoning): the logged speed along the ``ahrs`` stream's heading, made true
with the declination, integrated from the first GPS fix, with no filter, bias or gating.
"""

from __future__ import annotations

import datetime as dt

import numpy as np

from gins.errors import InputError
from gins.io.streams import Log

NS = 1_000_000_000
R_EQUATOR = 6378137.0   # m: the flat local frame's scale (a track of a few hundred metres: errors of mm)


def first_fix_declination_deg(lg: Log) -> float:
    """The IGRF declination [deg, east +] at the log's first GPS fix and its date."""
    from gins import geomag

    g = _fixes(lg)
    when = dt.datetime.fromtimestamp(int(g["t"].iloc[0]) / NS, dt.UTC).replace(tzinfo=None)
    return float(geomag.declination_deg(geomag.field_enu(float(g["lat"].iloc[0]), float(g["lon"].iloc[0]), 0.0,
                                                         when)))


def odometry_dead_reckoning(lg: Log, declination_deg: float | None = None) -> dict:
    """The odometry speed along the ``ahrs`` heading (magnetic: plus ``declination_deg``, by default
    IGRF's at the first fix), integrated from the first fix, against the GPS fixes.

    Each speed sample is held until the next (rectangle rule); the track and the fixes are put in a
    flat east/north frame at the first fix. Returns RMSE ``east``, ``north`` [m], the
    ``declination_deg`` used and the number of ``fixes``."""
    lg.require(["speed", "ahrs", "gps"], "the odometry dead reckoning")
    g = _fixes(lg)
    decl = first_fix_declination_deg(lg) if declination_deg is None else float(declination_deg)
    if lg.stream_meta.get("ahrs", {}).get("heading_reference", "true") != "magnetic":
        decl_added = 0.0
    else:
        decl_added = decl
    sp, a = lg["speed"], lg["ahrs"]
    ts, v = sp["t"].to_numpy(), sp["speed"].to_numpy(dtype=float)
    head = np.degrees(np.unwrap(np.radians(a["heading"].to_numpy(dtype=float))))
    psi = np.radians(np.interp(ts, a["t"].to_numpy(), head) + decl_added)
    d = np.diff(ts) / NS
    e = np.r_[0, np.cumsum(v[:-1] * np.sin(psi[:-1]) * d)]
    n = np.r_[0, np.cumsum(v[:-1] * np.cos(psi[:-1]) * d)]
    lat0, lon0 = np.radians(g["lat"].iloc[0]), np.radians(g["lon"].iloc[0])
    ge = (np.radians(g["lon"].to_numpy(dtype=float)) - lon0) * R_EQUATOR * np.cos(lat0)
    gn = (np.radians(g["lat"].to_numpy(dtype=float)) - lat0) * R_EQUATOR
    tg = g["t"].to_numpy()
    de = np.interp(tg, ts, e) - np.interp(tg[0], ts, e) - ge
    dn = np.interp(tg, ts, n) - np.interp(tg[0], ts, n) - gn
    return {"east": float(np.sqrt(np.mean(de**2))), "north": float(np.sqrt(np.mean(dn**2))),
            "declination_deg": decl, "fixes": len(tg)}


def _fixes(lg: Log):
    g = lg["gps"]
    ok = np.isfinite(g["lat"].to_numpy(dtype=float)) & np.isfinite(g["lon"].to_numpy(dtype=float))
    if "fix" in g.columns:
        ok &= g["fix"].to_numpy() >= 0
    if not ok.any():
        raise InputError(f"{lg.source or 'log'}: no valid GPS fix")
    return g[ok].reset_index(drop=True)
