"""ROS parameter errors as one line, unknown parameters, params files checked before rcl reads them.

Every parameter problem of a node executable ends in one log line and exit
status 2 (:func:`satqnet_ros.common.run_node`):

- a value of the wrong ROS type (``-p block_epochs:=abc``) or outside its
  descriptor's range (rclpy's ``InvalidParameterTypeException`` /
  ``InvalidParameterValueException``): :func:`parameter_error_text`;
- a parameter no node of the twin declares (``-p bogus:=1``, a typo in a
  params file): :func:`check_unknown_parameters`;
- a ``--params-file`` that does not exist or is not a YAML mapping
  (:func:`check_params_files`, before ``rclpy.init``, whose own error is a
  multi-line RCLError).

Defaults live in the parameter declarations; ``config/twin.yaml`` holds only
the shared simulation config, so ``-p`` given after ``--params-file``
composes with it as ROS users expect.
"""

import re
from pathlib import Path

import yaml

from satqnet_core.errors import ConfigError

__all__ = ["PARAMETER_EXCEPTIONS", "TWIN_NODE_PARAMETERS", "parameter_error_text", "check_unknown_parameters",
           "check_params_files", "logger_name"]


def _parameter_exceptions():
    from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                                  ParameterAlreadyDeclaredException, ParameterImmutableException,
                                  ParameterUninitializedException)

    return (InvalidParameterTypeException, InvalidParameterValueException, ParameterAlreadyDeclaredException,
            ParameterImmutableException, ParameterUninitializedException)


try:
    PARAMETER_EXCEPTIONS = _parameter_exceptions()
except ImportError:  # no ROS here: nothing can raise them
    PARAMETER_EXCEPTIONS = ()

_TYPE_RE = re.compile(r"Trying to set parameter '([^']+)' to '(.*)' of type '(\w+)', expecting type '(\w+)'", re.S)
_RANGE_RE = re.compile(r"Parameter (\S+) out of range\. Min: (\S+), Max: (\S+), value: (\S+?)(?::|$)", re.S)
_ROS_TYPE_WORDS = {"INTEGER": "an integer", "DOUBLE": "a float (write 2.0, not 2)", "STRING": "a string",
                   "BOOL": "true or false", "STRING_ARRAY": "a list of strings", "DOUBLE_ARRAY": "a list of floats",
                   "INTEGER_ARRAY": "a list of integers", "BOOL_ARRAY": "a list of booleans",
                   "BYTE_ARRAY": "a list of bytes"}


def parameter_error_text(exc):
    """One line ``<name> = <value> is invalid: allowed ...`` of an rclpy parameter exception."""
    text = " ".join(str(exc).split())
    m = _TYPE_RE.search(text)
    if m:
        name, value, got, want = m.groups()
        return f"{name} = {value!r} ({got}) is invalid: allowed {_ROS_TYPE_WORDS.get(want, want)}"
    m = _RANGE_RE.search(text)
    if m:
        name, lo, hi, value = m.groups()
        return f"{name} = {value} is invalid: allowed {lo} .. {hi}"
    return text


# Node-specific parameters of the twin's nodes: a `/**` section (or a -p given
# to a process of several nodes) may carry another node's parameters, which
# that node then ignores as ROS does; a name no satqnet node declares is a typo.
TWIN_NODE_PARAMETERS = frozenset({
    "block_epochs",
    "mode", "real_time_factor", "lockstep_window", "resend_timeout_s", "lookahead_s", "forecast", "start_paused",
    "write_run_dir", "out_dir", "shutdown_when_done", "finish_timeout_s", "wait_for_pipeline", "connectivity_node",
    "wait_for_subscribers", "interval_s", "criterion",
})


def check_unknown_parameters(node):
    """Raise ConfigError for an override (``-p``, params file) of a parameter no twin node declares."""
    overrides = getattr(node, "_parameter_overrides", {}) or {}
    unknown = sorted(name for name in overrides
                     if not node.has_parameter(name) and name not in TWIN_NODE_PARAMETERS)
    if unknown:
        raise ConfigError(unknown[0], overrides[unknown[0]].value,
                          f"a parameter {node.get_name()} declares (`ros2 param list {node.get_fully_qualified_name()}`"
                          "; shared simulation keys go in config_file/overrides)")


def check_params_files(args):
    """Raise ConfigError for a ``--params-file`` in ``args`` that is missing or not a YAML mapping."""
    args = list(args or [])
    for i, arg in enumerate(args):
        if arg != "--params-file":
            continue
        if i + 1 >= len(args):
            raise ConfigError("--params-file", None, "a params YAML file after --params-file")
        path = Path(args[i + 1])
        try:
            doc = yaml.safe_load(path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise ConfigError("--params-file", str(path), f"a readable params YAML file ({exc.strerror})") from None
        except (yaml.YAMLError, UnicodeDecodeError) as exc:
            first = " ".join(str(exc).split())[:160]
            raise ConfigError("--params-file", str(path), f"a ROS params YAML file ({first})") from None
        if not isinstance(doc, dict) or not all(isinstance(v, dict) and "ros__parameters" in v for v in doc.values()):
            raise ConfigError("--params-file", str(path),
                              "a ROS params YAML mapping of node sections, each with ros__parameters")


def logger_name(name, args):
    """The logger name rclpy gives node ``name`` with the ``-r __ns:=`` of ``args`` (default /satqnet)."""
    from .common import NAMESPACE

    ns = NAMESPACE
    for arg in args or []:
        if isinstance(arg, str) and arg.startswith("__ns:="):
            ns = arg.split(":=", 1)[1]
    ns = ns.strip("/").replace("/", ".")
    return f"{ns}.{name}" if ns else name
