"""Markers of the twin: counts and colours against the same epoch's tables.

The scene (satqnet_core.scene) is checked against the link-service stage and
the networkx metrics of the same epoch; the viz node's MarkerArray against
the satellites/edges/ground_stations messages it was drawn from.
"""

import pathlib
import sys

import numpy as np
import pytest

from satqnet_core.config import load_config
from satqnet_core.engine import LinkService
from satqnet_core.errors import ConfigError
from satqnet_core.graph import epoch_metrics_reference
from satqnet_core.scenario import Scenario
from satqnet_core import scene

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
SMALL = ["time.horizon_s=120", "constellation.planes=12", "constellation.sats_per_plane=10",
         "analysis.windows_s=[1, 10, 60]"]
DEADLINE_S = 60.0


@pytest.fixture(scope="module")
def epoch():
    cfg = load_config(None, SMALL)
    sc = Scenario.from_config(cfg)
    link = LinkService.from_scenario(sc)
    k = 30
    sat = sc.satellite_ecef_m(k, k + 1)[0]
    e = link.edges(sat)
    return {"sc": sc, "sat": sat, "edges": e,
            "range": (sc.link.min_rate_hz, sc.link.source_rate_hz)}


def _by_name(layers):
    return {layer.name: layer for layer in layers}


def test_scene_counts_and_colours_match_the_epoch(epoch):
    sc, sat, e = epoch["sc"], epoch["sat"], epoch["edges"]
    assert len(e) > 0, "the test epoch needs service edges"
    layers = _by_name(scene.build_scene(sat, sc.constellation.shell_id, sc.stations.ecef_m, sc.station_cities,
                                        e.a, e.b, e.sat, e.rate_hz, epoch["range"]))
    sats = layers["satellites"]
    assert len(sats) == sc.n_satellites and np.array_equal(sats.points_m, sat)
    shell = np.asarray(sc.constellation.shell_id)
    assert np.allclose(sats.colors[:, :3], scene.SHELL_COLORS[shell % len(scene.SHELL_COLORS)])
    n_city_st = int((sc.station_cities > 0).sum())
    assert len(layers["cities"]) == n_city_st and len(layers["stations"]) == sc.n_stations - n_city_st
    assert np.allclose(layers["cities"].colors, scene.CITY_COLOR)
    links = layers["links"]
    assert len(links) == 2 * len(e)
    assert np.array_equal(links.points_m[0::2], sc.stations.ecef_m[e.a])
    assert np.array_equal(links.points_m[1::2], sc.stations.ecef_m[e.b])
    assert np.array_equal(links.colors[0::2], scene.rate_colors(e.rate_hz, epoch["range"]))
    ref = epoch_metrics_reference(sc.n_stations, e.a, e.b, e.rate_hz, sc.city_station)
    assert len(layers["lcc"]) == ref["lcc_size"]
    # the cities' component holds at least as many cities as any other component
    comp = scene.components(sc.n_stations, e.a, e.b)
    members = {tuple(p) for p in layers["city_component"].points_m.tolist()}
    in_comp = np.array([tuple(p) in members for p in sc.stations.ecef_m.tolist()])
    cities_in = sc.station_cities[in_comp].sum()
    assert all(cities_in >= sc.station_cities[comp == c].sum() for c in np.unique(comp))
    assert "path" not in layers


def test_rate_colours_follow_a_log_scale():
    lo, hi = 1.0, 1e6
    c = scene.rate_colors([0.5, 1.0, 1e3, 1e6, 1e9], (lo, hi))
    assert np.array_equal(c[0], c[1]) and np.array_equal(c[3], c[4])  # clipped at the ends
    assert np.allclose(c[2, :3], scene._RATE_STOPS[2])  # 1e3 is half-way on a log scale
    with pytest.raises(ValueError):
        scene.rate_colors([1.0], (0.0, 1.0))


def test_path_runs_through_the_serving_satellites(epoch):
    sc, sat, e = epoch["sc"], epoch["sat"], epoch["edges"]
    comp = scene.components(sc.n_stations, e.a, e.b)
    # a connected pair of stations two hops apart, if any; else one hop
    src, dst = int(e.a[0]), int(e.b[0])
    hops = scene.station_path(sc.n_stations, e.a, e.b, src, dst)
    assert hops == [src, dst]
    layers = _by_name(scene.build_scene(sat, sc.constellation.shell_id, sc.stations.ecef_m, sc.station_cities,
                                        e.a, e.b, e.sat, e.rate_hz, epoch["range"], (src, dst)))
    path = layers["path"].points_m
    assert np.array_equal(path, np.array([sc.stations.ecef_m[src], sat[e.sat[0]], sc.stations.ecef_m[dst]]))
    lone = int(np.flatnonzero(np.bincount(comp) == 1)[0])
    assert scene.station_path(sc.n_stations, e.a, e.b, src, lone) == []


def test_city_pair_by_name(epoch):
    sc = epoch["sc"]
    names = list(sc.cities.name)
    assert scene.pair_stations(names, sc.city_station, []) is None
    assert scene.pair_stations(names, sc.city_station, names[:2]) == tuple(int(s) for s in sc.city_station[:2])
    with pytest.raises(ConfigError, match="city_pair"):
        scene.pair_stations(names, sc.city_station, [names[0], "Atlantis"])


# --- the ROS node -----------------------------------------------------------------------------------

