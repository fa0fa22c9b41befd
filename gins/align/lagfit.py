"""Clock offsets by least squares on what two sensors both observe, with a sub-sample lag.

Each fit models a stream's samples from the reference IMU's gyro (or, for the GPS, from a
dead-reckoned track on the IMU clock) at the corrected times ``t' = t + o + d (t - t_a)``
(``o`` the offset at the anchor ``t_a``, the reference's first stamp; ``d`` the drift,
only with ``drift=True``), together with the constant unknowns that relate the two
(levels, mounts, a gyro bias, a calibration), by Gauss-Newton with AR(1)-whitened
residuals (``gins.align.lsq``). Times are in seconds from the anchor.

- AHRS: its orientation against the gyro-integrated one,
  ``C_a(t) = Exp(w (t' - t_m)) C_n0 C_g(t'; b) M``: a level ``C_n0``, a mount ``M``, a
  gyro bias ``b`` and a slow nav-frame rotation ``w`` (Earth and transport rate).
- Magnetometer: the measured field against the field direction the gyro predicts,
  ``m(t) = A C_g(t'; b)^T Exp(w0 (t' - t_m)) f0 + h``: a full linear calibration ``A``
  (soft iron, mount, scale), a hard iron ``h``, the field ``f0`` in the gyro's start frame,
  its slow rotation ``w0`` (Earth rate) and a gyro bias ``b``.
- GPS: the fix positions against the dead-reckoned track ``P`` (the speed along the AHRS
  heading and pitch, integrated on the IMU clock), ``p(t) = p0 + S P(t') + c (t - t_m)``:
  a start ``p0``, a speed scale and heading misalignment ``S``, a current ``c``. With
  the near-unit AR(1) coefficient of a drifting track and a correlated GPS error, the
  whitened problem is one of fix-derived velocity against DR velocity.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from gins import frames
from gins.align import lsq
from gins.align.attitude import GyroAttitude, dcm_exp, dcm_log

MAX_ITER = 30
# priors [rad/s] that settle near-degenerate pairs: a slow rotation of the frame (Earth and
# transport rate, ~7e-5) and a gyro bias (a MEMS part's turn-on bias, ~1e-3)
FRAME_RATE_PRIOR = 1e-4
GYRO_BIAS_PRIOR = 1e-2
# s: residuals are compared as means over bins this long (or one sample). The magnetometer's residual
# is the gyro integration's random walk (AR(1) coefficient ~0.99 at 0.2 s) plus the sensor's white
# noise, which the AR(1) whitening, close to a difference, amplifies: over 0.2 s bins that noise made
# the lag's spread (align_bench clean-10, 20 seeds: RMS 6.0 ms, 2.2 ms with 0.5 s bins; 1 s bins:
# 1.9 ms over 8). The AHRS's, over 0.2 s bins, left the estimate off the efficient one (the exact
# GLS of the lag on the simulator's own noise model, gins.sim.bounds): RMS of the
# difference 2.2 ms on paper-50 and 4.6 ms on paper-10 over 12 seeds, 0.9 ms with 0.5 s bins (0.7
# with 1 s). The bin mean is the same linear filter on the data and the model, so it loses only
# information above ~1 Hz
BIN_S = 0.5
REWEIGHT = (3, 5)   # iterations at which the AR(1) coefficients and the robust weights are re-estimated
WINDOW_S = 900.0   # s: records of 2.5 of these or more are fitted by windows (``_by_windows``)


class _LagSteps:
    """The lag's Gauss-Newton steps, shortened where they overshoot.

    Where a stream's stamps fall on the gyro's own samples (a simulator's, or one computer's clock
    dividing both rates) the fitted lag sits on a kink of the gyro-integrated attitude: its rate is
    linear between samples, with a slope that is the gyro noise's, so the cost's curvature in the
    lag differs on the two sides of the minimum and Gauss-Newton, which does not see it, steps
    across and back (a 10 Hz magnetometer on a 100 Hz gyro: each step -0.86 to -0.97 of the one
    before, the record run out of iterations far from any convergence). Two consecutive proposed
    steps ``s_(k-1)``, ``s_k`` of opposite signs, ``a_(k-1)`` the one applied, give the secant ratio
    ``g = (s_(k-1) - s_k) / a_(k-1)`` of the step to the one that would land on the fixed point (1
    for Newton); the step applied is ``s_k / g`` where ``g > 1``. The fixed point is unchanged.
    """

    def __init__(self):
        self.prev_s: float | None = None
        self.prev_a: float | None = None

    def __call__(self, s: float) -> float:
        a = s
        if self.prev_s is not None and self.prev_a and s * self.prev_s < 0:
            g = (self.prev_s - s) / self.prev_a
            if g > 1.0:
                a = s / min(g, 20.0)
        self.prev_s, self.prev_a = s, a
        return a


def _small(x: np.ndarray, st: lsq.Step, drift: bool) -> bool:
    """The lag (and drift) steps are negligible against their uncertainty. A fit has converged after two
    such steps in a row: one alone can come while the other unknowns still move the lag (paper-10, seed
    5: a lag step of 0.032 ms, 0.008 std, then -2.2 ms and +1.1 ms as the gyro bias settled)."""
    ok = abs(x[0]) < max(1e-7, 0.01 * st.std(0))
    return ok and (not drift or abs(x[1]) < max(1e-11, 0.01 * st.std(1)))


@dataclass
class LagFit:
    """A clock offset [s] (added to the stream's stamps) at the anchor, its std, optional drift [ppm]."""

    offset_s: float
    std_s: float
    drift_ppm: float | None
    drift_std_ppm: float | None
    n: int
    residual_rms: float
    iterations: int
    converged: bool
    # why the fit cannot be used (e.g. its lag scan's best at the edge of the widest scan): the
    # pipeline then applies no offset and warns with this text
    refused: str | None = None


def _finish(o, d, step: lsq.Step, n: int, it: int, converged: bool, drift: bool) -> LagFit:
    return LagFit(float(o), step.std(0), float(d * 1e6) if drift else None,
                  float(step.std(1) * 1e6) if drift else None, n, step.sigma, it, converged)


def _times(t, o, d):
    """Corrected times and their derivative with respect to the drift."""
    return t + o + d * t, t


def _robust_weights(e: np.ndarray, t, rho, dt0, k: float = 5.0) -> np.ndarray:
    """0 for whitened residuals beyond k robust sigmas (per component), else 1."""
    ew = lsq.whiten(e, t, rho, dt0)
    s = 1.4826 * np.median(np.abs(ew - np.median(ew, axis=0)), axis=0)
    return (np.abs(ew) <= k * np.maximum(s, 1e-300)).astype(float)


def fit_ahrs(t_imu, gyro, t, C_a, o0: float, drift: bool = False, window_s: float = WINDOW_S) -> LagFit:
    """Offset of an AHRS clock from its orientation against the gyro-integrated one.

    A record of 2.5 windows or more is fitted window by window (``_by_windows``: each window
    with its own gyro integration, level, mount, bias and frame rotation), as ``fit_mag``.

    Parameters
    ----------
    t_imu : (n,) IMU times [s from the anchor]; gyro : (n, 3) rates [rad/s]
    t : (k,) AHRS stamps [s from the anchor]; C_a : (k, 3, 3) AHRS attitude C_b^n
    o0 : starting offset [s] (from a coarse search)
    window_s : length of the windows [s]
    """
    return _by_windows(_fit_ahrs_span, t_imu, gyro, t, C_a, o0, drift, window_s)


def _fit_ahrs_span(t_imu, gyro, t, C_a, o0: float, drift: bool = False) -> LagFit:
    """The AHRS's offset fitted on one stretch of record (``fit_ahrs``), one constant gyro bias
    over it: the arguments as ``fit_ahrs``'s."""
    inside = (t + o0 > t_imu[0]) & (t + o0 < t_imu[-1])
    t, C_a = t[inside], C_a[inside]
    n = len(t)
    bins = lsq.Bins(t, max(BIN_S, 1.01 * float(np.median(np.diff(t)))))
    tm = float(np.mean(t))
    o, d = o0, 0.0
    b, wn = np.zeros(3), np.zeros(3)
    M = np.eye(3)
    g = GyroAttitude(t_imu, gyro, b)
    tq, _ = _times(t, o, d)
    C, _, _ = g.at(tq)
    # the level: the chordal mean of C_a C^T
    U, _, Vt = np.linalg.svd(np.einsum("kij,klj->il", C_a, C))
    C_n0 = U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt
    rho = np.zeros(3)
    w8 = scale = None
    eye = np.broadcast_to(np.eye(3), (n, 3, 3))
    converged = small = False
    lag_step = _LagSteps()
    for it in range(1, MAX_ITER + 1):
        tq, dtd = _times(t, o, d)
        C, rate, intC = g.at(tq)
        Cnb = dcm_exp((tq - tm)[:, None] * wn) @ C_n0 @ C
        e = dcm_log(C_a @ np.swapaxes(Cnb @ M, 1, 2))             # (n, 3) nav-frame residual
        wn_rate = np.einsum("kij,kj->ki", Cnb, rate)              # nav-frame body rate
        cols = [wn_rate[..., None]]
        if drift:
            cols.append((wn_rate * dtd[:, None])[..., None])
        cols += [eye, eye * (tq - tm)[:, None, None], -(C_n0 @ intC), Cnb]
        J = np.concatenate(cols, axis=2)
        eb, Jb = bins.mean(e), bins.mean(J)
        if it in REWEIGHT:
            rho = lsq.ar1(eb, bins.t, bins.width)
            w8 = _robust_weights(eb, bins.t, rho, bins.width)
            scale = lsq.component_scale(eb, bins.t, rho, bins.width, w8)
        k = 2 if drift else 1
        ps = np.r_[np.full(k + 3, np.inf), np.full(3, FRAME_RATE_PRIOR), np.full(3, GYRO_BIAS_PRIOR),
                   np.full(3, np.inf)]
        cur = np.r_[np.zeros(k + 3), wn, b, np.zeros(3)]
        st = lsq.gauss_newton_step(eb, Jb, bins.t, rho, bins.width, weights=w8, prior_std=ps, current=cur,
                                   scale=scale)
        proposed = st.delta
        x = proposed.copy()
        x[0] = lag_step(x[0])
        o += x[0]
        if drift:
            d += x[1]
        C_n0 = dcm_exp(x[k:k + 3]) @ C_n0
        wn = wn + x[k + 3:k + 6]
        db = x[k + 6:k + 9]
        M = dcm_exp(x[k + 9:k + 12]) @ M
        if np.any(db != 0):
            b = b + db
            g = GyroAttitude(t_imu, gyro, b)
        small, was_small = _small(proposed, st, drift), small
        if it > REWEIGHT[-1] and small and was_small:
            converged = True
            break
    return _finish(o, d, st, n, it, converged, drift)


def _field_start(C: np.ndarray, m: np.ndarray) -> np.ndarray:
    """A first field direction in the gyro's start frame, any mount: the linear model
    ``m = sum_jl (A_ij f_l) C_lj + h`` gives a (i,j) x l coefficient tensor that is the rank-1
    product vec(A) f^T; near-constant columns (no rotation about an axis) are left out."""
    X = C.reshape(len(C), 9)                                      # C_lj at column 3 l + j
    Xc = X - X.mean(axis=0)
    y = m - m.mean(axis=0)
    W, *_ = np.linalg.lstsq(Xc, y, rcond=1e-3)                    # (9, 3), min-norm
    T = W.reshape(3, 3, 3)                                        # [l, j, i]
    Tm = np.transpose(T, (2, 1, 0)).reshape(9, 3)                 # rows (i, j), columns l
    _, _, Vt = np.linalg.svd(Tm)
    return Vt[0]


def _tangent_basis(f: np.ndarray) -> np.ndarray:
    """(3, 2): two orthonormal directions perpendicular to the unit vector ``f``."""
    a = np.eye(3)[int(np.argmin(np.abs(f)))]
    e1 = np.cross(f, a)
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(f, e1)], axis=1)


