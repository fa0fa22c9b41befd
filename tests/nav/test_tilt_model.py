"""Which allowance the compensated tilt takes (``filters._with_tilt_model``): the option, then the
option's one allowance everywhere, then the profile's, then the filter kind's default."""

from __future__ import annotations

import pytest

from gins.nav import filters
from gins.nav.filters import Options


@pytest.mark.parametrize(("given", "aid", "want"), [
    ({"tilt_model_std": 0.001, "tilt_dynamic_std": 0.02}, {"tilt_model_std": 0.004, "tilt_dynamic_std": 0.05}, 0.001),
    ({"tilt_dynamic_std": 0.02}, {"tilt_model_std": 0.004, "tilt_dynamic_std": 0.05}, 0.02),
    ({}, {"tilt_model_std": 0.004, "tilt_dynamic_std": 0.05}, 0.004),
    ({}, {"tilt_dynamic_std": 0.05}, 0.05),
])
def test_precedence(given, aid, want):
    assert filters._with_tilt_model(Options(**given), "ekf-rk4", aid).tilt_model_std == (want,) * 3


def test_per_axis_allowance_reaches_each_axis_of_r():
    """Three values are the body axes' (x, y, z) allowances: each compensated tilt update's R gets
    each on its own axis (R_kk minus a one-value run's is a_k^2 - a^2, to rounding); an update the
    speed log does not compensate has neither (before, the test's updates were all compensated: the
    allowance put on every update passed it)."""
    from pathlib import Path

    import numpy as np

    from gins import profile
    from gins.align import align
    from gins.nav.filters import run_filter
    from gins.sim import simulate

    prof = profile.load(Path(__file__).resolve().parents[2] / "calibration" / "estimated.toml")
    al = align(simulate("trolley-rect", seed=3, duration=60)).log
    t = al["speed"]["t"].to_numpy()
    # no speed from 20 s to 35 s: those tilt updates are not compensated, and take tilt_dynamic_std (both runs)
    al.streams["speed"] = al["speed"][(t < t[0] + 20e9) | (t > t[0] + 35e9)].reset_index(drop=True)
    one, axes = 1e-3, (3e-3, 2e-3, 5e-4)
    u = {v: run_filter(al, prof, "ekf-rk4", Options(tilt_model_std=v, keep_updates=("tilt",), smooth=False))
         .updates["tilt"] for v in (one, axes)}
    d = np.diagonal(u[axes].R, axis1=1, axis2=2) - np.diagonal(u[one].R, axis1=1, axis2=2)
    comp = u[axes].z[:, 3] != 0
    assert comp.sum() > 30 and (~comp).sum() > 10, comp      # measured: 44 of 60 compensated
    assert np.isfinite(u[axes].R).all()
    np.testing.assert_allclose(d[comp], np.broadcast_to(np.array(axes) ** 2 - one**2, d[comp].shape), rtol=1e-6,
                               atol=1e-15)
    np.testing.assert_array_equal(d[~comp], 0.0)


def test_filter_kind_default(monkeypatch):
    monkeypatch.setitem(filters.TILT_MODEL_STD, "ekf", 0.007)
    assert filters._with_tilt_model(Options(), "ekf", {}).tilt_model_std == (0.007,) * 3
    assert filters._with_tilt_model(Options(), "ekf-rk4", {}).tilt_model_std == (filters.TILT_MODEL_STD["ekf-rk4"],) * 3


def test_body_acceleration_without_a_speed_fit_warns_of_nothing():
    """Where the speed log gives no fit (a gap) its variances are infinite: a rotation rate of 0 there
    made 0 x inf (NaN, a RuntimeWarning) inside the branch np.where discards. The variance counted
    instead is the centripetal term itself (0 here), finite."""
    import warnings

    import numpy as np

    from gins.nav.measurements.tilt import body_acceleration

    class _Aiding:
        def speed_fit(self, t):
            k = len(t)
            fit = np.arange(k) < 2
            inf = np.where(fit, 1e-4, np.inf)
            return np.full(k, 0.5), np.zeros(k), inf, inf

    t = np.arange(4) * 1e9
    w = np.zeros((4, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _, var, fit, _ = body_acceleration(_Aiding(), t, w)
    assert list(fit) == [True, True, False, False]
    assert np.all(np.isfinite(var)) and np.all(var[2:] == 0.0)
