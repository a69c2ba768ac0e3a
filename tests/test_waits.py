"""Tests of satqnet_core.waits (MODEL.md section 8) on hand-computed traces."""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from satqnet_core.errors import ConfigError
from satqnet_core.waits import (
    accumulation_stats,
    down_run_stats,
    down_runs,
    down_runs_batch,
    forward_wait_stats,
    forward_waits,
    phase_resolved_down_runs,
    up_fraction,
    waits_summary,
)

INF = math.inf
NAN = math.nan
# Run at k = 0 (kept), run of 3, terminal run at k = 8 (censored).
TRACE = np.array([0, 0, 1, 1, 0, 0, 0, 1, 0], dtype=bool)
# Complete runs of 2, 3 and 7 epochs, ending up.
RUNS_237 = np.array([1, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 1], dtype=bool)


def brute_forward_waits(up, dt_s):
    """W_k from the M8 definition, O(K^2)."""
    waits = []
    for k in range(len(up)):
        hits = [j for j in range(k, len(up)) if up[j]]
        waits.append((hits[0] - k) * dt_s if hits else INF)
    return np.array(waits, dtype=float)


def assert_dict_close(actual, expected):
    # 1e-12 s: every expected value is an exact small rational.
    assert actual.keys() == expected.keys()
    for key, value in expected.items():
        if isinstance(value, float) and math.isnan(value):
            assert math.isnan(actual[key]), key
        else:
            assert actual[key] == pytest.approx(value, abs=1e-12), key


def test_down_runs_start_and_censored_end():
    starts, lengths = down_runs(TRACE)
    np.testing.assert_array_equal(starts, [0, 4])
    np.testing.assert_array_equal(lengths, [2, 3])
    assert starts.dtype == np.int64 and lengths.dtype == np.int64


@pytest.mark.parametrize(
    "up, starts, lengths",
    [
        ([1, 1, 1, 1], [], []),
        ([0, 0, 0, 0, 0], [], []),
        ([0, 1, 0, 1, 0, 1], [0, 2, 4], [1, 1, 1]),
        ([1, 0, 1, 0, 1, 0], [1, 3], [1, 1]),
        ([0], [], []),
        ([1, 0, 0, 1], [1], [2]),
        ([], [], []),
    ],
)
def test_down_runs_cases(up, starts, lengths):
    got_starts, got_lengths = down_runs(np.array(up, dtype=bool))
    np.testing.assert_array_equal(got_starts, starts)
    np.testing.assert_array_equal(got_lengths, lengths)


def test_forward_waits_hand_trace():
    np.testing.assert_array_equal(forward_waits(TRACE, 1.0), [2, 1, 0, 0, 3, 2, 1, 0, INF])
    np.testing.assert_array_equal(
        forward_waits(TRACE, 10.0), [20, 10, 0, 0, 30, 20, 10, 0, INF]
    )
    np.testing.assert_array_equal(forward_waits(np.ones(4, bool), 1.0), [0, 0, 0, 0])
    np.testing.assert_array_equal(forward_waits(np.zeros(3, bool), 1.0), [INF, INF, INF])
    np.testing.assert_array_equal(forward_waits([0, 1, 0, 1, 0, 1], 1.0), [1, 0, 1, 0, 1, 0])
    assert forward_waits(np.array([], bool), 1.0).shape == (0,)


def test_forward_wait_stats_hand_trace():
    # Finite W: 2+1+0+0+3+2+1+0 = 9 over 8 epochs; down finite: (2+1+3+2+1)/5.
    # Renewal, L = [2, 3]: mu = 2.5, var (ddof 0) = 0.25 -> 1.25 + 0.25/5.
    assert forward_wait_stats(TRACE, 1.0) == pytest.approx(
        {"mean_s": 1.125, "censored_fraction": 1 / 9, "mean_down_s": 1.8,
         "renewal_estimate_s": 1.3}, abs=1e-12)
    # dt = 10: every time scales by 10, the censored fraction does not.
    assert forward_wait_stats(TRACE, 10.0) == pytest.approx(
        {"mean_s": 11.25, "censored_fraction": 1 / 9, "mean_down_s": 18.0,
         "renewal_estimate_s": 13.0}, abs=1e-12)


