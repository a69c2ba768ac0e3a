"""The per-epoch engine: positions -> service edges -> graph metrics -> trace.

The pipeline is cut at the same seams as the ROS twin, so both front-ends run
the same code:

- :meth:`Scenario.satellite_ecef_m` (orbit node) gives satellite positions;
- :class:`LinkService` (link-service node) turns them into the epoch's edges;
- :class:`Connectivity` (connectivity node) consumes edge lists in epoch order
  and keeps the instantaneous series and the window forest;
- :func:`run_trace` is the batch loop over blocks of epochs.
"""

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .earth import footprint_central_angle_rad
from .graph import WindowForest
from .kernels import POLICY_BPC, POLICY_MPC, EdgeBuffers, build_station_grid, service_edges

__all__ = ["EdgeList", "LinkService", "Connectivity", "Trace", "run_trace"]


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


class _StationArrays:
    def __init__(self, station_ecef_m):
        self.ecef_m = np.ascontiguousarray(station_ecef_m, dtype=np.float64)
        self.unit = np.ascontiguousarray(self.ecef_m / np.linalg.norm(self.ecef_m, axis=1, keepdims=True))
        self.lat_rad = np.ascontiguousarray(np.arcsin(np.clip(self.unit[:, 2], -1.0, 1.0)))
        self.lon_rad = np.ascontiguousarray(np.arctan2(self.unit[:, 1], self.unit[:, 0]))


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
        Sizes the edge buffers.
    max_altitude_m : float
        Highest shell altitude: sizes the visibility pre-filter cap.
    """

    def __init__(self, station_ecef_m, link, policy, terminals, hub_nearest, n_satellites, max_altitude_m):
        self.link = link
        self.terminals = int(terminals)
        self.hub_nearest = bool(hub_nearest)
        self._st = _StationArrays(station_ecef_m)
        lam = float(footprint_central_angle_rad(max_altitude_m, link.max_zenith_rad))
        # conservative pre-filter: the exact zenith test in the kernel decides
        self._chord = 2.0 * math.sin(lam / 2.0) * (1.0 + 1e-6) + 1e-9
        self._grid = build_station_grid(self._st.unit, self._chord)
        self._policy = POLICY_MPC if policy == "mpc" else POLICY_BPC
        self._buf = EdgeBuffers(int(n_satellites), self.terminals, self._policy)

    @classmethod
    def from_scenario(cls, scenario):
        alt_m = max(s.altitude_km for s in scenario.constellation.shells) * 1e3
        return cls(scenario.stations.ecef_m, scenario.link, scenario.policy, scenario.terminals,
                   scenario.hub_nearest, scenario.n_satellites, alt_m)

    def edges(self, sat_ecef_m):
        """Edge list for one epoch from (n_sat, 3) ECEF positions in metres."""
        sat = np.ascontiguousarray(sat_ecef_m, dtype=np.float64)
        if sat.shape[0] > self._buf.n_sat:
            self._buf = EdgeBuffers(sat.shape[0], self.terminals, self._policy)
        a, b, s, r = service_edges(sat, self._st, self._grid, self._chord, self.link,
                                   self._policy, self.terminals, self.hub_nearest, self._buf)
        return EdgeList(a, b, s, r)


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

    @property
    def n_epochs(self):
        return int(self.S.shape[0])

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
    """Consumes edge lists in epoch order; keeps every per-epoch metric."""

    def __init__(self, scenario):
        self.scenario = scenario
        K = scenario.n_epochs
        self.forest = WindowForest(scenario.n_stations, scenario.station_cities, scenario.windows_n,
                                   scenario.thresholds, K)
        self.S = np.zeros(K)
        self.E = np.zeros(K)
        self.n_edges = np.zeros(K, np.int64)

    def reset(self):
        self.forest.reset()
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
        n = len(edges)
        e = float(edges.rate_hz.sum()) if n else 0.0
        self.E[k] = e
        self.S[k] = e / n if n else 0.0  # M7: S_k = 0 when E_k is empty
        self.n_edges[k] = n
        total = self.forest.total_pairs
        return {
            "k": k,
            "t_s": k * self.scenario.step_s,
            "lcc_frac": lcc / self.scenario.n_stations,
            "city_frac": pairs / total if total else 1.0,
            "S": self.S[k],
            "E": e,
            "n_edges": n,
        }

    def trace(self, timing=None):
        """The :class:`Trace` of the epochs pushed so far (complete at K)."""
        f = self.forest
        total = f.total_pairs
        return Trace(
            step_s=self.scenario.step_s, n_stations=self.scenario.n_stations, total_pairs=total,
            windows_n=f.windows_n.copy(), thresholds=f.thresholds.copy(),
            lcc_frac=f.inst_lcc / self.scenario.n_stations,
            city_frac=f.inst_pairs / total if total else np.ones(f.n_epochs),
            S=self.S.copy(), E=self.E.copy(), n_edges=self.n_edges.copy(),
            win_pairs=f.win_pairs.copy(), win_lcc=f.win_lcc.copy(), accum=f.accum.copy(),
            need_pairs=f.need_pairs.copy(), need_lcc=f.need_lcc.copy(), timing=dict(timing or {}))


def run_trace(scenario, progress=None, block_epochs=64):
    """Run the whole trace of a scenario (the batch engine).

    Parameters
    ----------
    scenario : Scenario
    progress : callable, optional
        Called with the number of epochs just finished (for progress bars).
    block_epochs : int
        Epochs whose positions are propagated in one vectorised call.

    Returns
    -------
    Trace
    """
    t0 = time.perf_counter()
    link = LinkService.from_scenario(scenario)
    conn = Connectivity(scenario)
    t_setup = time.perf_counter() - t0
    t_orbit = t_edges = t_graph = 0.0
    K = scenario.n_epochs
    for k0 in range(0, K, block_epochs):
        k1 = min(K, k0 + block_epochs)
        ta = time.perf_counter()
        pos = scenario.satellite_ecef_m(k0, k1)
        t_orbit += time.perf_counter() - ta
        for i in range(k1 - k0):
            ta = time.perf_counter()
            edges = link.edges(pos[i])
            tb = time.perf_counter()
            conn.push(edges)
            t_graph += time.perf_counter() - tb
            t_edges += tb - ta
        if progress is not None:
            progress(k1 - k0)
    timing = {"setup_s": t_setup, "orbit_s": t_orbit, "edges_s": t_edges, "graph_s": t_graph,
              "total_s": time.perf_counter() - t0}
    return conn.trace(timing)
