"""The streaming side of the twin (satqnet_core.streaming) against the batch path, without ROS."""

import math

import numpy as np
import pytest

from satqnet_core.config import load_config
from satqnet_core.engine import Connectivity, LinkService, Trace, run_trace
from satqnet_core.graph import ThresholdCounts
from satqnet_core.run import RunResult
from satqnet_core.scenario import Scenario
from satqnet_core.streaming import CRITERIA, Forecaster, TraceCollector, WaitTracker
from satqnet_core.waits import down_runs, forward_waits

# thresholds this sparse constellation crosses: up and down runs, a censored end and a never-up series
SMALL = ["time.horizon_s=120", "constellation.planes=12", "constellation.sats_per_plane=10",
         "analysis.windows_s=[1, 10, 60]", "analysis.thresholds=[0.015, 0.02, 0.03]"]
TRACE_FIELDS = ("lcc_frac", "city_frac", "S", "E", "n_edges", "win_pairs", "win_lcc", "accum", "windows_n",
                "thresholds", "need_pairs", "need_lcc")


@pytest.fixture(scope="module")
def batch():
    cfg = load_config(None, SMALL)
    scenario = Scenario.from_config(cfg)
    return {"cfg": cfg, "scenario": scenario, "trace": run_trace(scenario)}


def test_forecast_with_a_short_lookahead(batch):
    scenario, trace = batch["scenario"], batch["trace"]
    K, dt, L = scenario.n_epochs, scenario.step_s, 5
    fc = Forecaster(Scenario.from_config(batch["cfg"]))
    w1 = list(trace.windows_n).index(1)
    expected = np.stack([np.stack([forward_waits(trace.up(c, ti, w1), dt) for ti in range(len(trace.thresholds))])
                         for c in CRITERIA])
    for k in range(K):
        got = fc.waits_s(k, L)
        exp = expected[:, :, k]
        within = exp <= L * dt
        np.testing.assert_array_equal(got[within], exp[within])
        beyond = ~within
        # not up within the look-ahead: inf only once the look-ahead reaches the trace end
        want = np.where(np.isinf(exp) & (k + L >= K - 1), np.inf, np.nan)
        np.testing.assert_array_equal(got[beyond], want[beyond])
        assert fc.computed == min(K, k + L + 1)  # each epoch computed once, L ahead


def _check_tracker(tr, trace, dt, k):
    """The tracker's state at epoch k against the batch functions on the prefix 0..k; down runs seen."""
    state = tr.state()
    assert (state["k"] == k).all()
    n_runs = 0
    for ci, crit in enumerate(CRITERIA):
        for ti in range(len(trace.need_pairs)):
            for wi in range(trace.win_pairs.shape[0]):
                up = trace.up(crit, ti, wi)[: k + 1]  # what is known at epoch k
                waits = forward_waits(up, dt)
                finite = waits[np.isfinite(waits)]
                mean = finite.mean() if finite.size else math.nan
                got = {name: state[name][ci, ti, wi] for name in state if name != "k"}
                assert got["mean_wait_s"] == pytest.approx(mean, rel=1e-12, nan_ok=True)  # summation order only
                _, lengths = down_runs(up)
                n_runs += lengths.size
                assert got["n_down_runs"] == lengths.size
                assert got["last_down_s"] == pytest.approx(lengths[-1] * dt if lengths.size else math.nan,
                                                           nan_ok=True)
                assert bool(got["up"]) == bool(up[-1])
                ups = np.flatnonzero(up)
                run_start = ups[-1] + 1 if ups.size else 0
                assert got["open_down_s"] == (0.0 if up[-1] else (k - run_start + 1) * dt)
                assert got["up_fraction"] == pytest.approx(up.mean(), rel=1e-12)
    return n_runs


def _feed(tr, trace, checkpoints, dt):
    n_runs = 0
    for k in range(trace.win_pairs.shape[1]):
        for w in range(trace.win_pairs.shape[0]):
            tr.update(w, k, trace.win_pairs[w, k], trace.win_lcc[w, k])
        if k in checkpoints:
            n_runs += _check_tracker(tr, trace, dt, k)
    return n_runs


