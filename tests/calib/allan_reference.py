"""An independent solver of the Allan fit's profile objective, with scipy (the landed method).

Per T: ``scipy.optimize.least_squares`` (bounded trf, tolerances 1e-15) on the log
residuals; T by ``minimize_scalar`` (bounded, on ln T); the interval ends by ``brentq``.
Same interface as ``gins.calib.allan_solver.FastProfile``; slow, for tests only.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq, least_squares, minimize_scalar

from gins.calib.allan_model import gm_shape


class ScipyProfile:
    def __init__(self, tau, target, w):
        self.tau, self.y, self.sw = tau, target, np.sqrt(w)

    def _one(self, T):
        A = np.stack([1 / self.tau, self.tau / 3, gm_shape(self.tau, T)], -1)
        # columns scaled so that each alone fits the data's median: unknowns of order one
        scale = np.median(A / self.y[:, None], axis=0)
        An = A / scale
        c0, *_ = np.linalg.lstsq(An / self.y[:, None], np.ones_like(self.y), rcond=None)
        c0 = np.clip(c0, 1e-6, None)
        sol = least_squares(lambda c: self.sw * np.log((An @ c) / self.y), c0, bounds=(0, np.inf), method="trf",
                            jac=lambda c: self.sw[:, None] * An / (An @ c)[:, None],
                            ftol=1e-15, xtol=1e-15, gtol=1e-15, max_nfev=20000)
        return float(np.sum(sol.fun**2)), sol.x / scale

    def profile(self, Ts):
        res = [self._one(T) for T in np.atleast_1d(Ts)]
        return np.array([r[0] for r in res]), np.array([r[1] for r in res])

    def minimize(self, T_lo, T_hi, T0):
        r = minimize_scalar(lambda u: self._one(np.exp(u))[0], bounds=(np.log(T_lo), np.log(T_hi)),
                            method="bounded", options={"xatol": 1e-10})
        P, c = self._one(np.exp(r.x))
        return float(np.exp(r.x)), P, c

    def crossing(self, T_in, T_out, level):
        u = brentq(lambda u: self._one(np.exp(u))[0] - level, np.log(T_in), np.log(T_out), xtol=1e-13)
        return float(np.exp(u))
