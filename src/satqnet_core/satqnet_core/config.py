"""Configuration schema, validation, defaults, overrides and config hash.

One YAML schema serves ``satqnet run``, ``satqnet sweep`` and the ROS nodes
(MODEL.md section 11: those key names are the contract). :func:`load_config`
returns a plain, fully resolved ``dict`` (every default filled in); any bad
value raises :class:`~satqnet_core.errors.ConfigError` naming the dotted key,
the value and what is allowed, before any work starts.
"""

import copy
import hashlib
import json
import os
import re
from datetime import datetime
from pathlib import Path

import yaml

from . import schema
from .errors import ConfigError

__all__ = [
    "DEFAULTS",
    "DEFAULT_CONFIG_NAME",
    "config_dir",
    "default_config_path",
    "find_data_file",
    "load_config",
    "parse_yaml",
    "parse_value",
    "read_text",
    "read_yaml_mapping",
    "resolve_config",
    "apply_overrides",
    "config_hash",
    "dump_config",
    "n_epochs",
    "window_epochs",
    "n_satellites",
]

DEFAULT_CONFIG_NAME = "baseline.yaml"

# MODEL.md section 11, from the schema (satqnet_core/schema.py); `shells`
# (explicit list) replaces the ADS shorthand.
DEFAULTS = schema.defaults()

SHELL_DEFAULTS = {f.name: f.default for f in schema.SHELL_FIELDS}


# --------------------------------------------------------------------------
# Locating shipped data (config/, traffic matrix)


def config_dir():
    """Directory holding the shipped ``config/`` files.

    Search order: ``$SATQNET_CONFIG_DIR``; the source checkout (``config/`` at
    the repository root, found through this file's real path, which also
    works from a colcon ``--symlink-install``); the install space
    (``share/satqnet_core/config`` under the ament prefix or ``sys.prefix``).
    """
    env = os.environ.get("SATQNET_CONFIG_DIR")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:
        cand = parent / "config" / DEFAULT_CONFIG_NAME
        if cand.is_file():
            return cand.parent
    try:  # installed (non-symlink) layout
        from ament_index_python.packages import get_package_share_directory

        cand = Path(get_package_share_directory("satqnet_core")) / "config"
        if (cand / DEFAULT_CONFIG_NAME).is_file():
            return cand
    except Exception:  # ament index absent or package not registered
        pass
    import sys

    cand = Path(sys.prefix) / "share" / "satqnet_core" / "config"
    return cand


def default_config_path():
    """Path of the embedded default run config (``config/baseline.yaml``)."""
    return config_dir() / DEFAULT_CONFIG_NAME


def find_data_file(name, base_dirs=()):
    """Resolve a data-file reference from a config.

    An absolute path is used as is. A relative one is tried against the
    current directory, each of ``base_dirs`` (the config file's folder and
    its parent), and finally the shipped config directory (by its file name
    and by its path below ``config/``).
    """
    p = Path(name)
    if p.is_absolute():
        return p
    cands = [Path.cwd() / p]
    for b in base_dirs:
        cands.append(Path(b) / p)
    cdir = config_dir()
    cands.append(cdir.parent / p)
    cands.append(cdir / p.name)
    for c in cands:
        if c.is_file():
            return c.resolve()
    return cands[0]


