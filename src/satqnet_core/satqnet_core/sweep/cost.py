"""The compute of a whole sweep, estimated from a measured stratified sample of it.

``satqnet sweep PRESET --dry-run --cost-from DIR``: DIR holds the results of
a sample of the sweep (``--sample N --seed S``); every finished
configuration's ``series`` part records ``timing.wall_s``, the seconds its
worker spent on it (scenario, engine, statistics; not the driver's parquet
writes). The estimate is a separate ratio estimator over the strata of
:mod:`.sample` (Cochran, *Sampling Techniques*, 3rd ed., chapter 6): per
stratum h, the measured seconds per satellite-epoch

    R_h = sum(wall_s) / sum(satellite-epochs)   over h's measured configurations

times the stratum's satellite-epochs X_h in the whole sweep, summed over
strata. Its standard error per stratum is

    se_h^2 = N_h^2 (1 - n_h / N_h) s_h^2 / n_h,  s_h^2 = sum((y - R_h x)^2) / (n_h - 1)

(N_h configurations, n_h measured), combined as the root of the sum of
squares. A stratum with one measured configuration borrows the pooled
relative variance of the strata with two or more; a stratum with none is
estimated at the overall rate (all measured seconds / all measured
satellite-epochs) and flagged, its standard error that pooled relative
spread of its whole cost.

Fusion (:mod:`.fusion`): a configuration that ran alone records its own
wall time; the members of a fused pass (``run_fused``) record an even share
of the pass (scenario, setup and engine time / n, plus their own
statistics), so their ``wall_s`` sum to the pass and summing never counts a
pass twice. Members of one pass share their fusion key and carry the same
``timing.setup_s``, ``engine_s`` and ``scenario_s``; that is how a pass is
recognised in a store. Three totals come out:

- *as measured*: every configuration at the cost it had in the sample run
  (fused where the sample's planner fused it; a sample holds few members
  of each fused group, so this is close to unfused);
- *unfused*: from the configurations that ran alone only;
- *fused*, projected onto the sweep's own passes (:func:`.fusion.plan_groups`):
  a pass of n configurations of unfused cost U costs U (1 - phi (1 - 1/n)),
  phi the fraction of a configuration's cost its pass shares; phi is
  measured on the sample's fused passes against the unfused rates
  (phi = sum(U_g - W_g) / sum(U_g (1 - 1/n_g))), and not derivable when the
  sample ran no pass of two or more. Its standard error adds the unfused
  one and that of phi (a ratio over the m fused passes; none below m = 2)
  in quadrature.

Core-hours are the sum of per-configuration wall seconds / 3600, on the
assumption of one core per worker (a local sweep's default: as many workers
as cores, one engine thread each).
"""

import math
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ConfigError
from .fusion import fusion_key, plan_groups
from .sample import stratum_of

__all__ = ["StratumCost", "CostEstimate", "read_sample_timings", "estimate_from_sample", "format_estimate"]

# timing columns equal in every member of one fused pass (run_fused splits them evenly)
_PASS_COLUMNS = ("timing.setup_s", "timing.engine_s", "timing.scenario_s")
_STORE_ALLOWED = "a sweep output directory holding results/series/part-*.parquet with timing.wall_s"


@dataclass
class StratumCost:
    """One stratum's share of a :class:`CostEstimate` (seconds, satellite-epochs)."""

    stratum: tuple
    n_configs: int
    n_measured: int
    satellite_epochs: float
    rate_s: float              # measured wall seconds per satellite-epoch (as measured)
    core_s: float              # estimated core-seconds of the stratum in the whole sweep
    se_s: float
    fallback: bool             # no measured configuration: the overall rate
    borrowed: bool             # fewer than two measured: pooled relative variance
    n_alone: int
    unfused_rate_s: float
    unfused_core_s: float
    unfused_se_s: float
    unfused_fallback: bool


@dataclass
class CostEstimate:
    """The estimated compute of a sweep (see the module docstring); seconds are core-seconds."""

    n_configs: int
    n_measured: int
    n_ignored: int             # configurations of the store that are not in the sweep
    n_alone: int               # measured configurations that ran alone
    n_fused: int               # measured configurations that ran in a fused pass of >= 2
    n_sample_passes: int       # those fused passes
    strata: list
    core_s: float
    se_s: float
    unfused_core_s: float
    unfused_se_s: float
    fused_core_s: float        # NaN when not derivable (no fused pass in the sample)
    fused_se_s: float
    shared_fraction: float     # phi
    shared_fraction_se: float
    plan_passes: int
    overall_rate_s: float
    n_planned: int = 0         # configurations of this sweep in the store's sweep.json (0: none listed)
    threads: list = field(default_factory=list)  # engine threads recorded by the measured runs

    @property
    def strata_covered(self):
        return sum(1 for s in self.strata if s.n_measured)


