"""Benchmarks of the engine against the performance targets (issue 5).

Every figure here is measured, never asserted by a test: the functions take
their sizes as arguments so that ``tests/test_perf_equivalence.py`` can run
them on tiny cases, and ``satqnet bench`` (``cli/bench.py``) runs them on the
real ones, prints the targets with pass/fail and writes
``benchmarks/results.json`` and ``benchmarks/scaling.png``.

Targets (one core; wall-clock seconds):

1. the baseline (``config/baseline.yaml``, 4 h at 1 s) with every statistic
   of ``satqnet run``: <= 10 s for the engine plus the statistics (the
   scenario build is reported apart);
2. the paper maximum, 360 x 60 satellites at 1400 km, T = 7, same
   statistics: <= 120 s and a peak memory <= 4 GiB;
3. visibility alone on satgenpy's case (72 x 22 at 550 km, 100 stations,
   z_max = 57 deg): >= 10^4 times satgenpy's recorded 1.6e-5 s per
   satellite-station-epoch;
4. the window statistics cost the same whatever the number and length of
   the windows (the window forest, ``graph.WindowForest``);
5. epochs/s over a grid of constellation and lattice sizes, about linear in
   visible pairs plus edges.
"""

import gc
import json
import math
import multiprocessing
import os
import platform
import resource
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from . import config as config_mod
from .config import load_config
from .results import json_safe

__all__ = [
    "BASELINE_LIMIT_S",
    "PAPER_MAX_LIMIT_S",
    "PAPER_MAX_MEMORY_GIB",
    "SATGENPY_S_PER_PAIR_EPOCH",
    "VISIBILITY_SPEEDUP_TARGET",
    "WINDOW_COST_TOLERANCE",
    "SCALING_N_SATS",
    "SCALING_N_STATIONS",
    "machine_info",
    "warm_up",
    "override_config",
    "per_epoch_costs",
    "run_target",
    "THREAD_RATIO_TARGET",
    "thread_scaling",
    "FUSION_VARIANTS",
    "fusion_benchmark",
    "reference_comparison",
    "visibility_benchmark",
    "window_benchmark",
    "scaling_table",
    "fit_cost_model",
    "plot_scaling",
    "read_results",
    "write_results",
    "target_row",
]

BASELINE_LIMIT_S = 10.0
PAPER_MAX_LIMIT_S = 120.0
PAPER_MAX_MEMORY_GIB = 4.0
SATGENPY_S_PER_PAIR_EPOCH = 1.6e-5  # recorded figure for satgenpy (not installed here)
VISIBILITY_SPEEDUP_TARGET = 1.0e4
# "no more than": the longest window may cost this much more than the 10 s one (timing noise)
WINDOW_COST_TOLERANCE = 1.10
# issue 13: the dense numpy reference pass over satellites x stations (and networkx metrics) against the engine
REFERENCE_SPEEDUP_MIN = 1000.0
THREAD_RATIO_TARGET = 1.8  # engine wall time, 1 thread / 2 threads, same run (issue 13)
# the paper's service family on one geometry: BPC T = 2, MPC T = 3..7
FUSION_VARIANTS = (("service.policy=bpc", "service.terminals=2"),) + tuple(
    ("service.policy=mpc", f"service.terminals={t}") for t in range(3, 8))
SCALING_N_SATS = (500, 1000, 2500, 5000, 10000, 21600)
SCALING_N_STATIONS = (300, 1000, 3000, 5000)
PAPER_MAX_OVERRIDES = ("constellation.planes=360", "constellation.sats_per_plane=60",
                       "constellation.altitude_km=1400")