def test_forward_wait_stats_renewal_by_hand_237():
    # L = [2, 3, 7]: mu = 4, var (ddof 0) = 14/3 -> 2 + (14/3)/8 = 2.583333...
    # Down epochs' waits: (2+1) + (3+2+1) + (7+...+1) = 37 over 12 epochs.
    stats = forward_wait_stats(RUNS_237, 1.0)
    assert stats["renewal_estimate_s"] == pytest.approx(2 + 14 / 24, abs=1e-12)
    assert stats["mean_down_s"] == pytest.approx(37 / 12, abs=1e-12)
    assert stats["mean_s"] == pytest.approx(37 / 16, abs=1e-12)
    assert stats["censored_fraction"] == 0.0


def test_forward_wait_stats_degenerate_traces():
    assert_dict_close(forward_wait_stats(np.ones(5, bool), 1.0),
                      {"mean_s": 0.0, "censored_fraction": 0.0, "mean_down_s": NAN,
                       "renewal_estimate_s": NAN})
    assert_dict_close(forward_wait_stats(np.zeros(5, bool), 1.0),
                      {"mean_s": NAN, "censored_fraction": 1.0, "mean_down_s": NAN,
                       "renewal_estimate_s": NAN})
    # 010101: runs [1,1,1], var 0 -> renewal 0.5; every down wait is 1.
    assert_dict_close(forward_wait_stats(np.array([0, 1, 0, 1, 0, 1], bool), 1.0),
                      {"mean_s": 0.5, "censored_fraction": 0.0, "mean_down_s": 1.0,
                       "renewal_estimate_s": 0.5})
    assert_dict_close(forward_wait_stats(np.array([], bool), 1.0),
                      {"mean_s": NAN, "censored_fraction": NAN, "mean_down_s": NAN,
                       "renewal_estimate_s": NAN})


def test_forward_wait_stats_uses_given_down_lengths():
    stats = forward_wait_stats(TRACE, 1.0, down_lengths=np.array([4]))
    # Only the renewal estimate reads the lengths: mu = 4, var 0 -> 2.
    assert stats["renewal_estimate_s"] == 2.0
    assert stats["mean_s"] == 1.125


def test_down_run_stats_hand_trace():
    # L = [2, 3]: std = sqrt(0.5); percentiles at positions 0.1, 0.5, 0.9.
    # N = 2 < 10 so IPS tau = 1/2, N_eff = 2, SE = sqrt(0.5)/sqrt(2) = 0.5.
    assert_dict_close(down_run_stats([2, 3], 1.0),
                      {"count": 2, "mean_s": 2.5, "std_s": math.sqrt(0.5), "p10_s": 2.1,
                       "p50_s": 2.5, "p90_s": 2.9, "tau_int": 0.5, "n_eff": 2.0,
                       "se_s": 0.5})
    assert_dict_close(down_run_stats([2, 3], 10.0),
                      {"count": 2, "mean_s": 25.0, "std_s": math.sqrt(50.0), "p10_s": 21.0,
                       "p50_s": 25.0, "p90_s": 29.0, "tau_int": 0.5, "n_eff": 2.0,
                       "se_s": 5.0})


def test_down_run_percentiles_237():
    # Linear interpolation at positions 2q: p10 = 2 + 0.2*1, p90 = 3 + 0.8*4.
    _, lengths = down_runs(RUNS_237)
    np.testing.assert_array_equal(lengths, [2, 3, 7])
    stats = down_run_stats(lengths, 1.0)
    assert stats["count"] == 3
    assert stats["mean_s"] == pytest.approx(4.0, abs=1e-12)
    assert stats["std_s"] == pytest.approx(math.sqrt(7.0), abs=1e-12)
    assert (stats["p10_s"], stats["p50_s"], stats["p90_s"]) == pytest.approx(
        (2.2, 3.0, 6.2), abs=1e-12)


