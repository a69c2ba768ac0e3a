"""Record the twin's topics into MCAP and replay an MCAP file onto ROS.

Recording: a :class:`~satqnet_ros.tap.TopicTap` hands the CDR bytes of every
message to a :class:`McapRecorder`, which writes them from a thread of its
own (zstd chunks), so the executor only queues bytes. The file has profile
``ros2``, one ``ros2msg`` schema per type (:func:`msgdefs.message_definition`)
and ``cdr`` messages with log time = receive time (wall clock, ns) and
publish time = the same; Foxglove, ``ros2 bag`` (mcap storage) and
``mcap_ros2`` open it. Channel metadata ``durability`` is
``transient_local`` for latched topics (``ground_stations``, ``cities``), which the
replayer republishes latched.

Replay: :func:`read_mcap` reads an MCAP front to back with the stream
reader, so a file cut short (a recorder killed without closing) still gives
every message before the cut; :class:`McapSource.stopped` says where the
reading stopped. :func:`replay` publishes the messages with their recorded
spacing divided by ``rate`` (or back to back), ``/clock`` included, and waits (10 s at most per
topic) until the subscribers have acknowledged the last ones.
"""

import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from satqnet_core.errors import SatqnetError

from .msgdefs import MessageTypeError, message_class, message_definition
from .tap import TopicTap

__all__ = ["RecordError", "McapRecorder", "McapSource", "read_mcap", "mcap_channels", "start_recording", "replay",
           "ReplayResult", "replay_publishers"]

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
_CLOSE = object()
_ACK_TIMEOUT_S = 10.0  # longest wait per topic for subscribers to acknowledge the last messages


class RecordError(SatqnetError):
    """Unreadable or unusable MCAP input, or a recording that cannot start."""


class McapRecorder:
    """Writes (topic, type, CDR bytes, time) tuples into an MCAP file from a thread.

    Parameters
    ----------
    path : str or Path
        Output file (parents created).
    latched : callable, optional
        ``latched(topic) -> bool``: mark the channel ``durability: transient_local``.
    chunk_size : int
        Uncompressed bytes per chunk (what a cut file loses at most).
    """

    def __init__(self, path, latched=None, chunk_size=1 << 20):
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._file = open(self.path, "wb")
        except OSError as exc:
            raise RecordError(f"cannot write {self.path}: {exc.strerror}") from None
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="satqnet")
        self._latched = latched or (lambda topic: False)
        self._schemas = {}
        self._channels = {}
        self._seq = {}
        self.messages = 0
        self.error = None
        self._queue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()

    def __call__(self, topic, type_name, data, log_time_ns):
        """The tap's sink: queue one message (cheap; the thread writes it)."""
        self._queue.put((topic, type_name, bytes(data), int(log_time_ns)))

    def _channel(self, topic, type_name):
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schemas.get(type_name)
            if sid is None:
                sid = self._writer.register_schema(name=type_name, encoding=SCHEMA_ENCODING,
                                                   data=message_definition(type_name).encode())
                self._schemas[type_name] = sid
            meta = {"durability": "transient_local" if self._latched(topic) else "volatile"}
            cid = self._writer.register_channel(topic=topic, message_encoding=MESSAGE_ENCODING, schema_id=sid,
                                                metadata=meta)
            self._channels[topic] = cid
            self._seq[topic] = 0
        return cid

    def _run(self):
        while True:
            item = self._queue.get()
            if item is _CLOSE:
                return
            if self.error is not None:
                continue
            topic, type_name, data, t_ns = item
            try:
                cid = self._channel(topic, type_name)
                self._seq[topic] += 1
                self._writer.add_message(channel_id=cid, log_time=t_ns, data=data, publish_time=t_ns,
                                         sequence=self._seq[topic])
                self.messages += 1
            except (OSError, MessageTypeError) as exc:
                self.error = exc

    def close(self):
        """Write everything queued, the summary and the footer; close the file."""
        if self._thread.is_alive():
            self._queue.put(_CLOSE)
            self._thread.join()
            self._writer.finish()
            self._file.close()
        return self.path


