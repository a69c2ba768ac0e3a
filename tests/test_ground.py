"""Tests for the ground-station lattice, land snapping and regions (MODEL.md section 3).

The first snapped build loads the shipped land mask and indexes its coast
(a few seconds); every later build in this file reuses both.
"""

import math

import numpy as np
import pytest
from global_land_mask import globe

from satqnet_core.earth import R_EARTH_M, great_circle_distance_m
from satqnet_core.errors import ConfigError
from satqnet_core.ground import (
    StationSet,
    build_stations,
    lattice_points,
    snap_to_land,
)

R_KM = R_EARTH_M / 1000.0
ALPHAS = (-1.0, 0.0, 0.5, 0.8, 1.0, 1.5)
# One mask cell is 1/120 deg (<= 0.93 km); its diagonal bounds how far the
# coastal-cell centre can be from the true nearest land of the mask.
MASK_CELL_DIAG_KM = 1.4


def _rows(row):
    return {int(j): np.flatnonzero(row == j) for j in np.unique(row)}


def test_rows_cover_both_poles_with_one_station():
    lat, lon, row = lattice_points(0.8)
    # 25 * 3.6 deg = 90 deg must be a row despite floating point.
    assert row.min() == -25 and row.max() == 25
    assert np.allclose(lat, row * 3.6, rtol=0, atol=1e-12)
    for j, pole_lat in ((-25, -90.0), (25, 90.0)):
        sel = row == j
        assert sel.sum() == 1
        assert lat[sel][0] == pole_lat


def test_row_counts_follow_the_spacing_formula():
    # Hand values: equator 2 pi R / 400 km = 100.07 -> 100 stations for any
    # alpha; at 43.2 deg (row 12) alpha = 0.8 gives d = 400 / cos^0.8 =
    # 516.2 km on a 29,190 km parallel -> 56 stations.
    for alpha in ALPHAS:
        _, _, row = lattice_points(alpha)
        assert np.sum(row == 0) == 100
    _, _, row = lattice_points(0.8)
    assert np.sum(row == 12) == 56
    for alpha in ALPHAS:
        lat, _, row = lattice_points(alpha)
        for j, idx in _rows(row).items():
            c = math.cos(math.radians(lat[idx[0]]))
            if abs(j) == 25:
                expected = 1
            else:
                d_km = max(400.0 / c**alpha, 50.0)
                expected = max(1, math.floor(2 * math.pi * R_KM * c / d_km))
            assert idx.size == expected, (alpha, j)


def test_alpha_minus_one_is_equal_angular_except_poles_and_floor():
    lat, _, row = lattice_points(-1.0)
    counts = {j: idx.size for j, idx in _rows(row).items()}
    for j, n in counts.items():
        c = math.cos(math.radians(j * 3.6))
        if abs(j) == 25:
            assert n == 1
        elif 400.0 * c >= 50.0:
            assert n == 100, j
    # Without the floor every non-pole row has the same count.
    _, _, row0 = lattice_points(-1.0, min_spacing_km=0.0)
    counts0 = {j: idx.size for j, idx in _rows(row0).items()}
    assert {n for j, n in counts0.items() if abs(j) != 25} == {100}
    assert counts0[25] == counts0[-25] == 1


def test_spacing_floor_is_honoured():
    for alpha in ALPHAS + (2.0,):
        for floor_km in (50.0, 300.0):
            lat, _, row = lattice_points(alpha, min_spacing_km=floor_km)
            for j, idx in _rows(row).items():
                if abs(j) == 25:
                    continue
                circumference_km = 2 * math.pi * R_KM * math.cos(math.radians(lat[idx[0]]))
                assert idx.size <= circumference_km / floor_km or idx.size == 1
    # alpha = -1 at 86.4 deg: unfloored spacing 400 cos = 25 km, floored to 50 km.
    _, _, row = lattice_points(-1.0)
    assert np.sum(row == 24) == math.floor(2 * math.pi * R_KM * math.cos(math.radians(86.4)) / 50.0) == 50


