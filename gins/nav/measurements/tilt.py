"""Tilt: the mean specific force over an aiding interval as the direction of gravity in the body frame.

The bias-corrected specific force at rest is ``C^T g_up + b_a``; a vehicle moving along its body x
at the logged speed adds its own acceleration (``body_acceleration``: the speed's rate along x,
the turn's w x v across), which is taken out of z, with the gyro bias that the turn's raw rate
brought in (z[3] = s). The raw rate holds the navigation frame's rate w_in under the water-relative
motion only, where the specific force holds the Coriolis and transport-rate acceleration of the
whole velocity over the ground (the filter's own v, which carries the current; H in VEL); and the
window's mean was turned to its stamp with the raw rate, where the specific force turns with the
body's rate against the navigation frame (z[4] = the lead dt [s]):

    y = z - b_a - C^T g_up + b_g x s_b + (C^T w_in) x s_b - C^T ((2 w_ie + w_en) x v)
        + dt (b_g + C^T w_in) x C^T g_up,        s_b = (s, 0, 0).

Used only while |f| is close to g and the vehicle is not rotating fast (``still``). R: the
accelerometer white noise over the window, the compensation's variance from the speed noise, and
an allowance: ``tilt_model_std`` (per filter kind: what its own model leaves out) where the
acceleration is compensated, ``tilt_dynamic_std`` where it is not (docs/navigation.md, tilt).
"""

from __future__ import annotations

import numpy as np

from gins.kernels import inline
from gins.nav.error_model import skew
from gins.nav.measurements.base import MeasurementModel, Measurements, diag_R
from gins.nav.mechanization import coriolis, coriolis_rate, gravity, quat_to_dcm, rates
from gins.nav.small import matmul, matvec
from gins.nav.state import ATT, BA, BA_RW, BG, BG_RW, POS, VEL
from gins.units import G0, NS

CODE = 1
MAX_RATE_DEG_S = 30.0   # default [aiding] tilt_max_rate_deg_s
HOLD_S = 0.5            # default [aiding] tilt_hold_s


def still(t: np.ndarray, rate: np.ndarray, max_rate: float, hold_ns: float) -> np.ndarray:
    """Mask (k,) of the epochs t [ns] (sorted) farther than ``hold_ns`` from every epoch whose
    rotation rate ``rate`` (k,) exceeds ``max_rate`` (same units).

    A rotating body's accelerometer reads the rotation too (the centripetal and tangential
    acceleration of its distance from the centre of rotation), and an oscillation's rate passes
    through zero where its angular acceleration peaks: so not only the fast epochs but their
    neighbours within ``hold_ns`` are kept out. PX4's ``sample.ulg``: 4 s of hand-held rotations at
    up to 190 deg/s, the specific force 0.6 m/s^2 (mean) from gravity's direction, against a tilt
    noise of 0.03 m/s^2 (the epochs are rejected, and after ten in a row the gating recovery
    inflates the accelerometer bias's covariance and lets the motion into the bias: 49 deg of pitch
    error). The epochs are those of one window of the log: a fast epoch within ``hold_ns`` of the
    window's edge does not reach across it."""
    t = np.asarray(t)
    fast = t[np.asarray(rate) > max_rate]
    if not len(fast):
        return np.ones(len(t), dtype=bool)
    i = np.searchsorted(fast, t)
    after = np.where(i < len(fast), fast[np.minimum(i, len(fast) - 1)] - t, np.inf)
    before = np.where(i > 0, t - fast[np.maximum(i - 1, 0)], np.inf)
    return np.minimum(after, before) > hold_ns


