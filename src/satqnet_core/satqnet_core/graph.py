"""Per-epoch graph metrics and memory-window unions (MODEL.md section 7).

:class:`WindowForest` is the fast path: one forward pass that yields, for
every epoch, the instantaneous metrics, the metrics of every window union
``G~_{k,W}`` and the accumulation times of every threshold, at a cost per
epoch of O((|E_k| + N) alpha(N)) whatever the number and length of the
windows.

Why it is exact: give each edge the weight "last epoch it occurred" (<= j).
An edge belongs to the union over epochs [s, j] iff its weight is >= s, so the
components of that union are the components of the edges of weight >= s. A
maximum spanning forest preserves them for every s at once (the cycle
property), and F_j = MSF(F_{j-1} plus E_j at weight j). A Kruskal pass over
F_j in decreasing weight therefore reads off every start s <= j.

The ``*_reference`` functions are the simple exact paths (networkx, explicit
unions) the tests compare against.
"""

import math
from collections import namedtuple

import networkx as nx
import numpy as np

from .kernels import fill_accumulation, fill_windows, forest_step

__all__ = [
    "required_count",
    "ThresholdCounts",
    "threshold_counts",
    "WindowForest",
    "epoch_metrics_reference",
    "window_metrics_reference",
    "accumulation_reference",
]


def required_count(theta, total):
    """Smallest integer count that meets a fraction threshold.

    ``frac >= theta`` is evaluated as ``count >= ceil(theta*total - 1e-9)``
    so that a decimal threshold such as 0.7 is not lost to binary rounding
    of ``count/total`` (documented choice; MODEL.md section 8).
    """
    return int(math.ceil(theta * total - 1e-9))


ThresholdCounts = namedtuple("ThresholdCounts", "thresholds total_pairs need_pairs need_lcc")


def threshold_counts(n_stations, station_cities, thresholds):
    """The counts each threshold requires (MODEL.md s8).

    Parameters
    ----------
    n_stations : int
    station_cities : (N,) int array
        Number of traffic-matrix cities mapped to each station.
    thresholds : sequence of float
        Thresholds theta in (0, 1].

    Returns
    -------
    ThresholdCounts
        ``thresholds`` (float64 array), ``total_pairs`` (city pairs),
        ``need_pairs`` and ``need_lcc`` (int64 arrays: connected city pairs
        and largest-component size that meet each theta).
    """
    station_cities = np.asarray(station_cities, dtype=np.int64)
    n_cities = int(station_cities.sum())
    total_pairs = n_cities * (n_cities - 1) // 2
    thresholds = np.asarray(thresholds, dtype=np.float64)
    return ThresholdCounts(
        thresholds, total_pairs,
        np.array([required_count(t, total_pairs) for t in thresholds], np.int64),
        np.array([required_count(t, int(n_stations)) for t in thresholds], np.int64))


class WindowForest:
    """Forward window-union tracker over a trace of K epochs.

    Parameters
    ----------
    n_stations : int
    station_cities : (N,) int array
        Number of traffic-matrix cities mapped to each station.
    windows_n : sequence of int
        Window lengths in epochs (W / dt).
    thresholds : sequence of float
        Thresholds theta in (0, 1].
    n_epochs : int
        K; windows that reach past the last epoch are clipped there.

    Attributes
    ----------
    inst_pairs, inst_lcc : (K,) int64
        Connected city pairs and largest-component size of G_k.
    win_pairs, win_lcc : (n_windows, K) int64
        The same for the window unions G~_{k,W}.
    accum : (2*n_thresholds, K) int64
        Accumulation time A_k in epochs (rows: city thresholds, then lcc
        thresholds); -1 where theta is never reached before the trace end.
    """

    def __init__(self, n_stations, station_cities, windows_n, thresholds, n_epochs):
        self.n_stations = int(n_stations)
        self.station_cities = np.asarray(station_cities, dtype=np.int64)
        if self.station_cities.shape != (self.n_stations,):
            raise ValueError("station_cities must have one entry per station")
        self.counts = threshold_counts(self.n_stations, self.station_cities, thresholds)
        self.total_pairs = self.counts.total_pairs
        self.windows_n = np.asarray(sorted(windows_n), dtype=np.int64)
        self.thresholds = self.counts.thresholds
        self.n_epochs = int(n_epochs)
        self.need_pairs = self.counts.need_pairs
        self.need_lcc = self.counts.need_lcc
        self.reset()

    def reset(self):
        """Forget every epoch (back to k = 0)."""
        n, K = self.n_stations, self.n_epochs
        self.next_epoch = 0
        self._filled_elsewhere = False
        self._fa = np.empty(0, np.int32)
        self._fb = np.empty(0, np.int32)
        self._fw = np.empty(0, np.int64)
        self._parent = np.empty(n, np.int64)
        self._size = np.empty(n, np.int64)
        self._cities = np.empty(n, np.int64)
        self._ptr = np.zeros(2 * len(self.thresholds), np.int64)
        self.inst_pairs = np.zeros(K, np.int64)
        self.inst_lcc = np.zeros(K, np.int64)
        self.win_pairs = np.zeros((len(self.windows_n), K), np.int64)
        self.win_lcc = np.zeros((len(self.windows_n), K), np.int64)
        self.accum = np.full((2 * len(self.thresholds), K), -1, np.int64)

    @property
    def forest_size(self):
        """Number of edges in the current forest (<= N - 1)."""
        return int(self._fa.shape[0])

    def push(self, a, b):
        """Add the edge list of the next epoch j (stations a[i]-b[i]).

        Returns
        -------
        (pairs, lcc) : tuple of int
            Instantaneous connected city pairs and largest component size.
        """
        j = self.next_epoch
        if j >= self.n_epochs:
            raise ValueError(f"epoch {j} is past the trace end (K = {self.n_epochs})")
        if self._filled_elsewhere:
            raise ValueError("the fused kernel filled this forest's arrays (mark_filled): call reset() first")
        a = np.ascontiguousarray(a, dtype=np.int32)
        b = np.ascontiguousarray(b, dtype=np.int32)
        fa, fb, fw, rw, rp, rl = forest_step(j, a, b, self._fa, self._fb, self._fw,
                                             self.station_cities, self._parent, self._size, self._cities)
        self._fa, self._fb, self._fw = fa, fb, fw
        self.inst_pairs[j] = rp[0]
        self.inst_lcc[j] = rl[0]
        fill_windows(j, self.n_epochs, self.windows_n, rw, rp, rl, self.win_pairs, self.win_lcc)
        fill_accumulation(j, rw, rp, rl, self.need_pairs, self.need_lcc, self._ptr, self.accum)
        self.next_epoch = j + 1
        return int(rp[0]), int(rl[0])

    def final_window_start(self, w_index, j):
        """Start epoch of window ``w_index`` that became final at epoch j (or -1)."""
        k = j - int(self.windows_n[w_index]) + 1
        return k if k >= 0 else -1

    def mark_filled(self, k):
        """Epochs before k were written into the result arrays by the fused kernel.

        ``kernels.run_block`` keeps its own forest and fills ``inst_*``,
        ``win_*`` and ``accum`` directly (``engine.run_trace``); this moves
        ``next_epoch`` on to k. The forest's own union state is then stale,
        so :meth:`push` refuses until :meth:`reset`.
        """
        k = int(k)
        if not self.next_epoch <= k <= self.n_epochs:
            raise ValueError(f"k = {k} must be in {self.next_epoch}..{self.n_epochs}")
        self.next_epoch = k
        self._filled_elsewhere = True


