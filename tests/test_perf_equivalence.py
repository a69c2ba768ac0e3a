"""Fast paths of the engine (kernels.py, engine.py) against their references.

- the fused batch path (``run_trace``) against the per-epoch path of the ROS
  nodes (``LinkService.edges`` + ``Connectivity.push``): bit for bit;
- the numba propagator against ``Constellation.positions_ecef_m``;
- the stateful link service (candidate lists kept between epochs) against
  ``service.service_edges_reference`` and ``link.visible_pairs_dense`` over
  real constellations, in any order of epochs;
- the vectorised exp against libm;
- the benchmark functions on tiny cases (no timing is asserted).
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from satqnet_core import bench, kernels
from satqnet_core.config import load_config
from satqnet_core.constellation import Constellation
from satqnet_core.earth import OMEGA_EARTH_RAD_S, geodetic_to_ecef
from satqnet_core.engine import Connectivity, LinkService, fast_orbit_matches, run_trace
from satqnet_core.link import LinkModel, visible_pairs_dense
from satqnet_core.scenario import Scenario
from satqnet_core.service import service_edges_reference

SMALL = ["time.horizon_s=120", "analysis.windows_s=[1,10,60]", "constellation.planes=24", "ground.land=none"]

TRACE_FIELDS = ("lcc_frac", "city_frac", "S", "E", "n_edges", "win_pairs", "win_lcc", "accum")


@pytest.fixture(scope="module")
def small_scenario():
    return Scenario.from_config(load_config(overrides=SMALL))


def per_epoch_trace(scenario):
    """The ROS twin's path: one epoch at a time through the public API."""
    link = LinkService.from_scenario(scenario)
    conn = Connectivity.from_scenario(scenario)
    for k in range(scenario.n_epochs):
        conn.push(link.edges(scenario.satellite_ecef_m(k, k + 1)[0]))
    return conn.trace()


def assert_traces_equal(a, b):
    for name in TRACE_FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    # the stranded-city counts: read off the window forest (batch) or the edge lists (per epoch)
    np.testing.assert_array_equal(a.station_use.counts, b.station_use.counts, err_msg="station_use")
    assert a.station_use.n_epochs == a.n_epochs


def test_fused_batch_path_is_bit_identical_to_the_per_epoch_path(small_scenario):
    fused = run_trace(small_scenario)
    assert fused.timing["fast_orbit"] == 1.0
    assert_traces_equal(fused, per_epoch_trace(small_scenario))
    # the batch summary is exercised: windows, accumulation and edges exist
    assert fused.n_edges.min() > 0
    assert (fused.accum >= 0).any()


@pytest.mark.parametrize("overrides", [
    ["service.policy=bpc", "service.terminals=3", "service.neighborhood=hub_nearest"],
    ["constellation.altitude_km=1400", "ground.alpha=-1", "ground.d_eq_km=1500", "service.terminals=7"],
])
def test_fused_path_matches_per_epoch_path_for_other_policies(overrides):
    scn = Scenario.from_config(load_config(overrides=SMALL + ["time.horizon_s=40", "analysis.windows_s=[1,10]"]
                                           + overrides))
    assert_traces_equal(run_trace(scn, block_epochs=7), per_epoch_trace(scn))


