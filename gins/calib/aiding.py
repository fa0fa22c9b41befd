"""The tilt allowance and the DR velocity's direction noise estimated from a run's own innovations.

``gins calibrate aiding``'s library: ``calibrate`` runs the filter and matches, ``profile_section``
makes what is written: ``[aiding.tilt_model_std_by_filter]`` for the filter kind run (the
allowance is what that kind's own model leaves out: ekf and kf-rk4 need 0.03 m/s^2 where ekf-rk4
needs 6e-4 on the trolley, docs/navigation.md, tilt), ``[aiding] direction_std_deg`` where it is
well defined, and ``[provenance.aiding]``.

Innovation covariance matching (Mehra 1970; Mohamed and Schwarz 1999, "Adaptive Kalman filtering
for INS/GPS"): for a filter whose model is right, an update's innovation has the covariance
E[y y^T] = H P- H^T + R. The compensated tilt's R is what the model knows (the accelerometer's
white noise over the window, the compensation's variance from the speed noise) plus the allowance
a^2 I for what it leaves out (``[aiding] tilt_model_std``, docs/navigation.md, tilt), so over the
run's used compensated tilt updates i and the body axes k

    a_k^2 = mean_i( y_ik^2 - (H P- H^T)_i,kk - R_known_i,kk ),   a^2 = mean_k a_k^2,

one value (the three axes' mean: the allowance is one number in the profile and in the model, and
the axes' own values are recorded in the provenance), at least ``TILT_FLOOR`` (the excess can be
negative: then the model's own terms already cover the innovations, and the floor, far below the
accelerometer's white noise in any window, stands for "no allowance"). Each term is weighted by
1/S_kk (S = H P- H^T + R of the run), a^2 = sum w (y^2 - H P- H^T - R_known) / sum w: at the
fixed point the mean of y_k^2 / S_kk over the updates and axes is 1, the diagonal of the NIS
matched, every update and axis counted on its own scale as the NIS counts it. (Weights 1/S^2, the
Gaussian maximum likelihood of one common variance, lean on the best-determined axis: on
sample_logs/trolley-rect.mcap its vertical, 3.4e-4 m/s^2 and a tilt NIS of 3.29, where 1/S gives
6.1e-4 and 3.0; the axes' own values are 2.5e-3, 1.1e-3 and 1.6e-4: along the path the speed
rate's compensation, across it the turn's, vertically what is left.) P- depends on the
allowance: the filter is re-run at the new value until it moves by less than ``TOLERANCE``
(``MAX_ITERATIONS`` runs at most; a step is kept inside the bracket of the fixed point the runs
have shown, ``_next``; on the trolley the estimate hardly depends on the run's value: three runs).

The DR velocity's direction noise (``[aiding] direction_std_deg``) enters its R across the path
as sigma_dir^2 (1 + k)^2 s^2 (``gins.nav.measurements.dr_velocity``): over its used updates at
speeds of at least ``DR_MIN_SPEED``, the two across-path components' excess e = y^2 - H P- H^T -
R_known (R less the direction noise's part) gives sigma_dir^2 = sum e / sum (1 + k)^2 s^2. It is
written only where it is well defined: positive by more than ``SIGNIFICANCE`` of its std;
otherwise the across-path innovations are smaller than the filter's INS velocity covariance alone
says (H P- H^T > y^2: no direction noise can match them, the shortfall is the covariance's, not
R's), and the profile's value is kept, the reason recorded; nor where more than ``MAX_GATED`` of
those updates were gated (the used ones a censored sample: on the Husky, 8%, the estimate 0.59 deg
made its DR NIS worse, 9.0 -> 11.4). Only used updates enter either estimate: the share the gate
rejected is recorded beside it (on the Husky 9% of the tilt's: the allowance matched to the used
ones leaves the report's tilt NIS, gated updates included, at 7.5).

The estimates' std: the sampling error of a mean over the updates, with the effective number of
independent updates (``gins.report.metrics.effective_sample_size``: consecutive innovations of a
mismatched filter are correlated), in the provenance; a log needs no truth, only its sensors.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import numpy as np

from gins.errors import InputError
from gins.nav.update_terms import UpdateTerms, path_frame
from gins.units import DEG

log = logging.getLogger(__name__)

TILT_FLOOR = 1e-4          # m/s^2: the allowance's floor (variance 1e-8: 3% of the accelerometer's white
                           # noise over a 1 s window at K3 = 8e-4 m/s^2/sqrt(Hz))
TOLERANCE = 0.05           # iterate until the estimates move by less than this fraction
MAX_ITERATIONS = 15
DR_MIN_SPEED = 0.1         # m/s: slower DR updates say nothing of the direction (s^2 scales it)
SIGNIFICANCE = 2.0         # the direction noise's variance is written when above this many stds
MIN_UPDATES = 30           # fewer used compensated tilt updates: refused
MAX_GATED = 0.01           # a larger share of gated updates (the gate's own is 1e-4): the used ones are a
                           # censored sample of heavy-tailed innovations (the matching's excess a lower bound)


@dataclass
class Estimate:
    """One statistic's covariance matching over one run.

    value : the estimate (tilt: a [m/s^2]; DR: sigma_dir [deg]), after the floor
    var : its variance parameter before the floor (tilt: a^2 [(m/s^2)^2]; DR: sigma_dir^2 [rad^2])
    var_std : the std of ``var`` (sampling error over ``n_effective`` independent updates)
    n, n_effective : updates used, and what they are worth
    gated : the share of the updates considered that the gate rejected (not in the estimate)
    per_axis : the tilt's a_k^2 per body axis, the DR's across-path excess horizontally, vertically
    """

    value: float
    var: float
    var_std: float
    n: int
    n_effective: float
    per_axis: list[float] = field(default_factory=list)
    gated: float = 0.0

    @property
    def value_std(self) -> float:
        """The std of ``value`` (delta method: var_std / (2 value)), in ``value``'s unit."""
        return float(self.var_std / (2 * np.sqrt(max(self.var, 0.0)))) if self.var > 0 else float("inf")