def read_sample_timings(path):
    """The ``series`` rows of a sweep output directory: config_hash, timing.wall_s and the pass columns.

    Parameters
    ----------
    path : str or Path
        A sweep output directory (or its ``results/`` folder).

    Returns
    -------
    pandas.DataFrame

    Raises
    ------
    ConfigError
        When ``path`` is missing, holds no series parts, or its rows have no ``timing.wall_s``.
    """
    from .store import _read_table

    path = Path(path)
    if path.name == "results" and (path / "series").is_dir():
        path = path.parent
    series = path / "results" / "series"
    if not path.is_dir():
        raise ConfigError("sample results", str(path), f"{_STORE_ALLOWED} (no such directory)")
    if not series.is_dir():
        raise ConfigError("sample results", str(path), f"{_STORE_ALLOWED} (no results/series in it)")
    rows = _read_table(series)
    if rows.empty:
        raise ConfigError("sample results", str(path), f"{_STORE_ALLOWED} (no finished configuration yet)")
    if "config_hash" not in rows or "timing.wall_s" not in rows:
        raise ConfigError("sample results", str(path), f"{_STORE_ALLOWED} (its rows have no timing.wall_s)")
    keep = ["config_hash", "timing.wall_s"] + [c for c in (*_PASS_COLUMNS, "timing.threads") if c in rows]
    out = rows[keep].drop_duplicates("config_hash").reset_index(drop=True)
    out.attrs["source"] = str(path)
    out.attrs["planned"] = _manifest_hashes(path / "sweep.json")
    return out


def _manifest_hashes(path):
    """Config hashes listed in a ``sweep.json`` (what the sample set out to run), or []."""
    import json

    try:
        doc = json.loads(path.read_text())
        return [str(p["config_hash"]) for p in doc.get("points", [])]
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        return []


def _ratio(xs, ys):
    sx = sum(xs)
    return sum(ys) / sx if sx > 0 else math.nan


def _rel_variance(xs, ys):
    """(s^2 of the ratio residuals / mean(y)^2, n - 1), or None below two configurations."""
    n = len(xs)
    if n < 2:
        return None
    r = _ratio(xs, ys)
    s2 = sum((y - r * x) ** 2 for x, y in zip(xs, ys)) / (n - 1)
    ybar = sum(ys) / n
    return (s2 / ybar ** 2 if ybar > 0 else 0.0), n - 1


def _stratum_totals(groups, sizes, totals, overall, pooled):
    """Per stratum: (rate, core_s, se_s, fallback, borrowed) of the separate ratio estimator."""
    out = {}
    for h, (xs, ys) in groups.items():
        n, big_n, big_x = len(xs), sizes[h], totals[h]
        fallback = n == 0
        rate = overall if fallback else _ratio(xs, ys)
        core = rate * big_x
        if n >= 2:
            s2 = sum((y - rate * x) ** 2 for x, y in zip(xs, ys)) / (n - 1)
        else:  # the pooled relative variance, at this stratum's mean cost per configuration
            s2 = pooled * (core / big_n) ** 2
        if fallback:  # another stratum's rate: no finite-population correction
            var = pooled * core ** 2
        else:
            var = big_n ** 2 * (1.0 - n / big_n) * s2 / n
        out[h] = (rate, core, math.sqrt(var) if math.isfinite(var) else math.nan, fallback, n < 2)
    return out


def _estimate(groups, sizes, totals):
    """Totals of the ratio estimator over ``groups`` (stratum -> measured xs, ys)."""
    all_x = [x for xs, _ in groups.values() for x in xs]
    all_y = [y for _, ys in groups.values() for y in ys]
    overall = _ratio(all_x, all_y)
    parts = [v for v in (_rel_variance(xs, ys) for xs, ys in groups.values()) if v is not None]
    dof = sum(d for _, d in parts)
    pooled = sum(v * d for v, d in parts) / dof if dof else math.nan
    per = _stratum_totals(groups, sizes, totals, overall, pooled)
    core = sum(v[1] for v in per.values())
    se = math.sqrt(sum(v[2] ** 2 for v in per.values()))
    return per, core, se, overall


