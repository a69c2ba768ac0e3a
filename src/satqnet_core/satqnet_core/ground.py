"""Ground-station lattice, land snapping and region filters (MODEL.md section 3).

The lattice has rows of constant latitude ``lat_j = j * row_spacing`` and, in
each row, ``n_j`` stations evenly spaced in longitude with an East-West
spacing that grows as ``d_eq / cos(lat)**alpha`` (floored at
``min_spacing``); odd rows are shifted by half a spacing (triangular lattice).
Stations sit on the sphere of radius :data:`~satqnet_core.earth.R_EARTH_M`.

Land handling uses the 1/120-degree (about 0.93 km) GLOBE land mask shipped
with ``global-land-mask``; nothing is downloaded. The mask is never held
whole (933 MB inflated): :mod:`.landmask` streams it once per installed
version into a compact, disk-cached form (per-row flips and coastal cells,
a few tens of MB), and each snapping call indexes only the coastal cells
within reach of its water points, so ``land="none"`` never pays for it.

Station order (ids): rows from south to north, then by the in-row index m,
i.e. by increasing *unwrapped* longitude ``(m + s_j/2) * 360 / n_j`` starting
at 0 deg (so after wrapping to [-180, 180) a row runs 0 -> 180 then
-180 -> 0). Kept stations are renumbered 0..N-1 in that order.
"""

import functools
import hashlib
import math
import os
from dataclasses import dataclass

import numpy as np

from . import landmask, schema
from .earth import R_EARTH_M, geodetic_to_ecef, great_circle_distance_m, unit_vectors
from .errors import ConfigError

__all__ = [
    "lattice_points",
    "snap_to_land",
    "StationSet",
    "build_stations",
    "LAND_MODES",
]

LAND_MODES = schema.field("ground.land").choices

_R_EARTH_KM = R_EARTH_M / 1000.0
# Rows within this of +-90 deg are pole rows; absorbs 25 * 3.6 = 90 + ulp.
_POLE_TOL_DEG = 1e-9


def _validate_lattice_args(alpha, d_eq_km, row_spacing_deg, min_spacing_km):
    return (
        schema.check("ground.alpha", alpha),
        schema.check("ground.d_eq_km", d_eq_km),
        schema.check("ground.row_spacing_deg", row_spacing_deg),
        schema.check("ground.min_spacing_km", min_spacing_km),
    )


def _wrap_lon_deg(lon_deg):
    out = np.mod(np.asarray(lon_deg, dtype=np.float64) + 180.0, 360.0) - 180.0
    # np.mod of a tiny negative number rounds up to 360, i.e. +180 here.
    return np.where(out >= 180.0, out - 360.0, out)


def _row_count(lat_deg, alpha, d_eq_km, min_spacing_km):
    """Stations in the row at ``lat_deg`` (MODEL.md section 3)."""
    if abs(lat_deg) >= 90.0:
        # cos = 0: one station, and cos**alpha would divide by zero for alpha < 0.
        return 1
    c = math.cos(math.radians(lat_deg))
    spacing_km = max(d_eq_km / c**alpha, min_spacing_km)
    return max(1, math.floor(2.0 * math.pi * _R_EARTH_KM * c / spacing_km))


