"""Sweep files: parse, check and expand them into validated configurations.

:func:`load_sweep` reads a sweep file into a :class:`SweepSpec` (blocks of
axes, ``set:`` overrides, filters); :func:`expand_sweep` turns it into
:class:`SweepPoint` s, each resolved and validated by
:func:`~satqnet_core.config.resolve_config` and deduplicated by config hash.
The file format is in the package docstring (:mod:`satqnet_core.sweep`).
"""

import copy
import difflib
import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

from .. import config as config_mod
from ..config import read_yaml_mapping
from ..errors import ConfigError
from .filters import filter_names, parse_filter

__all__ = ["SweepBlock", "SweepSpec", "SweepPoint", "load_sweep", "expand_sweep", "default_out_dir",
           "MAX_AXIS_VALUES", "MAX_SWEEP_COMBINATIONS"]

# Caps checked before anything is expanded: the shipped paper sweep has axes
# of at most 10 values and 45,600 combinations (33,060 configurations).
MAX_AXIS_VALUES = 10_000
MAX_SWEEP_COMBINATIONS = 200_000

MODES = ("product", "zip")
SWEEP_KEYS = ("name", "description", "base", "set", "mode", "axes", "filters", "blocks")
BLOCK_KEYS = ("name", "mode", "set", "axes", "filters")


@dataclass
class SweepBlock:
    """One family of points: axes combined by ``mode``, plus block overrides and filters."""

    name: str
    mode: str
    axes: dict
    set: dict = field(default_factory=dict)
    filters: list = field(default_factory=list)

    def size(self):
        """Number of combinations, computed without expanding them."""
        lengths = [len(v) for v in self.axes.values()]
        if not lengths:
            return 1
        return min(lengths) if self.mode == "zip" else math.prod(lengths)

    def combinations(self):
        """Config-key -> value dicts of the block, in axis order (last axis fastest).

        A linked axis (``"a.b, c.d": [[1, 2], [3, 4]]``) contributes its
        keys together, one tuple of values per step.
        """
        names = list(self.axes)
        if not names:
            return [{}]
        columns = [self.axes[n] for n in names]
        rows = zip(*columns) if self.mode == "zip" else itertools.product(*columns)
        out = []
        for vals in rows:
            point = {}
            for name, val in zip(names, vals):
                keys = _axis_keys(name)
                if len(keys) == 1:
                    point[keys[0]] = val
                else:
                    point.update(zip(keys, val))
            out.append(point)
        return out


@dataclass
class SweepSpec:
    """A parsed, structurally checked sweep file (see the module docstring)."""

    name: str
    path: Path
    base_path: Path
    set: dict
    blocks: list
    filters: list
    description: str = ""


@dataclass
class SweepPoint:
    """One configuration of a sweep: its resolved config and where it came from."""

    config_hash: str
    cfg: dict
    blocks: list
    values: dict

    @property
    def n_satellites(self):
        return config_mod.n_satellites(self.cfg)

    @property
    def cost(self):
        """Relative cost estimate: satellite-epochs (the engine's work is ~ linear in both)."""
        return self.n_satellites * config_mod.n_epochs(self.cfg)


def _is_config_key(key):
    parts = str(key).split(".")
    return len(parts) == 2 and parts[0] in config_mod.DEFAULTS and parts[1] in config_mod.DEFAULTS[parts[0]]


def _key_hint(key):
    known = sorted(f"{s}.{k}" for s, keys in config_mod.DEFAULTS.items() for k in keys)
    close = difflib.get_close_matches(str(key), known, n=3)
    return f"; did you mean {', '.join(close)}?" if close else ""


def _check_dotted_key(name, where):
    if not _is_config_key(name):
        raise ConfigError(f"sweep axis ({where})", name,
                          f"a config key section.key such as constellation.altitude_km{_key_hint(name)}")
    return str(name)


def _number(v):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(float(v))
    except OverflowError:  # an int beyond float range
        return False


