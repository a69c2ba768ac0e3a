"""What the twin looks like at one epoch: coloured point and line layers in ECEF.

ROS-free, so the marker node (``satqnet_ros.viz_node``), the browser view and
the tests share one description of a frame. :func:`build_scene` turns the
tables of one epoch (satellites, ground stations, service edges) into
:class:`Layer` objects: positions in metres (frame ``earth``, ECEF), one RGBA
colour per point in [0, 1]. ``satqnet_ros.markers`` packs each layer into a
``visualization_msgs/Marker`` one to one.

Colours: satellites by shell (:data:`SHELL_COLORS`, cycled); links by rate on
a log scale between the link model's minimum rate and the source rate
(:func:`rate_colors`); the largest component (most stations, MODEL.md s7) and
the cities' component (the one holding most cities) as highlighted station
layers; a selected city pair's path as a polyline through the serving
satellites.
"""

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components

from .earth import R_EARTH_M
from .errors import ConfigError

__all__ = [
    "SHELL_COLORS",
    "STATION_COLOR",
    "CITY_COLOR",
    "LCC_COLOR",
    "CITY_COMPONENT_COLOR",
    "PATH_COLOR",
    "EARTH_COLOR",
    "Layer",
    "rate_colors",
    "components",
    "station_path",
    "pair_stations",
    "build_scene",
]

# tab10, the matplotlib default cycle: distinguishable for up to 10 shells
SHELL_COLORS = np.array([
    [0.122, 0.467, 0.706], [1.000, 0.498, 0.055], [0.173, 0.627, 0.173], [0.839, 0.153, 0.157],
    [0.580, 0.404, 0.741], [0.549, 0.337, 0.294], [0.890, 0.467, 0.761], [0.498, 0.498, 0.498],
    [0.737, 0.741, 0.133], [0.090, 0.745, 0.812]])
STATION_COLOR = (0.75, 0.75, 0.75, 1.0)
CITY_COLOR = (1.0, 0.84, 0.0, 1.0)
LCC_COLOR = (0.0, 0.9, 1.0, 0.5)
CITY_COMPONENT_COLOR = (1.0, 0.2, 0.8, 0.5)
PATH_COLOR = (1.0, 1.0, 1.0, 1.0)
EARTH_COLOR = (0.15, 0.3, 0.6, 0.9)

# viridis at 0, 0.25, 0.5, 0.75, 1 (matplotlib's table): low rate dark blue, high rate yellow
_RATE_STOPS = np.array([[0.267, 0.005, 0.329], [0.229, 0.322, 0.546], [0.128, 0.567, 0.551],
                        [0.369, 0.789, 0.383], [0.993, 0.906, 0.144]])

SATELLITE_SCALE_M = 80e3
STATION_SCALE_M = 50e3
CITY_SCALE_M = 110e3
HIGHLIGHT_SCALE_M = 150e3
LINK_WIDTH_M = 8e3
PATH_WIDTH_M = 25e3


@dataclass
class Layer:
    """One drawable layer of a frame.

    Attributes
    ----------
    name : str
        Marker namespace (``satellites``, ``links``, ...).
    kind : {"sphere", "sphere_list", "line_list", "line_strip"}
    points_m : ndarray (n, 3) float64
        ECEF metres; a ``line_list`` holds 2 points per segment.
    colors : ndarray (n, 4) float32
        RGBA in [0, 1], one per point.
    scale_m : float
        Sphere diameter or line width, metres.
    """

    name: str
    kind: str
    points_m: np.ndarray
    colors: np.ndarray
    scale_m: float

    def __len__(self):
        return int(self.points_m.shape[0])


def _solid(n, rgba):
    return np.tile(np.asarray(rgba, np.float32), (n, 1))


def rate_colors(rate_hz, rate_range_hz):
    """RGBA (n, 4) of rates on a log scale: viridis from ``rate_range_hz[0]`` to ``[1]``.

    Rates outside the range take the end colours. O(n).
    """
    lo, hi = (float(v) for v in rate_range_hz)
    if not 0.0 < lo < hi:
        raise ValueError(f"rate_range_hz must satisfy 0 < low < high, got {rate_range_hz}")
    r = np.maximum(np.asarray(rate_hz, np.float64), lo)
    t = np.clip((np.log(r) - np.log(lo)) / (np.log(hi) - np.log(lo)), 0.0, 1.0)
    x = t * (len(_RATE_STOPS) - 1)
    i = np.minimum(x.astype(np.int64), len(_RATE_STOPS) - 2)
    f = (x - i)[:, None]
    rgb = _RATE_STOPS[i] * (1.0 - f) + _RATE_STOPS[i + 1] * f
    return np.column_stack([rgb, np.ones(len(t))]).astype(np.float32)


def components(n_stations, a, b):
    """Connected-component label of every station of the edge graph (a_i, b_i). O(N + E)."""
    a = np.asarray(a, np.int64)
    b = np.asarray(b, np.int64)
    g = coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(n_stations, n_stations))
    return connected_components(g, directed=False)[1]


def station_path(n_stations, a, b, src, dst):
    """Fewest-hop path between stations ``src`` and ``dst`` over edges (a_i, b_i).

    Returns
    -------
    list of int
        Stations from src to dst ([src] when equal, [] when not connected).
    """
    if src == dst:
        return [int(src)]
    a = np.asarray(a, np.int64)
    b = np.asarray(b, np.int64)
    g = coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(n_stations, n_stations)).tocsr()
    _, pred = breadth_first_order(g, int(src), directed=False, return_predecessors=True)
    if pred[dst] < 0:
        return []
    out = [int(dst)]
    while out[-1] != src:
        out.append(int(pred[out[-1]]))
    return out[::-1]


