"""Terminal monitor of a running twin (``satqnet monitor``; the ``ros2 topic echo`` stand-in).

Subscribes to ``metrics``, ``waits`` and ``waits/forecast`` of a twin
namespace (satqnet_interfaces Metrics, Waits, Forecast) and prints, at most
once per ``interval_s`` of wall time, the latest epoch's metrics and a waits
table (one criterion and window). It needs no config: the messages carry
their thresholds and windows.
"""

import math
import sys
import time

import numpy as np
from rclpy.node import Node
from satqnet_interfaces.msg import Forecast, Metrics, Waits

from . import common
from .messages import CRITERIA, CRITERION_CODE
from .typed_messages import forecast_table, metrics_row, waits_table

__all__ = ["MonitorNode", "format_status", "run_monitor", "main"]


def _s(v):
    v = float(v)
    if math.isnan(v):
        return "-"
    return "inf" if math.isinf(v) else f"{v:.1f}"


def format_status(metrics, waits, forecast, criterion="city", window_s=None):
    """Text block of the latest ``metrics`` row, ``waits`` and ``forecast`` tables.

    Parameters
    ----------
    metrics : numpy record (one row of the metrics table) or None
    waits, forecast : structured arrays or None
    criterion : {"city", "lcc"}
    window_s : float, optional
        Window of the waits table (default: the shortest present).
    """
    lines = []
    if metrics is not None:
        t = float(metrics["t_s"])
        h, rem = divmod(int(t), 3600)
        lines.append(f"epoch {int(metrics['k'])} (t = {h:d}:{rem // 60:02d}:{rem % 60:02d} sim)  "
                     f"city {float(metrics['city_frac']):.3f}  lcc {float(metrics['lcc_frac']):.3f}  "
                     f"S {float(metrics['S']):.4g} ebit/s  E {float(metrics['E']):.4g} ebit/s  "
                     f"|E| {int(metrics['n_edges'])}" + ("  (held)" if int(metrics["held"]) else ""))
    code = CRITERION_CODE[criterion]
    if waits is not None and waits.shape[0]:
        w = waits[waits["criterion"] == code]
        if w.shape[0]:
            ws = float(np.min(w["window_s"])) if window_s is None else float(window_s)
            w = w[w["window_s"] == ws]
            fc = {}
            if forecast is not None:
                for r in forecast[forecast["criterion"] == code]:
                    fc[float(r["threshold"])] = float(r["wait_s"])
            lines.append(f"  {criterion}, W = {ws:g} s (window start {int(w['k'][0]) if w.shape[0] else '-'}):")
            lines.append(f"  {'theta':>6} {'up':>3} {'open down':>10} {'last down':>10} {'mean wait':>10} "
                         f"{'runs':>6} {'up frac':>8} {'forecast':>9}")
            for r in w:
                th = float(r["threshold"])
                lines.append(f"  {th:>6.2f} {int(r['up']):>3d} {_s(r['open_down_s']):>10} {_s(r['last_down_s']):>10} "
                             f"{_s(r['mean_wait_s']):>10} {int(r['n_down_runs']):>6d} {float(r['up_fraction']):>8.3f} "
                             f"{_s(fc.get(th, math.nan)):>9}")
    return "\n".join(lines)


class MonitorNode(Node):
    """Keeps the latest row of each result topic."""

    def __init__(self, **kwargs):
        kwargs.setdefault("namespace", common.NAMESPACE)
        super().__init__("monitor", **kwargs)
        self.declare_parameter("interval_s", 1.0, common.float_range(0.0, 3600.0, "wall seconds between prints"))
        self.declare_parameter("criterion", "city", common.describe("criterion of the waits table: city | lcc"))
        self.metrics = self.waits = self.forecast = None
        self.updates = 0
        self.errors = 0
        for topic, kind, attr, read in (("metrics", Metrics, "metrics", metrics_row),
                                        ("waits", Waits, "waits", waits_table),
                                        ("waits/forecast", Forecast, "forecast", forecast_table)):
            self.create_subscription(kind, topic, self._keeper(attr, read), 10)

    def _keeper(self, attr, read):
        def cb(msg):
            try:
                rows = read(msg)
            except (ValueError, IndexError) as exc:
                self.errors += 1
                self.get_logger().error(f"{attr} message rejected: {exc}", throttle_duration_sec=5.0)
                return
            setattr(self, attr, rows)
            if attr == "metrics":
                self.updates += 1
        return cb


def _print_loop(node, executor, interval_s, count, timeout_s, criterion, stream):
    import rclpy

    printed, seen, t_print = 0, 0, 0.0
    t0 = time.monotonic()
    while rclpy.ok(context=node.context):
        executor.spin_once(timeout_sec=0.1)
        now = time.monotonic()
        if node.updates > seen and now - t_print >= interval_s:
            seen, t_print = node.updates, now
            print(format_status(node.metrics, node.waits, node.forecast, criterion) + "\n", file=stream, flush=True)
            printed += 1
            if count is not None and printed >= count:
                return 0
        if timeout_s is not None and now - t0 > timeout_s:
            return 0 if printed else 1
    return 0


def run_monitor(namespace="/satqnet", interval_s=1.0, count=None, timeout_s=None, criterion="city",
                stream=None, context=None):
    """Print the twin's state until interrupted, ``count`` prints or ``timeout_s``.

    Parameters
    ----------
    namespace : str
        Namespace of the twin's topics.
    interval_s : float
        Least wall time between two prints, s.
    count : int, optional
        Exit after this many prints.
    timeout_s : float, optional
        Exit after this much wall time, s.
    criterion : {"city", "lcc"}
    stream : file, optional
        Default stdout.
    context : rclpy.Context, optional
        An initialised context (default: a new one on ``ROS_DOMAIN_ID``).

    Returns
    -------
    int
        0, or 1 if nothing arrived before ``timeout_s``.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    if criterion not in CRITERIA:
        raise ValueError(f"criterion {criterion!r}: city | lcc")
    own = context is None
    if own:
        common.apply_dds_environment()
        context = rclpy.Context()
        rclpy.init(args=["satqnet_monitor"], context=context)
    node = MonitorNode(context=context, namespace=namespace)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    try:
        return _print_loop(node, ex, interval_s, count, timeout_s, criterion, stream or sys.stdout)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        ex.shutdown()
        node.destroy_node()
        if own:
            rclpy.try_shutdown(context=context)


def main(args=None):
    """Executable ``monitor`` (parameters interval_s, criterion; remap the namespace with __ns)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    common.apply_dds_environment()
    rclpy.init(args=args if args is not None else sys.argv)
    node = None
    try:
        node = MonitorNode()
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        _print_loop(node, ex, node.get_parameter("interval_s").value, None, None,
                    node.get_parameter("criterion").value, sys.stdout)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