def lattice_points(alpha, d_eq_km=400.0, row_spacing_deg=3.6, min_spacing_km=50.0):
    """Points of the anisotropic triangular lattice (MODEL.md section 3).

    Row j (j = 0, +-1, ... while ``|j * row_spacing_deg| <= 90``) at latitude
    ``lat_j`` holds ``n_j = max(1, floor(2 pi R cos(lat_j) / d(lat_j)))``
    stations, ``d(lat) = max(d_eq / cos(lat)**alpha, min_spacing)``, at
    longitudes ``(m + s_j/2) * 360 / n_j``, ``s_j = |j| mod 2``, wrapped to
    [-180, 180). A pole row holds one station.

    Parameters
    ----------
    alpha : float
        Anisotropy exponent in [-1, 2]: -1 equal-angular, 0 equal-distance,
        > 0 sparser towards the poles.
    d_eq_km : float
        East-West spacing at the equator, km (> 0).
    row_spacing_deg : float
        Latitude step between rows, degrees, in (0, 90].
    min_spacing_km : float
        Floor on the East-West spacing, km (>= 0).

    Returns
    -------
    lat_deg : numpy.ndarray of float64, shape (n,)
        Latitudes, degrees.
    lon_deg : numpy.ndarray of float64, shape (n,)
        Longitudes in [-180, 180), degrees.
    row : numpy.ndarray of int32, shape (n,)
        Signed row index j (``lat_deg == j * row_spacing_deg``; 0 = equator).

    Raises
    ------
    ConfigError
        For a parameter outside its range (keys ``ground.alpha``,
        ``ground.d_eq_km``, ``ground.row_spacing_deg``, ``ground.min_spacing_km``).

    Notes
    -----
    Points are ordered by row from south to north, then by m. O(n) time.
    """
    alpha, d_eq_km, row_spacing_deg, min_spacing_km = _validate_lattice_args(
        alpha, d_eq_km, row_spacing_deg, min_spacing_km)
    j_max = math.floor(90.0 / row_spacing_deg + _POLE_TOL_DEG)
    lats, lons, rows = [], [], []
    for j in range(-j_max, j_max + 1):
        lat = j * row_spacing_deg
        if abs(lat) >= 90.0 - _POLE_TOL_DEG:
            lat = math.copysign(90.0, lat)
        n = _row_count(lat, alpha, d_eq_km, min_spacing_km)
        shift = 0.5 if j % 2 else 0.0
        lons.append((np.arange(n, dtype=np.float64) + shift) * (360.0 / n))
        lats.append(np.full(n, lat, dtype=np.float64))
        rows.append(np.full(n, j, dtype=np.int32))
    return (np.concatenate(lats), _wrap_lon_deg(np.concatenate(lons)),
            np.concatenate(rows))


def _coast_index(i_lat, i_lon):
    """KD-tree over the centres of the given coastal land cells (see :class:`landmask.CompactMask`).

    The nearest land to a water point lies on the coast, so the nearest
    coastal cell centre is its nearest land point to within one cell
    (~1 km). Unit vectors on the sphere: chord order is great-circle order.
    """
    from scipy.spatial import cKDTree

    lat_ax, lon_ax = landmask.mask_axes()
    # Cell centres, consistent with the truncation in landmask.cell_index.
    lat_step = lat_ax[1] - lat_ax[0]
    lon_step = lon_ax[1] - lon_ax[0]
    cell_lat = lat_ax[0] + (np.arange(lat_ax.size) + 0.5) * lat_step
    cell_lon = lon_ax[0] + (np.arange(lon_ax.size) + 0.5) * lon_step
    cl, sl = np.cos(np.radians(cell_lat)), np.sin(np.radians(cell_lat))
    co, so = np.cos(np.radians(cell_lon)), np.sin(np.radians(cell_lon))
    xyz = np.stack([cl[i_lat] * co[i_lon], cl[i_lat] * so[i_lon], sl[i_lat]], axis=1)
    tree = cKDTree(xyz, balanced_tree=False, compact_nodes=False)
    return tree, cell_lat[i_lat], cell_lon[i_lon]


def _band_rows(lat_deg, angle_rad):
    """Mask rows whose cell centres lie within ``angle_rad`` of latitude of any point, bool (n_lat,).

    A cell within great-circle angle a of a point differs from it by at most
    a in latitude; one row of slack on each side absorbs rounding.
    """
    lat_ax, _ = landmask.mask_axes()
    n_lat = lat_ax.size
    step = lat_ax[1] - lat_ax[0]  # negative: row 0 is at 90 N
    reach = math.degrees(angle_rad) * (1.0 + 1e-9) + 1e-9
    a = (lat_deg + reach - lat_ax[0]) / step - 0.5
    b = (lat_deg - reach - lat_ax[0]) / step - 0.5
    lo = np.clip(np.floor(np.minimum(a, b)).astype(np.int64) - 1, 0, n_lat - 1)
    hi = np.clip(np.ceil(np.maximum(a, b)).astype(np.int64) + 1, 0, n_lat - 1)
    marks = np.zeros(n_lat + 1, dtype=np.int64)
    np.add.at(marks, lo, 1)
    np.add.at(marks, hi + 1, -1)
    return np.cumsum(marks[:-1]) > 0


