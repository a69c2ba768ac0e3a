"""Preflight budget: memory and time a config will need, estimated before anything is allocated.

:func:`estimate` reads only the resolved config (and the ground-station
disk cache's file names): the lattice size comes from its geometry
(MODEL.md section 3) without building it, the satellites, epochs, windows,
thresholds, phase bins and terminals from their keys. :func:`preflight`
turns the estimate into a decision: a meaningless value (more terminals
than stations, more phase bins than epochs, a lattice beyond the kernels'
station limit) is a :class:`~satqnet_core.errors.ConfigError`; a run whose
estimated peak memory passes the limit (default: half of this machine's
RAM) is a :class:`BudgetError` unless the user said ``--yes``; a run
estimated to take more than a minute is announced with its estimate.

The memory model is a sum of terms, one per allocation of the pipeline that
grows with the config (bytes; N = stations, L = lattice points, S =
satellites, K = epochs, T = terminals):

=================  ==========================================================
term               model
=================  ==========================================================
``base``           interpreter, numpy, numba, the compiled kernels, pyarrow:
                   360 MB (small runs peak at 211-324 MB measured, the most
                   on a first run that compiles the kernels)
``ground``         ``land: none``: 160 B x L (lattice build, measured 134-153);
                   ``snap``: the land mask's streamed pass (150 MB, once per
                   machine; satqnet_core.landmask), unless the snapped set is
                   in the disk cache, + 200 B x L
``stations``       station tables 250 B x N + the kernels' search grid
                   16 B x g^3, g = ceil(2 / max(cap chord, 1e-3))
``constellation``  orbital elements, positions and their checks: 3.5 kB x S
``candidates``     per-satellite candidate lists 4 B x S x capacity (the
                   densest row's stations in one cap + skin, x2 for the
                   doubling growth) and service sets 60 B x S x min(T, N)
``edges``          edge buffers 100 B x min(S x pairs(T), N(N-1)/2) + the
                   pair table 16 B x pairs(T), pairs(T) = T(T-1)/2 or 2(T-1)
``trace``          per-epoch series, windows and accumulation tables and their
                   copies: 8 B x K x (2 (5 + 2 windows + 2 thresholds) + 8)
``summary``        per wait entry 3 kB + 300 B x phase bins (JSON lists)
``plots``          ``satqnet run`` without ``--no-plots``: the station map draws
                   the cached 1/3-degree land raster (0.1 MB) + 64 B x K
``threads``        the threaded engine (``--threads``, default all cores): each
                   extra worker's candidate lists + 2 x threads edge chunks of
                   128 epochs x min(2 x 4N, the epoch's edge bound) x 16 B
=================  ==========================================================

Calibration (peak RSS, 2-core machine; measured before the land mask was
streamed, when a cold ground build and the station map each loaded the full
1.4 GB mask, so the cold figures are now lower): the baseline's engine and summary
(:func:`satqnet_core.run.run_config`) measure 0.30 GB with the snapped
stations cached (estimate 0.38 GB) and 1.44 GB without (estimate 1.78 GB);
``satqnet run`` of the baseline with its plots 1.32 GB (estimate 1.78 GB);
21600 satellites at 100 km for 600 epochs 0.23 GB (estimate 0.48 GB);
``ground.d_eq_km=0.01`` (floored at ``min_spacing_km`` 50: 9816 stations,
land mask loaded) 1.51 GB (estimate 1.79 GB); building a 15-million-point
``land: none`` lattice 1.96 GB (ground term 2.4 GB). Every term is an upper estimate: the
model refuses too early rather than too late, and ``--yes`` overrides it.
``tests/test_budget.py`` checks that a measured run stays below its
estimate and within a factor 3 of it.

The time model (engine ~ K x S x (3e-7 s + 8e-8 s x candidates per
satellite), + the ground build and the land mask's 12 s) is an order of
magnitude, within ~3x: the baseline estimate is 27 s against 21-30 s
measured; 21600 satellites at 100 km for 1e7 s give 19 h against the
issue's 8 h 50 min ETA.
"""

