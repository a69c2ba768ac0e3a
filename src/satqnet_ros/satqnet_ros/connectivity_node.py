"""Connectivity node: ``edges`` -> per-epoch metrics, window and accumulation rows.

Parameters -> Scenario -> :class:`satqnet_core.engine.Connectivity` (MODEL.md
s7 metrics, the window forest for s7 window unions and s8 accumulation).
Edge lists are pushed strictly in epoch order, each epoch once:

- ``k == next``: pushed; publishes ``metrics`` (satqnet_interfaces/Metrics),
  ``cities/components`` (CityComponents: the component label of every
  city's station in G_k), ``metrics/windows``
  (the window values that became final at k: start k - n + 1 for each window
  of n epochs, plus every clipped window at the last epoch) and
  ``metrics/accumulation`` (the A_k that became known at k; at the last
  epoch also the censored ones, accumulation_epochs = -1, inf seconds);
- ``k < next``: a duplicate, never counted again; if it is the last epoch
  pushed, the three messages of that epoch are published again (a resent
  clock in lockstep must get an answer);
- ``k > next`` while the controller runs in lockstep (its heartbeat says so):
  an epoch that overtook a lost or re-sent one (several epochs are in flight
  at once, controller parameter ``lockstep_window``); it is kept (up to
  :data:`MAX_EARLY_EPOCHS`) and pushed as soon as the epochs before it have
  come through, so the results do not depend on what was lost;
- ``k > next`` otherwise (an upstream stage skipped epochs, realtime mode):
  the missing epochs are filled with the last edge list pushed (zero-order
  hold) and flagged ``held = 1`` in their metrics rows;
- before epoch 0 of a run has been pushed, later epochs are ignored (stale
  messages of a reset run).

``~/reset`` (std_srvs/Trigger) forgets every epoch; the controller calls it
from its own ``~/reset``.
"""

import numpy as np
from rclpy.node import Node
from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import PointCloud2
from std_srvs.srv import Trigger

from satqnet_core.engine import Connectivity, EdgeList
from satqnet_core.queries import station_labels
from satqnet_core.scenario import Scenario
from satqnet_interfaces.msg import CityComponents, Metrics

from . import common
from .typed_messages import components_msg, metrics_msg
from .messages import (ACCUMULATION_DTYPE, CRITERION_CODE, EDGE_DTYPE, WINDOW_DTYPE, MessageError, SimTime,
                       from_cloud, metrics_dtype, to_cloud, up_field_name)
from .integrity import Counters, PublisherPin, check_edge_rows
from .pipeline_watch import HEARTBEAT_TOPIC, QOS_HEARTBEAT, Heartbeat, controller_mode, startup_line

__all__ = ["ConnectivityNode", "MAX_EARLY_EPOCHS", "main"]

# lockstep: epochs kept that arrived before the ones they follow (4 full windows; more are dropped
# and come again with the controller's resend)
MAX_EARLY_EPOCHS = 4 * common.EPOCH_QUEUE_DEPTH