def _ess(x: np.ndarray) -> float:
    from gins.report.metrics import effective_sample_size

    return effective_sample_size(x)


def compensated(u: UpdateTerms) -> np.ndarray:
    """(k,) bool: the tilt updates whose vehicle acceleration the speed log compensated (the
    measurement's fourth value, the speed used, is exactly 0 where nothing was: an update
    compensated at a speed of exactly 0 is left out with them)."""
    return u.z[:, 3] != 0.0


def tilt_match(u: UpdateTerms, allowance: float) -> Estimate:
    """The tilt allowance a [m/s^2] matching the used compensated tilt updates ``u`` of a run made
    with the allowance ``allowance`` [m/s^2] (their R holds allowance^2 on each axis)."""
    comp = compensated(u)
    sel = comp & u.used
    n = int(sel.sum())
    if n < MIN_UPDATES:
        raise InputError(f"{n} compensated tilt updates used (at least {MIN_UPDATES} needed): the log needs a "
                         "speed stream and the vehicle near 1 g most of the time")
    y2 = u.y[sel] ** 2
    S = np.diagonal(u.S[sel], axis1=1, axis2=2)
    hph = np.diagonal(u.HPH[sel], axis1=1, axis2=2)
    r_known = np.diagonal(u.R[sel], axis1=1, axis2=2) - allowance**2
    t = y2 - hph - r_known                  # (n, 3) the excess per update and axis
    w = 1.0 / S                             # normalized: at the fixed point mean(y_k^2 / S_kk) = 1
    a2_axis = (w * t).sum(axis=0) / w.sum(axis=0)
    a2 = float((w * t).sum() / w.sum())
    resid = (w * (t - a2)).sum(axis=1)      # each update's share of the estimating equation
    return Estimate(float(np.sqrt(max(a2, TILT_FLOOR**2))), a2, _std(resid, w.sum()), n, _ess(resid),
                    [float(v) for v in a2_axis], float(1 - n / comp.sum()))


def _std(resid: np.ndarray, total_weight: float) -> float:
    """The std of a weighted mean sum w t / sum w from its updates' terms ``resid`` = sum w (t - mean)
    (one per update, correlated in time): sqrt(n var(resid) n / n_eff) / sum w."""
    n = len(resid)
    return float(np.sqrt(n * np.var(resid, ddof=1) * n / _ess(resid)) / total_weight)


def dr_match(u: UpdateTerms, direction_std_deg: float) -> Estimate | None:
    """The DR velocity's direction noise sigma_dir [deg] matching its used updates ``u`` at speeds of
    at least ``DR_MIN_SPEED`` in a run made with ``direction_std_deg``; None with fewer than
    ``MIN_UPDATES`` of them. ``value`` is NaN when the estimate is not well defined (see the module)."""
    rows = []
    sig0 = (direction_std_deg * DEG) ** 2
    n_gated = 0
    for y, HPH, R, H, used in zip(u.y, u.HPH, u.R, u.H, u.used, strict=True):
        Q, v = path_frame(H, u.le)
        c = float(v @ v)     # ((1 + k) s)^2: the along-path velocity's square
        if c < DR_MIN_SPEED**2:
            continue
        if not used:
            n_gated += 1
            continue
        yq, Pq, Rq = Q.T @ y, Q.T @ HPH @ Q, Q.T @ R @ Q
        e = yq[1:] ** 2 - np.diag(Pq)[1:] - (np.diag(Rq)[1:] - sig0 * c)
        rows.append((e, c, np.diag(Pq + Rq)[1:]))
    if len(rows) < MIN_UPDATES:
        return None
    e, c, S = (np.array(x) for x in zip(*rows, strict=True))     # (n, 2), (n,), (n, 2)
    w = 1.0 / S                             # normalized, as the tilt's: mean(y^2 / S) = 1 across the path
    wc = w * c[:, None]
    s2 = float((w * e).sum() / wc.sum())
    resid = (w * (e - s2 * c[:, None])).sum(axis=1)
    std = _std(resid, float(wc.sum()))
    gated = n_gated / (n_gated + len(e))
    ok = s2 > SIGNIFICANCE * std and gated <= MAX_GATED
    val = float(np.sqrt(s2) / DEG) if ok else float("nan")
    return Estimate(val, s2, std, len(e), _ess(resid), [float(x) for x in e.mean(axis=0)], gated)


