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


def _worker_main(conn, driver_pid):
    """A local worker: run the tasks the driver sends over ``conn`` until told to stop.

    SIGINT is ignored: Ctrl-C reaches the whole process group, and it is the
    driver that decides what an interrupt means (it stops the workers).
    """
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _watch_driver(driver_pid)
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        task, cfg, cities_bytes = msg
        conn.send(task(cfg, cities_bytes))


def _died(exitcode):
    """The error record of a configuration whose worker process ended without a result."""
    import signal

    if exitcode is not None and exitcode < 0:
        try:
            how = f"was killed by signal {-exitcode} ({signal.Signals(-exitcode).name})"
        except ValueError:
            how = f"was killed by signal {-exitcode}"
    else:
        how = f"exited with status {exitcode}"
    return {"error": {"type": "WorkerDied",
                      "message": f"the worker process running this configuration {how} (out of memory?); "
                                 f"no other configuration was affected",
                      "traceback": ""}}


class _LocalTask:
    """Handle of one configuration on one worker (what :meth:`LocalBackend.submit` returns)."""

    __slots__ = ("worker", "pid")

    def __init__(self, worker):
        self.worker = worker
        self.pid = worker.process.pid


class _Worker:
    def __init__(self, ctx):
        parent, child = ctx.Pipe(duplex=True)
        self.conn = parent
        self.process = ctx.Process(target=_worker_main, args=(child, os.getpid()), daemon=True,
                                   name="satqnet-sweep-worker")
        self.process.start()
        child.close()
        self.task = None

    def stop(self, kill=False):
        try:
            if kill:
                self.process.kill()
            else:
                self.conn.send(None)
        except (OSError, ValueError, BrokenPipeError):
            pass
        self.process.join(timeout=None if not kill else 5)
        self.conn.close()


class LocalBackend:
    """Local worker processes (forkserver, else spawn), one pipe each.

    Each configuration runs on a worker of its own, and the driver knows
    which: a worker that dies (``kill -9``, the kernel's OOM killer, a
    crash in compiled code) fails only the configuration it was running,
    and is replaced; the others in flight are not touched (a
    ``concurrent.futures`` pool breaks as a whole and fails them all).
    """

    def __init__(self, workers):
        self.workers = int(workers)
        self.window = self.workers
        self._ctx = _mp_context()
        self._idle = []
        self._busy = {}  # _LocalTask -> _Worker

    def describe(self):
        return f"{self.workers} local worker process(es)"

    def submit(self, task, point, cities_bytes):
        if len(self._busy) >= self.workers:
            raise RuntimeError("LocalBackend.submit: every worker is busy (window exceeded)")
        worker = self._idle.pop() if self._idle else _Worker(self._ctx)
        handle = _LocalTask(worker)
        try:
            worker.conn.send((task, point.cfg, cities_bytes))
        except (OSError, BrokenPipeError):
            pass  # the worker is already gone: completed() reports it
        worker.task = handle
        self._busy[handle] = worker
        return handle

    def completed(self, futures):
        from multiprocessing.connection import wait

        handles = [f for f in futures if f in self._busy]
        if not handles:
            return []
        waitables = {}
        for h in handles:
            w = self._busy[h]
            waitables[w.conn] = h
            waitables[w.process.sentinel] = h
        ready = wait(list(waitables))
        done = {}
        for obj in ready:
            h = waitables[obj]
            if h in done:
                continue
            w = self._busy[h]
            result = None
            if w.conn.poll():
                try:
                    result = w.conn.recv()
                except (EOFError, OSError):
                    result = None
            if result is not None:
                done[h] = result
                self._busy.pop(h)
                w.task = None
                self._idle.append(w)
            else:
                # no result and the pipe is closed or the process ended: it died
                w.process.join(timeout=10)
                if w.process.exitcode is None:
                    w.process.kill()
                    w.process.join(timeout=10)
                done[h] = _died(w.process.exitcode)
                self._busy.pop(h)
                w.conn.close()
        return list(done.items())

    def worker_pid(self, handle):
        """The pid of the worker process running ``handle`` (for tests and diagnostics)."""
        return handle.pid

    def close(self, cancel=False):
        for w in list(self._busy.values()):
            w.stop(kill=True)  # a result nobody will read: stop at once
        self._busy.clear()
        for w in self._idle:
            w.stop(kill=cancel)
        self._idle.clear()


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
