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

DDS stays on loopback unless asked otherwise (:func:`apply_dds_environment`,
called by every node's ``main()`` before ``rclpy.init``, by ``satqnet twin``
and by the launch file): ``SATQNET_DDS=loopback`` (the default) points Fast
DDS at the shipped profile ``config/dds/fastdds_loopback.xml`` (shared memory
plus UDP on 127.0.0.1 only) with ``ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT``;
``SATQNET_DDS=multihost`` leaves discovery to the network (SUBNET).
"""

import json
import os
import re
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
    "DEFAULT_NAMESPACE",
    "normalize_namespace",
    "clock_topic",
    "namespace_ros_args",
    "EPOCH_QUEUE_DEPTH",
    "LOCKSTEP_WINDOW_DEFAULT",
    "QOS_CLOCK",
    "QOS_CLOCK_SUB",
    "QOS_EPOCH",
    "QOS_LATEST",
    "QOS_TABLE",
    "QOS_RESULTS",
    "QOS_LATCHED",
    "CONFIG_PARAMETERS",
    "describe",
    "float_range",
    "int_range",
    "declare_config_parameters",
    "default_sim_time",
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
    "DDS_MODES",
    "DDS_PROFILE_NAME",
    "loopback_profile_path",
    "dds_environment",
    "apply_dds_environment",
]

NAMESPACE = "satqnet"
DEFAULT_NAMESPACE = "/" + NAMESPACE
_NS_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def normalize_namespace(namespace):
    """``"twin2"``, ``"/twin2/"`` -> ``"/twin2"``; raises ConfigError on a name ROS refuses.

    Parameters
    ----------
    namespace : str or None
        A twin's namespace (None or '' = :data:`DEFAULT_NAMESPACE`).
    """
    text = str(namespace or "").strip()
    tokens = [t for t in text.strip("/").split("/")] if text.strip("/") else []
    if not text:
        return DEFAULT_NAMESPACE
    if not tokens or not all(_NS_TOKEN.fullmatch(t) for t in tokens):
        raise ConfigError("namespace", namespace, "a ROS namespace: /-separated names of letters, digits "
                          "and _ , each starting with a letter or _ (e.g. /twin2)")
    return "/" + "/".join(tokens)


def clock_topic(namespace):
    """The sim clock of a twin: ``/clock`` for the default ``/satqnet``, else ``<namespace>/clock``.

    The default twin keeps the global /clock that ``use_sim_time`` users
    expect; every other twin has a clock of its own, so N twins share a
    domain without driving each other's nodes.
    """
    ns = normalize_namespace(namespace)
    return "/clock" if ns == DEFAULT_NAMESPACE else f"{ns}/clock"


def namespace_ros_args(namespace, with_ns=True):
    """``--ros-args`` rules putting a node into a twin: ``-r __ns:=NS`` and the /clock remap.

    Parameters
    ----------
    namespace : str
    with_ns : bool
        Include ``-r __ns:=NS`` (False for nodes built with ``namespace=``).

    Returns
    -------
    list of str
        Arguments that follow ``--ros-args`` (empty /clock remap for the
        default namespace).
    """
    ns = normalize_namespace(namespace)
    out = ["-r", f"__ns:={ns}"] if with_ns else []
    clock = clock_topic(ns)
    if clock != "/clock":
        out += ["-r", f"/clock:={clock}"]
    return out

# Lockstep keeps up to ``lockstep_window`` epochs in the pipeline at once
# (controller parameter, default LOCKSTEP_WINDOW_DEFAULT); every per-epoch
# queue (/clock, satellites, edges) holds EPOCH_QUEUE_DEPTH messages, so no
# epoch of a full window is ever overwritten in a reader's queue.
EPOCH_QUEUE_DEPTH = 32
LOCKSTEP_WINDOW_DEFAULT = 8
# /clock is published reliable and read best-effort, keep-last, like rclcpp's
# ClockQoS: our subscribers then also match best-effort clock sources
# (rosbag2, simulators), and TimeSource subscribers match us. A clock lost in
# lockstep is sent again after resend_timeout_s (the connectivity node keeps
# the later epochs until the lost one has come through).
QOS_CLOCK = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=EPOCH_QUEUE_DEPTH,
                       reliability=ReliabilityPolicy.RELIABLE)
QOS_CLOCK_SUB = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=EPOCH_QUEUE_DEPTH,
                           reliability=ReliabilityPolicy.BEST_EFFORT)
# Per-epoch bulk tables (satellites, edges): keep-last(EPOCH_QUEUE_DEPTH), so
# a full lockstep window queues, and a stage that falls further behind in
# realtime mode skips to the newest epochs instead of queueing without bound.
QOS_EPOCH = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=EPOCH_QUEUE_DEPTH,
                       reliability=ReliabilityPolicy.RELIABLE)
# Readers that want the newest epoch only (viz): keep-last(1).
QOS_LATEST = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)
# Result tables (metrics, windows, accumulation, waits): nothing may be lost
# (the controller rebuilds the trace from them), so a deep reliable history.
QOS_TABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
# Publishers of the result tables: the same, transient-local, so a late joiner
# that asks for transient-local gets the latest records (up to 1000); the
# controller's own subscriptions stay volatile (QOS_TABLE), so a new
# controller never reads an earlier run's rows.
QOS_RESULTS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Published once (ground_stations): late joiners get the last sample.
QOS_LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

# Config keys that map to one ROS parameter each (scalars and flat lists).
_NOT_PARAMETERS = {("constellation", "shells"), ("ground", "regions")}
CONFIG_PARAMETERS = tuple(f"{sect}.{key}" for sect, keys in DEFAULTS.items() for key in keys
                          if (sect, key) not in _NOT_PARAMETERS)
_STARTUP_ONLY = {"config_file", "overrides", "executor", "use_sim_time", *CONFIG_PARAMETERS}


def describe(text, read_only=False, **kw):
    """``ParameterDescriptor`` with a description (and optional ranges)."""
    return ParameterDescriptor(description=text, read_only=read_only, **kw)


def float_range(lo, hi, text):
    """Descriptor of a float parameter limited to [lo, hi]."""
    return describe(text, floating_point_range=[FloatingPointRange(from_value=float(lo), to_value=float(hi))])


def int_range(lo, hi, text, read_only=False):
    """Descriptor of an integer parameter limited to [lo, hi]."""
    return describe(text, read_only=read_only,
                    integer_range=[IntegerRange(from_value=int(lo), to_value=int(hi), step=1)])


def declare_config_parameters(node):
    """Declare ``config_file``, ``overrides``, one parameter per config key, ``executor``."""
    node.declare_parameter("executor", "events", describe(
        "executable only: events (rclpy's EventsExecutor, about 1.5x faster here) | single "
        "(SingleThreadedExecutor); read at startup", read_only=True))
    node.declare_parameter("config_file", "", describe(
        "run config YAML of `satqnet run` ('' = the shipped config/baseline.yaml); read at startup", read_only=True))
    node.declare_parameter("overrides", Parameter.Type.STRING_ARRAY, describe(
        "config overrides key.path=value, like `satqnet run --set`; read at startup", read_only=True))
    for name in CONFIG_PARAMETERS:
        node.declare_parameter(name, None, describe(
            f"config key {name} (MODEL.md s11); unset = value from config_file/overrides; read at startup",
            read_only=True, dynamic_typing=True))


def default_sim_time(node, value=True):
    """Set ``use_sim_time`` to ``value`` unless a params file or ``-p`` set it (the pipeline stages follow /clock)."""
    if "use_sim_time" not in (getattr(node, "_parameter_overrides", None) or {}):
        node.set_parameters([Parameter("use_sim_time", value=value)])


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
    """Resolved config of a node's parameters; raises ConfigError on bad input.

    Call it once every parameter is declared: an override of a parameter the
    node does not declare is refused here (:func:`satqnet_ros.params.check_unknown_parameters`).
    """
    from .params import check_unknown_parameters

    check_unknown_parameters(node)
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
    stamp : callable, optional
        ``stamp() -> builtin_interfaces/Time`` (default: the node's clock,
        sim time where ``use_sim_time``); the controller passes its epoch's.
    """

    def __init__(self, node, values, period_s=1.0, stamp=None):
        self._node = node
        self._values = values
        self._stamp = stamp
        self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._timer = WallTimer.create(node, period_s, self.publish)
        self._name = f"satqnet: {node.get_fully_qualified_name()}"

    def publish(self):
        level, message, kv = self._values()
        st = DiagnosticStatus(level=level, name=self._name, message=message,
                              hardware_id=self._node.get_fully_qualified_name())
        st.values = [KeyValue(key=str(k), value=str(v)) for k, v in kv.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self._stamp() if self._stamp is not None else self._node.get_clock().now().to_msg()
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


DDS_MODES = ("loopback", "multihost")
DDS_PROFILE_NAME = "fastdds_loopback.xml"
_PROFILE_VAR = "FASTRTPS_DEFAULT_PROFILES_FILE"
_RANGE_VAR = "ROS_AUTOMATIC_DISCOVERY_RANGE"


def loopback_profile_path():
    """The shipped Fast DDS loopback profile: the source checkout's, else the installed one.

    Source checkout: ``config/dds/`` at the repository root (found through
    this file's real path, which a colcon ``--symlink-install`` keeps);
    install: ``share/satqnet_ros/dds/`` (setup.py data_files).
    """
    for parent in Path(__file__).resolve().parents:
        cand = parent / "config" / "dds" / DDS_PROFILE_NAME
        if cand.is_file():
            return cand
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        cand = Path(get_package_share_directory("satqnet_ros")) / "dds" / DDS_PROFILE_NAME
        if cand.is_file():
            return cand
    except (ImportError, PackageNotFoundError):
        pass
    raise ConfigError(_PROFILE_VAR, None, f"a Fast DDS profile: the shipped {DDS_PROFILE_NAME} is not installed"
                      " (rebuild), or set the variable to a profile of yours, or SATQNET_DDS=multihost")


def dds_environment(env=None):
    """The DDS environment changes satqnet makes, ``{name: value, or None to unset}``.

    ``SATQNET_DDS`` (default ``loopback``) picks the mode:

    - ``loopback``: unless ``FASTRTPS_DEFAULT_PROFILES_FILE`` names a profile
      of the user's (which then rules alone), it is set to the shipped
      loopback profile, ``ROS_AUTOMATIC_DISCOVERY_RANGE`` to ``SYSTEM_DEFAULT``
      and ``ROS_LOCALHOST_ONLY`` unset. ``LOCALHOST`` must not stay: for it
      rmw_fastrtps (Jazzy) appends its own shared-memory and UDPv4 transports
      to the profile's, and that UDPv4 transport, with no interface
      allow-list, binds a 0.0.0.0 and an <interface address> ephemeral UDP
      socket per participant. The profile itself does what LOCALHOST means
      (no multicast, unicast discovery of 127.0.0.1 peers).
    - ``multihost``: the shipped profile is dropped if set; the discovery
      range defaults to ``SUBNET`` (``LOCALHOST`` or unset become SUBNET).
      Authenticate across hosts with SROS2 (README).

    Parameters
    ----------
    env : mapping, optional
        The environment to read (default ``os.environ``).

    Raises
    ------
    ConfigError
        ``SATQNET_DDS`` is not one of :data:`DDS_MODES`, or the shipped
        profile is needed and missing.
    """
    env = os.environ if env is None else env
    mode = env.get("SATQNET_DDS", "").strip().lower() or "loopback"
    if mode not in DDS_MODES:
        raise ConfigError("SATQNET_DDS", env.get("SATQNET_DDS"), " | ".join(DDS_MODES))
    profile = env.get(_PROFILE_VAR, "")
    if mode == "multihost":
        changes = {}
        if profile and Path(profile).name == DDS_PROFILE_NAME:
            changes[_PROFILE_VAR] = None
        if env.get(_RANGE_VAR, "") in ("", "LOCALHOST") or _PROFILE_VAR in changes:
            changes[_RANGE_VAR] = "SUBNET"
        return changes
    if profile and Path(profile).name != DDS_PROFILE_NAME:
        return {}  # the user's own profile
    if not (profile and Path(profile).is_file()):
        profile = str(loopback_profile_path())
    return {_PROFILE_VAR: profile, _RANGE_VAR: "SYSTEM_DEFAULT", "ROS_LOCALHOST_ONLY": None}


def apply_dds_environment(env=None):
    """Apply :func:`dds_environment` to ``env`` (default ``os.environ``) in place; return ``env``.

    Call it before ``rclpy.init``: rcl reads the discovery range there and
    Fast DDS reads the profile when the first node creates the participant.
    """
    env = os.environ if env is None else env
    for key, value in dds_environment(env).items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    return env


def run_node(factory, args=None, name="satqnet_node"):
    """``main()`` body of a node executable.

    Applies the DDS environment (:func:`apply_dds_environment`: the shipped
    loopback profile unless ``SATQNET_DDS=multihost`` or a profile of the
    user's), initialises rclpy on the process arguments, builds the node,
    spins it until shutdown, a SIGINT/SIGTERM (exit status 128 + signal,
    :mod:`satqnet_ros.shutdown`) or until the node's ``done`` future
    completes, and maps a bad config or parameter (type, range, unknown,
    missing params file: :mod:`satqnet_ros.params`) to one error line and
    exit status 2.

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
    from rclpy.signals import SignalHandlerOptions

    from .params import PARAMETER_EXCEPTIONS, check_params_files, logger_name, parameter_error_text
    from .shutdown import StopSignals, exit_status

    argv = list(args if args is not None else sys.argv)
    log_name = logger_name(name, argv)  # the name the node's own logger will have
    try:
        apply_dds_environment()
    except SatqnetError as exc:
        rclpy.logging.get_logger(log_name).error(str(exc))
        return 2
    try:
        check_params_files(argv)  # rcl's own error would be a multi-line RCLError
    except SatqnetError as exc:
        rclpy.logging.get_logger(log_name).error(f"invalid parameters: {exc}")
        return 2
    with StopSignals() as stop:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
        node = None
        rc = 0
        try:
            node = factory()
            executor = make_executor(node.get_parameter("executor").value, node.context)
            executor.add_node(node)
            done = getattr(node, "done", None)
            # spin_once in a loop: Jazzy's EventsExecutor.spin() busy-waits without dispatching
            while (rclpy.ok(context=node.context) and stop.signum is None
                   and not (done is not None and done.done())):
                executor.spin_once(timeout_sec=0.1)
            if stop.signum is not None:
                rc = exit_status(stop.signum)
            elif done is not None and done.done():
                rc = int(done.result() or 0)
        except SatqnetError as exc:
            rclpy.logging.get_logger(log_name).error(f"invalid parameters: {exc}")
            rc = 2
        except PARAMETER_EXCEPTIONS as exc:
            rclpy.logging.get_logger(log_name).error(f"invalid parameters: {parameter_error_text(exc)}")
            rc = 2
        except (KeyboardInterrupt, ExternalShutdownException):
            rc = exit_status(stop.signum or 2)
        finally:
            if node is not None:
                close = getattr(node, "close", None)
                if close is not None:
                    close()
                node.destroy_node()
            rclpy.try_shutdown()
    return rc
