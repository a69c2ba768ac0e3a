"""Design-space sweeps: expansion, execution, Parquet results (MODEL.md section 10).

A sweep file names a base run config, overrides applied to it, and one or
more *blocks* of axes; each block combines its axes as a Cartesian
``product`` or element-wise ``zip``, and the blocks are concatenated (so the
paper's families, e.g. a ground-geometry family and a BPC/MPC family, live in
one file). Axis names are config keys (``section.key``); an axis is a list
of values or an inclusive range ``{start, stop, step}``. Filters drop points
by a small arithmetic/comparison expression over config keys and the
derived ``n_satellites``, ``n_terminals`` (N_sat * T), ``n_planes`` and
``n_epochs`` (:class:`Filter`; parsed with :mod:`ast`, never ``eval``).
Every point that passes the filters is resolved and validated with
:func:`~satqnet_core.config.resolve_config` before any work starts (a bad
axis value is reported naming the axis and value); points that resolve to
the same config (same :func:`~satqnet_core.config.config_hash`) run once.

Sweep file::

    name: paper-lite                  # default: the file name without .yaml
    base: ../baseline.yaml            # default: the shipped baseline
    set: {time.horizon_s: 1800}       # dotted key -> value, on every point
    filters: ["n_satellites <= 5000"] # on every point
    blocks:                           # or top-level `mode` + `axes` for one block
      - name: ground
        mode: product                 # product (default) | zip
        set: {service.terminals: 7}
        axes:
          ground.alpha: [-1, 0, 0.8]
          constellation.altitude_km: {start: 500, stop: 1400, step: 300}
          # a linked axis: its keys step together (here: budget ladder)
          "constellation.planes, constellation.sats_per_plane": [[30, 10], [60, 20]]
        filters: ["n_terminals <= 15000"]

Override order on a point: base file, sweep ``set``, block ``set``, axis
values, then the command line ``--set`` (which therefore wins over axes).

Every configuration runs through the same engine as ``satqnet run``
(:func:`run_config`) on a local process pool or a Dask cluster. The driver
writes each finished configuration as it completes, content-addressed by
config hash, under ``OUT/results/``::

    waits/part-<hash>.parquet    one row per (criterion, threshold, window)
    series/part-<hash>.parquet   one row per configuration (written last:
                                 its presence marks the configuration done)
    errors/part-<hash>.parquet   a failed configuration (hash, config, error)

Parts are written to a temporary name and renamed, so a killed sweep (even
``kill -9``) loses only the configurations in flight; a rerun skips every
configuration whose parts exist and, by default, retries failed ones (a
failure may be transient, e.g. a worker lost to memory pressure); a success
removes the error part. Parts depend only on the config, so several sweeps
may share one output directory. Results record ``version``; delete the
directory to recompute after an engine change.

Worker processes start with ``forkserver`` (``spawn`` where unavailable),
so a script that calls :func:`run_sweep` needs the usual
``if __name__ == "__main__":`` guard.
"""

from .cost import CostEstimate, estimate_from_sample, read_sample_timings
from .filters import DERIVED_NAMES, Filter, filter_names, parse_filter
from .runner import SweepOutcome, run_config, run_sweep
from .spec import SweepBlock, SweepPoint, SweepSpec, default_out_dir, expand_sweep, load_sweep
from .store import ResultStore, compact_results, config_columns, flatten_config, read_results, series_row, waits_rows

__all__ = [
    "SweepBlock",
    "SweepSpec",
    "SweepPoint",
    "SweepOutcome",
    "Filter",
    "parse_filter",
    "filter_names",
    "load_sweep",
    "expand_sweep",
    "run_config",
    "run_sweep",
    "ResultStore",
    "read_results",
    "compact_results",
    "flatten_config",
    "config_columns",
    "waits_rows",
    "series_row",
    "default_out_dir",
    "DERIVED_NAMES",
    "CostEstimate",
    "estimate_from_sample",
    "read_sample_timings",
]

