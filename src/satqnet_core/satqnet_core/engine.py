"""The per-epoch engine: positions -> service edges -> graph metrics -> trace.

The pipeline is cut at the same seams as the ROS twin, so both front-ends run
the same code:

- :meth:`Scenario.satellite_ecef_m` (orbit node) gives satellite positions;
- :class:`LinkService` (link-service node) turns them into the epoch's edges;
- :class:`Connectivity` (connectivity node) consumes edge lists in epoch order
  and keeps the instantaneous series and the window forest;
- :func:`run_trace` is the batch engine: one call of the fused kernel
  ``kernels.run_block`` per block of epochs (propagation, edges and window
  forest without Python per epoch), or with ``threads`` > 1 the edges of a
  block on worker threads (``kernels.edges_block``, one contiguous chunk of
  epochs each) while this thread runs the previous block's forest
  (``kernels.forest_block``); bit-identical to the three seams above run one
  epoch at a time, for any thread count (tests/test_perf_equivalence.py).

Both paths also count, per station, the epochs in which it is served, paired
with a city elsewhere, and in the cities' majority component
(:class:`StationUse`, the stranded-city diagnostics of ``summary.json``).
"""

import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .earth import OMEGA_EARTH_RAD_S, R_EARTH_M
from .graph import WindowForest
from .kernels import (
    C_CANDIDATES,
    C_EDGES,
    C_EPOCHS,
    C_RAW_EDGES,
    C_REBUILDS,
    C_VISIBLE,
    POLICY_BPC,
    POLICY_MPC,
    STATUS_CANDIDATES_FULL,
    STATUS_EDGES_FULL,
    EdgeBuffers,
    ForestArgs,
    OrbitElements,
    StationTables,
    TraceArgs,
    VisibilityCache,
    footprint_lambda_rad,
    edges_block,
    forest_block,
    link_args,
    propagate_ecef,
    rate_sum,
    run_block,
    service_edges_tuples,
    visible_pairs,
)
from .threads import THREAD_CHUNK_EPOCHS, default_threads, resolve_threads

__all__ = ["BATCH_BLOCK_EPOCHS", "THREAD_CHUNK_EPOCHS", "default_threads", "resolve_threads",
           "EdgeList", "LinkService", "Connectivity", "StationUse", "Trace", "run_trace", "orbit_elements",
           "fast_orbit_matches"]

# Epochs per fused-kernel call and per block of Scenario.satellite_ecef_m:
# the ROS orbit node propagates in the same aligned blocks, so both
# front-ends feed the link model bit-identical coordinates.
BATCH_BLOCK_EPOCHS = 64


@dataclass
class EdgeList:
    """Edges of one epoch: stations a < b, serving satellite, rate (ebit/s)."""

    a: np.ndarray
    b: np.ndarray
    sat: np.ndarray
    rate_hz: np.ndarray

    def __len__(self):
        return int(self.a.shape[0])

    @classmethod
    def empty(cls):
        return cls(np.empty(0, np.int32), np.empty(0, np.int32), np.empty(0, np.int32),
                   np.empty(0, np.float64))


def _default_skin_rad(cap_rad):
    # A wider skin rebuilds the candidate lists less often but checks more
    # candidates per epoch; at 1 s epochs the cost is flat from a tenth to a
    # third of the cap radius (550 and 1400 km shells).
    return min(max(0.2 * cap_rad, 2e-3), 0.1)