def test_odd_rows_shifted_half_a_spacing_and_order_by_m():
    for alpha in (-1.0, 0.8):
        lat, lon, row = lattice_points(alpha)
        assert np.all(lon >= -180.0) and np.all(lon < 180.0)
        assert np.all(np.diff(row) >= 0)
        for j, idx in _rows(row).items():
            n = idx.size
            step = 360.0 / n
            unwrapped = np.mod(lon[idx], 360.0)
            m = np.arange(n)
            expected = (m + (0.5 if j % 2 else 0.0)) * step
            # Exact up to the ulp of 360 deg (wrap and unwrap).
            assert np.allclose(unwrapped, expected, rtol=0, atol=1e-9), (alpha, j)


def test_counts_strictly_fall_as_alpha_rises():
    none_counts = [build_stations(a, land="none").n for a in ALPHAS]
    snap_counts = [build_stations(a, land="snap").n for a in ALPHAS]
    assert all(x > y for x, y in zip(none_counts, none_counts[1:])), none_counts
    assert all(x > y for x, y in zip(snap_counts, snap_counts[1:])), snap_counts
    assert none_counts == [lattice_points(a)[0].size for a in ALPHAS]
    assert all(s < n for s, n in zip(snap_counts, none_counts))


def test_build_equals_lattice_then_snap_and_ids_renumbered():
    lat0, lon0, row0 = lattice_points(0.8)
    lat, lon, snapped, keep = snap_to_land(lat0, lon0, 100.0)
    st = build_stations(0.8)
    assert st.n == keep.sum()
    assert np.array_equal(st.lat_deg, lat[keep])
    assert np.array_equal(st.lon_deg, lon[keep])
    assert np.array_equal(st.row, row0[keep])
    assert np.array_equal(st.snapped, snapped[keep])
    rec = st.to_records()
    assert set(rec) == {"id", "lat_deg", "lon_deg", "row", "snapped", "x_m", "y_m", "z_m"}
    assert np.array_equal(rec["id"], np.arange(st.n))
    assert np.array_equal(np.stack([rec["x_m"], rec["y_m"], rec["z_m"]], axis=1), st.ecef_m)


def test_snapped_points_on_land_within_radius_and_unsnapped_were_on_land():
    lat0, lon0, _ = lattice_points(0.8)
    was_land = globe.is_land(lat0, lon0)
    lat, lon, snapped, keep = snap_to_land(lat0, lon0, 100.0)
    assert np.all(globe.is_land(lat[keep], lon[keep]))
    moved_m = great_circle_distance_m(lat0, lon0, lat, lon)
    assert np.all(moved_m[snapped] <= 100e3)
    assert np.all(moved_m[snapped] > 0.0)
    # Land points stay put; water points are either snapped or dropped.
    assert np.array_equal(snapped, ~was_land & keep)
    assert np.all(keep[was_land])
    assert np.array_equal(lat[~snapped], lat0[~snapped])
    assert np.array_equal(lon[~snapped], lon0[~snapped])
    assert snapped.sum() > 100 and (~keep).sum() > 1000


def _brute_force_nearest_land_km(lat_deg, lon_deg, radius_km, step_km=0.5):
    """Nearest mask land on a fine local grid (azimuthal equidistant), km."""
    k = np.arange(-radius_km, radius_km + step_km / 2, step_km)
    east, north = np.meshgrid(k, k)
    dist = np.hypot(east, north)
    inside = dist <= radius_km
    east, north, dist = east[inside], north[inside], dist[inside]
    bearing = np.arctan2(east, north)
    d = dist / R_KM
    p1, l1 = math.radians(lat_deg), math.radians(lon_deg)
    p2 = np.arcsin(np.sin(p1) * np.cos(d) + np.cos(p1) * np.sin(d) * np.cos(bearing))
    l2 = l1 + np.arctan2(np.sin(bearing) * np.sin(d) * np.cos(p1), np.cos(d) - np.sin(p1) * np.sin(p2))
    lat2 = np.degrees(p2)
    lon2 = np.mod(np.degrees(l2) + 180.0, 360.0) - 180.0
    land = globe.is_land(lat2, lon2)
    return dist[land].min() if land.any() else np.inf