def snap_to_land(lat_deg, lon_deg, radius_km=100.0):
    """Keep land points, move water points to the nearest land within a radius (MODEL.md section 3).

    Land is the shipped GLOBE mask (the cell ``global_land_mask.globe.is_land``
    reads, 1/120-degree cells). A water point moves to the centre of the
    nearest coastal land cell, nearest by great-circle distance (found exactly
    with a KD-tree on unit vectors: chord order is great-circle order); if
    that is farther than ``radius_km`` the point is dropped. This is the
    nearest land point of the mask to within one cell (~1 km).

    Parameters
    ----------
    lat_deg, lon_deg : array_like, shape (n,)
        Geocentric latitude in [-90, 90] and longitude in [-180, 180], degrees.
    radius_km : float
        Largest great-circle move, km (>= 0; 0 drops every water point).

    Returns
    -------
    lat_deg : numpy.ndarray of float64, shape (n,)
        Latitude after snapping (input value where not snapped), degrees.
    lon_deg : numpy.ndarray of float64, shape (n,)
        Longitude in [-180, 180) after snapping, degrees.
    snapped : numpy.ndarray of bool, shape (n,)
        True where a water point was moved onto land.
    keep : numpy.ndarray of bool, shape (n,)
        False where a water point had no land within ``radius_km``.

    Raises
    ------
    ConfigError
        If ``radius_km`` is negative (key ``ground.snap_radius_km``).

    Notes
    -----
    The mask comes from :func:`.landmask.compact_mask` (disk-cached; on a
    cold cache one streamed pass of a few seconds and about 20 MB). Each call
    builds a KD-tree over the coastal cells in the latitude bands its water
    points can reach: O(n log n + m log m) for m such cells, about 0.2 s and
    100 MB for the global lattice. Deterministic; the same result as one
    tree over the whole coast, since no cell outside the bands is within
    ``radius_km`` of a water point.
    """
    radius_km = schema.check("ground.snap_radius_km", radius_km)
    lat = np.atleast_1d(np.asarray(lat_deg, dtype=np.float64)).copy()
    lon = np.atleast_1d(np.asarray(lon_deg, dtype=np.float64)).copy()
    if lat.shape != lon.shape or lat.ndim != 1:
        raise ValueError(f"lat_deg and lon_deg must be 1-D of equal length, got {lat.shape} and {lon.shape}")
    if np.any(~np.isfinite(lat)) or np.any(np.abs(lat) > 90.0):
        raise ValueError("lat_deg must lie in [-90, 90]")
    if np.any(~np.isfinite(lon)) or np.any(np.abs(lon) > 180.0):
        raise ValueError("lon_deg must lie in [-180, 180]")
    lon = _wrap_lon_deg(lon)
    snapped = np.zeros(lat.shape, dtype=bool)
    keep = np.ones(lat.shape, dtype=bool)
    if lat.size == 0:
        return lat, lon, snapped, keep

    radius_rad = min(radius_km / _R_EARTH_KM, math.pi)
    # Chord bound with slack; the exact great-circle test below decides.
    chord = 2.0 * math.sin(radius_rad / 2.0) * (1.0 + 1e-9) + 1e-12
    reach_rad = 2.0 * math.asin(min(1.0, chord / 2.0))
    mask = landmask.compact_mask()
    water = np.flatnonzero(mask.ocean_at(*landmask.cell_index(lat, lon)))
    if water.size == 0:
        return lat, lon, snapped, keep

    # Only coastal cells within reach of a water point can be its nearest.
    tree, coast_lat, coast_lon = _coast_index(*mask.coast_cells(_band_rows(lat[water], reach_rad)))
    _, nearest = tree.query(unit_vectors(lat[water], lon[water]), k=1, distance_upper_bound=chord)
    found = nearest < coast_lat.size
    nearest = np.where(found, nearest, 0)
    new_lat, new_lon = coast_lat[nearest], coast_lon[nearest]
    dist_m = great_circle_distance_m(lat[water], lon[water], new_lat, new_lon)
    found &= dist_m <= radius_km * 1000.0
    moved = water[found]
    lat[moved] = new_lat[found]
    lon[moved] = new_lon[found]
    snapped[moved] = True
    keep[water[~found]] = False
    return lat, lon, snapped, keep