def test_down_run_stats_empty_and_single():
    empty = down_run_stats(np.array([], dtype=np.int64), 1.0)
    assert empty["count"] == 0
    assert all(math.isnan(v) for k, v in empty.items() if k != "count")
    single = down_run_stats([4], 2.0)
    assert single["count"] == 1 and single["mean_s"] == 8.0 and single["p90_s"] == 8.0
    assert math.isnan(single["std_s"]) and math.isnan(single["se_s"])
    constant = down_run_stats([1, 1, 1], 1.0)
    assert constant["std_s"] == 0.0 and constant["se_s"] == 0.0 and constant["tau_int"] == 0.5


def test_down_run_stats_tau_method():
    with pytest.raises(ConfigError):
        down_run_stats([1, 2, 3], 1.0, tau_method="bogus")
    lengths = np.tile([1, 5], 20)
    # Alternating durations are anticorrelated: IPS stops at rho(1) < 0.
    assert down_run_stats(lengths, 1.0, "ips")["tau_int"] == 0.5
    assert down_run_stats(lengths, 1.0, "geyer")["tau_int"] < 0.5


def test_accumulation_stats():
    assert accumulation_stats([0.0, 10.0, 20.0, INF]) == pytest.approx(
        {"mean_s": 10.0, "censored_fraction": 0.25})
    assert_dict_close(accumulation_stats([INF, INF]), {"mean_s": NAN, "censored_fraction": 1.0})
    assert_dict_close(accumulation_stats([]), {"mean_s": NAN, "censored_fraction": NAN})


def test_phase_resolved_hand_case():
    # dt = 10 s: run starts at 0 s and 40 s, durations 20 s and 30 s.
    # P = 60 s, 3 bins of 20 s: phase 0 -> bin 0, phase 40 -> bin 2.
    phase = phase_resolved_down_runs([0, 4], [2, 3], 10.0, t0_s=0.0, period_s=60.0, n_bins=3)
    np.testing.assert_array_equal(phase["bin_edges_s"], [0.0, 20.0, 40.0, 60.0])
    np.testing.assert_array_equal(phase["count"], [1, 0, 1])
    np.testing.assert_array_equal(phase["mean_s"], [20.0, NAN, 30.0])
    # t0 = 50 s: phases 50 -> bin 2 and 90 mod 60 = 30 -> bin 1.
    phase = phase_resolved_down_runs([0, 4], [2, 3], 10.0, t0_s=50.0, period_s=60.0, n_bins=3)
    np.testing.assert_array_equal(phase["count"], [0, 1, 1])
    np.testing.assert_array_equal(phase["mean_s"], [NAN, 30.0, 20.0])
    # 12 default bins of 0.5 s: starts 1 s and 7 s (mod 6 s = 1 s) share bin 2
    # and average (3 + 2)/2 s.
    phase = phase_resolved_down_runs([0, 1, 7], [1, 3, 2], 1.0, 0.0, 6.0)
    assert phase["count"].tolist() == [1, 0, 2] + [0] * 9
    assert phase["mean_s"][0] == 1.0 and phase["mean_s"][2] == 2.5
    assert np.isnan(phase["mean_s"][3:]).all()


def test_phase_resolved_validation():
    with pytest.raises(ConfigError):
        phase_resolved_down_runs([0], [1], 1.0, 0.0, 60.0, n_bins=0)
    with pytest.raises(ValueError):
        phase_resolved_down_runs([0], [1], 1.0, 0.0, 0.0)
    with pytest.raises(ConfigError):
        forward_waits(TRACE, 0.0)


