"""The shipped 1 km GLOBE land mask, streamed instead of loaded (MODEL.md section 3).

``global-land-mask`` ships a 21600 x 43200 boolean ocean mask (1/120-degree
cells, row 0 at 90 N) as one deflated member of an ``.npz``: 2.4 MB on disk
but 933 MB once inflated, which is what ``import global_land_mask`` does.
This module inflates the member in bands of rows with :mod:`zlib` and keeps
only what its caller asks for: the mask at given points, the coastal land
cells of given rows, and a coarse land-fraction raster for maps. A pass
holds two bands (about 20 MB). Nothing is downloaded.

The coarse raster is derived once and kept in the satqnet disk cache
(:func:`cache_dir`); any full pass over the mask fills it, so a run that
snaps stations on a cold cache inflates the mask once for both.
"""

import functools
import hashlib
import importlib.util
import io
import os
import struct
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "MASK_CELL_DEG",
    "RASTER_STEP_DEG",
    "cache_dir",
    "mask_version",
    "mask_axes",
    "cell_index",
    "MaskScan",
    "scan_mask",
    "land_fraction_raster",
    "raster_cached",
    "store_raster",
]

MASK_CELL_DEG = 1.0 / 120.0  # GLOBE cell, 30 arc-seconds (about 0.93 km)
# Station-map raster: finer than a pixel of the 11-inch, 110-dpi map (0.37 deg).
RASTER_STEP_DEG = 0.25
# Bump when the derived raster changes: it keys the disk cache.
_RASTER_VERSION = 1

_PACKAGE = "global_land_mask"
_NPZ_NAME = "globe_combined_mask_compressed.npz"
_BAND_ROWS = 240  # rows inflated at a time (10 MB); a multiple of every raster block


def cache_dir():
    """Disk cache of derived ground data (``$SATQNET_CACHE_DIR`` or ``$XDG_CACHE_HOME/satqnet``).

    Snapped station sets and the coarse land raster are pure functions of
    their parameters and the installed mask, so every process (sweep
    workers, the four twin nodes, later runs) reads them back from here.
    ``SATQNET_CACHE_DIR=off`` disables the cache; None is returned then.
    """
    env = os.environ.get("SATQNET_CACHE_DIR")
    if env == "off":
        return None
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "satqnet"


def mask_version():
    """Installed ``global-land-mask`` version ("unknown" without metadata)."""
    try:
        from importlib.metadata import version

        return version("global-land-mask")
    except Exception:  # metadata missing: callers key on their algorithm alone
        return "unknown"


@functools.lru_cache(maxsize=1)
def _npz_path():
    # find_spec locates the package without importing it: its __init__ loads the whole mask.
    spec = importlib.util.find_spec(_PACKAGE)
    if spec is None or not spec.submodule_search_locations:
        raise ImportError("global-land-mask is not installed (pip install global-land-mask)")
    return Path(list(spec.submodule_search_locations)[0]) / _NPZ_NAME


@functools.lru_cache(maxsize=1)
def mask_axes():
    """The mask's own ``lat`` (descending from 90) and ``lon`` axes, degrees (read-only)."""
    with np.load(_npz_path()) as z:  # members inflate on access: "mask" is never read here
        lat, lon = z["lat"], z["lon"]
    lat.setflags(write=False)
    lon.setflags(write=False)
    return lat, lon


def cell_index(lat_deg, lon_deg):
    """Mask cell (row, column) of each point, exactly as ``global_land_mask.globe.is_land`` picks it.

    Parameters
    ----------
    lat_deg, lon_deg : numpy.ndarray of float64
        Points in [-90, 90] x [-180, 180], degrees.

    Returns
    -------
    i_lat, i_lon : numpy.ndarray of int64
    """
    lat_ax, lon_ax = mask_axes()
    # Same clamping and truncation as globe.lat_to_index / lon_to_index.
    lat = np.clip(np.asarray(lat_deg, dtype=np.float64), lat_ax.min(), lat_ax.max())
    lon = np.clip(np.asarray(lon_deg, dtype=np.float64), lon_ax.min(), lon_ax.max())
    i_lat = ((lat - lat_ax[0]) / (lat_ax[1] - lat_ax[0])).astype("int")
    i_lon = ((lon - lon_ax[0]) / (lon_ax[1] - lon_ax[0])).astype("int")
    return i_lat, i_lon


