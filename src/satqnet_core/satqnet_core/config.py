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
import math
import os
import re
from datetime import datetime
from pathlib import Path

import yaml

from .errors import ConfigError
from .link import LINK_DEFAULTS

__all__ = [
    "DEFAULTS",
    "DEFAULT_CONFIG_NAME",
    "config_dir",
    "default_config_path",
    "find_data_file",
    "load_config",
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

# MODEL.md section 11; `shells` (explicit list) replaces the ADS shorthand.
DEFAULTS = {
    "time": {"start_utc": "2026-01-01T00:00:00Z", "step_s": 1.0, "horizon_s": 14400.0},
    "constellation": {
        "altitude_km": 550.0,
        "planes": 120,
        "sats_per_plane": 21,
        "polar_fraction": 0.1,
        "primary_inclination_deg": 53.0,
        "polar_inclination_deg": 98.0,
        "raan_span_deg": 360.0,
        "phasing": 0,
        "shells": None,
        "j2_secular": False,
    },
    "ground": {
        "alpha": 0.8,
        "d_eq_km": 400.0,
        "row_spacing_deg": 3.6,
        "min_spacing_km": 50.0,
        "land": "snap",
        "snap_radius_km": 100.0,
        "regions": None,
    },
    "traffic": {"cities": "config/traffic_matrix.csv"},
    "link": dict(LINK_DEFAULTS),
    "service": {"policy": "mpc", "terminals": 7, "neighborhood": "satellite_nearest"},
    "analysis": {
        "thresholds": [0.5, 0.6, 0.7, 0.8, 0.9, 1.0],
        "windows_s": [1, 10, 60, 3600, 14400],
        "criteria": ["city", "lcc"],
        "tau_method": "ips",
        "phase_bins": 12,
    },
}

SHELL_DEFAULTS = {
    "altitude_km": None,
    "inclination_deg": None,
    "planes": None,
    "sats_per_plane": None,
    "raan_span_deg": 360.0,
    "raan0_deg": 0.0,
    "phasing": 0,
}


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
# Overrides


def _parse_value(text):
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def apply_overrides(cfg, overrides):
    """Apply ``a.b=value`` overrides (value parsed as YAML) to a nested dict.

    Unknown sections or keys are caught later by validation; the key path
    must have the form ``section.key``.
    """
    cfg = copy.deepcopy(cfg)
    for item in overrides or ():
        if "=" not in item:
            raise ConfigError("--set", item, "key.path=value")
        key, text = item.split("=", 1)
        key = key.strip()
        parts = key.split(".")
        if len(parts) < 2 or any(not p for p in parts):
            raise ConfigError("--set", item, "a dotted key such as time.horizon_s=600")
        node = cfg
        for p in parts[:-1]:
            if node.get(p) is None:
                node[p] = {}
            if not isinstance(node[p], dict):
                raise ConfigError(key, item, "a key path inside a mapping")
            node = node[p]
        node[parts[-1]] = _parse_value(text)
    return cfg


# --------------------------------------------------------------------------
# Validation helpers


_EXP_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


def _num(cfg, sect, key, lo=None, hi=None, lo_open=False, hi_open=False, integer=False):
    v = cfg[sect][key]
    name = f"{sect}.{key}"
    rng = _range_text(lo, hi, lo_open, hi_open, integer)
    if isinstance(v, str) and _EXP_NUMBER.fullmatch(v.strip()):
        v = float(v)  # PyYAML (YAML 1.1) reads 1.0e8 without a sign as a string
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(name, v, rng)
    if integer:
        if isinstance(v, float) and not v.is_integer():
            raise ConfigError(name, v, rng)
        v = int(v)
    else:
        v = float(v)
        if not math.isfinite(v):
            raise ConfigError(name, v, rng)
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise ConfigError(name, v, rng)
    if hi is not None and (v > hi or (hi_open and v == hi)):
        raise ConfigError(name, v, rng)
    cfg[sect][key] = v
    return v


def _range_text(lo, hi, lo_open, hi_open, integer):
    kind = "an integer" if integer else "a number"
    if lo is not None and hi is not None:
        return f"{kind} in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    if lo is not None:
        return f"{kind} {'>' if lo_open else '>='} {lo:g}"
    if hi is not None:
        return f"{kind} {'<' if hi_open else '<='} {hi:g}"
    return kind


def _choice(cfg, sect, key, choices):
    v = cfg[sect][key]
    if v not in choices:
        raise ConfigError(f"{sect}.{key}", v, " | ".join(choices))
    return v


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
    tmp = {prefix: s}
    for key in ("altitude_km", "inclination_deg", "planes", "sats_per_plane"):
        if s[key] is None:
            raise ConfigError(f"{prefix}.{key}", None, "a value (required)")
    _num(tmp, prefix, "altitude_km", 0, None, lo_open=True)
    _num(tmp, prefix, "inclination_deg", 0, 180)
    _num(tmp, prefix, "planes", 1, None, integer=True)
    _num(tmp, prefix, "sats_per_plane", 1, None, integer=True)
    _num(tmp, prefix, "raan_span_deg", 0, 360, lo_open=True)
    _num(tmp, prefix, "raan0_deg", -360, 360)
    _num(tmp, prefix, "phasing", 0, max(0, s["planes"] - 1), integer=True)
    return tmp[prefix]


def resolve_config(user_cfg, base_dirs=()):
    """Merge a user config onto :data:`DEFAULTS` and validate every key.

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

    # time
    try:
        t0 = str(cfg["time"]["start_utc"]).replace("Z", "+00:00")
        dt0 = datetime.fromisoformat(t0)
        if dt0.tzinfo is None:
            raise ValueError
    except (ValueError, TypeError):
        raise ConfigError("time.start_utc", cfg["time"]["start_utc"],
                          'an ISO 8601 UTC instant such as "2026-01-01T00:00:00Z"') from None
    cfg["time"]["start_utc"] = str(cfg["time"]["start_utc"])
    step = _num(cfg, "time", "step_s", 0, None, lo_open=True)
    horizon = _num(cfg, "time", "horizon_s", 0, None, lo_open=True)
    k = horizon / step
    if abs(k - round(k)) > 1e-9 or round(k) < 1:
        raise ConfigError("time.horizon_s", horizon, f"a positive multiple of time.step_s = {step:g}")

    # constellation
    c = cfg["constellation"]
    if not isinstance(c["j2_secular"], bool):
        raise ConfigError("constellation.j2_secular", c["j2_secular"], "true | false")
    if c["shells"] is not None:
        if not isinstance(c["shells"], list) or not c["shells"]:
            raise ConfigError("constellation.shells", c["shells"], "a non-empty list of shells")
        c["shells"] = [_validate_shell(i, s) for i, s in enumerate(c["shells"])]
        for key in ("altitude_km", "planes", "sats_per_plane", "polar_fraction",
                    "primary_inclination_deg", "polar_inclination_deg", "raan_span_deg", "phasing"):
            if key in user_cfg.get("constellation", {}):
                raise ConfigError(f"constellation.{key}", c[key],
                                  "unset when constellation.shells is given (the list replaces the shorthand)")
            c.pop(key)
    else:
        _num(cfg, "constellation", "altitude_km", 0, None, lo_open=True)
        _num(cfg, "constellation", "planes", 1, None, integer=True)
        _num(cfg, "constellation", "sats_per_plane", 1, None, integer=True)
        _num(cfg, "constellation", "polar_fraction", 0, 1)
        _num(cfg, "constellation", "primary_inclination_deg", 0, 180)
        _num(cfg, "constellation", "polar_inclination_deg", 0, 180)
        _num(cfg, "constellation", "raan_span_deg", 0, 360, lo_open=True)
        _num(cfg, "constellation", "phasing", 0, max(0, c["planes"] - 1), integer=True)

    # ground
    _num(cfg, "ground", "alpha", -1, 2)
    _num(cfg, "ground", "d_eq_km", 0, None, lo_open=True)
    _num(cfg, "ground", "row_spacing_deg", 0, 90, lo_open=True)
    _num(cfg, "ground", "min_spacing_km", 0, None)
    _choice(cfg, "ground", "land", ("snap", "none"))
    _num(cfg, "ground", "snap_radius_km", 0, None)
    regions = cfg["ground"]["regions"]
    if regions is not None:
        if not isinstance(regions, list) or not regions:
            raise ConfigError("ground.regions", regions, "null or a list of [lat_min, lat_max, lon_min, lon_max]")
        out = []
        for i, box in enumerate(regions):
            name = f"ground.regions[{i}]"
            ok = isinstance(box, (list, tuple)) and len(box) == 4 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in box)
            if not ok:
                raise ConfigError(name, box, "[lat_min, lat_max, lon_min, lon_max] in degrees")
            la0, la1, lo0, lo1 = (float(x) for x in box)
            if not (-90 <= la0 < la1 <= 90) or not (-180 <= lo0 < lo1 <= 180):
                raise ConfigError(name, box, "-90 <= lat_min < lat_max <= 90 and -180 <= lon_min < lon_max <= 180")
            out.append([la0, la1, lo0, lo1])
        cfg["ground"]["regions"] = out

    # traffic
    cities = cfg["traffic"]["cities"]
    if not isinstance(cities, str) or not cities:
        raise ConfigError("traffic.cities", cities, "a path to a CSV file with columns name,country,lat,lon,group")
    path = find_data_file(cities, base_dirs)
    if not path.is_file():
        raise ConfigError("traffic.cities", cities, "an existing CSV file (name,country,lat,lon,group)")
    cfg["traffic"]["cities_path"] = str(path)

    # link
    _num(cfg, "link", "aperture_radius_m", 0, None, lo_open=True)
    _num(cfg, "link", "beam_waist_m", 0, None, lo_open=True)
    _num(cfg, "link", "wavelength_nm", 0, None, lo_open=True)
    _num(cfg, "link", "zenith_transmission", 0, 1, lo_open=True)
    _num(cfg, "link", "source_rate_hz", 0, None, lo_open=True)
    _num(cfg, "link", "min_rate_hz", 0, None)
    _num(cfg, "link", "max_zenith_deg", 0, 90, lo_open=True, hi_open=True)

    # service
    _choice(cfg, "service", "policy", ("bpc", "mpc"))
    _num(cfg, "service", "terminals", 2, None, integer=True)
    _choice(cfg, "service", "neighborhood", ("satellite_nearest", "hub_nearest"))

    # analysis
    a = cfg["analysis"]
    th = a["thresholds"]
    if not isinstance(th, list) or not th:
        raise ConfigError("analysis.thresholds", th, "a non-empty list of numbers in (0, 1]")
    for i, v in enumerate(th):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 < v <= 1):
            raise ConfigError(f"analysis.thresholds[{i}]", v, "a number in (0, 1]")
    a["thresholds"] = sorted({float(v) for v in th})
    ws = a["windows_s"]
    if not isinstance(ws, list) or not ws:
        raise ConfigError("analysis.windows_s", ws, "a non-empty list of multiples of time.step_s")
    clean = []
    for i, v in enumerate(ws):
        name = f"analysis.windows_s[{i}]"
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v <= 0:
            raise ConfigError(name, v, f"a positive multiple of time.step_s = {step:g}")
        n = v / step
        if abs(n - round(n)) > 1e-9:
            raise ConfigError(name, v, f"a multiple of time.step_s = {step:g}")
        if v > horizon + 1e-9:
            raise ConfigError(name, v, f"<= time.horizon_s = {horizon:g}")
        clean.append(float(v))
    a["windows_s"] = sorted(set(clean))
    crit = a["criteria"]
    if not isinstance(crit, list) or not crit or any(c_ not in ("city", "lcc") for c_ in crit):
        raise ConfigError("analysis.criteria", crit, "a non-empty list drawn from city, lcc")
    a["criteria"] = [c_ for c_ in ("city", "lcc") if c_ in crit]
    _choice(cfg, "analysis", "tau_method", ("ips", "geyer"))
    _num(cfg, "analysis", "phase_bins", 1, None, integer=True)
    return cfg


def read_yaml_mapping(path, key, mapping_text="a YAML mapping"):
    """Parse a YAML file that must hold a mapping (an empty file is ``{}``).

    Raises
    ------
    ConfigError
        Naming ``key`` and the path, for invalid YAML or a non-mapping.
    """
    try:
        data = yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(key, str(path), f"valid YAML ({exc.__class__.__name__})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(key, str(path), mapping_text)
    return data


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
    if not path.is_file():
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
