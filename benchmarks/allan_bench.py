"""Allan-deviation benchmark: our overlapping ADEV of 10^7 samples x 6 axes against allantools.

    python benchmarks/allan_bench.py [--n 10000000]

Both compute the same taus (10 per decade, m <= n/10); allantools' ``oadev`` runs
axis by axis. Prints both times, the ratio, and the largest relative difference.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from gins.calib import allan


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10_000_000)
    args = ap.parse_args()
    import allantools

    rng = np.random.default_rng(0)
    y = rng.standard_normal((args.n, 6)) * 1e-4 + np.cumsum(rng.standard_normal((args.n, 6)), axis=0) * 1e-8
    tau0 = 0.01
    ms = allan.cluster_sizes(args.n, 10)
    taus = ms * tau0
    allan.oavar(y[:10000], tau0, ms[ms < 4000])  # compile (numba caches it for later runs)
    t0 = time.perf_counter()
    ours = np.sqrt(allan.oavar(y, tau0, ms))
    t_ours = time.perf_counter() - t0
    t0 = time.perf_counter()
    theirs = np.empty_like(ours)
    for a in range(6):
        _, ad, _, _ = allantools.oadev(y[:, a], rate=1 / tau0, data_type="freq", taus=taus)
        theirs[:, a] = ad
    t_theirs = time.perf_counter() - t0
    rel = np.max(np.abs(ours / theirs - 1))
    print(f"samples: {args.n} x 6 axes, {len(ms)} taus; numba kernel: {allan.HAVE_NUMBA}")
    print(f"gins oavar:       {t_ours:.2f} s")
    print(f"allantools oadev: {t_theirs:.2f} s (6 axes, one call each)")
    print(f"ratio allantools/gins: {t_theirs / t_ours:.1f}x  (target >= 1x)   max rel. difference {rel:.1e}")


if __name__ == "__main__":
    main()
