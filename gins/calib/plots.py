"""Figures of the calibrations (matplotlib, no display needed)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from gins.calib import allan, allan_model
from gins.io.atomic import atomic_file


def allan_figure(result: dict, path: str) -> None:
    """ADEV per axis with 68% confidence bars, the fitted model and its three components."""
    taus = result["taus"]
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.5), sharex=True)
    units = {"gyro": "rad/s", "accel": "m/s$^2$"}
    n = result["n_samples"]
    tau0 = 1 / result["sample_rate_hz"]
    for r, sensor in enumerate(("gyro", "accel")):
        for c, a in enumerate("xyz"):
            ax = axes[r, c]
            av = result["avar"][sensor][a]
            f = result["_fits"][sensor][a]
            alpha = allan._dominant_alpha(taus, f.K1, f.K2, f.K3, f.T)
            edf = allan.edf_simple(n + 1, np.round(taus / tau0), alpha)
            lo, hi = allan.avar_ci(av, edf)
            ad = np.sqrt(av)
            ax.errorbar(taus, ad, yerr=[ad - np.sqrt(lo), np.sqrt(hi) - ad], fmt="o", ms=3, color="k",
                        ecolor="0.6", label="overlapping ADEV (68% CI)")
            ax.loglog(taus, np.sqrt(allan_model.model_avar(taus, f.K1, f.K2, f.K3, f.T)), "C3-", lw=2,
                      label="fitted model")
            for (name, comp), col in zip(f.components.items(), ("C0", "C2", "C1"), strict=True):
                ok = comp > 0
                if ok.any():
                    ax.loglog(taus[ok], np.sqrt(comp[ok]), "--", color=col, lw=1, label=name.replace("_", "-"))
            ax.set_title(f"{sensor} {a}: K3={f.K3:.3g}, K1={f.K1:.3g}, T={f.T:.0f} s, K2={f.K2:.2g}", fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
            if c == 0:
                ax.set_ylabel(f"Allan deviation [{units[sensor]}]")
            if r == 1:
                ax.set_xlabel("cluster time tau [s]")
            top = np.nanmax(ad) * 3
            ax.set_ylim(np.nanmin(ad) / 5, top)
    axes[0, 0].legend(fontsize=8, loc="lower left")
    fig.suptitle(f"Allan deviation, {result['duration_s'] / 3600:.2f} h at {result['sample_rate_hz']:.0f} Hz")
    fig.tight_layout()
    with atomic_file(path) as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)


def mag_figure(m: np.ndarray, cal, path: str, validation: dict | None = None) -> None:
    """Raw and calibrated samples on three planes with the fitted circle; the norm before and after."""
    h = cal.apply(m)
    F = cal.field_norm
    ncol = 4
    fig, axes = plt.subplots(2, ncol, figsize=(4.2 * ncol, 8))
    pairs = ((0, 1, "x", "y"), (0, 2, "x", "z"), (1, 2, "y", "z"))
    circ = np.linspace(0, 2 * np.pi, 200)
    inl = cal.inlier_mask if cal.inlier_mask is not None else np.ones(len(m), bool)
    for k, (i, j, a, b) in enumerate(pairs):
        ax = axes[0, k]
        ax.plot(m[inl, i], m[inl, j], ".", ms=1.5, color="0.5", label="raw")
        ax.plot(m[~inl, i], m[~inl, j], "x", ms=4, color="C3", label="outliers")
        ax.set_title(f"raw {a}-{b}")
        ax.set_aspect("equal", "datalim")
        ax = axes[1, k]
        ax.plot(h[inl, i] * 1e6, h[inl, j] * 1e6, ".", ms=1.5, color="C0", label="calibrated")
        ax.plot(F * 1e6 * np.cos(circ), F * 1e6 * np.sin(circ), "k-", lw=1, label=f"|h| = F = {F * 1e6:.2f} uT")
        ax.set_aspect("equal", "datalim")
        ax.set_title(f"calibrated {a}-{b} [uT]")
        ax.set_xlabel(f"{a} [uT]")
        ax.set_ylabel(f"{b} [uT]")
    axes[0, 0].legend(fontsize=8)
    axes[1, 0].legend(fontsize=8)
    ax = axes[0, 3]
    raw_n = np.linalg.norm(m, axis=1)
    ax.plot(raw_n / np.median(raw_n), ".", ms=1, color="0.5", label="raw |m| / median")
    ax.plot(np.linalg.norm(h, axis=1) / F, ".", ms=1, color="C0", label="calibrated |h| / F")
    ax.set_title("field norm before and after")
    ax.set_xlabel("sample")
    ax.legend(fontsize=8)
    ax = axes[1, 3]
    if validation:
        c = validation["deviation_curve"]
        y = [np.nan if v is None else v for v in c["mean_error_deg"]]
        ax.plot(c["heading_deg"], y, "o-")
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xlabel("reference heading [deg]")
        ax.set_ylabel("heading error [deg]")
        ax.set_title(f"validation: RMS {validation['heading_rms_deg']:.2f} deg (n={validation['n']})")
    else:
        ax.text(0.5, 0.5, "no --validate log", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
    fig.suptitle(f"magnetometer calibration: {cal.model} model, residual {cal.norm_residual_pct:.3f}% of F, "
                 f"coverage {cal.coverage:.0%}, {cal.inliers}/{cal.n} inliers")
    fig.tight_layout()
    with atomic_file(path) as fh:
        fig.savefig(fh, format="png", dpi=100)
    plt.close(fig)