def estimate_from_sample(points, timings, max_group=64):
    """Estimate the core-seconds of a whole sweep from the measured wall times of a sample of it.

    Parameters
    ----------
    points : list of SweepPoint
        Every configuration of the sweep (:func:`~satqnet_core.sweep.expand_sweep`).
    timings : pandas.DataFrame or str or Path
        :func:`read_sample_timings` of the sample's output directory, or the directory.
    max_group : int
        The planner's largest fused pass (:func:`~satqnet_core.sweep.fusion.plan_groups`).

    Returns
    -------
    CostEstimate
        Core-seconds as measured, unfused and fused (projected), each with a
        standard error (see the module docstring). O(len(points)).

    Raises
    ------
    ConfigError
        When no measured configuration is a configuration of ``points``.
    """
    if not hasattr(timings, "columns"):
        timings = read_sample_timings(timings)
    by_hash = {p.config_hash: p for p in points}
    rows = timings[timings["config_hash"].isin(by_hash)]
    n_ignored = len(timings) - len(rows)
    if rows.empty:
        raise ConfigError("sample results", getattr(timings, "attrs", {}).get("source", "<table>"),
                          f"the results of a sample of this sweep (none of the {len(timings)} measured "
                          f"configurations there is among its {len(points)}: another sweep file, --config or "
                          "--set?)")
    strata_idx = {}
    for p in points:
        strata_idx.setdefault(stratum_of(p), []).append(p)
    strata_idx = dict(sorted(strata_idx.items()))
    sizes = {h: len(v) for h, v in strata_idx.items()}
    totals = {h: float(sum(p.cost for p in v)) for h, v in strata_idx.items()}

    # the sample's passes: same fusion key and the same evenly split timings
    pass_cols = [c for c in _PASS_COLUMNS if c in rows]
    passes = {}
    for rec in rows.to_dict("records"):
        p = by_hash[rec["config_hash"]]
        shared = tuple(rec[c] for c in pass_cols) if pass_cols else (rec["config_hash"],)
        passes.setdefault((fusion_key(p.cfg), shared), []).append((p, float(rec["timing.wall_s"])))
    alone = {p.config_hash for members in passes.values() if len(members) == 1 for p, _ in members}

    measured = {h: ([], []) for h in strata_idx}
    single = {h: ([], []) for h in strata_idx}
    for members in passes.values():
        for p, wall in members:
            h = stratum_of(p)
            for target in (measured, single) if p.config_hash in alone else (measured,):
                target[h][0].append(float(p.cost))
                target[h][1].append(wall)
    per, core, se, overall = _estimate(measured, sizes, totals)
    if alone:
        per_u, core_u, se_u, _ = _estimate(single, sizes, totals)
    else:
        per_u = {h: (math.nan, math.nan, math.nan, True, True) for h in strata_idx}
        core_u = se_u = math.nan
    rate_u = {h: v[0] for h, v in per_u.items()}

    # phi from the sample's fused passes, then the sweep's own passes
    a, b = [], []
    for members in passes.values():
        if len(members) >= 2:
            u = sum(rate_u[stratum_of(p)] * p.cost for p, _ in members)
            a.append(u - sum(w for _, w in members))
            b.append(u * (1.0 - 1.0 / len(members)))
    phi = phi_se = fused = fused_se = math.nan
    plan = plan_groups(points, max_group)
    if b and sum(b) > 0:
        phi = sum(a) / sum(b)
        m = len(b)
        if m >= 2:
            s2 = sum((ai - phi * bi) ** 2 for ai, bi in zip(a, b)) / (m - 1)
            phi_se = math.sqrt(s2 / m) / (sum(b) / m)
        shared = sum((1.0 - 1.0 / len(g)) * sum(rate_u[stratum_of(p)] * p.cost for p in g) for g in plan)
        fused = core_u - phi * shared
        fused_se = math.sqrt(se_u ** 2 + shared ** 2 * phi_se ** 2)

    out = []
    for h in strata_idx:
        rate, c, s, fb, borrowed = per[h]
        ru, cu, su, fbu, _ = per_u[h]
        out.append(StratumCost(stratum=h, n_configs=sizes[h], n_measured=len(measured[h][0]),
                               satellite_epochs=totals[h], rate_s=rate, core_s=c, se_s=s, fallback=fb,
                               borrowed=borrowed and not fb, n_alone=len(single[h][0]), unfused_rate_s=ru,
                               unfused_core_s=cu, unfused_se_s=su, unfused_fallback=fbu))
    threads = sorted({float(t) for t in rows["timing.threads"] if t == t}) if "timing.threads" in rows else []
    n_measured = len(rows)
    return CostEstimate(n_configs=len(points), n_measured=n_measured, n_ignored=n_ignored, n_alone=len(alone),
                        n_fused=n_measured - len(alone), n_sample_passes=len(b), strata=out, core_s=core,
                        se_s=se, unfused_core_s=core_u, unfused_se_s=se_u, fused_core_s=fused,
                        fused_se_s=fused_se, shared_fraction=phi, shared_fraction_se=phi_se,
                        plan_passes=len(plan), overall_rate_s=overall, threads=threads,
                        n_planned=len(set(timings.attrs.get("planned", ())) & set(by_hash)))