def test_viz_node_markers_match_the_messages_of_their_epoch(rclpy_context, epoch):
    rclpy = pytest.importorskip("rclpy")
    try:
        import satqnet_ros  # noqa: F401
    except ImportError:
        sys.path.insert(0, str(REPO_ROOT / "src" / "satqnet_ros"))
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from rosutil import spin_until
    from sensor_msgs.msg import PointCloud2
    from visualization_msgs.msg import Marker, MarkerArray

    from satqnet_ros import common, messages
    from satqnet_ros.link_service_node import LinkServiceNode
    from satqnet_ros.orbit_node import OrbitNode
    from satqnet_ros.viz_node import QOS_MARKERS, VizNode

    sc = epoch["sc"]
    names = list(sc.cities.name)
    params = [Parameter("overrides", Parameter.Type.STRING_ARRAY, SMALL), Parameter("use_sim_time", value=True)]
    nodes = [OrbitNode(context=rclpy_context, parameter_overrides=params),
             LinkServiceNode(context=rclpy_context, parameter_overrides=params),
             VizNode(context=rclpy_context, parameter_overrides=params + [
                 Parameter("rate_hz", value=20.0), Parameter("city_pair", value=names[:2])])]
    probe = rclpy.create_node("probe", context=rclpy_context)
    nodes.append(probe)
    ex = SingleThreadedExecutor(context=rclpy_context)
    for n in nodes:
        ex.add_node(n)
    try:
        got = {"satellites": {}, "edges": {}, "markers": []}
        key = lambda m: (m.header.stamp.sec, m.header.stamp.nanosec)  # noqa: E731
        probe.create_subscription(PointCloud2, "/satqnet/satellites",
                                  lambda m: got["satellites"].__setitem__(key(m), m), common.QOS_EPOCH)
        probe.create_subscription(PointCloud2, "/satqnet/edges",
                                  lambda m: got["edges"].__setitem__(key(m), m), common.QOS_EPOCH)
        probe.create_subscription(MarkerArray, "/satqnet/markers", got["markers"].append, QOS_MARKERS)
        clock = probe.create_publisher(Clock, "/clock", common.QOS_CLOCK)
        sim = messages.SimTime.from_config(load_config(None, SMALL))
        assert spin_until(ex, lambda: clock.get_subscription_count() > 0, DEADLINE_S)
        clock.publish(sim.clock(30))
        assert spin_until(ex, lambda: got["markers"], DEADLINE_S)
        arr = got["markers"][-1]
        k = key(arr.markers[0])
        assert k == (sim.stamp(30).sec, sim.stamp(30).nanosec)
        by_ns = {m.ns: m for m in arr.markers}
        assert all(m.header.frame_id == "earth" for m in arr.markers)
        sats = messages.from_cloud(got["satellites"][k], messages.SATELLITE_DTYPE)
        edges = messages.from_cloud(got["edges"][k], messages.EDGE_DTYPE)
        assert by_ns["satellites"].type == Marker.SPHERE_LIST
        assert len(by_ns["satellites"].points) == len(sats) == sc.n_satellites
        assert [p.x for p in by_ns["satellites"].points] == messages.ecef_m(sats)[:, 0].tolist()
        colours = np.array([[c.r, c.g, c.b] for c in by_ns["satellites"].colors])
        assert np.allclose(colours, scene.SHELL_COLORS[sats["shell"] % len(scene.SHELL_COLORS)], atol=1e-6)
        assert by_ns["links"].type == Marker.LINE_LIST and len(by_ns["links"].points) == 2 * len(edges)
        want = scene.rate_colors(edges["rate_hz"], epoch["range"])
        got_c = np.array([[c.r, c.g, c.b, c.a] for c in by_ns["links"].colors[0::2]])
        assert np.allclose(got_c, want, atol=1e-6)
        assert len(by_ns["stations"].points) + len(by_ns["cities"].points) == sc.n_stations
        assert by_ns["earth"].type == Marker.SPHERE
        ref = epoch_metrics_reference(sc.n_stations, edges["station_a"], edges["station_b"], edges["rate_hz"],
                                      sc.city_station)
        assert len(by_ns["lcc"].points) == ref["lcc_size"]
    finally:
        ex.shutdown()
        for n in nodes:
            n.destroy_node()


def test_marker_cdr_bytes_equal_rclpy_serialization(epoch):
    pytest.importorskip("rclpy")
    try:
        import satqnet_ros  # noqa: F401
    except ImportError:
        sys.path.insert(0, str(REPO_ROOT / "src" / "satqnet_ros"))
    from builtin_interfaces.msg import Time
    from rclpy.serialization import deserialize_message, serialize_message
    from visualization_msgs.msg import MarkerArray

    from satqnet_ros.markers import marker_array, marker_array_cdr

    def same(data, msg):
        # padding bytes of rclpy's serializer are not zeroed: compare lengths and decoded messages
        return len(data) == len(serialize_message(msg)) and deserialize_message(data, MarkerArray) == msg

    sc, sat, e = epoch["sc"], epoch["sat"], epoch["edges"]
    layers = scene.build_scene(sat, sc.constellation.shell_id, sc.stations.ecef_m, sc.station_cities,
                               e.a, e.b, e.sat, e.rate_hz, epoch["range"], (int(e.a[0]), int(e.b[0])))
    stamp = Time(sec=1767225630, nanosec=250_000_000)
    for previous in ((), ("path", "old_layer")):
        assert same(marker_array_cdr(layers, stamp, previous), marker_array(layers, stamp, previous))
    empty = scene.build_scene(sat, sc.constellation.shell_id, sc.stations.ecef_m, sc.station_cities,
                              e.a[:0], e.b[:0], e.sat[:0], e.rate_hz[:0], epoch["range"])
    assert same(marker_array_cdr(empty, stamp, ("path",)), marker_array(empty, stamp, ("path",)))
