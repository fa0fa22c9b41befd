"""GPS position fixes: z = (lat, lon) [rad]; y = (east, north) of the INS position minus the fix [m]
(small differences on the local radii); H = +I on the east and north position errors.

R per fix from its own horizontal std (``h_std``, per axis), else the profile's ``[aiding] gps_std``.
A receiver's errors are correlated over about a minute (multipath, atmosphere): a burst of fixes
at 1 Hz does not average down as independent samples would. Each fix's variance is therefore
multiplied by 2 tau / dt (tau ``[aiding] gps_correlation_s``, dt the fix interval; at least 1,
at most the number of fixes in the burst), the white-noise equivalent of a Gauss-Markov error: the
mean of a burst longer than tau then has the variance 2 sigma^2 tau / L that a correlated error
gives, instead of sigma^2 / (L / dt), and a short burst's mean that of one fix.
"""

from __future__ import annotations

import numpy as np

from gins.kernels import inline
from gins.nav.measurements.base import MeasurementModel, Measurements, diag_R
from gins.nav.mechanization import radii
from gins.nav.state import POS

CODE = 4
DEFAULT_STD = 5.0  # m per axis, a consumer receiver in the open
DEFAULT_CORRELATION_S = 60.0


def correlation_factor(t_ns: np.ndarray, tau: float, burst_gap_s: float = 60.0) -> np.ndarray:
    """The variance factor of each fix: 2 tau / dt, capped by the number of fixes in its burst (a
    burst shorter than tau has a mean no better than one fix: variance sigma^2, not more), >= 1."""
    if len(t_ns) < 2:
        return np.ones(len(t_ns))
    dt = np.diff(t_ns) / 1e9
    gap = np.minimum(np.concatenate([dt[:1], dt]), np.concatenate([dt, dt[-1:]]))
    burst = np.concatenate([[0], np.cumsum(dt > burst_gap_s)])
    count = np.bincount(burst)[burst]
    return np.clip(np.minimum(2.0 * tau / np.maximum(gap, 1e-3), count), 1.0, None)


@inline
def innovation(x, dx, ln, le, n, z, Rz, mp):
    p = ln[POS]
    lat, lon, h = x[p], x[p + 1], x[p + 2]
    rn, re = radii(lat)
    y = np.zeros(3)
    dlon = (lon - z[1] + np.pi) % (2 * np.pi) - np.pi
    y[0] = dlon * (re + h) * np.cos(lat)
    y[1] = (lat - z[0]) * (rn + h)
    H = np.zeros((3, n))
    H[0, le[POS]] = 1.0
    H[1, le[POS] + 1] = 1.0
    return y, H, 2, Rz


class GpsPosition(MeasurementModel):
    name, dof, blocks, code = "gps", 2, ("POS",), CODE

    def prepare(self, aiding) -> Measurements | None:
        g = aiding.gps_aiding_fixes()
        if g is None or not len(g):
            return None
        std = np.full(len(g), float(aiding.aid.get("gps_std", DEFAULT_STD)))
        if "h_std" in g.columns:
            own = g["h_std"].to_numpy(dtype=float)
            std = np.where(np.isfinite(own) & (own > 0), own, std)
        t = g["t"].to_numpy()
        tau = float(aiding.aid.get("gps_correlation_s", DEFAULT_CORRELATION_S))
        std = std * np.sqrt(correlation_factor(t, tau))
        z = np.radians(g[["lat", "lon"]].to_numpy(dtype=float))
        return Measurements.of(g["t"].to_numpy(), z, diag_R(np.stack([std**2, std**2], -1)))
