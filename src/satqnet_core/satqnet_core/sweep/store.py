"""The Parquet dataset of a sweep: rows of a configuration, part files, reading back.

Each finished configuration is written as whole files, content-addressed by
config hash, under ``OUT/results/{waits,series,errors}/part-<hash>.parquet``
(see :mod:`satqnet_core.sweep`); a part is written to a temporary name and
renamed, so a reader never sees half a file.
"""

import json
import math
import os
from datetime import datetime, timezone
from pathlib import Path

from .. import config as config_mod
from ..errors import ConfigError

__all__ = ["ResultStore", "read_results", "flatten_config", "config_columns", "waits_rows", "series_row"]

# Values of these config keys are lists, mappings or null: stored as JSON text
# so every part file has the same column types.
_JSON_KEYS = frozenset(
    f"{sect}.{key}" for sect, keys in config_mod.DEFAULTS.items() for key, v in keys.items()
    if v is None or isinstance(v, (list, dict)))
_PART_TABLES = ("waits", "series", "errors")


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
    stranded = summary.get("stranded")
    if stranded is not None:
        for key in ("never_served", "never_paired", "never_in_majority", "stations"):
            row[f"stranded.{key}"] = json.dumps(stranded[key])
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


def compact_results(src, dst):
    """Copy a sweep's results into ``dst`` as one Parquet file per table (zstd), with its ``sweep.json``.

    The copy reads back exactly as the original (:func:`read_results`: the same
    rows, configurations marked done only) and is small enough to commit beside
    a report (a 654-configuration sweep: about 1.6 MB instead of 39 MB of
    per-configuration parts), so ``satqnet report dst`` regenerates the
    report. A previous compact copy in ``dst`` is replaced.

    Returns
    -------
    Path
        ``dst``.
    """
    import shutil

    import pyarrow as pa
    import pyarrow.parquet as pq

    res = read_results(src)
    dst = Path(dst)
    for table in ("waits", "series", "errors"):
        folder = dst / "results" / table
        folder.mkdir(parents=True, exist_ok=True)
        for old in folder.glob("part-*.parquet"):
            old.unlink()
        df = res[table]
        if not df.empty:
            tmp = folder / ".part-compact.parquet.tmp"
            pq.write_table(pa.Table.from_pandas(df, preserve_index=False), str(tmp), compression="zstd",
                           compression_level=9)
            tmp.replace(folder / "part-compact.parquet")
    manifest = _results_root(src) / "sweep.json"
    if manifest.resolve() == (dst / "sweep.json").resolve():
        pass
    elif manifest.is_file():
        shutil.copyfile(manifest, dst / "sweep.json")
    else:  # the report names a sweep by its manifest, else by its folder: keep the original's name
        (dst / "sweep.json").write_text(json.dumps({"name": _results_root(src).resolve().name}) + "\n")
    return dst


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
