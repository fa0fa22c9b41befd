"""Depth from the pressure sensor as a height measurement: z = -depth [m]; y = h_ins - z."""

from __future__ import annotations

import numpy as np

from gins.kernels import inline
from gins.nav.measurements.base import MeasurementModel, Measurements, diag_R
from gins.nav.state import POS

CODE = 3


@inline
def innovation(x, dx, ln, le, n, z, Rz, mp):
    y = np.zeros(3)
    y[0] = x[ln[POS] + 2] - z[0]
    H = np.zeros((3, n))
    H[0, le[POS] + 2] = 1.0
    return y, H, 1, Rz


class Depth(MeasurementModel):
    name, dof, blocks, code = "depth", 1, ("POS",), CODE

    def prepare(self, aiding) -> Measurements | None:
        lg = aiding.log
        if "depth" not in lg or "depth" not in lg["depth"].columns:
            return None
        dp = lg["depth"]
        d = dp["depth"].to_numpy(dtype=float)
        ok = np.isfinite(d)
        k = int(ok.sum())
        if not k:
            return None
        return Measurements.of(dp["t"].to_numpy()[ok], -d[ok, None], diag_R(np.full((k, 1), aiding.depth_std**2)))
