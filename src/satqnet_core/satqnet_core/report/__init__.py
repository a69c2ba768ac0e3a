"""Sweep reports: budget envelopes, latency-conditioned strength, figures (MODEL.md section 10).

:func:`write_report` reads a sweep's Parquet dataset
(:func:`satqnet_core.sweep.read_results`) and writes, under one folder,
``report.md`` and ``report.html`` embedding PNG figures (``figures/``) whose
numbers are also written as CSV (``data/``). The sections follow the
paper's results: ground geometry, constellation structure, service policy,
secondary parameters, the lattice, and autocorrelation tables.

Envelope maths (MODEL.md section 10), on one row per configuration for a
fixed (criterion, threshold, window):

- *budget envelope*: for a budget B, the minimum mean forward wait over the
  configurations with budget <= B (budget = N_sat, or N_sat * T);
- *latency-conditioned strength*: the time-averaged S of the configurations
  whose mean forward wait is <= W_max, best value over those with budget <= B.

A configuration whose forward wait is undefined (never up:
``forward_wait.mean_s`` is null, censored fraction 1) counts as an infinite
wait: it is never the envelope's minimum unless nothing else is within the
budget, and it never meets a latency bound. An envelope over no
configuration at all is NaN (no data), which the figures show as a gap and
the CSV as an empty cell; an infinite envelope (configurations exist but
none connects) is drawn as a triangle at the top of the panel.

Shared-grid rule: a figure that compares families (lattice exponents, ADS
vs SS, BPC vs MPC, altitudes...) keeps only the grid points every compared
family ran (:func:`shared_grid`; a grid point is a configuration's values
of the design keys other than the family's own), so a point swept for one
family only cannot decide the comparison; every such panel states its grid
(:func:`grid_text`).
"""

from .document import ReportOptions, write_report
from .envelopes import (
    STRENGTH_COL,
    WAIT_COL,
    alpha_family,
    autocorrelation_tables,
    budget_envelope,
    effective_wait_s,
    grid_text,
    latency_conditioned_strength,
    select_waits,
    service_family,
    shared_grid,
    shell_family,
)

__all__ = [
    "ReportOptions",
    "WAIT_COL",
    "STRENGTH_COL",
    "effective_wait_s",
    "budget_envelope",
    "latency_conditioned_strength",
    "select_waits",
    "alpha_family",
    "shell_family",
    "service_family",
    "autocorrelation_tables",
    "shared_grid",
    "grid_text",
    "write_report",
]
