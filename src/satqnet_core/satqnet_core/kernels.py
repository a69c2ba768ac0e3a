"""Numba hot path: visibility, service edges and the window forest.

These kernels are the fast path of the per-epoch engine. Each one has a plain
reference implementation elsewhere (``link.visible_pairs_dense``,
``service.service_edges_reference``, ``graph`` with networkx) and the tests
assert that both give the same edges and the same metrics.

Cost per epoch:

- visibility: a uniform grid over station unit vectors; each satellite visits
  only the cells of its footprint cap's bounding box, so the cost is
  O(n_sat * (candidates per cap)), not O(n_sat * n_stations);
- service edges: O(n_sat * T^2) with a hash table for the max-rate dedup;
- window forest: O((|E_k| + N) alpha(N)) union-find work per epoch, whatever
  the number and length of the memory windows (see ``graph.WindowForest``).
"""

import math

import numpy as np
from numba import njit

__all__ = [
    "POLICY_BPC",
    "POLICY_MPC",
    "StationGrid",
    "build_station_grid",
    "service_edges",
    "forest_step",
    "fill_windows",
    "fill_accumulation",
]

POLICY_BPC = 0
POLICY_MPC = 1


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


@njit(cache=True)
def _bearing(lat1, lon1, lat2, lon2):
    # initial great-circle bearing from point 1 to point 2 in [0, 2pi) (M6 ring order)
    dl = lon2 - lon1
    y = math.sin(dl) * math.cos(lat2)
    x = math.cos(lat1) * math.sin(lat2) - math.sin(lat1) * math.cos(lat2) * math.cos(dl)
    b = math.atan2(y, x)
    if b < 0.0:
        b += 2.0 * math.pi
    if b >= 2.0 * math.pi:
        b -= 2.0 * math.pi
    return b


@njit(cache=True)
def _eta(range_m, cos_zenith, w0, z_r, a_r, eta_zen):
    # M5: Gaussian-beam geometric efficiency times atmospheric transmission
    w = w0 * math.sqrt(1.0 + (range_m / z_r) ** 2)
    eta_geo = 1.0 - math.exp(-2.0 * a_r * a_r / (w * w))
    return eta_geo * eta_zen ** (1.0 / cos_zenith)


@njit(cache=True)
def _add_edge(a, b, s, rate, n_st, h_key, h_idx, h_tag, tag, mask,
              out_a, out_b, out_s, out_r, n_out):
    if a > b:
        t = a
        a = b
        b = t
    key = np.int64(a) * n_st + b
    h = (key * np.int64(-7046029254386353131)) & mask  # Fibonacci hashing
    while True:
        if h_tag[h] != tag:
            h_tag[h] = tag
            h_key[h] = key
            h_idx[h] = n_out
            out_a[n_out] = a
            out_b[n_out] = b
            out_s[n_out] = s
            out_r[n_out] = rate
            return n_out + 1
        if h_key[h] == key:
            i = h_idx[h]
            if rate > out_r[i]:  # max over serving satellites; ties keep the lower index
                out_r[i] = rate
                out_s[i] = s
            return n_out
        h = (h + 1) & mask


