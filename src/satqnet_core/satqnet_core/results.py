"""Run summaries and run directories (the contract other tools read).

``summary.json`` keys are documented in the README; :func:`summarize` is the
single place they are produced, used by ``satqnet run``, the sweeps and the
ROS controller node alike.
"""

import json
import math
import os
import shutil
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from . import __version__
from .config import config_hash, dump_config
from .errors import ConfigError
from .stats import series_summary
from .waits import waits_summary

__all__ = [
    "json_safe",
    "summarize",
    "city_diagnostics",
    "summary_json",
    "epochs_table",
    "write_epochs_parquet",
    "RunDir",
    "RunDirError",
    "default_run_dir",
    "run_dir_name",
    "format_summary_table",
]

SERIES = ("S", "E", "lcc_frac", "city_frac")


def json_safe(obj):
    """JSON-safe copy: numpy scalars and arrays to Python, NaN/inf to None."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [json_safe(v) for v in obj.tolist()]
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def summarize(trace, cfg, scenario_counts):
    """The ``summary.json`` dict of a complete trace.

    Parameters
    ----------
    trace : engine.Trace
    cfg : dict
        Resolved config.
    scenario_counts : dict
        ``n_satellites``, ``n_stations``, ``n_cities`` and ``period_s`` (the
        primary-shell orbital period used for phase bins):
        :meth:`Scenario.counts <satqnet_core.scenario.Scenario.counts>`.

    Returns
    -------
    dict
        The reproducible content; callers add the wall-clock ``timing``
        block last.
    """
    a = cfg["analysis"]
    method = a["tau_method"]
    dt = trace.step_s
    series = {name: series_summary(np.asarray(getattr(trace, name), dtype=np.float64), method)
              for name in SERIES}
    waits = []
    for crit in a["criteria"]:
        for ti, theta in enumerate(trace.thresholds):
            acc = trace.accumulation_s(crit, ti)
            for wi, n in enumerate(trace.windows_n):
                up = trace.up(crit, ti, wi)
                block = waits_summary(up, dt, accum_s=acc, tau_method=method, t0_s=0.0,
                                      period_s=scenario_counts.get("period_s"), n_bins=a["phase_bins"])
                entry = {"criterion": crit, "threshold": float(theta), "window_s": float(n * dt)}
                entry.update(block)
                waits.append(entry)
    out = {
        "version": __version__,
        "config_hash": config_hash(cfg),
        "n_satellites": int(scenario_counts["n_satellites"]),
        "n_stations": int(scenario_counts["n_stations"]),
        "n_cities": int(scenario_counts["n_cities"]),
        "n_epochs": int(trace.n_epochs),
        "step_s": float(dt),
        "series": series,
        "waits": waits,
    }
    use = getattr(trace, "station_use", None)
    if use is not None and use.city_station is not None and use.n_epochs:
        out.update(city_diagnostics(use))
    return json_safe(out)


def city_diagnostics(use):
    """The stranded-city keys of ``summary.json``: ``cities`` and ``stranded`` (README).

    Parameters
    ----------
    use : engine.StationUse
        Per-station epoch counts with the city -> station map.

    Returns
    -------
    dict
        ``cities``: per city (file order) ``name``, ``station``,
        ``served_fraction`` (epochs its station has >= 1 edge),
        ``paired_fraction`` (epochs it is connected to a city of another
        station), ``majority_fraction`` (epochs its station is in the
        component of G_k holding more than half of the cities), fractions of
        the K epochs at W = dt. ``stranded``: the names with
        ``never_served``, ``never_paired`` and ``never_in_majority`` (a
        fraction of 0), and ``stations``, the stations of the
        ``never_in_majority`` cities (while one is listed, theta = 1 is
        never reached instantaneously).
    """
    K = use.n_epochs
    cs = np.asarray(use.city_station, np.int64)
    names = use.city_names or [f"city {i}" for i in range(cs.shape[0])]
    served, paired, major = use.served[cs], use.paired[cs], use.majority[cs]
    cities = {
        "name": list(names),
        "station": cs.tolist(),
        "served_fraction": (served / K).tolist(),
        "paired_fraction": (paired / K).tolist(),
        "majority_fraction": (major / K).tolist(),
    }
    stranded = {
        "never_served": [n for n, v in zip(names, served) if v == 0],
        "never_paired": [n for n, v in zip(names, paired) if v == 0],
        "never_in_majority": [n for n, v in zip(names, major) if v == 0],
        "stations": sorted({int(s) for s, v in zip(cs, major) if v == 0}),
    }
    return {"cities": cities, "stranded": stranded}


def summary_json(summary):
    """Deterministic JSON text of a summary."""
    return json.dumps(summary, indent=2, sort_keys=False, allow_nan=False) + "\n"


def epochs_table(trace):
    """Per-epoch columns of ``epochs.parquet`` as a dict of arrays."""
    return {
        "t_s": trace.t_s,
        "lcc_frac": np.asarray(trace.lcc_frac, dtype=np.float64),
        "city_frac": np.asarray(trace.city_frac, dtype=np.float64),
        "S": np.asarray(trace.S, dtype=np.float64),
        "E": np.asarray(trace.E, dtype=np.float64),
        "n_edges": np.asarray(trace.n_edges, dtype=np.int64),
    }


def _arrow_array(values):
    """Arrow array of a numeric numpy column, sharing its buffer.

    ``pa.array`` would import pandas (about 0.7 s) just to ask whether the
    column is a pandas object; the file written is byte-identical.
    """
    import pyarrow as pa

    v = np.ascontiguousarray(values)
    if v.ndim != 1 or v.dtype.kind not in "iuf":
        return pa.array(v)
    return pa.Array.from_buffers(pa.from_numpy_dtype(v.dtype), v.size, [None, pa.py_buffer(v)])


def write_epochs_parquet(trace, path):
    """``epochs.parquet``: the columns of :func:`epochs_table`."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = epochs_table(trace)
    table = pa.Table.from_arrays([_arrow_array(v) for v in cols.values()], names=list(cols))
    pq.write_table(table, str(path))


