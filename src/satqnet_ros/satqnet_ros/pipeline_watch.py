"""Heartbeats of the twin's stages and the controller's watch over them.

Every node of a twin publishes a heartbeat on ``pipeline/heartbeat`` (in its
namespace) every :data:`HEARTBEAT_PERIOD_S` of wall time and once at start:
a ``diagnostic_msgs/DiagnosticStatus`` whose ``name`` is the stage (node
name), ``hardware_id`` an id of this process's instance of the node, and
whose values carry the ``config_hash`` (of the resolved simulation config),
``epoch`` (the last epoch the stage finished, -1 before the first), the
stage's integrity counters (:mod:`satqnet_ros.integrity`) and, from the
controller, its ``mode`` (the connectivity node reads it: in lockstep an
epoch that arrives early waits for the missing ones, :func:`controller_mode`).

The controller keeps the latest heartbeat of each pipeline stage
(:class:`PipelineWatch`) and, when the current epoch does not come back in
time, names the stage: missing (not in the ROS graph), not responding (in
the graph, no heartbeat), on another config (refused: the controller does
not drive a pipeline whose config hash differs from its own), or stalled at
an earlier epoch. A new instance of a stage (a restart) is reported once, so
the controller can re-drive it. The orbit node watches its own input the
same way (:class:`ClockWatch`): no /clock publisher means the controller is
missing.
"""

import os
import time
import uuid

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from satqnet_core.config import config_hash

from .common import WallTimer
from .integrity import COUNTER_KEYS

__all__ = ["HEARTBEAT_TOPIC", "HEARTBEAT_PERIOD_S", "STAGES", "QOS_HEARTBEAT", "Heartbeat", "StageState",
           "PipelineWatch", "ClockWatch", "startup_line", "missing_subscribers", "controller_mode"]

HEARTBEAT_TOPIC = "pipeline/heartbeat"
HEARTBEAT_PERIOD_S = 0.25
STAGES = ("orbit_node", "link_service_node", "connectivity_node")
# the newest heartbeats only; a lost one is replaced a period later
QOS_HEARTBEAT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)


def startup_line(node, cfg, text):
    """Log a node's one startup line: what it runs and the config hash every stage must share."""
    node.get_logger().info(f"{text}; config {config_hash(cfg)}")


class Heartbeat:
    """Publishes one stage's heartbeat (see module docstring).

    Parameters
    ----------
    node : rclpy.node.Node
    cfg : dict
        The node's resolved config (its hash goes out with every beat).
    epoch : callable
        ``epoch() -> int``: the last epoch the stage finished (-1 = none).
    counters : callable, optional
        ``counters() -> dict``: integrity counters (``held``, ``rejected``,
        ``duplicates``, ``forged``: ints; ``foreign``: list of str).
    info : dict, optional
        Constant string values sent with every beat (the controller's ``mode``).
    """

    def __init__(self, node, cfg, epoch, counters=None, info=None):
        self._node = node
        self._epoch = epoch
        self._counters = counters
        self._info = [KeyValue(key=str(k), value=str(v)) for k, v in (info or {}).items()]
        self.config_hash = config_hash(cfg)
        self.instance = f"{os.getpid()}-{uuid.uuid4().hex[:8]}"
        self._pub = node.create_publisher(DiagnosticStatus, HEARTBEAT_TOPIC, QOS_HEARTBEAT)
        self._timer = WallTimer.create(node, HEARTBEAT_PERIOD_S, self.beat)
        self.beat()

    def beat(self):
        st = DiagnosticStatus(level=DiagnosticStatus.OK, name=self._node.get_name(), hardware_id=self.instance,
                              message="alive")
        st.values = [KeyValue(key="config_hash", value=self.config_hash),
                     KeyValue(key="epoch", value=str(int(self._epoch())))]
        for key, value in (self._counters() if self._counters is not None else {}).items():
            st.values.append(KeyValue(key=key, value="\n".join(value) if key == "foreign" else str(int(value))))
        st.values.extend(self._info)
        self._pub.publish(st)


def controller_mode(msg):
    """The ``mode`` a controller heartbeat carries (None: not the controller's, or no mode)."""
    if msg.name != "controller_node":
        return None
    return next((kv.value for kv in msg.values if kv.key == "mode"), None)


class StageState:
    """The latest heartbeat of one stage."""

    __slots__ = ("name", "instance", "config_hash", "epoch", "t_wall", "restarts", "counters", "foreign")

    def __init__(self, name):
        self.name = name
        self.instance = None
        self.config_hash = None
        self.epoch = -1
        self.t_wall = None
        self.restarts = 0
        self.counters = {}
        self.foreign = []