@njit(cache=True)
def _service_edges(sat_ecef, st_ecef, st_unit, st_lat, st_lon,
                   g_cell, g_n, g_start, g_ids, cap_chord, cos_zmax,
                   policy, terminals, hub_nearest,
                   w0, z_r, a_r, eta_zen, source_rate, min_rate,
                   h_key, h_idx, h_tag, tag,
                   out_a, out_b, out_s, out_r):
    n_sat = sat_ecef.shape[0]
    n_st = st_ecef.shape[0]
    mask = h_key.shape[0] - 1
    cap = 64
    vis_id = np.empty(cap, np.int64)
    vis_rng = np.empty(cap, np.float64)
    vis_cz = np.empty(cap, np.float64)
    sel = np.empty(terminals, np.int64)
    sel_eta = np.empty(terminals, np.float64)
    ring_key = np.empty(terminals, np.float64)
    ring_id = np.empty(terminals, np.int64)
    n_out = 0
    for s in range(n_sat):
        sx = sat_ecef[s, 0]
        sy = sat_ecef[s, 1]
        sz = sat_ecef[s, 2]
        r = math.sqrt(sx * sx + sy * sy + sz * sz)
        ux = sx / r
        uy = sy / r
        uz = sz / r
        lo0 = max(0, int((ux - cap_chord + 1.0) / g_cell))
        hi0 = min(g_n - 1, int((ux + cap_chord + 1.0) / g_cell))
        lo1 = max(0, int((uy - cap_chord + 1.0) / g_cell))
        hi1 = min(g_n - 1, int((uy + cap_chord + 1.0) / g_cell))
        lo2 = max(0, int((uz - cap_chord + 1.0) / g_cell))
        hi2 = min(g_n - 1, int((uz + cap_chord + 1.0) / g_cell))
        nv = 0
        for ix in range(lo0, hi0 + 1):
            for iy in range(lo1, hi1 + 1):
                base = (ix * g_n + iy) * g_n
                for c in range(base + lo2, base + hi2 + 1):
                    for q in range(g_start[c], g_start[c + 1]):
                        g = g_ids[q]
                        dx = sx - st_ecef[g, 0]
                        dy = sy - st_ecef[g, 1]
                        dz = sz - st_ecef[g, 2]
                        rng = math.sqrt(dx * dx + dy * dy + dz * dz)
                        cz = (st_unit[g, 0] * dx + st_unit[g, 1] * dy + st_unit[g, 2] * dz) / rng
                        if cz >= cos_zmax:  # M5: zenith <= z_max
                            if nv == cap:
                                cap *= 2
                                t1 = np.empty(cap, np.int64)
                                t2 = np.empty(cap, np.float64)
                                t3 = np.empty(cap, np.float64)
                                t1[:nv] = vis_id[:nv]
                                t2[:nv] = vis_rng[:nv]
                                t3[:nv] = vis_cz[:nv]
                                vis_id = t1
                                vis_rng = t2
                                vis_cz = t3
                            vis_id[nv] = g
                            vis_rng[nv] = rng
                            vis_cz[nv] = cz
                            nv += 1
        if nv < 2:
            continue
        # M6: order visible stations by (slant range, station id)
        order_key = vis_rng[:nv].copy()
        order_id = np.arange(nv).astype(np.int64)
        for i in range(1, nv):
            k = order_key[i]
            p = order_id[i]
            j = i - 1
            while j >= 0 and (order_key[j] > k or (order_key[j] == k and vis_id[order_id[j]] > vis_id[p])):
                order_key[j + 1] = order_key[j]
                order_id[j + 1] = order_id[j]
                j -= 1
            order_key[j + 1] = k
            order_id[j + 1] = p
        m = terminals if nv > terminals else nv
        if not hub_nearest:
            for i in range(m):
                p = order_id[i]
                sel[i] = vis_id[p]
                sel_eta[i] = _eta(vis_rng[p], vis_cz[p], w0, z_r, a_r, eta_zen)
        else:
            hp = order_id[0]
            hub = vis_id[hp]
            # T-1 visible stations nearest to the hub (great circle = largest dot), ties by id
            key2 = np.empty(nv - 1, np.float64)
            pos2 = np.empty(nv - 1, np.int64)
            q = 0
            for i in range(nv):
                if i == hp:
                    continue
                g = vis_id[i]
                dot = (st_unit[hub, 0] * st_unit[g, 0] + st_unit[hub, 1] * st_unit[g, 1]
                       + st_unit[hub, 2] * st_unit[g, 2])
                key2[q] = -dot
                pos2[q] = i
                q += 1
            for i in range(1, q):
                k = key2[i]
                p = pos2[i]
                j = i - 1
                while j >= 0 and (key2[j] > k or (key2[j] == k and vis_id[pos2[j]] > vis_id[p])):
                    key2[j + 1] = key2[j]
                    pos2[j + 1] = pos2[j]
                    j -= 1
                key2[j + 1] = k
                pos2[j + 1] = p
            sel[0] = hub
            sel_eta[0] = _eta(vis_rng[hp], vis_cz[hp], w0, z_r, a_r, eta_zen)
            for i in range(1, m):
                p = pos2[i - 1]
                sel[i] = vis_id[p]
                sel_eta[i] = _eta(vis_rng[p], vis_cz[p], w0, z_r, a_r, eta_zen)
        if policy == 0:  # BPC: every pair of the service set
            for i in range(m):
                for j in range(i + 1, m):
                    rate = source_rate * (sel_eta[i] * sel_eta[j])
                    if rate >= min_rate:
                        n_out = _add_edge(sel[i], sel[j], s, rate, n_st, h_key, h_idx, h_tag, tag, mask,
                                          out_a, out_b, out_s, out_r, n_out)
        else:  # MPC hub-spoke-ring
            hub = sel[0]
            for i in range(1, m):
                rate = source_rate * (sel_eta[0] * sel_eta[i])
                if rate >= min_rate:
                    n_out = _add_edge(hub, sel[i], s, rate, n_st, h_key, h_idx, h_tag, tag, mask,
                                      out_a, out_b, out_s, out_r, n_out)
            nr = m - 1
            if nr >= 2:
                for i in range(nr):
                    g = sel[i + 1]
                    ring_key[i] = _bearing(st_lat[hub], st_lon[hub], st_lat[g], st_lon[g])
                    ring_id[i] = i + 1  # position in sel
                for i in range(1, nr):
                    k = ring_key[i]
                    p = ring_id[i]
                    j = i - 1
                    while j >= 0 and (ring_key[j] > k or (ring_key[j] == k and sel[ring_id[j]] > sel[p])):
                        ring_key[j + 1] = ring_key[j]
                        ring_id[j + 1] = ring_id[j]
                        j -= 1
                    ring_key[j + 1] = k
                    ring_id[j + 1] = p
                n_ring = nr if nr >= 3 else 1
                for i in range(n_ring):
                    p = ring_id[i]
                    q2 = ring_id[(i + 1) % nr]
                    rate = source_rate * (sel_eta[p] * sel_eta[q2])
                    if rate >= min_rate:
                        n_out = _add_edge(sel[p], sel[q2], s, rate, n_st, h_key, h_idx, h_tag, tag, mask,
                                          out_a, out_b, out_s, out_r, n_out)
    return n_out