import functools
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

from . import config as config_mod
from .errors import ConfigError, SatqnetError
from .threads import THREAD_CHUNK_EPOCHS, resolve_threads

__all__ = ["BudgetError", "Estimate", "estimate", "lattice_size", "memory_limit_bytes", "preflight",
           "check_caps", "format_bytes", "format_duration", "MEMORY_LIMIT_ENV"]

MEMORY_LIMIT_ENV = "SATQNET_MEMORY_LIMIT_GIB"
TIME_NOTICE_S = 60.0

_R_EARTH_KM = 6371.0  # mean radius, MODEL.md section 1
_BASE_B = 360e6
_GROUND_NONE_B_PER_POINT = 160.0
_GROUND_SNAP_B_PER_POINT = 200.0
# the land mask is streamed (satqnet_core.landmask): its one pass to the cached
# compact form peaks at about 140 MB; later processes read the 3 MB cache
_LAND_MASK_B = 150e6
_MAX_SATELLITES = 10**15
# the shipped land snap keeps 37 % of a global lattice (945 of 2580 at the
# baseline, 77882 of 208368 at 40 km); estimates use 40 %
_SNAP_KEEP_FRACTION = 0.40
_SNAP_LEAST_FRACTION = 0.30
_STATION_B = 250.0
_SAT_B = 3500.0
_SAT_CACHE_B = 88.0
_SAT_TERMINAL_B = 60.0
_EDGE_B = 100.0
_ENTRY_B = 3000.0
_PHASE_BIN_B = 300.0
_EXACT_ROWS = 200_000
_MAX_STATIONS = 46340  # kernels.MAX_STATIONS (not imported: that loads numba)

_T_SAT_EPOCH_S = 3e-7
_T_CANDIDATE_S = 8e-8
_T_GROUND_POINT_S = 2e-6
_T_LAND_MASK_S = 12.0
_T_STARTUP_S = 2.0


class BudgetError(SatqnetError):
    """A run whose estimated resources pass the limit (one line; ``--yes`` overrides)."""


def format_bytes(n):
    """``1.5 GiB`` style text of a byte count."""
    n = float(n)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024.0 or unit == "PiB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{n:.0f} B"
        n /= 1024.0
    return f"{n:.3g} PiB"


def format_duration(seconds):
    """``8 h 50 min`` style text of a duration."""
    s = float(seconds)
    if not math.isfinite(s) or s > 3.15e9:
        return f"{s / 3.156e7:.3g} years"
    if s < 60:
        return f"{s:.0f} s"
    if s < 3600:
        return f"{s // 60:.0f} min {s % 60:.0f} s"
    if s < 86400 * 3:
        return f"{s // 3600:.0f} h {(s % 3600) // 60:.0f} min"
    return f"{s / 86400:.3g} days"


def memory_limit_bytes():
    """The default memory limit: half of this machine's RAM (or of a cgroup limit).

    ``$SATQNET_MEMORY_LIMIT_GIB`` replaces it.
    """
    env = os.environ.get(MEMORY_LIMIT_ENV)
    if env:
        try:
            value = float(env)
        except ValueError:
            value = float("nan")
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"${MEMORY_LIMIT_ENV}", env, "a number of GiB > 0")
        return value * 2**30
    total = None
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        pass
    try:
        text = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if text.isdigit():
            total = min(total or int(text), int(text))
    except OSError:
        pass
    return (total or 8 * 2**30) / 2.0


@dataclass
class Estimate:
    """Estimated resources of one config.

    Attributes
    ----------
    memory_b : float
        Peak resident memory, bytes (sum of ``terms``).
    time_s : float
        Wall time of ``satqnet run``, s (an order of magnitude).
    terms : dict
        Memory per term of the model (module docstring), bytes.
    counts : dict
        The sizes the estimate was computed from: ``lattice_points``,
        ``stations`` (estimated), ``satellites``, ``epochs``,
        ``candidates_per_satellite``, ``wait_entries``, ...
    """

    memory_b: float
    time_s: float
    terms: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)

    def largest_term(self):
        return max(self.terms, key=self.terms.get)

    def describe(self):
        """One-line description: the estimate and its two largest terms."""
        top = sorted(self.terms, key=self.terms.get, reverse=True)[:2]
        parts = ", ".join(f"{t} {format_bytes(self.terms[t])}" for t in top)
        c = self.counts
        return (f"estimated peak memory {format_bytes(self.memory_b)} ({parts}; "
                f"{_n(c['satellites'])} satellites, ~{_n(c['stations'])} stations, {_n(c['epochs'])} epochs)")