def test_positions_from_the_scenario_give_the_same_trace(small_scenario):
    # the fallback when the numba propagator is not bit-equal to numpy
    assert_traces_equal(run_trace(small_scenario, fast_orbit=False), run_trace(small_scenario))


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_any_thread_count_gives_the_per_epoch_trace(small_scenario, threads):
    # short chunks: every worker jumps between chunks (its candidate lists
    # and heads are carried across the jump or rebuilt), uneven last block
    ref = per_epoch_trace(small_scenario)
    for chunk in (5, 16):
        trace = run_trace(small_scenario, threads=threads, block_epochs=chunk)
        assert trace.timing["threads"] == float(min(threads, -(-small_scenario.n_epochs // chunk)))
        assert_traces_equal(trace, ref)
    assert_traces_equal(run_trace(small_scenario, threads=threads), ref)


@pytest.mark.parametrize("overrides", [
    ["service.policy=bpc", "service.terminals=3", "service.neighborhood=hub_nearest"],
    ["constellation.altitude_km=1400", "ground.alpha=-1", "ground.d_eq_km=1500", "service.terminals=7"],
])
def test_threaded_path_matches_for_other_policies_and_given_positions(overrides):
    scn = Scenario.from_config(load_config(overrides=SMALL + ["time.horizon_s=40", "analysis.windows_s=[1,10]"]
                                           + overrides))
    ref = per_epoch_trace(scn)
    for threads in (2, 3):
        assert_traces_equal(run_trace(scn, threads=threads, block_epochs=6), ref)
        assert_traces_equal(run_trace(scn, threads=threads, block_epochs=6, fast_orbit=False), ref)


def test_threaded_counters_add_up_the_workers(small_scenario):
    one, two = LinkService.from_scenario(small_scenario), LinkService.from_scenario(small_scenario)
    run_trace(small_scenario, link=one, threads=1)
    run_trace(small_scenario, link=two, threads=2, block_epochs=16)
    # visible_pairs counts the candidates evaluated (heads): work, not a result
    for name in ("raw_edges", "edges", "epochs"):
        assert one.counters[name] == two.counters[name], name
    assert two.counters["epochs"] == small_scenario.n_epochs


def test_rebuilt_and_carried_candidate_lists_give_the_same_edges(small_scenario):
    # a fresh LinkService (every list rebuilt) per epoch against one carried through
    carried = LinkService.from_scenario(small_scenario)
    for k in range(0, small_scenario.n_epochs, 3):
        pos = small_scenario.satellite_ecef_m(k, k + 1)[0]
        a, b = carried.edges(pos), LinkService.from_scenario(small_scenario).edges(pos)
        for name in ("a", "b", "sat", "rate_hz"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.mark.parametrize("value", ["0", "-2", "two", "1.5"])
def test_bad_thread_counts_are_one_line_errors(small_scenario, value, monkeypatch):
    from satqnet_core.errors import ConfigError

    with pytest.raises(ConfigError, match=r"^threads = .* is invalid: allowed an integer in \[1, 1024\]$"):
        run_trace(small_scenario, threads=value)
    monkeypatch.setenv("SATQNET_THREADS", value)
    from satqnet_core.engine import default_threads
    with pytest.raises(ConfigError, match=r"^SATQNET_THREADS = .* is invalid: allowed an integer in \[1, 1024\]$"):
        default_threads()
    # a domain error: `satqnet run` prints it as one line and exits 2
    from satqnet_core.cli import main

    assert main(["run", "--quiet", "--no-plots", "--set", "time.horizon_s=5", "--out", "/tmp/unused"]) == 2


def test_fast_propagator_equals_the_constellation_reference(small_scenario):
    assert fast_orbit_matches(small_scenario)
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0.0, 86400.0, 50))
    for c in (small_scenario.constellation,
              Constellation.from_ads(1400.0, 30, 9, 0.2, phasing=3, j2_secular=True)):
        orbit = kernels.OrbitElements(c, 1.234, OMEGA_EARTH_RAD_S)
        fast = kernels.propagate_ecef(orbit, t)
        ref = c.positions_ecef_m(t, 1.234)
        # the same operations in the same order: equal, and at worst within a micrometre
        np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-6)
        np.testing.assert_array_equal(fast, ref)


def _edge_dict(e):
    return {(int(a), int(b)): (float(r), int(s)) for a, b, s, r in zip(e.a, e.b, e.sat, e.rate_hz)}


def _assert_matches_reference(fast, ref):
    assert set(fast) == set(ref)
    for key, (rate, s) in ref.items():
        # rates: the kernels' exp and operation order differ from numpy's by rounding only
        assert fast[key][0] == pytest.approx(rate, rel=1e-12)
        assert fast[key][1] == s


@pytest.mark.parametrize("overrides", [
    SMALL,
    # high shell over an equal-angle lattice: many stations on common meridians
    # and at the poles, where ring bearings tie exactly
    SMALL + ["constellation.altitude_km=1400", "ground.alpha=-1", "ground.d_eq_km=1500"],
    SMALL + ["service.policy=bpc", "service.terminals=4"],
])
def test_link_service_over_epochs_equals_the_reference(overrides):
    scn = Scenario.from_config(load_config(overrides=overrides))
    link = LinkService.from_scenario(scn)
    st_ = scn.stations
    hood = "hub_nearest" if scn.hub_nearest else "satellite_nearest"
    # epochs out of order and repeated: the candidate lists must never matter
    for k in (0, 1, 2, 60, 3, 3, 119, 0):
        pos = scn.satellite_ecef_m(k, k + 1)[0]
        ref = service_edges_reference(pos, st_.ecef_m, st_.lat_deg, st_.lon_deg, scn.link, scn.policy,
                                      scn.terminals, hood)
        e = link.edges(pos)
        assert np.all(np.diff(e.a.astype(np.int64) * scn.n_stations + e.b) > 0)  # sorted, unique
        assert np.all(e.a < e.b)
        _assert_matches_reference(_edge_dict(e), ref)
        got = link.visible_pairs(pos)
        want = visible_pairs_dense(pos, st_.ecef_m, scn.link.max_zenith_rad)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
        np.testing.assert_allclose(got[2], want[2], rtol=1e-14)  # ranges: rounding only
        np.testing.assert_allclose(got[3], want[3], rtol=0, atol=1e-14)


def test_hub_nearest_on_a_lattice_takes_the_nearest_with_ties_by_id(small_scenario):
    # Lattice neighbours east and west of a hub are equally far: the kernel
    # calls dot products within 1e-13 a tie and takes the lower id, where the
    # reference's order depends on np.dot's rounding. Check the definition.
    scn = small_scenario
    link = LinkService(scn.stations.ecef_m, scn.link, "bpc", 4, True, scn.n_satellites, 550e3)
    unit = scn.stations.unit
    pos = scn.satellite_ecef_m(5, 6)[0]
    sat, g, rng_m, _ = visible_pairs_dense(pos, scn.stations.ecef_m, scn.link.max_zenith_rad)
    link.edges(pos)
    c = link._cache
    n_act = int(np.count_nonzero(np.bincount(sat, minlength=scn.n_satellites) >= 2))
    assert n_act > 10
    for j in range(n_act):
        s = c.act_sat[j]
        members = list(c.sel_id[c.act_off[j]:c.act_off[j + 1]])
        vis = g[sat == s]
        hub = vis[np.lexsort((vis, rng_m[sat == s]))[0]]
        assert members[0] == hub
        rest = [int(x) for x in vis if x != hub]
        d = {x: -float(unit[hub] @ unit[x]) for x in rest}
        chosen = members[1:]
        others = [x for x in rest if x not in chosen]
        assert len(chosen) == min(3, len(rest))
        for x in chosen:
            for y in others:
                assert d[x] < d[y] + 1e-13 and not (abs(d[x] - d[y]) <= 1e-13 and y < x)


def test_state_never_changes_the_edges(small_scenario):
    scn = small_scenario
    warm = LinkService.from_scenario(scn)
    pos = scn.satellite_ecef_m(0, 120)
    for k in (5, 6, 7, 100, 101, 7):
        cold = LinkService.from_scenario(scn)
        a, b = warm.edges(pos[k]), cold.edges(pos[k])
        for name in ("a", "b", "sat", "rate_hz"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_candidate_lists_grow_when_full(small_scenario):
    scn = small_scenario
    link = LinkService.from_scenario(scn)
    link._cache = kernels.VisibilityCache(scn.n_satellites, 4, link.skin_rad, scn.terminals)
    pos = scn.satellite_ecef_m(9, 10)[0]
    st_ = scn.stations
    ref = service_edges_reference(pos, st_.ecef_m, st_.lat_deg, st_.lon_deg, scn.link, scn.policy, scn.terminals)
    _assert_matches_reference(_edge_dict(link.edges(pos)), ref)
    assert link._cache.capacity > 4


@settings(max_examples=20, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), n_st=st.integers(2, 150), n_sat=st.integers(1, 60),
       policy=st.sampled_from(["bpc", "mpc"]), terminals=st.integers(2, 7), hub_nearest=st.booleans(),
       step_deg=st.floats(0.0, 3.0))
def test_moving_satellites_equal_the_reference(seed, n_st, n_sat, policy, terminals, hub_nearest, step_deg):
    # random stations in a patch; the satellites drift between calls by up to
    # a few degrees, so lists are reused, rebuilt, or both
    rng = np.random.default_rng(seed)
    lat = rng.uniform(-20, 20, n_st)
    lon = rng.uniform(-20, 20, n_st)
    st_ecef = geodetic_to_ecef(lat, lon, 0.0)
    link_model = LinkModel.from_config({"min_rate_hz": 50.0})
    sl = rng.uniform(-20, 20, n_sat)
    so = rng.uniform(-20, 20, n_sat)
    alt = rng.uniform(500e3, 1400e3, n_sat)
    drift = rng.normal(size=(n_sat, 2))
    ls = LinkService(st_ecef, link_model, policy, terminals, hub_nearest, n_sat, 1400e3,
                     station_lat_deg=lat, station_lon_deg=lon)
    hood = "hub_nearest" if hub_nearest else "satellite_nearest"
    for i in range(3):
        sat = geodetic_to_ecef(sl + i * step_deg * drift[:, 0], so + i * step_deg * drift[:, 1], alt)
        ref = service_edges_reference(sat, st_ecef, lat, lon, link_model, policy, terminals, hood)
        _assert_matches_reference(_edge_dict(ls.edges(sat)), ref)


@settings(max_examples=30, deadline=None, derandomize=True)
@given(x=st.lists(st.floats(-745.0, 700.0), min_size=1, max_size=40))
def test_vectorised_exp_is_within_an_ulp_of_libm(x):
    got = kernels.exp_fast(np.array(x))
    want = np.exp(np.array(x))
    # 2 ulp: Cody-Waite reduction plus a degree-13 Taylor polynomial
    normal = want > 1e-300
    np.testing.assert_allclose(got[normal], want[normal], rtol=4.5e-16, atol=0)
    assert np.all(got[~normal] < 1e-300)


def test_window_fill_bisection_equals_a_linear_scan():
    rng = np.random.default_rng(0)
    for _ in range(50):
        n = int(rng.integers(1, 30))
        rec_w = np.sort(rng.choice(1000, n, replace=False))[::-1].astype(np.int64)
        rec_p = np.sort(rng.integers(0, 100, n)).astype(np.int64)
        rec_l = np.sort(rng.integers(1, 50, n)).astype(np.int64)
        need_p = rng.integers(0, 110, 3).astype(np.int64)
        need_l = rng.integers(0, 55, 3).astype(np.int64)
        j = int(rec_w[0])
        accum = np.full((6, j + 1), -1, np.int64)
        kernels.fill_accumulation(j, rec_w, rec_p, rec_l, need_p, need_l, np.zeros(6, np.int64), accum)
        for r in range(6):
            vals, need = (rec_p, need_p[r]) if r < 3 else (rec_l, need_l[r - 3])
            hit = np.flatnonzero(vals >= need)
            if hit.size == 0:
                assert (accum[r] == -1).all()
            else:
                s_star = int(rec_w[hit[0]])
                np.testing.assert_array_equal(accum[r, :s_star + 1], j - np.arange(s_star + 1))
                assert (accum[r, s_star + 1:] == -1).all()


def test_footprint_lambda_matches_the_earth_helper():
    from satqnet_core.earth import R_EARTH_M, footprint_central_angle_rad

    for h in (300e3, 550e3, 1400e3, 36000e3):
        got = kernels.footprint_lambda_rad(R_EARTH_M + h, R_EARTH_M, math.radians(57.0))
        assert got == pytest.approx(float(footprint_central_angle_rad(h, math.radians(57.0))), abs=1e-15)
    assert kernels.footprint_lambda_rad(R_EARTH_M * 0.5, R_EARTH_M, 1.0) == math.pi


def test_bench_functions_run_on_tiny_cases(tmp_path):
    ref = bench.reference_comparison(epochs=4, planes=6, sats_per_plane=5, d_eq_km=2500.0)
    assert ref["identical"] is True
    assert ref["reference_ms_per_epoch"] > 0 and ref["fast_ms_per_epoch"] > 0
    assert ref["fast_epochs"] == 80 and ref["speedup"] > 0 and ref["speedup_short"] > 0  # 20 x 4 epochs, steady
    rows = bench.scaling_table(n_sats=(60,), n_stations=(40, 90), epochs=3)
    assert [r["n_stations_target"] for r in rows] == [40, 90]
    assert all(r["epochs_per_s"] > 0 and r["visible_pairs_per_epoch"] >= 0 for r in rows)
    vis = bench.visibility_benchmark(epochs=3, planes=6, sats_per_plane=4, n_stations=20)
    assert vis["pairs_per_epoch"] >= 0 and vis["speedup"] > 0
    win = bench.window_benchmark(epochs=30, windows=((10,), (30,), (1, 10, 30)), config_overrides=SMALL)
    assert [w["windows_n"] for w in win["cases"]] == [[10], [30], [1, 10, 30]]
    thr = bench.thread_scaling(load_config(overrides=SMALL), (1, 2, 3), n_epochs=40, repeats=1)
    assert thr["identical"] is True and thr["n_epochs"] == 40
    assert set(thr["ratio_vs_1"]) == {"1", "2", "3"} and thr["ratio_vs_1"]["1"] == 1.0
    fus = bench.fusion_benchmark(load_config(overrides=SMALL), n_epochs=20)
    assert fus["identical"] is True and fus["n_configs"] == 6 and fus["fused"]["cpu_s"] > 0
    out = tmp_path / "results.json"
    bench.write_results(out, {"scaling": rows})
    assert "scaling" in bench.read_results(out)
    png = tmp_path / "scaling.png"
    bench.plot_scaling(rows, png)
    assert png.stat().st_size > 0


def test_threaded_edge_arrays_grow_from_any_size(small_scenario, monkeypatch):
    from satqnet_core import engine

    init = engine._EdgeChunk.__init__
    monkeypatch.setattr(engine._EdgeChunk, "__init__", lambda self, n, capacity: init(self, n, 8))
    assert_traces_equal(run_trace(small_scenario, threads=2, block_epochs=9), per_epoch_trace(small_scenario))