class LinkService:
    """Service edges of an epoch from satellite positions (MODEL.md s5-s6).

    Parameters
    ----------
    station_ecef_m : (N, 3) float64 array
        Station positions on the sphere, metres.
    link : LinkModel
    policy : {"bpc", "mpc"}
    terminals : int
        T.
    hub_nearest : bool
        ``service.neighborhood == "hub_nearest"``.
    n_satellites : int
        Sizes the per-satellite candidate lists.
    max_altitude_m : float
        Highest shell altitude: sizes the station search grid (any altitude
        is handled; the cap of each satellite follows its own radius).
    station_lat_deg, station_lon_deg : (N,) arrays, optional
        Station coordinates for the MPC ring bearings, as given to
        ``service.service_edges_reference``; by default derived from the
        unit vectors. :meth:`from_scenario` passes the station set's.
    skin_rad : float, optional
        Extra cap radius of the per-satellite candidate lists (a speed
        knob only: the edges never depend on it).

    Notes
    -----
    State carried between calls (candidate lists, buffers) only makes later
    epochs faster; every call returns the exact edges of the positions it
    is given, in any order of calls.
    """

    def __init__(self, station_ecef_m, link, policy, terminals, hub_nearest, n_satellites, max_altitude_m,
                 station_lat_deg=None, station_lon_deg=None, skin_rad=None):
        self.link = link
        self.terminals = int(terminals)
        self.hub_nearest = bool(hub_nearest)
        self._policy = POLICY_MPC if policy == "mpc" else POLICY_BPC
        ecef = np.ascontiguousarray(station_ecef_m, dtype=np.float64).reshape(-1, 3)
        rho = float(np.linalg.norm(ecef, axis=1).min()) if ecef.shape[0] else R_EARTH_M
        lam = float(footprint_lambda_rad(rho + float(max_altitude_m), rho, link.max_zenith_rad))
        self.skin_rad = float(skin_rad) if skin_rad is not None else _default_skin_rad(lam)
        cap = min(lam + self.skin_rad, math.pi)
        self._st = StationTables(ecef, cap, station_lat_deg, station_lon_deg)
        self._params = link_args(link, self._policy, self.terminals, self.hub_nearest)
        n_st = self._st.n
        # a starting size only: the candidate lists double on overflow
        cand0 = int(16 + 4 * n_st * (1.0 - math.cos(cap)) / 2.0)
        self._cache = VisibilityCache(int(n_satellites), cand0, self.skin_rad, self.terminals)
        self._buf = EdgeBuffers(n_st, int(n_satellites), self._policy, self.terminals)

    def worker(self):
        """A LinkService with the same stations and link but its own state (candidate lists, buffers).

        For a worker thread of the threaded engine: edges never depend on
        the state, so every worker gives the same edges for the same positions.
        """
        w = object.__new__(LinkService)
        w.link, w.terminals, w.hub_nearest, w._policy = self.link, self.terminals, self.hub_nearest, self._policy
        w.skin_rad, w._st, w._params = self.skin_rad, self._st, self._params
        w._cache = VisibilityCache(self._cache.n_sat, self._cache.capacity, self.skin_rad, self.terminals)
        w._buf = EdgeBuffers(self._st.n, self._buf.n_sat, self._policy, self.terminals)
        return w

    @classmethod
    def from_scenario(cls, scenario):
        alt_m = max(s.altitude_km for s in scenario.constellation.shells) * 1e3
        st = scenario.stations
        return cls(st.ecef_m, scenario.link, scenario.policy, scenario.terminals,
                   scenario.hub_nearest, scenario.n_satellites, alt_m,
                   station_lat_deg=st.lat_deg, station_lon_deg=st.lon_deg)

    @property
    def n_stations(self):
        return self._st.n

    @property
    def counters(self):
        """Work done so far: candidates, visible pairs, raw and unique edges, list rebuilds, epochs."""
        c = self._buf.counters
        return {"candidates": int(c[C_CANDIDATES]), "visible_pairs": int(c[C_VISIBLE]),
                "raw_edges": int(c[C_RAW_EDGES]), "edges": int(c[C_EDGES]),
                "rebuilds": int(c[C_REBUILDS]), "epochs": int(c[C_EPOCHS])}

    def _fit(self, n_sat):
        if n_sat != self._cache.n_sat:
            self._cache = VisibilityCache(n_sat, self._cache.capacity, self.skin_rad, self.terminals)
            counters = self._buf.counters
            self._buf = EdgeBuffers(self._st.n, n_sat, self._policy, self.terminals)
            self._buf.counters[:] = counters

    def grow_candidates(self, status):
        """Grow the candidate lists after a kernel returned ``status`` < 0.

        :data:`~satqnet_core.kernels.STATUS_CANDIDATES_FULL` is the only
        such status; the caller then repeats the epoch with
        :meth:`kernel_args` (results never depend on the list sizes).
        """
        if status != STATUS_CANDIDATES_FULL:
            raise RuntimeError(f"unexpected kernel status {status}")
        self._cache = self._cache.grown()

    def kernel_args(self, n_sat):
        """The kernels' argument tuples (stations, cache, link, buffers) for ``n_sat`` satellites.

        For callers of the fused kernel (``run_trace``): valid until the next
        :meth:`grow_candidates`; buffers are resized when ``n_sat`` changes.
        """
        self._fit(int(n_sat))
        return self._tuples()

    def _tuples(self):
        # the kernels' argument tuples, rebuilt only when a buffer is replaced
        key = (id(self._cache), id(self._buf))
        if getattr(self, "_tup_key", None) != key:
            self._tup = (self._st.args(), self._cache.args(), self._params, self._buf.args())
            self._tup_key = key
        return self._tup

    def edges(self, sat_ecef_m):
        """Edge list for one epoch from (n_sat, 3) ECEF positions in metres.

        Returns
        -------
        EdgeList
            Unique station pairs a < b sorted by (a, b), the satellite giving
            the max rate (ties: lowest index) and the rate, 1/s.
        """
        sat = np.ascontiguousarray(sat_ecef_m, dtype=np.float64)
        if sat.ndim != 2 or sat.shape[1] != 3:
            raise ValueError(f"sat_ecef_m must have shape (n_sat, 3), got {sat.shape}")
        while True:
            st, vc, lk, eb = self.kernel_args(sat.shape[0])
            n = service_edges_tuples(sat, st, vc, lk, eb)
            if n >= 0:
                break
            self.grow_candidates(n)
        b = self._buf
        return EdgeList(b.out_a[:n].copy(), b.out_b[:n].copy(), b.out_s[:n].copy(), b.out_r[:n].copy())

    def visible_pairs(self, sat_ecef_m):
        """Every visible (satellite, station) pair of one epoch (MODEL.md s5).

        Same result as ``link.visible_pairs_dense`` (the reference): arrays
        ``sat_idx, station_idx, range_m, cos_zenith`` sorted by satellite,
        range and station; O(n_sat + candidates) per epoch.
        """
        sat = np.ascontiguousarray(sat_ecef_m, dtype=np.float64)
        if sat.ndim != 2 or sat.shape[1] != 3:
            raise ValueError(f"sat_ecef_m must have shape (n_sat, 3), got {sat.shape}")
        vis = getattr(self, "_vis_cache", None)
        if vis is None or vis.n_sat != sat.shape[0]:
            vis = VisibilityCache(sat.shape[0], self._cache.capacity, self.skin_rad, None)
        while True:
            params = link_args(self.link, self._policy, vis.capacity, False, min_visible=1)
            out = visible_pairs(sat, self._st, vis, params)
            if out is not None:
                break
            vis = vis.grown()
        self._vis_cache = vis
        return out