def _solve_mag_linear(m_w: np.ndarray, X_w: np.ndarray):
    """Per axis i the calibration row (A_i, h_i) by least squares on the whitened design X_w (n, 3, 4);
    returns the rows (3, 4) and the projected residual (n, 3)."""
    rows, r = [], []
    for i in range(3):
        sol, *_ = np.linalg.lstsq(X_w[:, i, :], m_w[:, i], rcond=1e-9)
        rows.append(sol)
        r.append(m_w[:, i] - X_w[:, i, :] @ sol)
    return np.array(rows), np.stack(r, -1)


def fit_mag(t_imu, gyro, t, m, o0: float, drift: bool = False, window_s: float = WINDOW_S) -> LagFit:
    """Offset of a magnetometer clock from the field direction the gyro integration predicts.

    A record of 2.5 windows or more is fitted window by window (``_by_windows``: each window
    with its own gyro integration, field direction, bias and calibration).

    Parameters
    ----------
    t_imu, gyro : IMU times [s from the anchor] and rates [rad/s]
    t : (k,) magnetometer stamps [s from the anchor]; m : (k, 3) field [any unit]
    o0 : starting offset [s]
    window_s : length of the windows [s]
    """
    return _by_windows(_fit_mag_span, t_imu, gyro, t, m, o0, drift, window_s)


