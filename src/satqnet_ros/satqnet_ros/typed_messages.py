"""satqnet_interfaces messages of the result topics, built from and read into numpy.

The per-epoch bulk tables (satellites, ground_stations, edges,
metrics/windows, metrics/accumulation) stay PointCloud2 record tables
(:mod:`satqnet_ros.messages`); the topics a scheduler or ``ros2 topic echo``
reads are typed (README "Topic contract"):

- ``metrics``: :func:`metrics_msg` / :func:`metrics_row` (the one-row table
  of :func:`satqnet_ros.messages.metrics_dtype`, for the monitor);
- ``waits``: :func:`waits_msg` / :func:`waits_table` (``WAITS_DTYPE`` rows);
- ``waits/forecast``: :func:`forecast_msg` / :func:`forecast_table`;
- ``cities`` (latched): :func:`cities_msg`;
- ``cities/components``: :func:`components_msg`.
"""

import array

import numpy as np
from satqnet_interfaces.msg import Cities, City, CityComponents, Forecast, Metrics, WaitStatus, Waits

from .messages import FORECAST_DTYPE, FRAME_ID, WAITS_DTYPE, metrics_dtype, up_field_name

__all__ = ["metrics_msg", "metrics_row", "waits_msg", "waits_table", "forecast_msg", "forecast_table",
           "cities_msg", "components_msg"]

_WAIT_COLUMNS = ("criterion", "threshold", "window_s", "k", "up", "open_down_s", "last_down_s", "mean_wait_s",
                 "n_down_runs", "up_fraction")


def _header(msg, stamp):
    msg.header.stamp = stamp
    msg.header.frame_id = FRAME_ID
    return msg


def metrics_msg(values, up_criterion, up_threshold, up, stamp):
    """``Metrics`` of one epoch.

    Parameters
    ----------
    values : dict
        ``k``, ``lcc_frac``, ``city_frac``, ``S`` (mean rate, ebit/s), ``E``
        (total rate), ``n_edges``, ``city_pairs``, ``lcc_size``, ``held``.
    up_criterion, up_threshold, up : sequences
        One entry per (criterion, threshold), criteria-major.
    stamp : builtin_interfaces/Time
    """
    m = _header(Metrics(), stamp)
    m.k = int(values["k"])
    m.lcc_frac = float(values["lcc_frac"])
    m.city_frac = float(values["city_frac"])
    m.mean_rate_hz = float(values["S"])
    m.total_rate_hz = float(values["E"])
    m.n_edges = int(values["n_edges"])
    m.city_pairs = int(values["city_pairs"])
    m.lcc_size = int(values["lcc_size"])
    m.held = bool(values["held"])
    m.up_criterion = array.array("B", [int(c) for c in up_criterion])
    m.up_threshold = array.array("d", [float(t) for t in up_threshold])
    m.up = [bool(u) for u in up]
    return m


def metrics_row(msg, criteria=("city", "lcc")):
    """A ``Metrics`` message as the one-row table of ``messages.metrics_dtype`` (``t_s`` = 0)."""
    thresholds = sorted({float(t) for t in msg.up_threshold})
    row = np.zeros(1, metrics_dtype(thresholds, criteria))
    for key, value in (("k", msg.k), ("lcc_frac", msg.lcc_frac), ("city_frac", msg.city_frac),
                       ("S", msg.mean_rate_hz), ("E", msg.total_rate_hz), ("n_edges", msg.n_edges),
                       ("city_pairs", msg.city_pairs), ("lcc_size", msg.lcc_size), ("held", msg.held)):
        row[key] = value
    for c, t, u in zip(msg.up_criterion, msg.up_threshold, msg.up):
        name = up_field_name(criteria[int(c)], float(t))
        if name in row.dtype.names:
            row[name] = u
    return row[0]


def waits_msg(table, stamp):
    """``Waits`` from ``WAITS_DTYPE`` rows."""
    m = _header(Waits(), stamp)
    cols = [table[name].tolist() for name in _WAIT_COLUMNS]  # plain Python numbers, once per column
    m.entries = [WaitStatus(criterion=c, threshold=t, window_s=w, k=k, up=bool(u), open_down_s=o, last_down_s=ld,
                            mean_wait_s=mw, n_down_runs=nr, up_fraction=uf)
                 for c, t, w, k, u, o, ld, mw, nr, uf in zip(*cols)]
    return m


def waits_table(msg):
    """``WAITS_DTYPE`` rows of a ``Waits`` message."""
    t = np.zeros(len(msg.entries), WAITS_DTYPE)
    for i, e in enumerate(msg.entries):
        t[i] = (e.criterion, e.threshold, e.window_s, e.k, e.up, e.open_down_s, e.last_down_s, e.mean_wait_s,
                e.n_down_runs, e.up_fraction)
    return t


def forecast_msg(k, criterion, threshold, wait_s, lookahead_s, stamp):
    """``Forecast`` of epoch k (parallel arrays; ``censored`` where the wait is not finite)."""
    m = _header(Forecast(), stamp)
    m.k = int(k)
    m.lookahead_s = float(lookahead_s)
    wait_s = np.asarray(wait_s, np.float64)
    m.criterion = array.array("B", [int(c) for c in criterion])
    m.threshold = array.array("d", np.asarray(threshold, np.float64).tolist())
    m.wait_s = array.array("d", wait_s.tolist())
    m.censored = [not bool(x) for x in np.isfinite(wait_s)]
    return m


def forecast_table(msg):
    """``FORECAST_DTYPE`` rows of a ``Forecast`` message."""
    t = np.zeros(len(msg.wait_s), FORECAST_DTYPE)
    t["criterion"] = list(msg.criterion)
    t["threshold"] = list(msg.threshold)
    t["k"] = msg.k
    t["wait_s"] = list(msg.wait_s)
    t["lookahead_s"] = msg.lookahead_s
    return t


def cities_msg(scenario, stamp):
    """The latched ``Cities`` table of a scenario (id = index in the traffic-matrix CSV)."""
    m = _header(Cities(), stamp)
    c = scenario.cities
    m.cities = [City(id=i, name=str(c.name[i]), country=str(c.country[i]), lat_deg=float(c.lat_deg[i]),
                     lon_deg=float(c.lon_deg[i]), station=int(scenario.city_station[i]))
                for i in range(scenario.n_cities)]
    return m


def components_msg(k, city_labels, stamp):
    """``CityComponents`` of epoch k from the (n_cities,) component labels of the cities' stations."""
    m = _header(CityComponents(), stamp)
    m.k = int(k)
    m.labels = array.array("I", np.asarray(city_labels, np.int64).tolist())
    return m