def _expand_range(name, spec):
    """Inclusive ``{start, stop, step}`` range; integers stay integers."""
    allowed = "{start, stop, step} with numbers, step > 0 and stop >= start"
    if set(spec) != {"start", "stop", "step"}:
        raise ConfigError(f"sweep axis {name}", spec, allowed)
    start, stop, step = spec["start"], spec["stop"], spec["step"]
    if not (_number(start) and _number(stop) and _number(step)) or step <= 0 or stop < start:
        raise ConfigError(f"sweep axis {name}", spec, allowed)
    count = (stop - start) / step
    if not math.isfinite(count) or count + 1 > MAX_AXIS_VALUES:
        raise ConfigError(f"sweep axis {name}", spec,
                          f"a range of at most {MAX_AXIS_VALUES} values (this step gives {count + 1:.3g})")
    n = int(math.floor(count + 1e-9)) + 1
    if all(isinstance(v, int) for v in (start, stop, step)):
        return [start + i * step for i in range(n)]
    # Rounded so that 0.1-steps give 0.3, not 0.30000000000000004 (hash-stable).
    return [round(start + i * step, 12) for i in range(n)]


def _parse_axes(axes, where):
    if axes is None:
        return {}
    if not isinstance(axes, dict):
        raise ConfigError(f"{where}.axes", axes, "a mapping of config key -> list of values or {start, stop, step}")
    out, seen = {}, set()
    for name, spec in axes.items():
        keys = [_check_dotted_key(k, where) for k in _axis_keys(name)]
        name = ", ".join(keys)
        if isinstance(spec, dict) and len(keys) == 1:
            values = _expand_range(name, spec)
        elif isinstance(spec, list):
            values = list(spec)
        else:
            allowed = ("a non-empty list of values or {start, stop, step}" if len(keys) == 1
                       else f"a non-empty list of [{', '.join(keys)}] value lists")
            raise ConfigError(f"sweep axis {name}", spec, allowed)
        if not values:
            raise ConfigError(f"sweep axis {name}", spec, "a non-empty list of values or {start, stop, step}")
        if len(values) > MAX_AXIS_VALUES:
            raise ConfigError(f"sweep axis {name}", f"<list of {len(values)} values>",
                              f"at most {MAX_AXIS_VALUES} values per axis")
        if len(keys) > 1:
            for v in values:
                if not isinstance(v, list) or len(v) != len(keys):
                    raise ConfigError(f"sweep axis {name}", v, f"a list of {len(keys)} values [{', '.join(keys)}]")
            values = [tuple(v) for v in values]
        if seen.intersection(keys):
            raise ConfigError(f"{where}.axes", name, "each config key on one axis only")
        seen.update(keys)
        out[name] = values
    return out


def _axis_keys(name):
    """Config keys of an axis name (``"a.b"`` or a linked ``"a.b, c.d"``)."""
    return [k.strip() for k in str(name).split(",")]


def _parse_set(value, where):
    """A ``set:`` block: mapping dotted key -> value, or a list of ``key=value`` strings."""
    if value is None:
        return {}
    if isinstance(value, list):
        out = {}
        for item in value:
            if not isinstance(item, str) or "=" not in item:
                raise ConfigError(f"{where}.set", item, "key.path=value strings or a mapping")
            key, text = item.split("=", 1)
            out[_check_set_key(key.strip(), where)] = config_mod.parse_value(text, f"{where}.set {key.strip()}")
        return out
    if not isinstance(value, dict):
        raise ConfigError(f"{where}.set", value, "a mapping of dotted config key -> value")
    return {_check_set_key(k, where): v for k, v in value.items()}


def _check_set_key(key, where):
    if not _is_config_key(key):
        raise ConfigError(f"{where}.set", key, f"a config key section.key{_key_hint(key)}")
    return str(key)


