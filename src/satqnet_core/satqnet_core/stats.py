"""Autocorrelation-corrected uncertainty of sample means (MODEL.md section 9).

The series handled here are either epoch-level samples (S_k, E_k, LCCFrac_k,
CityFrac_k) or event-level samples (the down-run durations L_n of
:mod:`satqnet_core.waits`). Consecutive values are correlated, so the
standard error of their mean uses the effective sample size
N_eff = N / (2 tau_int) instead of N.

All functions take a 1-D float array and are O(N log N): the autocorrelation
is computed with one zero-padded real FFT.
"""

import math

import numpy as np

from satqnet_core.errors import ConfigError

__all__ = [
    "TAU_METHODS",
    "autocorr",
    "tau_int",
    "n_eff",
    "standard_error",
    "series_summary",
]

TAU_METHODS = ("ips", "geyer")


def _as_series(x):
    series = np.asarray(x, dtype=np.float64)
    if series.ndim != 1:
        raise ValueError(f"expected a 1-D series, got shape {series.shape}")
    return series


def _check_method(method):
    if method not in TAU_METHODS:
        raise ConfigError("analysis.tau_method", method, " | ".join(TAU_METHODS))


def _is_constant(series):
    # Exact test: x - mean(x) of a constant series is not always exactly 0.
    return bool(np.all(series == series[0]))


def autocorr(x, max_lag=None):
    """Sample autocorrelation rho(l) = c(l)/c(0) for l = 0..max_lag (M9).

    c(l) = (1/N) sum_{i<N-l} (x_i - xbar)(x_{i+l} - xbar), the biased
    (positive semi-definite) estimator.

    Parameters
    ----------
    x : array_like, shape (N,)
        The series (any unit; rho is dimensionless).
    max_lag : int, optional
        Largest lag, 0 <= max_lag <= N-1. Default N-1.

    Returns
    -------
    rho : ndarray, shape (max_lag+1,)
        rho[0] = 1. A constant series has no correlation information;
        by convention rho(l >= 1) = 0, which makes tau_int = 1/2. An empty
        series gives an empty array.

    Notes
    -----
    O(N log N): one real FFT of length >= N + max_lag (zero padding makes the
    circular correlation equal to the linear one for every lag <= max_lag).
    Agrees with the direct O(N * max_lag) sum to rounding (~1e-15 relative).
    """
    series = _as_series(x)
    n = series.size
    if max_lag is None:
        max_lag = n - 1
    max_lag = int(max_lag)
    if n == 0:
        return np.empty(0)
    if not 0 <= max_lag <= n - 1:
        raise ValueError(f"max_lag = {max_lag} outside [0, {n - 1}]")
    if _is_constant(series):
        rho = np.zeros(max_lag + 1)
        rho[0] = 1.0
        return rho
    dev = series - series.mean()
    n_fft = 1 << int(n + max_lag - 1).bit_length()
    spec = np.fft.rfft(dev, n_fft)
    cov = np.fft.irfft(spec.real**2 + spec.imag**2, n_fft)[: max_lag + 1]
    return cov / cov[0]


