"""``satqnet view [FILE.mcap]``: the browser view of the live twin, or of a recording.

Registered through the satqnet_ros verb entry points (or ``python -m
satqnet_ros.cli_view view ...``); the work is in :mod:`satqnet_ros.view_server`.
"""

import sys

from satqnet_core.cli import positive_float

__all__ = ["register", "cmd_view"]


def _config_args(p):
    p.add_argument("--config", metavar="FILE", help="run config YAML of the twin (city names, rate scale)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="config override, as for `satqnet twin` (repeatable)")


def register(subparsers, add_config_args=None):
    """Add the ``view`` verb."""
    p = subparsers.add_parser(
        "view", help="serve a browser view (map, connectivity series, forecast) of the twin or an MCAP file",
        description="Serve a self-contained page on http://127.0.0.1:PORT/ (no internet needed) showing the "
                    "running twin (same ROS_DOMAIN_ID) or, with FILE.mcap, a recording replayed at its pace. "
                    "Give the twin's --config/--set for the city names.")
    p.add_argument("file", nargs="?", metavar="FILE.mcap", help="replay this recording instead of the live twin")
    (add_config_args or _config_args)(p)
    p.add_argument("--port", type=int, default=8766, metavar="N", help="HTTP port (default 8766; 0: any free)")
    p.add_argument("--host", default="127.0.0.1", help="interface (default 127.0.0.1; others need --allow-remote)")
    p.add_argument("--allow-remote", action="store_true", help="allow a non-loopback --host (no authentication!)")
    p.add_argument("--rate", type=positive_float, default=1.0, metavar="X", help="MCAP replay speed-up (default 1)")
    p.add_argument("--fast", action="store_true", help="MCAP: load everything at once")
    p.add_argument("--duration", type=positive_float, metavar="S", help="exit after S seconds (default: Ctrl-C)")
    p.set_defaults(func=cmd_view)
    return p


def cmd_view(args):
    """Serve until Ctrl-C (or --duration)."""
    import threading

    from satqnet_core.config import load_config
    from satqnet_core.errors import ConfigError
    from satqnet_core.scenario import Scenario

    from .foxglove_server import _is_loopback
    from .view_server import ViewServer, ViewStore, live_source, mcap_source

    if not _is_loopback(args.host) and not args.allow_remote:
        raise ConfigError("--host", args.host, "a loopback host (127.0.0.1, ::1, localhost) unless --allow-remote")
    if not 0 <= args.port <= 65535:
        raise ConfigError("--port", args.port, "0..65535")
    cfg = load_config(args.config, args.overrides)
    sc = Scenario.from_config(cfg)
    store = ViewStore(sc.cities.name, sc.city_station, (sc.link.min_rate_hz, sc.link.source_rate_hz))
    context = None
    stop = None
    if args.file:
        stop = mcap_source(store, args.file, rate=None if args.fast else args.rate)
    srv = ViewServer(store, args.host, args.port)
    try:
        if not args.file:
            from .cliutil import ros_context

            context = ros_context("satqnet_view")
            _tap, stop = live_source(store, context)
        print(f"satqnet view: {srv.url} ({'replaying ' + args.file if args.file else 'live twin'}; Ctrl-C to stop)",
              flush=True)
        threading.Event().wait(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        if stop is not None:
            stop.set()
        srv.close()
        if context is not None:
            import rclpy

            rclpy.try_shutdown(context=context)
    return 0


if __name__ == "__main__":
    from .cliutil import standalone

    sys.exit(standalone(register))