def _parse_filters(value, where):
    if value is None:
        return []
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list):
        raise ConfigError(f"{where}.filters", value, "a list of expressions")
    return [parse_filter(text) for text in value]


def _parse_block(raw, where, default_name):
    if not isinstance(raw, dict):
        raise ConfigError(where, raw, "a mapping with axes (and optional name, mode, set, filters)")
    for key in raw:
        if key not in BLOCK_KEYS:
            raise ConfigError(f"{where}.{key}", raw[key], f"a block key ({', '.join(BLOCK_KEYS)})")
    mode = raw.get("mode", "product")
    if mode not in MODES:
        raise ConfigError(f"{where}.mode", mode, " | ".join(MODES))
    name = str(raw.get("name", default_name))
    axes = _parse_axes(raw.get("axes"), where)
    if mode == "zip" and axes:
        lengths = {n: len(v) for n, v in axes.items()}
        if len(set(lengths.values())) > 1:
            raise ConfigError(f"{where}.axes", lengths, "axes of equal length in zip mode")
    return SweepBlock(name=name, mode=mode, axes=axes, set=_parse_set(raw.get("set"), where),
                      filters=_parse_filters(raw.get("filters"), where))


def _resolve_base(base, sweep_dir):
    if base is None:
        return config_mod.default_config_path()
    p = Path(str(base))
    cands = [p] if p.is_absolute() else [sweep_dir / p, config_mod.config_dir() / p, Path.cwd() / p]
    for c in cands:
        if c.is_file():
            return c.resolve()
    raise ConfigError("base", str(base), "an existing run config YAML (relative to the sweep file or config/)")


def load_sweep(path, base=None):
    """Read and structurally check a sweep file.

    Parameters
    ----------
    path : str or Path
        Sweep YAML, or the name of a preset in ``config/sweeps/``
        (``paper``, ``paper-lite``).
    base : str or Path, optional
        Base run config replacing the file's ``base`` (``--config``).

    Returns
    -------
    SweepSpec

    Raises
    ------
    ConfigError
        On an unknown key, an unknown axis name, an empty axis, a bad range,
        unequal zip axes or a bad filter, naming the offending entry.
    """
    path = Path(path)
    preset = config_mod.config_dir() / "sweeps" / f"{path.name}.yaml"
    if not path.is_file() and path.suffix == "" and preset.is_file():
        path = preset  # a shipped preset by name: `satqnet sweep paper-lite`
    if not path.is_file():
        raise ConfigError("sweep file", str(path), "an existing YAML file or a preset name in config/sweeps/")
    raw = read_yaml_mapping(path, "sweep file")
    for key in raw:
        if key not in SWEEP_KEYS:
            raise ConfigError(f"sweep.{key}", raw[key], f"a sweep key ({', '.join(SWEEP_KEYS)})")
    name = str(raw.get("name") or path.stem)
    base_path = Path(base).resolve() if base is not None else _resolve_base(raw.get("base"), path.parent)
    if not base_path.is_file():
        raise ConfigError("--config", str(base), "an existing YAML file")
    blocks = []
    if raw.get("axes") is not None or raw.get("mode") is not None or raw.get("blocks") is None:
        # Top-level axes form one block ("main"); with no axes at all, one point.
        blocks.append(_parse_block({"name": "main", "mode": raw.get("mode", "product"),
                                    "axes": raw.get("axes")}, "sweep", "main"))
    if raw.get("blocks") is not None:
        if not isinstance(raw["blocks"], list) or not raw["blocks"]:
            raise ConfigError("sweep.blocks", raw["blocks"], "a non-empty list of blocks")
        for i, b in enumerate(raw["blocks"]):
            blocks.append(_parse_block(b, f"blocks[{i}]", f"block{i}"))
    names = [b.name for b in blocks]
    if len(set(names)) != len(names):
        raise ConfigError("sweep.blocks", names, "distinct block names")
    sizes = {b.name: b.size() for b in blocks}
    if sum(sizes.values()) > MAX_SWEEP_COMBINATIONS:
        raise ConfigError("sweep axes", {n: f"{v:.3g}" for n, v in sizes.items()},
                          f"at most {MAX_SWEEP_COMBINATIONS} combinations in all, before filters "
                          f"(these axes give {sum(sizes.values()):.3g})")
    return SweepSpec(name=name, path=path.resolve(), base_path=base_path,
                     set=_parse_set(raw.get("set"), "sweep"), blocks=blocks,
                     filters=_parse_filters(raw.get("filters"), "sweep"),
                     description=str(raw.get("description") or ""))


