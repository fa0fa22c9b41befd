"""The tilt allowance and the DR velocity's direction noise estimated from a run's own innovations.

``gins calibrate aiding``'s library: ``calibrate`` runs the filter and matches, ``profile_section``
makes what is written: ``[aiding.tilt_model_std_by_filter]`` for the filter kind run (the
allowance is what that kind's own model leaves out: ekf and kf-rk4 need 0.03 m/s^2 where ekf-rk4
needs (2.3e-3, 8e-4, 1e-4) on the trolley, docs/navigation.md, tilt), ``[aiding] direction_std_deg`` where it is
well defined, and ``[provenance.aiding]``.

Innovation covariance matching (Mehra 1970; Mohamed and Schwarz 1999, "Adaptive Kalman filtering
for INS/GPS"): for a filter whose model is right, an update's innovation has the covariance
E[y y^T] = H P- H^T + R. The compensated tilt's R is what the model knows (the accelerometer's
white noise over the window, the compensation's variance from the speed noise) plus the allowance
diag(a_k^2) per body axis for what it leaves out (``[aiding] tilt_model_std``, docs/navigation.md,
tilt), so over the used compensated tilt updates i of the runs (one log, or several of one vehicle
pooled) on each body axis k

    a_k^2 = sum_i w_ik (y_ik^2 - (H P- H^T)_i,kk - R_known_i,kk) / sum_i w_ik,   w_ik = 1 / S_i,kk,

at least ``TILT_FLOOR`` (the excess can be negative: then the model's own terms already cover the
innovations, and the floor, far below the accelerometer's white noise in any window, stands for
"no allowance"). At the fixed point the mean of y_k^2 / S_kk over the updates is 1 on each axis,
every update counted on its own scale as the NIS counts it (weights 1/S^2, the Gaussian maximum
likelihood of one common variance, lean on the best-determined updates). Per axis, because the
axes miss different things: on the bundled trolley runs 2.25e-3 m/s^2 along the path (the speed
rate's compensation), 8.2e-4 across it (the turn's), nothing vertically; one value for the three
(6.04e-4 from trolley-rect) put the consistency test's tilt NIS below its band. P- depends on the
allowance: the filter is re-run at the new values until they move by less than ``TOLERANCE``
(``MAX_ITERATIONS`` runs at most; a damped step, ``_next``).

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

    value : the estimate (tilt: a (3,) [m/s^2] per body axis; DR: sigma_dir [deg]), after the floor
    var : its variance parameter before the floor (tilt: a^2 (3,) [(m/s^2)^2]; DR: sigma_dir^2 [rad^2])
    var_std : the std of ``var`` (sampling error over ``n_effective`` independent updates)
    n, n_effective : updates used, and what they are worth (tilt: per axis)
    gated : the share of the updates considered that the gate rejected (not in the estimate)
    per_axis : the DR's across-path excess horizontally, vertically [(m/s)^2 per update]
    """

    value: np.ndarray | float
    var: np.ndarray | float
    var_std: np.ndarray | float
    n: int
    n_effective: np.ndarray | float
    per_axis: list[float] = field(default_factory=list)
    gated: float = 0.0

    @property
    def value_std(self) -> np.ndarray | float:
        """The std of ``value`` (delta method: var_std / (2 value)), in ``value``'s unit; inf where
        ``var`` is not positive (at the floor the std is not defined)."""
        var = np.asarray(self.var, dtype=float)
        out = np.where(var > 0, np.asarray(self.var_std) / (2 * np.sqrt(np.maximum(var, 1e-300))), np.inf)
        return out if out.ndim else float(out)


def _ess(x: np.ndarray) -> float:
    from gins.report.metrics import effective_sample_size

    return effective_sample_size(x)


def compensated(u: UpdateTerms) -> np.ndarray:
    """(k,) bool: the tilt updates whose vehicle acceleration the speed log compensated (the
    measurement's fourth value, the speed used, is exactly 0 where nothing was: an update
    compensated at a speed of exactly 0 is left out with them)."""
    return u.z[:, 3] != 0.0


