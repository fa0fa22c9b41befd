"""Teledyne Slocum glider binary logs (``.dbd``/``.sbd`` flight, ``.ebd``/``.tbd`` science)
through dbdreader -> gins streams.

- ``ahrs``: ``m_heading``, ``m_pitch``, ``m_roll`` [rad in the files -> deg] as the glider logged them
  (pitch bow up +, roll port wing up = starboard down +); the heading is *magnetic* (the Slocum
  manual: the compass's ``m_heading`` and the commanded ``c_heading`` are magnetic, the glider turns
  them true only for its LMC dead reckoning, with ``mag_heading = true_heading + m_gps_mag_var``,
  mag_var positive *west*), so the stream says ``heading_reference`` = "magnetic" and the log's
  ``declination_deg`` is -m_gps_mag_var (east positive; the median after the first fix);
- ``speed``: the glider's own speed estimate ``m_speed`` (horizontal; made the path's speed with the
  glide angle m_pitch + u_angle_of_attack, in the ``glide_angle`` column);
- ``water_velocity``: ``m_water_vx``/``m_water_vy`` [m/s, LMC east/north], the glider's own
  depth-averaged current, computed at each surfacing from its dead-reckoning error;
  ``water_velocity_final``: ``m_final_water_vx``/``vy``, the value it kept when it dove again;
- ``depth``: ``m_depth`` [m] (and ``m_pressure`` [bar] -> Pa when present);
- ``gps``: ``m_gps_lat``/``m_gps_lon`` fixes (at the surface);
- ``dr``: ``m_lat``/``m_lon``, the glider's own dead-reckoned position;
- ``ctd``: the science computer's record time as ``t`` and the CTD's own clock
  ``sci_ctd41cp_timestamp`` as ``t_instrument`` (a second clock, which
  ``gins align`` measures against the first), with ``sci_water_pressure`` [bar -> Pa].

Log metadata, per flight file (a segment: the dive between two surfacings): ``vehicle.dac_e/n``
[m/s] the glider's own water velocity for the segment, ``vehicle.dac_source`` which variable: the
last ``m_final_water_vx/vy``, else the last ``m_water_vx/vy``, logged *after* the segment's last
underwater sample (depth > 1 m): the values a file holds from before its dive belong to the
previous segment (a file's first record repeats the glider's state), so they are not used;
``flight.aoa_deg`` [deg] the median |u_angle_of_attack| [rad in the files] while underwater (the
glider's own, computed onboard when ``u_calc_angle_of_attack`` is 1; its glide path is m_pitch +
u_angle_of_attack: ``m_speed`` = |m_depth_rate| / tan|m_pitch + u_angle_of_attack| exactly on the
dbdreader sample logs) with ``flight.aoa_std_deg`` their spread; ``declination_deg`` with
``declination_source``, and ``declination_igrf_deg`` at the first fix (IGRF-14) as a check. Several
flight files: ``segments`` (JSON, one record each) and the flat keys only for one.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import os
import re
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from gins.errors import InputError
from gins.io.streams import Log
from gins.units import NS

log = logging.getLogger(__name__)
UNDERWATER_M = 1.0       # deeper than this a Slocum is underwater (its surface depth reads 0-0.8 m)
DECLINATION_CHECK_DEG = 1.0  # warn when the glider's declination and IGRF's differ by more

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


def _speed(d) -> pd.DataFrame | None:
    """The glider's own speed estimate as a ``speed`` stream: ``m_speed`` is horizontal
    (|m_depth_rate| / tan|m_pitch + u_angle_of_attack|), so the path's speed is m_speed / cos(glide)
    with the glide angle m_pitch + u_angle_of_attack (pitch alone without an angle of attack)."""
    ms, pi = _get(d, "m_speed"), _get(d, "m_pitch")
    if ms is None or pi is None or not len(ms[0]) or not len(pi[0]):
        return None
    t, h = ms
    glide = np.interp(t, pi[0], pi[1])
    aoa = _get(d, "u_angle_of_attack")
    if aoa is not None and len(aoa[0]):
        glide = glide + np.interp(t, aoa[0], aoa[1])
    c = np.cos(glide)
    ok = np.abs(c) > 0.1
    # a negative m_speed is the glider's own stall mark (nose up while sinking): unknown, not a speed
    speed = np.where(h >= 0, h, np.nan)
    return pd.DataFrame({"t": _ns(t[ok]), "speed": speed[ok] / c[ok], "glide_angle": np.degrees(glide[ok])})


def check_header(path: Path) -> None:
    """Refuse a file whose ASCII header dbdreader would loop on forever.

    dbdreader reads header lines until the count it has read equals the last
    ``num_ascii_tags`` it has parsed; a header without that tag, or whose count is
    never reached, never ends that loop (dbdreader 0.5). The header is checked here
    first, bounded, with dbdreader's rule, and its sensor_list_crc (``_check_crc``)
    on every line dbdreader parses.
    """
    with open(path, "rb") as f:
        head = f.read(1 << 16)
    lines = head.split(b"\n")[:-1]  # complete lines only
    if not lines or not lines[0].startswith(b"dbd_label:"):
        raise InputError(f"{path}: not a Slocum binary log (no dbd_label header)")
    count = None
    for k, line in enumerate(lines[:1000], start=1):
        key, _, value = line.partition(b":")
        if key == b"num_ascii_tags":   # as dbdreader reads it: the key as it stands, its last value
            try:
                count = int(value.strip())
            except ValueError:
                break
        if k > 1 and count == k:   # where dbdreader's header ends: the lines it parses, all checked
            _check_crc(path, lines[:k])
            return
    raise InputError(f"{path}: damaged Slocum header (no usable num_ascii_tags line)")


def _check_crc(path: Path, header: list[bytes]) -> None:
    """Refuse a ``sensor_list_crc`` that is not a CRC: dbdreader names its sensor-list cache file
    ``<cache>/<crc>.cac`` from it, and writes that file for a file carrying its own list (a crafted
    ``../../x`` or ``/etc/x`` wrote outside the cache folder)."""
    for line in header:
        key, _, value = line.partition(b":")
        crc = value.strip()
        if key.strip() == b"sensor_list_crc" and not re.fullmatch(rb"[0-9A-Fa-f]{1,16}", crc):
            raise InputError(f"{path}: damaged Slocum header (sensor_list_crc {crc[:40].decode('ascii', 'replace')!r} "
                             "is not a hexadecimal CRC; it names the sensor-list cache file)")


KNOWN_BYTES = 16  # after the sensor list: "s", "a", int16 0x1234, float32 123.456, float64 (the byte order)
CYCLE_TAG, END_TAG = 0x64, 0x58  # "d" opens each record (a cycle of the sensors), "X" may end the file


def whole_records(data: bytes, start: int, n_state: int, sizes) -> tuple[int, int, str]:
    """Walk the records of a Slocum binary log: how many are whole, where the last one ends, and
    what cuts them short ("" if the file is whole).

    A record is the tag ``d``, ``n_state`` state bytes (2 bits a sensor, 2: a new value follows)
    and the new values (``sizes``: bytes of each sensor, in the sensor list's order); the file
    ends at its last record's end or with the tag ``X``. dbdreader reads a record cut by the end
    of the file as if it were whole (its missing bytes as values) and says nothing.

    Parameters
    ----------
    data : the file's bytes
    start : where the binary part begins (after the header and sensor list) [byte]
    n_state : state bytes a record (``state_bytes_per_cycle``)
    sizes : value size of each sensor in a record [bytes]

    Returns
    -------
    (whole records, end of the last whole record [byte], what is wrong or "")
    """
    each = np.zeros(4 * n_state, np.int64)
    k = min(len(sizes), 4 * n_state)
    each[:k] = np.asarray(sizes, np.int64)[:k]
    codes = np.arange(256)
    # bytes of new values one state byte announces, by its position in the record and its value
    table = sum(((codes[None, :] >> (6 - 2 * k)) & 3 == 2) * each[k::4][:, None] for k in range(4))
    rows = np.arange(n_state)
    size, pos, n = len(data), start + KNOWN_BYTES, 0
    if pos > size:
        return 0, start, f"it ends at byte {size}, inside the bytes that give its byte order"
    while pos < size:   # each record is at least one byte long: bounded by the file's size
        tag = data[pos]
        if tag == END_TAG:
            return n, pos, ""
        if tag != CYCLE_TAG:
            return n, pos, f"byte {pos} opens no record (0x{tag:02x}, not 'd'): damaged there"
        if pos + 1 + n_state > size:
            return n, pos, f"it ends at byte {size}, inside the state bytes of record {n + 1}"
        length = 1 + n_state + int(table[rows, np.frombuffer(data, np.uint8, n_state, pos + 1)].sum())
        if pos + length > size:
            return n, pos, (f"it ends at byte {size}, inside record {n + 1} (from byte {pos}, "
                            f"{length} bytes)")
        pos, n = pos + length, n + 1
    return n, pos, ""


def _open(dbdreader, path: Path, cache: str | None):
    try:
        return dbdreader.DBD(str(path), cacheDir=cache) if cache else dbdreader.DBD(str(path))
    except Exception as exc:
        why = " ".join(str(exc).split())
        raise InputError(f"{path}: dbdreader cannot read it ({why}); its sensor-list cache (.cac files) belongs in "
                         "cac/ beside it (gins import slocum --cache DIR)") from None


def _whole_part(dbdreader, d, path: Path, cache: str | None, tmp: str, problems: list[str]):
    """``d`` (dbdreader's reader of ``path``), or, for a file cut short or damaged, a reader of a
    copy (in ``tmp``) of its whole records, what was lost said in ``problems``."""
    if d.n_state_bytes != (len(d.byteSizes) + 3) // 4:
        d.close()
        raise InputError(f"{path}: damaged Slocum header (state_bytes_per_cycle: {d.n_state_bytes} for "
                         f"{len(d.byteSizes)} sensors a record, not {(len(d.byteSizes) + 3) // 4})")
    data = path.read_bytes()
    n, end, wrong = whole_records(data, d.fp_binary_start, d.n_state_bytes, d.byteSizes)
    if not wrong:
        return d
    d.close()
    if not n:
        raise InputError(f"{path}: cut short or damaged, no whole record: {wrong}")
    part = Path(tmp) / path.name
    part.write_bytes(data[:end])
    d = _open(dbdreader, part, cache)
    try:
        t = np.asarray(d.get(d.timeVariable)[0], float)
    except Exception:
        t = np.zeros(0)
    t = t[np.isfinite(t) & (t > 0) & (t < MAX_TIME_S)]
    after = (f", what it logged after {dt.datetime.fromtimestamp(float(t.max()), dt.UTC):%Y-%m-%dT%H:%M:%SZ}"
             if len(t) else "")
    problems.append(f"{path}: cut short or damaged: {wrong}; its {n} whole records read, its last "
                    f"{len(data) - end} bytes{after} lost")
    return d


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
    segments: list[dict] = []
    problems: list[str] = []

    def add(name, df):
        parts.setdefault(name, []).append(df)

    with tempfile.TemporaryDirectory(prefix="gins-slocum-") as tmp:   # the whole records of a cut file
        for p in paths:
            d = _whole_part(dbdreader, _open(dbdreader, p, cache), p, cache, tmp, problems)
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
                    for stream, (nx, ny) in (("water_velocity", ("m_water_vx", "m_water_vy")),
                                             ("water_velocity_final", ("m_final_water_vx", "m_final_water_vy"))):
                        vx, vy = _get(d, nx), _get(d, ny)
                        if vx is not None and vy is not None and np.array_equal(vx[0], vy[0]):
                            add(stream, pd.DataFrame({"t": _ns(vx[0]), "vx": vx[1], "vy": vy[1]}))
                    sp = _speed(d)
                    if sp is not None:
                        add("speed", sp)
                    segments.append(_segment(d, p, dep, problems))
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
        for q in problems:   # what was cut short, before the error
            log.warning(q)
        raise InputError(f"{', '.join(map(str, paths))}: no heading, depth, GPS or CTD data found")
    lg = Log(source=",".join(map(str, paths)))
    for name, dfs in parts.items():
        df = pd.concat(dfs, ignore_index=True).sort_values("t", kind="stable").reset_index(drop=True)
        meta = {"source": f"slocum {name}"}
        if name == "ahrs":
            meta.update(source="m_heading, m_pitch, m_roll (the glider's compass)", heading_reference="magnetic")
        elif name == "speed":
            meta.update(source="m_speed (the glider's own flight model, horizontal) over cos(m_pitch + "
                               "u_angle_of_attack)")
        elif name.startswith("water_velocity"):
            meta.update(source=f"slocum {'m_final_water_vx/vy' if name.endswith('final') else 'm_water_vx/vy'}"
                        " (LMC east/north, m/s)", units=json.dumps({"t": "ns", "vx": "m/s", "vy": "m/s"}))
        lg.add(name, df, **meta)
    lg.meta["import.source"] = "slocum dbd/ebd via dbdreader"
    lg.meta["import.files"] = ",".join(os.path.basename(str(p)) for p in paths)
    if len(segments) == 1:
        lg.meta.update({k: v for k, v in segments[0].items() if "." in k or k.startswith("declination")})
    elif segments:
        lg.meta["segments"] = json.dumps([{k: v for k, v in seg.items()} for seg in segments])
        first = next((seg for seg in segments if "declination_deg" in seg), None)
        if first:
            lg.meta.update({k: first[k] for k in first if k.startswith("declination")})
    for q in problems:
        log.warning(q)
    lg.problems.extend(problems)
    return lg


def _segment(d, path: Path, dep, problems: list[str]) -> dict[str, str]:
    """A flight file's metadata: the glider's DAC for the segment, its angle of attack, declination."""
    out: dict[str, str] = {"file": path.name}
    t_under = dep[0][dep[1] > UNDERWATER_M] if dep is not None else np.zeros(0)
    if len(t_under):
        out["t_start"], out["t_end"] = str(int(_ns(t_under[0]))), str(int(_ns(t_under[-1])))
        chosen = None
        for nx, ny in (("m_final_water_vx", "m_final_water_vy"), ("m_water_vx", "m_water_vy")):
            vx, vy = _get(d, nx), _get(d, ny)
            if vx is None or vy is None or not np.array_equal(vx[0], vy[0]):
                continue
            after = vx[0] > t_under[-1]
            if after.any():
                k = np.flatnonzero(after)[-1]
                chosen = (vx[1][k], vy[1][k], f"{nx}/vy, the last after the dive ({vx[0][k]:.0f} s)")
                break
        if chosen is not None:
            out["vehicle.dac_e"], out["vehicle.dac_n"] = repr(float(chosen[0])), repr(float(chosen[1]))
            out["vehicle.dac_source"] = chosen[2]
        else:
            out["vehicle.dac_source"] = ("none: no m_final_water_vx/vy or m_water_vx/vy after the segment's dive "
                                         "(the file's earlier values are the previous segment's)")
        aoa = _get(d, "u_angle_of_attack")
        if aoa is not None:
            inside = (aoa[0] >= t_under[0]) & (aoa[0] <= t_under[-1]) & (aoa[1] != 0)
            if inside.sum() >= 3:
                a = np.degrees(np.abs(aoa[1][inside]))
                calc = _get(d, "u_calc_angle_of_attack")
                out["flight.aoa_deg"] = repr(float(np.median(a)))
                out["flight.aoa_std_deg"] = repr(float(np.std(a)))
                lo5, hi95 = np.percentile(a, [5, 95])
                onboard = calc is not None and len(calc[1]) and calc[1][-1] == 1
                out["flight.aoa_source"] = (f"u_angle_of_attack: median |value| of {int(inside.sum())} samples "
                                            f"underwater, 5-95%: {lo5:.2f}-{hi95:.2f} deg"
                                            + (" (computed onboard)" if onboard else ""))
    mv = _get(d, "m_gps_mag_var")
    la, lo = _get(d, "m_gps_lat"), _get(d, "m_gps_lon")
    if mv is not None and len(mv[1]):
        after_fix = mv[0] >= la[0][0] if la is not None and len(la[0]) else np.ones(len(mv[0]), bool)
        vals = mv[1][after_fix] if after_fix.any() else mv[1]
        if np.all(np.abs(vals) <= np.pi):
            out["declination_deg"] = repr(float(-np.degrees(np.median(vals))))
            out["declination_source"] = "-m_gps_mag_var (Slocum: positive west), the glider's GPS table"
    if la is not None and lo is not None and len(la[0]) and len(la[0]) == len(lo[0]):  # damaged: differ
        ok = (np.abs(la[1]) <= 90) & (np.abs(lo[1]) <= 180)
        if ok.any():
            from gins import geomag

            k = int(np.flatnonzero(ok)[0])
            try:
                date = dt.datetime.fromtimestamp(float(la[0][k]), dt.UTC).replace(tzinfo=None)
                igrf = geomag.declination_deg(geomag.field_enu(float(la[1][k]), float(lo[1][k]), 0.0, date))
            except (InputError, ValueError, OverflowError, OSError):
                igrf = None
            if igrf is not None and np.isfinite(igrf):
                out["declination_igrf_deg"] = repr(round(igrf, 3))
                if "declination_deg" in out and abs(float(out["declination_deg"]) - igrf) > DECLINATION_CHECK_DEG:
                    problems.append(f"{path}: the glider's declination ({float(out['declination_deg']):+.2f} deg, "
                                    f"-m_gps_mag_var) and IGRF-14's at its first fix ({igrf:+.2f} deg) differ by "
                                    f"{abs(float(out['declination_deg']) - igrf):.1f} deg")
    return out