@dataclass
class StationSet:
    """Ground stations on the spherical Earth (MODEL.md section 3).

    Attributes
    ----------
    lat_deg, lon_deg : numpy.ndarray of float64, shape (N,)
        Geocentric latitude and longitude in [-180, 180), degrees.
    row : numpy.ndarray of int32, shape (N,)
        Signed lattice row j of the station's lattice point (lat_j = j * row_spacing).
    snapped : numpy.ndarray of bool, shape (N,)
        True where the lattice point was on water and was moved onto land.
    ecef_m : numpy.ndarray of float64, shape (N, 3)
        ECEF positions on the sphere of radius R, m.
    unit : numpy.ndarray of float64, shape (N, 3)
        Unit position vectors (local up).

    The station id is the array index.
    """

    lat_deg: np.ndarray
    lon_deg: np.ndarray
    row: np.ndarray
    snapped: np.ndarray
    ecef_m: np.ndarray
    unit: np.ndarray

    @property
    def n(self):
        """Number of stations."""
        return int(self.lat_deg.shape[0])

    @classmethod
    def from_lat_lon(cls, lat_deg, lon_deg, row=None, snapped=None):
        """Stations at given coordinates, with positions on the sphere.

        Parameters
        ----------
        lat_deg, lon_deg : array_like, shape (N,)
            Geocentric coordinates, degrees (longitudes are wrapped to [-180, 180)).
        row : array_like of int, optional
            Lattice row per station; zeros when omitted.
        snapped : array_like of bool, optional
            Snap flag per station; all False when omitted.

        Returns
        -------
        StationSet
        """
        lat = np.ascontiguousarray(lat_deg, dtype=np.float64).reshape(-1)
        lon = _wrap_lon_deg(np.asarray(lon_deg, dtype=np.float64).reshape(-1))
        row = np.zeros(lat.shape, np.int32) if row is None else np.asarray(row, dtype=np.int32).reshape(-1)
        snapped = (np.zeros(lat.shape, bool) if snapped is None
                   else np.asarray(snapped, dtype=bool).reshape(-1))
        ecef = geodetic_to_ecef(lat, lon).reshape(-1, 3)
        return cls(lat_deg=lat, lon_deg=lon, row=row, snapped=snapped,
                   ecef_m=ecef, unit=ecef / R_EARTH_M)

    def to_records(self):
        """Columns for a station table (``satqnet grid``).

        Returns
        -------
        dict of numpy.ndarray
            ``id`` (int32), ``lat_deg``, ``lon_deg`` (deg), ``row`` (int32),
            ``snapped`` (bool), ``x_m``, ``y_m``, ``z_m`` (ECEF, m).
        """
        return {
            "id": np.arange(self.n, dtype=np.int32),
            "lat_deg": self.lat_deg.copy(),
            "lon_deg": self.lon_deg.copy(),
            "row": self.row.copy(),
            "snapped": self.snapped.copy(),
            "x_m": self.ecef_m[:, 0].copy(),
            "y_m": self.ecef_m[:, 1].copy(),
            "z_m": self.ecef_m[:, 2].copy(),
        }


def _validate_regions(regions):
    boxes = schema.check_regions(regions)
    return None if boxes is None else tuple(tuple(b) for b in boxes)


def _in_regions(lat_deg, lon_deg, boxes):
    """Points inside any box (bounds inclusive)."""
    inside = np.zeros(lat_deg.shape, dtype=bool)
    for la0, la1, lo0, lo1 in boxes:
        inside |= (lat_deg >= la0) & (lat_deg <= la1) & (lon_deg >= lo0) & (lon_deg <= lo1)
    return inside


# Bump when the lattice or snapping algorithm changes: it keys the disk cache.
_ALGORITHM_VERSION = 1


def _cache_dir():
    """Disk cache of snapped station sets (:func:`landmask.cache_dir`; ``SATQNET_CACHE_DIR=off`` disables).

    A snapped set is a pure function of the parameters, so each process
    that builds the same lattice (sweep workers, the four twin nodes) reads
    it back from here instead of indexing the coast again.
    """
    return landmask.cache_dir()