def _n(x):
    x = float(x)
    return f"{x:.0f}" if x < 1e6 else f"{x:.3g}"


def _row_latitudes(row_spacing_deg):
    """Signed row indices j of the lattice, or a uniform sample of them, and the weight of each."""
    import numpy as np

    j_max = math.floor(90.0 / row_spacing_deg + 1e-9)
    n_rows = 2 * j_max + 1
    if n_rows <= _EXACT_ROWS:
        j = np.arange(-j_max, j_max + 1, dtype=np.float64)
        return j, 1.0
    j = np.linspace(-j_max, j_max, _EXACT_ROWS)
    return j, n_rows / _EXACT_ROWS


def _row_counts(lat_deg, g):
    """Stations per row (ground._row_count, vectorised)."""
    import numpy as np

    c = np.cos(np.radians(lat_deg))
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        spacing = np.maximum(g["d_eq_km"] / c ** g["alpha"], g["min_spacing_km"])
        n = np.floor(2.0 * math.pi * _R_EARTH_KM * c / spacing)
    n = np.where(np.abs(lat_deg) >= 90.0 - 1e-9, 1.0, np.maximum(1.0, np.nan_to_num(n, nan=1.0, posinf=1.0)))
    return n


def lattice_size(ground):
    """Lattice points, points kept by the regions, and the densest row's stations per km^2.

    Parameters
    ----------
    ground : dict
        The ``ground`` section of a resolved config.

    Returns
    -------
    (points, in_regions, max_density_per_km2) : (float, float, float)
        Exact counts for lattices of up to 200,000 rows (the baseline has
        51), else a 200,000-row sample scaled up; ``in_regions`` counts
        overlapping boxes once per box (an upper estimate). O(rows) time
        and memory, never O(points).
    """
    regions = ground.get("regions")
    key = (float(ground["alpha"]), float(ground["d_eq_km"]), float(ground["row_spacing_deg"]),
           float(ground["min_spacing_km"]),
           tuple(tuple(float(v) for v in box) for box in regions) if regions else None)
    return _lattice_size(*key)


@functools.lru_cache(maxsize=4096)
def _lattice_size(alpha, d_eq_km, row_spacing_deg, min_spacing_km, boxes):
    # a sweep preflights every point: the lattice of each ground setting is sized once
    import numpy as np

    ground = {"alpha": alpha, "d_eq_km": d_eq_km, "min_spacing_km": min_spacing_km}
    rs = row_spacing_deg
    j, weight = _row_latitudes(rs)
    lat = np.clip(j * rs, -90.0, 90.0)
    n = _row_counts(lat, ground)
    points = float(n.sum() * weight)
    if boxes:
        frac = np.zeros_like(n)
        for lat_lo, lat_hi, lon_lo, lon_hi in boxes:
            inside = (lat >= lat_lo) & (lat <= lat_hi)
            frac += np.where(inside, (lon_hi - lon_lo) / 360.0, 0.0)
        kept = np.minimum(n, np.ceil(n * np.minimum(frac, 1.0)) + (frac > 0) * len(boxes))
        in_regions = float(kept.sum() * weight)
    else:
        in_regions = points
    row_km = rs * math.pi / 180.0 * _R_EARTH_KM
    circ = 2.0 * math.pi * _R_EARTH_KM * np.cos(np.radians(lat))
    ok = circ > 1.0
    density = float((n[ok] / (circ[ok] * row_km)).max()) if ok.any() else 1.0 / row_km ** 2
    return points, in_regions, density