def machine_info():
    """Where and when the figures were measured (load average included: the box may be shared)."""
    info = {
        "utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }
    try:
        import numba

        info["numba"] = numba.__version__
    except ImportError:
        pass
    info["numpy"] = np.__version__
    return info


def _peak_rss_gib():
    # ru_maxrss is in KiB on Linux
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2.0 ** 20


def target_row(name, measured, limit, unit, passed, note="", at_least=False):
    """One line of the targets table (``at_least``: the limit is a floor)."""
    return {"target": name, "measured": measured, "limit": limit, "unit": unit, "pass": bool(passed),
            "note": note, "at_least": bool(at_least)}


def override_config(cfg, overrides):
    """A resolved config with ``--set``-style overrides applied (re-validated)."""
    import copy

    from .config import apply_overrides, resolve_config

    user = copy.deepcopy(cfg)
    user["traffic"] = {"cities": cfg["traffic"].get("cities_path") or cfg["traffic"]["cities"]}
    return resolve_config(apply_overrides(user, list(overrides)))


def _shorter(cfg, n_epochs):
    """The config cut to n_epochs, windows longer than that replaced by the horizon."""
    step = float(cfg["time"]["step_s"])
    horizon = n_epochs * step
    windows = sorted({w for w in cfg["analysis"]["windows_s"] if w <= horizon} | {horizon})
    return override_config(cfg, [f"time.horizon_s={horizon:g}",
                                 "analysis.windows_s=[" + ",".join(f"{w:g}" for w in windows) + "]"])


def warm_up():
    """Load (or compile) every kernel once, so that no timing includes the JIT."""
    from .engine import LinkService, run_trace
    from .scenario import Scenario

    t0 = time.perf_counter()
    for over in (["service.policy=bpc", "service.terminals=3", "service.neighborhood=hub_nearest"], []):
        cfg = load_config(overrides=["time.horizon_s=4", "analysis.windows_s=[1,2]", "constellation.planes=4",
                                     "constellation.sats_per_plane=4", "ground.land=none", "ground.d_eq_km=3000"]
                          + over)
        scn = Scenario.from_config(cfg)
        run_trace(scn)
        LinkService.from_scenario(scn).visible_pairs(scn.satellite_ecef_m(0, 1)[0])
    return time.perf_counter() - t0


def thread_scaling(cfg, threads=(1, 2), n_epochs=None, repeats=2):
    """The batch engine at several thread counts in one process, alternating (issue 13).

    ``threads=1`` is the previous code path (the fused single-thread
    kernel), so the ratios are measured against it in the same run. Each
    count runs ``repeats`` times interleaved with the others; the best wall
    time counts (the box may be loaded: the load average and the process
    CPU time are recorded with it).

    Returns
    -------
    dict
        ``runs``: per thread count, ``wall_s`` and ``cpu_s`` (best wall and
        its CPU time); ``ratio_vs_1``: wall(1) / wall(n); ``identical``:
        every trace equal to the one-thread trace; the load averages.
    """
    from .engine import run_trace
    from .scenario import Scenario

    cfg = _shorter(cfg, n_epochs) if n_epochs else cfg
    scn = Scenario.from_config(cfg)
    run_trace(scn, threads=max(threads), block_epochs=8)  # every kernel loaded
    load0 = [round(x, 2) for x in os.getloadavg()]
    best = {}
    ref = None
    identical = True
    for _ in range(int(repeats)):
        for n in threads:
            gc.collect()
            c0 = time.process_time()
            w0 = time.perf_counter()
            tr = run_trace(scn, threads=n)
            wall = time.perf_counter() - w0
            cpu = time.process_time() - c0
            if ref is None:
                ref = tr
            else:
                identical &= all(np.array_equal(getattr(tr, f), getattr(ref, f)) for f in
                                 ("lcc_frac", "city_frac", "S", "E", "n_edges", "win_pairs", "win_lcc", "accum"))
            if n not in best or wall < best[n]["wall_s"]:
                best[n] = {"wall_s": wall, "cpu_s": cpu}
    one = best.get(1, best[min(best)])["wall_s"]
    return {"n_epochs": scn.n_epochs, "n_satellites": scn.n_satellites, "n_stations": scn.n_stations,
            "runs": {str(n): best[n] for n in threads},
            "ratio_vs_1": {str(n): one / best[n]["wall_s"] for n in threads},
            "identical": bool(identical), "load_average_start": load0,
            "load_average_end": [round(x, 2) for x in os.getloadavg()]}


def fusion_benchmark(cfg, variants=FUSION_VARIANTS, n_epochs=None):
    """Sweep fusion against separate runs (the previous path), same process, same configs (issue 13).

    The configs are ``cfg`` with each variant's overrides; separately each
    goes through ``run_config`` on one thread, fused they share one
    :func:`~satqnet_core.sweep.fusion.run_fused` pass.

    Returns
    -------
    dict
        ``separate`` and ``fused``: ``wall_s`` and ``cpu_s``; ``cpu_ratio``
        and ``wall_ratio`` (separate / fused); ``identical``: every summary
        (timing aside) equal; the load averages.
    """
    from .run import run_config
    from .sweep.fusion import run_fused

    base = _shorter(cfg, n_epochs) if n_epochs else cfg
    cfgs = [override_config(base, list(v)) for v in variants]
    run_fused([_shorter(c, 4) for c in cfgs[:2]])  # kernels loaded
    load0 = [round(x, 2) for x in os.getloadavg()]
    gc.collect()
    c0, w0 = time.process_time(), time.perf_counter()
    alone = [run_config(c, threads=1) for c in cfgs]
    sep = {"wall_s": time.perf_counter() - w0, "cpu_s": time.process_time() - c0}
    gc.collect()
    c0, w0 = time.process_time(), time.perf_counter()
    fused = run_fused(cfgs)
    fus = {"wall_s": time.perf_counter() - w0, "cpu_s": time.process_time() - c0}

    def model(summary):
        return {k: v for k, v in summary.items() if k != "timing"}

    same = all(model(a.summary) == model(b.summary) for a, b in zip(alone, fused))
    return {"n_configs": len(cfgs), "n_epochs": alone[0].scenario.n_epochs, "variants": [list(v) for v in variants],
            "separate": sep, "fused": fus, "cpu_ratio": sep["cpu_s"] / fus["cpu_s"],
            "wall_ratio": sep["wall_s"] / fus["wall_s"], "identical": bool(same), "load_average_start": load0,
            "load_average_end": [round(x, 2) for x in os.getloadavg()]}


def per_epoch_costs(scenario, epochs=300):
    """ms/epoch of each stage of the per-epoch path (the ROS nodes' seams).

    Orbit (fast propagator), ``LinkService.edges`` and ``Connectivity.push``,
    timed separately over the same epochs.
    """
    from .engine import Connectivity, LinkService, orbit_elements
    from .kernels import propagate_ecef

    k1 = min(scenario.n_epochs, int(epochs))
    t = scenario.times_rel_s(0, k1)
    orbit = orbit_elements(scenario)
    out = np.empty((k1, scenario.n_satellites, 3))
    propagate_ecef(orbit, t[:1], out[:1])
    t0 = time.perf_counter()
    propagate_ecef(orbit, t, out)
    t_orbit = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref_pos = scenario.satellite_ecef_m(0, k1)
    t_orbit_numpy = time.perf_counter() - t0
    link = LinkService.from_scenario(scenario)
    link.edges(out[0])
    t0 = time.perf_counter()
    edges = [link.edges(out[k]) for k in range(k1)]
    t_edges = time.perf_counter() - t0
    conn = Connectivity.from_scenario(scenario)
    t0 = time.perf_counter()
    for e in edges:
        conn.push(e)
    t_push = time.perf_counter() - t0
    del ref_pos
    ms = 1e3 / k1
    return {"epochs": k1, "orbit_ms": t_orbit * ms, "orbit_numpy_ms": t_orbit_numpy * ms,
            "edges_ms": t_edges * ms, "push_ms": t_push * ms,
            "edges_per_epoch": float(np.mean([len(e) for e in edges]))}


def run_target(cfg, n_epochs=None, per_epoch=False):
    """Build, run and summarise one config; wall-clock seconds of each stage.

    Parameters
    ----------
    cfg : dict
        Resolved config.
    n_epochs : int, optional
        Run only this many epochs (windows clipped to the horizon); the
        full-length figures are then projected linearly.
    per_epoch : bool
        Also time the per-epoch path (:func:`per_epoch_costs`).

    Returns
    -------
    dict
        ``build_s``, ``engine_s``, ``statistics_s``, ``total_s`` (engine +
        statistics), ``one_off_s`` (set-up and first candidate lists, inside
        ``engine_s``), ``projected_total_s`` (the full horizon: one-offs plus
        the per-epoch part scaled), ``ms_per_epoch`` (steady state), counts
        and the link-service work counters.
    """
    from .engine import LinkService
    from .run import run_config
    from .scenario import Scenario

    K_full = config_mod.n_epochs(cfg)
    run_cfg = cfg if not n_epochs or n_epochs >= K_full else _shorter(cfg, n_epochs)
    t0 = time.perf_counter()
    scenario = Scenario.from_config(run_cfg)
    build_s = time.perf_counter() - t0
    cpu0 = time.process_time()
    t1 = time.perf_counter()
    link = LinkService.from_scenario(scenario)
    link.edges(scenario.satellite_ecef_m(0, 1)[0])  # first build of the candidate lists: a one-off
    lists_s = time.perf_counter() - t1
    result = run_config(run_cfg, scenario=scenario, link=link)
    trace, summary = result.trace, result.summary
    engine_s = lists_s + result.timing["total_s"]
    once_s = lists_s + trace.timing["setup_s"]
    stats_s = result.timing["statistics_s"]
    cpu_s = time.process_time() - cpu0
    K = scenario.n_epochs
    total = engine_s + stats_s
    c = link.counters
    out = {
        "n_satellites": scenario.n_satellites, "n_stations": scenario.n_stations, "epochs_run": K,
        "epochs_full": K_full, "windows_s": list(run_cfg["analysis"]["windows_s"]),
        "build_s": build_s, "engine_s": engine_s, "statistics_s": stats_s, "total_s": total,
        "one_off_s": once_s, "cpu_s": cpu_s,
        "projected_total_s": once_s + (engine_s - once_s + stats_s) * K_full / K,
        "ms_per_epoch": 1e3 * (engine_s - once_s) / K,
        "fast_orbit": bool(trace.timing.get("fast_orbit", 0.0)), "n_waits_blocks": len(summary["waits"]),
        "per_epoch_work": {k: v / max(c["epochs"], 1) for k, v in c.items() if k != "epochs"},
        "peak_rss_gib": _peak_rss_gib(),
    }
    if per_epoch:
        out["per_epoch_path"] = per_epoch_costs(scenario)
    return out


def _child_target(queue, cfg, n_epochs):
    warm_up()
    queue.put(run_target(cfg, n_epochs))


def run_target_isolated(cfg, n_epochs=None):
    """:func:`run_target` in a fresh process, so that ``peak_rss_gib`` is this run's own."""
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_child_target, args=(queue, cfg, n_epochs))
    proc.start()
    try:
        result = queue.get()
    finally:
        proc.join()
    return result