@njit(cache=True)
def _station_use_epoch(ea, eb, n, st_cities, n_cities, parent, size, cities, counts):
    """Add one epoch's instantaneous graph (the first n edges ea/eb) to the per-station counts.

    ``counts`` rows: 0 served (the station is in a component of >= 2
    stations, i.e. has an edge), 1 paired (its component holds a city of
    another station; stations without cities: never), 2 majority (its
    component holds more than half of all cities; stations without cities:
    never); ``counts[3, 0]`` counts the epochs. Any spanning forest of the
    graph gives the same counts as its full edge list.
    """
    N = parent.shape[0]
    for g in range(N):
        parent[g] = g
        size[g] = 1
        cities[g] = st_cities[g]
    for i in range(n):
        ra = ea[i]
        while parent[ra] != ra:
            ra = parent[ra]
        rb = eb[i]
        while parent[rb] != rb:
            rb = parent[rb]
        if ra != rb:
            if size[ra] < size[rb]:
                ra, rb = rb, ra
            parent[rb] = ra
            size[ra] += size[rb]
            cities[ra] += cities[rb]
    for g in range(N):
        r = g
        while parent[r] != r:
            r = parent[r]
        if size[r] > 1:
            counts[0, g] += 1
        own = st_cities[g]
        if own > 0:
            c = cities[r]
            if c > own:
                counts[1, g] += 1
            if 2 * c > n_cities:
                counts[2, g] += 1
    counts[3, 0] += 1


