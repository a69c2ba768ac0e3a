"""A Foxglove WebSocket server for the live twin (``satqnet twin --foxglove [HOST:PORT]``).

A :class:`~satqnet_ros.tap.TopicTap` hears every twin topic; each one is
advertised as a Foxglove channel with its ``ros2msg`` schema and ``cdr``
encoding (the bytes go out as received: Foxglove decodes ROS 2 messages
itself; the typed ``satqnet_interfaces`` topics carry the ``.msg`` text of
every type they use, found through the ament index). Two JSON channels carry
flat forms the layout's plots read without array indexing:
``/satqnet/live/metrics`` (:func:`live.metrics_record`: city_frac, lcc_frac,
one ``up_<criterion>_<tag>`` per series, ...) and ``/satqnet/live/forecast``
(:func:`live.forecast_record`: the wait per criterion and threshold). A latched topic
(``ground_stations``) is sent again to every new subscriber.

The server binds 127.0.0.1:8765 by default and refuses any other interface
unless ``allow_remote`` (``--foxglove-allow-remote``) says so: it has no
authentication. A port in use is one :class:`SatqnetError` line.
:func:`foxglove_layout` builds ``config/foxglove/satqnet.json``.
"""

import ipaddress
import json
import socket
from pathlib import Path

from satqnet_core.errors import ConfigError, SatqnetError

from . import common
from .live import forecast_record, forecast_rows, metrics_record, metrics_rows
from .msgdefs import message_class, message_definition
from .tap import TopicTap

__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "LIVE_METRICS", "LIVE_FORECAST", "check_bind", "parse_bind",
           "FoxgloveServer", "foxglove_layout", "layout_json", "LAYOUT_PATH"]

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
LIVE_METRICS = "/satqnet/live/metrics"
LIVE_FORECAST = "/satqnet/live/forecast"
LAYOUT_PATH = Path("config") / "foxglove" / "satqnet.json"


def _is_loopback(host):
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def parse_bind(text, key="--foxglove"):
    """``HOST:PORT`` / ``HOST`` / ``:PORT`` / '' -> (host, port), defaults 127.0.0.1:8765."""
    from .cliutil import host_port

    return host_port(text, DEFAULT_HOST, DEFAULT_PORT, key)


