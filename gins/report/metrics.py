"""Error statistics of navigation solutions against references (docs/reports.md#errors-against-the-references).

Angles in degrees (heading errors wrapped to +-180), positions in metres in a
local ENU frame at the first GPS fix. References are brought to the solution's
times: the AHRS by angle-aware interpolation (never across gaps longer than
``max_gap_s``), GPS fixes matched to the nearest solution epoch (compared only
where a fix exists), truth by interpolation.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.stats import chi2

from gins import earth, frames
from gins.align.resample import resample
from gins.units import NS

QUANTITIES_ATT = ("heading", "pitch", "roll")


def stats(e: np.ndarray) -> dict:
    """RMSE, mean, std, max |e| and 95th percentile of |e| (NaNs ignored)."""
    e = np.asarray(e, dtype=float)
    e = e[np.isfinite(e)]
    if e.size == 0:
        return {"rmse": None, "mean": None, "std": None, "max": None, "p95": None, "n": 0}
    a = np.abs(e)
    return {"rmse": float(np.sqrt(np.mean(e**2))), "mean": float(np.mean(e)), "std": float(np.std(e)),
            "max": float(a.max()), "p95": float(np.percentile(a, 95)), "n": int(e.size)}


def attitude_errors(nav: pd.DataFrame, ref: pd.DataFrame, max_gap_s: float = 2.0) -> pd.DataFrame:
    """Solution minus reference attitude [deg] at the solution's times (NaN where not covered)."""
    r, _ = resample(ref[["t", "heading", "pitch", "roll"]], nav["t"].to_numpy(), max_gap_s)
    out = pd.DataFrame({"t": nav["t"]})
    out["heading"] = frames.wrap_180(nav["heading"].to_numpy() - r["heading"].to_numpy())
    out["pitch"] = nav["pitch"].to_numpy() - r["pitch"].to_numpy()
    out["roll"] = frames.wrap_180(nav["roll"].to_numpy() - r["roll"].to_numpy())
    return out


def true_reference(ahrs: pd.DataFrame, stream_meta: dict, meta: dict) -> tuple[pd.DataFrame, float | None]:
    """The reference attitude with a true heading, as the solution's: a ``magnetic`` one (its
    ``heading_reference``) plus the declination the solution used (its ``declination_deg``), which is
    returned (None: nothing added)."""
    decl = meta.get("declination_deg")
    if stream_meta.get("heading_reference", "true") != "magnetic" or decl is None or not float(decl):
        return ahrs, None
    out = ahrs[["t", "heading", "pitch", "roll"]].copy()
    out["heading"] = frames.wrap_360(out["heading"].to_numpy(dtype=float) + float(decl))
    return out, float(decl)


def local_origin(gps: pd.DataFrame | None, nav: pd.DataFrame) -> tuple[float, float, float]:
    """The ENU origin [rad, rad, m]: the first valid GPS fix, else the solution's first epoch."""
    if gps is not None and len(gps):
        ok = np.isfinite(gps["lat"]) & np.isfinite(gps["lon"])
        if "fix" in gps.columns:
            ok &= gps["fix"] >= 0
        if ok.any():
            r = gps[ok].iloc[0]
            alt = float(r["alt"]) if np.isfinite(r.get("alt", np.nan)) else 0.0
            return np.radians(float(r["lat"])), np.radians(float(r["lon"])), alt
    return np.radians(nav["lat"].iloc[0]), np.radians(nav["lon"].iloc[0]), float(nav["alt"].iloc[0])


def enu(df: pd.DataFrame, origin) -> np.ndarray:
    lat0, lon0, h0 = origin
    alt = df["alt"].to_numpy(dtype=float) if "alt" in df.columns else np.zeros(len(df))
    return earth.lla_to_enu(np.radians(df["lat"].to_numpy(dtype=float)), np.radians(df["lon"].to_numpy(dtype=float)),
                            np.nan_to_num(alt), lat0, lon0, h0)


def position_errors_gps(nav: pd.DataFrame, gps: pd.DataFrame, origin, tol_s: float | None = None) -> pd.DataFrame:
    """Solution minus GPS [m] (east, north, up) at each fix, the solution interpolated to the fix time."""
    ok = np.isfinite(gps["lat"]) & np.isfinite(gps["lon"])
    if "fix" in gps.columns:
        ok &= gps["fix"] >= 0
    g = gps[ok]
    tn = nav["t"].to_numpy()
    tg = g["t"].to_numpy()
    inside = (tg >= tn[0]) & (tg <= tn[-1])
    g, tg = g[inside], tg[inside]
    if len(g) == 0:
        return pd.DataFrame({"t": [], "east": [], "north": [], "up": []})
    pn = enu(nav, origin)
    at = np.stack([np.interp(tg, tn, pn[:, i]) for i in range(3)], -1)
    if tol_s is not None:
        i = np.clip(np.searchsorted(tn, tg), 1, len(tn) - 1)
        near = np.minimum(np.abs(tn[i] - tg), np.abs(tn[i - 1] - tg)) <= tol_s * NS
        at[~near] = np.nan
    pg = enu(g, origin)
    d = at - pg
    return pd.DataFrame({"t": tg, "east": d[:, 0], "north": d[:, 1], "up": d[:, 2]})


