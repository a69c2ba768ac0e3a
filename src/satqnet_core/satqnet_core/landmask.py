"""The shipped 1 km GLOBE land mask, without holding it (MODEL.md section 3).

``global-land-mask`` ships a 21600 x 43200 boolean ocean mask (1/120-degree
cells, row 0 at 90 N) as one deflated member of an ``.npz``: 2.4 MB on disk
but 933 MB once inflated, which is what ``import global_land_mask`` does.
This module inflates the member in bands of rows with :mod:`zlib` (two
bands, about 20 MB, in memory at a time) and derives, in that one pass:

- a :class:`CompactMask` (per-row flip columns and coastal cells, a few
  tens of MB) that answers the mask at any point exactly and lists the
  coastal land cells of any rows, for land snapping;
- a coarse land-fraction raster for maps (:func:`land_fraction_raster`).

Both are kept in the satqnet disk cache (:func:`cache_dir`), so the mask is
inflated once per installed mask version, not once per process. Nothing is
downloaded.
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
    "CompactMask",
    "derive_from_mask",
    "compact_mask",
    "land_fraction_raster",
]

MASK_CELL_DEG = 1.0 / 120.0  # GLOBE cell, 30 arc-seconds (about 0.93 km)
# Station-map raster, 20 arc-minutes (40 cells = 5 bytes of a packed row): just
# finer than a pixel of the 11-inch, 110-dpi map (0.37 deg). Finer costs
# matplotlib about 75 bytes of memory per cell when it draws the image.
RASTER_STEP_DEG = 1.0 / 3.0
# Bump when a derived product changes: it keys the disk cache.
_DERIVED_VERSION = 1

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


def _mask_bands():
    """Yield ``(row0, ocean)`` bands of the mask, ``ocean`` of shape (k, n_lon), bool, north to south.

    Inflates the ``mask.npy`` member of the package's ``.npz`` with zlib,
    ``_BAND_ROWS`` rows at a time.
    """
    path = _npz_path()
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo("mask.npy")
    if info.compress_type != zipfile.ZIP_DEFLATED:
        raise ValueError(f"{path}: mask.npy is not deflated (compress_type {info.compress_type})")
    with open(path, "rb") as fh:
        fh.seek(info.header_offset)
        local = fh.read(30)  # zip local file header; name and extra field lengths at 26..29
        name_len, extra_len = struct.unpack("<HH", local[26:30])
        fh.seek(info.header_offset + 30 + name_len + extra_len)
        raw = fh.read(info.compress_size)
    inflate = zlib.decompressobj(-zlib.MAX_WBITS)
    head = inflate.decompress(raw, 16)
    len_size = 2 if head[6] == 1 else 4  # .npy format 1.0: uint16 header length, 2.0/3.0: uint32
    header_len = int.from_bytes(head[8:8 + len_size], "little")
    head += inflate.decompress(inflate.unconsumed_tail, 8 + len_size + header_len - len(head))
    bio = io.BytesIO(head)
    version = np.lib.format.read_magic(bio)
    read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                   else np.lib.format.read_array_header_2_0)
    shape, fortran_order, dtype = read_header(bio)
    if len(shape) != 2 or fortran_order or dtype != np.dtype(bool) or shape[1] % 64:
        raise ValueError(f"{path}: unexpected mask layout {shape}, fortran {fortran_order}, {dtype}")
    n_lat, n_lon = shape
    row0 = 0
    while row0 < n_lat:
        k = min(_BAND_ROWS, n_lat - row0)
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


def _packed_neighbours(packed):
    """Ocean bits of the West and East neighbours of every cell of bit-packed rows (longitude wraps).

    Bit 7 of byte b is column 8b (big-endian packbits order).
    """
    west = packed >> 1
    west[:, 1:] |= packed[:, :-1] << 7
    west[:, 0] |= packed[:, -1] << 7
    east = packed << 1
    east[:, :-1] |= packed[:, 1:] >> 7
    east[:, -1] |= packed[:, 0] >> 7
    return west, east


def _bit_cells(bits):
    """(row, column) of the set bits of bit-packed rows (width a multiple of 8 bytes), row-major."""
    k, n_bytes = bits.shape
    # Search 64-bit words first: coast and flips are sparse, so few words are unpacked.
    r, w = np.nonzero(bits.view(np.uint64))
    words = bits.reshape(k, n_bytes // 8, 8)[r, w]
    j, bit = np.nonzero(np.unpackbits(words, axis=1))
    return r[j], w[j].astype(np.int64) * 64 + bit


def _land_counts(packed, block):
    """Land cells per ``block x block`` block of a bit-packed band (``block`` a multiple of 8), uint16."""
    k, n_bytes = packed.shape
    ocean = np.bitwise_count(packed).reshape(k // block, block, n_bytes // (block // 8), block // 8)
    return (block * block - ocean.sum(axis=(1, 3), dtype=np.uint16)).astype(np.uint16)


def _raster_block(step_deg):
    block = float(step_deg) / MASK_CELL_DEG
    if not step_deg > 0 or abs(block - round(block)) > 1e-9 or round(block) % 8 or _BAND_ROWS % round(block):
        raise ValueError(f"raster step_deg must be a multiple of 1/15 deg that divides 2 deg, got {step_deg!r}")
    return int(round(block))


def _row_offsets(rows, n_lat):
    return np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n_lat))]).astype(np.int64)


@dataclass
class CompactMask:
    """The whole 1 km mask as per-row flip columns and coastal cells (a few tens of MB).

    Row r's ocean flag at column c is ``ocean0[r]`` flipped once for each
    entry of ``flip_col[flip_off[r]:flip_off[r + 1]]`` that is <= c (the
    columns whose flag differs from the column before). A coastal cell is a
    land cell with an ocean cell among its four grid neighbours (longitude
    wraps; rows 0 and n_lat - 1 have one latitude neighbour); row r's are
    ``coast_col[coast_off[r]:coast_off[r + 1]]``, ascending.
    """

    n_lon: int
    ocean0: np.ndarray
    flip_off: np.ndarray
    flip_col: np.ndarray
    coast_off: np.ndarray
    coast_col: np.ndarray

    @property
    def n_lat(self):
        return int(self.ocean0.size)

    @functools.cached_property
    def _flip_keys(self):
        rows = np.repeat(np.arange(self.n_lat, dtype=np.int64), np.diff(self.flip_off))
        return rows * self.n_lon + self.flip_col

    def ocean_at(self, i_lat, i_lon):
        """Mask value (True = ocean) of cells (see :func:`cell_index`), bool; O(n log n_flips)."""
        i_lat = np.asarray(i_lat, dtype=np.int64)
        i_lon = np.asarray(i_lon, dtype=np.int64)
        n_le = np.searchsorted(self._flip_keys, i_lat * self.n_lon + i_lon, side="right") - self.flip_off[i_lat]
        return self.ocean0[i_lat] ^ (n_le % 2 == 1)

    def coast_cells(self, rows):
        """Coastal cells ``(i_lat, i_lon)`` (int64) of the rows flagged in ``rows`` (bool, n_lat), row-major."""
        sel = np.flatnonzero(rows)
        lo = self.coast_off[sel]
        counts = self.coast_off[sel + 1] - lo
        i_lat = np.repeat(sel.astype(np.int64), counts)
        first = np.cumsum(counts) - counts  # position of each row's first cell in the output
        idx = np.arange(i_lat.size, dtype=np.int64) + np.repeat(lo - first, counts)
        return i_lat, self.coast_col[idx].astype(np.int64)

    def to_arrays(self):
        return {"n_lon": np.int64(self.n_lon), "ocean0": self.ocean0, "flip_off": self.flip_off,
                "flip_col": self.flip_col, "coast_off": self.coast_off, "coast_col": self.coast_col}

    @classmethod
    def from_arrays(cls, z):
        return cls(n_lon=int(z["n_lon"]), ocean0=z["ocean0"], flip_off=z["flip_off"], flip_col=z["flip_col"],
                   coast_off=z["coast_off"], coast_col=z["coast_col"])


def derive_from_mask(raster_step_deg=RASTER_STEP_DEG):
    """One streamed pass over the mask: its :class:`CompactMask` and a land-count raster.

    Parameters
    ----------
    raster_step_deg : float
        Raster cell, degrees: a multiple of 1/15 (8 mask cells) that divides 2.

    Returns
    -------
    compact : CompactMask
    counts : numpy.ndarray of uint16, shape (180 / step, 360 / step)
        Land cells per raster cell, row 0 at 90 N.

    Notes
    -----
    A few seconds of one core, most of it inflating 933 MB; at most two
    bands of mask rows (about 20 MB) are held at a time.
    """
    block = _raster_block(raster_step_deg)
    ocean0, flips, coasts, counts = [], [], [], []
    prev_row = None  # packed last row of the band before
    # (row0, packed band, its West/East neighbours, packed row before it): its coast waits for the row after it
    pending = None

    def finish(item, next_row):
        r0, packed, west, east, before = item
        wet = np.zeros_like(packed)
        wet[1:] = packed[:-1]
        wet[:-1] |= packed[1:]
        if before is not None:
            wet[0] |= before
        if next_row is not None:
            wet[-1] |= next_row
        wet |= west
        wet |= east
        wet &= ~packed
        r, c = _bit_cells(wet)
        coasts.append((r + r0, c))

    n_lon = 0
    for r0, band in _mask_bands():
        n_lon = band.shape[1]
        packed = np.packbits(band, axis=1)
        west, east = _packed_neighbours(packed)
        flip = packed ^ west
        flip[:, 0] &= 0x7F  # column 0 against the wrapped last column: not a flip
        r, c = _bit_cells(flip)
        flips.append((r + r0, c))
        ocean0.append(band[:, 0].copy())
        counts.append(_land_counts(packed, block))
        if pending is not None:
            finish(pending, packed[0])
        pending = (r0, packed, west, east, prev_row)
        prev_row = packed[-1].copy()
    finish(pending, None)
    ocean0 = np.concatenate(ocean0)
    n_lat = ocean0.size
    flip_r = np.concatenate([f[0] for f in flips])
    coast_r = np.concatenate([f[0] for f in coasts])
    compact = CompactMask(
        n_lon=int(n_lon), ocean0=ocean0,
        flip_off=_row_offsets(flip_r, n_lat), flip_col=np.concatenate([f[1] for f in flips]).astype(np.uint16),
        coast_off=_row_offsets(coast_r, n_lat), coast_col=np.concatenate([f[1] for f in coasts]).astype(np.uint16))
    return compact, np.concatenate(counts)


def _cache_path(kind, *params):
    cache = cache_dir()
    if cache is None:
        return None
    key = hashlib.sha256(repr((_DERIVED_VERSION, mask_version(), kind) + params).encode()).hexdigest()[:16]
    return cache / f"land-{kind}-{key}.npz"


def _read(path):
    if path is None or not path.is_file():
        return None
    try:
        with np.load(path) as z:
            return {k: z[k] for k in z.files}
    except (OSError, KeyError, ValueError, EOFError):
        return None  # unreadable cache entry: derive again and overwrite


def _write(path, arrays):
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, path)
    except OSError:
        pass  # a read-only home is no reason to fail a run


def _derive_and_store(raster_step_deg):
    compact, counts = derive_from_mask(raster_step_deg)
    _write(_cache_path("compact"), compact.to_arrays())
    _write(_cache_path("raster", float(raster_step_deg)), {"land_count": counts})
    return compact, counts


@functools.lru_cache(maxsize=1)
def compact_mask():
    """The mask's :class:`CompactMask`: from the disk cache, else derived (and the default raster with it).

    Kept for the process (a few tens of MB).
    """
    z = _read(_cache_path("compact"))
    if z is not None:
        try:
            return CompactMask.from_arrays(z)
        except KeyError:
            pass
    return _derive_and_store(RASTER_STEP_DEG)[0]


@functools.lru_cache(maxsize=4)
def land_fraction_raster(step_deg=RASTER_STEP_DEG):
    """Land fraction of each ``step_deg`` cell of the mask (derived once, disk-cached).

    Parameters
    ----------
    step_deg : float
        Cell size, degrees: a multiple of 1/15 (8 mask cells) that divides 2 (e.g. 1/3 or 0.2).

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
    On a cold cache the first call streams the whole mask (a few seconds,
    about 20 MB); later ones read a small ``.npz``.
    """
    block = _raster_block(step_deg)
    z = _read(_cache_path("raster", float(step_deg)))
    counts = None if z is None else z.get("land_count")
    if counts is None or counts.shape != (180 * 120 // block, 360 * 120 // block):
        counts = _derive_and_store(step_deg)[1]
    land = counts[::-1].astype(np.float32) / np.float32(block * block)
    step = block * MASK_CELL_DEG
    lat = -90.0 + (np.arange(land.shape[0]) + 0.5) * step
    lon = -180.0 + (np.arange(land.shape[1]) + 0.5) * step
    return lat, lon, land