def tilt_match(u: UpdateTerms | list[UpdateTerms], allowance) -> Estimate:
    """The tilt allowance a (3,) [m/s^2] per body axis matching the used compensated tilt updates
    ``u`` of one run or several (logs of one vehicle, pooled) made with the allowance ``allowance``
    [m/s^2] (one number or per axis: their R holds allowance_k^2 on axis k)."""
    runs = [u] if isinstance(u, UpdateTerms) else list(u)
    a0 = np.broadcast_to(np.asarray(allowance, dtype=float), (3,))
    t_parts, w_parts = [], []
    n_comp = 0
    for v in runs:
        comp = compensated(v)
        sel = comp & v.used
        n_comp += int(comp.sum())
        S = np.diagonal(v.S[sel], axis1=1, axis2=2)
        hph = np.diagonal(v.HPH[sel], axis1=1, axis2=2)
        r_known = np.diagonal(v.R[sel], axis1=1, axis2=2) - a0**2
        t_parts.append(v.y[sel] ** 2 - hph - r_known)    # (n, 3) the excess per update and axis
        w_parts.append(1.0 / S)                          # normalized: at the fixed point mean(y_k^2 / S_kk) = 1
    t, w = np.concatenate(t_parts), np.concatenate(w_parts)
    n = len(t)
    if n < MIN_UPDATES:
        raise InputError(f"{n} compensated tilt updates used (at least {MIN_UPDATES} needed): the log needs a "
                         "speed stream and the vehicle near 1 g most of the time")
    a2 = (w * t).sum(axis=0) / w.sum(axis=0)
    resid = w * (t - a2)                    # each update's share of each axis's estimating equation
    std = np.array([_std(resid[:, k], w[:, k].sum()) for k in range(3)])
    ess = np.array([_ess(resid[:, k]) for k in range(3)])
    return Estimate(np.sqrt(np.maximum(a2, TILT_FLOOR**2)), a2, std, n, ess, [], float(1 - n / n_comp))


def _std(resid: np.ndarray, total_weight: float) -> float:
    """The std of a weighted mean sum w t / sum w from its updates' terms ``resid`` = sum w (t - mean)
    (one per update, correlated in time): sqrt(n var(resid) n / n_eff) / sum w."""
    n = len(resid)
    return float(np.sqrt(n * np.var(resid, ddof=1) * n / _ess(resid)) / total_weight)


def dr_match(u: UpdateTerms | list[UpdateTerms], direction_std_deg: float) -> Estimate | None:
    """The DR velocity's direction noise sigma_dir [deg] matching its used updates ``u`` (one run or
    several, pooled) at speeds of at least ``DR_MIN_SPEED`` in runs made with ``direction_std_deg``;
    None with fewer than ``MIN_UPDATES`` of them. ``value`` is NaN when the estimate is not well
    defined (see the module)."""
    runs = [u] if isinstance(u, UpdateTerms) else list(u)
    rows = []
    sig0 = (direction_std_deg * DEG) ** 2
    n_gated = 0
    terms = ((y, HPH, R, H, used, v.le) for v in runs for y, HPH, R, H, used in zip(v.y, v.HPH, v.R, v.H, v.used,
                                                                                   strict=True))
    for y, HPH, R, H, used, le in terms:
        Q, v = path_frame(H, le)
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
    tilt_model_std: list[float]  # m/s^2 per body axis (x, y, z), the value to write
    direction_std_deg: float | None   # deg, the value to write (None: not well defined, the profile's kept)
    direction_reason: str
    history: list[dict]
    converged: bool
    filter: str
    nis: dict                    # the last runs' mean NIS per sensor (gated updates included, as a report's)
    nis_used_tilt: float = float("nan")   # the last runs' mean NIS of their used compensated tilt updates
    nis_used_tilt_axis: list[float] = field(default_factory=list)   # its y_k^2 / S_kk per body axis


def _next(a: float, est: float, step: list[float]) -> float:
    """The next value after a run at ``a`` whose estimate is ``est``, towards the fixed point of
    est(a) = a: a + lam (est - a), the damping lam (``step`` [previous est - a, lam], updated in
    place) halved each time est - a changes sign. The plain step (lam = 1) oscillates where the
    estimate falls faster than the value rises (on a 150 s trolley run the across axis went 7.5e-4,
    2.0e-4, 7.3e-4, ... for 15 runs); a bracket of the runs either side of the fixed point goes
    stale when the other axes' values move it (the Husky's across axis stuck at 0.030 beside an
    estimate of 0.032). The result stays positive (lam <= 1)."""
    g = est - a
    if g * step[0] < 0:
        step[1] *= 0.5
    step[0] = g
    return float(a + step[1] * g)


