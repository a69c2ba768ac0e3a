"""Where a sweep's configurations run: a local process pool or a Dask cluster.

Both implement :class:`Backend`, the little :func:`~satqnet_core.sweep.run_sweep`
needs: ``submit`` a task for a point, collect ``completed`` ones, ``close``.
A backend never raises for a failed task: a worker lost to a crash or to
memory pressure comes back as an ``{"error": ...}`` result, as does a task
that raised.
"""

import hashlib
import multiprocessing
import os
import time
from typing import Protocol

from ..errors import ConfigError
from .store import _pid_alive

__all__ = ["Backend", "LocalBackend", "DaskBackend"]


class Backend(Protocol):
    """What :func:`~satqnet_core.sweep.run_sweep` asks of an executor.

    Attributes
    ----------
    window : int or None
        Most tasks to keep in flight (None: submit everything, the backend
        queues and orders them).
    """

    window: int | None

    def describe(self):
        """One line naming where the tasks run."""

    def submit(self, task, point, cities_bytes):
        """Start ``task(point.cfg, cities_bytes)``; return its future."""

    def completed(self, futures):
        """Wait until one of ``futures`` is done; ``(future, result)`` of every done one.

        ``result`` is the task's return value, or ``{"error": {...}}`` when the
        task could not finish (never an exception).
        """

    def close(self, cancel=False):
        """Release the workers; ``cancel`` drops tasks not yet started."""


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


class LocalBackend:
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

    def submit(self, task, point, cities_bytes):
        return self._pool.submit(task, point.cfg, cities_bytes)

    def completed(self, futures):
        from concurrent.futures import FIRST_COMPLETED, wait

        done, _ = wait(list(futures), return_when=FIRST_COMPLETED)
        results = [(fut, self._result(fut)) for fut in done]
        # A dead worker breaks the whole pool: later tasks need a fresh one.
        if self.broken:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._start()
        return results

    def _result(self, fut):
        from concurrent.futures.process import BrokenProcessPool

        try:
            return fut.result()
        except BrokenProcessPool as exc:
            self.broken = True
            return {"error": {"type": "BrokenProcessPool",
                              "message": f"a worker process died while this configuration was in flight ({exc})",
                              "traceback": ""}}

    def close(self, cancel=False):
        if self._pool is not None:
            self._pool.shutdown(wait=not cancel, cancel_futures=cancel)
            self._pool = None


class DaskBackend:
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

    def describe(self):
        return f"Dask cluster {self.label} ({self.n_workers} worker(s) at start)"

    def submit(self, task, point, cities_bytes):
        digest = hashlib.sha256(cities_bytes).hexdigest()
        if digest not in self._data:
            # One copy of the traffic matrix per worker, not one per task.
            self._data[digest] = self._client.scatter(cities_bytes, broadcast=True, hash=False)
        return self._client.submit(task, point.cfg, self._data[digest], key=f"satqnet-{point.config_hash}",
                                   priority=point.cost, pure=False)

    def completed(self, futures):
        from distributed import wait

        done, _ = wait(list(futures), return_when="FIRST_COMPLETED")
        return [(fut, self._result(fut)) for fut in done]

    def _result(self, fut):
        try:
            return fut.result()
        except Exception as exc:  # KilledWorker, a lost scheduler...: this configuration failed
            return {"error": {"type": type(exc).__name__, "message": str(exc), "traceback": ""}}

    def close(self, cancel=False):
        try:
            self._client.close()
        finally:
            if self._cluster is not None:
                self._cluster.close()
