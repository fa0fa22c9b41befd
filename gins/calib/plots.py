"""Figures of the calibrations (matplotlib, no display needed)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from gins.calib import allan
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
            ax.loglog(taus, np.sqrt(allan.model_avar(taus, f.K1, f.K2, f.K3, f.T)), "C3-", lw=2,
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