def _pooled_nis(runs) -> dict:
    """The runs' mean NIS per sensor over all their epochs (gated updates included)."""
    out: dict = {}
    for r in runs:
        for c in r.nav.columns:
            v = r.nav[c].to_numpy()
            if c.startswith("nis_") and np.isfinite(v).any():
                out.setdefault(c[4:], []).append(v[np.isfinite(v)])
    return {k: float(np.concatenate(v).mean()) for k, v in out.items()}


def _used_tilt(runs) -> np.ndarray:
    """y_k^2 / S_kk (n, 3) of the runs' used compensated tilt updates."""
    rows = []
    for r in runs:
        u = r.updates["tilt"]
        sel = compensated(u) & u.used
        rows.append(u.y[sel] ** 2 / np.diagonal(u.S[sel], axis1=1, axis2=2))
    return np.concatenate(rows)


def calibrate(lg, prof: dict, filt: str = "ekf-rk4", opts=None, progress=None) -> Result:
    """Estimate ``[aiding] tilt_model_std`` per body axis (and ``direction_std_deg`` where well
    defined) for the aligned log ``lg`` (or a list of logs of one vehicle, their updates pooled)
    with the profile ``prof`` by innovation covariance matching, re-running ``filt`` until the
    estimates move by less than ``TOLERANCE``.

    ``opts``: the filter's ``Options`` (its tilt allowance and keep_updates are set here);
    ``progress(text)``, when given, is called after each run with a line saying where it stands.
    Raises ``InputError`` for a log the estimate cannot be made from (no speed, too few tilt
    updates)."""
    from gins.nav.filters import DIRECTION_STD_DEG, FILTERS, Options, _with_tilt_model, run_filter

    logs = list(lg) if isinstance(lg, list | tuple) else [lg]
    for one in logs:
        if "speed" not in one or "speed" not in one["speed"].columns or not len(one["speed"]):
            raise InputError(f"{one.source}: no speed stream: the tilt allowance is that of the compensated tilt, "
                             "which needs the speed log")
        if "imu" not in one:
            raise InputError(f"{one.source}: no imu stream")
    if filt not in FILTERS:
        raise InputError(f"unknown filter {filt!r} ({', '.join(FILTERS)})")
    opts = opts or Options()
    aid = prof.get("aiding", {})
    a = np.array(_with_tilt_model(opts, filt, aid).tilt_model_std)   # where the runs would start: the profile's
    d = float(aid.get("direction_std_deg", DIRECTION_STD_DEG))
    history: list[dict] = []
    a_br = [[0.0, 1.0] for _ in range(3)]
    d_br = [0.0, 1.0]
    converged = False
    names = ", ".join(str(one.source) for one in logs)
    for it in range(MAX_ITERATIONS):
        p = _with(prof, d)
        run_opts = replace(opts, tilt_model_std=tuple(float(x) for x in a), keep_updates=("tilt", "dr_velocity"),
                           smooth=False)
        runs = [run_filter(one, p, filt, run_opts) for one in logs]
        try:
            te = tilt_match([r.updates["tilt"] for r in runs], a)
        except InputError as exc:
            raise InputError(f"{names}: {exc}") from None
        de = dr_match([r.updates["dr_velocity"] for r in runs], d)
        nis = _pooled_nis(runs)
        used = _used_tilt(runs)
        row = {"iteration": it + 1, "tilt_model_std": a.tolist(), "direction_std_deg": d,
               "tilt_estimate": te.value.tolist(), "tilt_estimate_var": te.var.tolist(),
               "nis_tilt": nis.get("tilt"), "nis_dr_velocity": nis.get("dr_velocity"),
               "nis_tilt_used": float(used.sum(axis=1).mean())}
        if de is not None:
            row.update(direction_estimate_deg=de.value, direction_estimate_var=de.var)
        history.append(row)
        if progress is not None:
            progress(f"run {it + 1}: tilt_model_std {axes_text(a)} m/s^2 -> {axes_text(te.value)} "
                     f"(tilt NIS {nis.get('tilt', np.nan):.3f})"
                     + (f"; direction_std_deg {d:.3g} -> {de.value:.3g}" if de is not None else ""))
        new_a = np.array([_next(a[k], te.value[k], a_br[k]) for k in range(3)])
        new_d = d
        if de is not None and np.isfinite(de.value):
            new_d = _next(d, de.value, d_br)
        settled = bool(np.all(np.abs(te.value - a) / a < TOLERANCE)) and (
            de is None or not np.isfinite(de.value) or abs(de.value - d) / d < TOLERANCE)
        if settled:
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
    return Result(te, de, [float(x) for x in te.value], dir_out, reason, history, converged, filt, nis,
                  float(used.sum(axis=1).mean()), [float(x) for x in used.mean(axis=0)])


