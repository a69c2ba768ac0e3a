"""A node that hears every twin topic as serialized bytes (for the recorder and the live servers).

:class:`TopicTap` discovers the topics of the twin (those under its
namespace, plus ``/clock`` and ``/diagnostics``, or an explicit list),
subscribes to each one raw (CDR bytes, no deserialization) with a QoS that
matches its publishers (transient-local where every publisher offers it, so
the latched ``ground_stations`` table arrives; reliable, keep-last 1000)
and hands each message to ``sink(topic, type_name, data, log_time_ns)``.
It only subscribes, so it adds no wait to the lockstep loop; discovery runs on
a wall-clock timer, so topics that appear later are picked up too.
"""

import time

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from . import common
from .msgdefs import MessageTypeError, message_class

__all__ = ["GLOBAL_TOPICS", "TopicTap", "resolve_topics", "twin_topic"]

GLOBAL_TOPICS = ("/clock", "/diagnostics")
_DEPTH = 1000


def resolve_topics(topics, namespace="/" + common.NAMESPACE):
    """Absolute names of ``topics``: relative names are under ``namespace``."""
    ns = "/" + namespace.strip("/")
    return [t if t.startswith("/") else f"{ns}/{t}" for t in topics]


def twin_topic(name, namespace="/" + common.NAMESPACE):
    """Whether a topic belongs to the twin (under the namespace, or /clock, /diagnostics)."""
    ns = "/" + namespace.strip("/") + "/"
    return name in GLOBAL_TOPICS or (name.startswith(ns) and not name.endswith(("/rosout", "/parameter_events"))
                                     and "/_action/" not in name)


class TopicTap(Node):
    """Raw subscriptions to the twin's topics.

    Parameters
    ----------
    sink : callable
        ``sink(topic, type_name, data: bytes, log_time_ns: int)``, called in
        the executor's thread for every message.
    topics : sequence of str, optional
        Only these (absolute or relative to ``twin_namespace``); default all
        twin topics.
    twin_namespace : str
    discover_period_s : float
        Wall-clock period of the topic discovery.
    exclude : sequence of str
        Topics never tapped (e.g. the ones a replayer or this process publishes).
    on_topic : callable, optional
        ``on_topic(topic, type_name)`` when a topic is first tapped.
    **kwargs
        Passed to ``rclpy.node.Node`` (context, ...).
    """

    def __init__(self, sink, topics=None, twin_namespace="/" + common.NAMESPACE, discover_period_s=0.5,
                 exclude=(), node_name="satqnet_tap", on_topic=None, **kwargs):
        super().__init__(node_name, **kwargs)
        self._sink = sink
        self._on_topic = on_topic
        self._ns = twin_namespace
        self.wanted = None if topics is None else set(resolve_topics(topics, twin_namespace))
        self._exclude = set(exclude)
        self.types = {}
        self.counts = {}
        self._subs = {}
        self.discover()
        self._timer = common.WallTimer.create(self, discover_period_s, self.discover)

    def _qos(self, topic):
        pubs = self.get_publishers_info_by_topic(topic)
        latched = bool(pubs) and all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs)
        reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs)
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=_DEPTH,
                          reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)

    def latched(self, topic):
        """Whether the tap subscribed to ``topic`` transient-local (its publishers latch)."""
        sub = self._subs.get(topic)
        return sub is not None and sub.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL

    def discover(self):
        """Subscribe to the twin topics that have publishers now; returns the topics added."""
        added = []
        for name, types in self.get_topic_names_and_types():
            if name in self._subs or name in self._exclude or len(types) != 1:
                continue
            if self.wanted is not None and name not in self.wanted:
                continue
            if self.wanted is None and not twin_topic(name, self._ns):
                continue
            if not self.get_publishers_info_by_topic(name):
                continue
            try:
                cls = message_class(types[0])
            except MessageTypeError as exc:
                self.get_logger().warn(f"{name}: {exc}; not tapped", throttle_duration_sec=30.0)
                continue
            type_name = types[0]
            self.types[name] = type_name
            self.counts[name] = 0
            self._subs[name] = self.create_subscription(
                cls, name, self._callback(name, type_name), self._qos(name), raw=True)
            added.append(name)
            if self._on_topic is not None:
                self._on_topic(name, type_name)
        return added

    def _callback(self, topic, type_name):
        sink = self._sink
        counts = self.counts

        def on_message(data):
            counts[topic] += 1
            sink(topic, type_name, data, time.time_ns())

        return on_message

    def missing(self):
        """Requested topics not found yet (empty without an explicit list)."""
        return sorted((self.wanted or set()) - set(self._subs))
