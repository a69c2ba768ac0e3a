"""satqnet_core.queries: exact waits of any city subset, threshold, window and start; paths in G_k.

References are independent of the engine's label/union machinery: networkx
components of the explicit window-union graphs built from the per-epoch edge
lists, and networkx maximum spanning trees for the widest paths. The edge
lists are the per-epoch path of the batch engine (LinkService.edges on
Scenario.satellite_ecef_m in the batch's blocks, bit-identical to run_trace);
the all-cities answers are checked against the batch trace itself.
"""

import math

import networkx as nx
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from satqnet_core.config import load_config
from satqnet_core.engine import BATCH_BLOCK_EPOCHS, LinkService, run_trace
from satqnet_core.graph import required_count
from satqnet_core.queries import QueryEngine, QueryError, connected_pairs, station_labels, union_labels
from satqnet_core.scenario import Scenario
from satqnet_core.waits import forward_waits

# 480 satellites over 120 s: city pairs come and go (finite and censored waits both occur)
QCFG = ["time.horizon_s=120", "constellation.planes=24", "constellation.sats_per_plane=20",
        "analysis.windows_s=[1, 10, 60]"]
WINDOWS_N = (1, 2, 5, 10, 60, 120)


@pytest.fixture(scope="module")
def ref():
    cfg = load_config(None, QCFG)
    scenario = Scenario.from_config(cfg)
    trace = run_trace(scenario)
    link = LinkService.from_scenario(scenario)
    K = scenario.n_epochs
    edges = []
    for k0 in range(0, K, BATCH_BLOCK_EPOCHS):
        pos = scenario.satellite_ecef_m(k0, min(K, k0 + BATCH_BLOCK_EPOCHS))
        edges.extend(link.edges(p) for p in pos)
    # components of every window union [k, min(K, k+n)) by networkx, grown one epoch at a time
    comp = {}
    for k in range(K):
        g = nx.Graph()
        g.add_nodes_from(range(scenario.n_stations))
        for t in range(k, K):
            g.add_edges_from(zip(edges[t].a.tolist(), edges[t].b.tolist()))
            n = t - k + 1
            if n in WINDOWS_N or t == K - 1:
                lab = np.empty(scenario.n_stations, np.int64)
                for ci, c in enumerate(nx.connected_components(g)):
                    lab[list(c)] = ci
                for m in WINDOWS_N:
                    if m == n or (t == K - 1 and m > n):
                        comp[(m, k)] = lab
    return {"cfg": cfg, "scenario": scenario, "trace": trace, "edges": edges, "comp": comp,
            "engine": QueryEngine(Scenario.from_config(cfg))}


