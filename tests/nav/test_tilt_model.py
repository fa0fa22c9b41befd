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
    assert filters._with_tilt_model(Options(**given), "ekf-rk4", aid).tilt_model_std == want


def test_filter_kind_default(monkeypatch):
    monkeypatch.setitem(filters.TILT_MODEL_STD, "ekf", 0.007)
    assert filters._with_tilt_model(Options(), "ekf", {}).tilt_model_std == 0.007
    assert filters._with_tilt_model(Options(), "ekf-rk4", {}).tilt_model_std == filters.TILT_MODEL_STD["ekf-rk4"]
