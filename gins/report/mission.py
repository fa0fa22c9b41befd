"""The mission report of the dead-reckoning navigator: the depth-averaged current per dive with its
error bars beside the vehicle's own, the track with the fixes, each dive's depth profile, and the
check of the smoothed track against the fixes (metrics.json, report.html, PNG figures)."""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np
import pandas as pd

from gins.units import NS

MAX_LEGEND = 12   # dives named in a figure's legend (a long mission: none)
STRIDE = 2        # every other epoch drawn (the figures are 110 dpi: no visible difference)


def fix_residuals(nav: pd.DataFrame, fixes: pd.DataFrame) -> pd.DataFrame:
    """Each fix against the smoothed track at its time: east/north residual [m] and the track's own
    1-sigma there, per dive."""
    rows = []
    R = 6378137.0
    for dive, f in fixes.groupby("dive"):
        nv = nav[nav["dive"] == dive]
        if not len(nv):
            continue
        t = nv["t"].to_numpy()
        for _, r in f.iterrows():
            i = int(np.argmin(np.abs(t - r["t"])))
            lat0 = np.radians(r["lat"])
            rows.append({"dive": dive, "t": int(r["t"]), "used": bool(r.get("used", True)),
                         "east_m": np.radians(nv["lon"].iloc[i] - r["lon"]) * R * np.cos(lat0),
                         "north_m": np.radians(nv["lat"].iloc[i] - r["lat"]) * R,
                         "east_std_m": float(nv["lon_std"].iloc[i]), "north_std_m": float(nv["lat_std"].iloc[i])})
    return pd.DataFrame(rows)


def metrics(res) -> dict:
    dv = res.dives
    out: dict = {"dives": [], "failed": res.failed, "units": len(res.done) + len(res.skipped),
                 "mission_calibration": getattr(res, "calibration", None), "units_detail": getattr(res, "sources", {})}
    if len(dv):
        out["dives"] = json.loads(dv.to_json(orient="records"))
        d = dv[["dac_e", "dac_n"]].to_numpy() - dv[["vehicle_dac_e", "vehicle_dac_n"]].to_numpy()
        ok = np.isfinite(d).all(axis=1)
        if ok.any():
            out["vs_vehicle_dac"] = {"n": int(ok.sum()), "max_abs_e": float(np.abs(d[ok, 0]).max()),
                                     "max_abs_n": float(np.abs(d[ok, 1]).max()),
                                     "rms_e": float(np.sqrt(np.mean(d[ok, 0] ** 2))),
                                     "rms_n": float(np.sqrt(np.mean(d[ok, 1] ** 2)))}
    if len(res.fixes):
        fr = fix_residuals(res.nav, res.fixes)
        if len(fr):
            z = np.hypot(fr["east_m"] / np.maximum(fr["east_std_m"], 1e-9),
                         fr["north_m"] / np.maximum(fr["north_std_m"], 1e-9))
            inside = (np.abs(fr["east_m"]) <= 2 * fr["east_std_m"]) & (np.abs(fr["north_m"]) <= 2 * fr["north_std_m"])
            out["fixes"] = {"n": len(fr), "within_2sigma": int(inside.sum()), "max_normalized": float(z.max()),
                            "max_residual_m": float(np.hypot(fr["east_m"], fr["north_m"]).max())}
    return out


def table(dv: pd.DataFrame, styled: bool = False) -> str:
    """The per-dive table as text: ours beside the vehicle's."""
    from gins.cli.terminal import table as text_table

    if not len(dv):
        return "(no dives)"
    rows = [[str(r["dive"]), f"{r['dac_e']:+.4f} +- {r['dac_e_std']:.4f}", f"{r['vehicle_dac_e']:+.4f}",
             f"{r['dac_n']:+.4f} +- {r['dac_n_std']:.4f}", f"{r['vehicle_dac_n']:+.4f}", f"{r['max_depth']:.0f}"]
            for _, r in dv.iterrows()]
    return text_table("Dives: depth-averaged current (+-1 sigma) beside the vehicle's",
                      ["dive", "DAC east [m/s]", "vehicle", "DAC north [m/s]", "vehicle", "max depth [m]"], rows,
                      styled)