class EdgeBuffers:
    """Reusable output and hash-table buffers for :func:`service_edges`."""

    def __init__(self, n_sat, terminals, policy):
        self.n_sat = int(n_sat)
        per_sat = terminals * (terminals - 1) // 2 if policy == POLICY_BPC else 2 * (terminals - 1)
        cap = max(16, n_sat * per_sat)
        self.out_a = np.empty(cap, np.int32)
        self.out_b = np.empty(cap, np.int32)
        self.out_s = np.empty(cap, np.int32)
        self.out_r = np.empty(cap, np.float64)
        hsize = 1 << int(math.ceil(math.log2(2 * cap)))
        self.h_key = np.empty(hsize, np.int64)
        self.h_idx = np.empty(hsize, np.int32)
        self.h_tag = np.zeros(hsize, np.int64)
        self.tag = 0


def service_edges(sat_ecef_m, stations, grid, cap_chord, link, policy, terminals, hub_nearest, buffers):
    """Edge list of one epoch (MODEL.md sections 5-6), fast path.

    Parameters
    ----------
    sat_ecef_m : (n_sat, 3) float64 array
        Satellite ECEF positions, metres.
    stations : object
        With ``ecef_m``, ``unit`` (N, 3) and ``lat_rad``, ``lon_rad`` (N,).
    grid : StationGrid
    cap_chord : float
        Unit-sphere chord of the footprint cap (a conservative pre-filter;
        the exact zenith test decides).
    link : LinkModel
    policy : int
        :data:`POLICY_BPC` or :data:`POLICY_MPC`.
    terminals : int
        T, the service-set size.
    hub_nearest : bool
        Use the ``hub_nearest`` neighbourhood.
    buffers : EdgeBuffers

    Returns
    -------
    a, b, sat : int32 arrays
        Unique station pairs (a < b) and the satellite giving the max rate,
        in order of first appearance (satellite order).
    rate_hz : float64 array
    """
    buffers.tag += 1
    z_r = math.pi * link.beam_waist_m ** 2 / link.wavelength_m
    n = _service_edges(np.ascontiguousarray(sat_ecef_m, dtype=np.float64),
                       stations.ecef_m, stations.unit, stations.lat_rad, stations.lon_rad,
                       grid.cell, grid.n_cells, grid.start, grid.ids, cap_chord,
                       math.cos(link.max_zenith_rad), policy, terminals, hub_nearest,
                       link.beam_waist_m, z_r, link.aperture_radius_m, link.zenith_transmission,
                       link.source_rate_hz, link.min_rate_hz,
                       buffers.h_key, buffers.h_idx, buffers.h_tag, buffers.tag,
                       buffers.out_a, buffers.out_b, buffers.out_s, buffers.out_r)
    return (buffers.out_a[:n].copy(), buffers.out_b[:n].copy(), buffers.out_s[:n].copy(),
            buffers.out_r[:n].copy())


@njit(cache=True)
def _find(parent, x):
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


