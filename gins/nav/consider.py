"""Consider parameters (Schmidt) of a glider's flight: the constants the filter does not estimate,
whose uncertainty it must still carry into the current's.

Between two surface fixes the fixes pin a dive's displacement, so the current is what the fixes
leave once the velocity through the water is subtracted; any error of that velocity goes into the
current. The filter estimates the angle of attack (``AOA``) from the depth rate when the profile
gives none, and then leaves the speed scale out (they trade off along the vertical); when the
profile gives the angle it estimates the speed scale (``SPEED_SCALE``) instead. Either way the
constant left out is absorbed through the vertical channel, and its error ends in the horizontal
speed (glide-path angle gamma, horizontal water velocity w):

- scale error k, angle estimated: the angle absorbs k (sin gamma_m = sin gamma / (1 + k)), and the
  horizontal speed reads (1 + k / cos^2 gamma) too fast: the current is off by -k w / cos^2 gamma,
  the angle of attack by k tan gamma [rad];
- angle error d, scale estimated: the scale absorbs it through the vertical (1 + k = sin gamma /
  sin gamma_m), and the horizontal speed is off by d / (sin gamma cos gamma).

``DiveFlight`` accumulates over each dive's underwater rows the means these need; ``Consider`` turns
them into stds added in quadrature to the current's (the DAC table, and the smoothed solution's
``current_*_std`` and ``aoa_std``). The sensitivities are first order; gamma is clipped to
[``GAMMA_MIN_DEG``, ``GAMMA_MAX_DEG``] (near an inflection the glide angle is not defined).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import pandas as pd

GAMMA_MIN_DEG = 10.0
GAMMA_MAX_DEG = 60.0
CURRENT_COLS = ("current_e", "current_n", "current_e_std", "current_n_std")


def glide_sensitivities(w_h: np.ndarray, v_u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per row: (1 / cos^2 gamma, 1 / (sin gamma cos gamma), tan gamma) of the glide path whose
    horizontal water velocity is ``w_h`` (n, 2) [m/s] and vertical velocity ``v_u`` (n,) [m/s]."""
    h = np.hypot(w_h[:, 0], w_h[:, 1])
    lo, hi = np.tan(np.radians(GAMMA_MIN_DEG)), np.tan(np.radians(GAMMA_MAX_DEG))
    with np.errstate(divide="ignore", invalid="ignore"):
        tan_g = np.clip(np.abs(v_u) / h, lo, hi)
    tan_g = np.where(np.isfinite(tan_g), tan_g, lo)
    sec2 = 1.0 + tan_g ** 2
    return sec2, sec2 / tan_g, tan_g


