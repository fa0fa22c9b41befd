"""``calibrate allan`` as a library call: a static log -> noise constants of six axes."""

from __future__ import annotations

import datetime as dt
import hashlib
import logging
import os

import numpy as np

from gins import __version__
from gins.calib import allan, bench
from gins.errors import InputError
from gins.io.streams import Log
from gins.units import ACCEL_BIAS, ACCEL_RRW, ACCEL_VRW, GYRO_ARW, GYRO_BIAS, GYRO_RRW, NS

log = logging.getLogger(__name__)

AXES = "xyz"
SENSORS = {"gyro": ("gyro", "rad/s"), "accel": ("accel", "m/s^2")}


def calibrate(lg: Log, stream: str = "imu", skip_s: float = 0.0, taus_per_decade: int = 10,
              segment: str = "all", level: float = 0.95) -> dict:
    """Fit the constants (docs/sensor-models.md#imu-error-model) of every axis of a static IMU log.

    Returns a dict (SI units) with ``gyro``/``accel`` -> axis -> fit, ``taus``,
    ``avar`` per sensor and axis, the checks, ``sample_rate_hz`` and ``duration_s``.
    """
    lg.require([stream], "calibrate allan")
    df = lg[stream]
    return calibrate_columns({c: df[c].to_numpy() for c in df.columns}, lg.source or "log", stream, skip_s,
                             taus_per_decade, segment, level)


def _axes(columns: dict[str, np.ndarray], cols: list[str]) -> np.ndarray:
    """(n, 6) float64 of the named columns, column-major: each axis contiguous, one copy of each."""
    y = np.empty((len(cols), len(columns["t"]))).T
    for j, c in enumerate(cols):
        y[:, j] = columns[c]
    return y


def calibrate_columns(columns: dict[str, np.ndarray], src: str, stream: str = "imu", skip_s: float = 0.0,
                      taus_per_decade: int = 10, segment: str = "all", level: float = 0.95) -> dict:
    """``calibrate`` on one stream's numpy columns (``t`` [int64 ns], ``gyro_*`` [rad/s],
    ``accel_*`` [m/s^2]), as ``gins.io.read_columns`` gives them; ``src`` names the log in errors."""
    cols = [f"{s}_{a}" for s in ("gyro", "accel") for a in AXES]
    missing = [c for c in cols if c not in columns]
    if missing:
        raise InputError(f"{src}: stream {stream!r} lacks columns {', '.join(missing)}")
    t = columns["t"]
    y = _axes(columns, cols)
    if skip_s > 0:
        keep = t >= t[0] + int(skip_s * NS)
        t, y = t[keep], y[keep]
    if segment == "longest":
        seg = bench.longest_segment(t)
        if seg.stop - seg.start < len(t):
            log.warning("%s: using the longest clean segment, %d of %d samples", src, seg.stop - seg.start, len(t))
        t, y = t[seg], y[seg]
    bad = ~np.isfinite(y).all(axis=1)
    if bad.any():
        raise InputError(f"{src}: {int(bad.sum())} IMU samples hold NaN or infinite values")
    timing = bench.check_sampling(t, src)
    tau0 = timing["median_dt_s"]
    duration = bench.check_duration(t, src)
    static = bench.check_static(y[:, :3], y[:, 3:], tau0, src)
    ms = allan.cluster_sizes(len(y), taus_per_decade)
    taus = ms * tau0
    av = allan.oavar(y, tau0, ms)
    edf = allan.edf_simple(len(y) + 1, ms, 0.0)
    out: dict = {"sample_rate_hz": 1 / tau0, "duration_s": duration, "n_samples": int(len(y)),
                 "taus": taus, "checks": {"timing": {k: timing[k] for k in ("jitter_s", "rate_hz", "count")},
                                          "static": static},
                 "warnings": []}
    for j, (sensor, axis) in enumerate((s, a) for s in ("gyro", "accel") for a in AXES):
        fit = allan.fit_axis(taus, av[:, j], len(y), tau0, level=level)
        out.setdefault(sensor, {})[axis] = fit.as_dict()
        out.setdefault("_fits", {}).setdefault(sensor, {})[axis] = fit
        out.setdefault("avar", {}).setdefault(sensor, {})[axis] = av[:, j]
        if np.isfinite(fit.T) and duration < 100 * fit.T:
            out["warnings"].append(f"{sensor} {axis}: log of {duration:.0f} s is shorter than 100 T "
                                   f"(T = {fit.T:.0f} s): T and K1 are loosely determined")
    out["edf_white"] = edf
    return out