def reference_comparison(epochs=20, planes=12, sats_per_plane=10, d_eq_km=1500.0, overrides=(), fast_epochs=None):
    """Fast engine against the simple reference path on a reduced case.

    The reference: ``service.service_edges_reference`` (a dense numpy pass
    over satellites x stations per epoch, Python loops for the service sets)
    for the edges, ``graph.epoch_metrics_reference`` and
    ``graph.window_metrics_reference`` (networkx) for the metrics, over
    ``epochs`` epochs; ``identical`` says whether every metric of those
    epochs agrees with the fast engine's.

    Two ratios: ``speedup_short`` times the fast engine on the same
    ``epochs`` epochs (its run set-up, about a millisecond, included, as the
    reference's is not), ``speedup`` its steady per-epoch cost from a run of
    ``fast_epochs`` epochs (default 20 x ``epochs``; the reference costs the
    same per epoch whatever the horizon, since it recomputes everything each
    epoch).
    """
    from .engine import run_trace
    from .graph import epoch_metrics_reference, window_metrics_reference
    from .scenario import Scenario
    from .service import service_edges_reference

    fast_epochs = max(int(epochs), int(fast_epochs if fast_epochs is not None else 20 * epochs))
    windows = sorted({1, min(10, epochs), epochs})

    def config(horizon):
        return load_config(overrides=[
            f"time.horizon_s={horizon}", "analysis.windows_s=[" + ",".join(map(str, windows)) + "]",
            f"constellation.planes={planes}", f"constellation.sats_per_plane={sats_per_plane}",
            "ground.land=none", f"ground.d_eq_km={d_eq_km}"] + list(overrides))

    scn = Scenario.from_config(config(epochs))
    t0 = time.perf_counter()
    trace = run_trace(scn)
    fast_s = time.perf_counter() - t0
    long_scn = Scenario.from_config(config(fast_epochs))
    run_trace(long_scn)  # warm (the numba cache is loaded already; the first call of a new shape allocates)
    t0 = time.perf_counter()
    long_trace = run_trace(long_scn)
    fast_long_s = time.perf_counter() - t0
    st = scn.stations
    hood = "hub_nearest" if scn.hub_nearest else "satellite_nearest"
    t0 = time.perf_counter()
    edge_lists = []
    inst = []
    for k in range(scn.n_epochs):
        pos = scn.satellite_ecef_m(k, k + 1)[0]
        ref = service_edges_reference(pos, st.ecef_m, st.lat_deg, st.lon_deg, scn.link, scn.policy,
                                      scn.terminals, hood)
        keys = sorted(ref)
        a = np.array([p[0] for p in keys], np.int32)
        b = np.array([p[1] for p in keys], np.int32)
        rate = np.array([ref[p][0] for p in keys])
        inst.append(epoch_metrics_reference(scn.n_stations, a, b, rate, scn.city_station))
        edge_lists.append((a, b))
    wins = [window_metrics_reference(scn.n_stations, edge_lists, scn.city_station, n) for n in trace.windows_n]
    ref_s = time.perf_counter() - t0
    total_pairs = trace.total_pairs
    K = scn.n_epochs
    identical = (
        np.array_equal(trace.n_edges, [m["n_edges"] for m in inst])
        and np.array_equal(np.rint(trace.lcc_frac * scn.n_stations), [m["lcc_size"] for m in inst])
        and np.array_equal(np.rint(trace.city_frac * total_pairs), [m["city_pairs"] for m in inst])
        and np.allclose(trace.E, [m["E"] for m in inst], rtol=1e-12, atol=0)
        and np.allclose(trace.S, [m["S"] for m in inst], rtol=1e-12, atol=0)
        and all(np.array_equal(trace.win_pairs[i], w[0]) and np.array_equal(trace.win_lcc[i], w[1])
                for i, w in enumerate(wins))
        # the long run's first epochs are the same epochs (positions and edges do not depend on the horizon)
        and np.array_equal(long_trace.n_edges[:K], trace.n_edges) and np.array_equal(long_trace.E[:K], trace.E))
    return {"n_satellites": scn.n_satellites, "n_stations": scn.n_stations, "epochs": K, "fast_epochs": fast_epochs,
            "windows_n": [int(n) for n in trace.windows_n],
            "fast_short_ms_per_epoch": 1e3 * fast_s / K, "fast_ms_per_epoch": 1e3 * fast_long_s / fast_epochs,
            "reference_ms_per_epoch": 1e3 * ref_s / K,
            "speedup_short": ref_s / fast_s, "speedup": (ref_s / K) / (fast_long_s / fast_epochs),
            "identical": bool(identical)}


