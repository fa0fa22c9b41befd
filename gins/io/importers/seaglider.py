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
import os
import warnings

import numpy as np
import pandas as pd

from gins import frames
from gins.errors import InputError
from gins.io.streams import Log
from gins.units import NS, P_ATM

REQUIRED = ["time", "eng_mag_x", "eng_mag_y", "eng_mag_z", "eng_pitchAng", "eng_rollAng", "eng_head"]


def _ns(t) -> np.ndarray:
    return np.round(np.asarray(t, dtype=float) * NS).astype(np.int64)


def read_dive(path: str | os.PathLike) -> Log:
    """One basestation dive file as a Log (clear errors for a file that lacks what is needed)."""
    from scipy.io import netcdf_file

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError(f"{path}: no such file")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            nc = netcdf_file(path, "r", mmap=False)
    except (TypeError, ValueError, OSError) as exc:
        raise InputError(f"{path}: not a netCDF-3 Seaglider file ({exc})") from None
    with nc:
        v = nc.variables
        missing = [k for k in REQUIRED if k not in v]
        if missing:
            raise InputError(f"{path}: not a Seaglider dive with magnetometer data: lacks {', '.join(missing)}")

        def arr(name):
            return np.array(v[name].data, dtype=float)

        t = _ns(arr("time"))
        if len(arr("eng_mag_x")) != len(t):
            raise InputError(f"{path}: eng_mag_* and time have different lengths")
        lg = Log(source=path)
        # FRD (x fwd, y stbd, z down) counts -> FLU
        lg.add("mag", pd.DataFrame({"t": t, "mag_x": arr("eng_mag_x"), "mag_y": -arr("eng_mag_y"),
                                    "mag_z": -arr("eng_mag_z")}),
               units=json.dumps({f"mag_{a}": "counts" for a in "xyz"}), frame_id="seaglider_mag")
        var = float(v["magnetic_variation"].data) if "magnetic_variation" in v else 0.0
        head = frames.wrap_360(arr("eng_head") + var)
        pitch, roll = arr("eng_pitchAng"), arr("eng_rollAng")
        q = frames.euler_to_quat(np.radians(head), np.radians(pitch), np.radians(roll))
        lg.add("ahrs", pd.DataFrame({"t": t, "heading": head, "pitch": pitch, "roll": roll,
                                     "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3]}),
               source="eng_head + magnetic_variation (the onboard compass)")
        if "depth" in v:
            d = arr("depth")
            p = arr("pressure") * 1e4 + P_ATM if "pressure" in v else P_ATM + d * 1025 * 9.80665
            lg.add("depth", pd.DataFrame({"t": t, "depth": d, "pressure": p}))
        if "log_gps_time" in v:
            k = len(arr("log_gps_time"))
            lg.add("gps", pd.DataFrame({"t": _ns(arr("log_gps_time")), "lat": arr("log_gps_lat"),
                                        "lon": arr("log_gps_lon"), "alt": np.zeros(k),
                                        "fix": np.zeros(k, np.int8), "h_std": np.full(k, np.nan),
                                        "v_std": np.full(k, np.nan)}))
        if "ctd_time" in v and "speed_gsm" in v:
            lg.add("speed", pd.DataFrame({"t": _ns(arr("ctd_time")), "speed": arr("speed_gsm") / 100.0}),
                   source="basestation flight model (speed_gsm)")
        if "ctd_time" in v and "latitude" in v and "longitude" in v:
            lg.add("dr", pd.DataFrame({"t": _ns(arr("ctd_time")), "lat": arr("latitude"), "lon": arr("longitude")}),
                   source="basestation dead reckoning")
        lg.meta["declination_deg"] = repr(var)
        lg.meta["import.source"] = "seaglider basestation netCDF"
        lg.meta["import.files"] = json.dumps([os.path.basename(path)])
        for key in ("depth_avg_curr_east", "depth_avg_curr_north"):
            if key in v:
                lg.meta[f"seaglider.{key}"] = repr(float(v[key].data))
    for name, df in lg.streams.items():
        lg.streams[name] = df[np.isfinite(df.drop(columns="t").to_numpy(dtype=float)).all(axis=1)
                              | (name == "gps")].reset_index(drop=True)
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