@inline
def innovation(x, dx, ln, le, n, z, Rz, mp):
    C = quat_to_dcm(x[ln[ATT]:ln[ATT] + 4])
    p = ln[POS]
    lat, h = x[p], x[p + 2]
    v = x[ln[VEL]:ln[VEL] + 3].copy()
    g_up = np.array([0.0, 0.0, gravity(lat, h)])
    b = x[ln[BA]:ln[BA] + 3].copy()
    if ln[BA_RW] >= 0:
        b += x[ln[BA_RW]:ln[BA_RW] + 3]
    Ct = np.ascontiguousarray(C.T)
    y = z[0:3] - b - matvec(Ct, g_up)
    # the turn's compensation w x (s, 0, 0) took the raw rate: its gyro bias b_g x (s, 0, 0) is
    # in z (s = z[3], 0 where nothing was compensated)
    s = z[3]
    bg = x[ln[BG]:ln[BG] + 3].copy()
    if ln[BG_RW] >= 0:
        bg += x[ln[BG_RW]:ln[BG_RW] + 3]
    y[1] += bg[2] * s
    y[2] -= bg[1] * s
    # the window's mean was turned to the stamp with the raw rate, f - dt w x f (dt = z[4] [s]): the
    # specific force turns with the body's rate against the navigation frame, w - b_g - C^T w_in
    # (f^n is nearly constant there), so dt (b_g + C^T w_in) x f back into y, f = C^T g_up
    # (raw gyro bias and Earth rate: 1.5e-4 m/s^2 at a half-sample lead of 0.05 s)
    dt = z[4]
    f = matvec(Ct, g_up)
    # the raw rate holds the navigation frame's rate w_in = w_ie + w_en, under the water-relative
    # motion (s, 0, 0) only: (C^T w_in) x (s, 0, 0) back into y, and the Coriolis and transport-rate
    # acceleration of the whole velocity over the ground, (2 w_ie + w_en) x v, out of it, v the
    # filter's own (which carries the current: the compensation alone misses 2 w_ie x c)
    wie, wen = rates(lat, h, v)
    w_in = np.empty(3)
    for i in range(3):   # by element (error_model.lin3)
        w_in[i] = wie[i] + wen[i]
    w_b = matvec(Ct, w_in)
    y[1] += w_b[2] * s
    y[2] -= w_b[1] * s
    r = np.empty(3)
    for i in range(3):
        r[i] = bg[i] + w_b[i]
    Sf = skew(f)
    y += dt * matvec(Sf.T, r)   # dt r x f = dt [f x]^T r
    k_c = coriolis_rate(wie, wen)
    a_c = coriolis(k_c, v)
    y -= matvec(Ct, a_c)
    H = np.zeros((3, n))
    a = le[ATT]
    # d/d(phi) of each term (C^T u turns by -C^T [u x] phi): -C^T g_up, (C^T w_in) x (s, 0, 0),
    # -C^T a_c and the lead's dt r x f
    s_b = np.array([s, 0.0, 0.0])
    Ha = matmul(Ct, skew(g_up))
    Hw = matmul(matmul(skew(s_b), Ct), skew(w_in))
    Hc = matmul(Ct, skew(a_c))
    Hr = matmul(matmul(skew(r), Ct), skew(g_up))
    Hf = matmul(matmul(Sf, Ct), skew(w_in))
    for i in range(3):
        for k in range(3):
            Ha[i, k] += Hw[i, k] + Hc[i, k] + dt * (Hf[i, k] - Hr[i, k])
    # d/d(dv) of -C^T (k x v): -C^T [k x] (k's own dependence on v, w_en's 1/R, left out)
    Hv = matmul(Ct, skew(k_c))
    for i in range(3):   # by element: a slice assignment compiles a shape check (``process.ins.core_into``)
        for k in range(3):
            H[i, a + k] = Ha[i, k]
            H[i, le[VEL] + k] = -Hv[i, k]
    for i in range(3):
        H[i, le[BA] + i] = -1.0
        if le[BA_RW] >= 0:
            H[i, le[BA_RW] + i] = -1.0
    H[1, le[BG] + 2] = s
    H[2, le[BG] + 1] = -s
    if le[BG_RW] >= 0:
        H[1, le[BG_RW] + 2] = s
        H[2, le[BG_RW] + 1] = -s
    for i in range(3):   # the lead's d/d(db_g) of dt b_g x f: -dt [f x]
        for k in range(3):
            H[i, le[BG] + k] -= dt * Sf[i, k]
            if le[BG_RW] >= 0:
                H[i, le[BG_RW] + k] -= dt * Sf[i, k]
    return y, H, 3, Rz


