"""What every satqnet node shares: config parameters, QoS, diagnostics, main().

The simulation config is one set of ROS parameters on every node:

- ``config_file``: the run config YAML of ``satqnet run`` ('' = the shipped
  baseline); relative paths are tried against the working directory and the
  shipped ``config/`` folder;
- ``overrides``: ``key.path=value`` strings, exactly like ``--set``;
- one parameter per scalar or flat-list config key (``time.horizon_s``,
  ``analysis.windows_s``, ...), unset by default; a set one is applied after
  ``overrides``. In a params file these nest naturally
  (``time: {horizon_s: 300}``). Keys whose values are not ROS parameter types
  (``constellation.shells``, ``ground.regions``) go through ``overrides``.

All of them are read once at startup and resolved by
:func:`satqnet_core.config.load_config`, so the ROS front-end and the batch
CLI share one schema and one validator; a change at runtime is refused with
the reason (restart the node, then ``~/reset`` the run).
"""

import json
import sys
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from satqnet_core.config import DEFAULTS, config_dir, load_config
from satqnet_core.errors import ConfigError, SatqnetError

__all__ = [
    "NAMESPACE",
    "QOS_CLOCK",
    "QOS_CLOCK_SUB",
    "QOS_EPOCH",
    "QOS_TABLE",
    "QOS_LATCHED",
    "CONFIG_PARAMETERS",
    "describe",
    "float_range",
    "int_range",
    "declare_config_parameters",
    "load_node_config",
    "config_overrides",
    "refuse_config_changes",
    "make_executor",
    "WallTimer",
    "Diagnostics",
    "OK",
    "WARN",
    "ERROR",
    "run_node",
]

NAMESPACE = "satqnet"

# /clock is published reliable keep-last(1) and read best-effort keep-last(1),
# like rclcpp's ClockQoS: our subscribers then also match best-effort clock
# sources (rosbag2, simulators), and TimeSource subscribers match us. A
# clock lost in lockstep is sent again after resend_timeout_s.
QOS_CLOCK = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)
QOS_CLOCK_SUB = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
# Per-epoch bulk tables (satellites, edges): keep-last(1) so a stage that
# falls behind in realtime mode skips to the newest epoch instead of queueing.
QOS_EPOCH = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)
# Result tables (metrics, windows, accumulation, waits): nothing may be lost
# (the controller rebuilds the trace from them), so a deep reliable history.
QOS_TABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
# Published once (ground_stations): late joiners get the last sample.
QOS_LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

# Config keys that map to one ROS parameter each (scalars and flat lists).
_NOT_PARAMETERS = {("constellation", "shells"), ("ground", "regions")}
CONFIG_PARAMETERS = tuple(f"{sect}.{key}" for sect, keys in DEFAULTS.items() for key in keys
                          if (sect, key) not in _NOT_PARAMETERS)
_STARTUP_ONLY = {"config_file", "overrides", "executor", *CONFIG_PARAMETERS}


def describe(text, read_only=False, **kw):
    """``ParameterDescriptor`` with a description (and optional ranges)."""
    return ParameterDescriptor(description=text, read_only=read_only, **kw)


def float_range(lo, hi, text):
    """Descriptor of a float parameter limited to [lo, hi]."""
    return describe(text, floating_point_range=[FloatingPointRange(from_value=float(lo), to_value=float(hi))])


def int_range(lo, hi, text):
    """Descriptor of an integer parameter limited to [lo, hi]."""
    return describe(text, integer_range=[IntegerRange(from_value=int(lo), to_value=int(hi), step=1)])


def declare_config_parameters(node):
    """Declare ``config_file``, ``overrides``, one parameter per config key, ``executor``."""
    node.declare_parameter("executor", "events", describe(
        "executable only: events (rclpy's EventsExecutor, about 1.5x faster here) | single "
        "(SingleThreadedExecutor); read at startup"))
    node.declare_parameter("config_file", "", describe(
        "run config YAML of `satqnet run` ('' = the shipped config/baseline.yaml); read at startup"))
    node.declare_parameter("overrides", Parameter.Type.STRING_ARRAY, describe(
        "config overrides key.path=value, like `satqnet run --set`; read at startup"))
    for name in CONFIG_PARAMETERS:
        node.declare_parameter(name, None, describe(
            f"config key {name} (MODEL.md s11); unset = value from config_file/overrides; read at startup",
            dynamic_typing=True))


def _value(node, name):
    try:
        return node.get_parameter(name).value
    except Exception:  # ParameterUninitializedException: declared without a default
        return None