def _hours(core_s, se_s):
    if not math.isfinite(core_s):
        return "n/a"
    err = f"{se_s / 3600:.3g}" if math.isfinite(se_s) else "n/a"
    return f"{core_s / 3600:.3g} +- {err} core-hours"


def format_estimate(est, source, workers):
    """The lines ``satqnet sweep --dry-run --cost-from DIR`` prints for ``est`` on ``workers`` workers."""
    lines = [f"cost from {source}: {est.n_measured} of {est.n_configs} configurations measured "
             f"({est.n_alone} alone, {est.n_fused} in {est.n_sample_passes} fused passes), "
             f"{est.strata_covered} of {len(est.strata)} strata covered"
             + (f"; {est.n_ignored} configurations there are not in this sweep (ignored)" if est.n_ignored else "")]
    lines.append(f"  {'stratum':<38} {'measured':>12} {'sat-epochs':>10} {'us/sat-epoch':>12} {'core-hours':>10}")
    for s in est.strata:
        note = ""
        if s.fallback:
            note = "  (no measured configuration: the overall rate)"
        elif s.borrowed:
            note = "  (one measured: pooled variance)"
        lines.append(f"  {', '.join(s.stratum):<38} {f'{s.n_measured}/{s.n_configs}':>12} "
                     f"{s.satellite_epochs:>10.3g} {s.rate_s * 1e6:>12.3f} {s.core_s / 3600:>10.3g}{note}")
    if est.n_planned > est.n_measured:
        lines.append(f"  incomplete sample: {est.n_measured} of the {est.n_planned} configurations in its sweep.json "
                     "have finished; a sweep runs the largest first, so these are not yet a random subsample")
    missing = sum(1 for s in est.strata if s.fallback)
    if missing:
        lines.append(f"  {missing} stratum(s) with no measured configuration, estimated at the overall rate "
                     f"{est.overall_rate_s * 1e6:.3f} us/satellite-epoch")

    def on(core_s):
        return f"; {core_s / 3600 / workers:.3g} h on {workers} worker(s)" if math.isfinite(core_s) else ""

    lines.append(f"as measured (fused as the sample ran): {_hours(est.core_s, est.se_s)} (1 s.e.){on(est.core_s)}")
    lines.append(f"unfused (the {est.n_alone} that ran alone): {_hours(est.unfused_core_s, est.unfused_se_s)}"
                 f"{on(est.unfused_core_s)}")
    if math.isfinite(est.fused_core_s):
        phi_se = f"{est.shared_fraction_se:.2g}" if math.isfinite(est.shared_fraction_se) else "n/a"
        lines.append(f"fused onto the sweep's {est.plan_passes} passes: {_hours(est.fused_core_s, est.fused_se_s)}"
                     f"{on(est.fused_core_s)} (shared fraction {est.shared_fraction:.3f} +- {phi_se} from "
                     f"{est.n_sample_passes} fused passes of the sample)")
    else:
        lines.append(f"fused onto the sweep's {est.plan_passes} passes: not derivable (no fused pass of two or "
                     "more configurations in the sample)")
    assumption = "assumption: one core per worker (core-hours = sum of per-configuration wall seconds / 3600)"
    if any(t != 1.0 for t in est.threads):
        assumption += f"; the sample's engines ran {', '.join(f'{t:g}' for t in est.threads)} thread(s)"
    lines.append(assumption)
    return lines
