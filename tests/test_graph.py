"""Graph metrics and window unions (MODEL.md s7) against networkx brute force."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from satqnet_core.engine import Connectivity, EdgeList
from satqnet_core.graph import (
    WindowForest,
    accumulation_reference,
    epoch_metrics_reference,
    required_count,
    window_metrics_reference,
)


def random_trace(seed, n_st, K, max_edges):
    rng = np.random.default_rng(seed)
    edges = []
    for _ in range(K):
        m = int(rng.integers(0, max_edges + 1))
        a = rng.integers(0, n_st, m)
        b = rng.integers(0, n_st, m)
        keep = a != b
        lo, hi = np.minimum(a, b)[keep], np.maximum(a, b)[keep]
        key = np.unique(lo * n_st + hi)
        edges.append(((key // n_st).astype(np.int32), (key % n_st).astype(np.int32)))
    return edges


SETTINGS = settings(max_examples=40, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(seed=st.integers(0, 10_000), n_st=st.integers(2, 14), K=st.integers(1, 16),
       n_cities=st.integers(2, 9), max_edges=st.integers(0, 8))
def test_window_forest_equals_brute_force_unions(seed, n_st, K, n_cities, max_edges):
    rng = np.random.default_rng(seed + 1)
    city_station = rng.integers(0, n_st, n_cities)  # several cities may share a station
    edges = random_trace(seed, n_st, K, max_edges)
    windows = sorted({1, 2, 3, max(1, K // 2), K})
    thresholds = [0.25, 0.5, 0.8, 1.0]
    wf = WindowForest(n_st, np.bincount(city_station, minlength=n_st), windows, thresholds, K)
    for a, b in edges:
        wf.push(a, b)
        assert wf.forest_size <= n_st - 1
    assert wf.next_epoch == K
    for wi, n in enumerate(windows):
        pairs, lcc = window_metrics_reference(n_st, edges, city_station, n)
        np.testing.assert_array_equal(wf.win_pairs[wi], pairs)
        np.testing.assert_array_equal(wf.win_lcc[wi], lcc)
    for ti in range(len(thresholds)):
        ref_c = accumulation_reference(n_st, edges, city_station, wf.need_pairs[ti], "city")
        ref_l = accumulation_reference(n_st, edges, city_station, wf.need_lcc[ti], "lcc")
        np.testing.assert_array_equal(wf.accum[ti], ref_c)
        np.testing.assert_array_equal(wf.accum[len(thresholds) + ti], ref_l)


@SETTINGS
@given(seed=st.integers(0, 10_000), n_st=st.integers(2, 30), n_cities=st.integers(2, 12))
def test_instantaneous_metrics_equal_networkx(seed, n_st, n_cities):
    rng = np.random.default_rng(seed)
    city_station = rng.integers(0, n_st, n_cities)
    (a, b), = random_trace(seed, n_st, 1, 3 * n_st)
    rate = rng.uniform(1.0, 1e4, a.size)

    conn = Connectivity(1.0, n_st, np.bincount(city_station, minlength=n_st), [1], [0.5], 1)
    m = conn.push(EdgeList(a, b, np.zeros(a.size, np.int32), rate))
    ref = epoch_metrics_reference(n_st, a, b, rate, city_station)
    total = n_cities * (n_cities - 1) // 2
    assert m["lcc_frac"] == ref["lcc_size"] / n_st
    assert m["city_frac"] == ref["city_pairs"] / total
    assert m["n_edges"] == ref["n_edges"]
    np.testing.assert_allclose(m["E"], ref["E"], rtol=1e-12)
    np.testing.assert_allclose(m["S"], ref["S"], rtol=1e-12)


def test_unit_window_is_the_instantaneous_graph_and_unions_are_monotone():
    n_st, K = 25, 40
    edges = random_trace(7, n_st, K, 6)
    cs = np.arange(0, 25, 3)
    wf = WindowForest(n_st, np.bincount(cs, minlength=n_st), [1, 5, 10, 40], [0.5], K)
    for a, b in edges:
        wf.push(a, b)
    np.testing.assert_array_equal(wf.win_pairs[0], wf.inst_pairs)
    np.testing.assert_array_equal(wf.win_lcc[0], wf.inst_lcc)
    assert (np.diff(wf.win_pairs, axis=0) >= 0).all()
    assert (np.diff(wf.win_lcc, axis=0) >= 0).all()


def test_forest_filled_by_the_fused_kernel_refuses_pushes_until_reset():
    wf = WindowForest(3, np.ones(3, np.int64), [1], [1.0], 4)
    wf.push(np.array([0], np.int32), np.array([1], np.int32))
    with pytest.raises(ValueError, match="must be in 1..4"):
        wf.mark_filled(5)
    wf.mark_filled(3)
    assert wf.next_epoch == 3
    with pytest.raises(ValueError, match="reset"):
        wf.push(np.empty(0, np.int32), np.empty(0, np.int32))
    wf.reset()
    assert wf.push(np.array([1], np.int32), np.array([2], np.int32)) == (1, 2)


def test_hand_trace_accumulation_and_clipping():
    # 3 stations, one city each: pairs (0,1) at epoch 0, (1,2) at epoch 2, nothing else
    e = [(np.array([0], np.int32), np.array([1], np.int32)),
         (np.empty(0, np.int32), np.empty(0, np.int32)),
         (np.array([1], np.int32), np.array([2], np.int32)),
         (np.empty(0, np.int32), np.empty(0, np.int32))]
    wf = WindowForest(3, np.ones(3, np.int64), [1, 2, 3], [1.0 / 3, 1.0], 4)
    for a, b in e:
        wf.push(a, b)
    np.testing.assert_array_equal(wf.inst_pairs, [1, 0, 1, 0])
    np.testing.assert_array_equal(wf.win_pairs[1], [1, 1, 1, 0])  # W = 2; last one clipped
    np.testing.assert_array_equal(wf.win_pairs[2], [3, 1, 1, 0])  # W = 3 joins all at k = 0
    # theta = 1/3 needs one pair: A = [0, 1, 0, censored]; theta = 1: all 3 pairs: [2, -1, -1, -1]
    np.testing.assert_array_equal(wf.accum[0], [0, 1, 0, -1])
    np.testing.assert_array_equal(wf.accum[1], [2, -1, -1, -1])


def test_required_count_is_robust_to_decimal_thresholds():
    assert required_count(0.7, 7140) == 4998
    assert required_count(1.0, 7140) == 7140
    assert required_count(0.5, 3) == 2
    assert required_count(1e-9, 10) == 1
