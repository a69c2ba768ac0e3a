"""``satqnet replay``: publish an MCAP recording onto ROS, its /clock included.

Registered through the satqnet_ros verb entry points (or ``python -m
satqnet_ros.cli_replay replay FILE``); the work is in :mod:`satqnet_ros.record`.
"""

import sys

from satqnet_core.cli import positive_float

__all__ = ["register", "cmd_replay"]


def register(subparsers, add_config_args=None):
    """Add the ``replay`` verb."""
    p = subparsers.add_parser(
        "replay", help="republish an MCAP recording (with its /clock), paced or as fast as possible",
        description="Publish every message of FILE.mcap on its topic with the QoS of the twin (latched "
                    "topics latched). A truncated file is replayed up to the cut, which is then reported "
                    "(exit 2); an unreadable file or a topic not in it: one line, exit 2.")
    p.add_argument("file", metavar="FILE.mcap")
    p.add_argument("--rate", type=positive_float, default=1.0, metavar="X",
                   help="speed-up over the recorded wall-clock spacing (default 1)")
    p.add_argument("--fast", action="store_true", help="as fast as possible (ignores --rate)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these (absolute) topics")
    p.add_argument("--delay", type=float, default=1.0, metavar="S",
                   help="wall seconds between creating the publishers and the first message (default 1)")
    p.add_argument("--wait-subscribers", action="store_true",
                   help="start as soon as every replayed topic has a subscriber (--delay: the longest wait)")
    p.set_defaults(func=cmd_replay)
    return p


def cmd_replay(args):
    """Replay a file; exit 2 when it was cut short."""
    import rclpy

    from .cliutil import ros_context
    from .record import read_mcap, replay

    read_mcap(args.file).close()  # unreadable input: one line before any ROS node exists
    context = ros_context("satqnet_replay")
    try:
        res = replay(args.file, context=context, rate=None if args.fast else args.rate, topics=args.topics,
                     start_delay_s=max(0.0, args.delay), wait_subscribers=args.wait_subscribers)
    finally:
        rclpy.try_shutdown(context=context)
    print(f"replayed {res.published} messages on {len(res.topics)} topics from {args.file}")
    if res.stopped:
        print(f"satqnet replay: {res.stopped}; replayed what it holds", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    from .cliutil import standalone

    sys.exit(standalone(register))
