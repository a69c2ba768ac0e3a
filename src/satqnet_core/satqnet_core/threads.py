"""How many threads the batch engine uses (``--threads``, ``SATQNET_THREADS``).

Kept apart from :mod:`satqnet_core.engine` so the preflight budget can size
a run without importing numba.
"""

import os

from .errors import ConfigError

__all__ = ["THREAD_CHUNK_EPOCHS", "default_threads", "resolve_threads"]

# Contiguous epochs one worker thread computes per block of the threaded
# engine: a worker's candidate lists are rebuilt once after each jump to its
# next chunk, so longer chunks rebuild less (and hold more edges in memory).
THREAD_CHUNK_EPOCHS = 128


def default_threads():
    """Worker threads of the batch engine: ``SATQNET_THREADS``, else every core this process may use."""
    env = os.environ.get("SATQNET_THREADS", "").strip()
    if env:
        return resolve_threads(env, "SATQNET_THREADS")
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def resolve_threads(threads, name="threads"):
    """``threads`` as an int >= 1 (None: :func:`default_threads`); one clear error line otherwise."""
    if threads is None:
        return default_threads()
    try:
        n = int(str(threads).strip()) if not isinstance(threads, int) else threads
    except ValueError:
        n = 0
    if isinstance(threads, bool) or n < 1 or n > 1024:
        raise ConfigError(name, threads, "an integer in [1, 1024]")
    return n
