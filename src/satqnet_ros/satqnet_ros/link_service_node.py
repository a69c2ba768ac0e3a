"""Link-service node: ``satellites`` -> service edges (``edges``); ``ground_stations``.

Parameters -> Scenario -> :class:`satqnet_core.engine.LinkService` (MODEL.md
s5 visibility and Gaussian-beam rates, s6 BPC/MPC service sets). Publishes
the ground-station table once, reliable + transient-local so late joiners
get it, and for every ``satellites`` message the epoch's edge list stamped
with the same sim time. The node keeps no per-run state: a restart in the
middle of a run loses nothing (the controller resends the clock).
"""

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2

from satqnet_core.engine import LinkService
from satqnet_core.scenario import Scenario

from . import common
from .messages import (EDGE_DTYPE, SATELLITE_DTYPE, STATION_DTYPE, MessageError, SimTime, ecef_m, from_cloud,
                       set_ecef_m, to_cloud)
from .integrity import Counters, PublisherPin
from .pipeline_watch import Heartbeat, startup_line

__all__ = ["LinkServiceNode", "station_table", "edge_table", "main"]


def station_table(scenario):
    """The ``ground_stations`` rows of a scenario."""
    st = scenario.stations
    t = np.zeros(scenario.n_stations, STATION_DTYPE)
    t["id"] = np.arange(scenario.n_stations)
    t["lat_deg"] = st.lat_deg
    t["lon_deg"] = st.lon_deg
    set_ecef_m(t, st.ecef_m)
    t["n_cities"] = scenario.station_cities  # cities this station serves
    return t


def edge_table(edges):
    """The ``edges`` rows of an :class:`~satqnet_core.engine.EdgeList`."""
    t = np.empty(len(edges), EDGE_DTYPE)
    t["station_a"] = edges.a
    t["station_b"] = edges.b
    t["satellite"] = edges.sat
    t["rate_hz"] = edges.rate_hz
    return t


class LinkServiceNode(Node):
    """Turns each ``satellites`` table into that epoch's ``edges`` table."""

    def __init__(self, **kwargs):
        kwargs.setdefault("namespace", common.NAMESPACE)
        super().__init__("link_service_node", **kwargs)
        common.declare_config_parameters(self)
        common.default_sim_time(self)
        self.add_on_set_parameters_callback(common.refuse_config_changes)

        cfg = common.load_node_config(self)
        self.scenario = Scenario.from_config(cfg)
        self.sim = SimTime.from_config(cfg)
        self.link = LinkService.from_scenario(self.scenario)
        # load the numba kernels now, not on epoch 0 (the result is exact whatever came before)
        self.link.edges(self.scenario.satellite_ecef_m(0, 1)[0])
        self.published = 0
        self.rejected = 0
        self.last_k = -1
        self._pos = np.empty((self.scenario.n_satellites, 3), np.float64)

        self._stations_pub = self.create_publisher(PointCloud2, "ground_stations", common.QOS_LATCHED)
        self._stations_pub.publish(to_cloud(station_table(self.scenario), self.sim.stamp(0)))
        self._pub = self.create_publisher(PointCloud2, "edges", common.QOS_EPOCH)
        self._sub = self.create_subscription(PointCloud2, "satellites", self._on_satellites, common.QOS_EPOCH)
        self._diag = common.Diagnostics(self, self._diagnostics)
        self.integrity = Counters()
        self._pin = PublisherPin(self, "satellites", "orbit_node", self.integrity)
        self._heartbeat = Heartbeat(self, cfg, lambda: self.last_k, lambda: {
            "rejected": self.rejected, "forged": self.integrity.forged, "foreign": self.integrity.foreign})
        startup_line(self, cfg, f"{self.scenario.n_stations} ground stations, policy "
                     f"{self.scenario.policy} T = {self.scenario.terminals}")

    def _on_satellites(self, msg):
        self._pin.check()
        try:
            rows = from_cloud(msg, SATELLITE_DTYPE)
            if rows.shape[0] != self.scenario.n_satellites:
                raise MessageError(f"{rows.shape[0]} satellites; the config has {self.scenario.n_satellites}")
            k = self.sim.epoch(msg.header.stamp)
        except MessageError as exc:
            self.rejected += 1
            self.get_logger().error(f"satellites message rejected: {exc}", throttle_duration_sec=5.0)
            return
        edges = self.link.edges(ecef_m(rows, self._pos))
        self._pub.publish(to_cloud(edge_table(edges), msg.header.stamp))
        self.published += 1
        self.last_k = k

    def _diagnostics(self):
        level = common.WARN if self.rejected else common.OK
        return level, f"epoch {self.last_k}", {"epoch": self.last_k, "published": self.published,
                                                "rejected": self.rejected,
                                                "stations": self.scenario.n_stations}


def main(args=None):
    """Executable ``link_service_node``."""
    return common.run_node(LinkServiceNode, args, "link_service_node")


if __name__ == "__main__":
    raise SystemExit(main())