def _tau_from_rho(rho, n, method):
    if method == "ips":
        # M9 IPS: lags 1..l_max with l_max = min(N-1, floor(N/10)).
        lags = rho[1 : min(n - 1, n // 10) + 1]
        nonpositive = np.flatnonzero(lags <= 0.0)
        l_star = nonpositive[0] if nonpositive.size else lags.size
        return 0.5 + float(np.sum(lags[:l_star]))
    # M9 Geyer: pairs (2m, 2m+1) while 2m+1 <= N-1, summed while positive.
    n_pairs = n // 2
    gamma = rho[0 : 2 * n_pairs : 2] + rho[1 : 2 * n_pairs : 2]
    nonpositive = np.flatnonzero(~(gamma > 0.0))
    m_stop = nonpositive[0] if nonpositive.size else gamma.size
    return -0.5 + float(np.sum(gamma[:m_stop]))


def _max_lag_for(n, method):
    return min(n - 1, n // 10) if method == "ips" else n - 1


def tau_int(x, method="ips"):
    """Integrated autocorrelation time tau_int (M9), in samples.

    Parameters
    ----------
    x : array_like, shape (N,)
        The series.
    method : {"ips", "geyer"}
        ``"ips"`` (default): initial positive sequence truncation,
        tau = 1/2 + sum_{l=1..l*} rho(l), l* = (first l >= 1 with
        rho(l) <= 0) - 1 searched over l <= l_max = min(N-1, floor(N/10)),
        or l_max if none (so N < 20 gives l_max <= 1 and N < 10 gives
        tau = 1/2). ``"geyer"``: Geyer's initial positive pair sum,
        Gamma_m = rho(2m) + rho(2m+1) for m = 0, 1, ... while 2m+1 <= N-1,
        summed while Gamma_m > 0; tau = -1/2 + sum Gamma_m. Geyer may give
        tau < 1/2 for an anticorrelated series.

    Returns
    -------
    float
        tau_int in units of the sampling interval; NaN if N < 2; 1/2 for a
        constant series.

    Raises
    ------
    ConfigError
        ``analysis.tau_method`` not one of ``ips | geyer``.

    Notes
    -----
    O(N log N). IPS needs lags up to N/10 only; Geyer uses all N-1 lags.
    """
    _check_method(method)
    series = _as_series(x)
    n = series.size
    if n < 2:
        return math.nan
    if _is_constant(series):
        return 0.5
    return _tau_from_rho(autocorr(series, _max_lag_for(n, method)), n, method)


def _summary(series, method):
    n = series.size
    mean = float(series.mean()) if n else math.nan
    if n < 2:
        return {"mean": mean, "se": math.nan, "tau_int": math.nan, "n_eff": math.nan}
    if _is_constant(series):
        return {"mean": float(series[0]), "se": 0.0, "tau_int": 0.5, "n_eff": float(n)}
    tau = _tau_from_rho(autocorr(series, _max_lag_for(n, method)), n, method)
    if not tau > 0.0:
        # Only Geyer on a strongly anticorrelated series gets here: no
        # usable variance estimate.
        return {"mean": mean, "se": math.nan, "tau_int": tau, "n_eff": math.nan}
    neff = n / (2.0 * tau)
    std = float(np.std(series, ddof=1))
    return {"mean": mean, "se": std / math.sqrt(neff), "tau_int": tau, "n_eff": neff}


def n_eff(x, method="ips"):
    """Effective sample size N_eff = N / (2 tau_int) (M9).

    Parameters
    ----------
    x : array_like, shape (N,)
        The series.
    method : {"ips", "geyer"}
        Estimator of tau_int, see :func:`tau_int`.

    Returns
    -------
    float
        N_eff in samples; NaN if N < 2 or tau_int <= 0; N for a constant
        series.
    """
    _check_method(method)
    return _summary(_as_series(x), method)["n_eff"]


def standard_error(x, method="ips"):
    """Autocorrelation-corrected standard error of the mean, s / sqrt(N_eff) (M9).

    Parameters
    ----------
    x : array_like, shape (N,)
        The series.
    method : {"ips", "geyer"}
        Estimator of tau_int, see :func:`tau_int`.

    Returns
    -------
    float
        SE in the unit of ``x``, with s the sample standard deviation
        (ddof = 1); NaN if N < 2 or tau_int <= 0; 0 for a constant series.
    """
    _check_method(method)
    return _summary(_as_series(x), method)["se"]


def series_summary(x, method="ips"):
    """Mean with its autocorrelation-corrected uncertainty (M9).

    Parameters
    ----------
    x : array_like, shape (N,)
        The series.
    method : {"ips", "geyer"}
        Estimator of tau_int, see :func:`tau_int`.

    Returns
    -------
    dict
        ``mean`` (unit of ``x``; NaN if empty), ``se`` (unit of ``x``),
        ``tau_int`` (samples), ``n_eff`` (samples), all plain Python floats,
        NaN where undefined (see :func:`tau_int`, :func:`standard_error`).

    Notes
    -----
    One autocorrelation evaluation, O(N log N).
    """
    _check_method(method)
    return _summary(_as_series(x), method)
