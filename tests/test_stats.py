"""Tests of satqnet_core.stats (MODEL.md section 9)."""

import math

import numpy as np
import pytest
from scipy.signal import lfilter

from satqnet_core.errors import ConfigError
from satqnet_core.stats import (
    autocorr,
    n_eff,
    series_summary,
    standard_error,
    tau_int,
)


def direct_autocorr(x, max_lag):
    """M9 formula term by term, O(N * max_lag)."""
    x = np.asarray(x, dtype=float)
    n = x.size
    d = x - x.mean()
    c = [sum(d[i] * d[i + lag] for i in range(n - lag)) / n for lag in range(max_lag + 1)]
    return np.array(c) / c[0]


def ar1(phi, n, seed):
    """Stationary AR(1) x_i = phi x_{i-1} + e_i, unit innovations."""
    rng = np.random.default_rng(seed)
    burn = 2000
    e = rng.standard_normal(n + burn)
    return lfilter([1.0], [1.0, -phi], e)[burn:]


# Step series 0*10 + 1*10: rho(l) = 1 - 3l/20 for l <= 10, by hand.
STEP = np.array([0.0] * 10 + [1.0] * 10)
# Period-4 series [1,1,-1,-1]*5: rho(1) = 1/20, rho(2) = -18/20, rho(3) = -1/20.
SQUARE = np.array([1.0, 1.0, -1.0, -1.0] * 5)


