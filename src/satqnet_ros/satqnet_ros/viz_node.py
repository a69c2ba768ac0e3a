"""Viz node: ``satellites`` + ``ground_stations`` + ``edges`` -> ``markers`` for RViz/Foxglove.

Parameters -> Scenario (city names, rate scale) -> on a wall-clock timer of
``rate_hz`` (default 2 Hz), the latest epoch for which both the satellites
and the edges have arrived is drawn with :func:`satqnet_core.scene.build_scene`
and published as one ``visualization_msgs/MarkerArray`` (frame ``earth``,
metres, stamped with the epoch's sim time).

The node only subscribes: its callbacks store the last few messages, all the
decoding and marker building happen on the timer, and nothing it does is
waited for by the controller, so it never holds back lockstep; at a fast
lockstep it simply skips the epochs between two frames. A frame is written
as CDR bytes from the numpy arrays (:func:`markers.marker_array_cdr`, about
1 ms for the baseline), so the timer holds the executor it may share with the
pipeline only briefly.
"""

import struct
from collections import OrderedDict

from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray

from satqnet_core.errors import ConfigError
from satqnet_core.scenario import Scenario
from satqnet_core.scene import build_scene, pair_stations

from . import common
from .markers import marker_array_cdr
from .messages import EDGE_DTYPE, SATELLITE_DTYPE, STATION_DTYPE, MessageError, ecef_m, from_cloud

__all__ = ["VizNode", "QOS_MARKERS", "scene_of_messages", "main"]

QOS_MARKERS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)
_KEEP = 8  # satellites messages kept while their edges are on the way


def _stamp_key(cdr):
    """(sec, nanosec) of a serialized stamped message: the header's stamp opens the CDR payload."""
    return struct.unpack_from("<iI", cdr, 4)


def scene_of_messages(sat_msg, station_msg, edge_msg, rate_range_hz, pair=None):
    """Layers of one epoch from its three PointCloud2 messages (see :func:`build_scene`)."""
    sats = from_cloud(sat_msg, SATELLITE_DTYPE)
    st = from_cloud(station_msg, STATION_DTYPE)
    e = from_cloud(edge_msg, EDGE_DTYPE)
    return build_scene(ecef_m(sats), sats["shell"], ecef_m(st), st["n_cities"], e["station_a"], e["station_b"],
                       e["satellite"], e["rate_hz"], rate_range_hz, pair)


class VizNode(Node):
    """Publishes ``markers`` at ``rate_hz`` wall-clock from the twin's tables."""

    def __init__(self, **kwargs):
        kwargs.setdefault("namespace", common.NAMESPACE)
        super().__init__("viz_node", **kwargs)
        common.declare_config_parameters(self)
        self.declare_parameter("rate_hz", 2.0, common.float_range(
            0.1, 60.0, "wall-clock marker rate, Hz; epochs between two frames are skipped"))
        self.declare_parameter("city_pair", ["", ""], common.describe(
            "two city names of the traffic matrix whose fewest-hop path is drawn (namespace `path`); "
            "empty strings: none"))
        self.add_on_set_parameters_callback(lambda params: common.refuse_config_changes(params, self._check))

        cfg = common.load_node_config(self)
        self.scenario = Scenario.from_config(cfg)
        self.rate_range_hz = (self.scenario.link.min_rate_hz, self.scenario.link.source_rate_hz)
        self.pair = self._pair(self.get_parameter("city_pair").value)
        self._sats = OrderedDict()
        self._edges = OrderedDict()
        self._stations = None
        self._drawn_key = None
        self._previous = ()
        self.published = 0
        self.rejected = 0
        self.last_stamp = None

        self._pub = self.create_publisher(MarkerArray, "markers", QOS_MARKERS)
        # raw: a callback keeps the bytes; only the epoch drawn is ever deserialized
        self.create_subscription(PointCloud2, "satellites", self._on_sats, common.QOS_LATEST, raw=True)
        self.create_subscription(PointCloud2, "edges", self._on_edges, common.QOS_LATEST, raw=True)
        self.create_subscription(PointCloud2, "ground_stations", self._on_stations, common.QOS_LATCHED)
        self._timer = common.WallTimer.create(self, 1.0 / float(self.get_parameter("rate_hz").value), self.draw)
        self._diag = common.Diagnostics(self, self._diagnostics)

    def _pair(self, names):
        names = [n for n in names if n]
        return pair_stations(self.scenario.cities.name, self.scenario.city_station, names)

    def _check(self, p):
        if p.name == "city_pair":
            try:
                self.pair = self._pair(p.value)
            except ConfigError as exc:
                return str(exc)
        if p.name == "rate_hz":
            self._timer.timer_period_ns = int(1e9 / float(p.value))
        return None

    @staticmethod
    def _store(buf, data):
        buf[_stamp_key(data)] = data
        while len(buf) > _KEEP:
            buf.popitem(last=False)

    def _on_sats(self, msg):
        self._store(self._sats, msg)

    def _on_edges(self, msg):
        self._store(self._edges, msg)

    def _on_stations(self, msg):
        self._stations = msg

    def draw(self):
        """Publish the newest epoch with satellites, edges and stations (no-op when nothing new)."""
        if self._stations is None:
            return False
        keys = [k for k in reversed(self._edges) if k in self._sats]
        if not keys or keys[0] == self._drawn_key:
            return False
        k = keys[0]
        try:
            sat_msg = deserialize_message(self._sats[k], PointCloud2)
            edge_msg = deserialize_message(self._edges[k], PointCloud2)
            layers = scene_of_messages(sat_msg, self._stations, edge_msg, self.rate_range_hz, self.pair)
        except (MessageError, IndexError) as exc:
            self.rejected += 1
            self._drawn_key = k
            self.get_logger().error(f"epoch not drawn: {exc}", throttle_duration_sec=5.0)
            return False
        # serialized straight from the arrays: ~1 ms instead of ~300 ms of per-point message objects
        self._pub.publish(marker_array_cdr(layers, edge_msg.header.stamp, self._previous))
        self._previous = tuple(layer.name for layer in layers)
        self._drawn_key = k
        self.last_stamp = edge_msg.header.stamp
        self.published += 1
        return True

    def _diagnostics(self):
        level = common.WARN if self.rejected else common.OK
        return level, f"{self.published} frames", {"frames": self.published, "rejected": self.rejected,
                                                   "rate_hz": self.get_parameter("rate_hz").value}


def main(args=None):
    """Executable ``viz_node``."""
    return common.run_node(VizNode, args, "viz_node")


if __name__ == "__main__":
    raise SystemExit(main())
