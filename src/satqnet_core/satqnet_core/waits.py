"""Waiting-time statistics of an up/down trace (MODEL.md section 8).

The input is a boolean "up" series U_k, k = 0..K-1, one per
(threshold, window, criterion), sampled every ``dt_s`` seconds. From it:
down runs (maximal blocks of U = 0, the terminal right-censored one
excluded), forward waits W_k = (J_k - k) dt with J_k the next up epoch,
summaries of the accumulation times A_k computed by the engine, and
phase-resolved down runs. Everything is O(K) numpy; :func:`down_runs_batch`,
:func:`forward_waits` and :func:`up_fraction` also take a 2-D array
(n_series, K) and work along the last axis.
"""

import math

import numpy as np

from satqnet_core.errors import ConfigError
from satqnet_core.stats import series_summary

__all__ = [
    "down_runs",
    "down_runs_batch",
    "down_run_stats",
    "forward_waits",
    "forward_wait_stats",
    "accumulation_stats",
    "phase_resolved_down_runs",
    "up_fraction",
    "waits_summary",
]


def _as_up(up, ndim=(1,)):
    trace = np.asarray(up, dtype=bool)
    if trace.ndim not in ndim:
        raise ValueError(f"up must have ndim in {ndim}, got shape {trace.shape}")
    return trace


def _check_dt(dt_s):
    if not (np.isfinite(dt_s) and dt_s > 0):
        raise ConfigError("time.step_s", dt_s, "> 0")
    return float(dt_s)


def _mean_or_nan(values):
    return float(values.mean()) if values.size else math.nan


def down_runs_batch(up):
    """Uncensored down runs of several traces at once (M8).

    Parameters
    ----------
    up : array_like of bool, shape (n_series, K)
        Up indicators U_k, one trace per row.

    Returns
    -------
    series, starts, lengths : ndarray of int64, shape (n_runs,)
        Row index, start epoch k0 and length in epochs of every maximal run
        of U = 0 that ends before the last epoch, ordered by row then start.
        A run starting at k = 0 is kept; a run reaching k = K-1 is
        right-censored and dropped.

    Notes
    -----
    O(n_series * K).
    """
    trace = _as_up(up, ndim=(2,))
    n_series, k_len = trace.shape
    # Padding with "up" on both sides makes every run open and close.
    padded = np.ones((n_series, k_len + 2), dtype=bool)
    padded[:, 1:-1] = trace
    rows, cols = np.nonzero(padded[:, 1:] != padded[:, :-1])
    # Edges alternate down-start, up-start within each row (row-major order).
    series = rows[0::2].astype(np.int64)
    starts = cols[0::2].astype(np.int64)
    ends = cols[1::2].astype(np.int64)
    keep = ends < k_len
    return series[keep], starts[keep], (ends - starts)[keep]


def down_runs(up):
    """Uncensored down runs of one trace (M8).

    Parameters
    ----------
    up : array_like of bool, shape (K,)
        Up indicators U_k.

    Returns
    -------
    starts, lengths : ndarray of int64, shape (n_runs,)
        Start epoch and length (epochs) of each maximal run of U = 0, in
        time order. A run starting at k = 0 is kept; a run reaching the last
        epoch is right-censored and excluded.

    Notes
    -----
    O(K).
    """
    trace = _as_up(up)
    _, starts, lengths = down_runs_batch(trace[np.newaxis, :])
    return starts, lengths


def down_run_stats(lengths, dt_s, tau_method="ips"):
    """Summary of down-run durations L_n = length * dt (M8, M9).

    Parameters
    ----------
    lengths : array_like of int, shape (M,)
        Uncensored down-run lengths in epochs, in run order (from
        :func:`down_runs`).
    dt_s : float
        Epoch step, s.
    tau_method : {"ips", "geyer"}
        tau_int estimator for the sequence of durations.

    Returns
    -------
    dict
        ``count`` (int), ``mean_s``, ``std_s`` (ddof = 1, NaN if count < 2),
        ``p10_s``, ``p50_s``, ``p90_s`` (numpy linear interpolation, NaN if
        count = 0), ``tau_int`` (runs), ``n_eff`` (runs) and ``se_s`` (the
        autocorrelation-corrected standard error of ``mean_s``), all plain
        Python numbers, seconds unless stated.
    """
    dt = _check_dt(dt_s)
    durations_s = np.asarray(lengths, dtype=np.float64).ravel() * dt
    count = int(durations_s.size)
    summary = series_summary(durations_s, tau_method)
    if count:
        p10, p50, p90 = (float(p) for p in np.percentile(durations_s, [10, 50, 90]))
    else:
        p10 = p50 = p90 = math.nan
    return {
        "count": count,
        "mean_s": summary["mean"],
        "std_s": float(np.std(durations_s, ddof=1)) if count >= 2 else math.nan,
        "p10_s": p10,
        "p50_s": p50,
        "p90_s": p90,
        "tau_int": summary["tau_int"],
        "n_eff": summary["n_eff"],
        "se_s": summary["se"],
    }