def _set_dotted(user, key, value):
    sect, name = key.split(".")
    if not isinstance(user.get(sect), dict):
        user[sect] = {}
    user[sect][name] = copy.deepcopy(value)


def _merged_raw(user):
    """The user dict laid over the defaults, unvalidated (a shallow view for filters)."""
    out = {}
    for sect, defaults in config_mod.DEFAULTS.items():
        val = user.get(sect)
        out[sect] = {**defaults, **val} if isinstance(val, dict) else dict(defaults)
    return out


def _passes(filters, names):
    """Filter verdict, or None when a filter cannot be evaluated on these names."""
    try:
        return all(f.evaluate(names) for f in filters)
    except ConfigError:
        return None


def _point_error(exc, values, block):
    """Re-key a validation error to the sweep axis that caused it."""
    for axis, value in values.items():
        if exc.key == axis or str(exc.key).startswith(axis + "["):
            return ConfigError(f"sweep axis {axis} (block {block})", value, exc.allowed)
    where = ", ".join(f"{k}={v!r}" for k, v in values.items()) or "no axis values"
    return ConfigError(f"{exc.key} (block {block}: {where})", exc.value, exc.allowed)


def expand_sweep(spec, overrides=()):
    """All configurations of a sweep, resolved, validated, filtered and deduplicated.

    Parameters
    ----------
    spec : SweepSpec
    overrides : sequence of str
        ``key.path=value`` strings applied last on every point (``--set``).

    Returns
    -------
    list of SweepPoint
        In block order, then axis order; a config reached twice (same hash)
        is listed once, with every block that produced it.

    Raises
    ------
    ConfigError
        Before anything runs, for the first point that fails validation,
        naming the sweep axis and value when an axis value is at fault.
        Points removed by a filter are not validated when the filters can
        be evaluated on their raw values.
    """
    base = spec.base_path
    user0 = read_yaml_mapping(base, "base", "a YAML mapping of sections")
    base_dirs = (base.parent, base.parent.parent, spec.path.parent)
    points, by_hash = [], {}
    for block in spec.blocks:
        filters = spec.filters + block.filters
        for values in block.combinations():
            user = {k: dict(v) if isinstance(v, dict) else v for k, v in user0.items()}
            for key, value in itertools.chain(spec.set.items(), block.set.items(), values.items()):
                _set_dotted(user, key, value)
            if overrides:
                user = config_mod.apply_overrides(user, overrides)
            # Raw values decide first: a filtered-out point costs no validation.
            if filters and _passes(filters, filter_names(_merged_raw(user))) is False:
                continue
            try:
                cfg = config_mod.resolve_config(user, base_dirs=base_dirs)
            except ConfigError as exc:
                raise _point_error(exc, values, block.name) from None
            if filters and not all(f.evaluate(filter_names(cfg)) for f in filters):
                continue
            h = config_mod.config_hash(cfg)
            if h in by_hash:
                if block.name not in by_hash[h].blocks:
                    by_hash[h].blocks.append(block.name)
                continue
            point = SweepPoint(config_hash=h, cfg=cfg, blocks=[block.name], values=dict(values))
            by_hash[h] = point
            points.append(point)
    return points


def default_out_dir(spec, root="runs/sweeps"):
    """``runs/sweeps/<sweep name>``."""
    return Path(root) / spec.name