def _snap_cached(cfg):
    """Whether the snapped station set of ``cfg`` is in the disk cache (no land mask to load)."""
    g = cfg["ground"]
    regions = g.get("regions")
    return _snap_cached_key(g["alpha"], g["d_eq_km"], g["row_spacing_deg"], g["min_spacing_km"], g["land"],
                            g["snap_radius_km"], tuple(map(tuple, regions)) if regions else None)


@functools.lru_cache(maxsize=4096)
def _snap_cached_key(alpha, d_eq_km, row_spacing_deg, min_spacing_km, land, snap_radius_km, regions):
    from . import ground as ground_mod

    g = {"alpha": alpha, "d_eq_km": d_eq_km, "row_spacing_deg": row_spacing_deg, "min_spacing_km": min_spacing_km,
         "land": land, "snap_radius_km": snap_radius_km, "regions": [list(b) for b in regions] if regions else None}
    try:
        cache = ground_mod._cache_dir()
        if cache is None:
            return False
        boxes = ground_mod._validate_regions(g["regions"])
        key = ground_mod._cache_key(g["alpha"], g["d_eq_km"], g["row_spacing_deg"], g["min_spacing_km"],
                                    g["land"], g["snap_radius_km"], boxes)
        return (cache / f"stations-{key}.npz").is_file()
    except Exception:  # any doubt: assume the mask must be loaded (the larger estimate)
        return False


def _cap_rad(cfg):
    """Footprint cap + the engine's candidate skin of the lowest shell's satellites (MODEL.md s5)."""
    c = cfg["constellation"]
    alts = [s["altitude_km"] for s in c["shells"]] if c.get("shells") else [c["altitude_km"]]
    z = math.radians(cfg["link"]["max_zenith_deg"])
    caps = []
    for h in (min(alts), max(alts)):
        x = _R_EARTH_KM * math.sin(z) / (_R_EARTH_KM + h)
        lam = math.pi if x >= 1.0 else z - math.asin(x)
        skin = min(max(0.2 * lam, 2e-3), 0.1)  # engine._default_skin_rad
        caps.append(min(lam + skin, math.pi))
    return caps  # (lowest shell, highest shell: the one the station grid is sized for)


def _pairs_per_satellite(policy, t):
    return t * (t - 1) // 2 if policy == "bpc" else max(2 * (t - 1), 0)


