"""A node that hears every twin topic as serialized bytes (for the recorder and the live servers).

:class:`TopicTap` discovers the topics of the twin (those under its
namespace, plus ``/clock`` and ``/diagnostics``, or an explicit list),
subscribes to each one raw (CDR bytes, no deserialization) with a QoS that
matches its publishers (transient-local where every publisher offers it, so
the latched ``ground_stations`` table arrives; reliable, keep-last 1000)
and hands each message to every ``sink(topic, type_name, data, log_time_ns)``
(one tap serves the recorder and the Foxglove server together: one set of
subscriptions, one callback per message).
It only subscribes, so it adds no wait to the lockstep loop; discovery runs on
a wall-clock timer, so topics that appear later are picked up too.
"""

import time

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from . import common
from .msgdefs import MessageTypeError, message_class

__all__ = ["GLOBAL_TOPICS", "TWIN_TOPICS", "TopicTap", "resolve_topics", "twin_topic"]

GLOBAL_TOPICS = ("/clock", "/diagnostics")
_CLOUD = "sensor_msgs/msg/PointCloud2"
# The topic contract (README): name relative to the namespace -> (type, latched). A tap given
# these subscribes at once, before any publisher exists, so a run started right after misses
# no epoch waiting for discovery.
TWIN_TOPICS = {
    "/clock": ("rosgraph_msgs/msg/Clock", False),
    "satellites": (_CLOUD, False),
    "ground_stations": (_CLOUD, True),
    "edges": (_CLOUD, False),
    "metrics": ("satqnet_interfaces/msg/Metrics", False),
    "metrics/windows": (_CLOUD, False),
    "metrics/accumulation": (_CLOUD, False),
    "waits": ("satqnet_interfaces/msg/Waits", False),
    "waits/forecast": ("satqnet_interfaces/msg/Forecast", False),
    "cities": ("satqnet_interfaces/msg/Cities", True),
    "cities/components": ("satqnet_interfaces/msg/CityComponents", False),
    "markers": ("visualization_msgs/msg/MarkerArray", False),
    "/diagnostics": ("diagnostic_msgs/msg/DiagnosticArray", False),
}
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
    sink : callable or None
        ``sink(topic, type_name, data: bytes, log_time_ns: int)``, called in
        the executor's thread for every message; more with :meth:`add_sink`.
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
    known : dict, optional
        ``{topic: (type_name, latched)}`` subscribed at once, without waiting
        for a publisher (e.g. :data:`TWIN_TOPICS`); others are still discovered.
    **kwargs
        Passed to ``rclpy.node.Node`` (context, ...).
    """

    def __init__(self, sink, topics=None, twin_namespace="/" + common.NAMESPACE, discover_period_s=0.5,
                 exclude=(), node_name="satqnet_tap", on_topic=None, known=None, **kwargs):
        super().__init__(node_name, **kwargs)
        self._sinks = []
        self._on_topics = []
        self._ns = twin_namespace
        self.wanted = None if topics is None else set(resolve_topics(topics, twin_namespace))
        self._exclude = set(exclude)
        self.types = {}
        self.counts = {}
        self._subs = {}
        if sink is not None:
            self.add_sink(sink, on_topic)
        for name, (type_name, latched) in (known or {}).items():
            name = resolve_topics([name], twin_namespace)[0]
            if name not in self._exclude and (self.wanted is None or name in self.wanted):
                self._subscribe(name, type_name, latched)
        self.discover()
        self._timer = common.WallTimer.create(self, discover_period_s, self.discover)

    def add_sink(self, sink, on_topic=None):
        """Also hand every message to ``sink``; ``on_topic`` hears the topics tapped so far at once."""
        self._sinks.append(sink)
        if on_topic is not None:
            self._on_topics.append(on_topic)
            for name, type_name in self.types.items():
                on_topic(name, type_name)

    def _qos(self, topic, latched=None):
        pubs = self.get_publishers_info_by_topic(topic)
        if latched is None:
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
            if self._subscribe(name, types[0]):
                added.append(name)
        return added

    def _subscribe(self, name, type_name, latched=None):
        try:
            cls = message_class(type_name)
        except MessageTypeError as exc:
            self.get_logger().warn(f"{name}: {exc}; not tapped", throttle_duration_sec=30.0)
            return False
        self.types[name] = type_name
        self.counts[name] = 0
        self._subs[name] = self.create_subscription(
            cls, name, self._callback(name, type_name), self._qos(name, latched), raw=True)
        for on_topic in self._on_topics:
            on_topic(name, type_name)
        return True

    def _callback(self, topic, type_name):
        sinks = self._sinks
        counts = self.counts

        def on_message(data):
            counts[topic] += 1
            t_ns = time.time_ns()
            for sink in sinks:
                sink(topic, type_name, data, t_ns)

        return on_message

    def missing(self):
        """Requested topics not found yet (empty without an explicit list)."""
        return sorted((self.wanted or set()) - set(self._subs))