def _walker_shell(planes, sats_per_plane, altitude_km, inclination_deg):
    from .constellation import Constellation, Shell

    return Constellation.from_shells([Shell(altitude_km=altitude_km, inclination_deg=inclination_deg,
                                            planes=planes, sats_per_plane=sats_per_plane)])


def visibility_benchmark(epochs=600, planes=72, sats_per_plane=22, n_stations=100, altitude_km=550.0,
                         inclination_deg=53.0, max_zenith_deg=57.0):
    """Visible pairs alone on satgenpy's case, against its recorded per-pair cost.

    Stations: the first ``n_stations`` traffic-matrix cities (as satgenpy's
    ground stations are cities). Positions are propagated beforehand; the
    timed loop is ``LinkService.visible_pairs`` per epoch (equal to
    ``link.visible_pairs_dense``, checked on two epochs).
    """
    from .earth import geodetic_to_ecef
    from .engine import LinkService
    from .kernels import OrbitElements, propagate_ecef
    from .link import LinkModel, visible_pairs_dense
    from .traffic import load_cities

    cfg = load_config()
    cities = load_cities(cfg["traffic"]["cities_path"])
    n = min(int(n_stations), cities.n)
    st_ecef = geodetic_to_ecef(cities.lat_deg[:n], cities.lon_deg[:n], 0.0)
    c = _walker_shell(planes, sats_per_plane, altitude_km, inclination_deg)
    link = LinkModel.from_config({"max_zenith_deg": max_zenith_deg})
    t = np.arange(int(epochs), dtype=np.float64)
    orbit = OrbitElements(c, 0.0, 7.2921150e-5)
    t0 = time.perf_counter()
    pos = propagate_ecef(orbit, t)
    orbit_s = time.perf_counter() - t0
    ls = LinkService(st_ecef, link, "bpc", 2, False, c.n_satellites, altitude_km * 1e3)
    identical = True
    for k in (0, len(t) - 1):
        got = ls.visible_pairs(pos[k])
        want = visible_pairs_dense(pos[k], st_ecef, link.max_zenith_rad)
        identical &= bool(np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1]))
    t0 = time.perf_counter()
    n_pairs = 0
    for k in range(len(t)):
        n_pairs += ls.visible_pairs(pos[k])[0].shape[0]
    vis_s = time.perf_counter() - t0
    per_epoch = vis_s / len(t)
    satgenpy = SATGENPY_S_PER_PAIR_EPOCH * c.n_satellites * n
    return {"n_satellites": c.n_satellites, "n_stations": n, "epochs": len(t),
            "pairs_per_epoch": n_pairs / len(t), "visibility_s_per_epoch": per_epoch,
            "orbit_s_per_epoch": orbit_s / len(t), "satgenpy_s_per_epoch": satgenpy,
            "speedup": satgenpy / per_epoch, "speedup_with_orbit": satgenpy / (per_epoch + orbit_s / len(t)),
            "identical": identical}