class PipelineWatch:
    """The controller's view of its stages, from their heartbeats and the ROS graph.

    Parameters
    ----------
    node : rclpy.node.Node
        The controller.
    cfg : dict
        Its resolved config (the hash the stages must match).
    stages : sequence of str
        Node names of the pipeline, upstream first.
    on_restart : callable, optional
        ``on_restart(state)``: a stage came back with a new instance id.
    """

    def __init__(self, node, cfg, stages=STAGES, on_restart=None):
        self._node = node
        self.config_hash = config_hash(cfg)
        self.stages = {name: StageState(name) for name in stages}
        self._order = tuple(stages)
        self._on_restart = on_restart
        self._t0 = time.monotonic()
        self._sub = node.create_subscription(DiagnosticStatus, HEARTBEAT_TOPIC, self._on_beat, QOS_HEARTBEAT)

    def _on_beat(self, msg):
        st = self.stages.get(msg.name)
        if st is None:
            return
        values = {kv.key: kv.value for kv in msg.values}
        try:
            epoch = int(values.get("epoch", "-1"))
        except ValueError:
            return
        restarted = st.instance is not None and msg.hardware_id != st.instance
        st.instance = msg.hardware_id
        st.config_hash = values.get("config_hash")
        st.epoch = epoch
        st.counters = {k: int(v) for k, v in values.items() if k in COUNTER_KEYS and v.lstrip("-").isdigit()}
        st.foreign = [f for f in values.get("foreign", "").split("\n") if f]
        st.t_wall = time.monotonic()
        if restarted:
            st.restarts += 1
            self._node.get_logger().warn(f"{st.name} restarted (new instance {st.instance}, at epoch {epoch})")
            if self._on_restart is not None:
                self._on_restart(st)

    def _in_graph(self, name):
        ns = self._node.get_namespace()
        return any(n == name and s == ns for n, s in self._node.get_node_names_and_namespaces())

    def beats_after(self, t):
        """Every stage has sent a heartbeat since monotonic time ``t`` (its counters are current)."""
        return all(st.t_wall is not None and st.t_wall > t for st in self.stages.values())

    def mismatched(self):
        """One line per stage whose config hash differs from the controller's (those are refused)."""
        return [f"{st.name} runs config {st.config_hash}, the controller {self.config_hash}: refused "
                f"(restart {st.name} with the controller's config)"
                for st in self.stages.values() if st.config_hash is not None and st.config_hash != self.config_hash]

    def problems(self, k_wait, stale_s):
        """Lines naming each stage that keeps epoch ``k_wait`` from coming back (empty = none found).

        Parameters
        ----------
        k_wait : int
            The epoch the controller waits for (-1: before epoch 0, only
            presence and config are checked).
        stale_s : float
            A heartbeat older than this (wall seconds) counts as none.
        """
        now = time.monotonic()
        ns = self._node.get_namespace().rstrip("/")
        out = self.mismatched()
        for name in self._order:
            st = self.stages[name]
            if st.t_wall is None or now - st.t_wall > stale_s:
                if not self._in_graph(name):
                    out.append(f"{name} is missing: no node {ns}/{name} on ROS_DOMAIN_ID "
                               f"{os.environ.get('ROS_DOMAIN_ID', '0')}")
                else:
                    since = now - (st.t_wall if st.t_wall is not None else self._t0)
                    out.append(f"{name} is not responding: no heartbeat for {since:.1f} s")
        if out or k_wait < 0:
            return out
        for name in self._order:
            st = self.stages[name]
            if st.epoch < k_wait:
                return [f"{name} is stalled at epoch {st.epoch} (the controller waits for epoch {k_wait})"]
        return []


def missing_subscribers(node, topic, wanted):
    """Lines naming the subscriptions of ``topic`` that ``wanted`` asks for and the graph lacks.

    Parameters
    ----------
    node : rclpy.node.Node
        The publisher's side (its own subscriptions of ``topic`` do not count).
    topic : str
    wanted : sequence of str
        Node names (any namespace), or a number N: at least N other subscriptions.
    """
    wanted = [str(w).strip() for w in wanted or () if str(w).strip()]
    if not wanted:
        return []
    name = node.resolve_topic_name(topic)
    me = (node.get_name(), node.get_namespace())
    subs = [(i.node_name, i.node_namespace) for i in node.get_subscriptions_info_by_topic(name)
            if (i.node_name, i.node_namespace) != me]
    out = []
    for w in wanted:
        if w.isdigit():
            if len(subs) < int(w):
                out.append(f"wait_for_subscribers: {len(subs)} of {int(w)} subscriptions of {name}")
        elif not any(n == w for n, _ in subs):
            out.append(f"wait_for_subscribers: {w} does not subscribe {name} yet")
    return out


class ClockWatch:
    """The first stage's view of its input: is anyone publishing the twin's clock?

    Parameters
    ----------
    node : rclpy.node.Node
    topic : str
        The clock topic as the node subscribes it (remapping applies).
    grace_s : float
        Wall seconds without a publisher before the controller counts as missing.
    """

    def __init__(self, node, topic="/clock", grace_s=2.0):
        self._node = node
        self._topic = topic
        self._grace_s = grace_s
        self._t_seen = time.monotonic()
        self._reported = False
        self._timer = WallTimer.create(node, 0.5, self.check)
        self.problem = None

    def check(self):
        sub = self._node.resolve_topic_name(self._topic)
        if self._node.count_publishers(sub) > 0:
            self._t_seen = time.monotonic()
            if self._reported:
                self._node.get_logger().info(f"{sub} has a publisher again")
            self._reported = False
            self.problem = None
            return
        if time.monotonic() - self._t_seen < self._grace_s:
            return
        ns = self._node.get_namespace().rstrip("/")
        self.problem = f"controller_node is missing: nothing publishes {sub} (no node {ns}/controller_node)"
        if not self._reported:
            self._node.get_logger().warn(self.problem)
            self._reported = True
