"""The bias model: the nominal biases and their error states evolve alike, and the estimated
``ba_*``/``bg_*`` columns (those of nav.parquet) follow the simulator's true biases."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gins.align import align
from gins.nav import engine
from gins.nav.filters import Options, _noise, bias_time_constants, run_filter
from gins.nav.process import ins
from gins.nav.state import ins_layout
from gins.sim import simulate
from gins.sim.defaults import SIM_TRUTH

COLS = [f"{s}_{a}" for s in ("ba", "bg") for a in "xyz"]


@pytest.mark.parametrize("states", [15, 21])
def test_nominal_bias_and_its_error_decay_alike(states):
    """Over a step the nominal BA/BG change by the factor the error model's transition matrix
    gives their errors (21 states: e^(-dt/T), the Gauss-Markov part; 15 states: 1, the turn-on
    bias does not decay)."""
    lay = ins_layout(states)
    nz = _noise(SIM_TRUTH)
    T_a, T_g = bias_time_constants(lay, nz)
    x = np.zeros(lay.n_nom)
    x[lay.n("ATT")] = [1.0, 0.0, 0.0, 0.0]
    x[lay.n("POS")] = [0.7, 0.2, 10.0]
    b_a, b_g = np.array([2e-3, -3e-3, 4e-3]), np.array([2e-4, -1.5e-4, 3e-4])
    x[lay.n("BA")], x[lay.n("BG")] = b_a, b_g
    g, a = np.zeros(3), np.array([0.0, 0.0, 9.8])
    dt = 20.0
    x1 = ins.propagate(x.copy(), lay.nom, g, a, g, a, dt, 4, True, T_a, T_g)
    n = lay.n_err
    F = ins.system(x, lay.nom, lay.err, a, T_a, T_g, n)
    Q = np.zeros((n, n))
    _, _, Phi = engine.predict(np.eye(n), np.zeros(n), F, F, Q, Q, dt, engine.MODE_EKF_RK4, True)
    ea, eg = np.arange(n)[lay.e("BA")], np.arange(n)[lay.e("BG")]
    # RK4 of a linear decay over dt/T <= 0.25 is good to (dt/T)^5/120 < 1e-5 relative
    assert np.allclose(x1[lay.n("BA")] / b_a, np.diag(Phi[np.ix_(ea, ea)]), rtol=2e-5)
    assert np.allclose(x1[lay.n("BG")] / b_g, np.diag(Phi[np.ix_(eg, eg)]), rtol=2e-5)
    expect_a = np.exp(-dt / nz["a"][0]) if states == 21 else np.ones(3)
    assert np.allclose(x1[lay.n("BA")] / b_a, expect_a, rtol=1e-12)


# RMS over three seeds of the estimate minus the truth over the second half of a 1200 s
# rectangle (15 states), about twice what was measured: ba 0.84e-3, 1.19e-3, 0.21e-3 m/s^2,
# bg 2.5e-5, 2.6e-5, 5.9e-5 rad/s (the curvature noise on its own body axis; spread over the
# three axes, before: ba 1.10e-3, 1.08e-3, 0.21e-3, and over ten seeds ba_x 1.51e-3 -> 0.71e-3,
# ba_y 1.38e-3 -> 1.03e-3; with the turn-on bias in a decaying Gauss-Markov state, before that:
# 1.88e-3, 1.54e-3, 0.21e-3; 2.6e-5, 2.9e-5, 6.0e-5)
BOUND = dict(zip(COLS, [1.7e-3, 2.1e-3, 4.3e-4, 5.1e-5, 5.5e-5, 1.2e-4], strict=True))
# mean of (error / std)^2 per column: each run's error is nearly constant over the half, so
# three runs are about three samples of one degree of freedom: chi2(3)/3 at 97.5% is 3.1
# (measured 0.43-0.98; 0.11-0.99 with the curvature noise spread over the three axes; before
# that 13.2 and 8.0 for ba_x, ba_y: the decaying state's std shrank to the Gauss-Markov part's
# while the turn-on bias stayed)
NEES_BOUND = 3.1


def test_estimated_biases_against_the_simulator_truth():
    err2, nz2 = [], []
    for seed in (1, 2, 3):
        lg = simulate("trolley-rect", duration=1200.0, seed=seed)
        al = align(lg, offsets=json.loads(lg.meta["sim.true_offsets_s"])).log
        nav = run_filter(al, SIM_TRUTH, "ekf-rk4", Options(states=15)).nav
        tr = al["truth"]   # the simulator's total bias per axis (turn-on + random walk + Gauss-Markov)
        idx = np.clip(np.searchsorted(tr["t"].to_numpy(), nav["t"].to_numpy()), 0, len(tr) - 1)
        half = slice(len(nav) // 2, None)
        e = nav[COLS].to_numpy()[half] - tr[COLS].to_numpy()[idx][half]
        sd = nav[[c + "_std" for c in COLS]].to_numpy()[half]
        err2.append(np.mean(e**2, axis=0))
        nz2.append(np.mean((e / sd) ** 2, axis=0))
    rms = np.sqrt(np.mean(err2, axis=0))
    nees = np.mean(nz2, axis=0)
    for c, r, v in zip(COLS, rms, nees, strict=True):
        print(f"{c}: RMS {r:.3e} (bound {BOUND[c]:.1e}), mean (e/std)^2 {v:.2f}")
    assert all(r < BOUND[c] for c, r in zip(COLS, rms, strict=True))
    assert (nees < NEES_BOUND).all()