def window_benchmark(epochs=1800, windows=((10,), (14400,), (1, 10, 60, 3600, 14400)), config_overrides=None,
                     cfg=None, repeats=6):
    """``Connectivity.push`` over one recorded edge trace with different window sets.

    The edges of ``epochs`` epochs are computed once; each window set is then
    pushed through a fresh ``Connectivity``, round robin, ``repeats`` + 1
    times (best time kept). The window forest's cost does not depend on the
    windows.
    """
    from .engine import BATCH_BLOCK_EPOCHS, Connectivity, LinkService
    from .scenario import Scenario

    if cfg is None:
        cfg = load_config(overrides=list(config_overrides or []))
    base = Scenario.from_config(_shorter(cfg, epochs) if config_mod.n_epochs(cfg) > epochs else cfg)
    K = min(int(epochs), base.n_epochs)
    link = LinkService.from_scenario(base)
    edges = []
    for k0 in range(0, K, BATCH_BLOCK_EPOCHS):
        pos = base.satellite_ecef_m(k0, min(K, k0 + BATCH_BLOCK_EPOCHS))
        edges.extend(link.edges(p) for p in pos)
    best = [math.inf] * len(windows)
    # round robin, best of each, no garbage collection inside the clock: a
    # drift of the machine's speed hits every case alike
    gc_was_on = gc.isenabled()
    gc.disable()
    try:
        for _ in range(int(repeats) + 1):
            for i, w in enumerate(windows):
                conn = Connectivity(base.step_s, base.n_stations, base.station_cities, w, base.thresholds, K)
                t0 = time.perf_counter()
                for e in edges:
                    conn.push(e)
                best[i] = min(best[i], time.perf_counter() - t0)
    finally:
        if gc_was_on:
            gc.enable()
    cases = [{"windows_n": [int(x) for x in w], "ms_per_epoch": 1e3 * b / K} for w, b in zip(windows, best)]
    return {"epochs": K, "n_stations": base.n_stations, "edges_per_epoch": float(np.mean([len(e) for e in edges])),
            "cases": cases}