@njit(cache=True)
def _run_block_use(k0, k1, step_s, use_orbit, orbit, pos, pos_block, st, vc, lk, eb, fs, tr, use):
    """:func:`~satqnet_core.kernels.run_block` one epoch at a time, plus the per-station counts.

    After epoch k the forest's leading edges of weight k are a spanning
    forest of the instantaneous graph G_k (``forest_push`` takes E_k
    first), so the counts cost O(N) per epoch. Same return as ``run_block``.
    """
    fa, fb, fw, nf_arr, st_cities = fs.fa, fs.fb, fs.fw, fs.nf, fs.st_cities
    n_cities, parent, size, cities, counts = use
    for k in range(k0, k1):
        kk, status = run_block(k, k + 1, step_s, use_orbit, orbit, pos, pos_block[k - k0:], st, vc, lk, eb, fs, tr)
        if status != 0:
            return kk, status
        m = 0
        nf = nf_arr[0]
        while m < nf and fw[m] == k:
            m += 1
        _station_use_epoch(fa, fb, m, st_cities, n_cities, parent, size, cities, counts)
    return k1, 0


@njit(cache=True)
def _station_use_chunk(c0, c1, off, a, b, st_cities, use):
    """The per-station counts of epochs c0..c1-1 from a worker's edge chunk (CSR by epoch, ``off``)."""
    n_cities, parent, size, cities, counts = use
    for i in range(c1 - c0):
        o0, o1 = off[i], off[i + 1]
        _station_use_epoch(a[o0:o1], b[o0:o1], o1 - o0, st_cities, n_cities, parent, size, cities, counts)


class StationUse:
    """Per-station epoch counts behind the stranded-city diagnostics (README, summary.json ``cities``).

    For each epoch's instantaneous graph G_k (W = dt) and each station:
    *served* (it has at least one service edge), *paired* (its component
    holds a city mapped to another station) and *majority* (its component
    holds more than half of all cities). :class:`Connectivity` and
    :func:`run_trace` fill it; the batch path reads G_k off the window
    forest, the per-epoch path off the edge list (same counts).

    Parameters
    ----------
    station_cities : (N,) int array
        Cities mapped to each station.
    city_station : (n_cities,) int array, optional
        Station of each city (for the per-city view).
    city_names : sequence of str, optional
    """

    def __init__(self, station_cities, city_station=None, city_names=None):
        self.station_cities = np.ascontiguousarray(station_cities, dtype=np.int64)
        n = self.station_cities.shape[0]
        self.n_cities = int(self.station_cities.sum())
        self.city_station = None if city_station is None else np.asarray(city_station, np.int64)
        self.city_names = None if city_names is None else [str(c) for c in city_names]
        self._parent = np.zeros(n, np.int64)
        self._size = np.zeros(n, np.int64)
        self._cities = np.zeros(n, np.int64)
        self.counts = np.zeros((4, max(n, 1)), np.int64)

    def reset(self):
        self.counts[:] = 0

    def args(self):
        """The kernels' argument tuple (counts updated in place)."""
        return (self.n_cities, self._parent, self._size, self._cities, self.counts)

    def push(self, a, b):
        """Add one epoch from its edge list (station index arrays a, b)."""
        a = np.ascontiguousarray(a, dtype=np.int64)
        b = np.ascontiguousarray(b, dtype=np.int64)
        _station_use_epoch(a, b, a.shape[0], self.station_cities, *self.args())

    @property
    def n_epochs(self):
        """Epochs counted."""
        return int(self.counts[3, 0])

    @property
    def served(self):
        """(N,) epochs in which each station has >= 1 edge."""
        return self.counts[0, :self.station_cities.shape[0]].copy()

    @property
    def paired(self):
        """(N,) epochs in which each station's component holds a city of another station."""
        return self.counts[1, :self.station_cities.shape[0]].copy()

    @property
    def majority(self):
        """(N,) epochs in which each station lies in the component holding > half of the cities."""
        return self.counts[2, :self.station_cities.shape[0]].copy()

    def copy(self):
        out = StationUse(self.station_cities, self.city_station, self.city_names)
        out.counts[:] = self.counts
        return out