# --------------------------------------------------------------------------
# Reading YAML: exponent spellings, duplicate keys, depth, encoding


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads ``1e-9``, ``1e9`` and ``.5e3`` as floats.

    YAML 1.1 (PyYAML) wants a dot and a signed exponent (``1.0e+9``); YAML 1.2
    and JSON (what the ROS nodes pass) do not. The spelling now means the same
    number in a config file, a ``--set`` value and a ROS parameter.
    """


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9][0-9_]*)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)

# Nesting beyond this is no config (the deepest key is a region box, 3 levels);
# the limit keeps PyYAML's recursive composer far from Python's stack limit.
_MAX_YAML_DEPTH = 64


def _check_nodes(root, source):
    """Refuse duplicate mapping keys (naming the key path and both lines) and deep nesting."""
    stack = [(root, "", 1)]
    while stack:
        node, path, depth = stack.pop()
        if depth > _MAX_YAML_DEPTH:
            raise ConfigError(path or source, f"line {node.start_mark.line + 1} of {source}",
                              f"YAML nested at most {_MAX_YAML_DEPTH} levels")
        if isinstance(node, yaml.MappingNode):
            seen = {}
            for key_node, value_node in node.value:
                if isinstance(key_node, yaml.ScalarNode):
                    if key_node.tag == "tag:yaml.org,2002:merge":
                        continue
                    ident = (key_node.tag, key_node.value)
                    name = f"{path}.{key_node.value}" if path else str(key_node.value)
                    line = key_node.start_mark.line + 1
                    if ident in seen:
                        raise ConfigError(name, f"repeated on line {line} of {source}",
                                          f"each key once in a mapping (first given on line {seen[ident]})")
                    seen[ident] = line
                else:
                    name = f"{path}.?" if path else "?"
                stack.append((key_node, name, depth + 1))
                stack.append((value_node, name, depth + 1))
        elif isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                stack.append((item, f"{path}[{i}]", depth + 1))


def parse_yaml(text, source):
    """Parse YAML text with the rules above; ``source`` names it in messages.

    Raises
    ------
    ConfigError
        For a duplicate key (naming it and its lines), nesting deeper than
        64 levels; a YAML syntax error, or a scalar no value can be built
        from (month 13), is left to the caller as ``yaml.YAMLError``.
    """
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_nodes(node, source)
        try:
            return loader.construct_document(node)
        except ConfigError:
            raise
        except (ValueError, OverflowError) as exc:  # 2026-13-01 as a timestamp, an int of 5000 digits
            raise yaml.constructor.ConstructorError(problem=f"no value can be built: {exc}") from None
    except RecursionError:
        raise ConfigError(source, "deeply nested YAML", f"YAML nested at most {_MAX_YAML_DEPTH} levels") from None
    finally:
        loader.dispose()


def parse_value(text, source="--set"):
    """A ``--set`` value (or a sweep ``set:`` value) parsed as YAML; invalid YAML stays a string."""
    try:
        return parse_yaml(text, source)
    except yaml.YAMLError:
        return text


def read_text(path, key):
    """A UTF-8 text file's content (a BOM is dropped), or a ConfigError naming ``key``."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise ConfigError(key, str(path), f"a readable file ({exc.strerror or exc.__class__.__name__})") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(key, str(path), f"a UTF-8 text file (byte 0x{data[exc.start]:02x} "
                          f"at offset {exc.start} is not UTF-8)") from None


