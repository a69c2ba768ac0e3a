"""Numba hot path: propagation, visibility, service edges and the window forest.

These kernels are the fast path of the per-epoch engine. Each one has a plain
reference elsewhere (``constellation.positions_ecef_m``,
``link.visible_pairs_dense``, ``service.service_edges_reference``, ``graph``
with networkx) and the tests assert that both give the same positions, edges
and metrics.

Cost per epoch (MODEL.md s2, s5-s7):

- propagation: O(n_sat), libm sines and cosines in numpy's operation order,
  so the positions are bit-identical to ``Scenario.satellite_ecef_m``;
- visibility: each satellite keeps a candidate list (a Verlet list) of the
  stations within its footprint cap widened by a *skin* angle, rebuilt from
  a 3-D grid over station unit vectors only once the satellite has moved
  more than the skin. The list is kept sorted by slant range: ranges change
  little between epochs, so the insertion sort costs about a comparison per
  candidate and the service set (the T nearest visible) is its head. While
  the satellite's displacement bounds the rest of the list behind the head,
  only the head is evaluated. The exact zenith test decides: the visible
  set never depends on when a list was built;
- service edges: the eta of every service-set member at once (a vectorised
  exp), the MPC rings (cached per satellite, since bearings between stations
  never change), each satellite's BPC/MPC pairs, the max-rate dedup in an
  open-addressing hash table and a two-pass counting sort into (a, b)
  order: O(visible + n_sat T^2);
- window forest: O((|E_k| + N) alpha(N)) union-find work per epoch, whatever
  the number and length of the memory windows (see ``graph.WindowForest``).

Each pass over the satellites is one compiled function (``_service_sets``,
``_etas``, ``_mpc_rings``, ``_pairs``, ``_sort_edges``, chained by
``_epoch_edges``). Within a pass the per-satellite work is written out, not
split into helpers taking arrays: numba counts references on the arrays
passed to a helper (inlined or not) and LLVM's pruning of those counts
fails in functions this large (the whole engine measured 1.2x slower with
arrays passed, 5x with the bundles); helpers over scalars (``_visible``,
``_pseudo_bearing_key``) cost nothing.

:func:`run_block` fuses all of it over a block of epochs (one call, no Python
per epoch); :func:`edges_block` and :func:`forest_block` are its two halves
for the threaded engine (edges of a chunk of epochs on a worker thread,
the forest in epoch order; both without the GIL); :func:`visible_block` and
:func:`variant_edges_block` split pass 1 from the rest for sweep fusion
(the sorted visible lists once, the edges of each service variant from
them); :func:`service_edges` and :func:`forest_step` are the per-epoch
entry points of the ROS nodes. Both paths run the same compiled functions on
the same state, so they give bit-identical results; the state (candidate
lists, cached rings, buffer sizes) only ever changes the speed.
"""

import math
from collections import namedtuple

import numpy as np
from numba import njit

__all__ = [
    "POLICY_BPC",
    "POLICY_MPC",
    "STATUS_CANDIDATES_FULL",
    "MAX_STATIONS",
    "StationGrid",
    "build_station_grid",
    "footprint_lambda_rad",
    "StationTables",
    "VisibilityCache",
    "EdgeBuffers",
    "pairs_per_satellite",
    "component_labels",
    "visible_pairs",
    "link_args",
    "StationArgs",
    "CacheArgs",
    "LinkArgs",
    "EdgeArgs",
    "OrbitArgs",
    "ForestArgs",
    "TraceArgs",
    "OrbitElements",
    "propagate_ecef",
    "exp_fast",
    "service_edges",
    "service_edges_tuples",
    "rate_sum",
    "forest_step",
    "forest_push",
    "fill_windows",
    "fill_accumulation",
    "run_block",
    "edges_block",
    "forest_block",
    "STATUS_EDGES_FULL",
    "visible_block",
    "variant_edges_block",
]

POLICY_BPC = 0
POLICY_MPC = 1

# Negative return code of service_edges / run_block: the candidate lists
# are too small; the caller grows them and repeats the epoch (results do not
# depend on buffer sizes).
STATUS_CANDIDATES_FULL = -1
# Negative return code of edges_block: the block's edge arrays are full; the
# caller grows them and resumes at the epoch returned.
STATUS_EDGES_FULL = -2

# edge keys a*N + b (+1) must fit in the upper 32 bits of a hash slot
MAX_STATIONS = 46340

_HASH_MUL = np.int64(-7046029254386353131)  # 2^64 / golden ratio (Fibonacci hashing), as int64

# counters[i] of EdgeBuffers: work done, for benchmarks
C_CANDIDATES, C_VISIBLE, C_RAW_EDGES, C_REBUILDS, C_EPOCHS, C_EDGES = range(6)


# Argument bundles of the kernels: numba reads named tuples by field at no
# cost. The fields of StationArgs, CacheArgs, EdgeArgs and OrbitArgs are the
# attributes of StationTables, VisibilityCache, EdgeBuffers and OrbitElements
# of the same names (``_bundle`` fills them by name); LinkArgs, ForestArgs and
# TraceArgs are built with keywords.
StationArgs = namedtuple("StationArgs", "pack trig lon grid_start grid_ids grid_cell grid_n rho_min_m deg")
CacheArgs = namedtuple("CacheArgs", (
    "r_hi ref count cand capacity skin_rad cos_skin vis_r2 vis_dot top_key top_id top_pos act_sat act_off "
    "sel_id sel_rng sel_cz sel_eta ring_key ring_id ring_pos e1 e2 kbits ring_m ring_ids ring_ord stride "
    "head_n head_ref tail_r"))
LinkArgs = namedtuple("LinkArgs", (
    "cos_zmax zmax policy terminals hub_nearest w0 z_r k2 log_zen source_rate min_rate min_visible"))
EdgeArgs = namedtuple("EdgeArgs", (
    "slots hash_bits u_slot u_a u_b u_s u_r tmp_a tmp_b tmp_s tmp_r count_a count_b out_a out_b out_s out_r "
    "pair_a pair_b pair_r counters state"))
OrbitArgs = namedtuple("OrbitArgs", (
    "u0 u_rate raan0 raan_rate cos_raan0 sin_raan0 cos_i sin_i a j2 gmst0_rad omega_rad_s"))
ForestArgs = namedtuple("ForestArgs", (
    "fa fb fw nf na nb nw st_cities parent size cities rec_w rec_p rec_l win_n need_pairs need_lcc ptr n_epochs"))
TraceArgs = namedtuple("TraceArgs", "S E n_edges inst_pairs inst_lcc win_pairs win_lcc accum")


def _bundle(args_type, obj):
    """The ``args_type`` named tuple of ``obj``: each field is the attribute of the same name."""
    return args_type(**{name: getattr(obj, name) for name in args_type._fields})


class StationGrid:
    """Uniform 3-D grid (CSR) over station unit vectors for cap queries."""

    def __init__(self, cell, n_cells, start, ids):
        self.cell = float(cell)
        self.n_cells = int(n_cells)
        self.start = start
        self.ids = ids


def build_station_grid(station_unit, cap_chord):
    """Bin station unit vectors into cubic cells of edge ~ the cap chord.

    Parameters
    ----------
    station_unit : (N, 3) float64 array
        Station unit position vectors.
    cap_chord : float
        Chord length (unit sphere) of the footprint cap radius.

    Returns
    -------
    StationGrid
    """
    cell = max(float(cap_chord), 1e-3)
    g = max(1, int(math.ceil(2.0 / cell)))
    cell = 2.0 / g
    idx = np.clip(((station_unit + 1.0) / cell).astype(np.int64), 0, g - 1)
    flat = (idx[:, 0] * g + idx[:, 1]) * g + idx[:, 2]
    order = np.argsort(flat, kind="stable").astype(np.int32)
    counts = np.bincount(flat, minlength=g ** 3)
    start = np.zeros(g ** 3 + 1, dtype=np.int64)
    np.cumsum(counts, out=start[1:])
    return StationGrid(cell, g, start, order)


