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

    def profile(self, Ts, c0=None):
        res = [self._one(T) for T in np.atleast_1d(Ts)]
        return np.array([r[0] for r in res]), np.array([r[1] for r in res])

    def minimize(self, T_lo, T_hi, T0):
        # the minimum of P is flat: locate it as the root of a central difference of P
        # (values alone fix it only to ~sqrt(eps)); bounded Brent where P' does not change sign
        def dP(u, h=1e-4):
            return (self._one(np.exp(u + h))[0] - self._one(np.exp(u - h))[0]) / (2 * h)

        a, b = np.log(T_lo), np.log(T_hi)
        if dP(a) < 0 < dP(b):
            u = brentq(dP, a, b, xtol=1e-13)
        else:
            u = minimize_scalar(lambda u: self._one(np.exp(u))[0], bounds=(a, b), method="bounded",
                                options={"xatol": 1e-10}).x
        P, c = self._one(np.exp(u))
        return float(np.exp(u)), P, c

    def crossing(self, T_in, T_out, level):
        u = brentq(lambda u: self._one(np.exp(u))[0] - level, np.log(T_in), np.log(T_out), xtol=1e-13)
        return float(np.exp(u))