def run_dir_name(cfg):
    """``<UTC timestamp>-<config hash>``: the name of a new run directory of ``cfg`` (nothing is created)."""
    return f"{datetime.now(timezone.utc).strftime('%Y%m%dT%H%M%SZ')}-{config_hash(cfg)}"


def default_run_dir(cfg, root="runs"):
    """A new, empty ``runs/<UTC timestamp>-<config hash>`` directory, claimed for this run.

    The directory is created here (``mkdir`` is atomic), so two runs of the
    same config started in the same second get distinct directories: the
    second is ``...-<config hash>-2`` (then ``-3``, ...).
    """
    root = Path(root)
    _make_dirs(root, "--out")
    name = run_dir_name(cfg)
    for i in range(1, 10_000):
        path = root / (name if i == 1 else f"{name}-{i}")
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue
        except OSError as exc:
            raise RunDirError("--out", str(path), f"a directory that can be created ({_os_reason(exc)})") from None
    raise RunDirError("--out", str(root / name), "a free run directory name (10000 runs in one second?)")


class RunDirError(ConfigError):
    """A run directory that cannot be used: a file, unwritable, or a finished run (one line)."""


def _os_reason(exc):
    return exc.strerror or type(exc).__name__


def _make_dirs(path, option):
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise RunDirError(option, str(path), "a directory (this is a file)")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise RunDirError(option, str(path), "a directory (a file is in the way)") from None
    except OSError as exc:
        raise RunDirError(option, str(path), f"a directory that can be created ({_os_reason(exc)})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise RunDirError(option, str(path), "a writable directory (permission denied)")


def _write_atomic(path, text):
    """Write ``text`` to ``path`` through a temporary file and a rename (never half a file)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


class RunDir:
    """A run directory that is marked incomplete until its summary lands.

    ``INCOMPLETE`` is written first and removed only after ``summary.json``
    is in place (written to a temporary name and renamed), so an interrupted
    run never leaves a summary that looks complete.

    A directory holding a finished run (a ``summary.json``) is never
    overwritten unless ``force``; then its old outputs are removed, after
    ``INCOMPLETE`` is written and before the new config is, so that an
    interrupted rerun never leaves the old summary next to the new config.
    A directory that is not empty and not a satqnet run directory is
    refused likewise.

    Raises
    ------
    RunDirError
        ``path`` is a file, cannot be created or written, or holds a
        finished run (without ``force``).
    """

    MARKER = "INCOMPLETE"
    OUTPUTS = ("summary.json", "epochs.parquet", "config.resolved.yaml")
    # written into the directory by the run's front-end before the run takes it
    # (`satqnet twin --record`): allowed there, and never removed by a replacement
    COMPANIONS = ("twin.mcap",)

    def __init__(self, path, cfg, force=False, option="--out"):
        self.path = Path(path)
        self.check(self.path, force, option)
        _make_dirs(self.path, option)
        try:
            (self.path / self.MARKER).write_text("run started; no summary yet\n")
            for name in self.OUTPUTS:
                (self.path / name).unlink(missing_ok=True)
            shutil.rmtree(self.path / "plots", ignore_errors=True)
            _write_atomic(self.path / "config.resolved.yaml", dump_config(cfg))
        except OSError as exc:
            raise RunDirError(option, str(self.path), f"a writable directory ({_os_reason(exc)})") from None

    @classmethod
    def check(cls, path, force=False, option="--out"):
        """Refuse ``path`` as a run directory now, before any work (see the class); writes nothing."""
        path = Path(path)
        if path.exists() and not path.is_dir():
            raise RunDirError(option, str(path), "a directory (this is a file)")
        parent = next((p for p in [path, *path.parents] if p.exists()), None)
        if parent is not None and (not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK)):
            raise RunDirError(option, str(path), f"a writable directory ({parent} is not a writable directory)")
        if not path.is_dir() or force:
            return
        if (path / "summary.json").exists():
            old = _summary_hash(path / "summary.json")
            raise RunDirError(option, str(path),
                              f"a new or unfinished run directory (it holds a finished run"
                              f"{f' of config {old}' if old else ''}; choose another --out or pass --force "
                              f"to replace it)")
        known = {cls.MARKER, *cls.OUTPUTS, *cls.COMPANIONS, "plots"}
        foreign = sorted(p.name for p in path.iterdir() if p.name not in known and not p.name.startswith("."))
        if foreign:
            raise RunDirError(option, str(path),
                              f"an empty or run directory (it holds {len(foreign)} other entries, e.g. "
                              f"{foreign[0]!r}; pass --force to write into it)")

    def mark_interrupted(self, reason):
        (self.path / self.MARKER).write_text(f"run interrupted: {reason}\n")

    def write_summary(self, summary):
        _write_atomic(self.path / "summary.json", summary_json(summary))

    def finish(self):
        marker = self.path / self.MARKER
        if marker.exists():
            marker.unlink()


def _summary_hash(path):
    try:
        return str(json.loads(Path(path).read_text()).get("config_hash") or "")
    except (OSError, ValueError, AttributeError):
        return ""


def _fmt(v, unit="s"):
    if v is None:
        return "inf" if unit == "s" else "-"
    return f"{v:.1f}"


def format_summary_table(summary, window_s=None, criterion="city"):
    """Terminal table of a summary: counts, mean S +- SE, waits per threshold."""
    s = summary["series"]["S"]
    lines = [
        f"stations {summary['n_stations']}   satellites {summary['n_satellites']}   "
        f"cities {summary['n_cities']}   epochs {summary['n_epochs']}",
        f"mean S = {s['mean']:.4g} +- {s['se']:.2g} ebit/s (tau_int {s['tau_int']:.3g}, N_eff {s['n_eff']:.4g})"
        if s["mean"] is not None and s["se"] is not None else "mean S = n/a",
        f"mean city fraction = {summary['series']['city_frac']['mean']:.4f}   "
        f"mean LCC fraction = {summary['series']['lcc_frac']['mean']:.4f}",
    ]
    if window_s is None:
        window_s = min(w["window_s"] for w in summary["waits"])
    rows = [w for w in summary["waits"] if w["criterion"] == criterion and w["window_s"] == window_s]
    lines.append("")
    lines.append(f"criterion {criterion}, window W = {window_s:g} s")
    head = (f"{'theta':>6} {'up':>6} {'fwd wait':>9} {'censored':>9} {'runs':>6} "
            f"{'p10':>7} {'p50':>7} {'p90':>7} {'accum':>7}")
    lines.append(head)
    lines.append("-" * len(head))
    for w in rows:
        d = w["down_runs"]
        f = w["forward_wait"]
        acc = w.get("accumulation", {}).get("mean_s")
        lines.append(
            f"{w['threshold']:>6.2f} {w['up_fraction']:>6.3f} {_fmt(f['mean_s']):>9} "
            f"{f['censored_fraction']:>9.3f} {d['count']:>6d} {_fmt(d['p10_s']) if d['count'] else '-':>7} "
            f"{_fmt(d['p50_s']) if d['count'] else '-':>7} {_fmt(d['p90_s']) if d['count'] else '-':>7} "
            f"{_fmt(acc):>7}")
    lines.append("(seconds; fwd wait = mean forward wait over finite values; p10/p50/p90 of down runs)")
    lines += _stranded_lines(summary)
    return "\n".join(lines)


def _names(names, limit=8):
    text = ", ".join(names[:limit])
    return text + (f" (+{len(names) - limit} more)" if len(names) > limit else "") if names else "none"


def _stranded_lines(summary):
    """Stranded-city lines of the terminal table (absent without the ``cities`` keys)."""
    c, st = summary.get("cities"), summary.get("stranded")
    if not c or not st:
        return []
    order = sorted(range(len(c["name"])), key=lambda i: (c["served_fraction"][i], c["name"][i]))[:5]
    stations = ", ".join(str(s) for s in st["stations"]) or "-"
    return [
        "",
        f"stranded cities (never in the cities' majority component, W = dt): {_names(st['never_in_majority'])}"
        f" [stations {stations}]",
        f"never served: {_names(st['never_served'])}   never paired: {_names(st['never_paired'])}",
        "least served: " + ", ".join(f"{c['name'][i]} {c['served_fraction'][i]:.3f}" for i in order),
    ]
