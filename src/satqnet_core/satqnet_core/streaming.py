"""Waiting-time statistics and the trace while a run is still going (the twin's controller).

The batch path sees a whole trace at once (:mod:`satqnet_core.waits`,
:func:`satqnet_core.results.summarize`); the ROS controller learns it one
message at a time. This module holds that streaming side, free of ROS:

- :class:`TraceCollector` stores the per-epoch rows as they arrive (metrics,
  window values, accumulation times; any order, duplicates ignored) and
  assembles the :class:`~satqnet_core.engine.Trace` at the horizon with
  :meth:`Trace.from_series <satqnet_core.engine.Trace.from_series>`, as the
  batch engine does;
- :class:`WaitTracker` keeps, per (criterion, threshold, window), the state
  and the running statistics of the up/down series known so far (MODEL.md
  s8), the forward waits taken from :func:`satqnet_core.waits.forward_waits`;
- :class:`Forecaster` runs the engine ahead of sim time for the exact
  forward wait at W = dt of every threshold.

Series rows follow :data:`CRITERIA`: row 0 is the city criterion, row 1
the LCC criterion (the row order of the trace's ``accum``).
"""

import collections
import math

import numpy as np

from .engine import BATCH_BLOCK_EPOCHS, LinkService, StationUse, Trace
from .graph import WindowForest, threshold_counts
from .waits import forward_waits

__all__ = ["CRITERIA", "WaitTracker", "Forecaster", "TraceCollector"]

CRITERIA = ("city", "lcc")


class WaitTracker:
    """Streaming down-run and forward-wait state of many up/down series (M8).

    Series are indexed (criterion, threshold, window); the values of one
    window arrive in epoch order (:meth:`update`), one epoch at a time.

    Parameters
    ----------
    counts : graph.ThresholdCounts
        ``need_pairs`` and ``need_lcc``: the counts that make an epoch up.
    n_windows : int
    step_s : float
        Epoch step, s.

    Notes
    -----
    O(1) amortised per series and epoch: the forward waits of a down run's
    epochs are computed once, when the run ends.
    """

    def __init__(self, counts, n_windows, step_s):
        self.need = np.stack([np.asarray(counts.need_pairs, np.int64), np.asarray(counts.need_lcc, np.int64)])
        self.step_s = float(step_s)
        shape = self.need.shape + (int(n_windows),)
        self.k = np.full(n_windows, -1, np.int64)
        self.up = np.zeros(shape, bool)
        self.run_start = np.full(shape, -1, np.int64)
        self.last_down = np.full(shape, -1, np.int64)
        self.n_runs = np.zeros(shape, np.int64)
        self.n_up = np.zeros(shape, np.int64)
        self.wait_sum = np.zeros(shape, np.float64)  # finite forward waits so far, in epochs
        self.wait_count = np.zeros(shape, np.int64)

    def update(self, w, k, city_pairs, lcc_size):
        """Window ``w``'s union starting at epoch k (the next one) became known.

        Parameters
        ----------
        w : int
            Window index.
        k : int
            Start epoch of the union; k = 0, 1, ... in turn for each window.
        city_pairs, lcc_size : (T,) or scalar int
            Connected city pairs and largest-component size of the union.
        """
        up = np.stack([city_pairs >= self.need[0], lcc_size >= self.need[1]])
        rs = self.run_start[:, :, w]
        closing = up & (rs >= 0)
        length = np.where(closing, k - rs, 0)
        for ci, ti in zip(*np.nonzero(closing)):
            # U over rs..k is the down run, then up at k: the waits of these epochs are final now
            n = int(length[ci, ti])
            self.wait_sum[ci, ti, w] += forward_waits(np.arange(n + 1) == n, 1.0).sum()
        self.wait_count[:, :, w] += length + up
        self.last_down[:, :, w] = np.where(closing, length, self.last_down[:, :, w])
        self.n_runs[:, :, w] += closing
        self.n_up[:, :, w] += up
        self.run_start[:, :, w] = np.where(up, -1, np.where(rs >= 0, rs, k))
        self.up[:, :, w] = up
        self.k[w] = k

    def state(self):
        """What is known so far, per series.

        Returns
        -------
        dict
            ``k`` (n_windows,): last epoch known per window (-1: none yet);
            arrays of shape (2, T, n_windows): ``up`` (U at ``k``),
            ``open_down_s`` (the down run open at ``k`` so far, 0 when up),
            ``last_down_s`` (the last completed down run, NaN if none),
            ``mean_wait_s`` (mean of the finite forward waits W_j, j <= k,
            NaN if none), ``n_down_runs`` (completed down runs),
            ``up_fraction`` (over epochs 0..k). Seconds; entries of windows
            with ``k`` = -1 are meaningless.
        """
        dt = self.step_s
        k = self.k[np.newaxis, np.newaxis, :]
        with np.errstate(invalid="ignore", divide="ignore"):
            return {
                "k": self.k.copy(),
                "up": self.up.copy(),
                "open_down_s": np.where(self.up, 0.0, (k - self.run_start + 1) * dt),
                "last_down_s": np.where(self.last_down >= 0, self.last_down * dt, np.nan),
                "mean_wait_s": np.where(self.wait_count > 0, self.wait_sum * dt / self.wait_count, np.nan),
                "n_down_runs": self.n_runs.copy(),
                "up_fraction": self.n_up / np.maximum(k + 1, 1),
            }


