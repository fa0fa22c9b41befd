"""The sensor noise of a PX4 log's quiet part, for a calibration profile (calibration/px4-auav-x21.toml).

    python benchmarks/px4_noise.py ../shared/realdata/px4-ulog/sample.ulg [--from 7 --to 68]

Reads the log through ``gins import ulog``'s reader (FLU, tesla, each magnetometer sample once) and
prints, per axis over the window [s from the first IMU sample]: the mean and std per sample of the
gyro [rad/s], accelerometer [m/s^2] and magnetometer [T], the white-noise densities
K3 = std / sqrt(rate), the std of first differences / sqrt(2) (the white part alone) and |f|.
"""

from __future__ import annotations

import argparse

import numpy as np

from gins.io.importers.ulog import read_ulog
from gins.units import NS


def _g(v) -> str:
    return "[" + ", ".join(f"{x:.3g}" for x in v) + "]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ulog")
    ap.add_argument("--from", dest="t0", type=float, default=7.0)
    ap.add_argument("--to", dest="t1", type=float, default=68.0)
    a = ap.parse_args()
    lg = read_ulog(a.ulog)
    start = lg["imu"]["t"].iloc[0]
    for stream, cols in (("imu", ["gyro_x", "gyro_y", "gyro_z"]), ("imu", ["accel_x", "accel_y", "accel_z"]),
                         ("mag", ["mag_x", "mag_y", "mag_z"])):
        df = lg[stream]
        s = (df["t"] - start) / NS
        sel = df[(s > a.t0) & (s < a.t1)]
        x = sel[cols].to_numpy()
        rate = NS / float(np.median(np.diff(sel["t"].to_numpy())))
        sd = x.std(axis=0)
        print(f"{cols[0].split('_')[0]:6s} n {len(x):6d} rate {rate:6.1f} Hz  mean {_g(x.mean(0))}  std {_g(sd)}"
              f"  K3 {_g(sd / np.sqrt(rate))}  diff-std/sqrt2 {_g(np.diff(x, axis=0).std(0) / np.sqrt(2))}")
        if cols[0] == "accel_x":
            print(f"       |f| mean {np.linalg.norm(x, axis=1).mean():.4f} m/s^2")


if __name__ == "__main__":
    main()