@dataclass
class Trace:
    """Per-epoch series of one run and its window/accumulation tables."""

    step_s: float
    n_stations: int
    total_pairs: int
    windows_n: np.ndarray
    thresholds: np.ndarray
    lcc_frac: np.ndarray
    city_frac: np.ndarray
    S: np.ndarray
    E: np.ndarray
    n_edges: np.ndarray
    win_pairs: np.ndarray
    win_lcc: np.ndarray
    accum: np.ndarray
    need_pairs: np.ndarray
    need_lcc: np.ndarray
    timing: dict = field(default_factory=dict)
    station_use: object = None

    @property
    def n_epochs(self):
        return int(self.S.shape[0])

    @classmethod
    def from_series(cls, step_s, n_stations, counts, windows_n, lcc_frac, city_frac, S, E, n_edges, win_pairs,
                    win_lcc, accum, timing=None, station_use=None):
        """A trace holding copies of the given series (every front-end assembles its trace here).

        Parameters
        ----------
        step_s : float
        n_stations : int
        counts : graph.ThresholdCounts
            Thresholds and the counts they require.
        windows_n : (n_windows,) int array
            Window lengths in epochs, ascending (the rows of ``win_*``).
        lcc_frac, city_frac, S, E, n_edges : (K,) arrays
            Instantaneous series (MODEL.md s7).
        win_pairs, win_lcc : (n_windows, K) int arrays
        accum : (2 * n_thresholds, K) int array
            A_k in epochs, -1 where never reached.
        timing : dict, optional
        station_use : StationUse, optional
            Per-station counts (copied); without them the summary has no
            stranded-city keys.
        """
        return cls(
            step_s=float(step_s), n_stations=int(n_stations), total_pairs=int(counts.total_pairs),
            windows_n=np.array(windows_n, np.int64), thresholds=np.array(counts.thresholds, np.float64),
            lcc_frac=np.array(lcc_frac, np.float64), city_frac=np.array(city_frac, np.float64),
            S=np.array(S, np.float64), E=np.array(E, np.float64), n_edges=np.array(n_edges, np.int64),
            win_pairs=np.array(win_pairs, np.int64), win_lcc=np.array(win_lcc, np.int64),
            accum=np.array(accum, np.int64), need_pairs=np.array(counts.need_pairs, np.int64),
            need_lcc=np.array(counts.need_lcc, np.int64), timing=dict(timing or {}),
            station_use=None if station_use is None else station_use.copy())

    @property
    def t_s(self):
        return np.arange(self.n_epochs, dtype=np.float64) * self.step_s

    def up(self, criterion, threshold_index, window_index):
        """U_k of MODEL.md s8 for one (criterion, threshold, window)."""
        if criterion == "city":
            return self.win_pairs[window_index] >= self.need_pairs[threshold_index]
        return self.win_lcc[window_index] >= self.need_lcc[threshold_index]

    def accumulation_s(self, criterion, threshold_index):
        """A_k in seconds, +inf where theta is not reached before the trace end."""
        row = threshold_index if criterion == "city" else len(self.thresholds) + threshold_index
        a = self.accum[row].astype(np.float64) * self.step_s
        a[self.accum[row] < 0] = np.inf
        return a


class Connectivity:
    """Consumes edge lists in epoch order; keeps every per-epoch metric.

    Parameters
    ----------
    step_s : float
        Epoch step, s.
    n_stations : int
    station_cities : (N,) int array
        Cities mapped to each station.
    windows_n : sequence of int
        Window lengths in epochs.
    thresholds : sequence of float
    n_epochs : int
        K.
    city_station : (n_cities,) int array, optional
    city_names : sequence of str, optional
        For the per-city view of :attr:`station_use`.
    """

    def __init__(self, step_s, n_stations, station_cities, windows_n, thresholds, n_epochs, city_station=None,
                 city_names=None):
        self.step_s = float(step_s)
        self.n_stations = int(n_stations)
        K = int(n_epochs)
        self.forest = WindowForest(self.n_stations, station_cities, windows_n, thresholds, K)
        self.station_use = StationUse(station_cities, city_station, city_names)
        self.S = np.zeros(K)
        self.E = np.zeros(K)
        self.n_edges = np.zeros(K, np.int64)

    @classmethod
    def from_scenario(cls, scenario):
        return cls(scenario.step_s, scenario.n_stations, scenario.station_cities, scenario.windows_n,
                   scenario.thresholds, scenario.n_epochs, scenario.city_station, scenario.cities.name)

    def reset(self):
        self.forest.reset()
        self.station_use.reset()
        self.S[:] = 0.0
        self.E[:] = 0.0
        self.n_edges[:] = 0

    @property
    def next_epoch(self):
        return self.forest.next_epoch

    def push(self, edges):
        """Add epoch k = ``next_epoch``'s edges; return its instantaneous metrics."""
        k = self.forest.next_epoch
        pairs, lcc = self.forest.push(edges.a, edges.b)
        self.station_use.push(edges.a, edges.b)
        n = len(edges)
        # left-to-right in list order, as the fused batch path sums
        e = float(rate_sum(np.ascontiguousarray(edges.rate_hz, dtype=np.float64), n))
        self.E[k] = e
        self.S[k] = e / n if n else 0.0  # M7: S_k = 0 when E_k is empty
        self.n_edges[k] = n
        total = self.forest.total_pairs
        return {
            "k": k,
            "t_s": k * self.step_s,
            "lcc_frac": lcc / self.n_stations,
            "city_frac": pairs / total if total else 1.0,
            "S": self.S[k],
            "E": e,
            "n_edges": n,
        }

    def trace(self, timing=None):
        """The :class:`Trace` of the epochs pushed so far (complete at K)."""
        f = self.forest
        total = f.total_pairs
        return Trace.from_series(
            self.step_s, self.n_stations, f.counts, f.windows_n, f.inst_lcc / self.n_stations,
            f.inst_pairs / total if total else np.ones(f.n_epochs), self.S, self.E, self.n_edges,
            f.win_pairs, f.win_lcc, f.accum, timing, self.station_use)