def _by_windows(fit_span, t_imu, gyro, t, y, o0: float, drift: bool, window_s: float) -> LagFit:
    """``fit_span(t_imu, gyro, t, y, o0, drift)`` on the whole record, or, on a record of three
    windows or more, on windows of about ``window_s`` [s] (each its own fit, without drift) whose
    offsets are combined (``_combine_windows``: a constant, or with ``drift`` a line through the
    windows' centres). Over hours a MEMS gyro's integration drifts away from a fit's constant-bias
    model and the lag, which couples to every rotation, absorbs the misfit (a 7000 s glider mission
    gave the magnetometer +5.5 +- 0.23 s for a true +0.12 s fitted whole). Too few windows that
    converge: the whole record's fit.

    Parameters
    ----------
    t_imu, gyro : IMU times [s from the anchor] and rates [rad/s]
    t : (k,) the stream's stamps [s from the anchor]; y : (k, ...) its samples
    o0 : starting offset [s]
    """
    span = float(t[-1] - t[0]) if len(t) else 0.0
    # windows as near window_s as a whole number of them allows; fitted whole below three (a
    # record of 2 x 900 s whose stamps run 200 ppm fast, 1800.4 s, is fitted whole as before)
    k = int(span / window_s + 0.5)
    if k < 3:
        return fit_span(t_imu, gyro, t, y, o0, drift)
    edges = np.linspace(t[0], t[-1], k + 1)
    windows = [((t >= a) & (t <= b), 0.5 * (a + b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]

    def by_windows(d: float, starts: list[float]) -> tuple[list[LagFit], list[float], list[float]]:
        """Each window fitted on the stamps ``t (1 + d)``; its offsets put back on the stamps
        at the window's centre (``o + d tc``)."""
        fits, centres, done = [], [], []
        margin = max(abs(s) for s in starts) + abs(d) * span + 10.0
        for (sel, tc), s in zip(windows, starts, strict=True):
            ts = t[sel] * (1 + d)
            imu = (t_imu >= ts[0] - margin) & (t_imu <= ts[-1] + margin) if len(ts) else np.zeros(0, bool)
            if sel.sum() < 20 or imu.sum() < 20:
                done.append(np.nan)
                continue
            f = fit_span(t_imu[imu], gyro[imu], ts, y[sel], s - d * tc, False)
            ok = f.converged and np.isfinite(f.std_s) and f.std_s > 0
            done.append(f.offset_s + d * tc if ok else np.nan)
            if ok:
                fits.append(replace(f, offset_s=f.offset_s + d * tc))
                centres.append(tc)
        return fits, centres, done

    fits, centres, done = by_windows(0.0, [o0] * len(windows))
    if len(fits) < (3 if drift else 2):
        return fit_span(t_imu, gyro, t, y, o0, drift)
    out = _combine_windows(fits, np.array(centres), drift)
    if drift:
        # a window fitted with a constant offset sees the drift as a misfit (200 ppm: 0.18 s over
        # 900 s): fitted again on stamps corrected by the drift found, the windows' offsets
        # are those of the drift-free residual
        d1 = out.drift_ppm * 1e-6
        fits2, centres2, _ = by_windows(d1, [o if np.isfinite(o) else o0 for o in done])
        if len(fits2) >= 3:
            out = _combine_windows(fits2, np.array(centres2), drift)
    return out


def _combine_windows(fits: list[LagFit], tc: np.ndarray, drift: bool) -> LagFit:
    """Weighted least squares of the windows' offsets: a constant, or a line ``o + d t`` in the
    windows' centres ``tc`` [s from the anchor] with ``drift``. The std is scaled up by the
    windows' scatter when it exceeds their stds (Birge ratio), so it covers a misfit the
    windows' own stds miss."""
    o = np.array([f.offset_s for f in fits])
    w = 1.0 / np.array([f.std_s for f in fits]) ** 2
    X = np.c_[np.ones_like(tc), tc] if drift else np.ones((len(tc), 1))
    N = X.T @ (w[:, None] * X)
    cov = np.linalg.inv(N)
    x = cov @ (X.T @ (w * o))
    chi2 = float(np.sum(w * (o - X @ x) ** 2))
    dof = len(o) - X.shape[1]
    cov = cov * max(1.0, chi2 / dof) if dof > 0 else cov
    n = sum(f.n for f in fits)
    rms = float(np.sqrt(np.sum([f.residual_rms ** 2 * f.n for f in fits]) / n))
    it = max(f.iterations for f in fits)
    return LagFit(float(x[0]), float(np.sqrt(cov[0, 0])), float(x[1] * 1e6) if drift else None,
                  float(np.sqrt(cov[1, 1]) * 1e6) if drift else None, n, rms, it, True)


def _fit_mag_span(t_imu, gyro, t, m, o0: float, drift: bool = False) -> LagFit:
    """The magnetometer's offset fitted on one stretch of record (``fit_mag``).

    Variable projection: for given lag, drift, field ``f0``, field rotation ``w0`` and gyro bias
    ``b``, the calibration ``m = A u + h`` (u the predicted body-frame field direction) is linear
    and solved exactly, per axis, on the whitened bin means; Gauss-Newton on the rest with the
    projected (Kaufman) Jacobian.

    Parameters
    ----------
    t_imu, gyro : IMU times [s from the anchor] and rates [rad/s]
    t : (k,) magnetometer stamps [s from the anchor]; m : (k, 3) field [any unit]
    o0 : starting offset [s]
    """
    inside = (t + o0 > t_imu[0]) & (t + o0 < t_imu[-1])
    t, m = t[inside], m[inside]
    scale = float(np.median(np.linalg.norm(m, axis=1))) or 1.0
    m = m / scale
    n = len(t)
    bins = lsq.Bins(t, max(BIN_S, 1.01 * float(np.median(np.diff(t)))))
    mb = bins.mean(m)
    nb = len(bins.t)
    tm = float(np.mean(t))
    o, d = o0, 0.0
    b, w0 = np.zeros(3), np.zeros(3)
    g = GyroAttitude(t_imu, gyro, b)
    C, _, _ = g.at(_times(t, o, d)[0])
    f0 = _field_start(C, m)
    rho = np.zeros(3)
    w8 = None
    ones = np.ones((nb, 1))
    converged = small = False
    lag_step = _LagSteps()
    for it in range(1, MAX_ITER + 1):
        tq, dtd = _times(t, o, d)
        C, rate, intC = g.at(tq)
        f = np.einsum("kij,j->ki", dcm_exp((tq - tm)[:, None] * w0), f0)
        CT = np.swapaxes(C, 1, 2)
        u = np.einsum("kij,kj->ki", CT, f)
        fx = frames.skew(f)
        cols = [-np.cross(rate, u)[..., None]]                    # du/do
        if drift:
            cols.append((-np.cross(rate, u) * dtd[:, None])[..., None])
        # f0 is a direction: its radial part is the calibration's scale, so it moves in its
        # tangent plane only (two columns; a third would be a null direction of the fit)
        E = _tangent_basis(f0)
        cols += [CT @ E, -(CT @ fx) * (tq - tm)[:, None, None], -(CT @ fx @ intC)]
        du = np.concatenate(cols, axis=2)                          # (n, 3, q)
        ub, dub = bins.mean(u), bins.mean(du)
        # the design per output axis: [u, 1], the same for the three axes before whitening
        X = np.broadcast_to(np.concatenate([ub, ones], 1)[:, None, :], (nb, 3, 4))
        mw, Xw = lsq.whiten(mb, bins.t, rho, bins.width), lsq.whiten(np.ascontiguousarray(X), bins.t, rho,
                                                                         bins.width)
        rows, e = _solve_mag_linear(mw, Xw)
        A = rows[:, :3]
        # the model's derivative, whitened, then projected off each axis's linear design
        dpred = np.einsum("ij,kjq->kiq", A, dub)
        dpw = lsq.whiten(dpred, bins.t, rho, bins.width)
        J = np.empty_like(dpw)
        for i in range(3):
            coef, *_ = np.linalg.lstsq(Xw[:, i, :], dpw[:, i, :], rcond=1e-9)
            J[:, i, :] = dpw[:, i, :] - Xw[:, i, :] @ coef
        if it in REWEIGHT:
            eb = mb - np.concatenate([ub, ones], 1) @ rows.T
            rho = lsq.ar1(eb, bins.t, bins.width)
            w8 = _robust_weights(eb, bins.t, rho, bins.width)
        k = 2 if drift else 1
        ps = np.r_[np.full(k + 2, np.inf), np.full(3, FRAME_RATE_PRIOR), np.full(3, GYRO_BIAS_PRIOR)]
        cur = np.r_[np.zeros(k + 2), w0, b]
        st = lsq.gauss_newton_step(e, J, bins.t, np.zeros(3), bins.width, weights=w8, prior_std=ps, current=cur)
        proposed = st.delta
        x = proposed.copy()
        x[0] = lag_step(x[0])
        o += x[0]
        if drift:
            d += x[1]
        f0 = f0 + E @ x[k:k + 2]
        f0 = f0 / np.linalg.norm(f0)
        w0 = w0 + x[k + 2:k + 5]
        db = x[k + 5:k + 8]
        if np.any(db != 0):
            b = b + db
            g = GyroAttitude(t_imu, gyro, b)
        small, was_small = _small(proposed, st, drift), small
        if it > REWEIGHT[-1] and small and was_small:
            converged = True
            break
    return _finish(o, d, st, n, it, converged, drift)


class DeadReckoning:
    """A horizontal track on the reference clock: speed along a heading and pitch, integrated.

    Parameters
    ----------
    t : (n,) grid times [s], uniform and fine; v : (n, 2) east/north velocity [m/s]
    """

    def __init__(self, t: np.ndarray, v: np.ndarray):
        self.t, self.v = t, v
        h = np.diff(t)[:, None]
        self.P = np.concatenate([np.zeros((1, 2)), np.cumsum(0.5 * (v[1:] + v[:-1]) * h, axis=0)])

    def at(self, tq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position (m, 2) [m] and velocity (m, 2) [m/s] at times tq [s]."""
        P = np.stack([np.interp(tq, self.t, self.P[:, i]) for i in range(2)], -1)
        v = np.stack([np.interp(tq, self.t, self.v[:, i]) for i in range(2)], -1)
        return P, v


def fit_gps(dr: DeadReckoning, t, p, o0: float, drift: bool = False) -> LagFit:
    """Offset of a GPS clock from its fixes against a dead-reckoned track on the reference clock.

    Parameters
    ----------
    dr : the track; t : (k,) fix stamps [s from the anchor]; p : (k, 2) east/north [m]
    o0 : starting offset [s]
    """
    inside = (t + o0 > dr.t[0]) & (t + o0 < dr.t[-1])
    t, p = t[inside], p[inside]
    n = len(t)
    bins = lsq.Bins(t, max(BIN_S, 1.01 * float(np.median(np.diff(t)))))
    tm = float(np.mean(t))
    o, d = o0, 0.0
    p0, c = np.zeros(2), np.zeros(2)
    a, bb = 1.0, 0.0
    rho = np.zeros(2)
    w8 = None
    I2 = np.broadcast_to(np.eye(2), (n, 2, 2))
    converged = small = False
    for it in range(1, MAX_ITER + 1):
        tq, dtd = _times(t, o, d)
        P, v = dr.at(tq)
        S = np.array([[a, -bb], [bb, a]])
        e = p - (p0 + P @ S.T + c * (t - tm)[:, None])
        Sv = v @ S.T
        cols = [Sv[..., None]]
        if drift:
            cols.append((Sv * dtd[:, None])[..., None])
        cols += [I2, P[..., None], np.stack([-P[:, 1], P[:, 0]], -1)[..., None], I2 * (t - tm)[:, None, None]]
        J = np.concatenate(cols, axis=2)
        eb, Jb = bins.mean(e), bins.mean(J)
        if it in REWEIGHT:
            rho = lsq.ar1(eb, bins.t, bins.width)
            w8 = _robust_weights(eb, bins.t, rho, bins.width)
        st = lsq.gauss_newton_step(eb, Jb, bins.t, rho, bins.width, weights=w8)
        x = st.delta
        o += x[0]
        k = 1
        if drift:
            d += x[1]
            k = 2
        p0 = p0 + x[k:k + 2]
        a += x[k + 2]
        bb += x[k + 3]
        c = c + x[k + 4:k + 6]
        small, was_small = _small(x, st, drift), small
        if it > REWEIGHT[-1] and small and was_small:
            converged = True
            break
    return _finish(o, d, st, n, it, converged, drift)


class VerticalTrack:
    """The vertical motion a speed through the water and the IMU's pitch predict, integrated on the
    reference clock: ``Z_s = int u sin(pitch) dt`` and ``Z_c = int u cos(pitch) dt`` (the climb
    along the pitch, and the part an angle of attack takes from it: u sin(pitch - a) is
    u sin(pitch) cos a - u cos(pitch) sin a).

    Parameters
    ----------
    t : (n,) grid times [s], uniform and fine; u : (n,) speed [m/s]; pitch : (n,) [rad]
    """

    def __init__(self, t: np.ndarray, u: np.ndarray, pitch: np.ndarray):
        self.t = t
        self.w = np.stack([u * np.sin(pitch), u * np.cos(pitch)], -1)
        h = np.diff(t)[:, None]
        self.Z = np.concatenate([np.zeros((1, 2)), np.cumsum(0.5 * (self.w[1:] + self.w[:-1]) * h, axis=0)])

    def at(self, tq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Z (m, 2) [m], w (m, 2) [m/s]) at times tq [s]."""
        Z = np.stack([np.interp(tq, self.t, self.Z[:, i]) for i in range(2)], -1)
        w = np.stack([np.interp(tq, self.t, self.w[:, i]) for i in range(2)], -1)
        return Z, w


def _difference_noise(e: np.ndarray, dt: np.ndarray) -> tuple[float, float]:
    """(sigma_z^2 [m^2], q [m^2/s]) of residuals ``e`` (steps ``dt`` [s]) modelled as white noise
    (variance sigma_z^2: the depth sensor's) plus a random walk of intensity q (the integrated
    speed noise): the variance of k-step differences is 2 sigma_z^2 + q k dt, fitted as a line
    over k = 1 .. 64 (one step alone cannot tell the two apart when the white noise dominates it)."""
    h = float(np.median(dt))
    ks = np.array([k for k in (1, 2, 4, 8, 16, 32, 64) if k < len(e) // 4])
    v = np.array([np.var(e[k:] - e[:-k]) for k in ks])
    A = np.stack([np.ones(len(ks)), ks * h], -1)
    c, q = np.linalg.lstsq(A, v, rcond=None)[0]
    sz2 = max(c / 2, 1e-4 * v[0], 1e-30)
    return float(sz2), float(max(q, 1e-4 * v[0] / h))


def _banded_gls(de: np.ndarray, DJ: np.ndarray, dt: np.ndarray, sz2: float, q: float):
    """(step, covariance) of min (de - DJ x)^T S^-1 (de - DJ x) with S tridiagonal:
    2 sz2 + q dt_k on the diagonal, -sz2 beside it (``_difference_noise``)."""
    from scipy.linalg import solveh_banded

    ab = np.zeros((2, len(de)))
    ab[1] = 2 * sz2 + q * dt
    ab[0, 1:] = -sz2
    Si_J = solveh_banded(ab, DJ)
    Si_e = solveh_banded(ab, de)
    N = DJ.T @ Si_J
    cov = np.linalg.pinv(N)
    return cov @ (DJ.T @ Si_e), cov


SCAN_S, SCAN_STEP_S = 3.0, 0.05   # the depth fit starts from the best lag within +-SCAN_S of the coarse one
SCAN_WIDEN = 4   # a best lag at the scan's edge: the scan widened (x2) up to +-SCAN_WIDEN * SCAN_S, then refused


def _depth_scan(vt: VerticalTrack, t, z, o0: float, half_width_s: float = SCAN_S) -> tuple[float, bool]:
    """The lag within ``o0 +- half_width_s`` (steps of ``SCAN_STEP_S``) whose generalized least-squares
    fit of the speed scale and angle-of-attack term (linear once the lag is fixed) leaves the
    smallest cost, the noise model taken at ``o0``: a start inside the fit's basin (a dive's
    inflection is a few tens of seconds wide, the rate cross-correlation can miss by seconds).

    Every lag is scored on the same samples, those whose stamps stay inside the track at every lag
    scanned (costs over different samples are not comparable; a track the lag runs past would be
    clamped at its end). Returns the best lag [s] and whether it is at the edge of the lags scanned
    (then it is no minimum: the caller widens the scan or refuses); ``(nan, True)`` when too few
    samples stay inside the track over the scan.
    """
    from scipy.linalg import solveh_banded

    inside = (t + o0 - half_width_s > vt.t[0]) & (t + o0 + half_width_s < vt.t[-1])
    t, z = t[inside], z[inside]
    if len(t) < 20:
        return float("nan"), True
    dts = np.diff(t)

    def design(o):
        Z, _ = vt.at(t + o)
        return np.diff(z), -np.diff(Z, axis=0)

    dz, DZ = design(o0)
    x = np.linalg.lstsq(DZ, dz, rcond=None)[0]
    Z0, _ = vt.at(t + o0)
    sz2, q = _difference_noise(z + Z0 @ x, dts)
    ab = np.zeros((2, len(dz)))
    ab[1] = 2 * sz2 + q * dts
    ab[0, 1:] = -sz2
    lags = o0 + np.arange(-half_width_s, half_width_s + 1e-9, SCAN_STEP_S)
    costs = np.empty(len(lags))
    for i, o in enumerate(lags):
        dz, DZ = design(o)
        Si_DZ = solveh_banded(ab, DZ)
        x = np.linalg.solve(DZ.T @ Si_DZ, Si_DZ.T @ dz)
        r = dz - DZ @ x
        costs[i] = float(r @ solveh_banded(ab, r))
    i = int(np.argmin(costs))
    return float(lags[i]), i == 0 or i == len(lags) - 1


def _depth_start(vt: VerticalTrack, t, z, o0: float) -> tuple[float, str | None]:
    """``_depth_scan`` from +-SCAN_S, widened (x2) while its best lag sits at the edge, up to
    +-SCAN_WIDEN * SCAN_S: the start [s], and None or, still at the edge, why it is refused. A best
    found by a widened scan is scanned again over +-SCAN_S around it, the noise model taken there
    (the one taken seconds from the lag is the misfit's, and its minimum lies off by up to a second)."""
    w = SCAN_S
    while True:
        o, edge = _depth_scan(vt, t, z, o0, w)
        if np.isnan(o):
            return o0, (f"fewer than 20 depth samples stay inside the IMU record over the lags scanned "
                        f"({o0:+.2f} +- {w:g} s)")
        if not edge:
            if w > SCAN_S:
                o2, edge2 = _depth_scan(vt, t, z, o, SCAN_S)
                o = o if edge2 else o2
            return o, None
        if w >= SCAN_WIDEN * SCAN_S:
            return o, (f"the depth fit's best lag {o:+.2f} s is at the edge of the lags scanned "
                       f"({o0:+.2f} +- {w:g} s, widened from +-{SCAN_S:g} s)")
        w *= 2


def fit_depth(vt: VerticalTrack, t, depth, o0: float, drift: bool = False) -> LagFit:
    """Offset of a depth sensor's clock from its depths against the vertical track on the
    reference clock: ``depth(t) = d0 - a Z_s(t') - b Z_c(t')`` with a start ``d0``, a speed scale
    ``a`` and an angle-of-attack term ``b``. The depth itself is fitted, not a smoothed rate; the
    lag is seen where the vertical velocity changes (a dive's inflections). The residual is the
    depth sensor's white noise plus the integrated speed noise (a random walk): the fit is made on
    consecutive differences (``d0`` drops out) by generalized least squares with that MA(1)-plus-
    white covariance, its two variances estimated from the differences themselves
    (``_difference_noise``); the std is the model's, (J^T S^-1 J)^-1. The fit starts from the best
    lag of a scan around ``o0`` (``_depth_start``); a scan whose best stays at its edge, widened to
    +-SCAN_WIDEN * SCAN_S, gives a fit with ``refused`` set (and no std).

    Parameters
    ----------
    vt : the track; t : (k,) depth stamps [s from the anchor]; depth : (k,) [m]
    o0 : starting offset [s]
    """
    ok = np.isfinite(depth)
    o, why = _depth_start(vt, t[ok], depth[ok], o0)
    ok &= (t + o > vt.t[0]) & (t + o < vt.t[-1])
    t, z = t[ok], depth[ok]
    n = len(t)
    if why is not None:
        return LagFit(o, float("nan"), None, None, n, float("nan"), 0, False, refused=why)
    d, a, b = 0.0, 1.0, 0.0
    dts = np.diff(t)
    converged = False
    sz2 = q = None
    cov = np.eye(4)
    for it in range(1, MAX_ITER + 1):
        tq, dtd = _times(t, o, d)
        Z, w = vt.at(tq)
        e = z + a * Z[:, 0] + b * Z[:, 1]                  # the depth less the model, d0 aside
        rate = -(a * w[:, 0] + b * w[:, 1])                 # d(model)/dt' [m/s]
        cols = [rate] + ([rate * dtd] if drift else []) + [-Z[:, 0], -Z[:, 1]]
        J = np.stack(cols, -1)
        de, DJ = np.diff(e), np.diff(J, axis=0)
        sz2, q = _difference_noise(e, dts)
        x, cov = _banded_gls(de, DJ, dts, sz2, q)
        o += x[0]
        k = 1
        if drift:
            d += x[1]
            k = 2
        a += x[k]
        b += x[k + 1]
        small = abs(x[0]) < max(1e-7, 0.01 * np.sqrt(cov[0, 0]))
        if it > REWEIGHT[-1] and small and (not drift or abs(x[1]) < max(1e-11, 0.01 * np.sqrt(cov[1, 1]))):
            converged = True
            break
    tq, _ = _times(t, o, d)
    Z, _ = vt.at(tq)
    res = np.diff(z + a * Z[:, 0] + b * Z[:, 1])
    return LagFit(float(o), float(np.sqrt(cov[0, 0])), float(d * 1e6) if drift else None,
                  float(np.sqrt(cov[1, 1]) * 1e6) if drift else None, n, float(np.std(res)), it, converged)