def _plane_split(n_sat):
    # planes x satellites per plane for a satellite count of the scaling grid
    table = {500: (25, 20), 1000: (50, 20), 2500: (125, 20), 5000: (250, 20), 10000: (500, 20),
             21600: (360, 60)}
    if n_sat in table:
        return table[n_sat]
    for s in (20, 22, 25, 15, 12, 10, 8, 6, 5, 4, 3, 2, 1):
        if n_sat % s == 0:
            return n_sat // s, s
    return n_sat, 1


def d_eq_for_count(n_stations, alpha=-1.0, row_spacing_deg=3.6, min_spacing_km=50.0):
    """East-west spacing d_eq (km) whose lattice (land none) has about n_stations points (MODEL.md s3)."""
    from .ground import lattice_points

    def count(d):
        return lattice_points(alpha, d, row_spacing_deg, min_spacing_km)[0].shape[0]

    lo, hi = 1.0, 40000.0  # count decreases with d
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        if count(mid) > n_stations:
            lo = mid
        else:
            hi = mid
    return hi if abs(count(hi) - n_stations) <= abs(count(lo) - n_stations) else lo


def scaling_table(n_sats=SCALING_N_SATS, n_stations=SCALING_N_STATIONS, epochs=60, altitude_km=550.0,
                  progress=None):
    """Epochs/s of the batch engine over a grid of constellation and lattice sizes.

    ADS shells (the baseline's other parameters) at ``altitude_km``; stations
    on the alpha = -1 lattice without land handling, d_eq chosen for each
    count. The candidate lists are built before the clock starts (their
    first build is a one-off), so the figure is the steady state.
    """
    from .engine import LinkService, run_trace
    from .scenario import Scenario

    rows = []
    d_eq = {g: d_eq_for_count(g) for g in n_stations}
    for n_sat in n_sats:
        planes, spp = _plane_split(int(n_sat))
        for g in n_stations:
            cfg = load_config(overrides=[
                f"time.horizon_s={epochs}", f"analysis.windows_s=[1,{epochs}]", f"constellation.planes={planes}",
                f"constellation.sats_per_plane={spp}", f"constellation.altitude_km={altitude_km}",
                "ground.alpha=-1", "ground.land=none", f"ground.d_eq_km={d_eq[g]:.6f}"])
            scn = Scenario.from_config(cfg)
            link = LinkService.from_scenario(scn)
            link.edges(scn.satellite_ecef_m(0, 1)[0])
            c0 = link.counters
            trace = run_trace(scn, link=link)
            c1 = link.counters
            K = scn.n_epochs
            engine_s = trace.timing["engine_s"]
            per = {k: (c1[k] - c0[k]) / K for k in c1 if k != "epochs"}
            work = per["visible_pairs"] + per["raw_edges"]
            row = {"n_satellites": scn.n_satellites, "n_stations_target": int(g), "n_stations": scn.n_stations,
                   "d_eq_km": d_eq[g], "epochs": K, "epochs_per_s": K / engine_s, "ms_per_epoch": 1e3 * engine_s / K,
                   "candidates_per_epoch": per["candidates"], "visible_pairs_per_epoch": per["visible_pairs"],
                   "raw_edges_per_epoch": per["raw_edges"], "edges_per_epoch": per["edges"],
                   "rebuilds_per_epoch": per["rebuilds"],
                   "ns_per_pair_or_edge": 1e9 * engine_s / K / work if work else None}
            rows.append(row)
            if progress is not None:
                progress(row)
    return rows