def test_up_fraction():
    assert up_fraction(TRACE) == pytest.approx(1 / 3)
    assert up_fraction(np.ones(4, bool)) == 1.0
    assert up_fraction(np.zeros(4, bool)) == 0.0
    assert math.isnan(up_fraction(np.array([], bool)))
    np.testing.assert_allclose(up_fraction(np.array([[1, 0], [1, 1]], bool)), [0.5, 1.0])


def test_waits_summary_block():
    accum_s = np.array([5.0, 0.0, 0.0, 0.0, 10.0, 5.0, 0.0, 0.0, INF])
    block = waits_summary(TRACE, 10.0, accum_s=accum_s, period_s=60.0, n_bins=3)
    assert block.keys() == {"up_fraction", "down_runs", "forward_wait", "accumulation", "phase"}
    assert block["up_fraction"] == pytest.approx(1 / 3)
    assert block["down_runs"]["count"] == 2 and block["down_runs"]["mean_s"] == 25.0
    assert block["forward_wait"]["mean_s"] == pytest.approx(11.25)
    assert block["accumulation"] == pytest.approx({"mean_s": 2.5, "censored_fraction": 1 / 9})
    assert block["phase"]["bin_edges_s"] == [0.0, 20.0, 40.0, 60.0]
    assert block["phase"]["count"] == [1, 0, 1]
    mean_s = block["phase"]["mean_s"]
    assert mean_s[0] == 20.0 and math.isnan(mean_s[1]) and mean_s[2] == 30.0
    assert type(block["down_runs"]["count"]) is int
    assert all(type(c) is int for c in block["phase"]["count"])
    json.dumps(block)
    plain = waits_summary(TRACE, 1.0)
    assert plain.keys() == {"up_fraction", "down_runs", "forward_wait"}


def test_batch_forms_match_rows():
    rng = np.random.default_rng(7)
    up = rng.random((6, 300)) < np.linspace(0.1, 0.9, 6)[:, None]
    up[0] = False
    up[1] = True
    waits = forward_waits(up, 2.0)
    series, starts, lengths = down_runs_batch(up)
    for row in range(up.shape[0]):
        np.testing.assert_array_equal(waits[row], forward_waits(up[row], 2.0))
        row_starts, row_lengths = down_runs(up[row])
        np.testing.assert_array_equal(starts[series == row], row_starts)
        np.testing.assert_array_equal(lengths[series == row], row_lengths)


traces = st.lists(st.booleans(), min_size=0, max_size=40).map(lambda v: np.array(v, dtype=bool))


@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(traces, st.sampled_from([1.0, 10.0, 0.5]))
def test_forward_waits_equal_brute_force(up, dt_s):
    np.testing.assert_array_equal(forward_waits(up, dt_s), brute_forward_waits(up, dt_s))


@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(traces)
def test_runs_partition_the_trace(up):
    starts, lengths = down_runs(up)
    k_len = up.size
    censored = 0
    while censored < k_len and not up[k_len - 1 - censored]:
        censored += 1
    assert lengths.sum() + up.sum() + censored == k_len
    # Every kept run is all down, bounded by up (or the start), ends before K-1.
    for k0, length in zip(starts, lengths):
        assert not up[k0:k0 + length].any()
        assert up[k0 + length]
        assert k0 == 0 or up[k0 - 1]


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(traces, st.sampled_from([1.0, 10.0]))
def test_mean_down_wait_is_renewal_plus_half_step(up, dt_s):
    # Discrete residual life: a run of l epochs gives waits l..1, mean (l+1)/2,
    # so with ddof = 0 moments mean_down = mean(L^2)/(2 mean(L)) + dt/2.
    stats = forward_wait_stats(up, dt_s)
    if math.isnan(stats["renewal_estimate_s"]):
        assert math.isnan(stats["mean_down_s"])
    else:
        assert stats["mean_down_s"] == pytest.approx(
            stats["renewal_estimate_s"] + dt_s / 2, rel=1e-12)
