"""Where the tilt and DR-velocity NIS of the estimated-profile consistency test come from, by component.

    python benchmarks/consistency_terms.py [--seeds 8] [--tilt-model-std 6e-4] [--direction-std-deg 0.05]

Runs ``tests/nav/test_consistency_estimated.py``'s trolley-rect runs (the same seeds, truth biases,
estimated clock offsets and per-seed magnetometer calibration: its own functions) through ekf-rk4 with
the smoother's records on (``Options(smooth=True)``), and prints

- the forward NEES against its band and its nine terms, each sensor's NIS against its band (as the test);
- for each tilt and DR-velocity update the filter used: its innovation y (as the kernel computed it)
  against its innovation covariance S = H P- H^T + R, component by component: the DR velocity in the
  path frame (along the water-relative direction C u, across it horizontally, across it vertically),
  the tilt per body axis; the mean of y_i^2 / S_ii, of y_i^2, of S_ii, of R_ii and of
  (H P- H^T)_ii, split into epochs with the speed below and above 0.3 m/s (the trolley's start and stop
  against its legs at 0.5 m/s).

The terms are the filter's own (``Options.keep_updates``; ``gins.nav.update_terms``, the one home of
the recomputation, which ``gins calibrate aiding`` matches): P- the smoother's record of the
covariance before the epoch's first update, the epoch's earlier updates applied (a tilt follows the
magnetometer heading of its stamp); H and R the measurement model's own (``innovation`` at the
epoch's updated state). A diagnostic: nothing of the run changes.

Measured (issue 13, session 9; 8 seeds): see ``tests/nav/test_consistency_estimated.py``'s docstring.
"""

from __future__ import annotations

import argparse
import copy
import importlib.util
from pathlib import Path

import numpy as np

from gins import profile
from gins.align import align
from gins.nav.filters import Options, run_filter
from gins.nav.measurements import DOF
from gins.nav.update_terms import path_frame
from gins.report.metrics import effective_sample_size, local_origin, truth_errors
from gins.sim import simulate

ROOT = Path(__file__).resolve().parents[1]
SLOW = 0.3   # m/s: epochs below this speed are counted apart (the start and the stop)


def _test_module():
    """The consistency test's module: its seeds, truth biases, calibration and bands (one home)."""
    path = ROOT / "tests" / "nav" / "test_consistency_estimated.py"
    spec = importlib.util.spec_from_file_location("_consistency_estimated", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _rows(u) -> list:
    """(y, S, R, H P- H^T, H, z, le) of each used update in ``u`` (``update_terms.UpdateTerms``)."""
    return [(u.y[k], u.S[k], u.R[k], u.HPH[k], u.H[k], u.z[k], u.le) for k in np.flatnonzero(u.used)]


def _path_frame(H: np.ndarray, le) -> np.ndarray:
    """Columns: along the DR velocity's direction, across it horizontally, across it vertically
    (``update_terms.path_frame``)."""
    return path_frame(H, le)[0]


def _table(title: str, rows, names, frame, speed) -> None:
    groups: dict[str, list] = {}
    for y, S, R, Pv, H, z, le in rows:
        Q = frame(H, le)
        yq, Sq, Rq, Pq = Q.T @ y, Q.T @ S @ Q, Q.T @ R @ Q, Q.T @ Pv @ Q
        key = "slow" if speed(z) < SLOW else "moving"
        groups.setdefault(key, []).append(np.r_[yq**2 / np.diag(Sq), yq**2, np.diag(Sq), np.diag(Rq), np.diag(Pq)])
    print(title)
    for key, g in groups.items():
        m = np.mean(g, axis=0)
        print(f"  {key} ({len(g)} updates)")
        for i, nm in enumerate(names):
            print(f"    {nm:9s} y^2/S {m[i]:.3f}   y^2 {m[3 + i]:.2e}   S {m[6 + i]:.2e}   R {m[9 + i]:.2e}"
                  f"   H P- H^T {m[12 + i]:.2e}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=None, help="the first N of the test's seeds (default: all)")
    ap.add_argument("--tilt-model-std", type=float, default=None, help="m/s^2 (default: the filter kind's)")
    ap.add_argument("--direction-std-deg", type=float, default=None, help="deg (default: the profile's)")
    a = ap.parse_args()
    T = _test_module()
    est = profile.load(ROOT / "calibration" / "estimated.toml")
    opts = Options(smooth=True, tilt_model_std=a.tilt_model_std, keep_updates=("tilt", "dr_velocity"))
    seeds = list(T.SEEDS)[:a.seeds] if a.seeds else list(T.SEEDS)
    nees_runs, nis_runs, terms, tilt_rows, dr_rows = [], {}, {}, [], []
    for seed in seeds:
        lg = simulate("trolley-rect", seed=seed, profile=T._truth_for(seed))
        al = align(lg, estimate=True).log
        prof = T._calibrated(est, seed)
        if a.direction_std_deg is not None:
            prof = copy.deepcopy(prof)
            prof.setdefault("aiding", {})["direction_std_deg"] = a.direction_std_deg
        res = run_filter(al, prof, "ekf-rk4", opts)
        nav = res.forward
        tilt_rows += _rows(res.updates["tilt"])
        dr_rows += _rows(res.updates["dr_velocity"])
        err = truth_errors(nav, al["truth"], local_origin(al["gps"], nav))
        tt = {e: (err[e].to_numpy() / nav[s].to_numpy()) ** 2 for e, s in T.COLS}
        for k, v in tt.items():
            terms.setdefault(k, []).append(np.nanmean(v))
        nees = sum(tt.values())
        nees_runs.append(nees[np.isfinite(nees)])
        for c in nav.columns:
            v = nav[c].to_numpy()
            if c.startswith("nis_") and np.isfinite(v).any():
                nis_runs.setdefault(c[4:], []).append(v[np.isfinite(v)])
    lo, hi = T._band(9, sum(effective_sample_size(x) for x in nees_runs))
    print(f"seeds {seeds[0]}-{seeds[-1]}, tilt_model_std {a.tilt_model_std}, direction_std_deg {a.direction_std_deg}")
    print(f"NEES {np.mean(np.concatenate(nees_runs)):.3f} [{lo:.3f}, {hi:.3f}] = "
          + " + ".join(f"{k} {np.mean(v):.2f}" for k, v in terms.items()))
    for name, rs in nis_runs.items():
        lo, hi = T._band(DOF[name], sum(effective_sample_size(x) for x in rs))
        print(f"NIS {name} {np.mean(np.concatenate(rs)):.3f} [{lo:.3f}, {hi:.3f}]")
    _table("DR velocity, path frame", dr_rows, ("along", "across-h", "across-v"), _path_frame, lambda z: z[0])
    _table("tilt, body axes", tilt_rows, ("x", "y", "z"), lambda H, le: np.eye(3), lambda z: z[3])


if __name__ == "__main__":
    main()