def estimate(cfg, copies=1, scope="run", plots=False, threads=None):
    """Estimated peak memory and wall time of running ``cfg`` (module docstring).

    Parameters
    ----------
    cfg : dict
        A resolved config.
    copies : int
        Processes that each build the scenario (4 for ``satqnet twin
        --processes``).
    threads : int, optional
        Engine threads (default :func:`~satqnet_core.threads.default_threads`,
        as ``run_config``): each extra one holds its own candidate lists and
        edge chunks.
    scope : {"run", "ground"}
        ``"ground"``: only what ``satqnet grid`` builds (the stations).
    plots : bool
        The run writes its plots (``satqnet run`` without ``--no-plots``):
        the station map draws the cached land raster.

    Returns
    -------
    Estimate
        O(lattice rows) time, a few MB at most.
    """
    g = cfg["ground"]
    points, in_regions, density = lattice_size(g)
    snap = g["land"] == "snap"
    stations = max(1.0, in_regions * (_SNAP_KEEP_FRACTION if snap else 1.0))
    n_sat = float(config_mod.n_satellites(cfg))
    K = float(config_mod.n_epochs(cfg))
    a = cfg["analysis"]
    n_win, n_thr, n_crit = len(a["windows_s"]), len(a["thresholds"]), len(a["criteria"])
    T = int(cfg["service"]["terminals"])
    t_eff = max(2, min(T, int(stations)))
    cap_low, cap_high = _cap_rad(cfg)
    cap_area_km2 = 2.0 * math.pi * _R_EARTH_KM ** 2 * (1.0 - math.cos(cap_low))
    # snapping piles points on coasts: twice the densest row's density
    cand_peak = min(stations, density * cap_area_km2 * (2.0 if snap else 1.0))
    cand0 = 16 + 4 * stations * (1.0 - math.cos(cap_high)) / 2.0
    capacity = max(cand0, 2.0 * cand_peak, 4.0)
    cand_mean = stations * (1.0 - math.cos(cap_low)) / 2.0
    chord = 2.0 * math.sin(min(cap_high, math.pi) / 2.0)
    grid = math.ceil(2.0 / max(chord, 1e-3))
    pairs = float(_pairs_per_satellite(cfg["service"]["policy"], T))
    edge_cap = max(1.0, min(n_sat * _pairs_per_satellite(cfg["service"]["policy"], t_eff),
                            stations * (stations - 1) / 2.0))
    entries = n_crit * n_thr * n_win
    cached = snap and _snap_cached(cfg)
    terms = {
        "base": _BASE_B,
        "ground": (stations * _STATION_B if cached
                   else points * (_GROUND_SNAP_B_PER_POINT if snap else _GROUND_NONE_B_PER_POINT)
                   + (_LAND_MASK_B if snap else 0.0)),
        "stations": stations * _STATION_B + 16.0 * grid ** 3,
        "constellation": n_sat * _SAT_B,
        "candidates": n_sat * (4.0 * capacity + _SAT_CACHE_B + _SAT_TERMINAL_B * t_eff),
        "edges": _EDGE_B * edge_cap + 16.0 * max(pairs, 2.0),
        "trace": 8.0 * K * (2 * (5 + 2 * n_win + 2 * n_thr) + 8),
        "summary": entries * (_ENTRY_B + _PHASE_BIN_B * a["phase_bins"]),
    }
    n_threads = resolve_threads(threads)
    if n_threads > 1:
        # the threaded engine: each extra worker its own candidate lists, and two sets
        # of per-worker edge chunks (THREAD_CHUNK_EPOCHS epochs of a, b, rate each;
        # they start at 4 edges per station and epoch and double when full: one
        # doubling counted, and never more than the epoch's edge bound)
        chunk_edges = THREAD_CHUNK_EPOCHS * min(2.0 * max(64.0, 4.0 * stations), max(64.0, edge_cap))
        terms["threads"] = (n_threads - 1) * terms["candidates"] + 2 * n_threads * chunk_edges * 16.0
    if plots:
        # one mask per process: counted once when the ground build loads it too
        terms["plots"] = 64.0 * K  # the station map reads the cached land raster (0.1 MB)
    t_ground = 0.0 if cached else points * _T_GROUND_POINT_S + (_T_LAND_MASK_S if snap else 0.0)
    t_engine = K * n_sat * (_T_SAT_EPOCH_S + _T_CANDIDATE_S * cand_mean)
    time_s = _T_STARTUP_S + t_ground + t_engine + K * entries * 5e-8
    if scope == "ground":
        terms = {k: terms[k] for k in ("base", "ground")}
        time_s = _T_STARTUP_S + t_ground
    memory = sum(terms.values()) * max(1, int(copies))
    counts = {"lattice_points": points, "stations": stations, "satellites": n_sat, "epochs": K,
              "candidates_per_satellite": cand_peak, "candidate_capacity": capacity, "grid_cells": grid ** 3,
              "wait_entries": entries, "land_mask": bool(snap and not cached)}
    return Estimate(memory_b=float(memory), time_s=float(time_s), terms=terms, counts=counts)