def truth_errors(nav: pd.DataFrame, truth: pd.DataFrame, origin) -> pd.DataFrame:
    r, _ = resample(truth, nav["t"].to_numpy(), 1.0)
    out = attitude_errors(nav, truth)  # from the truth itself: r is on the solution's epochs already
    pn, pt = enu(nav, origin), enu(r, origin)
    for i, c in enumerate(("east", "north", "up")):
        out[c] = pn[:, i] - pt[:, i]
    for c in ("v_e", "v_n", "v_u"):
        if c in r.columns and c in nav.columns:
            out[c] = nav[c].to_numpy() - r[c].to_numpy()
    return out


def effective_sample_size(x: np.ndarray) -> float:
    """The number of independent samples a correlated series is worth for its mean:
    N / (1 + 2 sum rho_k), the autocorrelations summed by Geyer's initial positive sequence (pairs
    rho_2m + rho_2m+1 while positive); between 1 and N."""
    x = np.asarray(x, dtype=float)
    n = x.size
    if n < 4:
        return float(max(n, 1))
    d = x - x.mean()
    var = d @ d / n
    if var <= 0:
        return float(n)
    f = np.fft.rfft(d, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:n] / (n * var)
    tau = -1.0  # 1 + 2 sum_{k>=1} rho_k = -rho_0 + 2 sum_{k>=0} rho_k
    for m in range(n // 2):
        pair = acf[2 * m] + acf[2 * m + 1]
        if pair <= 0:
            break
        tau += 2.0 * pair
    return float(np.clip(n / max(tau, 1e-12), 1.0, n))


def consistency(nav: pd.DataFrame, err: pd.DataFrame | None) -> dict:
    """NIS per sensor against its chi-square band; NEES (diagonal) against truth when given."""
    out = {"nis": {}}
    from gins.nav.measurements import DOF as dof
    for c in nav.columns:
        if c.startswith("nis_"):
            name = c[4:]
            v = nav[c].to_numpy()
            v = v[np.isfinite(v)]
            if v.size:
                k = dof.get(name, 1)
                lo, hi = chi2.ppf([0.025, 0.975], k * v.size) / v.size
                out["nis"][name] = {"mean": float(v.mean()), "dof": k, "band95": [float(lo), float(hi)],
                                    "n": int(v.size), "inside": bool(lo <= v.mean() <= hi)}
    if err is not None:
        cols = [("east", "lon_std"), ("north", "lat_std"), ("up", "alt_std"), ("v_e", "v_e_std"),
                ("v_n", "v_n_std"), ("v_u", "v_u_std"), ("heading", "heading_std"), ("pitch", "pitch_std"),
                ("roll", "roll_std")]
        terms = []
        for e_c, s_c in cols:
            if e_c in err.columns and s_c in nav.columns:
                terms.append((err[e_c].to_numpy() / nav[s_c].to_numpy()) ** 2)
        if terms:
            nees = np.sum(terms, axis=0)
            nees = nees[np.isfinite(nees)]
            k = len(terms)
            n_eff = effective_sample_size(nees)
            lo, hi = chi2.ppf([0.025, 0.975], k * n_eff) / n_eff
            out["nees"] = {"mean": float(nees.mean()), "dof": k, "band95": [float(lo), float(hi)],
                           "n": int(nees.size), "n_effective": float(n_eff),
                           "inside": bool(lo <= nees.mean() <= hi),
                           "note": "from the diagonal of P (cross terms neglected); the band for the effective "
                                   "number of independent epochs (consecutive errors are correlated)"}
    return out


def underwater_errors(nav: pd.DataFrame, err: pd.DataFrame) -> dict | None:
    """Horizontal error statistics over the underwater part (depth > 2 m) and the fraction of epochs
    whose east and north errors are both inside 3 sigma of the solution's own covariance."""
    if "alt" not in nav.columns:
        return None
    under = (-nav["alt"].to_numpy() > 2.0) & np.isfinite(err["east"].to_numpy())
    if not under.any():
        return None
    e, n = err["east"].to_numpy()[under], err["north"].to_numpy()[under]
    se, sn = nav["lon_std"].to_numpy()[under], nav["lat_std"].to_numpy()[under]
    inside = (np.abs(e) <= 3 * se) & (np.abs(n) <= 3 * sn)
    return {"horizontal": stats(np.hypot(e, n)), "east": stats(e), "north": stats(n),
            "inside_3sigma": float(inside.mean()), "n": int(under.sum())}


def current_errors(nav: pd.DataFrame, truth: pd.DataFrame) -> dict | None:
    if "current_e" not in nav.columns or "current_e" not in truth.columns:
        return None
    r, _ = resample(truth[["t", "current_e", "current_n"]], nav["t"].to_numpy(), 5.0)
    return {c: stats(nav[c].to_numpy() - r[c].to_numpy()) for c in ("current_e", "current_n")}


def dive_rows(nav: pd.DataFrame, truth: pd.DataFrame | None) -> list[dict]:
    """The solution's per-dive table, with the simulator's depth-averaged current when known."""
    dives = nav.attrs.get("gins", {}).get("dives")
    if dives is None or not len(dives):
        return []
    rows = []
    for d in dives.drop(columns=["t"], errors="ignore").to_dict("records"):
        if truth is not None and "current_e" in truth.columns:
            tt = truth["t"].to_numpy()
            sel = (tt >= d["t_down"]) & (tt <= d["t_up"])
            if sel.any():
                d["truth_dac_e"] = float(truth["current_e"].to_numpy()[sel].mean())
                d["truth_dac_n"] = float(truth["current_n"].to_numpy()[sel].mean())
                d["dac_error_e"] = d["dac_e"] - d["truth_dac_e"]
                d["dac_error_n"] = d["dac_n"] - d["truth_dac_n"]
        rows.append({k: (int(v) if isinstance(v, np.integer) else float(v) if isinstance(v, np.floating) else v)
                     for k, v in d.items()})
    return rows


def holdout_errors(nav: pd.DataFrame, gps: pd.DataFrame, origin, windows, t0_ns: int) -> dict | None:
    """Position errors against the fixes withheld from the filter."""
    if not windows or gps is None or not len(gps):
        return None
    tg = gps["t"].to_numpy()
    m = np.zeros(len(tg), dtype=bool)
    for a, b in windows:
        m |= (tg >= t0_ns + a * NS) & (tg <= t0_ns + b * NS)
    if not m.any():
        return None
    eg = position_errors_gps(nav, gps[m], origin)
    return {q: stats(eg[q]) for q in ("east", "north")}


def metrics(solutions: dict[str, pd.DataFrame], reference) -> tuple[dict, dict]:
    """The metrics.json object and the error series (for figures), per filter.

    A solution its filter marked as diverged gets ``"diverged": true`` and the time, and no error
    statistics: a runaway's RMSE is no result."""
    ahrs = reference.streams.get("ahrs")
    gps = reference.streams.get("gps")
    truth = reference.streams.get("truth")
    first = next(iter(solutions.values()))
    origin = local_origin(gps, first)
    out: dict = {"filters": {}, "origin": {"lat_deg": float(np.degrees(origin[0])),
                                           "lon_deg": float(np.degrees(origin[1])), "alt_m": origin[2]}}
    series: dict = {}
    for name, nav in solutions.items():
        meta = nav.attrs.get("gins", {}).get("meta", {})
        m: dict = {"diverged": bool(meta.get("diverged", False)), "diverged_at_s": meta.get("diverged_at_s"),
                   "gps": meta.get("gps"), "smoothed": meta.get("smoothed")}
        s: dict = {}
        out["filters"][name] = m
        series[name] = s
        if m["diverged"]:
            continue
        if ahrs is not None and len(ahrs) > 1:
            ref, m["ahrs_declination_added_deg"] = true_reference(ahrs, reference.stream_meta.get("ahrs", {}), meta)
            ea = attitude_errors(nav, ref)
            m["vs_ahrs"] = {q: stats(ea[q]) for q in QUANTITIES_ATT}
            s["ahrs"] = ea
        if gps is not None and len(gps):
            eg = position_errors_gps(nav, gps, origin)
            m["vs_gps"] = {q: stats(eg[q]) for q in ("east", "north")}
            if "alt" in gps.columns and np.isfinite(gps["alt"]).any() and gps["alt"].abs().max() > 0:
                m["vs_gps"]["up"] = stats(eg["up"])
            s["gps"] = eg
            ho = holdout_errors(nav, gps, origin, meta.get("holdout_s") or [], reference.t0())
            if ho:
                m["vs_holdout_gps"] = ho
        err_t = None
        if truth is not None and len(truth) > 1:
            err_t = truth_errors(nav, truth, origin)
            m["vs_truth"] = {q: stats(err_t[q]) for q in (*QUANTITIES_ATT, "east", "north", "up")}
            uw = underwater_errors(nav, err_t)
            if uw:
                m["vs_truth"]["underwater"] = uw
            cur = current_errors(nav, truth)
            if cur:
                m["vs_truth"]["current"] = cur
            s["truth"] = err_t
        rows = dive_rows(nav, truth)
        if rows:
            m["dives"] = rows
        m["consistency"] = consistency(nav, err_t)
    return out, series
