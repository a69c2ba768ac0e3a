"""Service policies (MODEL.md s6): hand geometries and fast path == reference."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from satqnet_core.earth import R_EARTH_M, geodetic_to_ecef, initial_bearing_rad
from satqnet_core.engine import LinkService
from satqnet_core.link import LinkModel
from satqnet_core.service import bpc_pairs, mpc_pairs, service_edges_reference

ALT_M = 550e3


def hexagon(radius_km=300.0):
    """A hub at (0, 0) and six stations at bearings 0, 60, ..., 300 deg."""
    lat = [0.0]
    lon = [0.0]
    ang = radius_km * 1e3 / R_EARTH_M
    for k in range(6):
        b = math.radians(60 * k)
        la = math.asin(math.sin(ang) * math.cos(b))  # destination from (0, 0) at bearing b
        lo = math.atan2(math.sin(b) * math.sin(ang), math.cos(ang))
        lat.append(math.degrees(la))
        lon.append(math.degrees(lo))
    return np.array(lat), np.array(lon)


def above(lat_deg, lon_deg, alt_m=ALT_M):
    return np.atleast_2d(geodetic_to_ecef(lat_deg, lon_deg, alt_m))


def fast_edges(st_ecef, sat, link, policy, terminals, hub_nearest=False, alt_m=ALT_M):
    ls = LinkService(st_ecef, link, policy, terminals, hub_nearest, sat.shape[0], alt_m)
    e = ls.edges(sat)
    return {(int(a), int(b)): (float(r), int(s)) for a, b, s, r in zip(e.a, e.b, e.sat, e.rate_hz)}


def test_hexagon_mpc_gives_six_spokes_and_six_ring_edges():
    lat, lon = hexagon()
    st_ecef = geodetic_to_ecef(lat, lon, 0.0)
    link = LinkModel.from_config({})
    sat = above(0.0, 0.0)
    edges = fast_edges(st_ecef, sat, link, "mpc", 7)
    spokes = {(0, g) for g in range(1, 7)}
    ring = {tuple(sorted((g, g % 6 + 1))) for g in range(1, 7)}
    assert set(edges) == spokes | ring
    assert len(edges) == 12
    ref = service_edges_reference(sat, st_ecef, lat, lon, link, "mpc", 7)
    assert set(ref) == set(edges)


def test_hexagon_bpc_t2_gives_one_edge_hub_to_nearest():
    lat, lon = hexagon()
    st_ecef = geodetic_to_ecef(lat, lon, 0.0)
    link = LinkModel.from_config({})
    # the satellite sits slightly towards station 1 (bearing 0), so 0 and 1 are nearest
    sat = above(0.3, 0.0)
    edges = fast_edges(st_ecef, sat, link, "bpc", 2)
    assert list(edges) == [(0, 1)]
    # BPC with T = 7 joins every pair: 21 edges
    assert len(fast_edges(st_ecef, sat, link, "bpc", 7)) == 21


def test_two_satellites_serving_the_same_pair_keep_the_max_rate():
    lat = np.array([0.0, 0.0])
    lon = np.array([0.0, 2.0])
    st_ecef = geodetic_to_ecef(lat, lon, 0.0)
    link = LinkModel.from_config({})
    sats = np.vstack([above(0.0, 1.0), above(0.0, 1.0, 700e3)])  # the lower one is stronger
    edges = fast_edges(st_ecef, sats, link, "bpc", 2, alt_m=700e3)
    assert list(edges) == [(0, 1)]
    rate, s = edges[(0, 1)]
    one = fast_edges(st_ecef, sats[:1], link, "bpc", 2, alt_m=700e3)[(0, 1)][0]
    two = fast_edges(st_ecef, sats[1:], link, "bpc", 2, alt_m=700e3)[(0, 1)][0]
    assert one > two
    assert rate == one and s == 0


def test_min_rate_filter_drops_weak_edges():
    lat, lon = hexagon()
    st_ecef = geodetic_to_ecef(lat, lon, 0.0)
    strong = LinkModel.from_config({})
    edges = fast_edges(st_ecef, above(0.0, 0.0), strong, "mpc", 7)
    cut = float(np.median([r for r, _ in edges.values()]))
    filt = LinkModel.from_config({"min_rate_hz": cut})
    kept = fast_edges(st_ecef, above(0.0, 0.0), filt, "mpc", 7)
    assert set(kept) == {e for e, (r, _) in edges.items() if r >= cut}


def test_ring_orders_by_bearing_and_handles_small_sets():
    lat, lon = hexagon()
    # members given out of bearing order: the ring must follow bearings 0, 60, ..., 300
    members = [0, 4, 2, 6, 1, 3, 5]
    pairs = mpc_pairs(members, lat, lon)
    ring = pairs[6:]
    assert ring == [(1, 2), (2, 3), (3, 4), (4, 5), (5, 6), (6, 1)]
    assert mpc_pairs([0, 3, 5], lat, lon) == [(0, 3), (0, 5), (3, 5)]
    assert mpc_pairs([0, 3], lat, lon) == [(0, 3)]
    assert mpc_pairs([0], lat, lon) == []
    assert bpc_pairs([4, 1, 2]) == [(4, 1), (4, 2), (1, 2)]
    b = initial_bearing_rad(lat[0], lon[0], lat[2], lon[2])
    assert b == pytest.approx(math.radians(60), abs=1e-9)


def _random_case(seed, n_st, n_sat):
    rng = np.random.default_rng(seed)
    # stations in a 30 x 30 deg patch so that many satellites see several
    lat = rng.uniform(-15, 15, n_st)
    lon = rng.uniform(-15, 15, n_st)
    st_ecef = geodetic_to_ecef(lat, lon, 0.0)
    sl = rng.uniform(-18, 18, n_sat)
    so = rng.uniform(-18, 18, n_sat)
    alt = rng.uniform(500e3, 1400e3, n_sat)
    sat = geodetic_to_ecef(sl, so, alt)
    # the kernel derives lat/lon from the unit vectors; give the reference the same
    unit = st_ecef / np.linalg.norm(st_ecef, axis=1, keepdims=True)
    lat_u = np.degrees(np.arcsin(unit[:, 2]))
    lon_u = np.degrees(np.arctan2(unit[:, 1], unit[:, 0]))
    return st_ecef, lat_u, lon_u, sat


@settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), n_st=st.integers(2, 120), n_sat=st.integers(1, 40),
       policy=st.sampled_from(["bpc", "mpc"]), terminals=st.integers(2, 7),
       hub_nearest=st.booleans())
def test_fast_path_equals_reference(seed, n_st, n_sat, policy, terminals, hub_nearest):
    st_ecef, lat, lon, sat = _random_case(seed, n_st, n_sat)
    link = LinkModel.from_config({"min_rate_hz": 50.0})
    fast = fast_edges(st_ecef, sat, link, policy, terminals, hub_nearest, alt_m=1400e3)
    ref = service_edges_reference(sat, st_ecef, lat, lon, link, policy, terminals,
                                  "hub_nearest" if hub_nearest else "satellite_nearest")
    assert set(fast) == set(ref)
    for key, (rate, s) in ref.items():
        assert fast[key][0] == pytest.approx(rate, rel=1e-12)
        assert fast[key][1] == s
