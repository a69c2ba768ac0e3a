"""Tests for the streamed land mask and its derived products (landmask.py, MODEL.md section 3).

Everything is checked against the full mask as ``global_land_mask`` loads it
(933 MB, loaded once for this file), and snapping against the previous
implementation, which indexed that full mask's coast in one KD-tree.
"""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from global_land_mask import globe
from scipy.spatial import cKDTree

from satqnet_core import landmask
from satqnet_core.earth import R_EARTH_M, great_circle_distance_m, unit_vectors
from satqnet_core.ground import _in_regions, _wrap_lon_deg, lattice_points, snap_to_land

MASK = globe._mask  # True = ocean
N_LAT, N_LON = MASK.shape


@pytest.fixture(scope="module")
def compact():
    return landmask.compact_mask()


def test_cell_index_matches_globe():
    rng = np.random.default_rng(3)
    lat = np.concatenate([rng.uniform(-90, 90, 20000), [-90.0, 90.0, -89.999, 89.999, 0.0, 1e-12]])
    lon = np.concatenate([rng.uniform(-180, 180, 20000), [-180.0, 180.0, 179.999, -179.999, 0.0, -1e-12]])
    i_lat, i_lon = landmask.cell_index(lat, lon)
    assert np.array_equal(i_lat, globe.lat_to_index(lat))
    assert np.array_equal(i_lon, globe.lon_to_index(lon))


def test_ocean_at_matches_the_mask(compact):
    rng = np.random.default_rng(4)
    i = rng.integers(0, N_LAT, 300000)
    j = rng.integers(0, N_LON, 300000)
    # Whole rows at band edges and the poles, and both wrap columns.
    rows = np.array([0, 239, 240, 6000, 10800, 19200, N_LAT - 1])
    i = np.concatenate([i, np.repeat(rows, N_LON), rng.integers(0, N_LAT, 2000), rng.integers(0, N_LAT, 2000)])
    j = np.concatenate([j, np.tile(np.arange(N_LON), rows.size), np.zeros(2000, int), np.full(2000, N_LON - 1)])
    assert np.array_equal(compact.ocean_at(i, j), MASK[i, j])


def _coast_reference(r):
    """Coastal land cells of mask row r, straight from the full mask."""
    wet = np.roll(MASK[r], 1) | np.roll(MASK[r], -1)
    if r > 0:
        wet |= MASK[r - 1]
    if r < N_LAT - 1:
        wet |= MASK[r + 1]
    return np.flatnonzero(wet & ~MASK[r])


def test_coast_cells_match_the_mask(compact):
    rows = [0, 1, 239, 240, 241, 4800] + list(range(6000, 6100)) + [10799, 10800, 19200, 19440, N_LAT - 2, N_LAT - 1]
    flags = np.zeros(N_LAT, dtype=bool)
    flags[rows] = True
    i_lat, i_lon = compact.coast_cells(flags)
    want_lat = np.concatenate([np.full(_coast_reference(r).size, r) for r in rows])
    want_lon = np.concatenate([_coast_reference(r) for r in rows])
    assert want_lat.size > 1000  # the rows cross coasts: the comparison is not vacuous
    assert np.array_equal(i_lat, want_lat) and np.array_equal(i_lon, want_lon)
    assert compact.coast_off[-1] == compact.coast_col.size and compact.flip_off[-1] == compact.flip_col.size