def orbit_elements(scenario):
    """The :class:`~satqnet_core.kernels.OrbitElements` of a scenario's constellation."""
    return OrbitElements(scenario.constellation, scenario.gmst0_rad, OMEGA_EARTH_RAD_S)


def fast_orbit_matches(scenario, orbit=None, n_check=8):
    """Whether the numba propagator reproduces ``Scenario.satellite_ecef_m`` to the bit.

    Checked on the first and the last ``n_check`` epochs. The ROS orbit
    node publishes ``Scenario.satellite_ecef_m``; the batch engine uses the
    fused propagator only when this holds, so both front-ends always feed
    the link model the same coordinates.
    """
    orbit = orbit or orbit_elements(scenario)
    K = scenario.n_epochs
    for k0 in sorted({0, max(0, K - n_check)}):
        k1 = min(K, k0 + n_check)
        fast = propagate_ecef(orbit, scenario.times_rel_s(k0, k1))
        if not np.array_equal(fast, scenario.satellite_ecef_m(k0, k1)):
            return False
    return True


class _ForestState:
    def __init__(self, forest):
        f = forest
        n = max(1, f.n_stations)
        self.fa = np.zeros(n, np.int32)
        self.fb = np.zeros(n, np.int32)
        self.fw = np.zeros(n, np.int64)
        self.nf = np.zeros(1, np.int64)
        self.na = np.zeros(n, np.int32)
        self.nb = np.zeros(n, np.int32)
        self.nw = np.zeros(n, np.int64)
        self.parent = np.zeros(f.n_stations, np.int64)
        self.size = np.zeros(f.n_stations, np.int64)
        self.cities = np.zeros(f.n_stations, np.int64)
        self.rec_w = np.zeros(n + 1, np.int64)
        self.rec_p = np.zeros(n + 1, np.int64)
        self.rec_l = np.zeros(n + 1, np.int64)
        self.ptr = np.zeros(2 * len(f.thresholds), np.int64)
        self.args = ForestArgs(
            fa=self.fa, fb=self.fb, fw=self.fw, nf=self.nf, na=self.na, nb=self.nb, nw=self.nw,
            st_cities=np.ascontiguousarray(f.station_cities, dtype=np.int64), parent=self.parent, size=self.size,
            cities=self.cities, rec_w=self.rec_w, rec_p=self.rec_p, rec_l=self.rec_l,
            win_n=np.ascontiguousarray(f.windows_n, dtype=np.int64), need_pairs=f.need_pairs, need_lcc=f.need_lcc,
            ptr=self.ptr, n_epochs=int(f.n_epochs))


