"""Exact answers for schedulers: waits of any city subset, paths in G_k (issue 11).

The orbits are deterministic, so the future of the twin is known: a
:class:`QueryEngine` runs the core engine ahead of sim time and answers

- :meth:`QueryEngine.wait`: the first epoch j >= k at which the fraction of
  connected pairs among some cities reaches a threshold theta in the window
  union starting at j (MODEL.md s7-s8 with the city set, theta and window
  of the request instead of the configured ones), and the wait (j - k) dt;
- :meth:`QueryEngine.path`: a path between the stations of two cities in G_k,
  either the **widest** one (maximum bottleneck rate, ties broken by fewest
  hops) or the one with the fewest **hops** (ties: breadth-first order).

"Widest" is the default path metric: an entanglement swap chain delivers at
most the rate of its slowest hop, so the bottleneck is the rate a scheduler
can book; the number of hops (swaps, each lowering the fidelity) is the
tie-break, and the "hops" metric is there for fidelity-bound uses.

Connectivity data: for every epoch computed, the component label of every
station in G_k, stored as the smallest station index of its component
(:func:`station_labels`), (K, N) small integers. Pairs among cities i, j are
connected iff their stations carry the same label; the union graph of a
window is the union of these partitions, which needs only the labels that
change from one epoch to the next (:func:`union_labels`). Edge lists are kept
for the most recent epochs only and recomputed on demand (positions in the
batch's 64-epoch blocks, so they are bit-identical to the batch's).

Error messages are :class:`QueryError` (a :class:`~satqnet_core.errors.ConfigError`):
one line naming the request field and what is allowed.
"""

import collections
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order

from .engine import BATCH_BLOCK_EPOCHS, LinkService
from .errors import ConfigError
from .graph import required_count
from .kernels import component_labels
from .streaming import Forecaster

__all__ = ["PATH_METRICS", "QueryError", "WaitAnswer", "Path", "QueryEngine", "station_labels", "union_labels",
           "connected_pairs"]

PATH_METRICS = ("widest", "hops")


class QueryError(ConfigError):
    """A query field outside its allowed range (key = the request field)."""


@dataclass
class WaitAnswer:
    """When a city set is connected: first epoch ``epoch`` >= ``start_epoch`` (None: never before the trace end)."""

    start_epoch: int
    epoch: object
    wait_s: float
    need_pairs: int
    total_pairs: int

    @property
    def censored(self):
        return self.epoch is None


@dataclass
class Path:
    """A path in G_k between two stations; ``stations`` empty when there is none."""

    epoch: int
    stations: list = field(default_factory=list)
    satellites: list = field(default_factory=list)
    rates_hz: list = field(default_factory=list)

    @property
    def connected(self):
        return bool(self.stations)

    @property
    def bottleneck_hz(self):
        """Smallest hop rate, ebit/s (inf for a zero-hop path, 0 when not connected)."""
        if not self.stations:
            return 0.0
        return float(min(self.rates_hz)) if self.rates_hz else math.inf


def station_labels(n_stations, a, b):
    """Component label of every station: the smallest station index of its component.

    Parameters
    ----------
    n_stations : int
    a, b : (E,) int arrays
        Edge end points.

    Returns
    -------
    (N,) int64 array

    Raises
    ------
    ValueError
        An end point outside 0..N-1.

    Notes
    -----
    O(N + E alpha(N)): one union-find pass (:func:`satqnet_core.kernels.component_labels`);
    equal to scipy's ``connected_components`` relabelled by smallest node (tested).
    """
    n = int(n_stations)
    a = np.asarray(a)
    b = np.asarray(b)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"edge end points a, b: shapes {a.shape} and {b.shape}, need equal 1-D")
    if a.shape[0] and (min(int(a.min()), int(b.min())) < 0 or max(int(a.max()), int(b.max())) >= n):
        raise ValueError(f"edge end points outside the {n} stations 0..{n - 1}")
    return component_labels(n, a.astype(np.int64, copy=False), b.astype(np.int64, copy=False),
                            np.empty(n, np.int64))


def union_labels(labels):
    """Labels of the union of the partitions ``labels[t]`` (rows: epochs), as :func:`station_labels`.

    Parameters
    ----------
    labels : (T, N) int array, T >= 1
        Per-epoch labels (smallest station index of each component).

    Notes
    -----
    Station s is joined to its label in each epoch; an entry equal to the one
    of the epoch before adds nothing, so only the first row and the changes
    become edges. O(T N) for the comparison, O(N + changes) for the components.
    """
    labels = np.asarray(labels)
    n = labels.shape[1]
    if labels.shape[0] == 1:
        return labels[0].astype(np.int64)
    changed = np.empty(labels.shape, bool)
    changed[0] = True
    np.not_equal(labels[1:], labels[:-1], out=changed[1:])
    t, s = np.nonzero(changed)
    return station_labels(n, s, labels[t, s])