@pytest.mark.parametrize("step_deg", [landmask.RASTER_STEP_DEG, 0.2, 1.0])
def test_raster_is_the_land_fraction_of_each_block(step_deg):
    lat, lon, land = landmask.land_fraction_raster(step_deg)
    block = round(step_deg * 120)
    n_r, n_c = N_LAT // block, N_LON // block
    assert land.shape == (n_r, n_c) and lat.shape == (n_r,) and lon.shape == (n_c,)
    assert lat[0] == pytest.approx(-90 + step_deg / 2) and lon[0] == pytest.approx(-180 + step_deg / 2)
    # raster row 0 is the South Pole, mask row 0 the North Pole
    for bi in (0, n_r // 9, n_r // 2, n_r * 2 // 3, n_r - 1):
        r0 = (n_r - 1 - bi) * block
        want = 1.0 - MASK[r0:r0 + block].reshape(block, n_c, block).mean(axis=(0, 2))
        np.testing.assert_allclose(land[bi], want, rtol=0, atol=1e-6)
    assert 0.25 < land.mean() < 0.35  # land is about 29 % of the sphere, more of the equal-angle grid


def test_derived_products_are_read_back_from_the_disk_cache(tmp_path, monkeypatch, compact):
    monkeypatch.setenv("SATQNET_CACHE_DIR", str(tmp_path))
    counts = (1 - MASK[::24, ::24]).astype(np.uint16)  # any raster of the 0.2-degree shape
    landmask._write(landmask._cache_path("compact"), compact.to_arrays())
    landmask._write(landmask._cache_path("raster", 0.2), {"land_count": counts})

    def no_pass(*args, **kwargs):
        raise AssertionError("the mask was streamed although the cache holds its products")

    monkeypatch.setattr(landmask, "derive_from_mask", no_pass)
    landmask.compact_mask.cache_clear()
    landmask.land_fraction_raster.cache_clear()
    try:
        again = landmask.compact_mask()
        assert all(np.array_equal(again.to_arrays()[k], v) for k, v in compact.to_arrays().items())
        _, _, land = landmask.land_fraction_raster(0.2)
        assert np.array_equal(land, counts[::-1] / np.float32(576))
        # A damaged entry is derived again, not trusted.
        landmask._cache_path("compact").write_bytes(b"not an npz")
        landmask.compact_mask.cache_clear()
        with pytest.raises(AssertionError, match="streamed"):
            landmask.compact_mask()
    finally:
        landmask.compact_mask.cache_clear()
        landmask.land_fraction_raster.cache_clear()


def test_raster_step_must_tile_the_mask():
    for bad in (0.3, 0.25, 0.0, -0.2):
        with pytest.raises(ValueError, match="step_deg"):
            landmask.land_fraction_raster(bad)


@pytest.fixture(scope="module")
def reference_coast():
    """The previous implementation's index: a KD-tree over every coastal cell of the full mask."""
    # As the previous ground._coast_index did it: bit-packed along longitude (bit 7 of byte b is column 8b).
    p = np.packbits(MASK, axis=1)
    wet = np.right_shift(p, 1)
    wet |= np.left_shift(p, 1)
    wet[:, 1:] |= p[:, :-1] << 7
    wet[:, 0] |= p[:, -1] << 7
    wet[:, :-1] |= p[:, 1:] >> 7
    wet[:, -1] |= p[:, 0] >> 7
    wet[1:] |= p[:-1]
    wet[:-1] |= p[1:]
    wet &= ~p
    del p
    r, b = np.nonzero(wet)
    k, bit = np.nonzero(np.unpackbits(wet[r, b][:, None], axis=1))
    del wet
    i_lat, i_lon = r[k], b[k] * 8 + bit
    lat_step = globe._lat[1] - globe._lat[0]
    lon_step = globe._lon[1] - globe._lon[0]
    cell_lat = globe._lat[0] + (np.arange(N_LAT) + 0.5) * lat_step
    cell_lon = globe._lon[0] + (np.arange(N_LON) + 0.5) * lon_step
    cl, sl = np.cos(np.radians(cell_lat)), np.sin(np.radians(cell_lat))
    co, so = np.cos(np.radians(cell_lon)), np.sin(np.radians(cell_lon))
    xyz = np.stack([cl[i_lat] * co[i_lon], cl[i_lat] * so[i_lon], sl[i_lat]], axis=1)
    return cKDTree(xyz, balanced_tree=False, compact_nodes=False), cell_lat[i_lat], cell_lon[i_lon]


def _snap_reference(coast, lat, lon, radius_km):
    tree, coast_lat, coast_lon = coast
    lat, lon = lat.copy(), lon.copy()
    snapped = np.zeros(lat.shape, bool)
    keep = np.ones(lat.shape, bool)
    water = np.flatnonzero(~globe.is_land(lat, lon))
    radius_rad = min(radius_km / (R_EARTH_M / 1000.0), math.pi)
    chord = 2.0 * math.sin(radius_rad / 2.0) * (1.0 + 1e-9) + 1e-12
    _, nearest = tree.query(unit_vectors(lat[water], lon[water]), k=1, distance_upper_bound=chord)
    found = nearest < coast_lat.size
    nearest = np.where(found, nearest, 0)
    new_lat, new_lon = coast_lat[nearest], coast_lon[nearest]
    found &= great_circle_distance_m(lat[water], lon[water], new_lat, new_lon) <= radius_km * 1000.0
    lat[water[found]] = new_lat[found]
    lon[water[found]] = new_lon[found]
    snapped[water[found]] = True
    keep[water[~found]] = False
    return lat, lon, snapped, keep


def _cases():
    for alpha, radius in ((-1.0, 100.0), (0.8, 100.0), (0.8, 0.0), (0.8, 300.0), (2.0, 100.0)):
        lat, lon, _ = lattice_points(alpha)
        yield f"lattice alpha={alpha} r={radius}", lat, lon, radius
    lat, lon, _ = lattice_points(0.8)
    sel = _in_regions(lat, lon, ((30.0, 72.0, -15.0, 45.0),))
    yield "Europe box", lat[sel], lon[sel], 100.0
    rng = np.random.default_rng(11)
    lat = np.degrees(np.arcsin(rng.uniform(-1, 1, 4000)))
    lon = rng.uniform(-180, 180, 4000)
    yield "random r=100", lat, lon, 100.0
    yield "random r=800", lat[:800], lon[:800], 800.0
    yield ("poles and date line", np.array([90.0, -90.0, 0.0, 0.0, 65.0]),
           np.array([0.0, 180.0, 180.0, -180.0, -168.9]), 200.0)


CASES = list(_cases())


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_snapping_is_bit_identical_to_the_full_mask_index(reference_coast, case):
    name, lat, lon, radius = case
    got = snap_to_land(lat, lon, radius)
    want = _snap_reference(reference_coast, lat, _wrap_lon_deg(lon), radius)
    assert got[2].any() or radius == 0.0, name  # something was snapped: the comparison bites
    for g, w in zip(got, want):
        assert g.dtype == w.dtype and np.array_equal(g, w), name


def test_cold_snapped_build_stays_small_and_never_loads_the_full_mask(tmp_path):
    code = (
        "import json, sys\n"
        "from satqnet_core.ground import build_stations\n"
        "st = build_stations(0.8)\n"
        # VmHWM, not ru_maxrss: Linux carries ru_maxrss over from the forking (mask-holding) test process.
        "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM:')][0].split()[1]\n"
        "print(json.dumps({'n': st.n, 'maxrss_mb': int(hwm) / 1024,\n"
        "                  'globe': 'global_land_mask.globe' in sys.modules}))\n")
    env = dict(os.environ, SATQNET_CACHE_DIR=str(tmp_path / "cold"))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert not res["globe"]
    assert res["n"] == 945  # the baseline lattice (summary.json n_stations)
    # The full mask alone is 890 MiB; a streamed pass holds two 10 MB bands.
    assert res["maxrss_mb"] < 400, res
    assert list((tmp_path / "cold").glob("land-compact-*.npz")) and list((tmp_path / "cold").glob("land-raster-*.npz"))
