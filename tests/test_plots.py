"""Tests for the run plots' helpers (plots.py)."""

import numpy as np
import pytest

from satqnet_core.plots import minmax_decimate


@pytest.mark.parametrize("n, columns", [(14400, 1100), (14401, 1100), (5000, 7), (2201, 1100)])
def test_decimation_keeps_every_columns_envelope_in_time_order(n, columns):
    rng = np.random.default_rng(n)
    x = np.arange(n) * 1.0
    y = np.cumsum(rng.normal(size=n))
    xd, yd = minmax_decimate(x, y, columns)
    assert xd.size < n and xd.size <= 2 * columns + 2
    assert np.all(np.diff(xd) > 0)  # original samples, in drawing order
    assert xd[0] == x[0] and xd[-1] == x[-1]
    assert np.array_equal(y[xd.astype(int)], yd)
    per = -(-n // columns)  # samples per run, as the function splits them
    col_full = np.arange(n) // per
    col_kept = xd.astype(int) // per
    for c in np.unique(col_full):
        full = y[col_full == c]
        kept = yd[col_kept == c]
        assert kept.min() == full.min() and kept.max() == full.max()


def test_decimation_passes_short_or_non_finite_series_through():
    x = np.arange(100.0)
    y = np.sin(x)
    assert minmax_decimate(x, y, 50)[1] is y  # n <= 2 * columns: nothing to gain
    y_nan = np.sin(np.arange(10000.0))
    y_nan[17] = np.nan
    assert minmax_decimate(np.arange(10000.0), y_nan, 100)[1] is y_nan