@dataclass
class Recording:
    """A tap node and its recorder; ``close()`` stops both and finishes the file."""

    tap: TopicTap
    recorder: McapRecorder
    counts: dict = field(default_factory=dict)

    def close(self):
        path = self.recorder.close()
        self.counts = dict(self.tap.counts)
        return path


def start_recording(path, context=None, topics=None, exclude=(), chunk_size=1 << 20, tap=None):
    """A :class:`Recording` of the twin's topics into ``path`` (add ``.tap`` to an executor).

    ``satqnet twin --record FILE`` adds the tap to the twin's executor;
    ``satqnet record`` spins it alone. With ``tap``, the recorder becomes one
    more sink of that tap (``topics``/``exclude`` are the tap's).
    """
    holder = {}
    rec = McapRecorder(path, latched=lambda topic: holder["tap"].latched(topic), chunk_size=chunk_size)
    if tap is None:
        tap = TopicTap(rec, topics=topics, exclude=exclude, node_name="satqnet_recorder", context=context)
    else:
        tap.add_sink(rec)
    holder["tap"] = tap
    return Recording(tap=tap, recorder=rec)


@dataclass
class McapMessage:
    topic: str
    type_name: str
    data: bytes
    log_time_ns: int
    durability: str


class McapSource:
    """The messages of an MCAP file in file order; ``stopped`` says where a cut file ends.

    Parameters
    ----------
    path : str or Path

    Raises
    ------
    RecordError
        The file cannot be opened or does not start with the MCAP magic.
    """

    def __init__(self, path):
        from mcap.exceptions import InvalidMagic
        from mcap.stream_reader import StreamReader

        self.path = Path(path)
        try:
            self._file = open(self.path, "rb")
        except OSError as exc:
            raise RecordError(f"cannot read {self.path}: {exc.strerror}") from None
        self._reader = StreamReader(self._file, record_size_limit=1 << 30)
        self._records = self._reader.records
        try:
            self._first = next(self._records)
        except InvalidMagic:
            self._file.close()
            raise RecordError(f"{self.path} is not an MCAP file (bad magic)") from None
        except Exception as exc:  # noqa: BLE001 - any reader failure on the first record is bad input
            self._file.close()
            raise RecordError(f"{self.path} is not a readable MCAP file: {exc}") from None
        self.stopped = None
        self.count = 0
        self.last_log_time_ns = None

    def close(self):
        """Close the file (iterating to the end closes it too)."""
        self._file.close()

    def __iter__(self):
        from mcap.records import Channel, Header, Message, Schema

        schemas, channels = {}, {}
        records = self._records
        rec = self._first
        try:
            while True:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    ch = channels.get(rec.channel_id)
                    if ch is None:
                        raise RecordError(f"message on unknown channel {rec.channel_id}")
                    schema = schemas.get(ch.schema_id)
                    self.count += 1
                    self.last_log_time_ns = rec.log_time
                    yield McapMessage(ch.topic, schema.name if schema else "", bytes(rec.data), rec.log_time,
                                      ch.metadata.get("durability", "volatile"))
                elif isinstance(rec, Header) and rec.profile not in (PROFILE, ""):
                    raise RecordError(f"{self.path}: MCAP profile {rec.profile!r}, expected {PROFILE!r}")
                rec = next(records)
        except StopIteration:
            pass
        except RecordError:
            raise
        except Exception as exc:  # noqa: BLE001 - a cut or corrupt tail: keep what was read
            self.stopped = (f"{self.path} is truncated or corrupt at byte {self._file.tell()} "
                            f"({type(exc).__name__}): read {self.count} messages")
        finally:
            self._file.close()


def read_mcap(path):
    """:class:`McapSource` of a file (iterate it for :class:`McapMessage` objects)."""
    return McapSource(path)


