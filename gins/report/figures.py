"""Figures in the manner of the paper's Figs. 6-15: errors over time, every filter overlaid,
with each filter's own +-3 sigma envelope; and the track."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from gins.io.atomic import atomic_file
from gins.report.metrics import enu
from gins.units import NS

STD = {"heading": "heading_std", "pitch": "pitch_std", "roll": "roll_std", "east": "lon_std", "north": "lat_std",
       "up": "alt_std"}
UNIT = {"heading": "deg", "pitch": "deg", "roll": "deg", "east": "m", "north": "m", "up": "m"}


def _save(fig, path):
    with atomic_file(path) as fh:
        fig.savefig(fh, format="png", dpi=100)
    plt.close(fig)


def error_figure(q: str, ref: str, series: dict, solutions: dict, t0: int, path: str) -> bool:
    """One quantity against one reference, all filters; False when there is nothing to plot."""
    fig, ax = plt.subplots(figsize=(9, 3.6))
    any_data = False
    for i, (name, s) in enumerate(series.items()):
        e = s.get(ref)
        if e is None or q not in e.columns or not np.isfinite(e[q]).any():
            continue
        any_data = True
        col = f"C{i}"
        t = (e["t"].to_numpy() - t0) / NS
        ax.plot(t, e[q], ".-" if ref == "gps" else "-", color=col, lw=1, ms=3, label=name)
        nav = solutions[name]
        sd = STD.get(q)
        if sd in nav.columns:
            tn = (nav["t"].to_numpy() - t0) / NS
            ax.fill_between(tn, -3 * nav[sd], 3 * nav[sd], color=col, alpha=0.08, lw=0)
            ax.plot(tn, 3 * nav[sd], color=col, lw=0.5, ls="--")
            ax.plot(tn, -3 * nav[sd], color=col, lw=0.5, ls="--")
    if not any_data:
        plt.close(fig)
        return False
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("time since start [s]")
    ax.set_ylabel(f"{q} error [{UNIT[q]}]")
    ax.set_title(f"{q} error against {ref} (dashed: each filter's +-3 sigma)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    _save(fig, path)
    return True


def track_figure(solutions: dict, reference, origin, path: str) -> None:
    """The tracks; a glider's underwater part coloured by its 1-sigma horizontal uncertainty."""
    fig, ax = plt.subplots(figsize=(7, 7))
    sc = None
    for i, (name, nav) in enumerate(solutions.items()):
        if nav.attrs.get("gins", {}).get("meta", {}).get("diverged"):
            continue  # a diverged solution would only set the axes' scale
        p = enu(nav, origin)
        ax.plot(p[:, 0], p[:, 1], color=f"C{i}", lw=1.2, label=name)
        under = -nav["alt"].to_numpy() > 2.0 if "alt" in nav.columns else np.zeros(len(nav), bool)
        if i == 0 and under.any():
            sig = np.hypot(nav["lat_std"].to_numpy(), nav["lon_std"].to_numpy()) / np.sqrt(2)
            step = max(1, int(under.sum() // 3000))
            idx = np.flatnonzero(under)[::step]
            sc = ax.scatter(p[idx, 0], p[idx, 1], c=sig[idx], s=4, cmap="viridis", zorder=3)
    if sc is not None:
        fig.colorbar(sc, ax=ax, shrink=0.7, label=f"{next(iter(solutions))}: 1-sigma horizontal [m] (underwater)")
    for name, style in (("truth", dict(color="k", lw=1, ls="--")), ("dr", dict(color="0.5", lw=1, ls=":"))):
        if name in reference.streams and len(reference[name]):
            p = enu(reference[name], origin)
            ax.plot(p[:, 0], p[:, 1], label=name, **style)
    if "gps" in reference.streams and len(reference["gps"]):
        p = enu(reference["gps"], origin)
        ax.plot(p[:, 0], p[:, 1], "k+", ms=5, label="GPS fixes")
    ax.set_aspect("equal", "datalim")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_title("track (local ENU at the first fix)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)


def current_figure(solutions: dict, reference, t0: int, path: str) -> bool:
    """The ocean current estimate (east, north) with +-3 sigma, and the truth when the log has it."""
    have = [(n, nav) for n, nav in solutions.items() if "current_e" in nav.columns
            and not nav.attrs.get("gins", {}).get("meta", {}).get("diverged")]
    if not have:
        return False
    fig, axes = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    truth = reference.streams.get("truth")
    for ax, c in zip(axes, ("current_e", "current_n"), strict=True):
        for i, (name, nav) in enumerate(have):
            t = (nav["t"].to_numpy() - t0) / NS
            v, sd = nav[c].to_numpy(), nav[f"{c}_std"].to_numpy()
            ax.plot(t, v, color=f"C{i}", lw=1, label=name)
            ax.fill_between(t, v - 3 * sd, v + 3 * sd, color=f"C{i}", alpha=0.12, lw=0)
        if truth is not None and c in truth.columns:
            ax.plot((truth["t"].to_numpy() - t0) / NS, truth[c], "k--", lw=1, label="truth")
        ax.set_ylabel(f"{c.split('_')[1]} [m/s]")
        ax.grid(alpha=0.3)
    axes[0].set_title("ocean current (shaded: +-3 sigma)")
    axes[0].legend(fontsize=8, loc="upper right")
    axes[1].set_xlabel("time since start [s]")
    fig.tight_layout()
    _save(fig, path)
    return True