def fit_cost_model(rows):
    """Non-negative fit ms/epoch ~ c_sat N_sat + c_st N + c_vis visible + c_edge raw edges.

    Rows are weighted by 1/ms so that the residuals are relative. Returns
    the coefficients (ns each) and the median and worst relative residual:
    the check that the cost is about linear in those counts.
    """
    from scipy.optimize import nnls

    if len(rows) < 4:
        return None
    X = np.array([[r["n_satellites"], r["n_stations"], r["visible_pairs_per_epoch"], r["raw_edges_per_epoch"]]
                  for r in rows], dtype=float)
    y = np.array([r["ms_per_epoch"] * 1e6 for r in rows])  # ns
    coef, _ = nnls(X / y[:, None], np.ones_like(y))
    rel = np.abs(X @ coef - y) / y
    names = ("per_satellite_ns", "per_station_ns", "per_visible_pair_ns", "per_raw_edge_ns")
    return {**{n: float(c) for n, c in zip(names, coef)}, "max_relative_residual": float(rel.max()),
            "median_relative_residual": float(np.median(rel))}


def plot_scaling(rows, path):
    """Log-log plots of the scaling table: epochs/s against N_sat, ms/epoch against work."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    for g in sorted({r["n_stations_target"] for r in rows}):
        sel = sorted((r for r in rows if r["n_stations_target"] == g), key=lambda r: r["n_satellites"])
        n = sel[0]["n_stations"]
        ax1.loglog([r["n_satellites"] for r in sel], [r["epochs_per_s"] for r in sel], "o-", label=f"{n} stations")
        work = [r["visible_pairs_per_epoch"] + r["raw_edges_per_epoch"] for r in sel]
        ax2.loglog(work, [r["ms_per_epoch"] for r in sel], "o", label=f"{n} stations")
    ax1.set_xlabel("satellites")
    ax1.set_ylabel("epochs / s (one core)")
    ax1.grid(True, which="both", alpha=0.3)
    ax1.legend()
    allw = np.array([r["visible_pairs_per_epoch"] + r["raw_edges_per_epoch"] for r in rows], dtype=float)
    allt = np.array([r["ms_per_epoch"] for r in rows], dtype=float)
    ok = allw > 0
    if ok.any():
        k = float(np.median(allt[ok] / allw[ok]))
        xs = np.logspace(np.log10(allw[ok].min()), np.log10(allw[ok].max()), 20)
        ax2.loglog(xs, k * xs, "k--", lw=1, label=f"linear, {k * 1e6:.0f} ns each")
    ax2.set_xlabel("visible pairs + raw edges per epoch")
    ax2.set_ylabel("ms / epoch")
    ax2.grid(True, which="both", alpha=0.3)
    ax2.legend()
    fig.suptitle("satqnet engine scaling (ADS 550 km, alpha = -1 lattice, MPC T = 7)")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def read_results(path):
    """The sections of a results file ({} if there is none)."""
    p = Path(path)
    if not p.exists():
        return {}
    return json.loads(p.read_text())


def write_results(path, sections):
    """Merge ``sections`` into the results file (other sections are kept)."""
    p = Path(path)
    data = read_results(p)
    data.update(json_safe(sections))
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, p)
