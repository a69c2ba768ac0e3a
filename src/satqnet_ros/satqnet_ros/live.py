"""The twin's tables as small JSON-ready dicts, for the live servers (Foxglove plots, ``satqnet view``).

The PointCloud2 record tables (satellites, ground_stations, edges) are
opaque to a browser and the typed ``Metrics``/``Forecast`` messages hold
parallel arrays, so the servers also send these flat forms: one metrics row
per epoch (:func:`metrics_rows` of a ``Metrics`` message ->
:func:`metrics_record`), the forecast of every (criterion, threshold)
(:func:`forecast_rows` of a ``Forecast`` -> :func:`forecast_record`), the
stations once (:func:`stations_record`) and a map frame of satellites and
links (:func:`frame_record`). NaN and inf become
``None`` (JSON has neither); their meaning is in the README topic contract.
"""

import math

import numpy as np

from satqnet_core.earth import ecef_to_geodetic

from .messages import (CRITERIA, EDGE_DTYPE, SATELLITE_DTYPE, STATION_DTYPE, ecef_m, from_cloud,
                       threshold_tag)

__all__ = ["num", "thresholds_of", "metrics_rows", "forecast_rows", "metrics_record", "forecast_record",
           "stations_record", "frame_record", "decode"]


def num(x):
    """A JSON number, or None for NaN/inf."""
    x = float(x)
    return x if math.isfinite(x) else None


def _theta_of_tag(tag):
    return float(tag.replace("p", ".")) if "p" in tag else int(tag) / 100.0


def thresholds_of(names):
    """``{criterion: [theta, ...]}`` from the ``up_<criterion>_<tag>`` fields of a metrics table."""
    out = {}
    for name in names:
        parts = name.split("_")
        if len(parts) == 3 and parts[0] == "up" and parts[1] in CRITERIA:
            out.setdefault(parts[1], []).append(_theta_of_tag(parts[2]))
    return out


def metrics_rows(msg):
    """The one-row ``metrics`` table of a ``satqnet_interfaces/Metrics`` message."""
    from .typed_messages import metrics_row

    row = metrics_row(msg)
    rows = np.zeros(1, row.dtype)
    rows[0] = row
    return rows


def forecast_rows(msg):
    """``waits/forecast`` rows of a ``satqnet_interfaces/Forecast`` message."""
    from .typed_messages import forecast_table

    return forecast_table(msg)


def metrics_record(rows):
    """The one-row ``metrics`` table as a flat dict (``up_*`` fields included)."""
    r = rows[0]
    out = {}
    for name in rows.dtype.names:
        v = r[name]
        out[name] = int(v) if rows.dtype.fields[name][0].kind in "ui" else num(v)
    out["thresholds"] = thresholds_of(rows.dtype.names)
    return out


def forecast_record(rows):
    """``waits/forecast`` rows as ``{"k": k, "wait_s": {"city_050": s or None, ...}, "lookahead_s": s}``."""
    if rows.shape[0] == 0:
        return {"k": None, "wait_s": {}, "lookahead_s": None}
    waits = {}
    for r in rows:
        waits[f"{CRITERIA[int(r['criterion'])]}_{threshold_tag(float(r['threshold']))}"] = num(r["wait_s"])
    return {"k": int(rows["k"][0]), "wait_s": waits, "lookahead_s": num(rows["lookahead_s"][0])}


def stations_record(rows):
    """``ground_stations`` as lists: lat_deg, lon_deg (rounded to 0.01 deg), cities per station."""
    return {"lat_deg": np.round(rows["lat_deg"], 2).tolist(), "lon_deg": np.round(rows["lon_deg"], 2).tolist(),
            "n_cities": rows["n_cities"].astype(int).tolist()}


def frame_record(sat_rows, edge_rows, k=None):
    """Satellites (geodetic lat/lon, deg, 0.01 deg) and links (station pairs, rate) of one epoch."""
    lat, lon, _alt = ecef_to_geodetic(ecef_m(sat_rows))
    return {"k": k,
            "sat_lat_deg": np.round(lat, 2).tolist(), "sat_lon_deg": np.round(lon, 2).tolist(),
            "shell": sat_rows["shell"].astype(int).tolist(),
            "a": edge_rows["station_a"].astype(int).tolist(), "b": edge_rows["station_b"].astype(int).tolist(),
            "sat": edge_rows["satellite"].astype(int).tolist(),
            "rate_hz": [float(f"{v:.4g}") for v in edge_rows["rate_hz"].tolist()]}


_DTYPES = {"satellites": SATELLITE_DTYPE, "ground_stations": STATION_DTYPE, "edges": EDGE_DTYPE}


def decode(topic_tail, msg):
    """Rows of a twin table by its topic (relative to the namespace): PointCloud2 tables, typed metrics/forecast."""
    if topic_tail == "metrics":
        return metrics_rows(msg)
    if topic_tail == "waits/forecast":
        return forecast_rows(msg)
    return from_cloud(msg, _DTYPES.get(topic_tail))