def test_wait_tracker_follows_the_batch_statistics(batch):
    trace, dt = batch["trace"], batch["scenario"].step_s
    tr = WaitTracker(TraceCollector(batch["scenario"]).counts, len(trace.windows_n), dt)
    K = trace.n_epochs
    assert _feed(tr, trace, {K // 3, K - 1}, dt) > 0


def test_wait_tracker_on_random_series_with_many_runs():
    # values 0..9 against needs 2, 5 and 9: short and long runs, runs at k = 0, censored ends
    rng = np.random.default_rng(11)
    K, n_w, dt = 300, 3, 0.5
    counts = ThresholdCounts(np.array([0.2, 0.5, 0.9]), 9, np.array([2, 5, 9]), np.array([9, 5, 2]))
    zeros = np.zeros(K)
    trace = Trace.from_series(dt, 10, counts, [1, 2, 3], zeros, zeros, zeros, zeros, zeros,
                              rng.integers(0, 10, (n_w, K)), rng.integers(0, 10, (n_w, K)), np.zeros((6, K)))
    tr = WaitTracker(counts, n_w, dt)
    assert _feed(tr, trace, {0, 1, 17, K // 2, K - 1}, dt) > 500


def _connectivity_rows(scenario):
    """What the connectivity node publishes, epoch by epoch: metrics, final window values, accumulation."""
    link = LinkService.from_scenario(scenario)
    conn = Connectivity.from_scenario(scenario)
    metrics = [conn.push(link.edges(scenario.satellite_ecef_m(k, k + 1)[0])) for k in range(scenario.n_epochs)]
    f = conn.forest
    K = scenario.n_epochs
    win = [(f.windows_n[w] * scenario.step_s, k, f.win_pairs[w, k], f.win_lcc[w, k])
           for w in range(len(f.windows_n)) for k in range(K)]
    n_t = len(f.thresholds)
    acc = [(r // n_t, f.thresholds[r % n_t], k, f.accum[r, k]) for r in range(2 * n_t) for k in range(K)]
    return metrics, win, acc, conn.trace()


def test_collector_rebuilds_the_trace_from_rows_in_any_order(batch):
    scenario = batch["scenario"]
    metrics, win, acc, per_epoch = _connectivity_rows(scenario)
    rng = np.random.default_rng(3)
    col = TraceCollector(scenario)
    for i in rng.permutation(len(metrics)):
        m = metrics[i]
        assert col.add_metrics(m["k"], m["lcc_frac"], m["city_frac"], m["S"], m["E"], m["n_edges"], False)
    m = metrics[0]
    assert not col.add_metrics(0, -1.0, -1.0, -1.0, -1.0, -1, True)  # a duplicate: the first value stays
    assert not col.add_metrics(scenario.n_epochs, 0.0, 0.0, 0.0, 0.0, 0, False)
    assert not col.rows_complete
    order = rng.permutation(len(win))
    for chunk in np.array_split(order, 7):
        cols = list(zip(*[win[i] for i in chunk]))
        assert col.add_windows(*[np.array(c) for c in cols]) == 0
    # an unknown window length and an epoch past the end are refused, nothing else changes
    assert col.add_windows(np.array([2.5, 1.0]), np.array([0, scenario.n_epochs]), np.array([7, 7]),
                           np.array([7, 7])) == 2
    for chunk in np.array_split(rng.permutation(len(acc)), 5):
        cols = list(zip(*[acc[i] for i in chunk]))
        assert col.add_accumulation(*[np.array(c) for c in cols]) == 0
    assert col.add_accumulation(np.array([2, 0]), np.array([0.5, 0.123]), np.array([0, 0]), np.array([1, 1])) == 2
    assert col.rows_complete
    got = col.trace()
    for name in TRACE_FIELDS:
        np.testing.assert_array_equal(getattr(got, name), getattr(per_epoch, name), err_msg=name)
        np.testing.assert_array_equal(getattr(got, name), getattr(batch["trace"], name), err_msg=name)
    assert (got.step_s, got.n_stations, got.total_pairs) == (per_epoch.step_s, per_epoch.n_stations,
                                                             per_epoch.total_pairs)
    # the tracker saw every window in order: its state is the one at the last epoch
    assert (col.tracker.state()["k"] == scenario.n_epochs - 1).all()
    summary = RunResult.from_trace(scenario, got).summary
    full = RunResult.from_trace(scenario, batch["trace"]).summary
    # the collector's rows carry no per-station counts: every key but the stranded-city ones
    assert summary == {k: v for k, v in full.items() if k not in ("cities", "stranded")}
    assert got.station_use is None and "stranded" in full
    # with the forecaster's per-station counts (what the controller passes) the summaries are equal
    forecaster = Forecaster(scenario)
    forecaster.advance_to(scenario.n_epochs - 1)
    with_use = RunResult.from_trace(scenario, col.trace(station_use=forecaster.station_use)).summary
    assert with_use == full
    col.reset()
    assert col.n_metrics == 0 and not col.got_win.any() and (col.tracker.k == -1).all()