def forward_waits(up, dt_s):
    """Forward waits W_k = (J_k - k) dt, J_k = min{j >= k : U_j = 1} (M8).

    Parameters
    ----------
    up : array_like of bool, shape (K,) or (n_series, K)
        Up indicators, time along the last axis.
    dt_s : float
        Epoch step, s.

    Returns
    -------
    ndarray of float64, same shape as ``up``
        W_k in seconds: 0 on up epochs, +inf where the trace never comes up
        again (right-censored).

    Notes
    -----
    O(K) per series: J_k is a reverse running minimum of the up indices.
    """
    dt = _check_dt(dt_s)
    trace = _as_up(up, ndim=(1, 2))
    k_len = trace.shape[-1]
    epochs = np.arange(k_len)
    # Built time-reversed so the running minimum scans a contiguous array.
    next_up_rev = np.where(trace[..., ::-1], epochs[::-1], k_len)
    next_up = np.minimum.accumulate(next_up_rev, axis=-1)[..., ::-1]
    waits_s = (next_up - epochs) * dt
    waits_s[next_up == k_len] = np.inf
    return waits_s


def forward_wait_stats(up, dt_s, down_lengths=None):
    """Summary of the forward waits of one trace (M8).

    Parameters
    ----------
    up : array_like of bool, shape (K,)
        Up indicators U_k.
    dt_s : float
        Epoch step, s.
    down_lengths : array_like of int, optional
        Uncensored down-run lengths in epochs, if already computed by
        :func:`down_runs` (saves one pass).

    Returns
    -------
    dict
        ``mean_s``: mean of the finite W_k (the time-to-connectivity figure;
        NaN if none is finite). ``censored_fraction``: fraction of epochs with
        W_k = inf (NaN if K = 0). ``mean_down_s``: mean of the finite W_k over
        down epochs (NaN if none). ``renewal_estimate_s``:
        mu_L/2 + sigma_L^2/(2 mu_L) from the uncensored down-run durations
        (NaN if there are none). Plain Python floats, seconds.

    Notes
    -----
    sigma_L^2 here is the population variance (ddof = 0), so the estimate is
    the plug-in mean(L^2) / (2 mean(L)) of the renewal identity
    E[L^2] / (2 E[L]) (paper appendix on renewal theory) and is defined for a
    single run. With it the internal consistency check is exact on any
    trace: ``mean_down_s == renewal_estimate_s + dt/2``, because a complete
    run of l epochs contributes the waits l, l-1, ..., 1 epochs (discrete
    residual life, mean (l+1)/2 rather than the continuous l/2), and the
    censored terminal run is excluded from both sides. (The paper's
    sigma_hat_L with ddof = 1 is ``down_run_stats``' ``std_s``.)
    O(K).
    """
    dt = _check_dt(dt_s)
    trace = _as_up(up)
    waits_s = forward_waits(trace, dt)
    finite = np.isfinite(waits_s)
    if down_lengths is None:
        _, down_lengths = down_runs(trace)
    durations_s = np.asarray(down_lengths, dtype=np.float64).ravel() * dt
    if durations_s.size:
        mu_s = float(durations_s.mean())
        var_s2 = float(np.mean((durations_s - mu_s) ** 2))
        renewal_s = mu_s / 2.0 + var_s2 / (2.0 * mu_s)
    else:
        renewal_s = math.nan
    return {
        "mean_s": _mean_or_nan(waits_s[finite]),
        "censored_fraction": float(1.0 - finite.mean()) if trace.size else math.nan,
        "mean_down_s": _mean_or_nan(waits_s[finite & ~trace]),
        "renewal_estimate_s": renewal_s,
    }


def accumulation_stats(accum_s):
    """Summary of accumulation times A_k (M8).

    Parameters
    ----------
    accum_s : array_like of float, shape (K,)
        A_k in seconds as computed by the engine, +inf where the threshold is
        never reached (any non-finite entry counts as censored).

    Returns
    -------
    dict
        ``mean_s``: mean of the finite A_k, s (NaN if none);
        ``censored_fraction``: fraction of non-finite A_k (NaN if K = 0).
    """
    values_s = np.asarray(accum_s, dtype=np.float64).ravel()
    finite = np.isfinite(values_s)
    return {
        "mean_s": _mean_or_nan(values_s[finite]),
        "censored_fraction": float(1.0 - finite.mean()) if values_s.size else math.nan,
    }


