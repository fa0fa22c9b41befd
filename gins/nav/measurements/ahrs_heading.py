"""Heading from an AHRS orientation (the vehicle's own attitude estimate: a ROS ``sensor_msgs/Imu``
orientation, an autopilot's attitude) against the INS heading, for logs without a magnetometer.

z = psi_ref [rad] (1): the ``ahrs`` stream's heading, plus the declination when its
``heading_reference`` is ``magnetic`` (a true heading either way). Innovation psi_ins - psi_ref,
wrapped to +-pi; H is the heading row of the Euler Jacobian in the phi-angle error
(docs/navigation.md#the-euler-jacobian): heading depends on all three phi components.

Chosen by ``--heading-aiding`` (``gins.nav.heading_aiding``: never beside the magnetometer heading, an
AHRS heading is mostly that magnetometer and both would count it twice), at most one a second: the
first valid heading of each whole second of the stamps (an AHRS heading error is correlated over
seconds: at 30 Hz as white noise it would weigh 30 times what it knows). The filter's input keeps
only those rows of the ``ahrs`` stream (``thin_rows``, as it reads the log a batch at a time), so a
long log costs one row a second. Noise: ``--heading-std``, else the profile's ``[aiding]
ahrs_heading_std_deg``, else ``AHRS_HEADING_STD_DEG``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from gins.kernels import inline
from gins.nav.attitude import euler_jacobian, euler_of
from gins.nav.measurements.base import MeasurementModel, Measurements, diag_R
from gins.nav.mechanization import quat_to_dcm
from gins.nav.state import ATT
from gins.units import DEG, NS

if TYPE_CHECKING:
    import pandas as pd

CODE = 5
AHRS_HEADING_STD_DEG = 2.0   # a MEMS AHRS's datasheet heading accuracy (1-3 deg)


@inline
def innovation(x, dx, ln, le, n, z, Rz, mp):
    C = quat_to_dcm(x[ln[ATT]:ln[ATT] + 4])
    psi, _, _ = euler_of(C)
    J = euler_jacobian(C)
    H = np.zeros((3, n))
    a = le[ATT]
    for i in range(3):   # by element: a slice assignment compiles a shape check (``process.ins.core_into``)
        H[0, a + i] = J[0, i]
    y = np.zeros(3)
    y[0] = (psi - z[0] + np.pi) % (2 * np.pi) - np.pi
    return y, H, 1, Rz


def thin(t: np.ndarray) -> np.ndarray:
    """Indices of the first of the stamps t [ns] (in time order) in each whole second (``t // NS``):
    at most one a second, the same rows whichever pieces the stamps come in."""
    t = np.asarray(t, dtype=np.int64)
    if not len(t):
        return np.zeros(0, dtype=np.int64)
    sec = t // NS
    return np.flatnonzero(np.r_[True, sec[1:] != sec[:-1]])


def thin_rows(df: pd.DataFrame, last_second: int | None = None) -> tuple[pd.DataFrame, int | None]:
    """The rows of an ``ahrs`` batch (t [ns], heading [deg]) the measurement reads: a finite heading,
    the first of its whole second, in a second after ``last_second`` (the previous batch's last kept
    one; stamps in time order). Returns (rows, the last kept second)."""
    df = df[["t", "heading"]] if "heading" in df.columns else df[["t"]].iloc[:0]
    df = df[np.isfinite(df["heading"].to_numpy(dtype=float))] if "heading" in df.columns else df
    t = df["t"].to_numpy(dtype=np.int64)
    keep = thin(t)
    if last_second is not None and len(keep):
        keep = keep[t[keep] // NS > last_second]
    out = df.iloc[keep]
    return out, (int(out["t"].iloc[-1]) // NS if len(out) else last_second)


def true_heading(lg, declination: float) -> tuple[np.ndarray, np.ndarray]:
    """(t [ns], true heading [rad]) of the ``ahrs`` stream's finite headings: plus the declination
    [rad, east +] when its ``heading_reference`` is ``magnetic``, as it is when ``true``."""
    if "ahrs" not in lg.streams or "heading" not in lg["ahrs"].columns:
        return np.zeros(0, np.int64), np.zeros(0)
    a = lg["ahrs"]
    t = a["t"].to_numpy(dtype=np.int64)
    psi = np.radians(a["heading"].to_numpy(dtype=float))
    if lg.stream_meta.get("ahrs", {}).get("heading_reference", "true") == "magnetic":
        psi = psi + declination
    ok = np.isfinite(psi)
    return t[ok], psi[ok]


def std_deg(opts, aid: dict) -> tuple[float, str]:
    """The measurement's std [deg] and where it comes from: the option, the profile, the default."""
    if getattr(opts, "heading_std_deg", None) is not None:
        return float(opts.heading_std_deg), "--heading-std"
    if "ahrs_heading_std_deg" in aid:
        return float(aid["ahrs_heading_std_deg"]), "profile [aiding] ahrs_heading_std_deg"
    return AHRS_HEADING_STD_DEG, "default (a MEMS AHRS's datasheet accuracy)"


class AhrsHeading(MeasurementModel):
    name, dof, blocks, code = "ahrs_heading", 1, ("ATT",), CODE

    def prepare(self, aiding) -> Measurements | None:
        t, psi = true_heading(aiding.log, aiding.declination)
        keep = thin(t)
        if not len(keep):
            return None
        std = std_deg(aiding.opts, aiding.aid)[0] * DEG
        return Measurements.of(t[keep], psi[keep, None], diag_R(np.full((len(keep), 1), std**2)))