def _cache_key(*params):
    text = repr((_ALGORITHM_VERSION, landmask.mask_version()) + params)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


@functools.lru_cache(maxsize=32)
def _station_arrays(alpha, d_eq_km, row_spacing_deg, min_spacing_km, land, snap_radius_km, boxes):
    cache = _cache_dir() if land == "snap" else None
    path = None
    if cache is not None:
        key = _cache_key(alpha, d_eq_km, row_spacing_deg, min_spacing_km, land, snap_radius_km, boxes)
        path = cache / f"stations-{key}.npz"
        if path.is_file():
            try:
                with np.load(path) as z:
                    arrays = (z["lat"], z["lon"], z["row"], z["snapped"])
                for a in arrays:
                    a.setflags(write=False)
                return arrays
            except (OSError, KeyError, ValueError):
                pass  # unreadable cache entry: recompute and overwrite
    arrays = _compute_station_arrays(alpha, d_eq_km, row_spacing_deg, min_spacing_km, land, snap_radius_km, boxes)
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
            np.savez(tmp, lat=arrays[0], lon=arrays[1], row=arrays[2], snapped=arrays[3])
            os.replace(tmp, path)
        except OSError:
            pass  # a read-only home is no reason to fail a run
    return arrays


def _compute_station_arrays(alpha, d_eq_km, row_spacing_deg, min_spacing_km, land, snap_radius_km, boxes):
    lat, lon, row = lattice_points(alpha, d_eq_km, row_spacing_deg, min_spacing_km)
    if boxes is not None:
        sel = _in_regions(lat, lon, boxes)
        lat, lon, row = lat[sel], lon[sel], row[sel]
    if land == "snap":
        lat, lon, snapped, keep = snap_to_land(lat, lon, snap_radius_km)
        lat, lon, row, snapped = lat[keep], lon[keep], row[keep], snapped[keep]
    else:
        snapped = np.zeros(lat.shape, dtype=bool)
    arrays = (lat, lon, row, snapped)
    for a in arrays:
        a.setflags(write=False)
    return arrays


def build_stations(alpha, d_eq_km=400.0, row_spacing_deg=3.6, min_spacing_km=50.0,
                   land="snap", snap_radius_km=100.0, regions=None):
    """Build the ground-station set: lattice, region filter, land handling (MODEL.md section 3).

    Parameters
    ----------
    alpha, d_eq_km, row_spacing_deg, min_spacing_km
        Lattice parameters, see :func:`lattice_points`.
    land : {"snap", "none"}
        ``"snap"``: keep land points, move water points to the nearest land
        within ``snap_radius_km`` or drop them (:func:`snap_to_land`);
        ``"none"``: keep every lattice point.
    snap_radius_km : float
        Largest snapping move, km (>= 0).
    regions : list of [lat_min, lat_max, lon_min, lon_max] or None
        Degree boxes (bounds inclusive); a lattice point is kept if it lies in
        any box. The filter applies to lattice points, before snapping.

    Returns
    -------
    StationSet
        Kept stations renumbered 0..N-1 in lattice order (south to north,
        then m). Fresh arrays on every call.

    Raises
    ------
    ConfigError
        For an invalid parameter (keys ``ground.*``) or when no station is left.

    Notes
    -----
    Results are memoised in-process per parameter set (the model is a pure
    function of them), so repeated builds cost only the copies; the first
    global snapped build costs a few seconds (mask load plus search).
    """
    alpha, d_eq_km, row_spacing_deg, min_spacing_km = _validate_lattice_args(
        alpha, d_eq_km, row_spacing_deg, min_spacing_km)
    land = schema.check("ground.land", land)
    snap_radius_km = schema.check("ground.snap_radius_km", snap_radius_km)
    boxes = _validate_regions(regions)
    lat, lon, row, snapped = _station_arrays(
        alpha, d_eq_km, row_spacing_deg, min_spacing_km, land,
        snap_radius_km if land == "snap" else 0.0, boxes)
    if lat.size == 0:
        key = "ground.regions" if boxes is not None else "ground.land"
        raise ConfigError(key, regions if boxes is not None else land,
                          "settings that keep at least one ground station")
    return StationSet.from_lat_lon(lat.copy(), lon.copy(), row=row.copy(), snapped=snapped.copy())