def pair_stations(city_names, city_station, pair, key="city_pair"):
    """Stations of a city pair given by name.

    Parameters
    ----------
    city_names : sequence of str
        ``Cities.name`` (the city index).
    city_station : ndarray (n_cities,) int
        Station of each city.
    pair : sequence of str
        Two city names; empty = no pair (returns None).
    key : str
        Parameter name for the error.

    Raises
    ------
    ConfigError
        Not two names, or a name that is not a city of the traffic matrix.
    """
    pair = [str(p) for p in pair]
    if not pair:
        return None
    names = [str(n) for n in city_names]
    if len(pair) != 2:
        raise ConfigError(key, pair, "two city names of the traffic matrix, or none")
    out = []
    for name in pair:
        if name not in names:
            raise ConfigError(key, name, f"a city of the traffic matrix (e.g. {', '.join(names[:3])})")
        out.append(int(city_station[names.index(name)]))
    return tuple(out)


def build_scene(sat_ecef_m, sat_shell, station_ecef_m, station_cities, edge_a, edge_b, edge_sat, edge_rate_hz,
                rate_range_hz, pair_stations=None, earth_radius_m=R_EARTH_M):
    """The layers of one epoch.

    Parameters
    ----------
    sat_ecef_m : ndarray (n_sat, 3)
        Satellite positions, m.
    sat_shell : ndarray (n_sat,) int
        Shell index of each satellite (colour).
    station_ecef_m : ndarray (N, 3)
        Ground-station positions, m.
    station_cities : ndarray (N,) int
        Cities mapped to each station (> 0: a city station, highlighted).
    edge_a, edge_b, edge_sat, edge_rate_hz : ndarray (E,)
        The epoch's service edges: stations, serving satellite, rate (ebit/s).
    rate_range_hz : (float, float)
        Rates at the two ends of the colour scale (min_rate_hz, source rate).
    pair_stations : (int, int), optional
        Stations of the selected city pair: their fewest-hop path is drawn
        through the serving satellites (no layer when not connected).
    earth_radius_m : float

    Returns
    -------
    list of Layer
        ``earth``, ``satellites``, ``stations``, ``cities``, ``links``,
        ``lcc``, ``city_component`` and, with a connected pair, ``path``.

    Notes
    -----
    O(n_sat + N + E) array work plus one BFS for the path.
    """
    sat = np.asarray(sat_ecef_m, np.float64)
    st = np.asarray(station_ecef_m, np.float64)
    cities = np.asarray(station_cities, np.int64)
    a = np.asarray(edge_a, np.int64)
    b = np.asarray(edge_b, np.int64)
    n = st.shape[0]
    shell = np.asarray(sat_shell, np.int64)
    layers = [
        Layer("earth", "sphere", np.zeros((1, 3)), _solid(1, EARTH_COLOR), 2.0 * earth_radius_m),
        Layer("satellites", "sphere_list", sat,
              np.column_stack([SHELL_COLORS[shell % len(SHELL_COLORS)], np.ones(len(shell))]).astype(np.float32),
              SATELLITE_SCALE_M),
    ]
    is_city = cities > 0
    layers.append(Layer("stations", "sphere_list", st[~is_city], _solid(int((~is_city).sum()), STATION_COLOR),
                        STATION_SCALE_M))
    layers.append(Layer("cities", "sphere_list", st[is_city], _solid(int(is_city.sum()), CITY_COLOR), CITY_SCALE_M))
    seg = np.empty((2 * len(a), 3))
    seg[0::2] = st[a]
    seg[1::2] = st[b]
    layers.append(Layer("links", "line_list", seg, np.repeat(rate_colors(edge_rate_hz, rate_range_hz), 2, axis=0),
                        LINK_WIDTH_M))

    label = components(n, a, b)
    size = np.bincount(label, minlength=1)
    city_count = np.bincount(label, weights=cities, minlength=1)
    # ties: lowest label, i.e. the component of the lowest-numbered station
    lcc_members = label == int(np.argmax(size)) if len(a) else np.zeros(n, bool)
    city_members = (label == int(np.argmax(city_count))) & (size[label] > 1) if len(a) else np.zeros(n, bool)
    layers.append(Layer("lcc", "sphere_list", st[lcc_members], _solid(int(lcc_members.sum()), LCC_COLOR),
                        HIGHLIGHT_SCALE_M))
    layers.append(Layer("city_component", "sphere_list", st[city_members],
                        _solid(int(city_members.sum()), CITY_COMPONENT_COLOR), HIGHLIGHT_SCALE_M))

    if pair_stations is not None:
        hops = station_path(n, a, b, int(pair_stations[0]), int(pair_stations[1]))
        if len(hops) > 1:
            via = {}
            for i, (u, v) in enumerate(zip(a.tolist(), b.tolist())):
                via[(u, v)] = via[(v, u)] = int(edge_sat[i])
            pts = [st[hops[0]]]
            for u, v in zip(hops[:-1], hops[1:]):
                pts.extend([sat[via[(u, v)]], st[v]])
            pts = np.asarray(pts)
            layers.append(Layer("path", "line_strip", pts, _solid(len(pts), PATH_COLOR), PATH_WIDTH_M))
    return layers
