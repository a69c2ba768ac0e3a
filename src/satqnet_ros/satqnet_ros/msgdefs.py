"""ROS 2 message types by name and their ``ros2msg`` definitions (for MCAP and Foxglove).

An MCAP ``ros2msg`` schema is the ``.msg`` text of the type followed by the
text of every type it uses, each after a separator line of 80 ``=`` and a
``MSG: pkg/Name`` line (rosbag2's ``local_message_definition_source``
layout, which Foxglove, ``ros2 bag`` and ``mcap_ros2`` read). The ``.msg``
files come from the packages' ``share/<pkg>/msg`` directories found through
the ament index.
"""

import importlib
import re
from functools import lru_cache
from pathlib import Path

__all__ = ["MessageTypeError", "message_class", "message_definition", "type_name_of"]

_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
               "uint32", "int64", "uint64", "string", "wstring"}
_SEPARATOR = "=" * 80


class MessageTypeError(ValueError):
    """A message type that is not installed or not of the form ``pkg/msg/Name``."""


def _split(type_name):
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or parts[1] != "msg" or not all(parts):
        raise MessageTypeError(f"message type {type_name!r}: expected pkg/msg/Name")
    return parts[0], parts[2]


def message_class(type_name):
    """The rclpy message class of ``pkg/msg/Name`` (or ``pkg/Name``)."""
    pkg, name = _split(type_name)
    try:
        return getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (ImportError, AttributeError):
        raise MessageTypeError(f"message type {type_name!r} is not installed") from None


def type_name_of(msg_class):
    """``pkg/msg/Name`` of an rclpy message class."""
    pkg = msg_class.__module__.split(".")[0]
    return f"{pkg}/msg/{msg_class.__name__}"


def _msg_text(pkg, name):
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        path = Path(get_package_share_directory(pkg)) / "msg" / f"{name}.msg"
    except PackageNotFoundError:
        raise MessageTypeError(f"message package {pkg!r} not found in the ament index") from None
    if not path.is_file():
        raise MessageTypeError(f"no definition {path}")
    return path.read_text()


def _dependencies(pkg, text):
    """Complex field types of a ``.msg`` text, as (pkg, name), in order of appearance."""
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line or "=" in line:
            continue  # a constant ("type NAME=value"): always primitive
        fields = line.split()
        base = re.sub(r"\[.*\]$", "", fields[0])
        base = re.sub(r"<=\d+$", "", base)
        if base in _PRIMITIVES:
            continue
        if base == "Header":
            out.append(("std_msgs", "Header"))
        elif "/" in base:
            p, n = base.split("/")[0], base.split("/")[-1]
            out.append((p, n))
        else:
            out.append((pkg, base))
    return out


@lru_cache(maxsize=None)
def message_definition(type_name):
    """The ``ros2msg`` schema text of a type with all the types it uses (depth first, each once)."""
    pkg, name = _split(type_name)
    root = _msg_text(pkg, name)
    parts = [root.rstrip("\n")]
    seen = set()

    def visit(p, text):
        for dep in _dependencies(p, text):
            if dep in seen:
                continue
            seen.add(dep)
            dep_text = _msg_text(*dep)
            parts.append(f"{_SEPARATOR}\nMSG: {dep[0]}/{dep[1]}\n{dep_text.rstrip(chr(10))}")
            visit(dep[0], dep_text)

    visit(pkg, root)
    return "\n".join(parts) + "\n"
