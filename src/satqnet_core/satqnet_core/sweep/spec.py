"""Design-space sweeps: expansion, execution, Parquet results (MODEL.md section 10).

A sweep file names a base run config, overrides applied to it, and one or
more *blocks* of axes; each block combines its axes as a Cartesian
``product`` or element-wise ``zip``, and the blocks are concatenated (so the
paper's families, e.g. a ground-geometry family and a BPC/MPC family, live in
one file). Axis names are config keys (``section.key``); an axis is a list
of values or an inclusive range ``{start, stop, step}``. Filters drop points
by a small arithmetic/comparison expression over config keys and the
derived ``n_satellites``, ``n_terminals`` (N_sat * T), ``n_planes`` and
``n_epochs`` (:class:`Filter`; parsed with :mod:`ast`, never ``eval``).
Every point that passes the filters is resolved and validated with
:func:`~satqnet_core.config.resolve_config` before any work starts (a bad
axis value is reported naming the axis and value); points that resolve to
the same config (same :func:`~satqnet_core.config.config_hash`) run once.

Sweep file::

    name: paper-lite                  # default: the file name without .yaml
    base: ../baseline.yaml            # default: the shipped baseline
    set: {time.horizon_s: 1800}       # dotted key -> value, on every point
    filters: ["n_satellites <= 5000"] # on every point
    blocks:                           # or top-level `mode` + `axes` for one block
      - name: ground
        mode: product                 # product (default) | zip
        set: {service.terminals: 7}
        axes:
          ground.alpha: [-1, 0, 0.8]
          constellation.altitude_km: {start: 500, stop: 1400, step: 300}
          # a linked axis: its keys step together (here: budget ladder)
          "constellation.planes, constellation.sats_per_plane": [[30, 10], [60, 20]]
        filters: ["n_terminals <= 15000"]

Override order on a point: base file, sweep ``set``, block ``set``, axis
values, then the command line ``--set`` (which therefore wins over axes).

Every configuration runs through the same engine as ``satqnet run``
(:func:`run_config`) on a local process pool or a Dask cluster. The driver
writes each finished configuration as it completes, content-addressed by
config hash, under ``OUT/results/``::

    waits/part-<hash>.parquet    one row per (criterion, threshold, window)
    series/part-<hash>.parquet   one row per configuration (written last:
                                 its presence marks the configuration done)
    errors/part-<hash>.parquet   a failed configuration (hash, config, error)

Parts are written to a temporary name and renamed, so a killed sweep (even
``kill -9``) loses only the configurations in flight; a rerun skips every
configuration whose parts exist and, by default, retries failed ones (a
failure may be transient, e.g. a worker lost to memory pressure); a success
removes the error part. Parts depend only on the config, so several sweeps
may share one output directory. Results record ``version``; delete the
directory to recompute after an engine change.

Worker processes start with ``forkserver`` (``spawn`` where unavailable),
so a script that calls :func:`run_sweep` needs the usual
``if __name__ == "__main__":`` guard.
"""

import ast
import copy
import difflib
import hashlib
import itertools
import json
import math
import multiprocessing
import operator
import os
import socket
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import yaml

from .. import config as config_mod
from ..config import read_yaml_mapping
from ..errors import ConfigError

__all__ = [
    "SweepBlock",
    "SweepSpec",
    "SweepPoint",
    "SweepOutcome",
    "Filter",
    "parse_filter",
    "filter_names",
    "load_sweep",
    "expand_sweep",
    "run_config",
    "run_sweep",
    "ResultStore",
    "read_results",
    "flatten_config",
    "config_columns",
    "waits_rows",
    "series_row",
    "default_out_dir",
    "DERIVED_NAMES",
]

MODES = ("product", "zip")
SWEEP_KEYS = ("name", "description", "base", "set", "mode", "axes", "filters", "blocks")
BLOCK_KEYS = ("name", "mode", "set", "axes", "filters")
DERIVED_NAMES = ("n_satellites", "n_terminals", "n_planes", "n_epochs")
# Values of these config keys are lists, mappings or null: stored as JSON text
# so every part file has the same column types.
_JSON_KEYS = frozenset(
    f"{sect}.{key}" for sect, keys in config_mod.DEFAULTS.items() for key, v in keys.items()
    if v is None or isinstance(v, (list, dict)))