class StationTables:
    """Station arrays the kernels read, built once per station set.

    Parameters
    ----------
    station_ecef_m : (N, 3) float64 array
        Station positions, m.
    cap_rad : float
        Cap radius (central angle) the search grid is sized for, rad.
    lat_deg, lon_deg : (N,) arrays, optional
        Station coordinates for the MPC ring bearings (MODEL.md s6); by
        default derived from the unit vectors (geocentric).

    Attributes
    ----------
    ecef : (N, 3) float64
    unit : (N, 3) float64
        Unit position vectors (local up, MODEL.md s1).
    trig : (N, 4) float64
        sin lat, cos lat, sin lon, cos lon: the bearing from station h to g
        is atan2(y, x) with y = sin(dlon) cos(lat_g), x = cos(lat_h) sin(lat_g)
        - sin(lat_h) cos(lat_g) cos(dlon), sin/cos(dlon) by the angle-difference
        identities (exactly 0 / 1 for equal longitudes), so no trigonometric
        call is made per pair.
    lon : (N,) float64
        Longitudes, rad (only compared for equality).
    rho_min_m : float
        Smallest station radius (the widest cap, MODEL.md s5).
    """

    def __init__(self, station_ecef_m, cap_rad, lat_deg=None, lon_deg=None):
        self.ecef = np.ascontiguousarray(station_ecef_m, dtype=np.float64).reshape(-1, 3)
        radius = np.linalg.norm(self.ecef, axis=1)
        if self.ecef.shape[0] and not np.all(radius > 0.0):
            raise ValueError("station positions must be away from the Earth's centre")
        self.n = int(self.ecef.shape[0])
        if self.n > MAX_STATIONS:
            raise ValueError(f"{self.n} stations: the edge kernels hold at most {MAX_STATIONS}")
        self.unit = np.ascontiguousarray(self.ecef / radius[:, None]) if self.n else np.zeros((0, 3))
        if lat_deg is None or lon_deg is None:
            lat = np.arcsin(np.clip(self.unit[:, 2], -1.0, 1.0))
            lon = np.arctan2(self.unit[:, 1], self.unit[:, 0])
        else:
            lat = np.radians(np.asarray(lat_deg, dtype=np.float64))
            lon = np.radians(np.asarray(lon_deg, dtype=np.float64))
            if lat.shape != (self.n,) or lon.shape != (self.n,):
                raise ValueError("lat_deg and lon_deg need one value per station")
        self.lon = np.ascontiguousarray(lon)
        self.deg = np.ascontiguousarray(np.stack([np.degrees(lat) if lat_deg is None else np.asarray(lat_deg, float),
                                                  np.degrees(lon) if lon_deg is None else np.asarray(lon_deg, float)],
                                                 axis=1))
        self.trig = np.ascontiguousarray(np.stack([np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)], axis=1))
        self.rho_min_m = float(radius.min()) if self.n else 1.0
        # one 64-byte row per station (position, unit vector, padding): a
        # candidate test touches one cache line
        self.pack = np.zeros(8 * self.n)
        self.pack.reshape(-1, 8)[:, 0:3] = self.ecef
        self.pack.reshape(-1, 8)[:, 3:6] = self.unit
        chord = 2.0 * math.sin(min(float(cap_rad), math.pi) / 2.0)
        self.grid = build_station_grid(self.unit, chord)
        self.grid_start = self.grid.start
        self.grid_ids = self.grid.ids
        self.grid_cell = self.grid.cell
        self.grid_n = self.grid.n_cells

    def args(self):
        return _bundle(StationArgs, self)


class OrbitElements:
    """Per-satellite circular-orbit elements of a Constellation for :func:`propagate_ecef`."""

    def __init__(self, constellation, gmst0_rad, omega_rad_s):
        c = constellation
        self.n_sat = int(c.n_satellites)
        self.u0 = np.ascontiguousarray(c.u0_rad, dtype=np.float64)
        self.u_rate = np.ascontiguousarray(c.u_rate_rad_s, dtype=np.float64)
        self.raan0 = np.ascontiguousarray(c.raan0_rad, dtype=np.float64)
        self.raan_rate = np.ascontiguousarray(c.raan_rate_rad_s, dtype=np.float64)
        # the same numpy calls as Constellation, so the same values
        self.cos_raan0 = np.cos(self.raan0)
        self.sin_raan0 = np.sin(self.raan0)
        inc = np.ascontiguousarray(c.inclination_rad, dtype=np.float64)
        self.cos_i = np.cos(inc)
        self.sin_i = np.sin(inc)
        self.a = np.ascontiguousarray(c.semi_major_axis_m, dtype=np.float64)
        self.j2 = bool(c.j2_secular)
        self.gmst0_rad = float(gmst0_rad)
        self.omega_rad_s = float(omega_rad_s)

    def args(self):
        return _bundle(OrbitArgs, self)


@njit(cache=True)
def _propagate_epoch(t, orbit, out):
    # MODEL.md s1-s2, in the operation order of Constellation.positions_eci_m
    # and earth.eci_to_ecef so that the values are the same to the bit
    u0, u_rate, raan0, raan_rate, a = orbit.u0, orbit.u_rate, orbit.raan0, orbit.raan_rate, orbit.a
    cos_raan0, sin_raan0, cos_i, sin_i = orbit.cos_raan0, orbit.sin_raan0, orbit.cos_i, orbit.sin_i
    j2 = orbit.j2
    theta = orbit.gmst0_rad + orbit.omega_rad_s * t
    c = math.cos(theta)
    s = math.sin(theta)
    for i in range(u0.shape[0]):
        u = u0[i] + u_rate[i] * t
        cu = math.cos(u)
        su = math.sin(u)
        if j2:
            raan = raan0[i] + raan_rate[i] * t
            co = math.cos(raan)
            so = math.sin(raan)
        else:
            co = cos_raan0[i]
            so = sin_raan0[i]
        su_a = su * a[i]
        cu_a = cu * a[i]
        su_ci = su_a * cos_i[i]
        x = co * cu_a - so * su_ci
        y = so * cu_a + co * su_ci
        out[i, 0] = c * x + s * y
        out[i, 1] = c * y - s * x
        out[i, 2] = su_a * sin_i[i]


@njit(cache=True)
def _propagate(t_rel_s, orbit, out):
    for k in range(t_rel_s.shape[0]):
        _propagate_epoch(t_rel_s[k], orbit, out[k])


def propagate_ecef(orbit, t_rel_s, out=None):
    """ECEF positions of circular orbits at the given epochs (MODEL.md s1-s2), fast path.

    Equal to ``Constellation.positions_ecef_m(t_rel_s, gmst0_rad)`` (the
    reference) operation for operation.

    Parameters
    ----------
    orbit : OrbitElements
    t_rel_s : (n_t,) array_like
        Seconds since t_start.
    out : (n_t, n_sat, 3) float64 array, optional

    Returns
    -------
    (n_t, n_sat, 3) float64 array
        Positions, m. O(n_t * n_sat).
    """
    t = np.ascontiguousarray(np.atleast_1d(np.asarray(t_rel_s, dtype=np.float64)))
    if out is None:
        out = np.empty((t.shape[0], orbit.n_sat, 3))
    _propagate(t, orbit.args(), out)
    return out


def link_args(link, policy, terminals, hub_nearest, min_visible=2):
    """Scalar link and service parameters in the order the kernels read them (MODEL.md s5-s6).

    ``min_visible``: satellites that see fewer stations get no service set
    (2 for edges; 1 to list every visible pair).
    """
    return LinkArgs(cos_zmax=math.cos(link.max_zenith_rad), zmax=float(link.max_zenith_rad), policy=int(policy),
                    terminals=int(terminals), hub_nearest=bool(hub_nearest), w0=float(link.beam_waist_m),
                    z_r=float(link.rayleigh_range_m), k2=2.0 * float(link.aperture_radius_m) ** 2,
                    log_zen=math.log(link.zenith_transmission), source_rate=float(link.source_rate_hz),
                    min_rate=float(link.min_rate_hz), min_visible=int(min_visible))


@njit(cache=True)
def footprint_lambda_rad(sat_radius_m, station_radius_m, max_zenith_rad):
    """Central half-angle of the visibility cap (MODEL.md s5), pi when degenerate.

    Sine rule in the triangle (Earth centre, station, satellite): a station
    at radius rho <= r sees the satellite within zenith z_max iff their
    central angle is <= z_max - asin(rho sin z_max / r).
    """
    x = station_radius_m * math.sin(max_zenith_rad) / sat_radius_m
    if sat_radius_m <= station_radius_m or x >= 1.0:
        return math.pi
    return max_zenith_rad - math.asin(x)


class VisibilityCache:
    """Per-satellite candidate lists (Verlet lists) and the epoch's service sets.

    Parameters
    ----------
    n_sat : int
    capacity : int
        Candidates one satellite may hold; grown by the caller on overflow.
    skin_rad : float
        Extra cap radius: a list stays valid while its satellite is within
        ``skin_rad`` of where it was built.
    terminals : int or None
        T (sizes the service-set buffers); None keeps every visible station
        (for :func:`visible_pairs`).
    """

    def __init__(self, n_sat, capacity, skin_rad, terminals):
        self.n_sat = int(n_sat)
        self.capacity = int(max(4, capacity))
        self.skin_rad = float(skin_rad)
        self.cos_skin = math.cos(self.skin_rad)
        self.terminals = None if terminals is None else int(terminals)
        t = self.capacity if terminals is None else max(2, self.terminals)
        self.r_hi = np.full(self.n_sat, -1.0)  # < 0: no list yet
        self.ref = np.zeros((self.n_sat, 3))
        self.count = np.zeros(self.n_sat, np.int32)
        self.cand = np.zeros(self.n_sat * self.capacity, np.int32)
        self.vis_r2 = np.zeros(self.capacity)
        self.vis_dot = np.zeros(self.capacity)
        self.top_key = np.zeros(t)
        self.top_id = np.zeros(t, np.int32)
        self.top_pos = np.zeros(t, np.int32)
        # service sets of the epoch, satellite after satellite (hub first)
        self.act_sat = np.zeros(self.n_sat, np.int32)
        self.act_off = np.zeros(self.n_sat + 1, np.int64)
        self.sel_id = np.zeros(self.n_sat * t, np.int32)
        self.sel_rng = np.zeros(self.n_sat * t)
        self.sel_cz = np.zeros(self.n_sat * t)
        self.sel_eta = np.zeros(self.n_sat * t)
        self.ring_key = np.zeros(t)
        self.ring_id = np.zeros(t, np.int32)
        self.ring_pos = np.zeros(t, np.int32)
        # Last ring of each satellite: bearings between stations never change,
        # so the same service set (in the same order) has the same ring.
        self.ring_m = np.zeros(self.n_sat, np.int32)
        self.ring_ids = np.zeros(self.n_sat * t, np.int32)
        self.ring_ord = np.zeros(self.n_sat * t, np.int32)
        self.stride = t
        # lazy heads of the sorted candidate lists (see _service_sets)
        self.head_n = np.zeros(self.n_sat, np.int32)
        self.head_ref = np.zeros((self.n_sat, 3))
        self.tail_r = np.zeros(self.n_sat)
        self.e1 = np.zeros(self.n_sat * t)
        self.e2 = np.zeros(self.n_sat * t)
        self.kbits = np.zeros(self.n_sat * t, np.int64)

    def grown(self):
        """A cache with twice the capacity (lists rebuilt on next use)."""
        return VisibilityCache(self.n_sat, 2 * self.capacity, self.skin_rad, self.terminals)

    def args(self):
        return _bundle(CacheArgs, self)