@njit(cache=True)
def forest_step(j, ea, eb, fa, fb, fw, st_cities, parent, size, cities):
    """One epoch of the forward maximum-spanning-forest tracker.

    Kruskal in decreasing weight over E_j (weight j, processed first) and the
    previous forest (already sorted by decreasing weight).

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
    base_pairs = np.int64(0)
    for g in range(n):
        parent[g] = g
        size[g] = 1
        c = st_cities[g]
        cities[g] = c
        base_pairs += np.int64(c) * (c - 1) // 2
    m_cap = ea.shape[0] + fa.shape[0]
    na = np.empty(min(m_cap, max(n - 1, 0)), np.int32)
    nb = np.empty(na.shape[0], np.int32)
    nw = np.empty(na.shape[0], np.int64)
    rec_w = np.empty(fa.shape[0] + 1, np.int64)
    rec_p = np.empty(fa.shape[0] + 1, np.int64)
    rec_l = np.empty(fa.shape[0] + 1, np.int64)
    pairs = base_pairs
    lcc = np.int64(1 if n > 0 else 0)
    k = 0
    for i in range(ea.shape[0]):
        ra = _find(parent, ea[i])
        rb = _find(parent, eb[i])
        if ra != rb:
            pairs += np.int64(cities[ra]) * cities[rb]
            if size[ra] < size[rb]:
                ra, rb = rb, ra
            parent[rb] = ra
            size[ra] += size[rb]
            cities[ra] += cities[rb]
            if size[ra] > lcc:
                lcc = size[ra]
            na[k] = ea[i]
            nb[k] = eb[i]
            nw[k] = j
            k += 1
    nrec = 0
    rec_w[0] = j
    rec_p[0] = pairs
    rec_l[0] = lcc
    nrec = 1
    for i in range(fa.shape[0]):
        w = fw[i]
        if w != rec_w[nrec - 1]:
            rec_w[nrec] = w
            nrec += 1
        ra = _find(parent, fa[i])
        rb = _find(parent, fb[i])
        if ra != rb:
            pairs += np.int64(cities[ra]) * cities[rb]
            if size[ra] < size[rb]:
                ra, rb = rb, ra
            parent[rb] = ra
            size[ra] += size[rb]
            cities[ra] += cities[rb]
            if size[ra] > lcc:
                lcc = size[ra]
            na[k] = fa[i]
            nb[k] = fb[i]
            nw[k] = w
            k += 1
        rec_p[nrec - 1] = pairs
        rec_l[nrec - 1] = lcc
    return na[:k], nb[:k], nw[:k], rec_w[:nrec], rec_p[:nrec], rec_l[:nrec]


@njit(cache=True)
def _state_at(rec_w, s):
    # index of the last record with weight >= s (records are sorted decreasing)
    lo = 0
    hi = rec_w.shape[0] - 1
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if rec_w[mid] >= s:
            lo = mid
        else:
            hi = mid - 1
    return lo


@njit(cache=True)
def fill_windows(j, n_epochs, win_n, rec_w, rec_p, rec_l, win_pairs, win_lcc):
    """Write the window values that become final at epoch j.

    Window n starting at k = j-n+1 is final now; at the last epoch the
    windows clipped at the trace end (k > K-n) are written too (MODEL.md s7).
    """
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
            i = _state_at(rec_w, k)
            win_pairs[w, k] = rec_p[i]
            win_lcc[w, k] = rec_l[i]


@njit(cache=True)
def fill_accumulation(j, rec_w, rec_p, rec_l, need_pairs, need_lcc, ptr, accum):
    """Accumulation times A_k (in epochs) that become known at epoch j.

    For each (criterion, threshold) row r, s*(j) is the latest start whose
    union [s*, j] meets the requirement; every k in [ptr[r], s*(j)] first
    meets it at j, so A_k = j - k (MODEL.md s8). Rows: thresholds of the city
    criterion first (``need_pairs``), then those of lcc (``need_lcc``).
    """
    n_city = need_pairs.shape[0]
    for r in range(n_city + need_lcc.shape[0]):
        s_star = -1
        for i in range(rec_w.shape[0]):
            ok = rec_p[i] >= need_pairs[r] if r < n_city else rec_l[i] >= need_lcc[r - n_city]
            if ok:
                s_star = rec_w[i]
                break
        if s_star < 0:
            continue
        for k in range(ptr[r], s_star + 1):
            accum[r, k] = j - k
        if s_star + 1 > ptr[r]:
            ptr[r] = s_star + 1