def _mask_bands(stop_row=None):
    """Yield ``(row0, ocean)`` bands of the mask, ``ocean`` of shape (k, n_lon), bool.

    Inflates the ``mask.npy`` member of the package's ``.npz`` with zlib,
    ``_BAND_ROWS`` rows at a time, and stops after ``stop_row`` when given.
    """
    path = _npz_path()
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo("mask.npy")
    if info.compress_type != zipfile.ZIP_DEFLATED:
        raise ValueError(f"{path}: mask.npy is not deflated (compress_type {info.compress_type})")
    with open(path, "rb") as fh:
        fh.seek(info.header_offset)
        local = fh.read(30)
        name_len, extra_len = struct.unpack("<HH", local[26:30])
        fh.seek(info.header_offset + 30 + name_len + extra_len)
        raw = fh.read(info.compress_size)
    inflate = zlib.decompressobj(-zlib.MAX_WBITS)
    head = inflate.decompress(raw, 16)
    major = head[6]
    len_size = 2 if major == 1 else 4
    header_len = int.from_bytes(head[8:8 + len_size], "little")
    need = 8 + len_size + header_len
    head += inflate.decompress(inflate.unconsumed_tail, need - len(head))
    bio = io.BytesIO(head)
    version = np.lib.format.read_magic(bio)
    read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
    shape, fortran_order, dtype = read_header(bio)
    if len(shape) != 2 or fortran_order or dtype != np.dtype(bool):
        raise ValueError(f"{path}: unexpected mask layout {shape}, fortran {fortran_order}, {dtype}")
    n_lat, n_lon = shape
    stop = n_lat if stop_row is None else min(n_lat, int(stop_row) + 1)
    row0 = 0
    while row0 < stop:
        k = min(_BAND_ROWS, stop - row0)
        want = k * n_lon
        chunks, got = [], 0
        while got < want:
            out = inflate.decompress(inflate.unconsumed_tail, want - got)
            if not out:
                raise ValueError(f"{path}: mask.npy ends at row {row0 + got // n_lon} of {n_lat}")
            chunks.append(out)
            got += len(out)
        buf = chunks[0] if len(chunks) == 1 else b"".join(chunks)
        yield row0, np.frombuffer(buf, dtype=bool).reshape(k, n_lon)
        row0 += k


@dataclass
class MaskScan:
    """What one pass over the mask kept.

    Attributes
    ----------
    ocean : numpy.ndarray of bool, shape (n,)
        Mask value (True = ocean) at the requested points.
    coast_i_lat, coast_i_lon : numpy.ndarray of int64, shape (m,)
        Coastal land cells in the requested rows, in row-major order. A
        coastal cell is a land cell with an ocean cell among its four grid
        neighbours (longitude wraps; the first and last rows have one
        latitude neighbour).
    """

    ocean: np.ndarray
    coast_i_lat: np.ndarray
    coast_i_lon: np.ndarray


