"""The accelerometer's bias from a tumble's static samples (``gins.calib.accel_bias``), and what it
does for the magnetometer calibration's dip constraint: checked against numpy-made spheres and
against the simulator's true bias and true hard/soft iron."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gins.calib import accel_bias, mag, mag_log
from gins.sim import simulate
from gins.sim.defaults import SIM_TRUTH
from gins.units import G0


def _sphere(rng, n, bias, noise, g=G0):
    u = rng.standard_normal((n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return g * u + bias + noise * rng.standard_normal((n, 3))


def test_bias_and_its_std_on_spheres_over_seeds():
    bias = np.array([0.012, -0.02, 0.03])
    z = []
    for seed in range(40):
        rng = np.random.default_rng(seed)
        fit = accel_bias.fit(_sphere(rng, 400, bias, 0.01))
        z.append((fit.bias - bias) / np.sqrt(np.diag(fit.covariance)))
    z = np.concatenate(z)
    # 120 normalized errors: their rms is 1 within sampling (+-0.13 at 2 sigma)
    assert 0.85 < np.sqrt(np.mean(z**2)) < 1.15
    assert np.abs(z).max() < 4.0


def test_unobservable_direction_keeps_its_prior():
    # level only (a turn about z does not change f): the z bias is confounded with |g|
    rng = np.random.default_rng(1)
    f = np.column_stack([np.zeros(500), np.zeros(500), np.full(500, G0)])
    f += np.array([0.02, -0.01, 0.0]) + 0.002 * rng.standard_normal((500, 3))
    fit = accel_bias.fit(f, bias_std=0.05, gravity_std=0.05)
    sd = np.sqrt(np.diag(fit.covariance))
    # x and y of a level sensor move |f| only to second order: nothing seen, the prior stays
    assert sd[0] == pytest.approx(0.05, rel=0.02) and sd[1] == pytest.approx(0.05, rel=0.02)
    # z and |g| share one sum: each keeps 1/sqrt(2) of its prior
    assert sd[2] == pytest.approx(0.05 / np.sqrt(2), rel=0.02)


def test_fewer_than_ten_rows_give_none():
    assert accel_bias.fit(np.full((9, 3), G0 / np.sqrt(3))) is None
    f = np.full((20, 3), np.nan)
    assert accel_bias.fit(f) is None


def _tumble(seed):
    lg = simulate("mag-tumble", duration=300, imu_rate=50, aiding_rate=10, seed=seed)
    grav: dict = {}
    _, m, g, _, _, _ = mag_log.samples(lg, gravity=grav)
    return lg, m, g, grav


def test_tumble_bias_against_the_simulators():
    for seed in (500, 501, 502):
        lg, _, _, grav = _tumble(seed)
        truth = lg["truth"][["ba_x", "ba_y", "ba_z"]].to_numpy().mean(axis=0)
        # measured: within 0.23 mm/s^2 of the log's mean true bias (its Gauss-Markov part moves by
        # ~1 mm/s^2 over the 300 s), on a bias of 2-4 mm/s^2
        assert np.abs(grav["accel_bias"] - truth).max() < 0.5e-3, (seed, grav["accel_bias"], truth)


def test_mag_field_error_covers_the_true_error():
    """The calibration's predicted field error (its parameter covariance) against the error of
    the fitted (b, W) from the simulator's true ones, over field directions all round. With the
    accelerometer bias left in the gravity direction the dip constraint pulled the hard iron by
    6-8 nT on z, the same over seeds: the true error was 2.34x the predicted (12 seeds)."""
    mp = SIM_TRUTH["mag"]
    b_true = np.asarray(mp["hard_iron_T"])
    A_true = np.linalg.inv(np.asarray(mp["soft_iron"]))
    u = mag.fibonacci_sphere(100)
    ratios = []
    for seed in range(500, 506):
        lg, m, g, grav = _tumble(seed)
        F = json.loads(lg.meta["sim.mag"])["field_norm_T"]
        cal = mag.calibrate(m, F, g, g_bias_cov=grav["accel_bias_cov"])
        h = (b_true + F * u @ A_true.T - cal.hard_iron) @ cal.soft_iron.T
        ratios.append(np.sqrt(np.mean((h - F * u) ** 2)) / mag.field_error(cal))
    rms = float(np.sqrt(np.mean(np.square(ratios))))
    assert 0.75 < rms < 1.5, ratios      # measured 1.13 on these seeds (1.07 over 12)


def test_consider_term_grows_with_the_bias_uncertainty():
    lg, m, g, grav = _tumble(503)
    F = json.loads(lg.meta["sim.mag"])["field_norm_T"]
    e0 = mag.field_error(mag.calibrate(m, F, g))
    e1 = mag.field_error(mag.calibrate(m, F, g, g_bias_cov=np.eye(3) * 0.005**2))
    # measured 2.13e-9 without, 1.20e-8 with a 5 mm/s^2 bias std: the dip direction's 0.5 mrad
    # tilt error over a 55 uT field
    assert 4 * e0 < e1 < 10 * e0