@dataclass
class Result:
    """The calibration: the final estimates, each iteration's, and what was run."""

    tilt: Estimate
    dr: Estimate | None
    tilt_model_std: float        # m/s^2, the value to write
    direction_std_deg: float | None   # deg, the value to write (None: not well defined, the profile's kept)
    direction_reason: str
    history: list[dict]
    converged: bool
    filter: str
    nis: dict                    # the last run's mean NIS per sensor (gated updates included, as a report's)
    nis_used_tilt: float = float("nan")   # the last run's mean NIS of its used compensated tilt updates


def _next(a: float, est: float, bracket: list[float]) -> float:
    """The next value after a run at ``a`` whose estimate is ``est``: the estimate itself (the
    fixed-point step), kept inside the bracket [lo, hi] of the fixed point the runs so far have
    shown (a run whose estimate is above its value lies below the fixed point, and the other way
    round: ``bracket`` is updated in place); a step leaving it takes the bracket's geometric middle."""
    if est > a:
        bracket[0] = max(bracket[0], a)
    else:
        bracket[1] = min(bracket[1], a)
    lo, hi = bracket
    if lo < est < hi or not (np.isfinite(hi) and lo > 0):
        return est
    return float(np.sqrt(lo * hi))


def calibrate(lg, prof: dict, filt: str = "ekf-rk4", opts=None, progress=None) -> Result:
    """Estimate ``[aiding] tilt_model_std`` (and ``direction_std_deg`` where well defined) for the
    aligned log ``lg`` with the profile ``prof`` by innovation covariance matching, re-running
    ``filt`` until the estimates move by less than ``TOLERANCE``.

    ``opts``: the filter's ``Options`` (its tilt allowance and keep_updates are set here);
    ``progress(text)``, when given, is called after each run with a line saying where it stands.
    Raises ``InputError`` for a log the estimate cannot be made from (no speed, too few tilt
    updates)."""
    from gins.nav.filters import Options, run_filter

    if "speed" not in lg or "speed" not in lg["speed"].columns or not len(lg["speed"]):
        raise InputError(f"{lg.source}: no speed stream: the tilt allowance is that of the compensated tilt, "
                         "which needs the speed log")
    if "imu" not in lg:
        raise InputError(f"{lg.source}: no imu stream")
    from gins.nav.filters import DIRECTION_STD_DEG, FILTERS, _with_tilt_model

    if filt not in FILTERS:
        raise InputError(f"unknown filter {filt!r} ({', '.join(FILTERS)})")
    opts = opts or Options()
    aid = prof.get("aiding", {})
    a = float(_with_tilt_model(opts, filt, aid).tilt_model_std)    # where the run would start: the profile's
    d = float(aid.get("direction_std_deg", DIRECTION_STD_DEG))
    history: list[dict] = []
    a_br = [0.0, float("inf")]
    d_br = [0.0, float("inf")]
    converged = False
    for it in range(MAX_ITERATIONS):
        p = _with(prof, d)
        res = run_filter(lg, p, filt, replace(opts, tilt_model_std=a, keep_updates=("tilt", "dr_velocity"),
                                              smooth=False))
        try:
            te = tilt_match(res.updates["tilt"], a)
        except InputError as exc:
            raise InputError(f"{lg.source}: {exc}") from None
        de = dr_match(res.updates["dr_velocity"], d)
        nis = {c[4:]: float(np.nanmean(res.nav[c])) for c in res.nav.columns
               if c.startswith("nis_") and np.isfinite(res.nav[c]).any()}
        u = res.updates["tilt"]
        row = {"iteration": it + 1, "tilt_model_std": a, "direction_std_deg": d, "tilt_estimate": te.value,
               "tilt_estimate_var": te.var, "nis_tilt": nis.get("tilt"), "nis_dr_velocity": nis.get("dr_velocity"),
               "nis_tilt_used": float(u.nis[compensated(u) & u.used].mean())}
        if de is not None:
            row.update(direction_estimate_deg=de.value, direction_estimate_var=de.var)
        history.append(row)
        if progress is not None:
            progress(f"run {it + 1}: tilt_model_std {a:.3g} m/s^2 -> {te.value:.3g} "
                     f"(tilt NIS {nis.get('tilt', np.nan):.3f})"
                     + (f"; direction_std_deg {d:.3g} -> {de.value:.3g}" if de is not None else ""))
        new_a = _next(a, te.value, a_br)
        new_d = d
        if de is not None and np.isfinite(de.value):
            new_d = _next(d, de.value, d_br)
        moved = abs(te.value - a) / a < TOLERANCE and (
            de is None or not np.isfinite(de.value) or abs(de.value - d) / d < TOLERANCE)
        if moved:
            converged = True
            break
        a, d = new_a, new_d
    dir_out = de.value if de is not None and np.isfinite(de.value) else None
    if de is None:
        reason = f"fewer than {MIN_UPDATES} DR velocity updates at {DR_MIN_SPEED} m/s or more"
    elif dir_out is None and de.gated > MAX_GATED:
        reason = (f"{de.gated:.1%} of the DR velocity updates at speed were gated (the gate's own share "
                  f"1e-4): the used ones are a censored sample, their excess ({de.var:.3g} rad^2) a lower bound; "
                  "the profile's value is kept")
    elif dir_out is None:
        reason = (f"the across-path excess sigma_dir^2 = {de.var:.3g} +- {de.var_std:.2g} rad^2 is not "
                  f"{SIGNIFICANCE:g} std above 0 (horizontal {de.per_axis[0]:.3g}, vertical {de.per_axis[1]:.3g} "
                  "(m/s)^2 per update): the INS velocity's covariance H P- H^T alone exceeds the across-path "
                  "innovations, no direction noise matches them; the profile's value is kept")
    else:
        reason = "estimated"
    u = res.updates["tilt"]
    used_nis = float(u.nis[compensated(u) & u.used].mean())
    return Result(te, de, te.value, dir_out, reason, history, converged, filt, nis, used_nis)


