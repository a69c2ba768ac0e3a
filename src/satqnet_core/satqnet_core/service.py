"""Service sets and the BPC / MPC service policies (MODEL.md section 6).

This module is the readable reference: plain Python over the dense
visibility of :func:`satqnet_core.link.visible_pairs_dense`. The engine uses
the equivalent fused numba kernel :func:`satqnet_core.kernels.service_edges`;
tests assert both give the same edges and rates.
"""

import numpy as np

from .earth import initial_bearing_rad
from .errors import ConfigError
from .link import visible_pairs_dense

__all__ = [
    "POLICIES",
    "NEIGHBORHOODS",
    "bpc_pairs",
    "mpc_pairs",
    "service_set",
    "service_edges_reference",
]

POLICIES = ("bpc", "mpc")
NEIGHBORHOODS = ("satellite_nearest", "hub_nearest")


def bpc_pairs(members):
    """Bipartite service: every unordered pair of the service set."""
    m = list(members)
    return [(m[i], m[j]) for i in range(len(m)) for j in range(i + 1, len(m))]


def mpc_pairs(members, lat_deg, lon_deg):
    """Hub-spoke-ring service over ``members`` (hub first).

    Spokes join the hub to every other member; the ring joins the non-hub
    members in order of initial bearing from the hub (ties by station id),
    cyclically for 3 or more, one edge for 2, none for 1.

    Parameters
    ----------
    members : sequence of int
        Service set, hub first.
    lat_deg, lon_deg : arrays indexed by station id
        Station coordinates (degrees).
    """
    m = list(members)
    if len(m) < 2:
        return []
    hub, others = m[0], m[1:]
    pairs = [(hub, g) for g in others]
    bearing = {g: float(initial_bearing_rad(lat_deg[hub], lon_deg[hub], lat_deg[g], lon_deg[g]))
               for g in others}
    ring = sorted(others, key=lambda g: (bearing[g], g))
    if len(ring) == 2:
        pairs.append((ring[0], ring[1]))
    elif len(ring) >= 3:
        pairs.extend((ring[i], ring[(i + 1) % len(ring)]) for i in range(len(ring)))
    return pairs


def service_set(visible, range_m, terminals, neighborhood, station_unit):
    """Service set U_s of one satellite (hub first).

    Parameters
    ----------
    visible : sequence of int
        Visible station ids.
    range_m : sequence of float
        Their slant ranges.
    terminals : int
        T.
    neighborhood : {"satellite_nearest", "hub_nearest"}
        ``satellite_nearest``: the T nearest by slant range (ties by id).
        ``hub_nearest``: the nearest station is the hub, then the T-1 visible
        stations nearest to it on the sphere (ties by id).
    station_unit : (N, 3) array
        Station unit vectors (great-circle order = decreasing dot product).
    """
    order = sorted(range(len(visible)), key=lambda i: (range_m[i], visible[i]))
    if neighborhood == "satellite_nearest":
        return [int(visible[i]) for i in order[:terminals]]
    if neighborhood != "hub_nearest":
        raise ConfigError("service.neighborhood", neighborhood, " | ".join(NEIGHBORHOODS))
    hub = int(visible[order[0]])
    rest = [int(visible[i]) for i in order[1:]]
    rest.sort(key=lambda g: (-float(np.dot(station_unit[hub], station_unit[g])), g))
    return [hub] + rest[: terminals - 1]


def service_edges_reference(sat_ecef_m, station_ecef_m, station_lat_deg, station_lon_deg,
                            link, policy, terminals, neighborhood="satellite_nearest"):
    """Edge list of one epoch by the plain reference path (MODEL.md s5-s6).

    Returns
    -------
    dict
        Mapping ``(a, b)`` (a < b) to ``(rate_hz, satellite)``: the max rate
        over serving satellites (ties: lowest satellite index), feasible
        edges only (rate >= ``link.min_rate_hz``).
    """
    if policy not in POLICIES:
        raise ConfigError("service.policy", policy, " | ".join(POLICIES))
    st_unit = station_ecef_m / np.linalg.norm(station_ecef_m, axis=1, keepdims=True)
    sat_idx, st_idx, rng, cz = visible_pairs_dense(sat_ecef_m, station_ecef_m, link.max_zenith_rad)
    edges = {}
    for s in range(sat_ecef_m.shape[0]):
        sel = sat_idx == s
        vis = st_idx[sel]
        if vis.size < 2:
            continue
        members = service_set(vis.tolist(), rng[sel].tolist(), terminals, neighborhood, st_unit)
        eta = {int(g): float(link.eta(r, c)) for g, r, c in zip(vis, rng[sel], cz[sel])}
        if policy == "bpc":
            pairs = bpc_pairs(members)
        else:
            pairs = mpc_pairs(members, station_lat_deg, station_lon_deg)
        for g, h in pairs:
            rate = link.source_rate_hz * (eta[g] * eta[h])
            if rate < link.min_rate_hz:
                continue
            key = (min(g, h), max(g, h))
            if key not in edges or rate > edges[key][0]:
                edges[key] = (rate, s)
    return edges
