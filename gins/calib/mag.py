"""Magnetometer calibration (docs/sensor-models.md#magnetometer-model-and-calibration) and tilt-compensated heading.

``calibrate`` fits the hard-iron offset b and the symmetric positive-definite
soft-iron matrix W of ``h = W (m - b)`` so that |h| is the local field norm F:
an algebraic ellipsoid fit (Li and Griffiths 2004) to start, then robust
nonlinear least squares (Huber, scaled by the MAD) on the norm residual, plus a
dip-angle residual when the gravity direction is known (accelerometer or
attitude), dropping points beyond 5 sigma and refitting. The model is chosen
from the data: full symmetric W, else diagonal W, else hard iron only with a
prior W, each step down said and explained.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from gins import frames
from gins.calib import ellipsoid_fit as ef
from gins.errors import InputError

MIN_SAMPLES = 50
PLANAR_RATIO = 0.08     # smallest/largest spread of the samples below this: one plane only
MAX_COND = 2e3          # condition number of the scaled Jacobian a model may have
OUTLIER_SIGMA = 5.0


@dataclass
class MagCalibration:
    """Result of a magnetometer calibration; ``apply`` maps raw samples to field [T]."""

    hard_iron: np.ndarray
    soft_iron: np.ndarray
    field_norm: float
    model: str
    reason: str
    inliers: int
    n: int
    norm_residual_pct: float
    dip_std_deg: float | None
    dip_deg: float | None
    coverage: float
    condition: float
    covariance: np.ndarray
    notes: list[str] = field(default_factory=list)
    inlier_mask: np.ndarray | None = None
    noise: float = float("nan")   # robust std of the norm residual [input unit]: the noise per axis

    def apply(self, m: np.ndarray) -> np.ndarray:
        return apply(m, self.hard_iron, self.soft_iron)

    def as_dict(self) -> dict:
        return {"hard_iron_T": self.hard_iron.tolist(), "soft_iron": self.soft_iron.tolist(),
                "field_norm_T": self.field_norm, "norm_residual_pct": self.norm_residual_pct,
                "model": self.model, "model_reason": self.reason, "inliers": self.inliers, "n": self.n,
                "coverage": self.coverage, "condition_number": self.condition,
                "dip_std_deg": self.dip_std_deg, "dip_deg": self.dip_deg, "noise": self.noise,
                "parameter_covariance": self.covariance.tolist(), "notes": self.notes}


def apply(m: np.ndarray, hard_iron, soft_iron) -> np.ndarray:
    """Calibrated field h = W (m - b), row-wise."""
    return (np.asarray(m, dtype=float) - np.asarray(hard_iron)) @ np.asarray(soft_iron).T


def heading(m: np.ndarray, pitch, roll, hard_iron, soft_iron, declination: float = 0.0,
            mount: np.ndarray | str = "flu") -> np.ndarray:
    """Tilt-compensated true heading [rad] from raw magnetometer samples.

    m : raw samples in the sensor frame; pitch, roll [rad] (docs/conventions.md#attitude-and-euler-angles);
    declination [rad, east positive]; mount : sensor-to-body rotation.
    """
    h_body = apply(m, hard_iron, soft_iron) @ frames.mount_matrix(mount).T
    return frames.tilt_compensated_heading(h_body, pitch, roll, declination)


def fibonacci_sphere(n: int = 100) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(1 - z * z)
    phi = np.pi * (3 - np.sqrt(5)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)


def coverage(h: np.ndarray, cells: int = 100) -> float:
    """Share of ``cells`` equal-area cells of the sphere that the field directions visit."""
    u = h / np.linalg.norm(h, axis=1, keepdims=True)
    c = fibonacci_sphere(cells)
    idx = np.argmax(u @ c.T, axis=1)
    return float(len(np.unique(idx)) / cells)


def _gravity_dirs(g: np.ndarray | None) -> np.ndarray | None:
    """Unit gravity-up directions; NaN rows (gravity unknown there) stay NaN."""
    if g is None:
        return None
    g = np.asarray(g, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return g / np.linalg.norm(g, axis=1, keepdims=True)


def _mad_sigma(r: np.ndarray | None) -> float | None:
    if r is None or len(r) == 0:
        return None
    return max(1.4826 * float(np.median(np.abs(r - np.median(r)))), 1e-12)


def _block_sigmas(m, F, b, W, g, s):
    """Robust sigma of the norm and of the dip residuals, and the residuals themselves."""
    rn, rd = ef.residuals(m, F, b, W, g, s)
    return _mad_sigma(rn), _mad_sigma(rd), rn, rd


def _bootstrap_bias(m, g, F, b, W, model, f_scale, dip_scale, W_prior, k: int):
    """Remove the estimator's noise bias (errors in variables) by a parametric bootstrap.

    Noise-free samples on the fitted ellipsoid at the fitted field directions, plus
    isotropic noise of the fitted level, are refitted ``k`` times; the mean shift of
    (b, W) is the bias, subtracted once. It matters with partial coverage, where the
    noise otherwise leaks into the poorly seen axis (0.1 uT at 1% noise for glider
    coverage, falling as the noise squared).
    """
    A = np.linalg.inv(W)
    h = (m - b) @ W.T
    nh = np.linalg.norm(h, axis=1)
    clean = (F * h / nh[:, None]) @ A.T + b
    sig_r = 1.4826 * float(np.median(np.abs(nh - np.median(nh))))
    sig_m = sig_r * float(np.cbrt(abs(np.linalg.det(A))))
    rng = np.random.default_rng(12345)
    db = np.zeros(3)
    dW = np.zeros((3, 3))
    for _ in range(k):
        mk = clean + sig_m * rng.standard_normal(clean.shape)
        bk, Wk, _, _ = ef.refine(mk, F + sig_r**2 / F, b, W, model, g, f_scale, W_prior, dip_scale)
        Wk = Wk * (F / (F + sig_r**2 / F))
        db += bk - b
        dW += (Wk + Wk.T) / 2 - W
    return b - db / k, W - dW / k


def calibrate(m: np.ndarray, F: float, g: np.ndarray | None = None, W_prior: np.ndarray | None = None,
              source: str = "data", tesla: bool = True, bootstrap: int = 8,
              g_bias_cov: np.ndarray | None = None) -> MagCalibration:
    """Fit b and W to magnetometer samples.

    Parameters
    ----------
    m : (n, 3) raw samples (sensor frame; tesla, or counts with ``tesla=False``)
    F : local field norm [T]
    g : (n, 3) specific force (or gravity-up direction) in the sensor frame, or None
    W_prior : W for the hard-iron-only model (default: identity scaled to the data)
    source : name for messages; tesla : whether m is in tesla (enables the norm check)
    bootstrap : refits of the parametric-bootstrap bias correction (0: none)
    g_bias_cov : (3, 3) covariance of a constant error of ``g`` [its unit squared] (what is left
        of the accelerometer's bias: ``mag_log.samples``'s ``accel_bias_cov``): its effect on the
        parameters is added to their covariance (a consider term), or None

    Runs with the BLAS on one thread: its least-squares problems are tall and thin (n x 10), where
    threads only contend (SG167 dives 93-97 on a busy 2-core machine: 1.1 s on one thread, 8 s on two).
    """
    with threadpool_limits(limits=1, user_api="blas"):
        return _calibrate(m, F, g, W_prior, source, tesla, bootstrap, g_bias_cov)


def _calibrate(m, F, g, W_prior, source, tesla, bootstrap, g_bias_cov) -> MagCalibration:
    m = np.asarray(m, dtype=float)
    ok = np.isfinite(m).all(axis=1)
    n_bad = int((~ok).sum())
    m = m[ok]
    g_raw = np.asarray(g, dtype=float)[ok] if g is not None else None
    g = _gravity_dirs(g_raw)
    if g is not None and not np.isfinite(g).all(axis=1).any():
        g = None
    n = len(m)
    notes = [f"{n_bad} samples with NaN skipped"] if n_bad else []
    if n < MIN_SAMPLES:
        raise InputError(f"{source}: {n} magnetometer samples; a calibration needs at least {MIN_SAMPLES}")
    if not (np.isfinite(F) and F > 0):
        raise InputError(f"{source}: field norm {F} is not a positive number")
    sv = np.linalg.svd(m - m.mean(axis=0), compute_uv=False)
    if sv[0] == 0 or sv[-1] / sv[0] < PLANAR_RATIO and g is None:
        raise InputError(f"{source}: the samples lie in one plane (spread ratio {sv[-1] / max(sv[0], 1e-300):.3f}): "
                         "the sensor was turned about one axis only; rotate it through pitch and roll too")
    if sv[-1] / max(sv[0], 1e-300) < PLANAR_RATIO / 4:
        raise InputError(f"{source}: the samples lie in one plane (spread ratio {sv[-1] / sv[0]:.3f}) even with the "
                         "gravity constraint: the data cannot determine the fit")
    # gross outliers first (far off the shell around the median centre), so that they
    # cannot spoil the algebraic start
    mu = np.median(m, axis=0)
    d = np.linalg.norm(m - mu, axis=1)
    scale = float(np.median(d))
    shell = np.abs(d - scale) < max(OUTLIER_SIGMA * 1.4826 * np.median(np.abs(d - scale)), 0.05 * scale) * 2
    if shell.sum() < MIN_SAMPLES:
        shell[:] = True
    mask = shell.copy()
    try:
        c, M = ef.li_griffiths((m[mask] - mu) / scale)
        b0 = mu + c * scale
        W0 = ef.sym_sqrt(M) / scale * F
    except ValueError:
        b0 = mu
        W0 = np.eye(3) * F / scale
        notes.append("algebraic ellipsoid fit failed; started from a sphere")
    if W_prior is None:
        W_prior = np.eye(3) * F / scale
    gm = g[mask] if g is not None else None
    r0 = np.linalg.norm((m[mask] - b0) @ W0.T, axis=1) / F - 1
    f0 = max(_mad_sigma(r0), 1e-6)
    d0 = None
    if g is not None:
        okg = np.isfinite(gm).all(axis=1)
        h0 = (m[mask][okg] - b0) @ W0.T
        sd0 = np.einsum("ij,ij->i", h0, gm[okg]) / np.linalg.norm(h0, axis=1)
        d0 = max(_mad_sigma(sd0 - np.median(sd0)), 1e-6)
    chosen = None
    reason = ""
    for model in ("symmetric", "diagonal", "hard-iron"):
        Wm = W0 if model == "symmetric" else (np.diag(np.diag(W0)) if model == "diagonal" else W_prior)
        try:
            b, W, s, sol = ef.refine(m[mask], F, b0, Wm, model, gm, f0, W_prior, d0)
        except (ValueError, np.linalg.LinAlgError):
            continue
        cond = float(np.linalg.cond(sol.jac / np.maximum(np.linalg.norm(sol.jac, axis=0), 1e-300)))
        if cond < MAX_COND and np.all(np.linalg.eigvalsh((W + W.T) / 2) > 0):
            chosen = (model, b, W, s, sol, cond)
            reason = {"symmetric": "full symmetric soft iron: the data determine all 9 parameters",
                      "diagonal": "diagonal soft iron: the full model was ill-conditioned "
                                  f"(cond > {MAX_COND:.0f}) for this coverage",
                      "hard-iron": "hard iron only (soft iron from the prior): neither the full nor the "
                                   "diagonal model was determined by this coverage"}[model]
            break
        notes.append(f"{model} model rejected: condition number {cond:.3g}")
    if chosen is None:
        raise InputError(f"{source}: no calibration model is determined by these samples")
    model, b, W, s, sol, cond = chosen
    # robust refit: Huber with its own MAD scale for the norm and for the dip residuals,
    # then drop > 5 sigma of either, refit
    for _ in range(2):
        gk = g[mask] if g is not None else None
        sig, sig_d, rn, rd = _block_sigmas(m[mask], F, b, W, gk, s)
        keep = np.abs(rn - np.median(rn)) < OUTLIER_SIGMA * sig
        if rd is not None:
            okg = np.isfinite(gk).all(axis=1)
            keep[okg] &= np.abs(rd - np.median(rd)) < OUTLIER_SIGMA * sig_d
        idx = np.flatnonzero(mask)
        mask[idx[~keep]] = False
        # noise across the field direction lengthens |h| on average by sigma^2/F: aim at
        # that mean so the noise does not leak into the scale of W and, with partial
        # coverage, into the hard iron along the poorly seen axis
        hn = np.linalg.norm((m[mask] - b) @ W.T, axis=1)
        sig_r = 1.4826 * float(np.median(np.abs(hn - np.median(hn))))
        F_target = F + sig_r**2 / F
        b, W, s, sol = ef.refine(m[mask], F_target, b, W, model, g[mask] if g is not None else None, sig, W_prior,
                                 sig_d)
        W = W * (F / F_target)  # back to the true norm
    W = (W + W.T) / 2
    if np.linalg.det(W) <= 0:
        raise InputError(f"{source}: the fit gave a soft-iron matrix with non-positive determinant")
    if bootstrap > 0 and model != "hard-iron":
        b, W = _bootstrap_bias(m[mask], g[mask] if g is not None else None, F, b, W, model, sig, sig_d, W_prior,
                               bootstrap)
        notes.append(f"noise bias removed by a parametric bootstrap of {bootstrap} refits")
    h = (m - b) @ W.T
    nh = np.linalg.norm(h, axis=1)
    res_pct = float(np.std(nh[mask] / F - 1) * 100)
    dip_std = dip = None
    n_dip = 0
    if g is not None:
        okg = mask & np.isfinite(g).all(axis=1)
        n_dip = int(okg.sum())
        sd = np.einsum("ij,ij->i", h[okg], g[okg]) / nh[okg]
        ang = np.degrees(np.arcsin(np.clip(sd, -1, 1)))
        s = float(np.mean(sd))  # the dip of the final (b, W)
        dip_std, dip = float(np.std(ang)), float(np.degrees(np.arcsin(np.clip(s, -1, 1))))
    if tesla:
        sc = float(np.cbrt(np.linalg.det(W)))
        if not 0.6 < sc < 1.6:
            raise InputError(f"{source}: field norm {F * 1e6:.2f} uT is inconsistent with the data "
                             f"(median |m| {np.median(np.linalg.norm(m, axis=1)) * 1e6:.2f} uT, "
                             f"fitted scale {sc:.2f}): "
                             "wrong units, wrong place/date, or give --field-norm")
    nres = int(mask.sum())
    # covariance of the reported parameters (b in the input unit, W entries, sin dip): at the
    # final, bias-corrected values, plain Jacobian, each residual block whitened by its sigma
    gk = g[mask] if g is not None else None
    sig_n, sig_dd, _, _ = _block_sigmas(m[mask], F, b, W, gk, s)
    try:
        cov = ef.parameter_covariance(m[mask], F, b, W, model, gk, s, W_prior, sig_n, sig_dd)
        if bootstrap > 0 and model != "hard-iron":
            cov *= 1 + 1 / bootstrap  # the bias correction is a mean of k noisy refits
    except np.linalg.LinAlgError:
        n_p = 3 + {"symmetric": 6, "diagonal": 3, "hard-iron": 1}[model] + (1 if g is not None else 0)
        cov = np.full((n_p, n_p), np.nan)
    if g is not None and g_bias_cov is not None and np.isfinite(cov).all():
        cov = cov + _gravity_bias_effect(m[mask], g_raw[mask], F, b, W, s, model, sig_n, sig_dd, W_prior,
                                         np.asarray(g_bias_cov, dtype=float))
    if g is not None and n_dip < nres:
        notes.append(f"dip constraint on {n_dip} of {nres} inlier samples (gravity known there)")
    return MagCalibration(hard_iron=b, soft_iron=W, field_norm=float(F), model=model, reason=reason,
                          inliers=nres, n=n, norm_residual_pct=res_pct, dip_std_deg=dip_std, dip_deg=dip,
                          coverage=coverage(h[mask]), condition=cond, covariance=cov, notes=notes,
                          inlier_mask=mask, noise=float(sig_n * F))


def _parameters(b, W, s, model: str, W_ref) -> np.ndarray:
    """(b, W parameters, sin dip) as ``ellipsoid_fit.parameter_covariance`` orders them: for the
    hard-iron-only model W's scale relative to the fitted ``W_ref`` (its parameter is 1 there)."""
    w = ef.params_from_w(W, model) if model != "hard-iron" else [np.trace(W) / np.trace(W_ref)]
    return np.concatenate([b, w, [s]])


def _gravity_bias_effect(m, g_raw, F, b, W, s, model, sig_n, sig_d, W_prior, C) -> np.ndarray:
    """Covariance (k, k) that a constant error of the specific force ``g_raw`` with covariance
    ``C`` (3, 3) adds to the parameters (a consider term): the fit is repeated with g_raw moved
    by +-sqrt(lambda) v along each eigenvector v of C, and the half-differences of the
    parameters are summed as outer products (linear propagation, exact to first order)."""
    lam, V = np.linalg.eigh((C + C.T) / 2)
    p0 = _parameters(b, W, s, model, W)
    out = np.zeros((len(p0), len(p0)))
    for lk, v in zip(lam, V.T, strict=True):
        if not lk > 0:
            continue
        d = np.sqrt(lk) * v
        ends = []
        for sign in (1.0, -1.0):
            bk, Wk, sk, _ = ef.refine(m, F, b, W, model, _gravity_dirs(g_raw + sign * d), sig_n, W_prior, sig_d)
            ends.append(_parameters(bk, (Wk + Wk.T) / 2, sk, model, W))
        col = (ends[0] - ends[1]) / 2
        out += np.outer(col, col)
    return out


def field_error(cal: MagCalibration) -> float:
    """The rms error per axis [input unit] of the calibrated field h = W (m - b) that the fit's
    parameter covariance gives, over field directions all round (|h| = F): the error of b and W
    is a systematic error of every sample, seen in the heading as a bias of about this over the
    horizontal field. NaN when the covariance is not known."""
    cov = np.asarray(cal.covariance, dtype=float)
    W, b, F = cal.soft_iron, cal.hard_iron, cal.field_norm
    p = np.concatenate([b, ef.params_from_w(W, cal.model)])
    k = len(p)
    if cov.shape[0] < k or not np.isfinite(cov[:k, :k]).all():
        return float("nan")
    u = fibonacci_sphere(100)
    m = b + (F * u) @ np.linalg.inv(W).T      # raw samples whose calibrated field is F u

    def h_of(q):
        Wq = ef.w_from_params(q[3:], cal.model, W)
        return (m - q[:3]) @ Wq.T

    J = np.empty((len(u), 3, k))
    for j in range(k):
        step = max(abs(p[j]), F if j < 3 else 1.0) * 1e-6
        dp = np.zeros(k)
        dp[j] = step
        J[:, :, j] = (h_of(p + dp) - h_of(p - dp)) / (2 * step)
    var = np.einsum("nij,jk,nik->", J, cov[:k, :k], J) / (3 * len(u))
    return float(np.sqrt(max(var, 0.0)))


def heading_errors(psi_est: np.ndarray, psi_ref: np.ndarray) -> dict:
    """Heading error statistics [deg] and the deviation curve (mean error per 30 deg of heading)."""
    e = frames.wrap_180(np.degrees(psi_est) - np.degrees(psi_ref))
    ref = frames.wrap_360(np.degrees(psi_ref))
    bins = np.arange(0, 361, 30)
    k = np.digitize(ref, bins) - 1
    curve = [float(np.mean(e[k == i])) if np.any(k == i) else None for i in range(12)]
    return {"heading_rms_deg": float(np.sqrt(np.mean(e**2))), "heading_mean_deg": float(np.mean(e)),
            "heading_max_deg": float(np.max(np.abs(e))), "n": int(len(e)),
            "deviation_curve": {"heading_deg": (bins[:-1] + 15).tolist(), "mean_error_deg": curve}}
