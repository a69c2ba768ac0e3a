"""Shared pieces of the satqnet_ros command-line verbs (``record``, ``replay``, ``view``).

Each verb module has ``register(subparsers, add_config_args=None)`` and a
``cmd_<verb>(args)``, like satqnet_core's ``cli_sweep``; :func:`standalone`
runs one without the ``satqnet`` front-end (``python -m
satqnet_ros.cli_record ...``), with the same one-line errors and exit 2.
"""

import argparse
import time


__all__ = ["standalone", "ros_context", "spin_for", "host_port"]


def standalone(register, argv=None, prog="satqnet"):
    """Parse ``argv`` with one verb's parser and run it; SatqnetError -> one line, exit 2."""
    parser = argparse.ArgumentParser(prog=prog)
    sub = parser.add_subparsers(dest="command")
    register(sub)
    args = parser.parse_args(argv)
    from satqnet_core.cli import run_verb

    return run_verb(parser, args, prog)


def ros_context(name):
    """An initialised rclpy Context, DDS on loopback unless asked otherwise (``common.apply_dds_environment``)."""
    import rclpy

    from .common import apply_dds_environment

    apply_dds_environment()

    context = rclpy.Context()
    rclpy.init(args=[name], context=context)
    return context


def spin_for(executor, seconds, stop=None, step_s=0.05):
    """Spin until ``seconds`` of wall time passed (None: forever) or ``stop()`` is true."""
    t_end = None if seconds is None else time.monotonic() + seconds
    while (t_end is None or time.monotonic() < t_end) and not (stop is not None and stop()):
        executor.spin_once(timeout_sec=step_s if t_end is None else max(0.0, min(step_s, t_end - time.monotonic())))


def host_port(text, default_host="127.0.0.1", default_port=8765, key="--foxglove"):
    """``HOST:PORT``, ``HOST`` or ``:PORT`` -> (host, port); raises SatqnetError naming ``key``."""
    from satqnet_core.errors import ConfigError

    text = (text or "").strip()
    host, sep, port = text.rpartition(":") if ":" in text else (text, "", "")
    host = host.strip("[]") or default_host
    if not port:
        return host, default_port
    try:
        value = int(port)
    except ValueError:
        raise ConfigError(key, text, "HOST:PORT with PORT an integer in 1..65535") from None
    if not 1 <= value <= 65535:
        raise ConfigError(key, text, "HOST:PORT with PORT an integer in 1..65535")
    return host, value
