"""Which states make a pipeline run's NEES: the time-mean of each (error / std)^2 term.

    gins pipeline sample_logs/glider-sawtooth.mcap -o /tmp/g
    python benchmarks/nees_terms.py /tmp/g ekf-rk4 ekf

Reads OUT/aligned (its truth) and OUT/nav/<filter>/nav.parquet (and forward.parquet when the run
was smoothed); prints the nine terms the report's NEES sums (gins.report.metrics.consistency:
east, north, up, v_e, v_n, v_u, heading, pitch, roll, each error over the solution's own std),
their total, and the total over twelve consecutive pieces of the log. Issue 13: the bundled
dive's smoothed NEES of 36.3 was 32.1 from `up`, the depth stream's clock offset estimated at
+0.49 s for a true 0.
"""

from __future__ import annotations

import sys

import numpy as np
import pandas as pd

from gins.io import read_log
from gins.report.metrics import local_origin, truth_errors

COLS = [("east", "lon_std"), ("north", "lat_std"), ("up", "alt_std"), ("v_e", "v_e_std"), ("v_n", "v_n_std"),
        ("v_u", "v_u_std"), ("heading", "heading_std"), ("pitch", "pitch_std"), ("roll", "roll_std")]


def main() -> None:
    out, filters = sys.argv[1], sys.argv[2:] or ["ekf-rk4"]
    lg = read_log(out + "/aligned")
    for f in filters:
        for which in ("nav", "forward"):
            try:
                nav = pd.read_parquet(f"{out}/nav/{f}/{which}.parquet")
            except FileNotFoundError:
                continue
            err = truth_errors(nav, lg["truth"], local_origin(lg["gps"], nav))
            terms = {e: (err[e].to_numpy() / nav[s].to_numpy()) ** 2 for e, s in COLS}
            total = sum(terms.values())
            print(f"{f} {which}: NEES {np.nanmean(total):.2f} = "
                  + " + ".join(f"{k} {np.nanmean(v):.2f}" for k, v in terms.items()))
            print("   by twelfths:", " ".join(f"{np.nanmean(b):.1f}" for b in np.array_split(total, 12)))


if __name__ == "__main__":
    main()
