"""Integrity of a twin's data path: who may publish what, content checks, counters.

Each stage accepts its input only from the stage before it in its own twin:
the one node that may publish each input topic is pinned by name and
namespace (:class:`PublisherPin`: ``/clock`` -> the controller, ``satellites``
-> the orbit node, ``edges`` -> the link-service node, ``metrics*`` -> the
connectivity node), and every other publisher found on it in the ROS graph is
*forged*: logged once by name and counted. rclpy does not hand a
subscription callback the publisher's GID, so a message cannot be traced to
its sender; a forged publisher therefore taints the whole run, and the
controller ends a lockstep run that saw one non-zero (:func:`verdict`).

Counters (:class:`Counters`) per node: ``rejected`` (messages refused for
their content: NaN/inf or negative rates, station or satellite ids out of
range, stamps off the grid or out of sequence), ``duplicates`` (an epoch seen
again, e.g. a resent clock: harmless), ``held`` (epochs filled with the
previous edges) and ``forged``. The stages report theirs with their
heartbeats; the controller adds them up into the ``integrity`` block of
``summary.json`` (outside ``timing``).

In lockstep every epoch is computed from its own inputs, so anything held or
forged means the summary would not be the batch result: the run ends at
once with exit status 1 and one line (``integrity failure: ...``), no
summary is written and the run directory stays marked INCOMPLETE with
that line. A clean run's ``summary.json`` carries the block with its counts.
Realtime mode holds epochs by design; it reports them the same way and
exits 0.
"""

import numpy as np

__all__ = ["COUNTER_KEYS", "Counters", "PublisherPin", "check_edge_rows", "integrity_block", "verdict"]

COUNTER_KEYS = ("held", "rejected", "duplicates", "forged")
_UNKNOWN = "_NODE_NAME_UNKNOWN_"  # rmw's name for an endpoint whose participant is not yet matched to a node


class Counters:
    """The integrity counters of one node."""

    __slots__ = COUNTER_KEYS + ("foreign",)

    def __init__(self):
        self.reset()

    def reset(self):
        for key in COUNTER_KEYS:
            setattr(self, key, 0)
        self.foreign = []

    def as_dict(self):
        return {key: int(getattr(self, key)) for key in COUNTER_KEYS}


class PublisherPin:
    """The one node allowed to publish a topic; every other publisher on it is counted as forged.

    Parameters
    ----------
    node : rclpy.node.Node
        The subscribing node (its namespace and remappings resolve ``topic``).
    topic : str
        The topic as the node subscribes it.
    publisher : str
        Node name of the allowed publisher, in the subscriber's namespace.
    counters : Counters
    """

    def __init__(self, node, topic, publisher, counters):
        self._node = node
        self.topic = node.resolve_topic_name(topic)
        ns = node.get_namespace()
        self.allowed = (publisher, ns)
        self.allowed_text = f"{ns.rstrip('/')}/{publisher}"
        self._counters = counters
        self._known = set()
        self._count = 0

    def check(self):
        """Look for new publishers (a graph scan only when their number changed); return the forged count."""
        n = self._node.count_publishers(self.topic)
        if n != self._count:
            self._count = n
            for info in self._node.get_publishers_info_by_topic(self.topic):
                who = (info.node_name, info.node_namespace)
                if info.node_name == _UNKNOWN:  # discovered before its node's name: look again next time
                    self._count = -1
                    continue
                if who == self.allowed or who in self._known:
                    continue
                self._known.add(who)
                fqn = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
                self._counters.forged += 1
                self._counters.foreign.append(f"{fqn} on {self.topic}")
                self._node.get_logger().error(
                    f"forged: {self.topic} has a publisher outside the twin, {fqn} (only {self.allowed_text} "
                    "may publish it); the run's results are no longer trusted")
        return self._counters.forged


def check_edge_rows(rows, n_stations, n_satellites):
    """Why an ``edges`` table is refused (None = accepted): ids in range, rates finite and >= 0."""
    if not rows.shape[0]:
        return None
    if int(rows["station_a"].max()) >= n_stations or int(rows["station_b"].max()) >= n_stations:
        return f"station index beyond the {n_stations} stations of the config"
    if int(rows["satellite"].max()) >= n_satellites:
        return f"satellite index beyond the {n_satellites} satellites of the config"
    rate = rows["rate_hz"]
    if not np.isfinite(rate).all() or (rate < 0).any():
        return "rate_hz values not finite and >= 0 (NaN, inf or negative)"
    return None


def integrity_block(own, stages):
    """The ``integrity`` block of summary.json.

    Parameters
    ----------
    own : dict
        The controller's counters (``held`` = held epochs of the trace).
    stages : dict
        ``{stage name: counters dict}`` from the stages' latest heartbeats.
    """
    total = {key: int(own.get(key, 0)) for key in COUNTER_KEYS}
    for counts in stages.values():
        for key in ("rejected", "duplicates", "forged"):
            total[key] += int(counts.get(key, 0))
    total["by_stage"] = {name: {key: int(counts.get(key, 0)) for key in COUNTER_KEYS}
                         for name, counts in stages.items()}
    return total


def verdict(block, mode, foreign=()):
    """``None`` if a ``mode`` run with this integrity block is the exact result, else the one-line reason."""
    if mode != "lockstep":
        return None
    parts = []
    if block["held"]:
        parts.append(f"{block['held']} held epochs")
    if block["forged"]:
        who = f" ({', '.join(foreign)})" if foreign else ""
        parts.append(f"{block['forged']} forged publishers{who}")
    if not parts:
        return None
    return ("integrity failure: " + " and ".join(parts) + " in a lockstep run; stopped without a summary "
            "(it would not be the batch result)")
