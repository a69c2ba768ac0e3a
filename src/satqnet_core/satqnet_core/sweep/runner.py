"""Running a sweep: one configuration in a worker, the driver loop over all of them.

:func:`run_config` is the worker's job (the same engine as ``satqnet run``);
:func:`run_sweep` feeds the points to a backend (:mod:`.backends`) and
writes each result as it comes back (:class:`~.store.ResultStore`).
"""

import copy
import hashlib
import os
import socket
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from .backends import DaskBackend, LocalBackend
from .fusion import FusedGroup, fused_task, plan_groups
from .store import ResultStore

__all__ = ["run_config", "run_sweep", "SweepOutcome"]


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
    from ..run import run_config as run_one

    result = run_one(cfg)
    return {"summary": result.summary, "timing": result.timing}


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


def _default_workers():
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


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
    # each local worker's engine gets its share of the cores (SATQNET_THREADS, when set, wins)
    threads = None if os.environ.get("SATQNET_THREADS") else (1 if dask else max(1, _default_workers() // n_workers))
    backend = DaskBackend(dask, n_workers) if dask else LocalBackend(n_workers)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc=f"sweep{' ' + spec.name if spec else ''}", unit="config",
                   dynamic_ncols=True, file=sys.stderr, mininterval=0.5)
    cancel = False
    try:
        queue = iter(sorted((FusedGroup(g, threads) for g in plan_groups(todo)), key=lambda g: g.cost, reverse=True))
        pending = {}

        def fill():
            limit = backend.window or len(todo)
            while len(pending) < limit:
                g = next(queue, None)
                if g is None:
                    return
                pending[backend.submit(fused_task, g, cities[g.points[0].cfg["traffic"]["cities_path"]])] = g

        fill()
        while pending:
            for fut, result in backend.completed(pending):
                group = pending.pop(fut)
                for point, result in zip(group.points, group.results(result)):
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