def _reference_waits(ref, cities, theta, n):
    """Forward waits (s) of every start epoch, from the networkx components."""
    sc = ref["scenario"]
    st_ = sc.city_station[np.asarray(cities)]
    m = len(cities)
    need = required_count(theta, m * (m - 1) // 2)
    up = np.zeros(sc.n_epochs, bool)
    for k in range(sc.n_epochs):
        lab = ref["comp"][(n, k)][st_]
        pairs = sum(int(lab[i] == lab[j]) for i in range(m) for j in range(i + 1, m))
        up[k] = pairs >= need
    return forward_waits(up, sc.step_s)


def test_all_cities_equal_the_batch_trace(ref):
    q, trace, sc = ref["engine"], ref["trace"], ref["scenario"]
    allc = q.city_set([])
    for wi, n in enumerate(trace.windows_n):
        for ti, theta in enumerate(trace.thresholds):
            expected = forward_waits(trace.up("city", ti, wi), sc.step_s)
            got = np.array([q.wait(allc, theta, int(n), k).wait_s for k in range(sc.n_epochs)])
            np.testing.assert_array_equal(got, expected, err_msg=f"W={n} theta={theta}")


def test_labels_are_the_components_of_the_edge_lists(ref):
    q, sc = ref["engine"], ref["scenario"]
    lab = q.labels(0, sc.n_epochs)
    for k in (0, 37, sc.n_epochs - 1):
        mine = lab[k].astype(np.int64)
        theirs = ref["comp"][(1, k)]
        # the same partition: equal labels exactly where the networkx labels are equal
        assert np.array_equal(mine[:, None] == mine[None, :], theirs[:, None] == theirs[None, :])
        assert np.all(mine <= np.arange(sc.n_stations))  # the smallest station of each component


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_subset_waits_equal_the_networkx_reference(ref, data):
    q, sc = ref["engine"], ref["scenario"]
    size = data.draw(st.sampled_from([0, 2, 2, 3, 5, 12]), label="size")
    cities = (list(range(sc.n_cities)) if size == 0 else
              data.draw(st.lists(st.integers(0, sc.n_cities - 1), min_size=size, max_size=size, unique=True),
                        label="cities"))
    theta = data.draw(st.one_of(st.sampled_from([1.0, 0.5]), st.floats(1e-3, 1.0)), label="theta")
    n = data.draw(st.sampled_from(WINDOWS_N), label="window_n")
    k = data.draw(st.integers(0, sc.n_epochs - 1), label="start")
    ids = q.city_set([str(c) for c in cities]) if size else q.city_set([])
    ans = q.wait(ids, theta, n, k)
    expected = _reference_waits(ref, cities, theta, n)[k]
    assert ans.wait_s == expected
    assert ans.censored == math.isinf(expected)
    if not ans.censored:
        assert ans.epoch == k + int(round(expected / sc.step_s))


def _check_path_edges(path, edges):
    by_pair = {(int(a), int(b)): (int(s), float(r)) for a, b, s, r in zip(edges.a, edges.b, edges.sat, edges.rate_hz)}
    assert len(path.satellites) == len(path.rates_hz) == len(path.stations) - 1
    assert len(set(path.stations)) == len(path.stations)  # simple
    for u, v, s, r in zip(path.stations, path.stations[1:], path.satellites, path.rates_hz):
        assert by_pair[(min(u, v), max(u, v))] == (s, r)


def test_widest_and_fewest_hop_paths(ref):
    q, sc, edges = ref["engine"], ref["scenario"], ref["edges"]
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(80):
        k = int(rng.integers(sc.n_epochs))
        a, b = (int(x) for x in rng.choice(sc.n_cities, 2, replace=False))
        sa, sb = int(sc.city_station[a]), int(sc.city_station[b])
        e = edges[k]
        g = nx.Graph()
        g.add_nodes_from(range(sc.n_stations))
        for u, v, r in zip(e.a.tolist(), e.b.tolist(), e.rate_hz.tolist()):
            g.add_edge(u, v, rate=r)
        wide = q.path(a, b, k, "widest")
        hops = q.path(a, b, k, "hops")
        if sa == sb:
            assert wide.stations == hops.stations == [sa] and wide.bottleneck_hz == math.inf
            continue
        if not nx.has_path(g, sa, sb):
            assert not wide.connected and not hops.connected
            continue
        checked += 1
        for p in (wide, hops):
            assert p.stations[0] == sa and p.stations[-1] == sb
            _check_path_edges(p, e)
        tree = nx.maximum_spanning_tree(g, weight="rate")
        tree_path = nx.shortest_path(tree, sa, sb)
        best = min(g[u][v]["rate"] for u, v in zip(tree_path, tree_path[1:]))
        assert wide.bottleneck_hz == best
        assert len(hops.stations) - 1 == nx.shortest_path_length(g, sa, sb)
        assert hops.bottleneck_hz <= wide.bottleneck_hz
    assert checked >= 10  # the draw met enough connected pairs to mean something


def test_union_labels_and_pair_counts():
    lab = station_labels(5, np.array([0, 3]), np.array([1, 4]))
    assert lab.tolist() == [0, 0, 2, 3, 3]
    other = station_labels(5, np.array([1]), np.array([2]))
    assert union_labels(np.stack([lab, other])).tolist() == [0, 0, 0, 3, 3]
    assert connected_pairs(np.array([[0, 0, 0, 3, 3], [0, 1, 2, 3, 4]])).tolist() == [4, 0]


@settings(max_examples=60, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(1, 40), data=st.data())
def test_station_labels_equal_networkx_components(n, data):
    """Union-find labels against networkx components (label = smallest member), self-loops and repeats included."""
    m = data.draw(st.integers(0, 3 * n))
    a = np.array(data.draw(st.lists(st.integers(0, n - 1), min_size=m, max_size=m)), np.int32)
    b = np.array(data.draw(st.lists(st.integers(0, n - 1), min_size=m, max_size=m)), np.int32)
    g = nx.Graph()
    g.add_nodes_from(range(n))
    g.add_edges_from(zip(a.tolist(), b.tolist()))
    want = np.empty(n, np.int64)
    for comp in nx.connected_components(g):
        want[list(comp)] = min(comp)
    got = station_labels(n, a, b)
    assert got.dtype == np.int64 and got.tolist() == want.tolist()


@pytest.mark.parametrize("a, b", [([0, 5], [1, 2]), ([-1], [0]), ([0, 1], [2])])
def test_station_labels_refuses_bad_end_points(a, b):
    with pytest.raises(ValueError, match="end points"):
        station_labels(5, np.array(a), np.array(b))


@pytest.mark.parametrize("call, key", [
    (lambda q: q.city_set(["Atlantis", "London"]), "cities"),
    (lambda q: q.city_set(["London", "london"]), "cities"),
    (lambda q: q.city_set(["London"]), "cities"),
    (lambda q: q.city_set(["London", "999"]), "cities"),
    (lambda q: q.check_threshold(0.0), "threshold"),
    (lambda q: q.check_threshold(1.5), "threshold"),
    (lambda q: q.check_threshold(float("nan")), "threshold"),
    (lambda q: q.window_epochs(1.5), "window_s"),
    (lambda q: q.window_epochs(-1.0), "window_s"),
    (lambda q: q.window_epochs(121.0), "window_s"),
    (lambda q: q.check_epoch(120), "start"),
    (lambda q: q.check_epoch(-1), "start"),
    (lambda q: q.path(0, 1, 0, "shortest"), "metric"),
])
def test_bad_queries_name_the_field(ref, call, key):
    with pytest.raises(QueryError) as info:
        call(ref["engine"])
    text = str(info.value)
    assert text.startswith(key + " = ") and "allowed" in text and "\n" not in text


def test_names_ids_and_full_horizon_window(ref):
    q = ref["engine"]
    assert q.city_set(["New York", "1"]).tolist() == [0, 1]  # a name and an id as a string
    assert q.city_index("london") == q.city_index("London") == q.city_names.index("London")
    assert q.city_index(" 0 ") == 0
    assert q.window_epochs(0.0) == 1 and q.window_epochs(120.0) == 120


def test_forest_paths_are_widest_for_every_pair(ref):
    q, sc, edges = ref["engine"], ref["scenario"], ref["edges"]
    cities = list(range(0, sc.n_cities, 9))
    for k in (3, 64, sc.n_epochs - 1):
        paths = q.forest_paths(cities, k)
        assert len(paths) == len(cities) * (len(cities) - 1) // 2
        for (a, b), p in paths.items():
            single = q.path(a, b, k)
            assert p.connected == single.connected
            if p.connected:
                assert p.stations[0] == sc.city_station[a] and p.stations[-1] == sc.city_station[b]
                _check_path_edges(p, edges[k])
                assert p.bottleneck_hz == single.bottleneck_hz  # widest; hops may differ
