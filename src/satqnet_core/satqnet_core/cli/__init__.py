"""The ``satqnet`` command line: a thin layer, one verb per module.

The verbs are registered explicitly: :data:`VERBS` lists satqnet_core's verb
modules (``grid``, ``run``, ``sweep``, ``report``, ``bench``), each with a
``register(subparsers)`` that adds its parser and sets ``func``; other
packages add verbs through the ``satqnet.verbs`` entry-point group
(:mod:`.plugins`: satqnet_ros adds ``twin`` and ``monitor``).

Every verb that reads a config accepts ``--config FILE`` and ``--set
key.path=value`` (:mod:`.args`); bad input is reported as one line naming
the key, the value and what is allowed, with exit status 2 and nothing
computed lost.
"""

import argparse
import sys

from .. import __version__
from ..errors import SatqnetError
from . import bench, grid, report, run, sweep
from .args import positive_float, positive_int
from .plugins import register_plugins

__all__ = ["main", "build_parser", "run_verb", "VERBS", "positive_float", "positive_int"]

VERBS = (grid, run, sweep, report, bench)


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line (exit 2), like every other input error."""

    def error(self, message):
        message = " ".join(str(message).split())
        if len(message) > 400:
            message = message[:200] + " ... " + message[-150:]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser():
    """The ``satqnet`` parser: the core :data:`VERBS`, then the entry-point verbs."""
    parser = _Parser(
        prog="satqnet",
        description="Digital twin and design-space simulator for satellite-serviced quantum-network backbones.")
    parser.add_argument("--version", action="version", version=f"satqnet {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for verb in VERBS:
        verb.register(sub)
    register_plugins(sub)
    return parser


def main(argv=None):
    parser = build_parser()
    args, unknown = parser.parse_known_args(argv)
    if unknown and not getattr(args, "accepts_any_arguments", False):
        parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    return run_verb(parser, args)


def run_verb(parser, args, prog="satqnet"):
    """Run the parsed verb: a domain error is one line and exit 2, Ctrl-C one line and 130."""
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except SatqnetError as exc:
        print(f"{prog} {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog} {args.command}: interrupted", file=sys.stderr)
        return 130
