"""``satqnet record``: the twin's topics into an MCAP file.

Registered through the satqnet_ros verb entry points (or run as ``python -m
satqnet_ros.cli_record record ...``); the work is in :mod:`satqnet_ros.record`.
"""

import os
import sys
import time
from pathlib import Path

from satqnet_core.cli import positive_float
from satqnet_core.errors import SatqnetError

__all__ = ["register", "cmd_record", "default_record_path"]


def default_record_path(now=None):
    """``runs/record-<UTC timestamp>.mcap``."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(now))
    return Path("runs") / f"record-{stamp}.mcap"


def register(subparsers, add_config_args=None):
    """Add the ``record`` verb."""
    p = subparsers.add_parser(
        "record", help="record the running twin's topics into an MCAP file (Foxglove, ros2 bag)",
        description="Subscribe to every topic of a running twin (or those named) and write the serialized "
                    "messages with their ros2msg definitions into an MCAP file, until Ctrl-C, --duration, or "
                    "--idle-stop seconds without a message. A requested topic that no node publishes within "
                    "--wait seconds is an error (exit 2).")
    p.add_argument("--out", metavar="FILE.mcap", help="output file (default runs/record-<UTC>.mcap)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC",
                   help="only these topics (relative names are under /satqnet; default: all twin topics, "
                        "/clock and /diagnostics)")
    p.add_argument("--duration", type=positive_float, metavar="S", help="stop after S wall seconds")
    p.add_argument("--idle-stop", type=positive_float, metavar="S",
                   help="stop S wall seconds after the last message (e.g. when the twin has finished)")
    p.add_argument("--wait", type=positive_float, default=10.0, metavar="S",
                   help="seconds to wait for the topics to appear (default 10)")
    p.set_defaults(func=cmd_record)
    return p


def cmd_record(args):
    """Record until stopped; print what was written."""
    from .cliutil import ros_context, spin_for
    from .common import make_executor
    from .record import start_recording

    import rclpy

    out = Path(args.out) if args.out else default_record_path()
    context = ros_context("satqnet_record")
    rec = None
    try:
        rec = start_recording(out, context=context, topics=args.topics)
        ex = make_executor("single", context)
        ex.add_node(rec.tap)
        tap = rec.tap
        spin_for(ex, args.wait, stop=lambda: bool(tap.types) and not tap.missing() and args.topics is not None)
        if args.topics is not None and tap.missing():
            raise SatqnetError(f"topic {tap.missing()[0]} has no publisher on ROS_DOMAIN_ID "
                               f"{os.environ.get('ROS_DOMAIN_ID', '0')} within {args.wait:g} s")
        if not tap.types:
            raise SatqnetError(f"no twin topics on ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', '0')} "
                               f"within {args.wait:g} s (is `satqnet twin` running?)")
        print(f"recording {len(tap.types)} topics into {out} (Ctrl-C to stop)", file=sys.stderr)
        t_start = time.monotonic()
        last = {"n": -1, "t": time.monotonic()}

        def stop():
            now = time.monotonic()
            n = sum(tap.counts.values())
            if n != last["n"]:
                last["n"], last["t"] = n, now
            if args.duration is not None and now - t_start >= args.duration:
                return True
            return args.idle_stop is not None and now - last["t"] >= args.idle_stop

        try:
            spin_for(ex, None, stop=stop)
        except KeyboardInterrupt:
            pass
    except BaseException:
        if rec is not None:
            rec.close()
            rec.tap.destroy_node()
            if not rec.recorder.messages:
                out.unlink(missing_ok=True)
            rec = None
        raise
    finally:
        if rec is not None:
            rec.close()
            rec.tap.destroy_node()
        rclpy.try_shutdown(context=context)
    size = out.stat().st_size
    topics = ", ".join(f"{t} {n}" for t, n in sorted(rec.counts.items()))
    print(f"recorded {rec.recorder.messages} messages ({topics}) into {out} ({size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    from .cliutil import standalone

    sys.exit(standalone(register))