def config_overrides(node):
    """The ``--set`` style override list of a node's parameters (in order of application)."""
    out = [str(s) for s in (_value(node, "overrides") or []) if str(s).strip()]
    for name in CONFIG_PARAMETERS:
        v = _value(node, name)
        if v is None:
            continue
        if not isinstance(v, (str, bool, int, float)):
            v = list(v)
        out.append(f"{name}={json.dumps(v)}")  # JSON is valid YAML: types survive the round trip
    return out


def _config_path(text):
    if not text:
        return None
    p = Path(text).expanduser()
    cands = [p] if p.is_absolute() else [p, config_dir() / p, config_dir() / p.name, config_dir().parent / p]
    for cand in cands:
        if cand.is_file():
            return cand
    raise ConfigError("config_file", text, "an existing YAML file (absolute, relative to the working "
                      f"directory or to {config_dir()})")


def load_node_config(node):
    """Resolved config of a node's parameters; raises ConfigError on bad input."""
    return load_config(_config_path(_value(node, "config_file") or ""), config_overrides(node))


def refuse_config_changes(params, extra=None):
    """Set-parameters callback body: refuse startup-only keys, then ``extra``.

    Parameters
    ----------
    params : list of rclpy.parameter.Parameter
    extra : callable, optional
        ``extra(param) -> str or None``: reason to refuse a node-specific one.
    """
    for p in params:
        if p.name in _STARTUP_ONLY:
            return SetParametersResult(successful=False, reason=(
                f"{p.name} is read at startup only: restart the nodes with the new value "
                "(the simulation config must be the same on every node)"))
        if extra is not None:
            reason = extra(p)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
    return SetParametersResult(successful=True)


class WallTimer:
    """A timer on the steady (wall) clock, whatever ``use_sim_time`` says."""

    @staticmethod
    def create(node, period_s, callback):
        return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


class Diagnostics:
    """``/diagnostics`` status of one node at ~1 Hz wall time (for humans).

    Parameters
    ----------
    node : rclpy.node.Node
    values : callable
        ``values() -> (level, message, dict)``; level a DiagnosticStatus byte.
    period_s : float
    """

    def __init__(self, node, values, period_s=1.0):
        self._node = node
        self._values = values
        self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._timer = WallTimer.create(node, period_s, self.publish)
        self._name = f"satqnet: {node.get_fully_qualified_name()}"

    def publish(self):
        level, message, kv = self._values()
        st = DiagnosticStatus(level=level, name=self._name, message=message,
                              hardware_id=self._node.get_fully_qualified_name())
        st.values = [KeyValue(key=str(k), value=str(v)) for k, v in kv.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self._node.get_clock().now().to_msg()
        self._pub.publish(arr)


OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR


def make_executor(kind, context=None):
    """An rclpy executor: ``"events"`` (EventsExecutor, if this rclpy has it) or ``"single"``."""
    from rclpy.executors import SingleThreadedExecutor

    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:  # rclpy before Jazzy
            pass
        else:
            try:
                return EventsExecutor(context=context)
            except (OSError, ValueError):
                # it enables faulthandler on sys.stderr, which needs a real file
                # descriptor (not so under pytest's capture): fall back
                pass
    elif kind != "single":
        raise ConfigError("executor", kind, "events | single")
    return SingleThreadedExecutor(context=context)


def run_node(factory, args=None, name="satqnet_node"):
    """``main()`` body of a node executable.

    Initialises rclpy on the process arguments, builds the node, spins it
    until shutdown or until the node's ``done`` future completes, and maps
    a bad config to one error line and exit status 2.

    Parameters
    ----------
    factory : callable
        ``factory(context=...) -> Node``.
    args : list of str, optional
        Command line (default ``sys.argv``).
    name : str
        Logger name for startup errors.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=args if args is not None else sys.argv)
    node = None
    rc = 0
    try:
        node = factory()
        executor = make_executor(node.get_parameter("executor").value, node.context)
        executor.add_node(node)
        done = getattr(node, "done", None)
        # spin_once in a loop: Jazzy's EventsExecutor.spin() busy-waits without dispatching
        while rclpy.ok(context=node.context) and not (done is not None and done.done()):
            executor.spin_once(timeout_sec=0.1)
        if done is not None and done.done():
            rc = int(done.result() or 0)
    except SatqnetError as exc:
        rclpy.logging.get_logger(name).error(f"invalid parameters: {exc}")
        rc = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return rc
