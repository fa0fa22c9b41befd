"""Seaglider basestation netCDF dives (``pNNNDDDD.nc``) -> gins streams.

What the files hold and what we make of it (checked on SG167, see
``tests/calib/test_mag_real.py``):

- ``eng_mag_x/y/z``: raw magnetometer counts, axes x forward, y starboard, z
  down (FRD); written as the ``mag`` stream in FLU (y and z negated), units
  ``counts`` (the calibration's W maps counts to tesla);
- ``eng_pitchAng`` (bow up positive) and ``eng_rollAng`` (starboard down
  positive), ``eng_head`` the compass's *magnetic* heading: the ``ahrs`` stream
  holds the true heading ``eng_head + magnetic_variation``;
- ``depth`` [m] and ``pressure`` [dbar, gauge] -> ``depth``;
- ``log_gps_*``: the dive's GPS fixes -> ``gps``;
- ``speed_gsm`` [cm/s], the basestation's flight-model speed through water -> ``speed``;
- ``latitude``/``longitude``: the basestation's dead-reckoned track -> ``dr``.
"""

from __future__ import annotations

import json
import logging
import os
import warnings

import numpy as np
import pandas as pd

from gins import frames
from gins.errors import InputError
from gins.io.streams import Log
from gins.units import NS, P_ATM

REQUIRED = ["time", "eng_mag_x", "eng_mag_y", "eng_mag_z", "eng_pitchAng", "eng_rollAng", "eng_head"]
MAX_TIME_S = 4e9  # stamps beyond 2096 (or before 1843) are damage, and would overflow int64 ns

log = logging.getLogger(__name__)


def _ns(t) -> np.ndarray:
    return np.round(np.asarray(t, dtype=float) * NS).astype(np.int64)