def check_bind(host, port, allow_remote=False, key="--foxglove"):
    """Refuse a non-loopback host without ``allow_remote`` and a port that is taken (one-line errors)."""
    if not _is_loopback(host) and not allow_remote:
        raise ConfigError(key, f"{host}:{port}", "a loopback host (127.0.0.1, ::1, localhost); another "
                          "interface needs --foxglove-allow-remote (the server has no authentication)")
    fam = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(fam, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError as exc:
            raise SatqnetError(f"{key} {host}:{port}: cannot listen there ({exc.strerror})") from None


class FoxgloveServer:
    """The live server: a tap node (add ``.tap`` to an executor) and the WebSocket server.

    Parameters
    ----------
    host, port : str, int
        Where to listen (port 0: any free port; read ``.port``).
    allow_remote : bool
        Allow a non-loopback ``host``.
    context : rclpy.Context, optional
    topics : sequence of str, optional
        Only these twin topics (default all).
    tap : TopicTap, optional
        Be one more sink of this tap (e.g. the recorder's) instead of making one.
    """

    def __init__(self, host=DEFAULT_HOST, port=DEFAULT_PORT, allow_remote=False, context=None, topics=None,
                 tap=None):
        import foxglove

        if port:
            check_bind(host, port, allow_remote)
        elif not _is_loopback(host) and not allow_remote:
            check_bind(host, 1, allow_remote)
        self._fox = foxglove.Context()
        self._channels = {}
        self._latched = {}
        self._resend = set()
        self.sent = 0
        try:
            self.server = foxglove.start_server(name="satqnet", host=host, port=port, context=self._fox,
                                                server_listener=_Listener(self))
        except RuntimeError as exc:  # FoxgloveError: bind failures and the like
            raise SatqnetError(f"--foxglove {host}:{port}: {exc}") from None
        self.host = host
        self.port = self.server.port
        self._metrics = foxglove.Channel(LIVE_METRICS, schema={"type": "object"}, context=self._fox)
        self._forecast = foxglove.Channel(LIVE_FORECAST, schema={"type": "object"}, context=self._fox)
        self._own_tap = tap is None
        if tap is None:
            tap = TopicTap(None, topics=topics, node_name="satqnet_foxglove", context=context)
        tap.add_sink(self._sink, on_topic=self._channel)  # channels advertised as soon as discovered
        self.tap = tap
        self._timer = common.WallTimer.create(self.tap, 0.2, self._flush_resends)

    @property
    def url(self):
        return f"ws://{self.host}:{self.port}"

    def _channel(self, topic, type_name):
        import foxglove

        ch = self._channels.get(topic)
        if ch is None:
            schema = foxglove.Schema(name=type_name, encoding="ros2msg", data=message_definition(type_name).encode())
            ch = foxglove.Channel(topic, schema=schema, message_encoding="cdr", context=self._fox)
            self._channels[topic] = ch
        return ch

    def _sink(self, topic, type_name, data, log_time_ns):
        data = bytes(data)
        self._channel(topic, type_name).log(data, log_time=log_time_ns)
        self.sent += 1
        if self.tap.latched(topic):
            self._latched[topic] = (data, log_time_ns)
        if topic.endswith("/metrics") or topic.endswith("/waits/forecast"):
            from rclpy.serialization import deserialize_message

            msg = deserialize_message(data, message_class(type_name))
            if topic.endswith("/metrics"):
                self._metrics.log(json.dumps(metrics_record(metrics_rows(msg))), log_time=log_time_ns)
            else:
                self._forecast.log(json.dumps(forecast_record(forecast_rows(msg))), log_time=log_time_ns)

    def _flush_resends(self):
        for topic in sorted(self._resend):
            if topic in self._latched:
                data, t = self._latched[topic]
                self._channels[topic].log(data, log_time=t)
        self._resend.clear()

    @property
    def nodes(self):
        """Nodes to spin (none when the tap is someone else's)."""
        return [self.tap] if self._own_tap else []

    def close(self):
        """Stop the server and the tap."""
        self.server.stop()
        self._timer.cancel()


def _listener_base():
    from foxglove import ServerListener

    return ServerListener


class _Listener(_listener_base()):
    """foxglove ServerListener: note subscriptions to latched topics (resent on the tap's timer)."""

    def __init__(self, owner):
        self._owner = owner

    def on_subscribe(self, client, channel):
        self._owner._resend.add(channel.topic)


def foxglove_layout(thresholds=(0.5, 0.9, 1.0), criteria=("city", "lcc"), namespace="/satqnet"):
    """The Foxglove layout of the twin: 3D on ``markers``, connectivity and forecast plots, diagnostics."""
    import foxglove.layouts as fl

    from .messages import threshold_tag

    three_d = fl.ThreeDeePanel(title="twin (frame earth)", config=fl.ThreeDeeConfig(
        fixed_frame="earth", follow_tf="earth",
        topics={f"{namespace}/markers": fl.BaseRendererRosMarkerTopicSettings(visible=True)}))
    conn = fl.PlotPanel(title="connectivity", config=fl.PlotConfig(paths=[
        fl.PlotSeries(value=f"{LIVE_METRICS}.city_frac", label="city_frac"),
        fl.PlotSeries(value=f"{LIVE_METRICS}.lcc_frac", label="lcc_frac")]))
    fc = fl.PlotPanel(title="forecast wait (s) per threshold", config=fl.PlotConfig(paths=[
        fl.PlotSeries(value=f"{LIVE_FORECAST}.wait_s.{c}_{threshold_tag(t)}", label=f"{c} {t:g}")
        for c in criteria for t in thresholds]))
    diag = fl.DiagnosticsSummaryPanel(title="diagnostics")
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=2, content=three_d),
        fl.SplitItem(proportion=1, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=1, content=conn),
            fl.SplitItem(proportion=1, content=fc),
            fl.SplitItem(proportion=1, content=diag)]))]))


def layout_json(cfg=None):
    """``config/foxglove/satqnet.json`` text for a resolved config (default: the baseline)."""
    from satqnet_core.config import load_config

    cfg = cfg or load_config(None)
    a = cfg["analysis"]
    layout = foxglove_layout(thresholds=[float(t) for t in a["thresholds"]], criteria=a["criteria"])
    return json.dumps(json.loads(layout.to_json()), indent=2) + "\n"


if __name__ == "__main__":
    # python -m satqnet_ros.foxglove_server > config/foxglove/satqnet.json
    print(layout_json(), end="")