def test_snap_finds_the_nearest_land():
    lat0, lon0, _ = lattice_points(0.8)
    lat, lon, snapped, keep = snap_to_land(lat0, lon0, 100.0)
    idx = np.flatnonzero(snapped)[::12]
    for i in idx:
        got_km = great_circle_distance_m(lat0[i], lon0[i], lat[i], lon[i]) / 1e3
        want_km = _brute_force_nearest_land_km(lat0[i], lon0[i], 100.0)
        # The 0.5 km brute-force grid and the mask cell both blur the answer.
        assert abs(got_km - want_km) <= MASK_CELL_DIAG_KM, (lat0[i], lon0[i], got_km, want_km)
    # Dropped points really have no land within 100 km.
    for i in np.flatnonzero(~keep)[::150]:
        assert _brute_force_nearest_land_km(lat0[i], lon0[i], 100.0) > 100.0 - MASK_CELL_DIAG_KM


def test_snap_known_points():
    # Central Pacific: nearest land is far away. Off Lisbon (39.0 N, 9.75 W):
    # the Portuguese coast is about 30 km east. Lisbon itself is land.
    lat, lon, snapped, keep = snap_to_land([0.0, 39.0, 38.72], [-140.0, -9.75, -9.14], 100.0)
    assert list(keep) == [False, True, True]
    assert list(snapped) == [False, True, False]
    moved_km = great_circle_distance_m(39.0, -9.75, lat[1], lon[1]) / 1e3
    assert 5.0 < moved_km < 60.0
    assert -9.75 < lon[1] < -8.5
    # Radius 0 drops every water point.
    _, _, snapped0, keep0 = snap_to_land([39.0, 38.72], [-9.75, -9.14], 0.0)
    assert list(keep0) == [False, True] and not snapped0.any()


def test_determinism_and_fresh_arrays():
    a = build_stations(0.8)
    a.lat_deg[:] = 0.0
    b = build_stations(0.8)
    c = build_stations(0.8)
    for field in ("lat_deg", "lon_deg", "row", "snapped", "ecef_m", "unit"):
        assert np.array_equal(getattr(b, field), getattr(c, field))
    assert not np.array_equal(a.lat_deg, b.lat_deg)
    lat0, lon0, _ = lattice_points(0.8)
    r1 = snap_to_land(lat0, lon0)
    r2 = snap_to_land(lat0, lon0)
    for x, y in zip(r1, r2):
        assert np.array_equal(x, y)


def test_positions_on_the_sphere():
    st = build_stations(1.0)
    assert st.ecef_m.shape == (st.n, 3) and st.ecef_m.dtype == np.float64
    # Float64 keeps |r| = R to well below a millimetre.
    assert np.allclose(np.linalg.norm(st.ecef_m, axis=1), R_EARTH_M, rtol=0, atol=1e-6)
    assert np.allclose(st.unit * R_EARTH_M, st.ecef_m, rtol=0, atol=1e-6)
    lat = np.degrees(np.arcsin(st.unit[:, 2]))
    lon = np.degrees(np.arctan2(st.unit[:, 1], st.unit[:, 0]))
    assert np.allclose(lat, st.lat_deg, atol=1e-9)
    dlon = np.mod(lon - st.lon_deg + 180.0, 360.0) - 180.0
    polar = np.abs(st.lat_deg) > 89.9
    assert np.allclose(dlon[~polar], 0.0, atol=1e-9)
    assert np.all(st.lon_deg >= -180.0) and np.all(st.lon_deg < 180.0)


def test_station_set_from_lat_lon():
    st = StationSet.from_lat_lon([0.0, 90.0], [180.0, 10.0])
    assert st.n == 2
    assert st.lon_deg[0] == -180.0
    assert np.allclose(st.ecef_m[0], [-R_EARTH_M, 0.0, 0.0], atol=1e-6)
    assert np.allclose(st.ecef_m[1], [0.0, 0.0, R_EARTH_M], atol=1e-6)
    assert not st.snapped.any() and st.row.dtype == np.int32


