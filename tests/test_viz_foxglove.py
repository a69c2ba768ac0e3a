"""The Foxglove WebSocket server: a client of our own sees the channels and decodes the messages.

The client speaks the Foxglove WebSocket protocol directly (``websockets``):
serverInfo, advertise, subscribe, binary message data (opcode 1, uint32
subscription id, uint64 log time, payload). Also the bind rules and the
shipped layout.
"""

import json
import pathlib
import socket
import struct
import sys
import threading

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("foxglove")
websockets_sync = pytest.importorskip("websockets.sync.client")
REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
try:
    import satqnet_ros  # noqa: F401
except ImportError:
    sys.path.insert(0, str(REPO_ROOT / "src" / "satqnet_ros"))

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from rosutil import spin_until  # noqa: E402
from satqnet_interfaces.msg import CityComponents, Metrics  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

from satqnet_core.config import load_config  # noqa: E402
from satqnet_core.errors import SatqnetError  # noqa: E402
from satqnet_ros import common, messages  # noqa: E402
from satqnet_ros.connectivity_node import ConnectivityNode  # noqa: E402
from satqnet_ros.foxglove_server import (LIVE_METRICS, FoxgloveServer, check_bind, layout_json,  # noqa: E402
                                         parse_bind)
from satqnet_ros.link_service_node import LinkServiceNode  # noqa: E402
from satqnet_ros.live import metrics_rows  # noqa: E402
from satqnet_ros.orbit_node import OrbitNode  # noqa: E402

SMALL = ["time.horizon_s=120", "constellation.planes=12", "constellation.sats_per_plane=10",
         "analysis.windows_s=[1, 10, 60]"]
DEADLINE_S = 60.0
N_EPOCHS = 8
WANT = ["/satqnet/metrics", "/satqnet/ground_stations", "/satqnet/cities/components", LIVE_METRICS]


class FoxgloveClient(threading.Thread):
    """Connects, records the advertised channels, subscribes to WANT, collects binary messages."""

    def __init__(self, url):
        super().__init__(daemon=True)
        self.url = url
        self.channels = {}
        self.server_info = None
        self.messages = {t: [] for t in WANT}
        self.subscribed = set()
        self.error = None
        self.stop = threading.Event()

    def run(self):
        try:
            with websockets_sync.connect(self.url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"],
                                         open_timeout=20) as ws:
                sub_topic = {}
                next_id = 1
                while not self.stop.is_set():
                    try:
                        frame = ws.recv(timeout=0.2)
                    except TimeoutError:
                        continue
                    if isinstance(frame, str):
                        msg = json.loads(frame)
                        if msg["op"] == "serverInfo":
                            self.server_info = msg
                        elif msg["op"] == "advertise":
                            subs = []
                            for ch in msg["channels"]:
                                self.channels[ch["topic"]] = ch
                                if ch["topic"] in WANT and ch["topic"] not in self.subscribed:
                                    subs.append({"id": next_id, "channelId": ch["id"]})
                                    sub_topic[next_id] = ch["topic"]
                                    self.subscribed.add(ch["topic"])
                                    next_id += 1
                            if subs:
                                ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    elif frame[0] == 1:
                        sub_id, _log_time = struct.unpack_from("<IQ", frame, 1)
                        self.messages[sub_topic[sub_id]].append(bytes(frame[13:]))
        except Exception as exc:  # noqa: BLE001 - reported by the test
            self.error = exc


def _params():
    return [Parameter("overrides", Parameter.Type.STRING_ARRAY, SMALL), Parameter("use_sim_time", value=True)]


