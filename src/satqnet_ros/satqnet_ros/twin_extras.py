"""What ``satqnet twin --record/--foxglove/--markers`` adds to the twin's process.

:func:`add_twin_arguments` adds the flags to the ``twin`` parser,
:func:`check_twin_arguments` validates them before any node starts (a
non-loopback host without ``--foxglove-allow-remote``, a port in use: one
line, exit 2), and :func:`twin_attachments` gives the factories
``run_twin(..., attachments=...)`` calls with the twin's rclpy context: each
returns an object with ``nodes`` (added to the twin's executor) and
``close()`` (called when the run ends). All of them only subscribe, so the
lockstep loop never waits for them.
"""

from pathlib import Path

__all__ = ["add_twin_arguments", "check_twin_arguments", "twin_attachments", "Attachment"]


class Attachment:
    """Nodes to spin with the twin and what to do at its end."""

    def __init__(self, nodes, close=None):
        self.nodes = list(nodes)
        self._close = close

    def close(self):
        if self._close is not None:
            self._close()


def add_twin_arguments(p):
    """``--record [FILE.mcap]``, ``--foxglove [HOST:PORT]``, ``--foxglove-allow-remote``, ``--markers``."""
    p.add_argument("--record", nargs="?", const="", metavar="FILE.mcap",
                   help="record every twin topic into an MCAP file (default <run dir>/twin.mcap)")
    p.add_argument("--foxglove", nargs="?", const="", metavar="HOST:PORT",
                   help="serve the live twin to Foxglove over WebSocket (default 127.0.0.1:8765)")
    p.add_argument("--foxglove-allow-remote", action="store_true",
                   help="let --foxglove listen on a non-loopback interface (no authentication!)")
    p.add_argument("--markers", action="store_true",
                   help="run the viz node (visualization_msgs markers, 2 Hz wall); implied by --record/--foxglove")


def check_twin_arguments(args):
    """Validate the flags; returns ``(host, port)`` of --foxglove or None."""
    if getattr(args, "foxglove", None) is None:
        return None
    from .foxglove_server import check_bind, parse_bind

    host, port = parse_bind(args.foxglove)
    check_bind(host, port, args.foxglove_allow_remote)
    return host, port


def twin_attachments(args, run_dir, config_file=None, overrides=()):
    """Factories ``make(context) -> Attachment`` for the flags in ``args``."""
    out = []
    bind = check_twin_arguments(args)
    wants_markers = bool(getattr(args, "markers", False) or bind is not None
                         or getattr(args, "record", None) is not None)
    if wants_markers:
        def viz(context):
            from rclpy.parameter import Parameter

            from .viz_node import VizNode

            params = [Parameter("config_file", value=str(config_file or ""))]
            if overrides:
                params.append(Parameter("overrides", Parameter.Type.STRING_ARRAY, [str(s) for s in overrides]))
            node = VizNode(context=context, parameter_overrides=params)
            return Attachment([node])
        out.append(viz)
    record = getattr(args, "record", None)
    if record is not None or bind is not None:
        path = (Path(record) if record else Path(run_dir) / "twin.mcap") if record is not None else None

        def watch(context):
            # one tap for both: one subscription and one callback per message
            from .foxglove_server import FoxgloveServer
            from .record import start_recording
            from .tap import TWIN_TOPICS, TopicTap

            tap = TopicTap(None, node_name="satqnet_watch", context=context, known=TWIN_TOPICS)
            closers = []
            if path is not None:
                closers.append(start_recording(path, tap=tap).close)
            if bind is not None:
                srv = FoxgloveServer(bind[0], bind[1], allow_remote=args.foxglove_allow_remote, tap=tap)
                closers.append(srv.close)
                print(f"foxglove: {srv.url} (layout config/foxglove/satqnet.json)", flush=True)
            return Attachment([tap], lambda: [c() for c in closers])
        out.append(watch)
    return out
