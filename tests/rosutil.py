"""Helpers for tests that talk to ROS: wait on a condition, never on the clock."""

import time

__all__ = ["spin_until"]


def spin_until(executor, predicate, timeout_s, step_s=0.05):
    """Spin ``executor`` until ``predicate()`` is true or ``timeout_s`` has passed.

    Parameters
    ----------
    executor : rclpy.executors.Executor
        Executor holding the nodes whose callbacks must run.
    predicate : callable
        Called with no arguments before each spin; the wait ends when it is true.
    timeout_s : float
        Deadline in seconds (monotonic clock): a bound for a broken test, not a
        measurement; choose it generously.
    step_s : float, optional
        Longest single ``spin_once`` wait in seconds.

    Returns
    -------
    bool
        Whether ``predicate()`` became true before the deadline.
    """
    deadline_s = time.monotonic() + timeout_s
    while not predicate():
        remaining_s = deadline_s - time.monotonic()
        if remaining_s <= 0.0:
            return bool(predicate())
        executor.spin_once(timeout_sec=min(step_s, remaining_s))
    return True


def same_summary(twin, batch):
    """The twin's summary equals the batch one apart from ``timing`` and the twin's ``integrity`` block
    (the stranded-city keys included)."""
    twin = {k: v for k, v in twin.items() if k not in ("timing", "integrity")}
    batch = {k: v for k, v in batch.items() if k != "timing"}
    assert set(twin) == set(batch), set(twin) ^ set(batch)
    return twin == batch