def _city_pairs(graph, city_station):
    comp = {}
    for ci, c in enumerate(nx.connected_components(graph)):
        for g in c:
            comp[g] = ci
    pairs = 0
    cs = list(city_station)
    for i in range(len(cs)):
        for j in range(i + 1, len(cs)):
            if comp[cs[i]] == comp[cs[j]]:
                pairs += 1
    return pairs


def _graph(n_stations, a, b):
    g = nx.Graph()
    g.add_nodes_from(range(n_stations))
    g.add_edges_from(zip(np.asarray(a).tolist(), np.asarray(b).tolist()))
    return g


def epoch_metrics_reference(n_stations, a, b, rate_hz, city_station):
    """Metrics of one epoch graph by networkx brute force (MODEL.md s7).

    Returns
    -------
    dict
        ``lcc_size``, ``city_pairs`` (pairs of cities whose stations are
        connected, a pair sharing a station included), ``S`` (mean edge rate,
        0 without edges), ``E`` (sum of rates), ``n_edges``.
    """
    g = _graph(n_stations, a, b)
    lcc = max((len(c) for c in nx.connected_components(g)), default=0)
    rate = np.asarray(rate_hz, dtype=np.float64)
    return {
        "lcc_size": lcc,
        "city_pairs": _city_pairs(g, city_station),
        "S": float(rate.mean()) if rate.size else 0.0,
        "E": float(rate.sum()),
        "n_edges": int(rate.size),
    }


def window_metrics_reference(n_stations, edge_lists, city_station, window_n):
    """City pairs and LCC size of every window union by explicit unions.

    ``edge_lists[k] = (a, b)``; the union over [k, k+n) is clipped at the end.
    Cost O(K * n * |E|): for tests only.
    """
    K = len(edge_lists)
    pairs = np.zeros(K, np.int64)
    lcc = np.zeros(K, np.int64)
    for k in range(K):
        g = nx.Graph()
        g.add_nodes_from(range(n_stations))
        for t in range(k, min(K, k + window_n)):
            a, b = edge_lists[t]
            g.add_edges_from(zip(np.asarray(a).tolist(), np.asarray(b).tolist()))
        pairs[k] = _city_pairs(g, city_station)
        lcc[k] = max(len(c) for c in nx.connected_components(g))
    return pairs, lcc


def accumulation_reference(n_stations, edge_lists, city_station, need, criterion="city"):
    """A_k in epochs (-1 if never) by growing the window one epoch at a time."""
    K = len(edge_lists)
    out = np.full(K, -1, np.int64)
    for k in range(K):
        g = nx.Graph()
        g.add_nodes_from(range(n_stations))
        for t in range(k, K):
            a, b = edge_lists[t]
            g.add_edges_from(zip(np.asarray(a).tolist(), np.asarray(b).tolist()))
            if criterion == "city":
                val = _city_pairs(g, city_station)
            else:
                val = max(len(c) for c in nx.connected_components(g))
            if val >= need:
                out[k] = t - k
                break
    return out
