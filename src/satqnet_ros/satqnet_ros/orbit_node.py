"""Orbit node: /clock epoch -> satellite ECEF positions (``satellites``).

Parameters -> :class:`satqnet_core.scenario.Scenario` -> on each /clock
message on the epoch grid, the positions of epoch k from
:meth:`Scenario.satellite_ecef_m` (MODEL.md s2), published as the
``satellites`` table (x, y, z float32 and x64, y64, z64 float64 metres in
``earth``; shell, plane, slot) stamped with the epoch's sim time.

Positions are propagated in blocks of ``block_epochs`` aligned exactly as
the batch engine's (``run_trace`` blocks of
:data:`~satqnet_core.engine.BATCH_BLOCK_EPOCHS`), so both front-ends feed the
link model bit-identical coordinates; the block is cached, so a resent clock
costs no propagation.
"""

import numpy as np
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2

from satqnet_core.engine import BATCH_BLOCK_EPOCHS
from satqnet_core.scenario import Scenario

from . import common
from .messages import SATELLITE_DTYPE, MessageError, SimTime, set_ecef_m, to_cloud
from .integrity import Counters, PublisherPin
from .pipeline_watch import ClockWatch, Heartbeat, startup_line

__all__ = ["OrbitNode", "main"]


class OrbitNode(Node):
    """Publishes ``satellites`` for every /clock epoch.

    Parameters
    ----------
    **kwargs
        Passed to ``rclpy.node.Node`` (context, parameter_overrides, ...).
    """

    def __init__(self, **kwargs):
        kwargs.setdefault("namespace", common.NAMESPACE)
        super().__init__("orbit_node", **kwargs)
        common.declare_config_parameters(self)
        common.default_sim_time(self)
        self.declare_parameter("block_epochs", BATCH_BLOCK_EPOCHS, common.int_range(
            1, 4096, f"epochs propagated per vectorised call; {BATCH_BLOCK_EPOCHS} matches `satqnet run` bit for bit; "
            "read at startup", read_only=True))
        self.add_on_set_parameters_callback(
            lambda params: common.refuse_config_changes(params, self._check_param))

        cfg = common.load_node_config(self)
        self.scenario = Scenario.from_config(cfg)
        self.sim = SimTime.from_config(cfg)
        self.n_epochs = self.scenario.n_epochs
        c = self.scenario.constellation
        self._table = np.zeros(self.scenario.n_satellites, SATELLITE_DTYPE)
        self._table["shell"] = c.shell_id
        self._table["plane"] = c.plane_id
        self._table["slot"] = c.slot_id
        self._block = (-1, -1)
        self._pos = None
        self.published = 0
        self.rejected = 0
        self.clock_gaps = 0
        self.last_k = -1

        self._pub = self.create_publisher(PointCloud2, "satellites", common.QOS_EPOCH)
        self._sub = self.create_subscription(Clock, "/clock", self._on_clock, common.QOS_CLOCK_SUB)
        self._diag = common.Diagnostics(self, self._diagnostics)
        self.integrity = Counters()
        self._pin = PublisherPin(self, "/clock", "controller_node", self.integrity)
        self._heartbeat = Heartbeat(self, cfg, lambda: self.last_k, lambda: {
            "rejected": self.rejected, "forged": self.integrity.forged, "foreign": self.integrity.foreign})
        self._clock_watch = ClockWatch(self, "/clock")
        startup_line(self, cfg, f"{self.scenario.n_satellites} satellites, {self.n_epochs} epochs of "
                     f"{self.scenario.step_s:g} s")

    def _check_param(self, p):
        if p.name == "block_epochs":
            return "block_epochs is read at startup only"
        return None

    def positions_ecef_m(self, k):
        """(n_sat, 3) ECEF positions of epoch k, metres (cached per block)."""
        n = int(self.get_parameter("block_epochs").value)
        k0 = (k // n) * n
        if self._block[0] != k0:
            k1 = min(self.n_epochs, k0 + n)
            self._pos = self.scenario.satellite_ecef_m(k0, k1)
            self._block = (k0, k1)
        return self._pos[k - k0]

    def _on_clock(self, msg):
        self._pin.check()
        try:
            k = self.sim.epoch(msg.clock)
        except MessageError as exc:
            self.rejected += 1
            self.get_logger().error(f"/clock rejected: {exc}", throttle_duration_sec=5.0)
            return
        if not 0 <= k < self.n_epochs:
            self.rejected += 1
            self.get_logger().warn(f"/clock epoch {k} outside the trace 0..{self.n_epochs - 1}: ignored",
                                   throttle_duration_sec=5.0)
            return
        if self.last_k >= 0 and k > self.last_k + 1:
            self.clock_gaps += 1  # epochs between last_k and k never came (lost, or skipped in realtime)
        t = set_ecef_m(self._table, self.positions_ecef_m(k))
        self._pub.publish(to_cloud(t, self.sim.stamp(k)))
        self.published += 1
        self.last_k = k

    def _diagnostics(self):
        level = common.WARN if (self.rejected or self._clock_watch.problem) else common.OK
        values = {"epoch": self.last_k, "published": self.published, "rejected_clock": self.rejected,
                  "clock_gaps": self.clock_gaps,
                  "satellites": self.scenario.n_satellites}
        return level, self._clock_watch.problem or f"epoch {self.last_k}", values


def main(args=None):
    """Executable ``orbit_node``."""
    return common.run_node(OrbitNode, args, "orbit_node")


if __name__ == "__main__":
    raise SystemExit(main())
