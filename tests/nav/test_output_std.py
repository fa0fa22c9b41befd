"""The solution's stds from the full error covariance (issue 13): Euler-angle stds through the
attitude's whole 3x3 phi block (not its diagonal), and a 21-state bias's std with the strongly
negative cross-covariance of its Gauss-Markov and random-walk parts (not their hypot). Checked
against the run's own full covariances by an independent route: finite differences of the
Euler angles of (I - [phi x]) C for the Jacobian."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from gins import frames
from gins.align import align
from gins.io import read_log
from gins.nav.filters import Options, run_filter
from gins.nav.state import ins_layout
from gins.sim.defaults import SIM_TRUTH

ROOT = Path(__file__).resolve().parents[2]


def _euler(C):
    return np.array(frames.quat_to_euler(frames.dcm_to_quat(C)))


def test_stds_from_the_full_covariance():
    lg = read_log(ROOT / "sample_logs" / "trolley-rect.mcap")
    al = align(lg, offsets=json.loads(lg.meta["sim.true_offsets_s"])).log
    r = run_filter(al, SIM_TRUTH, "ekf-rk4", Options(states=21, keep_cov=True))
    lay = ins_layout(21)
    P = r.covariances
    nav = r.nav
    rows = np.linspace(5, len(nav) - 1, 12).astype(int)
    att = lay.e("ATT")
    for i in rows:
        C = frames.euler_to_dcm(*np.radians(nav[["heading", "pitch", "roll"]].to_numpy()[i]))
        J = np.zeros((3, 3))
        for k in range(3):
            d = np.zeros(3)
            d[k] = 1e-6
            ep = _euler((np.eye(3) - frames.skew(d)) @ C)
            em = _euler((np.eye(3) + frames.skew(d)) @ C)
            J[:, k] = frames.wrap_pi(ep - em) / 2e-6
        sd = np.degrees(np.sqrt(np.diag(J @ P[i][att, att] @ J.T)))
        got = nav[["heading_std", "pitch_std", "roll_std"]].to_numpy()[i]
        assert np.allclose(got, sd, rtol=1e-5), (i, got, sd)


def test_bias_sum_variance_with_its_cross_covariance():
    """The engine's covariance summary of a 21-state bias (Gauss-Markov + random walk) is the
    variance of the sum, a^T P a, on a covariance whose two parts are strongly anti-correlated
    (as they become once the sum is observed): their hypot would be several times too wide."""
    from gins.nav.engine import SUMMARY_EXTRA, summarize

    lay = ins_layout(21)
    n = lay.n_err
    P = np.eye(n)
    for gm, rw in (("BA", "BA_RW"), ("BG", "BG_RW")):
        for j in range(3):                      # the parts 1.0 each, correlation -0.98
            ia, ib = lay.e(gm).start + j, lay.e(rw).start + j
            P[ia, ib] = P[ib, ia] = -0.98
    assert np.all(np.linalg.eigvalsh(P) > 0)
    le = np.ascontiguousarray(lay.err, dtype=np.int64)
    row = np.zeros(n + SUMMARY_EXTRA)
    summarize(P, le, row)
    for k, (gm, rw) in enumerate((("BA", "BA_RW"), ("BG", "BG_RW"))):
        for j in range(3):
            vec = np.zeros(n)
            vec[lay.e(gm).start + j] = vec[lay.e(rw).start + j] = 1.0
            assert abs(row[n + 9 + 3 * k + j] - vec @ P @ vec) < 1e-12
            assert np.sqrt(2.0) / np.sqrt(row[n + 9 + 3 * k + j]) > 7      # the hypot: 1.41 against 0.2