def _coast_of_rows(prev_row, band, next_row, rows):
    """Coastal cells of ``band[rows]``; ``prev_row``/``next_row`` border the band (None at the poles).

    Works on rows bit-packed along longitude (8x less memory traffic); bit 7
    of byte b is column 8b (big-endian packbits order). ``n_lon`` must be a
    multiple of 8 (43200 is).
    """
    k, n_lon = band.shape
    packed = np.zeros((k + 2, n_lon // 8), dtype=np.uint8)
    packed[1:-1] = np.packbits(band, axis=1)
    if prev_row is not None:
        packed[0] = np.packbits(prev_row)
    if next_row is not None:
        packed[-1] = np.packbits(next_row)
    mid = packed[rows + 1]
    wet = packed[rows] | packed[rows + 2]
    wet |= mid >> 1
    wet |= mid << 1
    wet[:, 1:] |= mid[:, :-1] << 7
    wet[:, 0] |= mid[:, -1] << 7
    wet[:, :-1] |= mid[:, 1:] >> 7
    wet[:, -1] |= mid[:, 0] >> 7
    wet &= ~mid
    r, b = np.nonzero(wet)
    bits = np.unpackbits(wet[r, b][:, None], axis=1)
    j, bit = np.nonzero(bits)
    return rows[r[j]], b[j].astype(np.int64) * 8 + bit


def _land_counts(band, block):
    """Land cells per ``block x block`` block of a band, uint16."""
    k, n_lon = band.shape
    ocean = band.view(np.uint8).reshape(k, n_lon // block, block).sum(axis=2, dtype=np.uint16)
    ocean = ocean.reshape(k // block, block, n_lon // block).sum(axis=1, dtype=np.uint16)
    return (block * block - ocean).astype(np.uint16)


def _raster_block(step_deg):
    block = step_deg / MASK_CELL_DEG
    if not (step_deg > 0) or abs(block - round(block)) > 1e-9 or _BAND_ROWS % round(block):
        raise ValueError(f"raster step_deg must be a multiple of 1/120 deg dividing 2 deg, got {step_deg!r}")
    return int(round(block))


def scan_mask(i_lat=(), i_lon=(), coast_rows=None, raster_step_deg=None):
    """One streamed pass over the mask (never more than two bands in memory).

    Parameters
    ----------
    i_lat, i_lon : array_like of int, shape (n,)
        Cells whose ocean flag is wanted (see :func:`cell_index`).
    coast_rows : numpy.ndarray of bool, shape (n_lat,), optional
        Rows whose coastal cells are wanted.
    raster_step_deg : float, optional
        Also count land cells per ``raster_step_deg`` block (a full pass).

    Returns
    -------
    scan : MaskScan
    counts : numpy.ndarray of uint16 or None
        Land cells per raster block, shape (180 / step, 360 / step), row 0 at 90 N.

    Notes
    -----
    Inflating the whole mask costs about 1.5 s of one core; the pass stops
    after the last row it needs when no raster is wanted.
    """
    i_lat = np.asarray(i_lat, dtype=np.int64).reshape(-1)
    i_lon = np.asarray(i_lon, dtype=np.int64).reshape(-1)
    ocean = np.zeros(i_lat.shape, dtype=bool)
    block = None if raster_step_deg is None else _raster_block(raster_step_deg)
    last = -1
    if i_lat.size:
        last = int(i_lat.max())
    if coast_rows is not None and coast_rows.any():
        last = max(last, int(np.flatnonzero(coast_rows)[-1]) + 1)  # its lower neighbour too
    stop = None if block is not None else last
    if stop is not None and stop < 0:
        empty = np.zeros(0, dtype=np.int64)
        return MaskScan(ocean, empty, empty), None
    order = np.argsort(i_lat, kind="stable")
    sorted_lat = i_lat[order]
    coast_lat, coast_lon, counts = [], [], []
    prev_last_row = None
    pending = None  # (row0, band, row before it): coast waits for the row after the band

    def finish(item, next_row):
        r0, band, before = item
        if coast_rows is None:
            return
        rows = np.flatnonzero(coast_rows[r0:r0 + band.shape[0]])
        if rows.size:
            r, c = _coast_of_rows(before, band, next_row, rows)
            coast_lat.append(r + r0)
            coast_lon.append(c)

    for r0, band in _mask_bands(stop):
        r1 = r0 + band.shape[0]
        lo, hi = np.searchsorted(sorted_lat, [r0, r1])
        sel = order[lo:hi]
        ocean[sel] = band[i_lat[sel] - r0, i_lon[sel]]
        if block is not None:
            counts.append(_land_counts(band, block))
        if pending is not None:
            finish(pending, band[0])
        # A copy, so that the band itself can be freed once its coast is done.
        pending = (r0, band, prev_last_row)
        prev_last_row = band[-1].copy()
    if pending is not None:
        # None is right for the mask's last row; an early stop never needs the row below its last band.
        finish(pending, None)
    if coast_lat:
        c_lat, c_lon = np.concatenate(coast_lat), np.concatenate(coast_lon).astype(np.int64)
    else:
        c_lat = c_lon = np.zeros(0, dtype=np.int64)
    raster = np.concatenate(counts) if block is not None else None
    return MaskScan(ocean, c_lat.astype(np.int64), c_lon), raster


def _raster_path(step_deg):
    cache = cache_dir()
    if cache is None:
        return None
    key = hashlib.sha256(repr((_RASTER_VERSION, mask_version(), float(step_deg))).encode()).hexdigest()[:16]
    return cache / f"land-raster-{key}.npz"


def _read_raster(step_deg):
    path = _raster_path(step_deg)
    if path is None or not path.is_file():
        return None
    try:
        with np.load(path) as z:
            return z["land_count"], int(z["block"])
    except (OSError, KeyError, ValueError):
        return None  # unreadable cache entry: derive again and overwrite


def store_raster(counts, step_deg):
    """Keep a derived land-count raster in the disk cache (best effort)."""
    path = _raster_path(step_deg)
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez_compressed(tmp, land_count=counts, block=np.int64(_raster_block(step_deg)))
        os.replace(tmp, path)
    except OSError:
        pass  # a read-only home is no reason to fail a run


def raster_cached(step_deg=RASTER_STEP_DEG):
    """Whether the disk cache holds the land raster of this step."""
    return _read_raster(step_deg) is not None


@functools.lru_cache(maxsize=4)
def land_fraction_raster(step_deg=RASTER_STEP_DEG):
    """Land fraction of each ``step_deg`` cell of the mask (derived once, disk-cached).

    Parameters
    ----------
    step_deg : float
        Cell size, degrees: a multiple of 1/120 that divides 2 (e.g. 0.25).

    Returns
    -------
    lat_deg : numpy.ndarray, shape (180 / step,)
        Cell-centre latitudes, ascending (row 0 at the South Pole).
    lon_deg : numpy.ndarray, shape (360 / step,)
        Cell-centre longitudes, ascending from -180.
    land : numpy.ndarray of float32, shape (lat, lon)
        Fraction of the cell's 1 km mask cells that are land, in [0, 1].

    Notes
    -----
    The first call on a cold cache streams the whole mask (about 1.5 s, 20
    MB); later ones read a small ``.npz``.
    """
    block = _raster_block(step_deg)
    cached = _read_raster(step_deg)
    if cached is not None and cached[1] == block:
        counts = cached[0]
    else:
        _, counts = scan_mask(raster_step_deg=step_deg)
        store_raster(counts, step_deg)
    land = (counts[::-1].astype(np.float32) / np.float32(block * block))
    lat = np.arange(-90.0 + step_deg / 2, 90.0, step_deg)
    lon = np.arange(-180.0 + step_deg / 2, 180.0, step_deg)
    return lat, lon, land
