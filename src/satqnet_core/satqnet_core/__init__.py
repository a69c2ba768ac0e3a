"""satqnet_core: ROS-free engine of the satqnet quantum-network backbone simulator.

The library's public surface is this package's namespace, as skyfield's
``skyfield.api`` is skyfield's::

    import satqnet_core as sq

    cfg = sq.load_config(overrides=["time.horizon_s=600", "analysis.windows_s=[1, 60]"])
    trace = sq.run_trace(sq.Scenario.from_config(cfg))

Every name in :data:`__all__` comes from the module that owns its stage
(``config``, ``scenario``, ``engine``, ``results``, ``sweep``, ``report``...)
and is imported on first use (PEP 562 ``__getattr__``), so ``import
satqnet_core`` stays cheap: numpy, numba and pandas load only when a name
that needs them is touched.
"""

import importlib

__version__ = "0.1.0"

# name -> module of satqnet_core that defines it (the pipeline's order).
_EXPORTS = {
    "SatqnetError": "errors",
    "ConfigError": "errors",
    "DEFAULTS": "config",
    "load_config": "config",
    "resolve_config": "config",
    "config_hash": "config",
    "Shell": "constellation",
    "Constellation": "constellation",
    "StationSet": "ground",
    "build_stations": "ground",
    "Cities": "traffic",
    "load_cities": "traffic",
    "LinkModel": "link",
    "Scenario": "scenario",
    "EdgeList": "engine",
    "LinkService": "engine",
    "Connectivity": "engine",
    "Trace": "engine",
    "run_trace": "engine",
    "summarize": "results",
    "RunDir": "results",
    "default_run_dir": "results",
    "write_epochs_parquet": "results",
    "format_summary_table": "results",
    "run_config": "run",
    "RunResult": "run",
    "load_sweep": "sweep",
    "expand_sweep": "sweep",
    "run_sweep": "sweep",
    "read_results": "sweep",
    "ReportOptions": "report",
    "budget_envelope": "report",
    "latency_conditioned_strength": "report",
    "write_report": "report",
}

__all__ = list(_EXPORTS)


def __getattr__(name):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