def pairs_per_satellite(policy, terminals):
    """Most edges one satellite serves: T(T-1)/2 (BPC) or 2(T-1) (MPC), MODEL.md s6."""
    t = int(terminals)
    return t * (t - 1) // 2 if policy == POLICY_BPC else max(2 * (t - 1), 0)


class EdgeBuffers:
    """Hash table, unique-edge and sorted output buffers of one epoch.

    Sized for the most distinct edges ``n_sat`` satellites can serve, so
    they never overflow.

    Parameters
    ----------
    n_stations, n_sat : int
    policy, terminals : int
    """

    def __init__(self, n_stations, n_sat, policy, terminals):
        self.n_stations = int(n_stations)
        self.n_sat = int(n_sat)
        n = self.n_stations
        cap = max(1, min(self.n_sat * pairs_per_satellite(policy, terminals), n * (n - 1) // 2))
        self.capacity = cap
        # slot = (key + 1) << 32 | unique index, 0 = empty; the kernel empties
        # the slots it used (u_slot) before it returns. Only the first
        # 2^state[0] slots are in use, doubled (and rehashed) whenever the
        # load would pass 1/2: the live table stays small and in cache.
        self.hash_bits = max(4, int(math.ceil(math.log2(2 * cap))))
        self.slots = np.zeros(1 << self.hash_bits, np.int64)
        self.state = np.array([min(self.hash_bits, max(4, int(math.ceil(math.log2(4 * max(n, 1))))))], np.int64)
        self.u_slot = np.zeros(cap, np.int64)
        self.u_a = np.zeros(cap, np.int32)
        self.u_b = np.zeros(cap, np.int32)
        self.u_s = np.zeros(cap, np.int32)
        self.u_r = np.zeros(cap)
        self.tmp_a = np.zeros(cap, np.int32)
        self.tmp_b = np.zeros(cap, np.int32)
        self.tmp_s = np.zeros(cap, np.int32)
        self.tmp_r = np.zeros(cap)
        self.count_a = np.zeros(n + 1, np.int64)
        self.count_b = np.zeros(n + 1, np.int64)
        self.out_a = np.zeros(cap, np.int32)
        self.out_b = np.zeros(cap, np.int32)
        self.out_s = np.zeros(cap, np.int32)
        self.out_r = np.zeros(cap)
        t = max(2, int(terminals))
        n_pair = max(t * (t - 1) // 2, 2 * (t - 1))
        self.pair_a = np.zeros(n_pair, np.int32)
        self.pair_b = np.zeros(n_pair, np.int32)
        self.pair_r = np.zeros(n_pair)
        self.counters = np.zeros(8, np.int64)

    def args(self):
        return _bundle(EdgeArgs, self)


@njit(cache=True, inline="always")
def _rebuild(s, ux, uy, uz, r, st, vc, lk):
    # Candidate list of satellite s: stations within lambda(r_hi) + skin of u (MODEL.md s5 cap)
    st_pack, g_start, g_ids, g_cell, g_n = st.pack, st.grid_start, st.grid_ids, st.grid_cell, st.grid_n
    v_rhi, v_ref, v_n, v_cand, ccap = vc.r_hi, vc.ref, vc.count, vc.cand, vc.capacity
    r_hi = r * (1.0 + 2e-4)
    lam = footprint_lambda_rad(r_hi, st.rho_min_m, lk.zmax)
    big = lam + vc.skin_rad + 1e-9
    base = s * ccap
    n = 0
    n_st = st.trig.shape[0]
    if big >= math.pi:
        if n_st > ccap:
            return False
        for g in range(n_st):
            v_cand[base + n] = g
            n += 1
    else:
        cos_big = math.cos(big)
        chord = 2.0 * math.sin(0.5 * big) * (1.0 + 1e-9) + 1e-12
        lo0 = max(0, int((ux - chord + 1.0) / g_cell))
        hi0 = min(g_n - 1, int((ux + chord + 1.0) / g_cell))
        lo1 = max(0, int((uy - chord + 1.0) / g_cell))
        hi1 = min(g_n - 1, int((uy + chord + 1.0) / g_cell))
        lo2 = max(0, int((uz - chord + 1.0) / g_cell))
        hi2 = min(g_n - 1, int((uz + chord + 1.0) / g_cell))
        for ix in range(lo0, hi0 + 1):
            for iy in range(lo1, hi1 + 1):
                cb = (ix * g_n + iy) * g_n
                for q in range(g_start[cb + lo2], g_start[cb + hi2 + 1]):
                    g = g_ids[q]
                    o = 8 * g
                    if st_pack[o + 3] * ux + st_pack[o + 4] * uy + st_pack[o + 5] * uz >= cos_big:
                        if n == ccap:
                            return False
                        v_cand[base + n] = g
                        n += 1
    v_n[s] = n
    v_rhi[s] = r_hi
    v_ref[s, 0] = ux
    v_ref[s, 1] = uy
    v_ref[s, 2] = uz
    return True


_TIE_REL = 1.0 + 1e-12  # a rate must beat the current max by this factor to take the edge
_HEAD_SLACK = 2  # candidates evaluated beyond the T-th visible one while the head suffices
_TIE_EPS = 1e-13  # hub_nearest: unit-vector dot products closer than this are a tie (by id)


@njit(cache=True, inline="always")
def _visible(dot, r2, c2):
    # M5 visibility cos z = up . d / |d| >= cos z_max, tested as
    # up . d > 0 and (up . d)^2 >= cos^2 z_max |d|^2: no sqrt or division per
    # candidate; it differs from the quotient only within rounding of the
    # boundary, where the dense reference is no more exact.
    return (dot > 0.0) & (dot * dot >= c2 * r2)


@njit(cache=True)
def _service_sets(sat, st, vc, lk, counters):
    # Pass 1 (MODEL.md s5-s6): candidate lists, visibility and the service set
    # of every satellite; returns the number of satellites with one, or
    # STATUS_CANDIDATES_FULL.
    st_pack = st.pack
    v_rhi, v_ref, v_n, v_cand, ccap, cos_skin = vc.r_hi, vc.ref, vc.count, vc.cand, vc.capacity, vc.cos_skin
    vis_r2, vis_dot, top_key, top_id, top_pos = vc.vis_r2, vc.vis_dot, vc.top_key, vc.top_id, vc.top_pos
    act_sat, act_off, sel_id, sel_rng, sel_cz = vc.act_sat, vc.act_off, vc.sel_id, vc.sel_rng, vc.sel_cz
    head_n, head_ref, tail_r = vc.head_n, vc.head_ref, vc.tail_r
    cos_zmax = lk.cos_zmax
    terminals = lk.terminals
    hub_nearest = lk.hub_nearest
    min_vis = lk.min_visible
    c2 = cos_zmax * cos_zmax
    cos2_skin = cos_skin * cos_skin
    n_cand = 0
    n_vis = 0
    n_reb = 0
    n_act = 0
    off = 0
    for s in range(sat.shape[0]):
        sx = sat[s, 0]
        sy = sat[s, 1]
        sz = sat[s, 2]
        rs2 = sx * sx + sy * sy + sz * sz
        if not rs2 > 0.0:
            continue
        # the list holds while r <= r_hi and u . ref >= cos(skin), tested squared
        rh = v_rhi[s]
        pd = sx * v_ref[s, 0] + sy * v_ref[s, 1] + sz * v_ref[s, 2]
        if not (rh > 0.0 and rs2 <= rh * rh and pd > 0.0 and pd * pd >= cos2_skin * rs2):
            r = math.sqrt(rs2)
            if not _rebuild(s, sx / r, sy / r, sz / r, r, st, vc, lk):
                return STATUS_CANDIDATES_FULL
            head_n[s] = 0
            n_reb += 1
        nc = v_n[s]
        if nc < min_vis:
            continue
        base = s * ccap
        last_r2 = 0.0
        last_id = 0
        nv = 0
        # Range^2 and up . d of the candidates, the list kept sorted by
        # (range, station id) in place: it was sorted last epoch and ranges
        # change little between epochs, so the insertion sort is about one
        # comparison per candidate. Only the head (the service set and a
        # little more) is evaluated while the rest provably stays behind it:
        # no station's range changes by more than the satellite's
        # displacement D since the whole list was last sorted.
        head = head_n[s]
        bound = 0.0
        if head > 0:
            ex = sx - head_ref[s, 0]
            ey = sy - head_ref[s, 1]
            ez = sz - head_ref[s, 2]
            bound = tail_r[s] - math.sqrt(ex * ex + ey * ey + ez * ez) - 1e-6
        q0 = 0
        q1 = head if head > 0 else nc
        while True:
            for q in range(q0, q1):
                g = v_cand[base + q]
                o = 8 * g
                dx = sx - st_pack[o]
                dy = sy - st_pack[o + 1]
                dz = sz - st_pack[o + 2]
                r2 = dx * dx + dy * dy + dz * dz
                dot = st_pack[o + 3] * dx + st_pack[o + 4] * dy + st_pack[o + 5] * dz
                nv += _visible(dot, r2, c2)
                if q > 0 and (r2 < last_r2 or (r2 == last_r2 and g < last_id)):
                    j = q
                    while j > 0 and (r2 < vis_r2[j - 1] or (r2 == vis_r2[j - 1] and g < v_cand[base + j - 1])):
                        vis_r2[j] = vis_r2[j - 1]
                        vis_dot[j] = vis_dot[j - 1]
                        v_cand[base + j] = v_cand[base + j - 1]
                        j -= 1
                    vis_r2[j] = r2
                    vis_dot[j] = dot
                    v_cand[base + j] = g
                    last_r2 = vis_r2[q]
                    last_id = v_cand[base + q]
                else:
                    vis_r2[q] = r2
                    vis_dot[q] = dot
                    last_r2 = r2
                    last_id = g
            n_cand += q1 - q0
            # the T-th visible of the sorted part: it decides whether the
            # head suffices (nearer than any of the rest can be) and where
            # the next head ends
            q_t = -1
            if q1 < nc or (not hub_nearest and nv >= terminals):
                cnt = 0
                for q in range(q1):
                    if _visible(vis_dot[q], vis_r2[q], c2):
                        cnt += 1
                        if cnt == terminals:
                            q_t = q
                            break
            if q1 == nc or (q_t >= 0 and math.sqrt(vis_r2[q_t]) < bound):
                break
            q0 = q1
            q1 = nc
        if q1 == nc:
            # the whole list is sorted: the head for the next epochs
            head_n[s] = 0
            if not hub_nearest and nv >= terminals:
                p_head = q_t + 1 + _HEAD_SLACK
                if p_head < nc:
                    head_n[s] = p_head
                    tail_r[s] = math.sqrt(vis_r2[p_head])
                    head_ref[s, 0] = sx
                    head_ref[s, 1] = sy
                    head_ref[s, 2] = sz
        n_vis += nv
        if nv < min_vis:
            continue
        # M6 service set: top_pos[i] is the candidate of rank i among the
        # visible ones (ranking by range^2 is the ranking by range)
        if not hub_nearest:
            m = min(nv, terminals)
            i = 0
            q = 0
            while i < m:
                if _visible(vis_dot[q], vis_r2[q], c2):
                    top_pos[i] = q
                    i += 1
                q += 1
        else:
            hp = 0
            while not _visible(vis_dot[hp], vis_r2[hp], c2):
                hp += 1
            hub = v_cand[base + hp]  # the nearest
            oh = 8 * hub
            top_key[0] = -2.0
            top_id[0] = hub
            top_pos[0] = hp
            m = 1
            for i in range(hp + 1, nc):
                if not _visible(vis_dot[i], vis_r2[i], c2):
                    continue
                gid = v_cand[base + i]
                og = 8 * gid
                # great-circle nearest to the hub = largest dot product (MODEL.md s6)
                key = -(st_pack[oh + 3] * st_pack[og + 3] + st_pack[oh + 4] * st_pack[og + 4]
                        + st_pack[oh + 5] * st_pack[og + 5])
                # distances equal within rounding (lattice neighbours) tie, broken by id
                if m == terminals and not (key < top_key[m - 1] - _TIE_EPS or (
                        key <= top_key[m - 1] + _TIE_EPS and gid < top_id[m - 1])):
                    continue
                if m < terminals:
                    m += 1
                j = m - 1
                while j > 1 and (key < top_key[j - 1] - _TIE_EPS or (
                        key <= top_key[j - 1] + _TIE_EPS and gid < top_id[j - 1])):
                    top_key[j] = top_key[j - 1]
                    top_id[j] = top_id[j - 1]
                    top_pos[j] = top_pos[j - 1]
                    j -= 1
                top_key[j] = key
                top_id[j] = gid
                top_pos[j] = i
        act_sat[n_act] = s
        act_off[n_act] = off
        for i in range(m):
            p = top_pos[i]
            rng = math.sqrt(vis_r2[p])
            sel_id[off + i] = v_cand[base + p]
            sel_rng[off + i] = rng
            sel_cz[off + i] = vis_dot[p] / rng
        off += m
        n_act += 1
    act_off[n_act] = off
    counters[C_CANDIDATES] += n_cand
    counters[C_VISIBLE] += n_vis
    counters[C_REBUILDS] += n_reb
    return n_act


_LN2_HI = 6.93147180369123816490e-01  # fdlibm split of ln 2: k * _LN2_HI is exact
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e+00
_ROUND = 6755399441055744.0  # 1.5 * 2^52: (x + _ROUND) - _ROUND rounds x to an integer


@njit(cache=True)
def _exp_inplace(x, n, kbits):
    # exp of x[:n] in place, to 1 ulp: 2^k exp(r), r = x - k ln2 (Cody-Waite),
    # |r| <= ln2/2, Taylor series to r^13 (remainder < 1e-17). Written so that
    # LLVM vectorises it, which libm's exp does not allow: the eta of every
    # service-set member goes through here (MODEL.md s5).
    for i in range(n):
        xi = min(max(x[i], -708.0), 709.0)
        kf = (xi * _INV_LN2 + _ROUND) - _ROUND
        r = (xi - kf * _LN2_HI) - kf * _LN2_LO
        p = 1.0 / 6227020800.0
        p = p * r + 1.0 / 479001600.0
        p = p * r + 1.0 / 39916800.0
        p = p * r + 1.0 / 3628800.0
        p = p * r + 1.0 / 362880.0
        p = p * r + 1.0 / 40320.0
        p = p * r + 1.0 / 5040.0
        p = p * r + 1.0 / 720.0
        p = p * r + 1.0 / 120.0
        p = p * r + 1.0 / 24.0
        p = p * r + 1.0 / 6.0
        p = p * r + 0.5
        p = p * r + 1.0
        p = p * r + 1.0
        x[i] = p
        kbits[i] = (np.int64(kf) + 1023) << 52
    scale = kbits.view(np.float64)  # 2^k from its bit pattern
    for i in range(n):
        x[i] *= scale[i]


def exp_fast(x):
    """exp of an array by the kernels' vectorised routine (within 1 ulp of libm), for tests."""
    a = np.array(x, dtype=np.float64).ravel()
    _exp_inplace(a, a.shape[0], np.empty(a.shape[0], np.int64))
    return a.reshape(np.shape(x))


@njit(cache=True)
def _etas(n_sel, vc, lk):
    # MODEL.md s5: eta = eta_geo * eta_atm, eta_geo = 1 - exp(-2 a_R^2 / w(d)^2),
    # w(d)^2 = w0^2 (1 + (d / z_R)^2), eta_atm = exp(ln(eta_zen) / cos z).
    # 1 - exp rather than LinkModel's -expm1: the argument is >= 1e-3 for any
    # LEO range, so within 1e-13 relative.
    sel_rng, sel_cz, sel_eta, e1, e2, kbits = vc.sel_rng, vc.sel_cz, vc.sel_eta, vc.e1, vc.e2, vc.kbits
    w0, z_r, k2, log_zen = lk.w0, lk.z_r, lk.k2, lk.log_zen
    w0sq = w0 * w0
    for i in range(n_sel):
        x = sel_rng[i] / z_r
        e1[i] = -k2 / (w0sq * (1.0 + x * x))
        e2[i] = log_zen / sel_cz[i]
    _exp_inplace(e1, n_sel, kbits)
    _exp_inplace(e2, n_sel, kbits)
    for i in range(n_sel):
        sel_eta[i] = (1.0 - e1[i]) * e2[i]


_RING_EPS = 1e-9  # pseudo-bearing gap below which the exact bearings decide
# Optimal sorting networks for 4, 5 and 6 keys (Knuth, TAOCP 5.3.4): the
# compare-exchanges of n keys are rows _NET_START[n] .. _NET_START[n + 1] - 1.
_NET = np.array([(0, 1), (2, 3), (0, 2), (1, 3), (1, 2),
                 (0, 1), (3, 4), (2, 4), (2, 3), (0, 3), (0, 2), (1, 4), (1, 3), (1, 2),
                 (1, 2), (4, 5), (0, 2), (3, 5), (0, 1), (3, 4), (2, 5), (0, 3), (1, 4), (2, 4), (1, 3), (2, 3)],
                np.int64)
_NET_START = np.array([0, 0, 0, 0, 0, 5, 14, 26], np.int64)


@njit(cache=True, inline="always")
def _reference_bearing(st_deg, h, g):
    # earth.initial_bearing_rad operation for operation (MODEL.md s6), wrapped to [0, 2pi)
    d2r = math.pi / 180.0
    p1 = st_deg[h, 0] * d2r
    p2 = st_deg[g, 0] * d2r
    dl = (st_deg[g, 1] - st_deg[h, 1]) * d2r
    y = math.sin(dl) * math.cos(p2)
    x = math.cos(p1) * math.sin(p2) - math.sin(p1) * math.cos(p2) * math.cos(dl)
    b = math.atan2(y, x)
    if b < 0.0:
        b += 2.0 * math.pi
    if b >= 2.0 * math.pi:
        b = 0.0
    return b


@njit(cache=True, inline="always")
def _pseudo_bearing_key(y, x):
    # a key with the order of atan2(y, x) as a bearing on [0, 2pi) (0 at
    # north, increasing eastwards; 0 for coincident points), without the atan2
    d = abs(x) + abs(y)
    a = x / d if d > 0.0 else 1.0
    return 1.0 - a if y >= 0.0 else 3.0 + a


@njit(cache=True)
def _mpc_rings(n_act, st, vc):
    # Pass 2a (MODEL.md s6): the MPC ring of every service set, the members
    # after the hub by initial bearing from the hub (ties by id), as positions
    # in the set: ring_ord[s * stride:][:m - 1]. With 2 or 3 of them every
    # order gives the same edges, so rings are only ordered from 4 on.
    # Bearings between stations never change: a satellite whose service set
    # (the same stations in the same order) is the one its ring was cached
    # for keeps that ring.
    st_trig, st_lon, st_deg = st.trig, st.lon, st.deg
    act_sat, act_off, sel_id = vc.act_sat, vc.act_off, vc.sel_id
    ring_key, ring_id, ring_pos = vc.ring_key, vc.ring_id, vc.ring_pos
    ring_m, ring_ids, ring_ord, stride = vc.ring_m, vc.ring_ids, vc.ring_ord, vc.stride
    for j in range(n_act):
        s = act_sat[j]
        o = act_off[j]
        m = act_off[j + 1] - o
        nr = m - 1
        if nr < 4:
            continue
        cb = s * stride
        same = ring_m[s] == m
        if same:
            for i in range(m):
                if ring_ids[cb + i] != sel_id[o + i]:
                    same = False
                    break
        if same:
            continue
        hub = sel_id[o]
        s1 = st_trig[hub, 0]
        c1 = st_trig[hub, 1]
        sl1 = st_trig[hub, 2]
        cl1 = st_trig[hub, 3]
        lon1 = st_lon[hub]
        for i in range(nr):
            p = o + 1 + i
            g = sel_id[p]
            s2 = st_trig[g, 0]
            c2 = st_trig[g, 1]
            if st_lon[g] == lon1:
                sdl = 0.0
                cdl = 1.0
            else:
                sdl = st_trig[g, 2] * cl1 - st_trig[g, 3] * sl1
                cdl = st_trig[g, 3] * cl1 + st_trig[g, 2] * sl1
            # initial great-circle bearing atan2(y, x), by its key
            ring_key[i] = _pseudo_bearing_key(sdl * c2, c1 * s2 - s1 * c2 * cdl)
            ring_id[i] = g
            ring_pos[i] = p
        if nr <= 6:
            # optimal sorting networks, branch-free compare-exchanges
            for c in range(_NET_START[nr], _NET_START[nr + 1]):
                ia = _NET[c, 0]
                ib = _NET[c, 1]
                ka = ring_key[ia]
                kb = ring_key[ib]
                ga = ring_id[ia]
                gb = ring_id[ib]
                pa = ring_pos[ia]
                pb = ring_pos[ib]
                sw = (kb < ka) | ((kb == ka) & (gb < ga))
                ring_key[ia] = kb if sw else ka
                ring_key[ib] = ka if sw else kb
                ring_id[ia] = gb if sw else ga
                ring_id[ib] = ga if sw else gb
                ring_pos[ia] = pb if sw else pa
                ring_pos[ib] = pa if sw else pb
        else:
            for i in range(1, nr):
                k = i
                while k > 0 and (ring_key[k] < ring_key[k - 1] or (
                        ring_key[k] == ring_key[k - 1] and ring_id[k] < ring_id[k - 1])):
                    ring_key[k], ring_key[k - 1] = ring_key[k - 1], ring_key[k]
                    ring_id[k], ring_id[k - 1] = ring_id[k - 1], ring_id[k]
                    ring_pos[k], ring_pos[k - 1] = ring_pos[k - 1], ring_pos[k]
                    k -= 1
        # Keys this close may hide a bearing tie or a wrap at 0 that the
        # reference's rounding decides: then order this ring by the reference
        # bearings themselves (collinear stations: common meridians, poles).
        near = ring_key[0] <= _RING_EPS or ring_key[nr - 1] >= 4.0 - _RING_EPS
        for i in range(nr - 1):
            near |= ring_key[i + 1] - ring_key[i] <= _RING_EPS
        if near:
            for i in range(nr):
                p = o + 1 + i
                ring_key[i] = _reference_bearing(st_deg, hub, sel_id[p])
                ring_pos[i] = p
                k = i
                while k > 0 and (ring_key[k] < ring_key[k - 1] or (
                        ring_key[k] == ring_key[k - 1] and sel_id[ring_pos[k]] < sel_id[ring_pos[k - 1]])):
                    ring_key[k], ring_key[k - 1] = ring_key[k - 1], ring_key[k]
                    ring_pos[k], ring_pos[k - 1] = ring_pos[k - 1], ring_pos[k]
                    k -= 1
        ring_m[s] = m
        for i in range(m):
            ring_ids[cb + i] = sel_id[o + i]
        for i in range(nr):
            ring_ord[cb + i] = ring_pos[i] - o


@njit(cache=True)
def _pairs(n_act, n_st, vc, lk, eb):
    # Pass 2b (MODEL.md s5-s6): each satellite's feasible BPC or MPC pairs
    # (MPC rings from _mpc_rings), merged into the hash table; returns the
    # number of distinct edges.
    act_sat, act_off, sel_id, sel_eta = vc.act_sat, vc.act_off, vc.sel_id, vc.sel_eta
    ring_pos, ring_ord, stride = vc.ring_pos, vc.ring_ord, vc.stride
    policy, source_rate, min_rate = lk.policy, lk.source_rate, lk.min_rate
    slots, u_slot, u_a, u_b, u_s, u_r = eb.slots, eb.u_slot, eb.u_a, eb.u_b, eb.u_s, eb.u_r
    pair_a, pair_b, pair_r, counters, state = eb.pair_a, eb.pair_b, eb.pair_r, eb.counters, eb.state
    max_bits = eb.hash_bits
    bits = state[0]
    mask = (np.int64(1) << bits) - 1
    shift = 64 - bits
    n_out = 0
    n_raw = 0
    for j in range(n_act):
        s = act_sat[j]
        o = act_off[j]
        m = act_off[j + 1] - o
        npair = 0
        if policy == POLICY_BPC:  # every pair of the service set
            for i in range(m):
                for k in range(i + 1, m):
                    rate = source_rate * (sel_eta[o + i] * sel_eta[o + k])
                    if rate >= min_rate:  # M5: R_ij >= R_min
                        pair_a[npair] = sel_id[o + i]
                        pair_b[npair] = sel_id[o + k]
                        pair_r[npair] = rate
                        npair += 1
        else:
            # MPC hub-spoke-ring: spokes from the hub (first member) ...
            hub = sel_id[o]
            for i in range(1, m):
                rate = source_rate * (sel_eta[o] * sel_eta[o + i])
                if rate >= min_rate:
                    pair_a[npair] = hub
                    pair_b[npair] = sel_id[o + i]
                    pair_r[npair] = rate
                    npair += 1
            # ... and the ring of the others (one edge for two of them)
            nr = m - 1
            if nr >= 2:
                if nr >= 4:
                    cb = s * stride
                    for i in range(nr):
                        ring_pos[i] = o + ring_ord[cb + i]
                else:
                    for i in range(nr):
                        ring_pos[i] = o + 1 + i
                n_ring = nr if nr >= 3 else 1
                for i in range(n_ring):
                    p = ring_pos[i]
                    q = ring_pos[(i + 1) % nr]
                    rate = source_rate * (sel_eta[p] * sel_eta[q])
                    if rate >= min_rate:
                        pair_a[npair] = sel_id[p]
                        pair_b[npair] = sel_id[q]
                        pair_r[npair] = rate
                        npair += 1
        n_raw += npair
        # Max rate over serving satellites (open addressing, linear probing);
        # satellites come in index order, so a tie keeps the lower index
        # (MODEL.md s6), rates within 1e-12 counting as tied: mirror-image
        # satellites serve some pairs at the same rate up to rounding.
        # Written out here, not in a helper: a call would pay NRT reference
        # counting on the arrays for every edge.
        for q in range(npair):
            a = pair_a[q]
            b = pair_b[q]
            if a > b:
                a, b = b, a
            key = np.int64(a) * n_st + b
            kk = (key + 1) << 32
            h = ((key * _HASH_MUL) >> shift) & mask
            rate = pair_r[q]
            while True:
                v = slots[h]
                if (v ^ kk) >> 32 == 0:
                    i = v & 0xFFFFFFFF
                    if rate > u_r[i] * _TIE_REL:
                        u_r[i] = rate
                        u_s[i] = s
                    break
                if v == 0:
                    slots[h] = kk | n_out
                    u_slot[n_out] = h
                    u_a[n_out] = a
                    u_b[n_out] = b
                    u_s[n_out] = s
                    u_r[n_out] = rate
                    n_out += 1
                    if 2 * n_out > mask and bits < max_bits:
                        # double the live table and rehash what it holds
                        for i in range(n_out):
                            slots[u_slot[i]] = 0
                        bits += 1
                        state[0] = bits
                        mask = (np.int64(1) << bits) - 1
                        shift = 64 - bits
                        for i in range(n_out):
                            k2_ = np.int64(u_a[i]) * n_st + u_b[i]
                            h2 = ((k2_ * _HASH_MUL) >> shift) & mask
                            while slots[h2] != 0:
                                h2 = (h2 + 1) & mask
                            slots[h2] = ((k2_ + 1) << 32) | i
                            u_slot[i] = h2
                    break
                h = (h + 1) & mask
    counters[C_RAW_EDGES] += n_raw
    return n_out


@njit(cache=True)
def _sort_edges(n, n_st, eb):
    # Pass 3: empty the hash slots, then the distinct edges into (a, b) order
    # by a two-pass counting sort (by b, then stably by a), O(n + N).
    slots, u_slot, u_a, u_b, u_s, u_r = eb.slots, eb.u_slot, eb.u_a, eb.u_b, eb.u_s, eb.u_r
    tmp_a, tmp_b, tmp_s, tmp_r, count_a, count_b = eb.tmp_a, eb.tmp_b, eb.tmp_s, eb.tmp_r, eb.count_a, eb.count_b
    out_a, out_b, out_s, out_r = eb.out_a, eb.out_b, eb.out_s, eb.out_r
    for i in range(n):
        slots[u_slot[i]] = 0
    for g in range(n_st + 1):
        count_a[g] = 0
        count_b[g] = 0
    for i in range(n):
        count_a[u_a[i] + 1] += 1
        count_b[u_b[i] + 1] += 1
    for g in range(n_st):
        count_a[g + 1] += count_a[g]
        count_b[g + 1] += count_b[g]
    for i in range(n):
        b = u_b[i]
        p = count_b[b]
        count_b[b] = p + 1
        tmp_a[p] = u_a[i]
        tmp_b[p] = b
        tmp_s[p] = u_s[i]
        tmp_r[p] = u_r[i]
    for i in range(n):
        a = tmp_a[i]
        p = count_a[a]
        count_a[a] = p + 1
        out_a[p] = a
        out_b[p] = tmp_b[i]
        out_s[p] = tmp_s[i]
        out_r[p] = tmp_r[i]


@njit(cache=True)
def _epoch_edges(sat, st, vc, lk, eb):
    counters = eb.counters
    n_act = _service_sets(sat, st, vc, lk, counters)
    if n_act < 0:
        return n_act
    n_st = st.trig.shape[0]
    _etas(vc.act_off[n_act], vc, lk)
    if lk.policy != POLICY_BPC:
        _mpc_rings(n_act, st, vc)
    n = _pairs(n_act, n_st, vc, lk, eb)
    _sort_edges(n, n_st, eb)
    counters[C_EPOCHS] += 1
    counters[C_EDGES] += n
    return n


def service_edges(sat_ecef_m, stations, cache, buffers, link_params):
    """Edge list of one epoch (MODEL.md s5-s6), fast path.

    Parameters
    ----------
    sat_ecef_m : (n_sat, 3) float64 C-contiguous array
        Satellite ECEF positions, m (n_sat == ``cache.n_sat == buffers.n_sat``).
    stations : StationTables
    cache : VisibilityCache
    buffers : EdgeBuffers
    link_params : tuple
        :func:`link_args` of the link model and service policy.

    Returns
    -------
    int
        The number n of unique edges, written to ``buffers.out_a[:n]``,
        ``out_b``, ``out_s`` (serving satellite) and ``out_r`` (rate, 1/s),
        sorted by (a, b) with a < b; or :data:`STATUS_CANDIDATES_FULL` when
        ``cache`` must grow (then call again with the grown one).
    """
    return _epoch_edges(sat_ecef_m, stations.args(), cache.args(), link_params, buffers.args())


def service_edges_tuples(sat_ecef_m, st, vc, lk, eb):
    """:func:`service_edges` on prebuilt ``args()`` bundles (saves assembling them per call)."""
    return _epoch_edges(sat_ecef_m, st, vc, lk, eb)


def visible_pairs(sat_ecef_m, stations, cache, link_params):
    """All visible (satellite, station) pairs of one epoch (MODEL.md s5), fast path.

    Parameters
    ----------
    sat_ecef_m : (n_sat, 3) float64 C-contiguous array
        Satellite positions, m.
    stations : StationTables
    cache : VisibilityCache
        Built with ``terminals=None``.
    link_params : tuple
        :func:`link_args` with ``terminals`` >= the cache capacity and
        ``min_visible=1``.

    Returns
    -------
    (sat_idx, station_idx, range_m, cos_zenith) or None
        As :func:`satqnet_core.link.visible_pairs_dense` (sorted by satellite,
        range, station); None when ``cache`` must grow.
    """
    counters = np.zeros(8, np.int64)
    n_act = _service_sets(sat_ecef_m, stations.args(), cache.args(), link_params, counters)
    if n_act < 0:
        return None
    off = cache.act_off[:n_act + 1]
    n = int(off[-1])
    sat_idx = np.repeat(cache.act_sat[:n_act], np.diff(off)).astype(np.int32)
    return sat_idx, cache.sel_id[:n].copy(), cache.sel_rng[:n].copy(), cache.sel_cz[:n].copy()


@njit(cache=True)
def rate_sum(rate_hz, n):
    """Sum of the first n rates in order (E_k, MODEL.md s7).

    A plain left-to-right sum, used by both the per-epoch and the fused
    path so that E_k and S_k agree to the bit.
    """
    e = 0.0
    for i in range(n):
        e += rate_hz[i]
    return e


@njit(cache=True, inline="always")
def _find(parent, x):
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


@njit(cache=True)
def component_labels(n, a, b, out):
    """Component label of every station into ``out``: the smallest station index of its component.

    Union-find over the edges (a[i], b[i]) with the smaller root kept as the
    root, so each root is its component's smallest index; O(N + E alpha(N)).
    ``out`` (N,) int64 doubles as the parent array.
    """
    for i in range(n):
        out[i] = i
    for i in range(a.shape[0]):
        ra = _find(out, a[i])
        rb = _find(out, b[i])
        if ra < rb:
            out[rb] = ra
        elif rb < ra:
            out[ra] = rb
    for i in range(n):
        out[i] = out[out[i]]  # roots precede their members: one hop suffices after the pass in index order
    return out


@njit(cache=True)
def forest_push(j, ea, eb, ne, fa, fb, fw, nf, st_cities, parent, size, cities,
                na, nb, nw, rec_w, rec_p, rec_l):
    """One epoch of the forward maximum-spanning-forest tracker, in place.

    Kruskal in decreasing weight over E_j (the first ``ne`` edges of ea/eb,
    weight j, processed first) and the previous forest (the first ``nf`` of
    fa/fb/fw, sorted by decreasing weight). The new forest goes to na/nb/nw
    (capacity >= min(ne + nf, N - 1)) and the records to rec_* (capacity
    >= nf + 1).

    Returns
    -------
    k, nrec : int
        Size of the new forest and number of records. After each weight
        group w (decreasing) record i holds the connected city pairs and
        the largest component size of the union graph over epochs [w, j];
        ``rec_w[0] == j`` (the instantaneous graph).
    """
    n = parent.shape[0]
    pairs = np.int64(0)
    for g in range(n):
        parent[g] = g
        size[g] = 1
        c = st_cities[g]
        cities[g] = c
        pairs += np.int64(c) * (c - 1) // 2
    lcc = np.int64(1 if n > 0 else 0)
    rec_w[0] = j
    rec_p[0] = pairs
    rec_l[0] = lcc
    nrec = 1
    k = 0
    for i in range(ne + nf):
        if i < ne:
            a = ea[i]
            b = eb[i]
            w = j
        else:
            a = fa[i - ne]
            b = fb[i - ne]
            w = fw[i - ne]
        if w != rec_w[nrec - 1]:
            rec_w[nrec] = w
            nrec += 1
        # Kruskal step: an edge joining two components (union by size) goes to the new forest
        ra = _find(parent, a)
        rb = _find(parent, b)
        if ra != rb:
            pairs += np.int64(cities[ra]) * cities[rb]
            if size[ra] < size[rb]:
                ra, rb = rb, ra
            parent[rb] = ra
            size[ra] += size[rb]
            cities[ra] += cities[rb]
            if size[ra] > lcc:
                lcc = size[ra]
            na[k] = a
            nb[k] = b
            nw[k] = w
            k += 1
        rec_p[nrec - 1] = pairs
        rec_l[nrec - 1] = lcc
    return k, nrec


@njit(cache=True)
def forest_step(j, ea, eb, fa, fb, fw, st_cities, parent, size, cities):
    """One epoch of the forward maximum-spanning-forest tracker.

    Kruskal in decreasing weight over E_j (weight j, processed first) and the
    previous forest (already sorted by decreasing weight); see
    :func:`forest_push`, which this allocates for.

    Returns
    -------
    na, nb, nw : int32/int32/int64 arrays
        The new forest, sorted by decreasing weight.
    rec_w, rec_pairs, rec_lcc : arrays
        After each weight group w (decreasing), the connected city pairs and
        the largest component size of the union graph over epochs [w, j].
        ``rec_w[0] == j`` (the instantaneous graph).
    """
    n = parent.shape[0]
    m = min(ea.shape[0] + fa.shape[0], max(n - 1, 0))
    na = np.empty(m, np.int32)
    nb = np.empty(m, np.int32)
    nw = np.empty(m, np.int64)
    rec_w = np.empty(fa.shape[0] + 1, np.int64)
    rec_p = np.empty(fa.shape[0] + 1, np.int64)
    rec_l = np.empty(fa.shape[0] + 1, np.int64)
    k, nrec = forest_push(j, ea, eb, ea.shape[0], fa, fb, fw, fa.shape[0], st_cities, parent, size, cities,
                          na, nb, nw, rec_w, rec_p, rec_l)
    return na[:k], nb[:k], nw[:k], rec_w[:nrec], rec_p[:nrec], rec_l[:nrec]


@njit(cache=True, inline="always")
def _state_at(rec_w, nrec, s):
    # index of the last record with weight >= s (records are sorted decreasing)
    lo = 0
    hi = nrec - 1
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if rec_w[mid] >= s:
            lo = mid
        else:
            hi = mid - 1
    return lo


@njit(cache=True)
def _fill_windows(j, n_epochs, win_n, rec_w, rec_p, rec_l, nrec, win_pairs, win_lcc):
    last = j == n_epochs - 1
    for w in range(win_n.shape[0]):
        n = win_n[w]
        k0 = j - n + 1
        if last:
            lo = k0 if k0 > 0 else 0
            hi = j
        else:
            lo = k0
            hi = k0
        if hi < 0:
            continue
        if lo < 0:
            lo = 0
        for k in range(lo, hi + 1):
            i = _state_at(rec_w, nrec, k)
            win_pairs[w, k] = rec_p[i]
            win_lcc[w, k] = rec_l[i]


@njit(cache=True)
def fill_windows(j, n_epochs, win_n, rec_w, rec_p, rec_l, win_pairs, win_lcc):
    """Write the window values that become final at epoch j.

    Window n starting at k = j-n+1 is final now; at the last epoch the
    windows clipped at the trace end (k > K-n) are written too (MODEL.md s7).
    O(n_windows log N) per epoch, whatever the window lengths.
    """
    _fill_windows(j, n_epochs, win_n, rec_w, rec_p, rec_l, rec_w.shape[0], win_pairs, win_lcc)


@njit(cache=True)
def _fill_accumulation(j, rec_w, rec_p, rec_l, nrec, need_pairs, need_lcc, ptr, accum):
    n_city = need_pairs.shape[0]
    for r in range(n_city + need_lcc.shape[0]):
        vals = rec_p if r < n_city else rec_l
        need = need_pairs[r] if r < n_city else need_lcc[r - n_city]
        # the records only gain edges, so vals is non-decreasing: bisect for the first that meets need
        if vals[nrec - 1] < need:
            continue
        lo = 0
        hi = nrec - 1
        while lo < hi:
            mid = (lo + hi) // 2
            if vals[mid] >= need:
                hi = mid
            else:
                lo = mid + 1
        s_star = rec_w[lo]
        for k in range(ptr[r], s_star + 1):
            accum[r, k] = j - k
        if s_star + 1 > ptr[r]:
            ptr[r] = s_star + 1


@njit(cache=True)
def fill_accumulation(j, rec_w, rec_p, rec_l, need_pairs, need_lcc, ptr, accum):
    """Accumulation times A_k (in epochs) that become known at epoch j.

    For each (criterion, threshold) row r, s*(j) is the latest start whose
    union [s*, j] meets the requirement; every k in [ptr[r], s*(j)] first
    meets it at j, so A_k = j - k (MODEL.md s8). Rows: thresholds of the city
    criterion first (``need_pairs``), then those of lcc (``need_lcc``).
    """
    _fill_accumulation(j, rec_w, rec_p, rec_l, rec_w.shape[0], need_pairs, need_lcc, ptr, accum)


@njit(cache=True)
def run_block(k0, k1, step_s, use_orbit, orbit, pos, pos_block, st, vc, lk, eb, fs, tr):
    """Epochs k0..k1-1 of the batch engine in one call (MODEL.md s2, s5-s8).

    Per epoch: positions (propagated into ``pos`` when ``use_orbit``, else
    ``pos_block[k - k0]``), the service edges (:func:`service_edges`), E_k,
    S_k and |E_k| (:func:`rate_sum`), then the window forest
    (:func:`forest_push`, :func:`fill_windows`, :func:`fill_accumulation`),
    the same compiled functions as the per-epoch path.

    Parameters
    ----------
    k0, k1 : int
        Epochs to run; ``pos_block`` starts at k0.
    step_s : float
        dt, s.
    use_orbit : bool
    orbit : OrbitArgs
    pos : (n_sat, 3) float64 array
        Scratch for the propagated positions.
    pos_block : (k1 - k0, n_sat, 3) float64 array
        Given positions, m (read only without ``use_orbit``).
    st, vc, lk, eb : StationArgs, CacheArgs, LinkArgs, EdgeArgs
        As for :func:`service_edges`.
    fs : ForestArgs
        Forest state: the current forest fa, fb, fw (its size in ``nf[0]``),
        scratch na, nb, nw, the union-find arrays, the weight records, the
        windows in epochs, the thresholds' needs, the accumulation pointers.
    tr : TraceArgs
        Outputs indexed by epoch.

    Returns
    -------
    k, status : int
        ``(k1, 0)`` when done; otherwise the epoch k that was not started
        and a negative status (a buffer to grow).
    """
    fa, fb, fw, nf_arr, na, nb, nw = fs.fa, fs.fb, fs.fw, fs.nf, fs.na, fs.nb, fs.nw
    st_cities, parent, size, cities = fs.st_cities, fs.parent, fs.size, fs.cities
    rec_w, rec_p, rec_l, win_n, ptr, n_epochs = fs.rec_w, fs.rec_p, fs.rec_l, fs.win_n, fs.ptr, fs.n_epochs
    need_pairs, need_lcc = fs.need_pairs, fs.need_lcc
    S, E, n_edges, inst_pairs, inst_lcc = tr.S, tr.E, tr.n_edges, tr.inst_pairs, tr.inst_lcc
    win_pairs, win_lcc, accum = tr.win_pairs, tr.win_lcc, tr.accum
    out_a, out_b, out_r = eb.out_a, eb.out_b, eb.out_r
    for k in range(k0, k1):
        if use_orbit:
            _propagate_epoch(k * step_s, orbit, pos)
            n = _epoch_edges(pos, st, vc, lk, eb)
        else:
            n = _epoch_edges(pos_block[k - k0], st, vc, lk, eb)
        if n < 0:
            return k, n
        e = rate_sum(out_r, n)
        E[k] = e
        S[k] = e / n if n else 0.0  # M7: S_k = 0 when E_k is empty
        n_edges[k] = n
        nf = nf_arr[0]
        kf, nrec = forest_push(k, out_a, out_b, n, fa, fb, fw, nf, st_cities, parent, size, cities,
                               na, nb, nw, rec_w, rec_p, rec_l)
        for i in range(kf):
            fa[i] = na[i]
            fb[i] = nb[i]
            fw[i] = nw[i]
        nf_arr[0] = kf
        inst_pairs[k] = rec_p[0]
        inst_lcc[k] = rec_l[0]
        _fill_windows(k, n_epochs, win_n, rec_w, rec_p, rec_l, nrec, win_pairs, win_lcc)
        _fill_accumulation(k, rec_w, rec_p, rec_l, nrec, need_pairs, need_lcc, ptr, accum)
    return k1, 0


@njit(cache=True, nogil=True)
def edges_block(k0, k1, step_s, use_orbit, orbit, pos, pos_block, st, vc, lk, eb, e_off, e_a, e_b, e_r):
    """Service edges of epochs k0..k1-1 into one block's arrays, without the GIL.

    The first half of :func:`run_block` (positions and :func:`service_edges`
    per epoch), for a worker thread of the threaded batch engine: epoch
    ``k0 + i`` gets the edges ``e_off[i]:e_off[i + 1]`` of ``e_a, e_b``
    (stations, sorted by (a, b)) and ``e_r`` (rates, 1/s). ``e_off[0]`` is
    set by the caller (0 for a fresh block; kept when resuming).

    The state in ``vc`` / ``eb`` (candidate lists, heads, rings, hash size)
    only changes the speed, so any split of the epochs over threads, each
    with its own state, gives the same edges (tests/test_perf_equivalence.py).

    Returns
    -------
    k, status : int
        ``(k1, 0)`` when done; otherwise the first epoch not done and
        :data:`STATUS_CANDIDATES_FULL` or :data:`STATUS_EDGES_FULL`.
    """
    out_a, out_b, out_r = eb.out_a, eb.out_b, eb.out_r
    cap = e_a.shape[0]
    for k in range(k0, k1):
        if use_orbit:
            _propagate_epoch(k * step_s, orbit, pos)
            n = _epoch_edges(pos, st, vc, lk, eb)
        else:
            n = _epoch_edges(pos_block[k - k0], st, vc, lk, eb)
        if n < 0:
            return k, n
        o = e_off[k - k0]
        if o + n > cap:
            return k, STATUS_EDGES_FULL
        for i in range(n):
            e_a[o + i] = out_a[i]
            e_b[o + i] = out_b[i]
            e_r[o + i] = out_r[i]
        e_off[k - k0 + 1] = o + n
    return k1, 0


@njit(cache=True, nogil=True)
def forest_block(k0, k1, e_off, e_a, e_b, e_r, fs, tr):
    """The second half of :func:`run_block` over a block from :func:`edges_block`, without the GIL.

    E_k, S_k and |E_k| (:func:`rate_sum`), the window forest
    (:func:`forest_push`, :func:`fill_windows`, :func:`fill_accumulation`)
    for epochs k0..k1-1 in order: the same compiled functions on the same
    edges as :func:`run_block`, so the same trace to the bit.
    """
    fa, fb, fw, nf_arr, na, nb, nw = fs.fa, fs.fb, fs.fw, fs.nf, fs.na, fs.nb, fs.nw
    st_cities, parent, size, cities = fs.st_cities, fs.parent, fs.size, fs.cities
    rec_w, rec_p, rec_l, win_n, ptr, n_epochs = fs.rec_w, fs.rec_p, fs.rec_l, fs.win_n, fs.ptr, fs.n_epochs
    need_pairs, need_lcc = fs.need_pairs, fs.need_lcc
    S, E, n_edges, inst_pairs, inst_lcc = tr.S, tr.E, tr.n_edges, tr.inst_pairs, tr.inst_lcc
    win_pairs, win_lcc, accum = tr.win_pairs, tr.win_lcc, tr.accum
    for k in range(k0, k1):
        o = e_off[k - k0]
        n = e_off[k - k0 + 1] - o
        e = rate_sum(e_r[o:], n)
        E[k] = e
        S[k] = e / n if n else 0.0  # M7: S_k = 0 when E_k is empty
        n_edges[k] = n
        nf = nf_arr[0]
        kf, nrec = forest_push(k, e_a[o:], e_b[o:], n, fa, fb, fw, nf, st_cities, parent, size, cities,
                               na, nb, nw, rec_w, rec_p, rec_l)
        for i in range(kf):
            fa[i] = na[i]
            fb[i] = nb[i]
            fw[i] = nw[i]
        nf_arr[0] = kf
        inst_pairs[k] = rec_p[0]
        inst_lcc[k] = rec_l[0]
        _fill_windows(k, n_epochs, win_n, rec_w, rec_p, rec_l, nrec, win_pairs, win_lcc)
        _fill_accumulation(k, rec_w, rec_p, rec_l, nrec, need_pairs, need_lcc, ptr, accum)


@njit(cache=True)
def visible_block(k0, k1, step_s, use_orbit, orbit, pos, pos_block, st, vc, lk, counters,
                  b_act, b_sat, b_off, b_id, b_rng, b_cz):
    """Every visible pair of epochs k0..k1-1, sorted per satellite, into one block's arrays (sweep fusion).

    Pass 1 of the edge kernel on a cache built with ``terminals=None`` and
    :func:`link_args` ``terminals`` >= its capacity, ``min_visible=1``: for
    each satellite every visible station sorted by (range, station id),
    as :func:`visible_pairs` lists them. Epoch ``k0 + i`` has the listed
    satellites ``b_act[i]:b_act[i + 1]``; listed satellite j is ``b_sat[j]``
    with stations ``b_off[j]:b_off[j + 1]`` of ``b_id`` (ids), ``b_rng``
    (ranges, m) and ``b_cz`` (cos z). ``b_act[0]`` and ``b_off[b_act[0]]``
    are set by the caller (0 for a fresh block; kept when resuming).

    Returns
    -------
    k, status : int
        ``(k1, 0)``, or the first epoch not done and
        :data:`STATUS_CANDIDATES_FULL` / :data:`STATUS_EDGES_FULL` (grow
        the cache / the block arrays and resume at k).
    """
    act_sat, act_off, sel_id, sel_rng, sel_cz = vc.act_sat, vc.act_off, vc.sel_id, vc.sel_rng, vc.sel_cz
    cap_act = b_sat.shape[0]
    cap_sel = b_id.shape[0]
    for k in range(k0, k1):
        if use_orbit:
            _propagate_epoch(k * step_s, orbit, pos)
            n = _service_sets(pos, st, vc, lk, counters)
        else:
            n = _service_sets(pos_block[k - k0], st, vc, lk, counters)
        if n < 0:
            return k, n
        a0 = b_act[k - k0]
        o0 = b_off[a0]
        m = act_off[n]
        if a0 + n + 1 > cap_act or o0 + m > cap_sel:
            return k, STATUS_EDGES_FULL
        for j in range(n):
            b_sat[a0 + j] = act_sat[j]
            b_off[a0 + j + 1] = o0 + act_off[j + 1]
        for i in range(m):
            b_id[o0 + i] = sel_id[i]
            b_rng[o0 + i] = sel_rng[i]
            b_cz[o0 + i] = sel_cz[i]
        b_act[k - k0 + 1] = a0 + n
    return k1, 0


@njit(cache=True)
def _sets_from_visible(j0, j1, st, b_sat, b_off, b_id, b_rng, b_cz, vc, lk):
    # The service sets _service_sets would pick, from the sorted visible
    # lists of visible_block (listed satellites j0..j1-1): the same stations
    # in the same order with the same ranges and cos z.
    st_pack = st.pack
    act_sat, act_off, sel_id, sel_rng, sel_cz = vc.act_sat, vc.act_off, vc.sel_id, vc.sel_rng, vc.sel_cz
    top_key, top_id, top_pos = vc.top_key, vc.top_id, vc.top_pos
    terminals = lk.terminals
    hub_nearest = lk.hub_nearest
    min_vis = lk.min_visible
    n_act = 0
    off = 0
    for j in range(j0, j1):
        o = b_off[j]
        nv = b_off[j + 1] - o
        if nv < min_vis:
            continue
        if not hub_nearest:
            m = min(nv, terminals)
            for i in range(m):
                top_pos[i] = o + i
        else:
            hub = b_id[o]
            oh = 8 * hub
            top_key[0] = -2.0
            top_id[0] = hub
            top_pos[0] = o
            m = 1
            for i in range(o + 1, o + nv):
                gid = b_id[i]
                og = 8 * gid
                key = -(st_pack[oh + 3] * st_pack[og + 3] + st_pack[oh + 4] * st_pack[og + 4]
                        + st_pack[oh + 5] * st_pack[og + 5])
                if m == terminals and not (key < top_key[m - 1] - _TIE_EPS or (
                        key <= top_key[m - 1] + _TIE_EPS and gid < top_id[m - 1])):
                    continue
                if m < terminals:
                    m += 1
                jj = m - 1
                while jj > 1 and (key < top_key[jj - 1] - _TIE_EPS or (
                        key <= top_key[jj - 1] + _TIE_EPS and gid < top_id[jj - 1])):
                    top_key[jj] = top_key[jj - 1]
                    top_id[jj] = top_id[jj - 1]
                    top_pos[jj] = top_pos[jj - 1]
                    jj -= 1
                top_key[jj] = key
                top_id[jj] = gid
                top_pos[jj] = i
        act_sat[n_act] = b_sat[j]
        act_off[n_act] = off
        for i in range(m):
            p = top_pos[i]
            sel_id[off + i] = b_id[p]
            sel_rng[off + i] = b_rng[p]
            sel_cz[off + i] = b_cz[p]
        off += m
        n_act += 1
    act_off[n_act] = off
    return n_act


@njit(cache=True)
def variant_edges_block(k0, k1, st, b_act, b_sat, b_off, b_id, b_rng, b_cz, vc, lk, eb, e_off, e_a, e_b, e_r):
    """One service variant's edges of epochs k0..k1-1 from :func:`visible_block`'s lists (sweep fusion).

    ``vc``, ``lk``, ``eb`` are the variant's own cache (service sets, MPC
    rings), link arguments and edge buffers; the edges of each epoch equal
    :func:`service_edges` of its positions with the variant's parameters.
    Output as :func:`edges_block` (``e_off[0]`` set by the caller).

    Returns
    -------
    k, status : int
        ``(k1, 0)``, or the first epoch not done and :data:`STATUS_EDGES_FULL`.
    """
    counters = eb.counters
    out_a, out_b, out_r = eb.out_a, eb.out_b, eb.out_r
    n_st = st.trig.shape[0]
    cap = e_a.shape[0]
    for k in range(k0, k1):
        n_act = _sets_from_visible(b_act[k - k0], b_act[k - k0 + 1], st, b_sat, b_off, b_id, b_rng, b_cz, vc, lk)
        _etas(vc.act_off[n_act], vc, lk)
        if lk.policy != POLICY_BPC:
            _mpc_rings(n_act, st, vc)
        n = _pairs(n_act, n_st, vc, lk, eb)
        _sort_edges(n, n_st, eb)
        o = e_off[k - k0]
        if o + n > cap:
            return k, STATUS_EDGES_FULL
        counters[C_EPOCHS] += 1
        counters[C_EDGES] += n
        for i in range(n):
            e_a[o + i] = out_a[i]
            e_b[o + i] = out_b[i]
            e_r[o + i] = out_r[i]
        e_off[k - k0 + 1] = o + n
    return k1, 0