def file_sha256(path: str) -> str | None:
    if not path or not os.path.isfile(path):
        return None
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def profile_section(result: dict, source: str | None) -> dict:
    """The profile sections ``calibrate allan`` writes (merged into an existing profile)."""
    imu = {}
    for sensor in ("gyro", "accel"):
        fits = result[sensor]
        imu[sensor] = {k: [float(fits[a][k]) for a in AXES] for k in ("T", "K1", "K2", "K3")}
    return {
        "meta": {"kind": "estimated"},
        "imu": imu,
        "provenance": {"allan": {
            "input": str(source), "input_sha256": file_sha256(source) or "",
            "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "tool": f"gins {__version__} calibrate allan",
            "duration_s": result["duration_s"], "sample_rate_hz": result["sample_rate_hz"],
            "fit_cost": {s: [result[s][a]["fit_cost"] for a in AXES] for s in ("gyro", "accel")},
            "ci_level": 0.95,
        }},
    }


def datasheet_table(result: dict) -> str:
    """The fitted constants in SI and datasheet units, as text."""
    lines = []
    units = {"gyro": (GYRO_ARW, GYRO_BIAS, GYRO_RRW, "rad/s"), "accel": (ACCEL_VRW, ACCEL_BIAS, ACCEL_RRW, "m/s^2")}
    for sensor in ("gyro", "accel"):
        arw, bias, rrw, u = units[sensor]
        lines.append(f"{sensor}:  (95% intervals; SI: K3 {u}/sqrt(Hz), K2 {u}/sqrt(s), K1 {u}*sqrt(s), T s)")
        lines.append(f"  {'axis':<4} {'K3 (white)':>24} {'K1 (Gauss-Markov)':>26} {'T [s]':>22} "
                     f"{'K2 (random walk)':>24}")
        for a in AXES:
            f = result[sensor][a]
            ci = f["ci"]
            lines.append(f"  {a:<4} {f['K3']:>10.4g} [{ci['K3'][0]:.3g},{ci['K3'][1]:.3g}] "
                         f"{f['K1']:>10.4g} [{ci['K1'][0]:.3g},{ci['K1'][1]:.3g}] "
                         f"{f['T']:>8.1f} [{ci['T'][0]:.0f},{ci['T'][1]:.0f}] "
                         f"{f['K2']:>10.4g} [{ci['K2'][0]:.2g},{ci['K2'][1]:.2g}]")
        lines.append(f"  datasheet units: white {arw[1]}, bias instability (sigma_GM, IEEE B) {bias[1]}, "
                     f"random walk {rrw[1]}")
        for a in AXES:
            f = result[sensor][a]
            ie = f["ieee952"]
            k_ie = f"{ie['K'] * rrw[0]:.3g}" if ie["K"] is not None else "-"
            n_ie = f"{ie['N'] * arw[0]:.4g}" if ie["N"] is not None else "-"
            lines.append(f"  {a:<4} fit: {f['K3'] * arw[0]:.4g}  {f['sigma_gm'] * bias[0]:.3g}  "
                         f"{f['K2'] * rrw[0]:.3g}   IEEE-952: N {n_ie}  B {ie['B'] * bias[0]:.3g} "
                         f"(at {ie['B_tau']:.0f} s)  K {k_ie}")
    return "\n".join(lines)