def _with(prof: dict, direction_std_deg: float) -> dict:
    """``prof`` with ``[aiding] direction_std_deg`` set (a copy)."""
    import copy

    p = copy.deepcopy(prof)
    p.setdefault("aiding", {})["direction_std_deg"] = float(direction_std_deg)
    return p


def profile_section(res: Result, source: str, profile_path: str, prof: dict, aligned: str) -> dict:
    """The profile sections ``calibrate aiding`` writes: ``[aiding] tilt_model_std`` (and
    ``direction_std_deg`` where well defined) and ``[provenance.aiding]``: the input log and the
    profile run with (path, SHA-256, content digest), the filter, how the log was aligned, each
    estimate's std and effective number of updates, the axes' own values and the runs."""
    import datetime as dt

    from gins import __version__
    from gins import profile as profiles
    from gins.calib.imu_noise import file_sha256

    aid: dict = {"tilt_model_std_by_filter": {res.filter: res.tilt_model_std}}
    if res.direction_std_deg is not None:
        aid["direction_std_deg"] = res.direction_std_deg
    t = res.tilt
    prov = {
        "input": str(source), "input_sha256": file_sha256(source) or "",
        "profile": str(profile_path), "profile_digest": profiles.digest(prof),
        "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "tool": f"gins {__version__} calibrate aiding", "filter": res.filter, "aligned": aligned,
        "method": "innovation covariance matching (Mehra 1970), weights 1/S, iterated",
        "tilt_model_std_std": t.value_std, "tilt_excess_var": t.var, "tilt_excess_var_std": t.var_std,
        "tilt_excess_var_per_axis": t.per_axis, "tilt_floor": TILT_FLOOR,
        "tilt_at_floor": bool(t.var < TILT_FLOOR**2),
        "tilt_updates": t.n, "tilt_updates_effective": t.n_effective, "tilt_gated_share": t.gated,
        "runs": len(res.history), "converged": res.converged,
        "nis_tilt": res.nis.get("tilt", float("nan")), "nis_tilt_used": res.nis_used_tilt,
        "direction": res.direction_reason,
    }
    if res.dr is not None:
        prov.update(direction_excess_var=res.dr.var, direction_excess_var_std=res.dr.var_std,
                    direction_updates=res.dr.n, direction_updates_effective=res.dr.n_effective,
                    direction_gated_share=res.dr.gated,
                    direction_excess_per_component=res.dr.per_axis)
        if res.direction_std_deg is not None:
            prov["direction_std_deg_std"] = float(res.dr.value_std / DEG)
    if "dr_velocity" in res.nis:
        prov["nis_dr_velocity"] = res.nis["dr_velocity"]
    prov = {k: v for k, v in prov.items() if not (isinstance(v, float) and not np.isfinite(v))}
    return {"aiding": aid, "provenance": {"aiding": prov}}
