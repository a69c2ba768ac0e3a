"""``satqnet twin`` and ``satqnet monitor``: the verbs satqnet_ros adds to the ``satqnet`` command.

Declared in the ``satqnet.verbs`` entry-point group (setup.py), as ROS 2
packages add ``ros2`` verbs through ``ros2cli.command``; satqnet_core's CLI
finds them with importlib.metadata (:mod:`satqnet_core.cli.plugins`) once
the workspace is sourced. This module imports no ROS code itself: rclpy and
the nodes load inside the verbs, so ``satqnet --help`` stays quick.
"""

import importlib
import os
import sys
from pathlib import Path

from satqnet_core.cli.args import add_config_args, positive_float, preflight
from satqnet_core.errors import SatqnetError

__all__ = ["register_twin", "register_monitor", "cmd_twin", "cmd_monitor"]


def _require_rclpy():
    """Fail with one line, not a traceback, where this environment lacks ROS 2."""
    try:
        importlib.import_module("rclpy")
    except ImportError as exc:
        raise SatqnetError(f"this verb needs ROS 2 (rclpy): {exc}; source install/setup.bash") from None


def cmd_twin(args):
    """Run the ROS 2 twin to the horizon; print the summary table and the run directory."""
    from satqnet_core.cli.run import describe_scenario
    from satqnet_core.config import load_config
    from satqnet_core.results import format_summary_table
    from satqnet_core.scenario import Scenario

    cfg = load_config(args.config, args.overrides)  # bad input fails here, before any node starts
    preflight(cfg, args, "twin", copies=4 if args.processes else 1, threads=1)  # nodes run one engine thread
    _require_rclpy()
    from . import twin
    from .common import normalize_namespace
    from .rundir import check_out_dir, claim_run_dir, twin_run_dir
    from .twin_extras import twin_attachments

    ns = normalize_namespace(args.namespace)
    if args.out:
        check_out_dir(args.out)  # a finished run is refused in one line before any node starts
    print(describe_scenario(Scenario.from_config(cfg)))
    out = claim_run_dir(Path(args.out) if args.out else twin_run_dir(cfg, ns))
    controller = {"mode": args.mode, "real_time_factor": args.real_time_factor,
                  "forecast": not args.no_forecast, "lookahead_s": args.lookahead_s}
    try:
        res = twin.run_twin(args.config, args.overrides, processes=args.processes, out_dir=out,
                            controller=controller, progress=not args.quiet, namespace=ns,
                            attachments=twin_attachments(args, out, args.config, args.overrides))
    except KeyboardInterrupt:
        print(f"\ninterrupted: {out} is marked INCOMPLETE (no summary written)", file=sys.stderr)
        return 130
    except twin.StageExited as exc:
        print(f"satqnet twin: {exc}; {out} is marked INCOMPLETE", file=sys.stderr)
        return 1
    if res.returncode != 0 or res.summary is None:
        print(f"satqnet twin: the run did not complete; see {out}/INCOMPLETE", file=sys.stderr)
        return 1
    t = res.summary.get("timing", {})
    print()
    print(format_summary_table(res.summary))
    print()
    print(f"wall {res.wall_s:.1f} s ({t.get('steady_epochs_per_s', float('nan')):.0f} epochs/s in lockstep, "
          f"{'4 processes' if args.processes else '1 process'}; dropped epochs {t.get('dropped_epochs', 0)})")
    print(f"run directory: {res.run_path}")
    return 0


def cmd_monitor(args):
    """Print live metrics and waits of a running twin."""
    _require_rclpy()
    from .monitor import run_monitor

    rc = run_monitor(namespace=args.namespace, interval_s=args.interval, count=args.count,
                     timeout_s=args.timeout, criterion=args.criterion)
    if rc:
        print(f"satqnet monitor: no metrics on {args.namespace} within {args.timeout:g} s "
              f"(ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', '0')})", file=sys.stderr)
    return rc


def register_twin(sub):
    """Add the ``twin`` verb (entry point ``satqnet.verbs: twin``)."""
    p = sub.add_parser("twin", help="run the ROS 2 digital twin (lockstep sim time) and write a run directory")
    add_config_args(p)
    p.add_argument("--out", metavar="DIR", help="run directory, new or empty "
                   "(default runs/<UTC timestamp>-<config hash>-<namespace>, made unique)")
    p.add_argument("--namespace", default="/satqnet", metavar="NS",
                   help="twin namespace (default /satqnet with the global /clock; any other twin runs on NS/clock)")
    p.add_argument("--processes", action="store_true", help="one OS process per node (default: all in one)")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                   help="lockstep (default, exact) or realtime (wall-clock paced, may drop epochs)")
    p.add_argument("--real-time-factor", type=positive_float, default=1.0, metavar="X",
                   help="realtime mode: sim seconds per wall second (default 1)")
    p.add_argument("--lookahead-s", type=positive_float, default=600.0, metavar="S",
                   help="forecast look-ahead in sim seconds (default 600)")
    p.add_argument("--no-forecast", action="store_true", help="skip waits/forecast")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    from .twin_extras import add_twin_arguments

    add_twin_arguments(p)
    p.set_defaults(func=cmd_twin)


def register_monitor(sub):
    """Add the ``monitor`` verb (entry point ``satqnet.verbs: monitor``)."""
    p = sub.add_parser("monitor", help="print live metrics and waits of a running twin")
    p.add_argument("--namespace", default="/satqnet", help="twin namespace (default /satqnet)")
    p.add_argument("--interval", type=positive_float, default=1.0, metavar="S", help="seconds between prints")
    p.add_argument("--criterion", choices=("city", "lcc"), default="city")
    p.add_argument("--count", type=int, metavar="N", help="exit after N prints")
    p.add_argument("--timeout", type=positive_float, metavar="S", help="exit after S seconds")
    p.set_defaults(func=cmd_monitor)