class ConnectivityNode(Node):
    """Pushes edge lists into the window forest and publishes what it learns."""

    def __init__(self, **kwargs):
        kwargs.setdefault("namespace", common.NAMESPACE)
        super().__init__("connectivity_node", **kwargs)
        common.declare_config_parameters(self)
        common.default_sim_time(self)
        self.add_on_set_parameters_callback(common.refuse_config_changes)

        self.cfg = common.load_node_config(self)
        self.scenario = Scenario.from_config(self.cfg)
        self.sim = SimTime.from_config(self.cfg)
        self.conn = Connectivity.from_scenario(self.scenario)
        self.conn.push(EdgeList.empty())  # loads the numba kernels now; _clear() resets the forest
        station_labels(1, np.zeros(0, np.int64), np.zeros(0, np.int64))
        f = self.conn.forest
        self.n_epochs = self.scenario.n_epochs
        self.window_s = f.windows_n.astype(np.float64) * self.scenario.step_s
        self.thresholds = f.thresholds
        self.criteria = self.cfg["analysis"]["criteria"]
        self._metrics_dtype = metrics_dtype(self.thresholds, self.criteria)
        self._up_fields = [(up_field_name(c, float(t)), c, i)
                           for c in self.criteria for i, t in enumerate(self.thresholds)]
        self._up_codes = [CRITERION_CODE[c] for _, c, _ in self._up_fields]
        self._up_theta = [float(self.thresholds[i]) for _, _, i in self._up_fields]
        self._acc_crit = np.array([CRITERION_CODE["city"]] * len(self.thresholds)
                                  + [CRITERION_CODE["lcc"]] * len(self.thresholds), np.uint8)
        self._acc_theta = np.concatenate([self.thresholds, self.thresholds])
        self._clear()

        self._metrics_pub = self.create_publisher(Metrics, "metrics", common.QOS_RESULTS)
        self._components_pub = self.create_publisher(CityComponents, "cities/components", common.QOS_RESULTS)
        self._windows_pub = self.create_publisher(PointCloud2, "metrics/windows", common.QOS_RESULTS)
        self._accum_pub = self.create_publisher(PointCloud2, "metrics/accumulation", common.QOS_RESULTS)
        self._sub = self.create_subscription(PointCloud2, "edges", self._on_edges, common.QOS_EPOCH)
        self.controller_mode = None  # from the controller's heartbeats
        self._beat_sub = self.create_subscription(DiagnosticStatus, HEARTBEAT_TOPIC, self._on_beat, QOS_HEARTBEAT)
        self._reset_srv = self.create_service(Trigger, "~/reset", self._on_reset)
        self._diag = common.Diagnostics(self, self._diagnostics)
        self.integrity = Counters()
        self._pin = PublisherPin(self, "edges", "link_service_node", self.integrity)
        self._heartbeat = Heartbeat(self, self.cfg, lambda: self.next_epoch - 1, lambda: {
            "held": self.held, "rejected": self.rejected, "duplicates": self.duplicates,
            "forged": self.integrity.forged, "foreign": self.integrity.foreign})
        startup_line(self, self.cfg, f"{self.n_epochs} epochs, windows {list(self.cfg['analysis']['windows_s'])} s, "
                     f"{len(self.thresholds)} thresholds")

    def _clear(self):
        self.conn.reset()
        self._acc_ptr = np.zeros(2 * len(self.thresholds), np.int64)
        self._last_edges = EdgeList.empty()
        self._last_msgs = None
        self._early = {}  # lockstep: epoch -> EdgeList that arrived before epoch next
        self.early = 0  # epochs kept that way (each waited for a lost or re-sent one)
        self.duplicates = 0
        self.held = 0
        self.stale = 0
        self.rejected = 0

    @property
    def next_epoch(self):
        return self.conn.next_epoch

    def _on_beat(self, msg):
        mode = controller_mode(msg)
        if mode is not None:
            self.controller_mode = mode

    def _on_reset(self, request, response):
        self._clear()
        response.success = True
        response.message = "connectivity state cleared; waiting for epoch 0"
        self.get_logger().info("reset: waiting for epoch 0")
        return response

    def _on_edges(self, msg):
        self._pin.check()
        try:
            rows = from_cloud(msg, EDGE_DTYPE)
            k = self.sim.epoch(msg.header.stamp)
            if not 0 <= k < self.n_epochs:
                raise MessageError(f"epoch {k} outside the trace 0..{self.n_epochs - 1}")
            reason = check_edge_rows(rows, self.scenario.n_stations, self.scenario.n_satellites)
            if reason:
                raise MessageError(reason)
        except MessageError as exc:
            self.rejected += 1
            self.get_logger().error(f"edges message rejected: {exc}", throttle_duration_sec=5.0)
            return
        nxt = self.next_epoch
        if k < nxt:
            self.duplicates += 1
            if k == nxt - 1 and self._last_msgs is not None:
                for pub, m in zip((self._metrics_pub, self._windows_pub, self._accum_pub, self._components_pub),
                                  self._last_msgs):
                    pub.publish(m)
            return
        if k > nxt and nxt == 0:
            self.stale += 1
            return
        edges = EdgeList(rows["station_a"].astype(np.int32), rows["station_b"].astype(np.int32),
                         rows["satellite"].astype(np.int32), np.ascontiguousarray(rows["rate_hz"]))
        if k > nxt:
            if self.controller_mode == "lockstep":
                if len(self._early) < MAX_EARLY_EPOCHS or k in self._early:
                    self._early[k] = edges
                    self.early += 1
                return
            self.get_logger().warn(f"epochs {nxt}..{k - 1} missing upstream: held at epoch {nxt - 1}'s edges",
                                   throttle_duration_sec=5.0)
            for _ in range(nxt, k):
                self.held += 1
                self._push(self._last_edges, held=True)
        self._push(edges, held=False)
        while self.next_epoch in self._early:  # epochs that came early, now in order
            self._push(self._early.pop(self.next_epoch), held=False)
        for j in [j for j in self._early if j < self.next_epoch]:  # passed by a hold: never pushed again
            del self._early[j]

    def _push(self, edges, held):
        m = self.conn.push(edges)
        j = m["k"]
        f = self.conn.forest
        rec = np.zeros(1, self._metrics_dtype)
        for key in ("k", "t_s", "lcc_frac", "city_frac", "S", "E", "n_edges"):
            rec[key] = m[key]
        rec["city_pairs"] = f.inst_pairs[j]
        rec["lcc_size"] = f.inst_lcc[j]
        rec["held"] = held
        for name, crit, i in self._up_fields:
            rec[name] = (f.inst_pairs[j] >= f.need_pairs[i]) if crit == "city" else (f.inst_lcc[j] >= f.need_lcc[i])
        stamp = self.sim.stamp(j)
        # metrics first: the controller publishes the next epoch as soon as they arrive
        metrics = metrics_msg(rec[0], self._up_codes, self._up_theta, [rec[0][n] for n, _, _ in self._up_fields],
                              stamp)
        self._metrics_pub.publish(metrics)
        windows = to_cloud(self._window_rows(j), stamp)
        self._windows_pub.publish(windows)
        accumulation = to_cloud(self._accumulation_rows(j), stamp)
        self._accum_pub.publish(accumulation)
        labels = station_labels(self.scenario.n_stations, edges.a, edges.b)[self.scenario.city_station]
        components = components_msg(j, labels, stamp)
        self._components_pub.publish(components)
        self._last_msgs = (metrics, windows, accumulation, components)
        self._last_edges = edges

    def _window_rows(self, j):
        f = self.conn.forest
        last = j == self.n_epochs - 1
        parts = []
        for w, n in enumerate(f.windows_n):
            k0 = f.final_window_start(w, j)
            if last:
                ks = np.arange(max(k0, 0), self.n_epochs)  # + the windows clipped at the trace end
            elif k0 >= 0:
                ks = np.array([k0])
            else:
                continue
            t = np.empty(ks.shape[0], WINDOW_DTYPE)
            t["window_s"] = self.window_s[w]
            t["k"] = ks
            t["city_pairs"] = f.win_pairs[w, ks]
            t["lcc_size"] = f.win_lcc[w, ks]
            t["city_frac"] = f.win_pairs[w, ks] / f.total_pairs if f.total_pairs else 1.0
            t["lcc_frac"] = f.win_lcc[w, ks] / self.scenario.n_stations
            parts.append(t)
        return np.concatenate(parts) if parts else np.zeros(0, WINDOW_DTYPE)

    def _accumulation_rows(self, j):
        acc = self.conn.forest.accum
        last = j == self.n_epochs - 1
        parts = []
        for r in range(acc.shape[0]):
            p0 = p = int(self._acc_ptr[r])
            # the kernel fills A_k contiguously from its own pointer, so ours follows it
            while p < self.n_epochs and acc[r, p] >= 0:
                p += 1
            hi = self.n_epochs if last else p
            if hi > p0:
                t = np.empty(hi - p0, ACCUMULATION_DTYPE)
                t["criterion"] = self._acc_crit[r]
                t["threshold"] = self._acc_theta[r]
                t["k"] = np.arange(p0, hi)
                a = acc[r, p0:hi]
                t["accumulation_epochs"] = a
                t["accumulation_s"] = np.where(a >= 0, a * self.scenario.step_s, np.inf)
                parts.append(t)
            self._acc_ptr[r] = hi
        return np.concatenate(parts) if parts else np.zeros(0, ACCUMULATION_DTYPE)

    def _diagnostics(self):
        level = common.WARN if (self.rejected or self.held) else common.OK
        return level, f"{self.next_epoch}/{self.n_epochs} epochs", {
            "epochs": self.next_epoch, "duplicates_ignored": self.duplicates, "held_epochs": self.held,
            "stale_ignored": self.stale, "rejected": self.rejected,
            "early_kept": self.early}


def main(args=None):
    """Executable ``connectivity_node``."""
    return common.run_node(ConnectivityNode, args, "connectivity_node")


if __name__ == "__main__":
    raise SystemExit(main())