def connected_pairs(city_labels):
    """Connected pairs per row: pairs of equal entries in each row of a (T, m) label array.

    O(T m log m).
    """
    lab = np.sort(np.asarray(city_labels), axis=1)
    T, m = lab.shape
    if m < 2:
        return np.zeros(T, np.int64)
    idx = np.broadcast_to(np.arange(m), lab.shape)
    start = np.empty(lab.shape, bool)
    start[:, 0] = True
    np.not_equal(lab[:, 1:], lab[:, :-1], out=start[:, 1:])
    run_start = np.maximum.accumulate(np.where(start, idx, 0), axis=1)
    return (idx - run_start).sum(axis=1).astype(np.int64)


def _bottleneck_hz(e, sa, sb):
    """Largest rate r such that the edges of rate >= r join stations sa and sb (None: never).

    Kruskal in decreasing rate with a union-find, stopped as soon as sa and
    sb meet (the maximum spanning forest holds a widest path of every pair).
    O(E log E) for the sort, then near-linear in the edges taken.
    """
    order = np.argsort(-e.rate_hz, kind="stable")
    parent = {}

    def find(x):
        root = x
        while parent.get(root, root) != root:
            root = parent[root]
        while x != root:  # path compression
            parent[x], x = root, parent.get(x, x)
        return root

    a, b, rate = e.a[order].tolist(), e.b[order].tolist(), e.rate_hz[order].tolist()
    for u, v, r in zip(a, b, rate):
        ru, rv = find(u), find(v)
        if ru != rv:
            parent[ru] = rv
            if find(sa) == find(sb):
                return r
    return None


def _spanning_forest(e, n):
    """(E,) bool: the edges of a maximum spanning forest by rate (Kruskal; ties by edge order)."""
    order = np.argsort(-e.rate_hz, kind="stable")
    parent = list(range(int(n)))

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    keep = np.zeros(len(e), bool)
    for i, u, v in zip(order.tolist(), e.a[order].tolist(), e.b[order].tolist()):
        ru, rv = find(u), find(v)
        if ru != rv:
            parent[ru] = rv
            keep[i] = True
    return keep