_PART_TABLES = ("waits", "series", "errors")


# --------------------------------------------------------------------------
# Safe filter expressions


_BINOPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
           ast.Div: operator.truediv, ast.FloorDiv: operator.floordiv, ast.Mod: operator.mod,
           ast.Pow: operator.pow}
_UNARY = {ast.USub: operator.neg, ast.UAdd: operator.pos, ast.Not: operator.not_}
_CMPOPS = {ast.Eq: operator.eq, ast.NotEq: operator.ne, ast.Lt: operator.lt, ast.LtE: operator.le,
           ast.Gt: operator.gt, ast.GtE: operator.ge,
           ast.In: lambda a, b: a in b, ast.NotIn: lambda a, b: a not in b}
_MAX_EXPONENT = 64  # keeps `2 ** 10 ** 10` from hanging the expansion


def _dotted(node):
    """``a.b.c`` of a Name/Attribute chain, or None."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name):
        parts.append(node.id)
        return ".".join(reversed(parts))
    return None


def _known_names():
    names = {f"{sect}.{key}" for sect, keys in config_mod.DEFAULTS.items() for key in keys}
    return names | set(DERIVED_NAMES)


class Filter:
    """A parsed filter expression (comparisons, arithmetic, and/or/not).

    Names are config keys by dotted name (``service.terminals``) and the
    derived quantities of :data:`DERIVED_NAMES`. Only literal numbers,
    strings, booleans and tuples/lists of them, arithmetic (+ - * / // % **),
    comparisons (== != < <= > >= in, not in) and ``and``/``or``/``not`` are
    allowed: nothing is ever passed to ``eval``.
    """

    def __init__(self, text, tree, names):
        self.text = text
        self._tree = tree
        self.names = frozenset(names)

    def __repr__(self):
        return f"Filter({self.text!r})"

    def evaluate(self, names):
        """True when the point given by ``names`` (dotted name -> value) passes."""
        value = self._eval(self._tree.body, names)
        if not isinstance(value, bool):
            raise ConfigError("sweep filter", self.text, "an expression that yields true or false")
        return value

    def _eval(self, node, names):
        if isinstance(node, ast.Constant):
            return node.value
        if isinstance(node, (ast.Tuple, ast.List)):
            return tuple(self._eval(e, names) for e in node.elts)
        if isinstance(node, (ast.Name, ast.Attribute)):
            name = _dotted(node)
            if name not in names:
                raise ConfigError("sweep filter", self.text,
                                  f"names defined for every point ({name} is not set on this one)")
            return names[name]
        if isinstance(node, ast.UnaryOp):
            return _UNARY[type(node.op)](self._eval(node.operand, names))
        if isinstance(node, ast.BinOp):
            left, right = self._eval(node.left, names), self._eval(node.right, names)
            if isinstance(node.op, ast.Pow) and (not isinstance(right, (int, float)) or abs(right) > _MAX_EXPONENT):
                raise ConfigError("sweep filter", self.text, f"exponents of at most {_MAX_EXPONENT}")
            try:
                return _BINOPS[type(node.op)](left, right)
            except (TypeError, ZeroDivisionError) as exc:
                raise ConfigError("sweep filter", self.text, f"arithmetic on numbers ({exc})") from None
        if isinstance(node, ast.BoolOp):
            if isinstance(node.op, ast.And):
                return all(self._eval(v, names) for v in node.values)
            return any(self._eval(v, names) for v in node.values)
        if isinstance(node, ast.Compare):
            left = self._eval(node.left, names)
            for op, comp in zip(node.ops, node.comparators):
                right = self._eval(comp, names)
                try:
                    ok = _CMPOPS[type(op)](left, right)
                except TypeError as exc:
                    raise ConfigError("sweep filter", self.text, f"comparable operands ({exc})") from None
                if not ok:
                    return False
                left = right
            return True
        raise ConfigError("sweep filter", self.text, "comparisons and arithmetic only")  # unreachable after parse


def _check_node(node, text):
    ok_types = (ast.Expression, ast.Constant, ast.Tuple, ast.List, ast.Name, ast.Attribute, ast.Load,
                ast.UnaryOp, ast.BinOp, ast.BoolOp, ast.Compare, ast.And, ast.Or,
                *_BINOPS, *_UNARY, *_CMPOPS)
    for sub in ast.walk(node):
        if not isinstance(sub, ok_types):
            raise ConfigError("sweep filter", text,
                              f"comparisons and arithmetic over config keys only (found {type(sub).__name__})")
        if isinstance(sub, ast.Constant) and not isinstance(sub.value, (int, float, str, bool)):
            raise ConfigError("sweep filter", text, "number, string or boolean literals")
        if isinstance(sub, ast.Attribute) and _dotted(sub) is None:
            raise ConfigError("sweep filter", text, "dotted config names such as service.terminals")


def _collect_names(node, out):
    """Dotted names of the outermost Name/Attribute chains under ``node``."""
    if isinstance(node, (ast.Name, ast.Attribute)):
        out.add(_dotted(node))
        return
    for child in ast.iter_child_nodes(node):
        _collect_names(child, out)


def parse_filter(text):
    """Parse and check a filter expression (see :class:`Filter`).

    Raises
    ------
    ConfigError
        On a syntax error, a construct other than those allowed, or an
        unknown name (naming the expression).
    """
    if not isinstance(text, str) or not text.strip():
        raise ConfigError("sweep filter", text, "an expression such as \"n_satellites <= 5000\"")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ConfigError("sweep filter", text, f"a valid expression ({exc.msg})") from None
    _check_node(tree, text)
    names = set()
    _collect_names(tree.body, names)
    known = _known_names()
    for name in sorted(names):
        if name not in known:
            close = difflib.get_close_matches(name, sorted(known), n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ConfigError("sweep filter", text,
                              f"names among config keys (section.key) and {', '.join(DERIVED_NAMES)}; "
                              f"unknown: {name}{hint}")
    return Filter(text, tree, names)


def filter_names(cfg):
    """Dotted name -> value of a (resolved) config, plus the derived quantities.

    Parameters
    ----------
    cfg : dict
        A resolved config (or a raw one merged onto the defaults).

    Returns
    -------
    dict
        ``section.key`` for every scalar key, and ``n_satellites`` (N_sat),
        ``n_terminals`` (N_sat * T), ``n_planes`` (all shells) and
        ``n_epochs`` (K) where they can be computed.
    """
    names = {}
    for sect, keys in cfg.items():
        if not isinstance(keys, dict):
            continue
        for key, value in keys.items():
            if isinstance(value, (bool, int, float, str)):
                names[f"{sect}.{key}"] = value
    try:
        c = cfg["constellation"]
        if c.get("shells"):
            names["n_planes"] = int(sum(s["planes"] for s in c["shells"]))
        else:
            names["n_planes"] = int(c["planes"])
        names["n_satellites"] = config_mod.n_satellites(cfg)
        names["n_terminals"] = names["n_satellites"] * int(cfg["service"]["terminals"])
    except (KeyError, TypeError, ValueError):
        pass
    try:
        names["n_epochs"] = config_mod.n_epochs(cfg)
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        pass
    return names


# --------------------------------------------------------------------------
# Sweep files


@dataclass
class SweepBlock:
    """One family of points: axes combined by ``mode``, plus block overrides and filters."""

    name: str
    mode: str
    axes: dict
    set: dict = field(default_factory=dict)
    filters: list = field(default_factory=list)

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
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _expand_range(name, spec):
    """Inclusive ``{start, stop, step}`` range; integers stay integers."""
    allowed = "{start, stop, step} with numbers, step > 0 and stop >= start"
    if set(spec) != {"start", "stop", "step"}:
        raise ConfigError(f"sweep axis {name}", spec, allowed)
    start, stop, step = spec["start"], spec["stop"], spec["step"]
    if not (_number(start) and _number(stop) and _number(step)) or step <= 0 or stop < start:
        raise ConfigError(f"sweep axis {name}", spec, allowed)
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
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
            out[_check_set_key(key.strip(), where)] = yaml.safe_load(text)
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


# --------------------------------------------------------------------------
# The worker task


_DATA_DIR = None


def _local_cities_path(cfg, cities_bytes):
    """A traffic-matrix path on this machine holding exactly ``cities_bytes``.

    A remote Dask worker may not have the driver's file at the same path (or
    may have a different one): the content travels with the task and is
    written once per worker under a temporary folder named by its hash.
    """
    global _DATA_DIR
    digest = hashlib.sha256(cities_bytes).hexdigest()
    path = Path(cfg["traffic"]["cities_path"])
    try:
        if path.is_file() and hashlib.sha256(path.read_bytes()).hexdigest() == digest:
            return str(path)
    except OSError:
        pass
    if _DATA_DIR is None:
        _DATA_DIR = Path(tempfile.mkdtemp(prefix="satqnet-sweep-data-"))
    local = _DATA_DIR / f"cities-{digest[:16]}.csv"
    if not local.is_file():
        tmp = local.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_bytes(cities_bytes)
        os.replace(tmp, local)
    return str(local)


def run_config(cfg):
    """Run one resolved config through the batch engine (as ``satqnet run`` does).

    Parameters
    ----------
    cfg : dict
        Resolved config (:func:`~satqnet_core.config.load_config`).

    Returns
    -------
    dict
        ``summary`` (:func:`~satqnet_core.results.summarize`, NaN/inf as
        None) and ``timing`` (wall-clock seconds per stage).
    """
    from ..engine import run_trace
    from ..results import summarize
    from ..scenario import Scenario

    t0 = time.perf_counter()
    scenario = Scenario.from_config(cfg)
    t_build = time.perf_counter() - t0
    trace = run_trace(scenario)
    counts = {"n_satellites": scenario.n_satellites, "n_stations": scenario.n_stations,
              "n_cities": scenario.n_cities, "period_s": scenario.constellation.primary_period_s}
    t1 = time.perf_counter()
    summary = summarize(trace, cfg, counts)
    timing = {k: float(v) for k, v in trace.timing.items()}
    timing["scenario_s"] = t_build
    timing["statistics_s"] = time.perf_counter() - t1
    timing["wall_s"] = time.perf_counter() - t0
    return {"summary": summary, "timing": timing}


def _task(cfg, cities_bytes):
    """Worker entry point: never raises, so any failure comes back as data."""
    try:
        cfg = copy.deepcopy(cfg)
        if cities_bytes is not None:
            cfg["traffic"]["cities_path"] = _local_cities_path(cfg, cities_bytes)
        return run_config(cfg)
    except Exception as exc:  # recorded per configuration; the sweep goes on
        return {"error": {"type": type(exc).__name__, "message": str(exc),
                          "traceback": traceback.format_exc(), "host": socket.gethostname(),
                          "pid": os.getpid()}}


# --------------------------------------------------------------------------
# Rows and the result store


def flatten_config(cfg):
    """Dotted config columns of a resolved config.

    Scalars stay scalars; lists, mappings and null (``ground.regions``,
    ``constellation.shells``, ``analysis.thresholds``...) become JSON text,
    so every part file has the same column types.
    """
    out = {}
    for sect, keys in cfg.items():
        if not isinstance(keys, dict):
            continue
        for key, value in keys.items():
            name = f"{sect}.{key}"
            if name in _JSON_KEYS or not isinstance(value, (bool, int, float, str)):
                out[name] = json.dumps(value, sort_keys=True)
            else:
                out[name] = value
    return out


def config_columns(cfg, summary):
    """Key, flattened config and derived columns shared by every row of a configuration."""
    n_sat = int(summary["n_satellites"])
    row = {"config_hash": config_mod.config_hash(cfg), "version": summary.get("version")}
    row.update(flatten_config(cfg))
    row.update({
        "n_satellites": n_sat,
        "n_terminals": n_sat * int(cfg["service"]["terminals"]),
        "n_stations": int(summary["n_stations"]),
        "n_cities": int(summary["n_cities"]),
        "n_epochs": int(summary["n_epochs"]),
        "step_s": float(summary["step_s"]),
    })
    return row


def _flat(prefix, block, out):
    for key, value in block.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            _flat(name + ".", value, out)
        elif isinstance(value, list):
            out[name] = [math.nan if v is None else float(v) for v in value]
        else:
            out[name] = math.nan if value is None else value
    return out


def _series_columns(summary):
    return _flat("series.", summary["series"], {})


def waits_rows(cfg, summary):
    """Rows of ``waits/part-<hash>.parquet``: one per (criterion, threshold, window).

    Each row holds the config and derived columns (:func:`config_columns`),
    the series statistics (``series.S.mean``...), and the flattened wait
    block (``up_fraction``, ``down_runs.*``, ``forward_wait.*``,
    ``accumulation.*``, ``phase.*`` as lists). None becomes NaN.
    """
    common = config_columns(cfg, summary)
    common.update(_series_columns(summary))
    rows = []
    for w in summary["waits"]:
        row = dict(common)
        row["criterion"] = w["criterion"]
        row["threshold"] = float(w["threshold"])
        row["window_s"] = float(w["window_s"])
        _flat("", {k: v for k, v in w.items() if k not in ("criterion", "threshold", "window_s")}, row)
        rows.append(row)
    return rows


def series_row(cfg, summary, timing=None):
    """The row of ``series/part-<hash>.parquet`` (config, counts, series stats, timing)."""
    row = config_columns(cfg, summary)
    row.update(_series_columns(summary))
    for key, value in (timing or {}).items():
        row[f"timing.{key}"] = float(value)
    return row


def _column_type(values):
    """Arrow type of a column from all its values (ints mixed with floats are float64)."""
    import pyarrow as pa

    present = [v for v in values if v is not None]
    if any(isinstance(v, list) for v in present):
        return pa.list_(pa.float64())
    if present and all(isinstance(v, bool) for v in present):
        return pa.bool_()
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.int64()
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pa.float64()
    return pa.string()


def _arrow_table(rows):
    import pyarrow as pa

    names = list(rows[0])
    for r in rows[1:]:
        names += [k for k in r if k not in names]
    cols = {}
    for name in names:
        values = [r.get(name) for r in rows]
        typ = _column_type(values)
        if typ == pa.string():
            values = [None if v is None else str(v) for v in values]
        cols[name] = pa.array(values, type=typ)
    return pa.table(cols)


def _pid_alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class ResultStore:
    """The Parquet dataset of a sweep (``OUT/results/{waits,series,errors}``).

    Parameters
    ----------
    root : str or Path
        The sweep output directory (``--out``).
    """

    def __init__(self, root):
        self.root = Path(root)
        self.results = self.root / "results"

    def part(self, table, config_hash):
        return self.results / table / f"part-{config_hash}.parquet"

    def hashes(self, table):
        """Config hashes with a part in ``table``."""
        d = self.results / table
        if not d.is_dir():
            return set()
        return {p.name[len("part-"):-len(".parquet")] for p in d.glob("part-*.parquet")}

    def is_done(self, config_hash):
        return self.part("series", config_hash).is_file() and self.part("waits", config_hash).is_file()

    def has_error(self, config_hash):
        return self.part("errors", config_hash).is_file()

    def prepare(self):
        """Create the folders and remove temporary files left by dead writers."""
        for t in _PART_TABLES:
            (self.results / t).mkdir(parents=True, exist_ok=True)
            for tmp in (self.results / t).glob("*.tmp-*"):
                try:
                    pid = int(tmp.name.rsplit("-", 1)[1])
                except ValueError:
                    continue
                if pid == os.getpid() or not _pid_alive(pid):
                    tmp.unlink(missing_ok=True)

    def _write(self, table, config_hash, rows):
        import pyarrow.parquet as pq

        path = self.part(table, config_hash)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
        pq.write_table(_arrow_table(rows), str(tmp))
        os.replace(tmp, path)

    def write_success(self, point, result):
        """Write a finished configuration: waits part, then series part, then drop any error part."""
        summary = result["summary"]
        self._write("waits", point.config_hash, waits_rows(point.cfg, summary))
        self._write("series", point.config_hash, [series_row(point.cfg, summary, result.get("timing"))])
        self.part("errors", point.config_hash).unlink(missing_ok=True)

    def write_error(self, point, error):
        """Record a failed configuration (hash, flattened config, config JSON, error text)."""
        row = {"config_hash": point.config_hash}
        row.update(flatten_config(point.cfg))
        row.update({
            "config_json": json.dumps(point.cfg, sort_keys=True),
            "blocks": ",".join(point.blocks),
            "error_type": str(error.get("type", "")),
            "error": str(error.get("message", "")),
            "traceback": str(error.get("traceback", "")),
            "failed_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        })
        self._write("errors", point.config_hash, [row])

    def write_manifest(self, spec, points):
        """``sweep.json``: the sweep that last wrote here and its points."""
        self.root.mkdir(parents=True, exist_ok=True)
        doc = {
            "name": spec.name,
            "description": spec.description,
            "sweep_file": str(spec.path),
            "base_config": str(spec.base_path),
            "written_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "n_points": len(points),
            "blocks": {b.name: sum(1 for p in points if b.name in p.blocks) for b in spec.blocks},
            "points": [{"config_hash": p.config_hash, "blocks": p.blocks, "values": p.values} for p in points],
        }
        tmp = self.root / f"sweep.json.tmp-{os.getpid()}"
        tmp.write_text(json.dumps(doc, indent=1, default=str) + "\n")
        os.replace(tmp, self.root / "sweep.json")


def _results_root(path):
    path = Path(path)
    if (path / "results").is_dir():
        return path
    if path.name == "results" and path.is_dir():
        return path.parent
    raise ConfigError("RESULTS", str(path), "a sweep output directory (holding results/)")


def _read_table(folder):
    import pandas as pd
    import pyarrow.parquet as pq

    frames = []
    for p in sorted(Path(folder).glob("part-*.parquet")):
        try:
            frames.append(pq.read_table(str(p)).to_pandas())
        except Exception:  # a foreign or damaged file: never written by us (we rename whole files)
            continue
    if not frames:
        return pd.DataFrame()
    frames = [f for f in frames if not f.empty]
    return pd.concat(frames, ignore_index=True, sort=False) if frames else pd.DataFrame()


def read_results(path):
    """Read a sweep's Parquet dataset back.

    Parameters
    ----------
    path : str or Path
        The sweep output directory (or its ``results/`` folder).

    Returns
    -------
    dict of pandas.DataFrame
        ``waits`` (configurations marked done only), ``series`` and
        ``errors`` (configurations not since completed); plus ``manifest``
        (the parsed ``sweep.json``, or an empty dict).
    """
    root = _results_root(path)
    store = ResultStore(root)
    series = _read_table(store.results / "series")
    waits = _read_table(store.results / "waits")
    errors = _read_table(store.results / "errors")
    done = set(series["config_hash"]) if not series.empty else set()
    if not waits.empty:
        waits = waits[waits["config_hash"].isin(done)].reset_index(drop=True)
    if not errors.empty:
        errors = errors[~errors["config_hash"].isin(done)].reset_index(drop=True)
    manifest = {}
    mpath = root / "sweep.json"
    if mpath.is_file():
        try:
            manifest = json.loads(mpath.read_text())
        except ValueError:
            manifest = {}
    return {"waits": waits, "series": series, "errors": errors, "manifest": manifest}


# --------------------------------------------------------------------------
# Execution backends


def _mp_context():
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
    if ctx.get_start_method() == "forkserver":
        # Workers fork from a server that has numpy and the engine imported once.
        ctx.set_forkserver_preload(["satqnet_core.sweep", "satqnet_core.engine", "satqnet_core.scenario",
                                    "satqnet_core.results"])
    return ctx


_WATCH_INTERVAL_S = 1.0


def _watch_driver(driver_pid):
    """Pool-worker initializer: exit once the driver is gone.

    After a ``kill -9`` of the driver nothing would ever send this worker
    another task or read its result; without this it would idle forever
    (and keep the forkserver alive). A daemon thread polls the driver's pid.
    """
    import threading

    def watch():
        while _pid_alive(driver_pid):
            time.sleep(_WATCH_INTERVAL_S)
        os._exit(1)

    threading.Thread(target=watch, name="satqnet-driver-watch", daemon=True).start()


class _LocalBackend:
    """concurrent.futures process pool (forkserver, else spawn): no fork of a threaded driver."""

    def __init__(self, workers):
        self.workers = workers
        self.window = workers
        self._pool = None
        self.broken = False
        self._start()

    def _start(self):
        from concurrent.futures import ProcessPoolExecutor

        self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=_mp_context(),
                                         initializer=_watch_driver, initargs=(os.getpid(),))
        self.broken = False

    def describe(self):
        return f"{self.workers} local worker process(es)"

    def submit(self, point, cities_bytes):
        return self._pool.submit(_task, point.cfg, cities_bytes)

    def wait_any(self, futures):
        from concurrent.futures import FIRST_COMPLETED, wait

        done, _ = wait(list(futures), return_when=FIRST_COMPLETED)
        return done

    def result(self, fut):
        from concurrent.futures.process import BrokenProcessPool

        try:
            return fut.result()
        except BrokenProcessPool as exc:
            self.broken = True
            return {"error": {"type": "BrokenProcessPool",
                              "message": f"a worker process died while this configuration was in flight ({exc})",
                              "traceback": ""}}

    def restart_if_broken(self):
        if self.broken:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._start()

    def close(self, cancel=False):
        if self._pool is not None:
            self._pool.shutdown(wait=not cancel, cancel_futures=cancel)
            self._pool = None


class _DaskBackend:
    """A dask.distributed cluster: an existing scheduler or a loopback LocalCluster."""

    def __init__(self, address, workers):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ConfigError("--dask", address,
                              "dask.distributed installed (pip install 'dask[distributed]')") from None
        self._cluster = None
        if address == "local":
            self._cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                         host="127.0.0.1", dashboard_address=None)
            self._client = Client(self._cluster)
        else:
            if not str(address).startswith(("tcp://", "tls://", "ws://", "wss://", "inproc://", "ucx://")):
                raise ConfigError("--dask", address, "tcp://HOST:PORT of a running scheduler, or local")
            try:
                self._client = Client(address, timeout="30s")
            except (OSError, TimeoutError) as exc:
                raise ConfigError("--dask", address, f"a reachable Dask scheduler ({exc})") from None
        self.label = address
        self.n_workers = len(self._client.nthreads())
        self._data = {}
        self.window = None  # the scheduler queues everything; priorities order it
        self.broken = False

    def describe(self):
        return f"Dask cluster {self.label} ({self.n_workers} worker(s) at start)"

    def submit(self, point, cities_bytes):
        digest = hashlib.sha256(cities_bytes).hexdigest()
        if digest not in self._data:
            # One copy of the traffic matrix per worker, not one per task.
            self._data[digest] = self._client.scatter(cities_bytes, broadcast=True, hash=False)
        return self._client.submit(_task, point.cfg, self._data[digest], key=f"satqnet-{point.config_hash}",
                                   priority=point.cost, pure=False)

    def wait_any(self, futures):
        from distributed import wait

        done, _ = wait(list(futures), return_when="FIRST_COMPLETED")
        return done

    def result(self, fut):
        try:
            return fut.result()
        except Exception as exc:  # KilledWorker, a lost scheduler...: this configuration failed
            return {"error": {"type": type(exc).__name__, "message": str(exc), "traceback": ""}}

    def restart_if_broken(self):
        pass

    def close(self, cancel=False):
        try:
            self._client.close()
        finally:
            if self._cluster is not None:
                self._cluster.close()


def _default_workers():
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


# --------------------------------------------------------------------------
# The sweep loop


@dataclass
class SweepOutcome:
    """Counts of one ``run_sweep`` call."""

    total: int
    done: int
    skipped: int
    failed: int
    wall_s: float
    out_dir: Path
    failed_hashes: list = field(default_factory=list)
    interrupted: bool = False

    def line(self, name=""):
        """The final status line of ``satqnet sweep``."""
        head = f"sweep {name}: " if name else "sweep: "
        text = (f"{head}{self.total} configurations: {self.done} done, {self.skipped} skipped "
                f"(already in {self.out_dir}), {self.failed} failed, wall {self.wall_s:.1f} s")
        if self.interrupted:
            text += " (interrupted; rerun to continue)"
        elif self.failed:
            text += f" (errors in {self.out_dir / 'results' / 'errors'}; a rerun retries them)"
        return text


def run_sweep(points, out_dir, spec=None, workers=None, dask=None, retry_failed=True,
              progress=True):
    """Run every configuration not yet in ``out_dir`` and write its parts as it finishes.

    Parameters
    ----------
    points : list of SweepPoint
        From :func:`expand_sweep`.
    out_dir : str or Path
        Sweep output directory.
    spec : SweepSpec, optional
        Written to ``sweep.json`` when given.
    workers : int, optional
        Local worker processes (default: all cores), or LocalCluster workers
        with ``dask="local"``.
    dask : str, optional
        ``"tcp://HOST:PORT"`` of a running scheduler, or ``"local"`` for a
        LocalCluster on 127.0.0.1; default: the local process pool.
    retry_failed : bool
        Run configurations that have an error part (default); else skip them.
    progress : bool
        tqdm bar over configurations (done/total, ETA) on stderr.

    Returns
    -------
    SweepOutcome
    """
    t0 = time.perf_counter()
    store = ResultStore(out_dir)
    store.prepare()
    if spec is not None:
        store.write_manifest(spec, points)
    todo, skipped = [], 0
    for p in points:
        if store.is_done(p.config_hash) or (not retry_failed and store.has_error(p.config_hash)):
            skipped += 1
        else:
            todo.append(p)
    outcome = SweepOutcome(total=len(points), done=0, skipped=skipped, failed=0, wall_s=0.0,
                           out_dir=Path(out_dir))
    if not todo:
        outcome.wall_s = time.perf_counter() - t0
        return outcome
    # Longest first: the pool drains evenly instead of waiting on one big tail job.
    todo.sort(key=lambda p: p.cost, reverse=True)
    cities = {}
    for p in todo:
        path = p.cfg["traffic"]["cities_path"]
        if path not in cities:
            cities[path] = Path(path).read_bytes()
    n_workers = int(workers) if workers else _default_workers()
    backend = _DaskBackend(dask, n_workers) if dask else _LocalBackend(n_workers)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc=f"sweep{' ' + spec.name if spec else ''}", unit="config",
                   dynamic_ncols=True, file=sys.stderr, mininterval=0.5)
    cancel = False
    try:
        queue = iter(todo)
        pending = {}

        def fill():
            limit = backend.window or len(todo)
            while len(pending) < limit:
                p = next(queue, None)
                if p is None:
                    return
                pending[backend.submit(p, cities[p.cfg["traffic"]["cities_path"]])] = p

        fill()
        while pending:
            for fut in backend.wait_any(pending):
                point = pending.pop(fut)
                result = backend.result(fut)
                if "error" in result:
                    store.write_error(point, result["error"])
                    outcome.failed += 1
                    outcome.failed_hashes.append(point.config_hash)
                else:
                    store.write_success(point, result)
                    outcome.done += 1
                if bar is not None:
                    bar.update(1)
                    if outcome.failed:
                        bar.set_postfix(failed=outcome.failed, refresh=False)
            backend.restart_if_broken()
            fill()
    except KeyboardInterrupt:
        # Finished parts are already on disk; report the partial counts.
        cancel = True
        outcome.interrupted = True
    finally:
        if bar is not None:
            bar.close()
        backend.close(cancel=cancel)
        outcome.wall_s = time.perf_counter() - t0
    return outcome
