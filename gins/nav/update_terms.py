"""Each update's innovation covariance S = H P- H^T + R, term by term, from the smoother's records.

(Gated updates too: they leave P as it was, and their y and S are those the gate judged.)

The engine keeps, per measurement, its innovation y, its NIS and whether it was used; the
smoother's records keep, per aiding epoch (measurements of one time), the covariance P- before
the epoch's first update and the nominal state after its last. ``Collector`` turns them, a chunk
at a time (``gins.nav.windows.Chunk``), into the terms of each used or gated update of the kinds asked
for: y, H P- H^T and R, with H and R from the measurement model's own ``innovation`` (at the
epoch's updated nominal state; a first-order difference from the state the update saw) and P- that
of the update itself: within an epoch the updates before it (a tilt follows the magnetometer
heading of its stamp) are applied to the record's P- in their order, P <- P - K S K^T. An epoch
with an update used after a gating recovery (whose inflation is in the record's P-, not in the
covariance the updates before it saw) is left out.

What uses it: ``gins.calib.aiding`` (covariance matching of the tilt allowance and the DR
direction noise) and ``benchmarks/consistency_terms.py`` (the NIS by component); the filter keeps
the terms when ``Options.keep_updates`` names the kinds (``NavResult.updates``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gins import kernels
from gins.nav.measurements import BY_NAME, innovation
from gins.nav.measurements.base import Z_WIDTH
from gins.nav.state import ATT, ERR_DIM


@dataclass
class UpdateTerms:
    """The updates (used and gated) of one measurement kind, in time order (k of them, dimension d).

    t : (k,) [s from the log's first IMU sample]
    y : (k, d) innovations, as the kernel computed them
    HPH : (k, d, d) H P- H^T, the state's part of S
    R : (k, d, d) the measurement noise the update used
    H : (k, d, n) the Jacobians (the error state's layout ``le``)
    z : (k, Z_WIDTH) the measurements' values (``gins.nav.measurements.base``)
    nis : (k,) the kernel's NIS (y^T S^-1 y with its own S)
    le : the error state's block offsets
    used : (k,) bool, the update was used (else gated: rejected by the chi-square gate; its y and S
        are those it was judged by)
    """

    t: np.ndarray
    y: np.ndarray
    HPH: np.ndarray
    R: np.ndarray
    H: np.ndarray
    z: np.ndarray
    nis: np.ndarray
    le: np.ndarray
    used: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.used is None:
            self.used = np.ones(len(self.t), dtype=bool)

    def select(self, mask: np.ndarray) -> UpdateTerms:
        """The updates where ``mask`` (k,) holds."""
        return UpdateTerms(self.t[mask], self.y[mask], self.HPH[mask], self.R[mask], self.H[mask], self.z[mask],
                           self.nis[mask], self.le, self.used[mask])

    @property
    def S(self) -> np.ndarray:
        """(k, d, d) the innovation covariance H P- H^T + R."""
        return self.HPH + self.R

    def recomputed_nis(self) -> np.ndarray:
        """(k,) y^T S^-1 y with the recomputed S (equal to ``nis`` where the recomputation is exact)."""
        if not len(self.t):
            return np.zeros(0)
        return np.einsum("ki,ki->k", self.y, np.linalg.solve(self.S, self.y[..., None])[..., 0])


class Collector:
    """The terms of the used and the gated updates of ``kinds`` (names), fed the engine's chunks in order.

    ``ln, le`` the state layout's offsets, ``mp`` the run's measurement parameters (kf-rk4's open
    loop: H at the free INS's state, as its kernel takes it)."""

    def __init__(self, kinds, ln: np.ndarray, le: np.ndarray, mp: np.ndarray) -> None:
        self.codes = {BY_NAME[k].code: k for k in kinds}
        self.ln, self.le, self.mp = ln, le, mp
        self._rows: dict[str, list] = {k: [] for k in kinds}
        self._innovation = kernels.python(innovation)   # Python: nothing compiled for a diagnostic
        self.skipped_epochs = 0   # epochs left out (a recovery in them)

    def feed(self, ch) -> None:
        """A chunk's updates of the wanted kinds (``ch.hist`` must hold the smoother's records)."""
        h_t, h_Pm, h_x = ch.hist[0], ch.hist[2], ch.hist[5]
        if not len(h_t):
            return
        want = np.isin(ch.m_kind, list(self.codes)) & (ch.m_acc >= 0)
        if not want.any():
            return
        e_of = np.searchsorted(h_t, ch.m_t)
        e_of = np.where((e_of < len(h_t)) & (h_t[np.minimum(e_of, len(h_t) - 1)] == ch.m_t), e_of, -1)
        for e in np.unique(e_of[want]):
            if e < 0:
                continue
            js = np.flatnonzero(e_of == e)
            if (ch.m_acc[js] == 2).any():
                self.skipped_epochs += 1
                continue
            P = np.array(h_Pm[e], dtype=float)
            x = np.ascontiguousarray(h_x[e], dtype=float)
            n = len(P)
            for j in js:
                if ch.m_acc[j] < 0 or (ch.m_acc[j] == 0 and int(ch.m_kind[j]) not in self.codes):
                    continue   # not met, or gated and not wanted: P unchanged
                kind = int(ch.m_kind[j])
                _, H, dim, R = self._innovation(kind, x, np.zeros(n), self.ln, self.le, n,
                                                np.ascontiguousarray(ch.m_z[j], dtype=float),
                                                np.ascontiguousarray(ch.m_R[j], dtype=float), self.mp)
                H, R = np.asarray(H)[:dim], np.asarray(R)[:dim, :dim]
                PHt = P @ H.T
                HPH = H @ PHt
                if kind in self.codes:
                    self._rows[self.codes[kind]].append((ch.m_t[j], ch.m_innov[j, :dim].copy(), HPH, R.copy(),
                                                         H.copy(), ch.m_z[j].copy(), ch.m_nis[j], ch.m_acc[j] > 0))
                if ch.m_acc[j] == 0:
                    continue   # gated: P unchanged
                K = np.linalg.solve(HPH + R, PHt.T).T
                P = P - K @ (HPH + R) @ K.T
                P = 0.5 * (P + P.T)

    def result(self) -> dict[str, UpdateTerms]:
        """{kind name: UpdateTerms} of every kind asked for (empty ones included)."""
        out = {}
        for name, rows in self._rows.items():
            d = BY_NAME[name].dof
            if rows:
                t, y, HPH, R, H, z, nis, used = (np.array(c) for c in zip(*rows, strict=True))
            else:
                n = int(max((self.le + ERR_DIM)[self.le >= 0].max(initial=0), 0))   # the error state's size
                t, y, HPH, R, H = np.zeros(0), np.zeros((0, d)), np.zeros((0, d, d)), np.zeros((0, d, d)), \
                    np.zeros((0, d, n))
                z, nis, used = np.zeros((0, Z_WIDTH)), np.zeros(0), np.zeros(0, dtype=bool)
            out[name] = UpdateTerms(t, y, HPH, R, H, z, nis, np.array(self.le), used)
        return out


def path_frame(H: np.ndarray, le) -> tuple[np.ndarray, np.ndarray]:
    """A DR velocity update's path frame and velocity: (Q (3, 3), v (3,)), Q's columns along the
    water-relative velocity v = C u (1 + k) s, across it horizontally and across it vertically;
    v from H_ATT = -[v x] (its antisymmetric part: inside the angle of attack's taper H_ATT has a
    pitch term too). At rest (|v| < 1e-6 m/s) the body's x is taken as the direction."""
    Ha = H[:, le[ATT]:le[ATT] + 3]
    A = 0.5 * (Ha - Ha.T)
    v = np.array([A[1, 2], A[2, 0], A[0, 1]])   # -[v x]: A[1, 2] = v_0, A[2, 0] = v_1, A[0, 1] = v_2
    nv = np.linalg.norm(v)
    u = v / nv if nv > 1e-6 else np.array([1.0, 0.0, 0.0])
    a1 = np.cross([0.0, 0.0, 1.0], u)
    if np.linalg.norm(a1) < 1e-9:   # a vertical path: any horizontal axis across it
        a1 = np.array([1.0, 0.0, 0.0])
    a1 /= np.linalg.norm(a1)
    return np.column_stack([u, a1, np.cross(u, a1)]), v