class Forecaster:
    """Exact forward waits at W = dt by running the core engine ahead of sim time.

    Parameters
    ----------
    scenario : Scenario
        Its own instance (the engine objects keep buffers).

    Notes
    -----
    Each epoch is computed once (positions in the batch's
    :data:`~satqnet_core.engine.BATCH_BLOCK_EPOCHS` blocks,
    :class:`LinkService` edges, instantaneous metrics from a
    :class:`~satqnet_core.graph.WindowForest` with the single window n = 1);
    the up epochs of each series are kept in a queue, so a forecast costs
    O(1) amortised.
    """

    def __init__(self, scenario):
        self.scenario = scenario
        self.n_epochs = scenario.n_epochs
        self.link = LinkService.from_scenario(scenario)
        self.forest = WindowForest(scenario.n_stations, scenario.station_cities, [1], scenario.thresholds,
                                   scenario.n_epochs)
        self.need = np.stack([self.forest.need_pairs, self.forest.need_lcc])
        # served / paired / majority counts per station (M7 at W = dt), for the summary's stranded cities
        self.station_use = StationUse(scenario.station_cities, scenario.city_station, scenario.cities.name)
        self._k0 = -1
        self._pos = None
        self.edge_hooks = []  # called as hook(k, edges) for every epoch computed (queries.QueryEngine)
        self.reset()

    def reset(self):
        self.forest.reset()
        self.station_use.reset()
        self._ups = [[collections.deque() for _ in range(self.need.shape[1])] for _ in range(2)]

    @property
    def computed(self):
        """Number of epochs computed (0..computed-1)."""
        return self.forest.next_epoch

    def _positions(self, k):
        k0 = (k // BATCH_BLOCK_EPOCHS) * BATCH_BLOCK_EPOCHS
        if self._k0 != k0:
            self._pos = self.scenario.satellite_ecef_m(k0, min(self.n_epochs, k0 + BATCH_BLOCK_EPOCHS))
            self._k0 = k0
        return self._pos[k - k0]

    def advance_to(self, last):
        """Compute every epoch up to ``last`` (clipped at the trace end)."""
        last = min(int(last), self.n_epochs - 1)
        while self.forest.next_epoch <= last:
            e = self.forest.next_epoch
            edges = self.link.edges(self._positions(e))
            self.station_use.push(edges.a, edges.b)
            for hook in self.edge_hooks:
                hook(e, edges)
            pairs, lcc = self.forest.push(edges.a, edges.b)
            for ci, value in ((0, pairs), (1, lcc)):
                for ti in np.flatnonzero(value >= self.need[ci]):
                    self._ups[ci][ti].append(e)

    def waits_s(self, k, lookahead_n):
        """(2, T) forward waits W_k in seconds from epoch k, looking ``lookahead_n`` epochs ahead.

        +inf: no up epoch before the trace end (as in the batch); NaN: none
        within the look-ahead, which ends before the trace does.
        """
        self.advance_to(k + lookahead_n)
        out = np.empty(self.need.shape, np.float64)
        horizon_known = self.forest.next_epoch >= self.n_epochs
        for ci in range(2):
            for ti, q in enumerate(self._ups[ci]):
                while q and q[0] < k:
                    q.popleft()
                if q and q[0] - k <= lookahead_n:
                    out[ci, ti] = (q[0] - k) * self.scenario.step_s
                else:
                    out[ci, ti] = math.inf if horizon_known and not q else math.nan
        return out


class TraceCollector:
    """A run's trace rebuilt from the rows the connectivity stage publishes.

    Parameters
    ----------
    scenario : Scenario

    Notes
    -----
    Rows may come in any order and more than once (a resent epoch); the
    first value of each cell is kept. Window values are passed on to
    :attr:`tracker` in epoch order per window as soon as they are
    contiguous.
    """

    def __init__(self, scenario):
        self.step_s = float(scenario.step_s)
        self.n_epochs = int(scenario.n_epochs)
        self.n_stations = int(scenario.n_stations)
        self.counts = threshold_counts(scenario.n_stations, scenario.station_cities, scenario.thresholds)
        self.thresholds = self.counts.thresholds
        self.windows_n = np.asarray(sorted(scenario.windows_n), np.int64)
        self.window_s = self.windows_n * self.step_s
        self.reset()

    def reset(self):
        """Forget every row (a new run)."""
        K, n_w, n_t = self.n_epochs, len(self.windows_n), len(self.thresholds)
        self.got_metrics = np.zeros(K, bool)
        self.n_metrics = 0
        self.lcc_frac = np.zeros(K)
        self.city_frac = np.zeros(K)
        self.S = np.zeros(K)
        self.E = np.zeros(K)
        self.n_edges = np.zeros(K, np.int64)
        self.held = np.zeros(K, bool)
        self.win_pairs = np.zeros((n_w, K), np.int64)
        self.win_lcc = np.zeros((n_w, K), np.int64)
        self.got_win = np.zeros((n_w, K), bool)
        self.accum = np.full((2 * n_t, K), -1, np.int64)
        self.got_acc = np.zeros((2 * n_t, K), bool)
        self._win_next = np.zeros(n_w, np.int64)
        self.tracker = WaitTracker(self.counts, n_w, self.step_s)

    def add_metrics(self, k, lcc_frac, city_frac, S, E, n_edges, held):
        """The instantaneous metrics of epoch k; False if already known (or k is past the trace end)."""
        k = int(k)
        if not 0 <= k < self.n_epochs or self.got_metrics[k]:
            return False
        self.got_metrics[k] = True
        self.n_metrics += 1
        self.lcc_frac[k] = lcc_frac
        self.city_frac[k] = city_frac
        self.S[k] = S
        self.E[k] = E
        self.n_edges[k] = n_edges
        self.held[k] = bool(held)
        return True

    def add_windows(self, window_s, k, city_pairs, lcc_size):
        """Window values (arrays, one per row); returns the number of rows with an unknown window or epoch."""
        window_s = np.asarray(window_s, np.float64)
        k = np.asarray(k, np.int64)
        w = np.searchsorted(self.window_s, window_s)
        ok = (w < len(self.window_s)) & (k < self.n_epochs)
        ok[ok] &= self.window_s[w[ok]] == window_s[ok]
        w, k = w[ok], k[ok]
        self.win_pairs[w, k] = np.asarray(city_pairs)[ok]
        self.win_lcc[w, k] = np.asarray(lcc_size)[ok]
        self.got_win[w, k] = True
        for wi in np.unique(w):
            p = int(self._win_next[wi])
            while p < self.n_epochs and self.got_win[wi, p]:
                self.tracker.update(wi, p, self.win_pairs[wi, p], self.win_lcc[wi, p])
                p += 1
            self._win_next[wi] = p
        return int((~ok).sum())

    def add_accumulation(self, criterion, threshold, k, accumulation_epochs):
        """Accumulation times (arrays, one per row; criterion codes as :data:`CRITERIA`).

        Returns the number of rows with an unknown criterion, threshold or
        epoch (ignored).
        """
        criterion = np.asarray(criterion, np.int64)
        threshold = np.asarray(threshold, np.float64)
        k = np.asarray(k, np.int64)
        n_t = len(self.thresholds)
        ti = np.searchsorted(self.thresholds, threshold)
        ok = (ti < n_t) & (k < self.n_epochs) & (criterion < len(CRITERIA))
        ok[ok] &= self.thresholds[ti[ok]] == threshold[ok]
        r = criterion[ok] * n_t + ti[ok]
        self.accum[r, k[ok]] = np.asarray(accumulation_epochs)[ok]
        self.got_acc[r, k[ok]] = True
        return int((~ok).sum())

    @property
    def rows_complete(self):
        """Every window and accumulation value of the run is in."""
        return bool(self.got_win.all() and self.got_acc.all())

    def trace(self, timing=None, station_use=None):
        """The :class:`~satqnet_core.engine.Trace` of the rows received (``station_use``: a complete
        :class:`~satqnet_core.engine.StationUse` of the same epochs, for the stranded-city keys)."""
        return Trace.from_series(self.step_s, self.n_stations, self.counts, self.windows_n, self.lcc_frac,
                                 self.city_frac, self.S, self.E, self.n_edges, self.win_pairs, self.win_lcc,
                                 self.accum, timing, station_use=station_use)