def tilt_std(est: Estimate) -> np.ndarray:
    """The std (3,) [m/s^2] of a tilt estimate's per-axis value; inf on an axis at the floor (its
    excess variance below ``TILT_FLOOR``^2, negative or not: the value written is the floor, whose
    std is not defined). One rule for the CLI's text and JSON and the provenance."""
    return np.where(np.asarray(est.var) < TILT_FLOOR**2, np.inf, np.asarray(est.value_std, dtype=float))


def axes_text(a) -> str:
    """Three per-axis values, short: "x 0.0024, y 0.00087, z 0.000165"."""
    return ", ".join(f"{k} {v:.3g}" for k, v in zip("xyz", np.asarray(a, dtype=float), strict=True))


def _with(prof: dict, direction_std_deg: float) -> dict:
    """``prof`` with ``[aiding] direction_std_deg`` set (a copy)."""
    import copy

    p = copy.deepcopy(prof)
    p.setdefault("aiding", {})["direction_std_deg"] = float(direction_std_deg)
    return p


def profile_section(res: Result, sources, profile_path: str, prof: dict, aligned: str) -> dict:
    """The profile sections ``calibrate aiding`` writes: ``[aiding.tilt_model_std_by_filter]`` for
    the filter kind run, per body axis (and ``[aiding] direction_std_deg`` where well defined), and
    ``[provenance.aiding]``: the input logs (``sources``: one path or several) and the profile run
    with (path, SHA-256, content digest), the filter, how the logs were aligned, each estimate's
    std and effective number of updates (per axis; an axis at the floor has none) and the runs."""
    import datetime as dt

    from gins import __version__
    from gins import profile as profiles
    from gins.calib.imu_noise import file_sha256

    paths = [str(x) for x in ([sources] if isinstance(sources, str | bytes) or not hasattr(sources, "__iter__")
                              else sources)]
    aid: dict = {"tilt_model_std_by_filter": {res.filter: res.tilt_model_std}}
    if res.direction_std_deg is not None:
        aid["direction_std_deg"] = res.direction_std_deg
    t = res.tilt
    vstd = tilt_std(t)
    floor = ~np.isfinite(vstd)
    prov = {
        "input": paths[0] if len(paths) == 1 else paths,
        "input_sha256": (file_sha256(paths[0]) or "") if len(paths) == 1 else [file_sha256(x) or "" for x in paths],
        "profile": str(profile_path), "profile_digest": profiles.digest(prof),
        "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "tool": f"gins {__version__} calibrate aiding", "filter": res.filter, "aligned": aligned,
        "method": "innovation covariance matching (Mehra 1970) per body axis, weights 1/S, iterated",
        "tilt_model_std_std": {k: float(v) for k, v, f in zip("xyz", vstd, floor, strict=True) if not f},
        "tilt_excess_var": [float(v) for v in t.var], "tilt_excess_var_std": [float(v) for v in t.var_std],
        "tilt_floor": TILT_FLOOR, "tilt_at_floor": [bool(f) for f in floor],
        "tilt_updates": t.n, "tilt_updates_effective": [float(v) for v in t.n_effective],
        "tilt_gated_share": t.gated,
        "runs": len(res.history), "converged": res.converged,
        "nis_tilt": res.nis.get("tilt", float("nan")), "nis_tilt_used": res.nis_used_tilt,
        "nis_tilt_used_per_axis": res.nis_used_tilt_axis,
        "direction": res.direction_reason,
    }
    if not prov["tilt_model_std_std"]:
        del prov["tilt_model_std_std"]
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