def check_caps(cfg, scope="run"):
    """Refuse values that mean nothing at this size (ConfigError, never overridable).

    - ``service.terminals`` above the lattice points the run can have
      (an upper bound on the stations), or 7 (the default) for smaller sets;
    - ``analysis.phase_bins`` above the number of epochs (or 12, the
      default, for shorter runs);
    - a global lattice beyond the kernels' 46340 stations (exact for
      ``land: none``; with ``snap``, when even 30 % of its points pass);
    - more than 10^15 satellites (no machine holds them; beyond it the
      estimate's own arithmetic would overflow): smaller absurd counts are
      refused by the memory estimate, which ``--yes`` can override.
    """
    g = cfg["ground"]
    points, in_regions, _ = lattice_size(g)
    _check_station_cap(g, points)
    if scope == "ground":
        return
    n_sat = config_mod.n_satellites(cfg)
    if n_sat > _MAX_SATELLITES:
        c = cfg["constellation"]
        raise ConfigError("constellation (planes x sats_per_plane)",
                          [c.get("planes"), c.get("sats_per_plane")] if not c.get("shells") else "shells",
                          f"at most {_MAX_SATELLITES} satellites in all (this config has about "
                          f"10^{len(str(n_sat)) - 1})")
    upper = max(1, int(math.ceil(in_regions)))
    T = cfg["service"]["terminals"]
    t_top = max(upper, config_mod.DEFAULTS["service"]["terminals"])
    if T > t_top:
        raise ConfigError("service.terminals", T,
                          f"an integer in [2, {t_top}] (no more terminals than the ~{upper} stations "
                          f"these ground settings give, or 7)")
    K = config_mod.n_epochs(cfg)
    bins = cfg["analysis"]["phase_bins"]
    top = max(K, config_mod.DEFAULTS["analysis"]["phase_bins"])
    if bins > top:
        raise ConfigError("analysis.phase_bins", bins,
                          f"an integer in [1, {top}] (at most the {K} epochs of the run, or 12)")


def _check_station_cap(g, points):
    # exact without land snapping; snapping keeps at least 30 % of a global lattice
    least = points if g["land"] == "none" else _SNAP_LEAST_FRACTION * points
    if not g.get("regions") and least > _MAX_STATIONS * 1.0001:
        raise ConfigError("ground (d_eq_km, row_spacing_deg, min_spacing_km)",
                          [g["d_eq_km"], g["row_spacing_deg"], g["min_spacing_km"]],
                          f"a lattice of at most {_MAX_STATIONS} stations, the edge kernels' limit "
                          f"(these ground settings give {points:.3g} lattice points)")


def preflight(cfg, verb="run", yes=False, copies=1, limit_b=None, stream=None, scope="run", plots=False,
              threads=None):
    """Check a resolved config against the caps and the memory limit before any allocation.

    Parameters
    ----------
    cfg : dict
        A resolved config.
    verb : str
        Named in the messages (``run``, ``grid``, ``sweep``, ``bench``, ``twin``).
    yes : bool
        ``--yes``: run even above the memory limit (the caps still hold).
    copies : int
        Processes that each build the scenario.
    limit_b : float, optional
        Memory limit, bytes (default :func:`memory_limit_bytes`).
    stream : file, optional
        Where the time notice goes (default stderr); ``False`` silences it.
    scope : {"run", "ground"}
        What the verb builds: the whole run, or only the stations (``grid``).
    plots : bool
        The verb draws the run plots (see :func:`estimate`).

    Returns
    -------
    Estimate

    Raises
    ------
    ConfigError
        For a capped value (:func:`check_caps`).
    BudgetError
        When the estimated peak memory passes the limit and not ``yes``.
    """
    check_caps(cfg, scope)
    est = estimate(cfg, copies=copies, scope=scope, plots=plots, threads=threads)
    limit = memory_limit_bytes() if limit_b is None else float(limit_b)
    if est.memory_b > limit and not yes:
        if limit_b is not None:
            origin = "the given limit"
        elif os.environ.get(MEMORY_LIMIT_ENV):
            origin = f"${MEMORY_LIMIT_ENV}"
        else:
            origin = "half of this machine's RAM"
        raise BudgetError(f"{est.describe()} is above the limit of {format_bytes(limit)} ({origin}); "
                          f"reduce the config or pass --yes to run anyway")
    out = sys.stderr if stream is None else stream
    if out and est.time_s > TIME_NOTICE_S:
        print(f"satqnet {verb}: estimated time {format_duration(est.time_s)} "
              f"({_n(est.counts['satellites'])} satellites x {_n(est.counts['epochs'])} epochs, "
              f"~{_n(est.counts['stations'])} stations), {format_bytes(est.memory_b)} peak memory",
              file=out, flush=True)
    return est