class DiveFlight:
    """Over each dive's underwater rows of the forward solution: the mean current and its std, the
    mean of w / cos^2 gamma and of w / (sin gamma cos gamma) (east, north) and of tan gamma; and the
    forward current at the first row at or after the dive's last fix (``t_end``: the filter has then
    seen the surfacing fix). The chunks come in time order: a dive's rows not yet summed (fewer than
    ``BLOCK``) are held until the first chunk past its end, so that what is held does not grow with
    the number of dives."""

    BLOCK = 4096   # rows: sums are made a fixed block of a dive's rows at a time, so that they do not
    # depend much on how the solution is cut into chunks (1.6e-14 relative at 1-row chunks)

    def __init__(self, dvs):
        self.dvs = dvs
        k = len(dvs)
        self._sum = np.zeros((k, 9))
        self._n = np.zeros((k, 9), dtype=np.int64)
        self._pending: list[list[np.ndarray]] = [[] for _ in range(k)]
        self.after = np.full((k, 4), np.nan)

    def _add(self, i: int, v: np.ndarray, final: bool = False) -> None:
        rows = np.concatenate([*self._pending[i], v]) if self._pending[i] else v
        cut = len(rows) if final else len(rows) - len(rows) % self.BLOCK
        for a in range(0, cut, self.BLOCK):
            blk = rows[a:min(a + self.BLOCK, cut)]
            self._sum[i] += np.nansum(blk, axis=0)
            self._n[i] += (~np.isnan(blk)).sum(axis=0)
        # a copy (in the layout of the view: the sums take the same loops, to the bit): a view would
        # keep the chunk it came from alive, a chunk for every dive of the log
        self._pending[i] = [rows[cut:].copy(order="K")] if cut < len(rows) else []

    @property
    def sum(self) -> np.ndarray:
        self._flush()
        return self._sum

    @property
    def n(self) -> np.ndarray:
        self._flush()
        return self._n

    def _flush(self) -> None:
        for i in range(len(self.dvs)):
            if self._pending[i]:
                self._add(i, np.zeros((0, 9)), final=True)

    def feed(self, df: pd.DataFrame | dict[str, np.ndarray]) -> None:
        """A chunk of the forward solution (a DataFrame, or ``solution_columns``' arrays)."""
        tn = _col(df, "t")
        for i, d in enumerate(self.dvs):
            sel = (tn >= d.t_down) & (tn <= d.t_up)
            if sel.any():   # NaN skipped, as pandas' mean does
                cur = _rows(df, CURRENT_COLS, sel)
                w = _rows(df, ("v_e", "v_n"), sel) - cur[:, :2]
                sec2, f_aoa, tan_g = glide_sensitivities(w, _col(df, "v_u")[sel])
                self._add(i, np.column_stack([cur, w * sec2[:, None], w * f_aoa[:, None], tan_g]))
            if self._pending[i] and len(tn) and tn[-1] > d.t_up:
                # past the dive (the chunks come in time order): its last rows summed now, as the
                # flush at the end would sum them, so that nothing is held for a finished dive
                self._add(i, np.zeros((0, 9)), final=True)
            if np.isnan(self.after[i, 0]):
                at = np.flatnonzero(tn >= d.t_end)
                if len(at) and d.t_end > d.t_up:
                    self.after[i] = np.array([_col(df, c)[at[0]] for c in CURRENT_COLS], dtype=float)

    def _mean(self, cols: slice) -> np.ndarray:
        return np.where(self.n[:, cols] > 0, self.sum[:, cols] / np.maximum(self.n[:, cols], 1), np.nan)

    def mean_current(self) -> tuple[np.ndarray, np.ndarray]:
        """(k, 2) the mean forward current and (k, 2) the mean of its std over each dive."""
        m = self._mean(slice(0, 4))
        return m[:, :2], m[:, 2:]

    def current_after(self) -> tuple[np.ndarray, np.ndarray]:
        """(k, 2) the forward current and its std once the surfacing fix is in (NaN without one)."""
        return self.after[:, :2], self.after[:, 2:]


@dataclass(frozen=True)
class Consider:
    """The unestimated flight constants' stds: the speed scale [-] and the angle of attack [rad]
    (0 for a constant the state estimates)."""

    scale_std: float = 0.0
    aoa_std: float = 0.0

    def current_std(self, fl: DiveFlight) -> np.ndarray:
        """(k, 2) [m/s] the std each dive's current gains from the constants left out."""
        sc = np.abs(fl._mean(slice(4, 6))) * self.scale_std
        an = np.abs(fl._mean(slice(6, 8))) * self.aoa_std
        return np.nan_to_num(np.hypot(sc, an))

    def aoa_std_gain(self, fl: DiveFlight) -> float:
        """[rad] the std an estimated angle of attack gains from the speed scale left out (the
        largest over the dives: one angle for the log)."""
        tan_g = fl._mean(slice(8, 9))[:, 0]
        return float(np.nanmax(tan_g, initial=0.0)) * self.scale_std

    def widen(self, df: pd.DataFrame | dict[str, np.ndarray], fl: DiveFlight) -> None:
        """Add the consider stds to a solution chunk's ``current_*_std`` (each row by the dive it is
        in; rows outside the dives by the largest of them) and ``aoa_std`` [deg], in place."""
        if not (self.scale_std or self.aoa_std) or not len(fl.dvs):
            return
        per_dive = self.current_std(fl)
        tn = _col(df, "t")
        rows = np.tile(per_dive.max(axis=0), (len(tn), 1))
        for i, d in enumerate(fl.dvs):
            sel = (tn >= d.t_down) & (tn <= d.t_up)
            rows[sel] = per_dive[i]
        for j, c in enumerate(("current_e_std", "current_n_std")):
            if c in df:
                df[c] = np.hypot(np.ascontiguousarray(_col(df, c)), rows[:, j])
        if "aoa_std" in df:
            df["aoa_std"] = np.hypot(np.ascontiguousarray(_col(df, "aoa_std")), np.degrees(self.aoa_std_gain(fl)))


def _col(df, name: str) -> np.ndarray:
    """A column of a DataFrame or of a mapping of column arrays, as a numpy array."""
    return np.asarray(df[name])


def _rows(df, names, sel) -> np.ndarray:
    """(k, len(names)) the rows ``sel`` of the columns ``names``, laid out as a DataFrame's
    ``df.loc[sel, names].to_numpy()`` is (Fortran order): ``np.hypot`` of a contiguous column
    takes numpy's SIMD loop, whose last bit can differ from the strided loop's."""
    return np.stack([_col(df, c)[sel] for c in names], axis=0).T