def run_trace(scenario, progress=None, block_epochs=BATCH_BLOCK_EPOCHS, link=None, fast_orbit=None, threads=1):
    """Run the whole trace of a scenario (the batch engine).

    With one thread, each block of epochs is one call of the fused kernel
    :func:`~satqnet_core.kernels.run_block` (positions -> edges -> window
    forest). With more, worker threads compute the edges of contiguous
    chunks of epochs (:func:`~satqnet_core.kernels.edges_block`, each with
    its own candidate lists and buffers) while this thread runs the window
    forest of the previous block in epoch order
    (:func:`~satqnet_core.kernels.forest_block`); both kernels run without
    the GIL. Every thread count gives the trace bit-identical to the
    per-epoch path ``LinkService.edges`` + ``Connectivity.push`` fed with
    ``Scenario.satellite_ecef_m``.

    Parameters
    ----------
    scenario : Scenario
    progress : callable, optional
        Called with the number of epochs just finished (for progress bars).
    block_epochs : int
        Epochs per kernel call (and per block of positions when the
        positions come from ``Scenario.satellite_ecef_m``); with threads,
        epochs per worker chunk (default :data:`THREAD_CHUNK_EPOCHS`).
    link : LinkService, optional
        The link service to use (its counters then tell the work done, the
        workers' included).
    fast_orbit : bool, optional
        Propagate inside the kernel; by default when
        :func:`fast_orbit_matches` (otherwise the positions come from
        ``Scenario.satellite_ecef_m``, block by block).
    threads : int or None
        Worker threads (None: :func:`default_threads`); 1 is the fused
        single-thread path.

    Returns
    -------
    Trace
        ``timing`` holds ``setup_s``, ``engine_s``, ``total_s``,
        ``fast_orbit`` (1.0 or 0.0) and ``threads``.
    """
    t0 = time.perf_counter()
    n_threads = resolve_threads(threads)
    link = link or LinkService.from_scenario(scenario)
    conn = Connectivity.from_scenario(scenario)
    f = conn.forest
    orbit = orbit_elements(scenario)
    if fast_orbit is None:
        fast_orbit = fast_orbit_matches(scenario, orbit)
    fs = _ForestState(f)
    tr = TraceArgs(S=conn.S, E=conn.E, n_edges=conn.n_edges, inst_pairs=f.inst_pairs, inst_lcc=f.inst_lcc,
                   win_pairs=f.win_pairs, win_lcc=f.win_lcc, accum=f.accum)
    orbit_t = orbit.args()
    use_t = conn.station_use.args()
    t_setup = time.perf_counter() - t0
    if n_threads == 1:
        _run_fused(scenario, link, fs, tr, f, orbit_t, bool(fast_orbit), block_epochs, progress, use_t)
    else:
        chunk = THREAD_CHUNK_EPOCHS if block_epochs == BATCH_BLOCK_EPOCHS else block_epochs
        _run_threaded(scenario, link, fs, tr, f, orbit_t, bool(fast_orbit), chunk, n_threads, progress, use_t)
    t_end = time.perf_counter()
    timing = {"setup_s": t_setup, "engine_s": t_end - t0 - t_setup, "total_s": t_end - t0,
              "fast_orbit": 1.0 if fast_orbit else 0.0, "threads": float(n_threads)}
    return conn.trace(timing)


def _run_fused(scenario, link, fs, tr, f, orbit_t, fast_orbit, block_epochs, progress, use_t):
    # the single-thread engine: one run_block call per block
    n_sat = scenario.n_satellites
    pos = np.zeros((n_sat, 3))
    no_block = np.zeros((0, n_sat, 3))
    K = scenario.n_epochs
    step = float(scenario.step_s)
    block = max(1, int(block_epochs))
    for k0 in range(0, K, block):
        k1 = min(K, k0 + block)
        pos_block = no_block if fast_orbit else np.ascontiguousarray(scenario.satellite_ecef_m(k0, k1))
        k = k0
        while k < k1:
            st, vc, lk, eb = link.kernel_args(n_sat)
            given = no_block if fast_orbit else pos_block[k - k0:]
            k, status = _run_block_use(k, k1, step, fast_orbit, orbit_t, pos, given, st, vc, lk, eb, fs.args,
                                       tr, use_t)
            if status:
                link.grow_candidates(status)
        f.mark_filled(k1)
        if progress is not None:
            progress(k1 - k0)


