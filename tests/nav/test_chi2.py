"""The chi-square quantile and tail of ``gins.nav.chi2`` (the gates and the NIS band, without
scipy) against ``scipy.stats.chi2``."""

from __future__ import annotations

import numpy as np
import pytest

from gins.nav.chi2 import chi2_ppf, chi2_sf

scipy_stats = pytest.importorskip("scipy.stats")

PROBS = [1e-6, 0.01, 0.3, 0.5, 0.6, 0.9, 0.95, 0.99, 0.999, 0.9999, 0.99999, 1 - 1e-7]


@pytest.mark.parametrize("dof", [1, 2, 3, 4, 5, 6, 9, 12])
def test_quantile_of_the_gates_dofs(dof):
    """Measured: within 2.3e-14 of scipy up to 12 degrees of freedom."""
    for p in PROBS:
        assert chi2_ppf(p, dof) == pytest.approx(scipy_stats.chi2.ppf(p, dof), rel=5e-14, abs=0), p


@pytest.mark.parametrize("dof", [50, 333, 2600, 12345, 50000])
def test_quantile_of_the_nis_windows_dofs(dof):
    """Measured: within 2.8e-13 of scipy up to 50,000 degrees of freedom."""
    for p in (0.01, 0.5, 0.999, 0.9999):
        assert chi2_ppf(p, dof) == pytest.approx(scipy_stats.chi2.ppf(p, dof), rel=6e-13, abs=0), p


def test_quantile_of_an_array_is_an_array():
    got = chi2_ppf(0.9999, np.array([1, 2, 3]))
    assert got.shape == (3,)
    np.testing.assert_allclose(got, scipy_stats.chi2.ppf(0.9999, [1, 2, 3]), rtol=5e-14)


@pytest.mark.parametrize("dof", [1, 3, 40, 2600])
def test_tail_is_scipys(dof):
    for x in np.r_[0.0, np.linspace(0.01, 4, 9) * dof]:
        want = scipy_stats.chi2.sf(x, dof)
        assert chi2_sf(x, dof) == pytest.approx(want, rel=1e-11, abs=1e-300), x


def test_tail_inverts_the_quantile():
    for dof in (1, 3, 2600):
        assert chi2_sf(chi2_ppf(0.999, dof), dof) == pytest.approx(0.001, rel=1e-10)


def test_the_ends_and_beyond_are_scipys():
    """p = 1 is a gate that rejects nothing (--gate 1), as it was with scipy."""
    for p in (0.0, 1.0, 1.5, -0.1):
        want = scipy_stats.chi2.ppf(p, 2)
        got = chi2_ppf(p, 2)
        assert (np.isnan(got) and np.isnan(want)) or got == want, p