class _Vars:
    """A dive's variables, read defensively: 1-D floats, names in the errors."""

    def __init__(self, path: str, variables):
        self.path, self.v = path, variables

    def __contains__(self, name: str) -> bool:
        return name in self.v

    def __call__(self, name: str) -> np.ndarray:
        try:
            a = np.array(self.v[name].data, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InputError(f"{self.path}: variable {name} is not numeric ({exc})") from None
        if a.ndim != 1:
            raise InputError(f"{self.path}: variable {name} has shape {a.shape}; one dimension expected")
        return a

    def scalar(self, name: str, default: float) -> float:
        if name not in self.v:
            return default
        try:
            a = np.array(self.v[name].data, dtype=float).ravel()
        except (TypeError, ValueError):
            return default
        return float(a[0]) if a.size == 1 and np.isfinite(a[0]) else default

    def same_length(self, names, n: int) -> bool:
        return all(n in (None, len(self(k))) for k in names)


def _open(path: str):
    from scipy.io import netcdf_file

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return netcdf_file(path, "r", mmap=False)
    except MemoryError:
        raise InputError(f"{path}: not a readable netCDF-3 file (its header asks for more memory than "
                         "there is)") from None
    except Exception as exc:  # scipy's parser raises many types on damaged bytes
        raise InputError(f"{path}: not a readable netCDF-3 Seaglider file ({type(exc).__name__}: "
                         f"{str(exc)[:100]})") from None


def read_dive(path: str | os.PathLike) -> Log:
    """One basestation dive file as a Log (clear errors for a file that lacks what is needed).

    Samples whose time is missing or absurd are dropped with a warning naming the
    file; optional variables of the wrong length are skipped with a warning.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError(f"{path}: no such file")
    nc = _open(path)
    problems: list[str] = []
    with nc, np.errstate(all="ignore"):
        v = _Vars(path, nc.variables)
        missing = [k for k in REQUIRED if k not in v]
        if missing:
            raise InputError(f"{path}: not a Seaglider dive with magnetometer data: lacks {', '.join(missing)}")
        t_s = v("time")
        n = len(t_s)
        bad = [k for k in REQUIRED if len(v(k)) != n]
        if bad:
            raise InputError(f"{path}: {', '.join(bad)} and time have different lengths")
        ok = np.isfinite(t_s) & (np.abs(t_s) < MAX_TIME_S)
        if not ok.all():
            problems.append(f"{path}: {int((~ok).sum())} of {n} samples have no valid time; dropped")
        t = _ns(np.where(ok, t_s, 0.0))

        def add(name, cols, **meta):
            keep = cols.pop("_ok", ok)
            lg.add(name, pd.DataFrame(cols)[keep].reset_index(drop=True), **meta)

        lg = Log(source=path)
        # FRD (x fwd, y stbd, z down) counts -> FLU
        add("mag", {"t": t, "mag_x": v("eng_mag_x"), "mag_y": -v("eng_mag_y"), "mag_z": -v("eng_mag_z")},
            units=json.dumps({f"mag_{a}": "counts" for a in "xyz"}), frame_id="seaglider_mag")
        var = v.scalar("magnetic_variation", 0.0)
        head = frames.wrap_360(v("eng_head") + var)
        pitch, roll = v("eng_pitchAng"), v("eng_rollAng")
        q = frames.euler_to_quat(np.radians(head), np.radians(pitch), np.radians(roll))
        add("ahrs", {"t": t, "heading": head, "pitch": pitch, "roll": roll,
                     "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3]},
            source="eng_head + magnetic_variation (the onboard compass)")

        def optional(stream, names, length):
            if all(k in v for k in names):
                if v.same_length(names, length):
                    return True
                problems.append(f"{path}: {', '.join(names)} have lengths unlike their time's; "
                                f"stream {stream} skipped")
            return False

        if optional("depth", ["depth"], n):
            d = v("depth")
            if "pressure" in v and len(v("pressure")) == n:
                p = v("pressure") * 1e4 + P_ATM
            else:
                p = P_ATM + d * 1025 * 9.80665
            add("depth", {"t": t, "depth": d, "pressure": p})
        if "log_gps_time" in v:
            gt = v("log_gps_time")
            if optional("gps", ["log_gps_time", "log_gps_lat", "log_gps_lon"], len(gt)):
                gok = np.isfinite(gt) & (np.abs(gt) < MAX_TIME_S)
                k = len(gt)
                add("gps", {"t": _ns(np.where(gok, gt, 0.0)), "lat": v("log_gps_lat"), "lon": v("log_gps_lon"),
                            "alt": np.zeros(k), "fix": np.zeros(k, np.int8), "h_std": np.full(k, np.nan),
                            "v_std": np.full(k, np.nan), "_ok": gok})
        if "ctd_time" in v:
            ct = v("ctd_time")
            cok = np.isfinite(ct) & (np.abs(ct) < MAX_TIME_S)
            tc = _ns(np.where(cok, ct, 0.0))
            if "speed_gsm" in v and optional("speed", ["speed_gsm"], len(ct)):
                add("speed", {"t": tc, "speed": v("speed_gsm") / 100.0, "_ok": cok},
                    source="basestation flight model (speed_gsm)")
            if "latitude" in v and "longitude" in v and optional("dr", ["latitude", "longitude"], len(ct)):
                add("dr", {"t": tc, "lat": v("latitude"), "lon": v("longitude"), "_ok": cok},
                    source="basestation dead reckoning")
        lg.meta["declination_deg"] = repr(var)
        lg.meta["import.source"] = "seaglider basestation netCDF"
        lg.meta["import.files"] = json.dumps([os.path.basename(path)])
        for key in ("depth_avg_curr_east", "depth_avg_curr_north"):
            if key in v:
                lg.meta[f"seaglider.{key}"] = repr(v.scalar(key, float("nan")))
    for name, df in lg.streams.items():
        lg.streams[name] = df[np.isfinite(df.drop(columns="t").to_numpy(dtype=float)).all(axis=1)
                              | (name == "gps")].reset_index(drop=True)
    for p in problems:
        log.warning(p)
    lg.problems.extend(problems)
    return lg


def read_dives(paths) -> Log:
    """Several dives, concatenated stream by stream in time order."""
    logs = [read_dive(p) for p in paths]
    if not logs:
        raise InputError("no Seaglider files given")
    out = Log(source=",".join(str(p) for p in paths))
    for name in {n for lg in logs for n in lg.streams}:
        parts = [lg.streams[name] for lg in logs if name in lg.streams]
        df = pd.concat(parts, ignore_index=True).sort_values("t", kind="stable").reset_index(drop=True)
        meta = next(lg.stream_meta[name] for lg in logs if name in lg.streams)
        out.add(name, df, **meta)
    out.meta.update(logs[0].meta)
    out.meta["import.files"] = json.dumps([os.path.basename(str(p)) for p in paths])
    return out
