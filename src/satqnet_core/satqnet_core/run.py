"""One config through the pipeline: scenario -> batch engine -> summary.

:func:`run_config` is what ``satqnet run``, the sweeps and ``satqnet bench``
run for each config; :meth:`RunResult.from_trace` is the same last step for
a trace that another front-end assembled (the ROS controller), so every
``summary.json`` is produced the same way.
"""

import time
from dataclasses import dataclass, field

from .engine import Trace, default_threads, run_trace
from .results import summarize
from .scenario import Scenario

__all__ = ["RunResult", "run_config"]


@dataclass
class RunResult:
    """A finished run: its scenario, trace, summary and wall-clock timing.

    Attributes
    ----------
    scenario : Scenario
    trace : engine.Trace
    summary : dict
        :func:`~satqnet_core.results.summarize` (NaN/inf as None), without
        a ``timing`` block: callers add their own.
    timing : dict
        Wall-clock seconds of the stages, see :func:`run_config`.
    """

    scenario: Scenario
    trace: Trace
    summary: dict
    timing: dict = field(default_factory=dict)

    @classmethod
    def from_trace(cls, scenario, trace):
        """Summarise a complete trace of ``scenario``; ``timing`` holds ``statistics_s``."""
        t0 = time.perf_counter()
        summary = summarize(trace, scenario.cfg, scenario.counts())
        return cls(scenario, trace, summary, {"statistics_s": time.perf_counter() - t0})


def run_config(cfg, progress=None, scenario=None, link=None, threads=None):
    """Run one resolved config through the batch engine and summarise it.

    Parameters
    ----------
    cfg : dict
        Resolved config (:func:`~satqnet_core.config.load_config`).
    progress : callable, optional
        Called with the number of epochs just finished (progress bars).
    scenario : Scenario, optional
        ``Scenario.from_config(cfg)`` when the caller has built it already
        (its build time is then not in ``timing``).
    link : engine.LinkService, optional
        Passed to :func:`~satqnet_core.engine.run_trace` (its counters then
        tell the work done).
    threads : int, optional
        Engine threads (default :func:`~satqnet_core.engine.default_threads`:
        ``SATQNET_THREADS``, else every core); the results never depend on it.

    Returns
    -------
    RunResult
        ``timing``: ``setup_s``, ``engine_s``, ``total_s`` and
        ``fast_orbit``, ``threads`` of ``run_trace``, ``scenario_s`` (only when the
        scenario is built here), ``statistics_s`` and ``wall_s`` (this
        call).
    """
    t0 = time.perf_counter()
    timing = {}
    if scenario is None:
        scenario = Scenario.from_config(cfg)
        timing["scenario_s"] = time.perf_counter() - t0
    trace = run_trace(scenario, progress=progress, link=link, threads=default_threads() if threads is None else threads)
    result = RunResult.from_trace(scenario, trace)
    engine = {k: float(v) for k, v in trace.timing.items()}
    result.timing = {**engine, **timing, **result.timing, "wall_s": time.perf_counter() - t0}
    return result
