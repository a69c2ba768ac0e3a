"""Shared argument handling of the ``satqnet`` verbs: typed converters, ``--config``/``--set``.

Converters raise :class:`argparse.ArgumentTypeError` with the reason, so a bad
value is one argparse error line naming the option (as ros2cli's typed
arguments do).
"""

import argparse
import os
from pathlib import Path

__all__ = ["positive_float", "positive_int", "add_config_args", "config_from_args", "preflight", "out_dir",
           "out_file"]


def positive_float(text):
    """argparse type: a number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{value:g} is not > 0")
    return value


def positive_int(text):
    """argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is not >= 1")
    return value


def add_config_args(p):
    """Add ``--config FILE`` and the repeatable ``--set KEY=VALUE`` to a verb's parser."""
    p.add_argument("--config", metavar="FILE", help="run config YAML (default: the embedded config/baseline.yaml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override any config key, e.g. --set time.horizon_s=600 (repeatable)")
    p.add_argument("--yes", action="store_true",
                   help="run even when the estimated memory is above the limit (half of this machine's RAM, "
                        "or $SATQNET_MEMORY_LIMIT_GIB)")


def config_from_args(args):
    """The resolved config named by ``--config`` and ``--set`` (bad input: ConfigError)."""
    from ..config import load_config

    return load_config(args.config, args.overrides)


def preflight(cfg, args, verb, copies=1, scope="run", plots=False, threads=None):
    """The preflight budget of ``cfg`` (:func:`satqnet_core.budget.preflight`) under ``--yes``.

    Called by every verb before it builds a scenario: caps and a memory
    estimate above the limit end the command with one line (exit 2).
    """
    from ..budget import preflight as check

    threads = getattr(args, "threads", None) if threads is None else threads
    return check(cfg, verb=verb, yes=getattr(args, "yes", False), copies=copies, scope=scope, plots=plots,
                 threads=threads)


def out_dir(path, option="--out"):
    """``path`` as an output directory, created now; a file or an unwritable path is one line (exit 2)."""
    from ..results import _make_dirs

    _make_dirs(path, option)
    return Path(path)


def out_file(path, option="--out"):
    """``path`` as an output file whose folder is created now; a directory or an unwritable path is one line."""
    from ..results import RunDirError, _make_dirs

    path = Path(path)
    if path.is_dir():
        raise RunDirError(option, str(path), "a file path (this is a directory)")
    _make_dirs(path.parent if str(path.parent) else Path("."), option)
    if path.exists() and not os.access(path, os.W_OK):
        raise RunDirError(option, str(path), "a writable file (permission denied)")
    return path