class QueryEngine:
    """Exact wait and path queries over the whole trace, computed ahead on demand.

    Parameters
    ----------
    scenario : Scenario
    forecaster : streaming.Forecaster, optional
        The engine to run ahead (a controller's own forecaster: each epoch is
        then computed once for both); by default one of its own.
    keep_edges_epochs : int
        Edge lists kept for the most recently computed epochs (a forecaster
        running L epochs ahead needs L + 1 for paths at the current epoch to
        come from the cache); older ones are recomputed when asked for.

    Notes
    -----
    Epochs are computed in order, each once, as far as a query needs
    (at most the trace end); the labels take K * N small integers. A query
    costs O(T m log m) for the T epochs it scans (W = dt) or, for a window
    of n epochs, a galloping search over unions of partitions (a union that
    is down rules out every window inside it).
    """

    def __init__(self, scenario, forecaster=None, keep_edges_epochs=256):
        self.scenario = scenario
        self.n_epochs = int(scenario.n_epochs)
        self.step_s = float(scenario.step_s)
        self.n_stations = int(scenario.n_stations)
        self.city_station = np.asarray(scenario.city_station, np.int64)
        self.city_names = [str(x) for x in scenario.cities.name]
        self._by_name = {}
        for i, name in enumerate(self.city_names):
            self._by_name.setdefault(name.casefold(), i)
        dtype = np.uint16 if self.n_stations < 2**16 else np.uint32
        self._labels = np.zeros((self.n_epochs, self.n_stations), dtype)
        self._have = np.zeros(self.n_epochs, bool)
        self._edges = collections.OrderedDict()
        self.keep_edges_epochs = max(1, int(keep_edges_epochs))
        self._link = None
        self._block = (-1, None)
        self.forecaster = forecaster if forecaster is not None else Forecaster(scenario)
        self.forecaster.edge_hooks.append(self._on_edges)
        station_labels(1, np.zeros(0, np.int64), np.zeros(0, np.int64))  # load the kernel now, not on epoch 0

    # ------------------------------------------------------------ parsing

    @property
    def n_cities(self):
        return len(self.city_names)

    def city_index(self, text, key="cities"):
        """City id of a name (case-insensitive) or of an id given as a string."""
        s = str(text).strip()
        i = self._by_name.get(s.casefold())
        if i is not None:
            return i
        if s.isdigit() and int(s) < self.n_cities:
            return int(s)
        raise QueryError(key, text, f"a city name of the city table or an id 0..{self.n_cities - 1}")

    def city_set(self, cities, key="cities"):
        """City ids of a request's city list (empty: all); at least two, none twice."""
        if not len(cities):
            return np.arange(self.n_cities)
        ids = [self.city_index(c, key) for c in cities]
        seen = set()
        for c, i in zip(cities, ids):
            if i in seen:
                raise QueryError(key, list(cities), f"each city once ({c!r} is city {i}, given twice)")
            seen.add(i)
        if len(ids) < 2:
            raise QueryError(key, list(cities), "at least two cities (or none: all cities)")
        return np.asarray(ids, np.int64)

    def check_threshold(self, theta, key="threshold"):
        t = float(theta)
        if not (math.isfinite(t) and 0.0 < t <= 1.0):
            raise QueryError(key, theta, "0 < threshold <= 1")
        return t

    def window_epochs(self, window_s, key="window_s"):
        """Window length in epochs of ``window_s`` (0: dt); a multiple of dt up to the horizon."""
        w = float(window_s)
        horizon_s = self.n_epochs * self.step_s
        allowed = f"0 (= dt) or a multiple of dt = {self.step_s:g} s up to the horizon {horizon_s:g} s"
        if not math.isfinite(w) or w < 0:
            raise QueryError(key, window_s, allowed)
        if w == 0:
            return 1
        n = int(round(w / self.step_s))
        if n < 1 or n > self.n_epochs or abs(n * self.step_s - w) > 1e-9 * max(1.0, w):
            raise QueryError(key, window_s, allowed)
        return n

    def check_epoch(self, k, key="start"):
        k = int(k)
        if not 0 <= k < self.n_epochs:
            raise QueryError(key, k, f"an epoch of the trace 0..{self.n_epochs - 1} (t_start to the horizon)")
        return k

    # -------------------------------------------------------------- engine

    @property
    def computed(self):
        """Epochs 0..computed-1 are known."""
        return int(self.forecaster.computed)

    def _on_edges(self, k, edges):
        self._labels[k] = station_labels(self.n_stations, edges.a, edges.b)
        self._have[k] = True
        self._remember(k, edges)

    def _remember(self, k, edges):
        self._edges[k] = edges
        self._edges.move_to_end(k)
        while len(self._edges) > self.keep_edges_epochs:
            self._edges.popitem(last=False)

    def labels(self, k0, k1):
        """(k1-k0, N) station labels of epochs k0..k1-1, computing ahead as needed."""
        k1 = min(int(k1), self.n_epochs)
        if k1 > self.computed and not self._have[k0:k1].all():  # (after a reset the labels are still known)
            self.forecaster.advance_to(k1 - 1)
        for k in np.flatnonzero(~self._have[k0:k1]):  # computed before this engine was attached
            e = self.edges(k0 + int(k))
            self._labels[k0 + k] = station_labels(self.n_stations, e.a, e.b)
            self._have[k0 + k] = True
        return self._labels[k0:k1]

    def edges(self, k):
        """The :class:`~satqnet_core.engine.EdgeList` of epoch k (cached for recent epochs)."""
        k = self.check_epoch(k, "epoch")
        e = self._edges.get(k)
        if e is not None:
            return e
        if self._link is None:
            self._link = LinkService.from_scenario(self.scenario)
        k0 = (k // BATCH_BLOCK_EPOCHS) * BATCH_BLOCK_EPOCHS
        if self._block[0] != k0:
            self._block = (k0, self.scenario.satellite_ecef_m(k0, min(self.n_epochs, k0 + BATCH_BLOCK_EPOCHS)))
        e = self._link.edges(self._block[1][k - k0])
        self._remember(k, e)
        return e

    # --------------------------------------------------------------- waits

    def _up(self, stations, need, k0, k1):
        """Whether the union of epochs k0..k1-1 connects ``need`` pairs among the cities at ``stations``."""
        lab = union_labels(self.labels(k0, k1))
        return connected_pairs(lab[stations][np.newaxis, :])[0] >= need

    def wait(self, cities, threshold, window_n, start_epoch):
        """First epoch j >= ``start_epoch`` whose window union connects a fraction ``threshold`` of the pairs.

        Parameters
        ----------
        cities : (m,) int array
            City ids, m >= 2 (from :meth:`city_set`).
        threshold : float
            theta in (0, 1]; met when connected pairs >= ceil(theta m(m-1)/2)
            (:func:`~satqnet_core.graph.required_count`, as the batch).
        window_n : int
            Window length in epochs (1: G_k itself); windows reaching past the
            last epoch are clipped there, as in the batch.
        start_epoch : int

        Returns
        -------
        WaitAnswer
            ``epoch`` None and ``wait_s`` inf when not met before the trace end.
        """
        cities = np.asarray(cities, np.int64)
        m = len(cities)
        total = m * (m - 1) // 2
        need = required_count(float(threshold), total)
        k = self.check_epoch(start_epoch)
        stations = self.city_station[cities]
        K, n = self.n_epochs, int(window_n)
        found = None
        if n == 1:
            j, chunk = k, 32
            while j < K and found is None:
                hi = min(K, j + chunk)
                ok = connected_pairs(self.labels(j, hi)[:, stations]) >= need
                if ok.any():
                    found = j + int(np.argmax(ok))
                j, chunk = hi, chunk * 2
        else:
            j, extra = k, 0
            while j < K:
                # the union of epochs j .. j+n-1+extra holds the windows of the starts j .. j+extra
                if self._up(stations, need, j, min(K, j + n + extra)):
                    if extra == 0:
                        found = j
                        break
                    extra //= 2
                else:
                    j += extra + 1
                    extra = 2 * extra + 1
        wait_s = math.inf if found is None else (found - k) * self.step_s
        return WaitAnswer(k, found, wait_s, need, total)

    # --------------------------------------------------------------- paths

    def path(self, city_a, city_b, k, metric="widest"):
        """A path between the stations of two cities in G_k (see the module docstring for the metrics).

        Returns
        -------
        Path
            ``stations`` from city_a's station to city_b's (empty: not
            connected); ``satellites`` and ``rates_hz`` per hop.
        """
        if metric not in PATH_METRICS:
            raise QueryError("metric", metric, " | ".join(PATH_METRICS) + " (empty: widest)")
        k = self.check_epoch(k, "stamp")
        sa, sb = int(self.city_station[int(city_a)]), int(self.city_station[int(city_b)])
        if sa == sb:
            return Path(k, [sa])
        e = self.edges(k)
        n = self.n_stations
        keep = np.ones(len(e), bool)
        if metric == "widest":
            r = _bottleneck_hz(e, sa, sb)
            if r is None:
                return Path(k)
            keep = e.rate_hz >= r
        stations = self._bfs_path(n, e, keep, sa, sb)
        if not stations:
            return Path(k)
        keys = e.a.astype(np.int64) * n + e.b
        u, v = np.asarray(stations[:-1], np.int64), np.asarray(stations[1:], np.int64)
        idx = np.searchsorted(keys, np.minimum(u, v) * n + np.maximum(u, v))
        return Path(k, stations, e.sat[idx].astype(np.int64).tolist(), e.rate_hz[idx].astype(float).tolist())

    def forest_paths(self, cities, k):
        """Widest paths of every pair among ``cities`` in G_k from one maximum spanning forest.

        For many pairs at once (an await goal over many cities): one Kruskal
        pass, then one breadth-first search of the forest per city. Each
        path's bottleneck is maximal (the cycle property), but among widest
        paths it is the forest's, not necessarily the one with fewest hops
        that :meth:`path` returns. O(E log E + m (N + m hops)).

        Returns
        -------
        dict
            ``(i, j) -> Path`` for i < j in ``cities`` order.
        """
        k = self.check_epoch(k, "stamp")
        e = self.edges(k)
        n = self.n_stations
        keep = _spanning_forest(e, n)
        g = self._graph(n, e, keep)
        keys = e.a.astype(np.int64) * n + e.b
        out = {}
        cities = [int(c) for c in cities]
        for i, ca in enumerate(cities):
            sa = int(self.city_station[ca])
            _, pred = breadth_first_order(g, sa, directed=False, return_predecessors=True)
            for cb in cities[i + 1:]:
                sb = int(self.city_station[cb])
                if sa == sb:
                    out[(ca, cb)] = Path(k, [sa])
                    continue
                if pred[sb] < 0:
                    out[(ca, cb)] = Path(k)
                    continue
                st_ = [sb]
                while st_[-1] != sa:
                    st_.append(int(pred[st_[-1]]))
                st_ = st_[::-1]
                u, v = np.asarray(st_[:-1], np.int64), np.asarray(st_[1:], np.int64)
                idx = np.searchsorted(keys, np.minimum(u, v) * n + np.maximum(u, v))
                out[(ca, cb)] = Path(k, st_, e.sat[idx].astype(np.int64).tolist(),
                                     e.rate_hz[idx].astype(float).tolist())
        return out

    @staticmethod
    def _graph(n, e, keep):
        a, b = e.a[keep], e.b[keep]
        return coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(n, n)).tocsr()

    def _bfs_path(self, n, e, keep, sa, sb):
        g = self._graph(n, e, keep)
        order, pred = breadth_first_order(g, sa, directed=False, return_predecessors=True)
        if sb != sa and pred[sb] < 0:
            return []
        out = [sb]
        while out[-1] != sa:
            out.append(int(pred[out[-1]]))
        return out[::-1]