def mcap_channels(path):
    """``{topic: (type_name, durability)}`` of an MCAP file.

    From the summary section when the file has one (no message is read),
    else by a pass over the records (a cut file).
    """
    from mcap.reader import make_reader

    out = {}
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except Exception:  # noqa: BLE001 - no summary (cut file): scan below
        summary = None
    if summary is not None and summary.channels:
        for ch in summary.channels.values():
            schema = summary.schemas.get(ch.schema_id)
            out[ch.topic] = (schema.name if schema else "", ch.metadata.get("durability", "volatile"))
        return out
    for m in read_mcap(path):
        out.setdefault(m.topic, (m.type_name, m.durability))
    return out


@dataclass
class ReplayResult:
    published: int
    stopped: str  # None: the file was read to its end
    topics: dict


def replay_publishers(node, messages_topics):
    """Publishers for ``{topic: (type_name, durability)}`` on ``node``."""
    pubs = {}
    for topic, (type_name, durability) in messages_topics.items():
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000 if durability != "transient_local" else 1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if durability == "transient_local"
                         else DurabilityPolicy.VOLATILE)
        pubs[topic] = node.create_publisher(message_class(type_name), topic, qos)
    return pubs


def replay(path, context=None, rate=1.0, topics=None, start_delay_s=1.0, spin=None, progress=None,
           wait_subscribers=False):
    """Publish the messages of an MCAP file.

    Parameters
    ----------
    path : str or Path
    context : rclpy.Context, optional
    rate : float or None
        Recorded spacing divided by ``rate`` (1 = as recorded); None = as fast
        as possible.
    topics : sequence of str, optional
        Only these topics.
    start_delay_s : float
        Wall seconds between creating the publishers and the first message
        (discovery), spun with ``spin``.
    spin : callable, optional
        ``spin(timeout_s)`` run while waiting (e.g. an executor's spin_once
        on a node of the caller); default: sleep.
    progress : callable, optional
        ``progress(n_published)`` every 1000 messages.
    wait_subscribers : bool
        End the start delay as soon as every topic has a subscriber
        (``start_delay_s`` is then the longest wait).

    Returns
    -------
    ReplayResult

    Raises
    ------
    RecordError
        Unreadable or not an MCAP file, a type that is not installed, or a
        requested topic that is not in the file.
    """
    import rclpy

    source = read_mcap(path)  # bad input fails here, before any node exists
    kinds = mcap_channels(path)  # every publisher exists before the first message goes out
    if topics is not None:
        absent = sorted(set(topics) - set(kinds))
        if absent:
            raise RecordError(f"topic {absent[0]} is not in {source.path} (it has {', '.join(sorted(kinds))})")
        kinds = {t: kinds[t] for t in topics}
    node = rclpy.create_node("satqnet_replay", context=context)
    try:
        try:
            pubs = replay_publishers(node, kinds)
        except MessageTypeError as exc:
            raise RecordError(str(exc)) from None
        wait = spin or time.sleep
        t_end = time.monotonic() + start_delay_s
        while time.monotonic() < t_end:
            if wait_subscribers and all(p.get_subscription_count() > 0 for p in pubs.values()):
                break
            wait(min(0.05, max(0.0, t_end - time.monotonic())))
        counts = dict.fromkeys(kinds, 0)
        t0_wall = time.monotonic()
        t0_log = None
        i = 0
        for m in source:
            if m.topic not in kinds:
                continue
            if t0_log is None:
                t0_log = m.log_time_ns
            if rate is not None:
                due = t0_wall + (m.log_time_ns - t0_log) * 1e-9 / rate
                delay = due - time.monotonic()
                if delay > 0:
                    wait(delay)
            pubs[m.topic].publish(m.data)
            counts[m.topic] += 1
            i += 1
            if progress is not None and i % 1000 == 0:
                progress(i)
        # reliable delivery of the last messages finishes before the publishers go away (a process that
        # exits right after publishing loses what its subscribers have not acknowledged yet)
        from rclpy.duration import Duration

        for p in pubs.values():
            p.wait_for_all_acked(Duration(seconds=_ACK_TIMEOUT_S))
        return ReplayResult(published=sum(counts.values()), stopped=source.stopped, topics=counts)
    finally:
        node.destroy_node()