def phase_resolved_down_runs(starts, lengths, dt_s, t0_s, period_s, n_bins=12):
    """Down runs binned by start phase (t0 + k0 dt) mod P_orb (M8).

    Parameters
    ----------
    starts : array_like of int, shape (M,)
        Run start epochs k0 (from :func:`down_runs`).
    lengths : array_like of int, shape (M,)
        Run lengths, epochs.
    dt_s : float
        Epoch step, s.
    t0_s : float
        Time of epoch 0 on the phase clock, s (0 for phase relative to
        t_start).
    period_s : float
        Orbital period P_orb of the primary shell, s (> 0).
    n_bins : int
        Number of equal phase bins over [0, P_orb).

    Returns
    -------
    dict
        ``bin_edges_s`` (ndarray, n_bins+1, s), ``count`` (int ndarray,
        n_bins) and ``mean_s`` (float ndarray, n_bins, mean duration in s,
        NaN for an empty bin).

    Notes
    -----
    O(M + n_bins).
    """
    dt = _check_dt(dt_s)
    if int(n_bins) != n_bins or n_bins < 1:
        raise ConfigError("analysis.phase_bins", n_bins, "integer >= 1")
    n_bins = int(n_bins)
    if not (np.isfinite(period_s) and period_s > 0):
        raise ValueError(f"period_s = {period_s!r} must be finite and > 0")
    starts = np.asarray(starts, dtype=np.float64).ravel()
    durations_s = np.asarray(lengths, dtype=np.float64).ravel() * dt
    phase_s = np.mod(t0_s + starts * dt, period_s)
    # Clip: a phase rounding to period_s would otherwise index bin n_bins.
    bins = np.minimum((phase_s * (n_bins / period_s)).astype(np.int64), n_bins - 1)
    count = np.bincount(bins, minlength=n_bins)
    total_s = np.bincount(bins, weights=durations_s, minlength=n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_s = np.where(count > 0, total_s / count, np.nan)
    return {
        "bin_edges_s": np.linspace(0.0, float(period_s), n_bins + 1),
        "count": count,
        "mean_s": mean_s,
    }


def up_fraction(up):
    """Fraction of up epochs.

    Parameters
    ----------
    up : array_like of bool, shape (K,) or (n_series, K)
        Up indicators, time along the last axis.

    Returns
    -------
    float or ndarray
        Fraction in [0, 1] (NaN for K = 0); an array of n_series values for
        2-D input.
    """
    trace = _as_up(up, ndim=(1, 2))
    if trace.shape[-1] == 0:
        return math.nan if trace.ndim == 1 else np.full(trace.shape[0], np.nan)
    fraction = trace.mean(axis=-1)
    return float(fraction) if trace.ndim == 1 else fraction


def waits_summary(up, dt_s, accum_s=None, tau_method="ips", t0_s=0.0,
                  period_s=None, n_bins=12):
    """The waiting-time block of summary.json for one trace (M8, M9).

    Parameters
    ----------
    up : array_like of bool, shape (K,)
        Up indicators U_k for one (threshold, window, criterion).
    dt_s : float
        Epoch step, s.
    accum_s : array_like of float, shape (K,), optional
        Accumulation times A_k, s (+inf = never reached); adds the
        ``accumulation`` block.
    tau_method : {"ips", "geyer"}
        tau_int estimator for the down-run durations.
    t0_s : float
        Time of epoch 0 on the phase clock, s.
    period_s : float, optional
        Primary-shell orbital period, s; adds the ``phase`` block.
    n_bins : int
        Phase bins.

    Returns
    -------
    dict
        ``up_fraction``; ``down_runs`` (see :func:`down_run_stats`);
        ``forward_wait`` (see :func:`forward_wait_stats`); ``accumulation``
        (see :func:`accumulation_stats`, only with ``accum_s``); ``phase``
        with lists ``bin_edges_s``, ``count``, ``mean_s`` (only with
        ``period_s``). Plain Python floats, ints and lists; NaN and inf are
        left for the writer to map.

    Notes
    -----
    O(K).
    """
    trace = _as_up(up)
    starts, lengths = down_runs(trace)
    block = {
        "up_fraction": up_fraction(trace),
        "down_runs": down_run_stats(lengths, dt_s, tau_method),
        "forward_wait": forward_wait_stats(trace, dt_s, down_lengths=lengths),
    }
    if accum_s is not None:
        block["accumulation"] = accumulation_stats(accum_s)
    if period_s is not None:
        phase = phase_resolved_down_runs(starts, lengths, dt_s, t0_s, period_s, n_bins)
        block["phase"] = {
            "bin_edges_s": phase["bin_edges_s"].tolist(),
            "count": phase["count"].tolist(),
            "mean_s": phase["mean_s"].tolist(),
        }
    return block