class _EdgeChunk:
    """One worker's edges of a chunk of epochs (CSR by epoch), grown on demand."""

    def __init__(self, n_epochs, capacity):
        self.off = np.zeros(n_epochs + 1, np.int64)
        self.grow(capacity)

    def grow(self, capacity):
        old = getattr(self, "a", None)
        a, b, r = np.empty(capacity, np.int32), np.empty(capacity, np.int32), np.empty(capacity)
        if old is not None:
            a[:old.shape[0]], b[:old.shape[0]], r[:old.shape[0]] = self.a, self.b, self.r
        self.a, self.b, self.r = a, b, r


def _edges_chunk(link, chunk, k0, k1, step, fast_orbit, orbit_t, pos, pos_block):
    # a worker's job: the edges of epochs k0..k1-1 into chunk (no GIL in the kernel)
    n_sat = pos.shape[0]
    chunk.off[0] = 0
    k = k0
    while k < k1:
        st, vc, lk, eb = link.kernel_args(n_sat)
        given = pos_block[k - k0:] if pos_block is not None else _no_block(n_sat)
        k, status = edges_block(k, k1, step, fast_orbit, orbit_t, pos, given, st, vc, lk, eb,
                                chunk.off[k - k0:], chunk.a, chunk.b, chunk.r)
        if status == STATUS_EDGES_FULL:
            chunk.grow(2 * chunk.a.shape[0])
        elif status:
            link.grow_candidates(status)


_NO_BLOCK = {}


def _no_block(n_sat):
    # the empty positions block the kernel reads when it propagates itself
    blk = _NO_BLOCK.get(n_sat)
    if blk is None:
        blk = _NO_BLOCK[n_sat] = np.zeros((0, n_sat, 3))
    return blk


def _run_threaded(scenario, link, fs, tr, f, orbit_t, fast_orbit, chunk_epochs, n_threads, progress, use_t):
    # Workers compute block b's edges (one contiguous chunk each) while this
    # thread runs block b-1's forest; two sets of chunk buffers alternate.
    n_sat = scenario.n_satellites
    K = scenario.n_epochs
    step = float(scenario.step_s)
    chunk_epochs = max(1, int(chunk_epochs))
    n_threads = max(1, min(n_threads, -(-K // chunk_epochs)))
    workers = [link] + [link.worker() for _ in range(n_threads - 1)]
    pos = [np.zeros((n_sat, 3)) for _ in range(n_threads)]
    cap0 = chunk_epochs * max(64, 4 * link.n_stations)
    bufs = [[_EdgeChunk(chunk_epochs, cap0) for _ in range(n_threads)] for _ in range(2)]
    block = chunk_epochs * n_threads
    pending = None  # (k0, [(c0, c1, chunk)], futures) of the block whose forest is next

    def forest(prev):
        k0, parts, futs = prev
        for fut in futs:
            fut.result()
        for c0, c1, ch in parts:
            forest_block(c0, c1, ch.off, ch.a, ch.b, ch.r, fs.args, tr)
            _station_use_chunk(c0, c1, ch.off, ch.a, ch.b, fs.args.st_cities, use_t)
        k1 = parts[-1][1]
        f.mark_filled(k1)
        if progress is not None:
            progress(k1 - k0)

    with ThreadPoolExecutor(max_workers=n_threads, thread_name_prefix="satqnet-edges") as pool:
        try:
            for i, k0 in enumerate(range(0, K, block)):
                k1 = min(K, k0 + block)
                pos_block = None if fast_orbit else np.ascontiguousarray(scenario.satellite_ecef_m(k0, k1))
                if pending is not None:
                    # a worker's state (candidate lists, buffers) serves one chunk at a time
                    for fut in pending[2]:
                        fut.result()
                parts, futs = [], []
                for w in range(n_threads):
                    c0 = k0 + w * chunk_epochs
                    c1 = min(k1, c0 + chunk_epochs)
                    if c0 >= c1:
                        break
                    ch = bufs[i % 2][w]
                    given = None if pos_block is None else pos_block[c0 - k0:c1 - k0]
                    futs.append(pool.submit(_edges_chunk, workers[w], ch, c0, c1, step, fast_orbit, orbit_t,
                                            pos[w], given))
                    parts.append((c0, c1, ch))
                if pending is not None:
                    forest(pending)
                pending = (k0, parts, futs)
            if pending is not None:
                forest(pending)
                pending = None
        finally:
            if pending is not None:
                for fut in pending[2]:
                    fut.cancel()
    counters = link._buf.counters
    for w in workers[1:]:
        counters += w._buf.counters