@pytest.mark.parametrize("n", [2, 3, 17, 64, 101])
def test_autocorr_fft_matches_direct(n):
    # 1e-12: FFT rounding is ~1e-15 relative to c(0).
    x = np.random.default_rng(n).standard_normal(n) + 3.0
    np.testing.assert_allclose(autocorr(x, n - 1), direct_autocorr(x, n - 1), rtol=0, atol=1e-12)
    np.testing.assert_allclose(autocorr(x, n // 2), direct_autocorr(x, n // 2), rtol=0, atol=1e-12)


def test_autocorr_hand_values():
    np.testing.assert_allclose(autocorr(STEP, 3), [1.0, 0.85, 0.7, 0.55], atol=1e-12)
    np.testing.assert_allclose(autocorr(SQUARE, 3), [1.0, 0.05, -0.9, -0.05], atol=1e-12)


def test_autocorr_default_lags_constant_and_bounds():
    assert autocorr(np.arange(5.0)).shape == (5,)
    np.testing.assert_array_equal(autocorr(np.full(6, 0.1), 3), [1.0, 0.0, 0.0, 0.0])
    assert autocorr(np.array([])).size == 0
    with pytest.raises(ValueError):
        autocorr(np.arange(5.0), 5)
    with pytest.raises(ValueError):
        autocorr(np.zeros((2, 3)))


def test_autocorr_long_series_shape():
    x = np.random.default_rng(1).standard_normal(14400)
    rho = autocorr(x, 1440)
    assert rho.shape == (1441,)
    np.testing.assert_allclose(rho[[0, 7, 1440]], direct_autocorr_at(x, [0, 7, 1440]), atol=1e-12)


def direct_autocorr_at(x, lags):
    d = x - x.mean()
    c0 = d @ d
    return np.array([d[: d.size - lag] @ d[lag:] / c0 for lag in lags])


def test_tau_ips_hand_cases():
    # STEP: l_max = min(19, 2) = 2, no sign change: tau = 0.5 + 0.85 + 0.7.
    assert tau_int(STEP) == pytest.approx(2.05, abs=1e-12)
    # SQUARE: l_max = 2, rho(2) <= 0 so l* = 1: tau = 0.5 + 0.05.
    assert tau_int(SQUARE) == pytest.approx(0.55, abs=1e-12)
    # N < 10: l_max = 0, tau = 1/2 whatever the correlation.
    assert tau_int(np.arange(9.0)) == 0.5


def test_tau_geyer_hand_cases():
    # STEP: Gamma = 1.85, 1.25, 0.65, 0.05, then rho(8)+rho(9) = -0.55 stops.
    assert tau_int(STEP, "geyer") == pytest.approx(3.3, abs=1e-12)
    # SQUARE: Gamma_0 = 1.05, Gamma_1 = -0.95 stops.
    assert tau_int(SQUARE, "geyer") == pytest.approx(0.55, abs=1e-12)
    # N = 2: one pair, Gamma_0 = 1 + rho(1) = 1 - 1/2.
    assert tau_int(np.array([0.0, 1.0]), "geyer") == pytest.approx(0.0, abs=1e-12)


def test_white_noise_tau_half():
    # Sample rho(l) of white noise has sd 1/sqrt(N) ~ 0.007; IPS adds only
    # the leading positive run of a few lags, Geyer at most rho(1) plus a few
    # pair sums of sd ~0.01, so 0.1 is > 5 sd.
    x = np.random.default_rng(20000).standard_normal(20000)
    assert abs(tau_int(x) - 0.5) < 0.1
    assert abs(tau_int(x, "geyer") - 0.5) < 0.1
    assert n_eff(x) == pytest.approx(20000 / (2 * tau_int(x)))


@pytest.mark.parametrize("phi", [0.5, 0.8])
@pytest.mark.parametrize("method", ["ips", "geyer"])
def test_ar1_tau(phi, method):
    # Exact tau = (1+phi)/(2(1-phi)) = 1.5 and 4.5. With N = 2e5 the sd of
    # tau_hat is ~ tau*sqrt(2(2M+1)/N) for a summation window M of a few tens
    # of lags: <= 4% here; the truncation bias phi^l*/(1-phi) is < 1%. 10% is
    # about 3 sd for the noisier Geyer window.
    expected = (1 + phi) / (2 * (1 - phi))
    x = ar1(phi, 200_000, seed=int(phi * 10))
    assert tau_int(x, method) == pytest.approx(expected, rel=0.10)


def test_ar1_standard_error_matches_spread_of_means():
    # SE of the AR(1) mean: sigma_x*sqrt(2 tau / N), sigma_x^2 = 1/(1-phi^2).
    phi, n = 0.8, 200_000
    x = ar1(phi, n, seed=3)
    exact = math.sqrt(1 / (1 - phi**2)) * math.sqrt(2 * 4.5 / n)
    assert standard_error(x) == pytest.approx(exact, rel=0.10)


def test_constant_series():
    x = np.full(50, 0.3)
    assert tau_int(x) == 0.5
    assert tau_int(x, "geyer") == 0.5
    assert n_eff(x) == 50.0
    assert standard_error(x) == 0.0
    assert series_summary(x) == {"mean": 0.3, "se": 0.0, "tau_int": 0.5, "n_eff": 50.0}


@pytest.mark.parametrize("x", [np.array([]), np.array([4.0])])
def test_short_series_nan(x):
    assert math.isnan(tau_int(x))
    assert math.isnan(tau_int(x, "geyer"))
    assert math.isnan(n_eff(x))
    assert math.isnan(standard_error(x))
    summary = series_summary(x)
    assert math.isnan(summary["se"]) and math.isnan(summary["tau_int"])
    assert math.isnan(summary["mean"]) == (x.size == 0)
    if x.size:
        assert summary["mean"] == 4.0


def test_standard_error_hand_case():
    # STEP: tau = 2.05, N_eff = 20/4.1, s^2 = 5/19 (ddof 1):
    # SE = sqrt(5/19 * 4.1/20) = sqrt(20.5/380).
    assert n_eff(STEP) == pytest.approx(20 / 4.1, rel=1e-12)
    assert standard_error(STEP) == pytest.approx(math.sqrt(20.5 / 380), rel=1e-12)
    # Geyer: tau = 3.3, SE = sqrt(5/19 * 6.6/20).
    assert standard_error(STEP, "geyer") == pytest.approx(math.sqrt(33 / 380), rel=1e-12)
    summary = series_summary(STEP)
    assert summary == pytest.approx(
        {"mean": 0.5, "se": math.sqrt(20.5 / 380), "tau_int": 2.05, "n_eff": 20 / 4.1}, rel=1e-12
    )
    assert all(type(v) is float for v in summary.values())


def test_nonpositive_geyer_tau_gives_nan_neff():
    # [0, 1]: Geyer tau = 0 exactly, no usable variance estimate.
    x = np.array([0.0, 1.0])
    assert math.isnan(n_eff(x, "geyer"))
    assert math.isnan(standard_error(x, "geyer"))
    # IPS on the same is 1/2: N_eff = 2, SE = s/sqrt(2) = sqrt(1/2)/sqrt(2).
    assert standard_error(x) == pytest.approx(0.5, rel=1e-12)


def test_unknown_method():
    for func in (tau_int, n_eff, standard_error, series_summary):
        with pytest.raises(ConfigError) as info:
            func(np.arange(30.0), method="sokal")
        assert info.value.key == "analysis.tau_method"
        assert info.value.value == "sokal"
        assert info.value.allowed == "ips | geyer"
    with pytest.raises(ConfigError):
        tau_int(np.array([]), method="sokal")