def test_region_filter():
    europe = [35.0, 60.0, -10.0, 30.0]
    lat0, lon0, _ = lattice_points(0.8)
    inside = (lat0 >= 35) & (lat0 <= 60) & (lon0 >= -10) & (lon0 <= 30)
    st = build_stations(0.8, land="none", regions=[europe])
    assert st.n == inside.sum() > 20
    assert np.array_equal(st.lat_deg, lat0[inside])
    assert np.array_equal(st.lon_deg, lon0[inside])
    both = build_stations(0.8, land="none", regions=[europe, [-40.0, -10.0, 110.0, 155.0]])
    assert both.n > st.n
    in_any = (((both.lat_deg >= 35) & (both.lat_deg <= 60) & (both.lon_deg >= -10) & (both.lon_deg <= 30))
              | ((both.lat_deg >= -40) & (both.lat_deg <= -10) & (both.lon_deg >= 110) & (both.lon_deg <= 155)))
    assert in_any.all()
    snapped = build_stations(0.8, regions=[europe])
    assert 0 < snapped.n <= st.n
    # Overlapping boxes keep each point once.
    assert build_stations(0.8, land="none", regions=[europe, europe]).n == st.n


@pytest.mark.parametrize(
    "kwargs, key",
    [
        ({"alpha": -1.01}, "ground.alpha"),
        ({"alpha": 2.5}, "ground.alpha"),
        ({"alpha": float("nan")}, "ground.alpha"),
        ({"alpha": "0.8"}, "ground.alpha"),
        ({"alpha": True}, "ground.alpha"),
        ({"alpha": 0.8, "d_eq_km": 0.0}, "ground.d_eq_km"),
        ({"alpha": 0.8, "row_spacing_deg": 0.0}, "ground.row_spacing_deg"),
        ({"alpha": 0.8, "row_spacing_deg": 91.0}, "ground.row_spacing_deg"),
        ({"alpha": 0.8, "min_spacing_km": -1.0}, "ground.min_spacing_km"),
        ({"alpha": 0.8, "land": "drop"}, "ground.land"),
        ({"alpha": 0.8, "snap_radius_km": -5.0}, "ground.snap_radius_km"),
        ({"alpha": 0.8, "regions": []}, "ground.regions"),
        ({"alpha": 0.8, "regions": "europe"}, "ground.regions"),
        ({"alpha": 0.8, "regions": [[0, 10, 0]]}, "ground.regions[0]"),
        ({"alpha": 0.8, "regions": [[0, 10, 0, 10], [20, 10, 0, 10]]}, "ground.regions[1]"),
        ({"alpha": 0.8, "regions": [[0, 10, 0, 200]]}, "ground.regions[0]"),
        ({"alpha": 0.8, "regions": [[0, 10, "a", 20]]}, "ground.regions[0]"),
        ({"alpha": 0.8, "land": "none", "regions": [[0, 1, -150, -149]]}, "ground.regions"),
    ],
)
def test_config_errors(kwargs, key):
    with pytest.raises(ConfigError) as info:
        build_stations(**kwargs)
    assert info.value.key == key


def test_lattice_and_snap_validate_too():
    with pytest.raises(ConfigError) as info:
        lattice_points(-2.0)
    assert info.value.key == "ground.alpha"
    assert info.value.allowed == "a number in [-1, 2]"
    with pytest.raises(ConfigError):
        snap_to_land([0.0], [0.0], -1.0)
    with pytest.raises(ValueError):
        snap_to_land([95.0], [0.0])
    # A 90-deg row spacing gives the equator and the two poles.
    lat, _, row = lattice_points(0.0, row_spacing_deg=90.0)
    assert sorted(set(lat.tolist())) == [-90.0, 0.0, 90.0]
