"""Ctrl-C without a crash: SIGINT/SIGTERM set a flag; the spin loop sees it and ends cleanly.

Python's default SIGINT handler raises ``KeyboardInterrupt`` wherever the
main thread happens to be, and inside a callback called from rclpy's C++
EventsExecutor that exception escapes through C++ frames (``terminate called
... KeyboardInterrupt``, exit status 134). :class:`StopSignals` replaces the
handler while a node spins: the signal only records itself, the loop that
calls ``spin_once`` checks :attr:`StopSignals.signum` between calls, closes
the nodes (the controller's last diagnostic says "interrupted") and the
executable exits with ``128 + signal`` (130 for Ctrl-C). rclpy itself is
initialised with ``SignalHandlerOptions.NO`` so the context stays usable
for that last message.
"""

import signal
import threading

__all__ = ["StopSignals", "exit_status"]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def exit_status(signum):
    """Shell convention for a process ended by ``signum``: 128 + the signal number."""
    return 128 + int(signum)


class StopSignals:
    """Context manager: SIGINT and SIGTERM set :attr:`signum` instead of raising (main thread only)."""

    def __init__(self):
        self.signum = None
        self._old = {}

    def _handle(self, signum, frame):
        if self.signum is None:
            self.signum = signum

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in _SIGNALS:
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc):
        for s, old in self._old.items():
            signal.signal(s, old)
        self._old = {}
        return False