def _figures(res, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs = []
    dv = res.dives
    if len(dv):
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharex=True)
        x = np.arange(len(dv))
        for ax, c, name in ((axes[0], "e", "east"), (axes[1], "n", "north")):
            ax.errorbar(x - 0.08, dv[f"dac_{c}"], yerr=dv[f"dac_{c}_std"], fmt="o", capsize=3, label="gins (1 sigma)")
            if np.isfinite(dv[f"vehicle_dac_{c}"]).any():
                ax.plot(x + 0.08, dv[f"vehicle_dac_{c}"], "s", label="vehicle's own")
            ax.set_title(f"depth-averaged current, {name}")
            ax.set_ylabel("m/s")
            ax.set_xticks(x, dv["dive"].astype(str), rotation=45)
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=8)
        figs.append(_save(fig, out / "dac.png"))
    nav = res.nav
    labelled = nav["dive"].nunique() <= MAX_LEGEND
    fig, ax = plt.subplots(figsize=(6, 5))
    for dive, g in nav.groupby("dive"):
        ax.plot(g["lon"].to_numpy()[::STRIDE], g["lat"].to_numpy()[::STRIDE], lw=1,
                label=f"dive {dive}" if labelled else None)
    if len(res.fixes):
        ax.plot(res.fixes["lon"], res.fixes["lat"], "k+", ms=8, label="GPS fixes")
    ax.set_xlabel("longitude [deg]")
    ax.set_ylabel("latitude [deg]")
    ax.set_title("dead-reckoned track (smoothed)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    figs.append(_save(fig, out / "track.png"))
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for _, g in nav.groupby("dive"):
        t = (g["t"].to_numpy() - g["t"].iloc[0]) / NS / 3600
        ax.plot(t[::STRIDE], g["depth"].to_numpy()[::STRIDE], lw=0.8)
    ax.invert_yaxis()
    ax.set_xlabel("hours from the dive's start")
    ax.set_ylabel("depth [m]")
    ax.set_title("depth profiles")
    ax.grid(alpha=0.3)
    figs.append(_save(fig, out / "depth.png"))
    plt.close("all")
    return figs


def _save(fig, path: Path) -> str:
    with open(path, "wb") as f:
        fig.savefig(f, format="png", dpi=110, bbox_inches="tight")
    return str(path)


def mission_report(res, out_dir: str) -> dict:
    """metrics.json, the figures and report.html for a mission (the folder whole or not at all:
    ``report_folder``); returns the metrics (+ ``table``)."""
    from gins.report.build import report_folder

    with report_folder(out_dir) as tmp:
        return _write(res, tmp)


def _write(res, out: Path) -> dict:
    m = metrics(res)
    figs = _figures(res, out)
    with open(out / "metrics.json", "w") as f:
        json.dump(m, f, indent=2, default=float)
    rows = html.escape(table(res.dives))
    failed = "".join(f"<li>{html.escape(k)}: {html.escape(v)}</li>" for k, v in res.failed.items())
    imgs = "".join(f'<p><img src="{Path(p).name}" style="max-width:100%"></p>' for p in figs)
    fx = m.get("fixes")
    fx_line = (f"<p>Smoothed track against the fixes: {fx['within_2sigma']} of {fx['n']} within 2 sigma "
               f"(largest residual {fx['max_residual_m']:.1f} m).</p>") if fx else ""
    src = getattr(res, "sources", {})
    detail = "".join(f"<tr><td>{html.escape(str(k))}</td><td>{html.escape(str(v.get('heading')))}</td>"
                     f"<td>{html.escape(str(v.get('speed')))}</td><td>{html.escape(str(v.get('surface_drift')))}</td>"
                     f"<td>{html.escape('; '.join(v.get('warnings') or []))}</td></tr>" for k, v in src.items())
    cal = getattr(res, "calibration", None)
    cal_line = (f"<p>Magnetometer calibrated once for the mission from {html.escape(', '.join(cal['dives']))} "
                f"(norm residual {cal.get('norm_residual_pct', float('nan')):.2f}%).</p>") if cal else ""
    table_units = (f"<h2>Sources</h2>{cal_line}<table border=1 cellpadding=3><tr><th>dive</th><th>heading</th>"
                   f"<th>speed</th><th>surface drift</th><th>notes</th></tr>{detail}</table>") if detail else ""
    with open(out / "report.html", "w") as f:
        f.write(f"<!doctype html><html><head><meta charset='utf-8'><title>gins mission report</title></head><body>"
                f"<h1>gins mission report</h1><h2>Dives: depth-averaged current (+-1 sigma)</h2><pre>{rows}</pre>"
                f"{fx_line}{'<h2>Failed</h2><ul>' + failed + '</ul>' if failed else ''}{table_units}{imgs}"
                "</body></html>")
    m["table"] = table(res.dives)
    return m
