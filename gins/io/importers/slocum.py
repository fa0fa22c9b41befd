"""Teledyne Slocum glider binary logs (``.dbd``/``.sbd`` flight, ``.ebd``/``.tbd`` science)
through dbdreader -> gins streams.

- ``ahrs``: ``m_heading``, ``m_pitch``, ``m_roll`` [rad in the files -> deg] as the glider logged them;
- ``depth``: ``m_depth`` [m] (and ``m_pressure`` [bar] -> Pa when present);
- ``gps``: ``m_gps_lat``/``m_gps_lon`` fixes (at the surface);
- ``dr``: ``m_lat``/``m_lon``, the glider's own dead-reckoned position;
- ``ctd``: the science computer's record time as ``t`` and the CTD's own clock
  ``sci_ctd41cp_timestamp`` as ``t_instrument`` (a second clock, which
  ``gins align`` measures against the first), with ``sci_water_pressure`` [bar -> Pa].
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from gins.errors import InputError
from gins.io.streams import Log
from gins.units import NS

FLIGHT = {".dbd", ".sbd", ".mbd"}
SCIENCE = {".ebd", ".tbd", ".nbd"}


MAX_TIME_S = 4e9  # Unix seconds: 2096


def _ns(t) -> np.ndarray:
    return np.round(np.asarray(t, dtype=float) * NS).astype(np.int64)


def _get(d, name):
    try:
        t, v = d.get(name)
    except Exception:  # dbdreader raises its own errors for absent parameters
        return None
    try:
        t, v = np.asarray(t, float).ravel(), np.asarray(v, float).ravel()
    except (TypeError, ValueError):
        return None
    if len(t) != len(v):
        return None
    ok = np.isfinite(t) & np.isfinite(v) & (t > 0) & (t < MAX_TIME_S)  # beyond: damage (and int64 overflow)
    return t[ok], v[ok]


def check_header(path: Path) -> None:
    """Refuse a file whose ASCII header dbdreader would loop on forever.

    dbdreader reads header lines until it has read ``num_ascii_tags`` of them; a
    header without that tag, or whose tag comes after the count it gives, never
    ends that loop (dbdreader 0.5). The header is checked here first, bounded.
    """
    with open(path, "rb") as f:
        head = f.read(1 << 16)
    lines = head.split(b"\n")[:-1]  # complete lines only
    if not lines or not lines[0].startswith(b"dbd_label:"):
        raise InputError(f"{path}: not a Slocum binary log (no dbd_label header)")
    for k, line in enumerate(lines[:1000], start=1):
        key, _, value = line.partition(b":")
        if key.strip() == b"num_ascii_tags":
            try:
                n = int(value.strip())
            except ValueError:
                break
            if n >= k:
                return
            break
    raise InputError(f"{path}: damaged Slocum header (no usable num_ascii_tags line)")


def read_files(paths, cache_dir: str | None = None) -> Log:
    """Slocum files (flight and/or science) as one Log; ``cache_dir`` holds the ``.cac`` sensor lists."""
    try:
        import dbdreader
    except ImportError:
        raise InputError("reading Slocum files needs the package dbdreader (pip install dbdreader)") from None
    paths = [Path(p) for p in paths]
    for p in paths:
        if not os.path.isfile(p):  # (False, not an error, for a name too long)
            raise InputError(f"{p}: no such file")
        if p.suffix.lower() not in FLIGHT | SCIENCE:
            raise InputError(f"{p}: not a Slocum binary log (.dbd/.sbd/.ebd/.tbd)")
        check_header(p)
    cache = cache_dir or next((str(p.parent / "cac") for p in paths if (p.parent / "cac").is_dir()), None)
    parts: dict[str, list[pd.DataFrame]] = {}

    def add(name, df):
        parts.setdefault(name, []).append(df)

    for p in paths:
        try:
            d = dbdreader.DBD(str(p), cacheDir=cache) if cache else dbdreader.DBD(str(p))
        except Exception as exc:
            raise InputError(f"{p}: dbdreader cannot read it ({exc}); pass --cache DIR with its .cac files") from None
        try:
            if p.suffix.lower() in FLIGHT:
                h, pi, r = (_get(d, n) for n in ("m_heading", "m_pitch", "m_roll"))
                if h is not None and pi is not None and r is not None and len(h[0]) == len(pi[0]) == len(r[0]):
                    add("ahrs", pd.DataFrame({"t": _ns(h[0]), "heading": np.degrees(h[1]) % 360,
                                              "pitch": np.degrees(pi[1]), "roll": np.degrees(r[1])}))
                dep = _get(d, "m_depth")
                if dep is not None:
                    add("depth", pd.DataFrame({"t": _ns(dep[0]), "depth": dep[1],
                                               "pressure": 101325.0 + dep[1] * 1025 * 9.80665}))
                la, lo = _get(d, "m_gps_lat"), _get(d, "m_gps_lon")
                if la is not None and lo is not None and len(la[0]) == len(lo[0]):
                    ok = (np.abs(la[1]) <= 90) & (np.abs(lo[1]) <= 180)
                    k = int(ok.sum())
                    add("gps", pd.DataFrame({"t": _ns(la[0][ok]), "lat": la[1][ok], "lon": lo[1][ok],
                                             "alt": np.zeros(k), "fix": np.zeros(k, np.int8),
                                             "h_std": np.full(k, np.nan), "v_std": np.full(k, np.nan)}))
                la, lo = _get(d, "m_lat"), _get(d, "m_lon")
                if la is not None and lo is not None and len(la[0]) == len(lo[0]):
                    ok = (np.abs(la[1]) <= 90) & (np.abs(lo[1]) <= 180)
                    add("dr", pd.DataFrame({"t": _ns(la[0][ok]), "lat": la[1][ok], "lon": lo[1][ok]}))
            else:
                ts = _get(d, "sci_ctd41cp_timestamp")
                pr = _get(d, "sci_water_pressure")
                if ts is not None:
                    ok = (ts[1] > 1e8) & (ts[1] < MAX_TIME_S)  # the CTD stamps 0 until it has a time
                    df = pd.DataFrame({"t": _ns(ts[0][ok]), "t_instrument": _ns(ts[1][ok])})
                    if pr is not None and len(pr[0]) == len(ts[0]):
                        df["pressure"] = pr[1][ok] * 1e5 + 101325.0
                    add("ctd", df)
        finally:
            d.close()
    if not parts:
        raise InputError(f"{', '.join(map(str, paths))}: no heading, depth, GPS or CTD data found")
    lg = Log(source=",".join(map(str, paths)))
    for name, dfs in parts.items():
        df = pd.concat(dfs, ignore_index=True).sort_values("t", kind="stable").reset_index(drop=True)
        lg.add(name, df, source=f"slocum {name}")
    lg.meta["import.source"] = "slocum dbd/ebd via dbdreader"
    lg.meta["import.files"] = ",".join(os.path.basename(str(p)) for p in paths)
    return lg