def body_acceleration(aiding, t: np.ndarray, w_mean: np.ndarray):
    """The vehicle's own acceleration in the body frame over the tilt windows at t [ns].

    For a vehicle moving along its body x at the logged speed s, a_b = d(v_b)/dt + w x v_b =
    (ds/dt, w_z s, -w_y s) with v_b = (s, 0, 0) and w the window's mean (raw) rate ``w_mean``
    (k, 3) [rad/s]; s and ds/dt from the speed log's fit about each stamp
    (``AidingData.speed_fit``), their variances from the speed noise. Where the log has no speed
    fit there (no speed stream, fewer than two samples): no compensation, and the centripetal term
    w x (s, 0, 0) with the nearest earlier speed (0 without one) is counted as noise instead.

    Returns
    -------
    a_b, var : (k, 3) [m/s^2], [(m/s^2)^2]
    fit : (k,) bool, the epochs compensated
    s : (k,) [m/s], the speed used
    """
    s, ds, var_s, var_ds = aiding.speed_fit(t)
    fit = np.isfinite(var_ds)
    a = np.zeros((len(t), 3))
    var = np.zeros((len(t), 3))
    a[:, 0] = np.where(fit, ds, 0.0)
    a[:, 1] = np.where(fit, w_mean[:, 2] * s, 0.0)
    a[:, 2] = np.where(fit, -w_mean[:, 1] * s, 0.0)
    var_s = np.where(fit, var_s, 0.0)     # inf without a fit: 0 x inf in the branch np.where discards
    var[:, 0] = np.where(fit, var_ds, 0.0)
    var[:, 1] = np.where(fit, w_mean[:, 2] ** 2 * var_s, (w_mean[:, 2] * s) ** 2)
    var[:, 2] = np.where(fit, w_mean[:, 1] ** 2 * var_s, (w_mean[:, 1] * s) ** 2)
    return a, var, fit, s


class Tilt(MeasurementModel):
    # blocks: those a gating recovery inflates; the small gyro-bias column (the turn's compensation) is not one
    name, dof, blocks, code = "tilt", 3, ("ATT", "BA", "BA_RW"), CODE

    def prepare(self, aiding) -> Measurements | None:
        t = aiding.tilt_epochs()
        f_mean = aiding.imu_window_mean(t, "accel")
        w_mean = aiding.imu_window_mean(t, "gyro")
        aid = aiding.aid
        rate = np.degrees(np.linalg.norm(w_mean, axis=1))
        ok = (np.abs(np.linalg.norm(f_mean, axis=1) / G0 - 1) < aiding.opts.tilt_band_g) \
            & still(t, rate, float(aid.get("tilt_max_rate_deg_s", MAX_RATE_DEG_S)),
                    float(aid.get("tilt_hold_s", HOLD_S)) * 1e9)
        # the mean is the specific force at the middle of its samples: turned to the stamp with the
        # window's rate (f(t) = f(t_c) - (t - t_c) w x f), as the filter's attitude is taken at t
        lead = aiding.imu_window_lead_ns(t) / NS
        f_mean = f_mean - np.cross(w_mean, f_mean) * lead[:, None]
        a_b, var_a, fit, speed = body_acceleration(aiding, t, w_mean)
        allow = np.where(fit[:, None], aiding.tilt_model_std[None, :], aiding.tilt_dynamic_std)   # (k, 3) per body axis
        var = aiding.accel_white_var(t) + allow**2 + var_a
        if not ok.any():
            return None
        z = np.column_stack([f_mean - a_b, np.where(fit, speed, 0.0), lead])
        return Measurements.of(t[ok], z[ok], diag_R(var[ok]))