def test_client_sees_the_channels_and_decodes_the_messages(rclpy_context):
    ctx = rclpy_context
    nodes = [OrbitNode(context=ctx, parameter_overrides=_params()),
             LinkServiceNode(context=ctx, parameter_overrides=_params()),
             ConnectivityNode(context=ctx, parameter_overrides=_params())]
    probe = rclpy.create_node("probe", context=ctx)
    nodes.append(probe)
    srv = FoxgloveServer("127.0.0.1", 0, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    for n in nodes + srv.nodes:
        ex.add_node(n)
    heard = []
    probe.create_subscription(Metrics, "/satqnet/metrics", heard.append, common.QOS_TABLE)
    clock = probe.create_publisher(Clock, "/clock", common.QOS_CLOCK)
    client = FoxgloveClient(srv.url)
    try:
        assert spin_until(ex, lambda: {"/satqnet/metrics", "/clock", "/satqnet/ground_stations"}
                          <= set(srv.tap.types), DEADLINE_S)
        assert spin_until(ex, lambda: srv.sent > 0, DEADLINE_S)  # ground_stations (latched) reached the server
        client.start()
        sim = messages.SimTime.from_config(load_config(None, SMALL))
        assert spin_until(ex, lambda: client.error or "/satqnet/ground_stations" in client.subscribed
                          and "/satqnet/metrics" in client.subscribed and LIVE_METRICS in client.subscribed
                          and probe.count_subscribers("/clock") >= 2, DEADLINE_S), client.error
        assert spin_until(ex, lambda: client.messages["/satqnet/ground_stations"], DEADLINE_S)  # resent latched
        for k in range(N_EPOCHS):
            clock.publish(sim.clock(k))
            assert spin_until(ex, lambda: len(heard) == k + 1, DEADLINE_S)
        assert spin_until(ex, lambda: len(client.messages["/satqnet/metrics"]) >= N_EPOCHS
                          and len(client.messages["/satqnet/cities/components"]) >= N_EPOCHS
                          and len(client.messages[LIVE_METRICS]) >= N_EPOCHS, DEADLINE_S), client.error
    finally:
        client.stop.set()
        client.join(timeout=10)
        srv.close()
        ex.shutdown()
        for n in nodes + srv.nodes:
            n.destroy_node()
    assert client.error is None, client.error
    from mcap_ros2._dynamic import generate_dynamic

    typed = {"/satqnet/metrics": "satqnet_interfaces/msg/Metrics",
             "/satqnet/cities/components": "satqnet_interfaces/msg/CityComponents"}
    for topic, type_name in typed.items():
        ch = client.channels[topic]
        assert (ch["encoding"], ch["schemaName"], ch["schemaEncoding"]) == ("cdr", type_name, "ros2msg")
        # the ros2msg text carries every type it uses (resolved through the ament index)
        assert "\nMSG: std_msgs/Header\n" in ch["schema"] and "\nMSG: builtin_interfaces/Time\n" in ch["schema"]
    assert client.channels["/satqnet/ground_stations"]["schemaName"] == "sensor_msgs/msg/PointCloud2"
    assert {"/clock", "/satqnet/satellites", "/satqnet/edges", "/satqnet/ground_stations"} <= set(client.channels)
    # CDR payloads are exactly what the twin published, and a client decodes them from the advertised schema alone
    got = [deserialize_message(b, Metrics) for b in client.messages["/satqnet/metrics"][:N_EPOCHS]]
    assert got == heard
    ch = client.channels["/satqnet/metrics"]
    decode = generate_dynamic(ch["schemaName"], ch["schema"])[ch["schemaName"]]
    for raw, ref in zip(client.messages["/satqnet/metrics"][:N_EPOCHS], heard):
        dyn = decode(raw)
        assert (dyn.k, dyn.city_frac, dyn.lcc_frac, dyn.n_edges, dyn.held) == (
            ref.k, ref.city_frac, ref.lcc_frac, ref.n_edges, ref.held)
        assert (dyn.header.stamp.sec, dyn.header.stamp.nanosec, dyn.header.frame_id) == (
            ref.header.stamp.sec, ref.header.stamp.nanosec, ref.header.frame_id)
        assert list(dyn.up) == list(ref.up) and list(dyn.up_threshold) == list(ref.up_threshold)
    ch = client.channels["/satqnet/cities/components"]
    decode = generate_dynamic(ch["schemaName"], ch["schema"])[ch["schemaName"]]
    for raw in client.messages["/satqnet/cities/components"][:N_EPOCHS]:
        ref = deserialize_message(raw, CityComponents)
        assert list(decode(raw).labels) == list(ref.labels) and len(ref.labels) > 0
    rows = np.concatenate([metrics_rows(m) for m in heard])
    live = [json.loads(b) for b in client.messages[LIVE_METRICS][:N_EPOCHS]]
    assert [r["k"] for r in live] == rows["k"].tolist()
    assert [r["city_frac"] for r in live] == rows["city_frac"].tolist()
    assert [r["n_edges"] for r in live] == rows["n_edges"].tolist()
    stations = deserialize_message(client.messages["/satqnet/ground_stations"][0], PointCloud2)
    assert stations.width == len(messages.from_cloud(stations, messages.STATION_DTYPE)) > 0


def test_bind_rules():
    assert parse_bind("") == ("127.0.0.1", 8765)
    assert parse_bind("localhost:9000") == ("localhost", 9000)
    with pytest.raises(SatqnetError, match="--foxglove"):
        parse_bind("127.0.0.1:99999")
    with pytest.raises(SatqnetError, match="foxglove-allow-remote"):
        check_bind("0.0.0.0", 8765)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        with pytest.raises(SatqnetError, match="cannot listen"):
            check_bind("127.0.0.1", port)
        with pytest.raises(SatqnetError):
            FoxgloveServer("127.0.0.1", port)


def test_shipped_layout_is_the_generated_one():
    shipped = (REPO_ROOT / "config" / "foxglove" / "satqnet.json").read_text()
    assert shipped == layout_json()
    layout = json.loads(shipped)
    text = json.dumps(layout)
    assert '"/satqnet/markers"' in text and '"fixedFrame": "earth"' in text
    assert "city_frac" in text and "lcc_frac" in text and "forecast" in text and "DiagnosticsSummary" in text