def read_yaml_mapping(path, key, mapping_text="a YAML mapping"):
    """Parse a YAML file that must hold a mapping (an empty file is ``{}``).

    Raises
    ------
    ConfigError
        Naming ``key`` and the path, for a file that is not UTF-8, invalid
        YAML (with its line), a duplicate key, or a non-mapping.
    """
    text = read_text(path, key)
    try:
        data = parse_yaml(text, Path(path).name)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = " ".join(str(getattr(exc, "problem", None) or exc.__class__.__name__).split())
        raise ConfigError(key, str(path), f"valid YAML ({where}{problem})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(key, str(path), mapping_text)
    return data


# --------------------------------------------------------------------------
# Overrides


def apply_overrides(cfg, overrides):
    """Apply ``section.key=value`` overrides (value parsed as YAML) to a nested dict.

    Unknown sections or keys are caught later by validation; the key path
    must have the form ``section.key`` (no config key nests deeper).
    """
    cfg = copy.deepcopy(cfg)
    for item in overrides or ():
        if "=" not in item:
            raise ConfigError("--set", item, "key.path=value")
        key, text = item.split("=", 1)
        key = key.strip()
        parts = key.split(".")
        if len(parts) != 2 or any(not p for p in parts):
            raise ConfigError("--set", item, "section.key=value, such as time.horizon_s=600")
        sect, name = parts
        if cfg.get(sect) is None:
            cfg[sect] = {}
        if not isinstance(cfg[sect], dict):
            raise ConfigError(sect, cfg[sect], "a mapping of keys")
        cfg[sect][name] = parse_value(text, f"--set {key}")
    return cfg


# --------------------------------------------------------------------------
# Validation


def _check_keys(cfg, defaults, prefix=""):
    if not isinstance(cfg, dict):
        raise ConfigError(prefix.rstrip(".") or "config", cfg, "a mapping")
    for k in cfg:
        if k not in defaults:
            allowed = ", ".join(sorted(defaults))
            raise ConfigError(f"{prefix}{k}", cfg[k], f"a known key ({allowed})")


def _merge(defaults, user):
    out = copy.deepcopy(defaults)
    for sect, val in (user or {}).items():
        if isinstance(val, dict) and isinstance(out.get(sect), dict):
            out[sect].update(copy.deepcopy(val))
        else:
            out[sect] = copy.deepcopy(val)
    return out


def _validate_shell(i, shell):
    prefix = f"constellation.shells[{i}]"
    _check_keys(shell, SHELL_DEFAULTS, prefix + ".")
    s = dict(SHELL_DEFAULTS)
    s.update(shell)
    for f in schema.SHELL_FIELDS:
        if s[f.name] is None:
            raise ConfigError(f"{prefix}.{f.name}", None, "a value (required)")
        bounds = {"hi": max(0, s["planes"] - 1)} if f.name == "phasing" else {}
        s[f.name] = f.check(s[f.name], f"{prefix}.{f.name}", **bounds)
    return s


def _check_instant(f, value):
    try:
        t0 = str(value).replace("Z", "+00:00")
        dt0 = datetime.fromisoformat(t0)
        if dt0.tzinfo is None:
            raise ValueError
    except (ValueError, TypeError, OverflowError):
        raise ConfigError(f.key, value, f.allowed) from None
    return str(value)


def _check_field(cfg, f, base_dirs):
    """Check one key of the merged config in place (cross-key rules included)."""
    sect = cfg[f.section]
    v = sect[f.name]
    if f.kind == "instant":
        sect[f.name] = _check_instant(f, v)
    elif f.kind == "path":
        if not isinstance(v, str) or not v or "\x00" in v:
            raise ConfigError(f.key, v, f.allowed)
        try:
            found = find_data_file(v, base_dirs).is_file()
        except OSError:  # a name too long for the file system, ...
            found = False
        if not found:
            raise ConfigError(f.key, v, "an existing CSV file (name,country,lat,lon,group)")
        sect[f.name + "_path"] = str(find_data_file(v, base_dirs))
    elif f.key == "time.horizon_s":
        step = cfg["time"]["step_s"]
        horizon = f.check(v)
        k = horizon / step
        if abs(k - round(k)) > 1e-9 or round(k) < 1:
            raise ConfigError(f.key, horizon, f"a positive multiple of time.step_s = {step:g}, <= {f.hi:g}")
        sect[f.name] = horizon
    elif f.key == "constellation.phasing":
        sect[f.name] = f.check(v, hi=max(0, sect["planes"] - 1))
    elif f.key == "analysis.windows_s":
        step, horizon = cfg["time"]["step_s"], cfg["time"]["horizon_s"]
        rule = f"a positive multiple of time.step_s = {step:g}, <= time.horizon_s = {horizon:g}"
        if isinstance(v, (str, bytes, dict)) or not hasattr(v, "__len__") or len(v) == 0:
            raise ConfigError(f.key, v, "a non-empty list, each " + rule)
        clean = []
        for i, w in enumerate(v):
            w = schema.check_number(f"{f.key}[{i}]", w, 0.0, horizon + 1e-9, lo_open=True, text=rule)
            n = w / step
            if abs(n - round(n)) > 1e-9:
                raise ConfigError(f"{f.key}[{i}]", w, rule)
            clean.append(w)
        sect[f.name] = sorted(set(clean))
    elif f.key == "analysis.thresholds":
        sect[f.name] = sorted(set(f.check(v)))
    elif f.kind == "regions":
        sect[f.name] = f.check(v) if v is not None else None
    else:
        sect[f.name] = f.check(v)


_SHORTHAND = ("altitude_km", "planes", "sats_per_plane", "polar_fraction",
              "primary_inclination_deg", "polar_inclination_deg", "raan_span_deg", "phasing")


def resolve_config(user_cfg, base_dirs=()):
    """Merge a user config onto :data:`DEFAULTS` and validate every key.

    Every key is checked against its :mod:`~satqnet_core.schema` field, in
    schema order; cross-key rules (horizon and windows multiples of the step,
    phasing below the plane count, shells replacing the shorthand) follow
    the key they constrain.

    Parameters
    ----------
    user_cfg : dict or None
        Parsed YAML (possibly partial).
    base_dirs : sequence of path
        Folders against which relative data-file paths are resolved.

    Returns
    -------
    dict
        The resolved config; ``traffic.cities`` keeps the path as written and
        ``traffic.cities_path`` holds the resolved absolute path.

    Raises
    ------
    ConfigError
        On the first invalid key, naming it, its value and what is allowed.
    """
    if user_cfg is None:
        user_cfg = {}
    _check_keys(user_cfg, DEFAULTS)
    for sect, val in user_cfg.items():
        if val is None:
            continue
        if not isinstance(val, dict):
            raise ConfigError(sect, val, "a mapping of keys")
        allowed = dict(DEFAULTS[sect])
        if sect == "traffic":
            allowed["cities_path"] = None
        _check_keys(val, allowed, sect + ".")
    cfg = _merge(DEFAULTS, {k: v for k, v in user_cfg.items() if v is not None})

    c = cfg["constellation"]
    shells = c["shells"]
    if shells is not None:
        if isinstance(shells, (str, bytes, dict)) or not isinstance(shells, list) or not shells:
            raise ConfigError("constellation.shells", shells, schema.field("constellation.shells").allowed)
        for key in _SHORTHAND:
            if key in user_cfg.get("constellation", {}):
                raise ConfigError(f"constellation.{key}", c[key],
                                  "unset when constellation.shells is given (the list replaces the shorthand)")
    for f in schema.FIELDS:
        if f.section == "constellation" and shells is not None and f.name in _SHORTHAND:
            continue
        if f.key == "constellation.shells":
            if shells is not None:
                c["shells"] = [_validate_shell(i, s) for i, s in enumerate(shells)]
            continue
        _check_field(cfg, f, base_dirs)
    if shells is not None:
        for key in _SHORTHAND:
            c.pop(key)
    return cfg


def load_config(path=None, overrides=()):
    """Read, override and validate a run config.

    Parameters
    ----------
    path : str or Path, optional
        YAML file; default :func:`default_config_path` (the baseline).
    overrides : sequence of str
        ``key.path=value`` strings applied after reading (``--set``).

    Returns
    -------
    dict
        The resolved config (see :func:`resolve_config`).
    """
    path = Path(path) if path is not None else default_config_path()
    try:
        found = path.is_file()
    except OSError:  # a name too long for the file system, ...
        found = False
    if not found:
        raise ConfigError("--config", str(path), "an existing YAML file")
    user = read_yaml_mapping(path, "--config", "a YAML mapping of sections")
    user = apply_overrides(user, overrides)
    path = path.resolve()
    return resolve_config(user, base_dirs=(path.parent, path.parent.parent))


def _canonical(cfg):
    c = copy.deepcopy(cfg)
    c["traffic"].pop("cities_path", None)
    path = cfg["traffic"].get("cities_path")
    if path and Path(path).is_file():
        # hash the traffic matrix by content, so moving the checkout keeps the hash
        c["traffic"]["cities"] = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    return json.dumps(c, sort_keys=True, separators=(",", ":"))


def config_hash(cfg, length=12):
    """Stable hex hash of a resolved config (data files hashed by content)."""
    return hashlib.sha256(_canonical(cfg).encode()).hexdigest()[:length]


def dump_config(cfg):
    """YAML text of a resolved config (``config.resolved.yaml``)."""
    c = copy.deepcopy(cfg)
    return yaml.safe_dump(c, sort_keys=False, default_flow_style=None)


def n_epochs(cfg):
    """Number of epochs K = horizon_s / step_s."""
    return int(round(cfg["time"]["horizon_s"] / cfg["time"]["step_s"]))


def window_epochs(cfg):
    """Window lengths in epochs, ascending (MODEL.md section 7)."""
    step = cfg["time"]["step_s"]
    return [int(round(w / step)) for w in cfg["analysis"]["windows_s"]]


def n_satellites(cfg):
    """Satellite budget N_sat of a resolved config."""
    c = cfg["constellation"]
    if c.get("shells"):
        return int(sum(s["planes"] * s["sats_per_plane"] for s in c["shells"]))
    return int(c["planes"] * c["sats_per_plane"])
