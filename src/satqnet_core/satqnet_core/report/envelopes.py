"""Envelope maths over a sweep's tables: pure pandas/numpy, no drawing (MODEL.md section 10).

One row per configuration for a fixed (criterion, threshold, window): the
budget envelope, the latency-conditioned strength, the paper's families
(lattice exponent, shell structure, service policy) and the
autocorrelation tables. A configuration that never connects has an
infinite wait (:func:`effective_wait_s`).
"""

import math

import numpy as np
import pandas as pd

__all__ = [
    "WAIT_COL",
    "STRENGTH_COL",
    "ALPHA_FAMILIES",
    "SHELL_FAMILIES",
    "SERVICE_FAMILIES",
    "effective_wait_s",
    "budget_envelope",
    "latency_conditioned_strength",
    "select_waits",
    "alpha_family",
    "shell_family",
    "service_family",
    "autocorrelation_tables",
    "GRID_KEYS",
    "grid_columns",
    "shared_grid",
    "grid_text",
]

WAIT_COL = "forward_wait.mean_s"
STRENGTH_COL = "series.S.mean"
# Standard errors carried to the envelopes (NaN where the results have none).
WAIT_SE_COL = "forward_wait.se_s"
STRENGTH_SE_COL = "series.S.se"
ALPHA_FAMILIES = ("longitudinal (alpha = -1)", "uniform (alpha = 0)", "anisotropic (alpha > 0)")
SHELL_FAMILIES = ("ADS (f_polar > 0)", "SS (f_polar = 0)")
SERVICE_FAMILIES = ("BPC (T = 2)", "MPC (T = 3..7)")
# Design keys that place a configuration on a sweep's grid (the shared-grid rule).
GRID_KEYS = ("constellation.altitude_km", "constellation.planes", "constellation.sats_per_plane",
             "constellation.polar_fraction", "ground.alpha", "service.policy", "service.terminals",
             "time.horizon_s", "time.step_s")
_GRID_LABELS = {"constellation.altitude_km": ("altitude", " km"), "constellation.planes": ("planes", ""),
                "constellation.sats_per_plane": ("S", ""), "constellation.polar_fraction": ("f_polar", ""),
                "ground.alpha": ("alpha", ""), "service.policy": ("policy", ""), "service.terminals": ("T", ""),
                "time.horizon_s": ("horizon", " s"), "time.step_s": ("step", " s")}


def effective_wait_s(df):
    """Mean forward wait per row, s, with "never up" (null) as +inf.

    Parameters
    ----------
    df : pandas.DataFrame
        Rows of the waits table (column ``forward_wait.mean_s``).

    Returns
    -------
    numpy.ndarray of float64
    """
    w = np.asarray(df[WAIT_COL], dtype=np.float64)
    return np.where(np.isnan(w), np.inf, w)


def _budget_rows(df, budget_col):
    return pd.DataFrame({
        "budget": np.asarray(df[budget_col], dtype=np.float64),
        "wait_s": effective_wait_s(df),
        "strength": np.asarray(df[STRENGTH_COL], dtype=np.float64) if STRENGTH_COL in df else np.nan,
        "wait_se_s": np.asarray(df[WAIT_SE_COL], dtype=np.float64) if WAIT_SE_COL in df else np.nan,
        "strength_se": np.asarray(df[STRENGTH_SE_COL], dtype=np.float64) if STRENGTH_SE_COL in df else np.nan,
        "config_hash": np.asarray(df["config_hash"]),
    })


def _budgets(df, budget_col, budgets):
    if budgets is None:
        return sorted(set(np.asarray(df[budget_col], dtype=np.float64).tolist()))
    return [float(b) for b in budgets]


def budget_envelope(df, budget_col="n_satellites", budgets=None):
    """Minimum mean forward wait over configurations within each budget (MODEL.md s10).

    Parameters
    ----------
    df : pandas.DataFrame
        One row per configuration for one (criterion, threshold, window):
        columns ``config_hash``, ``forward_wait.mean_s`` and ``budget_col``.
    budget_col : str
        ``n_satellites`` (N_sat) or ``n_terminals`` (N_sat * T).
    budgets : sequence of float, optional
        Budgets B; default every distinct budget in ``df``.

    Returns
    -------
    pandas.DataFrame
        ``budget``, ``wait_s`` (min over budget <= B; +inf when every such
        configuration never connects; NaN when there is none),
        ``n_configs`` (configurations within B), ``config_hash`` of the
        minimiser (ties: smaller budget, then hash) and its standard error
        ``wait_se_s`` (column ``forward_wait.se_s`` when the results carry
        it, else NaN).

    Notes
    -----
    O(n_budgets * n_rows).
    """
    rows = _budget_rows(df, budget_col).sort_values(["wait_s", "budget", "config_hash"], kind="mergesort")
    out = []
    for b in _budgets(df, budget_col, budgets):
        sub = rows[rows["budget"] <= b]
        if sub.empty:
            out.append({"budget": b, "wait_s": math.nan, "n_configs": 0, "config_hash": None,
                        "wait_se_s": math.nan})
            continue
        best = sub.iloc[0]
        out.append({"budget": b, "wait_s": float(best["wait_s"]), "n_configs": int(len(sub)),
                    "config_hash": best["config_hash"], "wait_se_s": float(best["wait_se_s"])})
    return pd.DataFrame(out, columns=["budget", "wait_s", "n_configs", "config_hash", "wait_se_s"])


def latency_conditioned_strength(df, budget_col="n_satellites", budgets=None, w_max_s=1.0):
    """Best time-averaged S among configurations meeting a latency bound, per budget (MODEL.md s10).

    Parameters
    ----------
    df : pandas.DataFrame
        One row per configuration for one (criterion, threshold, window):
        ``config_hash``, ``forward_wait.mean_s``, ``series.S.mean``,
        ``budget_col``.
    budget_col : str
        ``n_satellites`` or ``n_terminals``.
    budgets : sequence of float, optional
        Budgets B; default every distinct budget in ``df``.
    w_max_s : float
        Latency bound W_max, s: a configuration qualifies when its mean
        forward wait is <= W_max (never-up configurations never do).

    Returns
    -------
    pandas.DataFrame
        ``budget``, ``strength`` (max S, ebit/s, over qualifying
        configurations with budget <= B; NaN when none qualifies),
        ``n_configs``, ``n_feasible``, ``config_hash`` of the maximiser and
        ``strength_se``, its autocorrelation-corrected standard error
        (``series.S.se``; the +-1 SE band of the figures).
    """
    rows = _budget_rows(df, budget_col)
    rows = rows.sort_values(["strength", "budget", "config_hash"], ascending=[False, True, True], kind="mergesort")
    out = []
    for b in _budgets(df, budget_col, budgets):
        sub = rows[rows["budget"] <= b]
        feas = sub[(sub["wait_s"] <= w_max_s) & np.isfinite(sub["strength"])]
        if feas.empty:
            out.append({"budget": b, "strength": math.nan, "n_configs": int(len(sub)), "n_feasible": 0,
                        "config_hash": None, "strength_se": math.nan})
            continue
        best = feas.iloc[0]
        out.append({"budget": b, "strength": float(best["strength"]), "n_configs": int(len(sub)),
                    "n_feasible": int(len(feas)), "config_hash": best["config_hash"],
                    "strength_se": float(best["strength_se"])})
    return pd.DataFrame(out, columns=["budget", "strength", "n_configs", "n_feasible", "config_hash",
                                      "strength_se"])


def select_waits(waits, criterion="city", window_s=1.0, threshold=None):
    """Rows of the waits table for one criterion and window (and threshold)."""
    if waits.empty:
        return waits
    m = (waits["criterion"] == criterion) & np.isclose(waits["window_s"].astype(float), window_s)
    if threshold is not None:
        m &= np.isclose(waits["threshold"].astype(float), threshold)
    return waits[m]


def alpha_family(alpha):
    """Paper family of a lattice exponent: -1, 0 or > 0 (others: None)."""
    if np.isclose(alpha, -1.0):
        return ALPHA_FAMILIES[0]
    if np.isclose(alpha, 0.0):
        return ALPHA_FAMILIES[1]
    if alpha > 0:
        return ALPHA_FAMILIES[2]
    return None


def shell_family(polar_fraction):
    """ADS (polar planes present) or SS (single 53-degree shell)."""
    if polar_fraction is None or (isinstance(polar_fraction, float) and math.isnan(polar_fraction)):
        return None
    return SHELL_FAMILIES[0] if polar_fraction > 0 else SHELL_FAMILIES[1]


def service_family(policy, terminals):
    """BPC with T = 2, or the MPC envelope over T = 3..7 (others: None)."""
    if policy == "bpc" and int(terminals) == 2:
        return SERVICE_FAMILIES[0]
    if policy == "mpc" and 3 <= int(terminals) <= 7:
        return SERVICE_FAMILIES[1]
    return None


def _with_family(df, name, fn, *cols):
    if df.empty or any(c not in df for c in cols):
        out = df.iloc[0:0].copy()
        out[name] = []
        return out
    out = df.copy()
    out[name] = [fn(*vals) for vals in zip(*(out[c] for c in cols))]
    return out[out[name].notna()]


def _envelope_long(df, group_cols, budget_col, budgets, kind, w_max_s):
    """Envelope per group of ``group_cols`` (one row per group x budget; no rows, same columns, when empty)."""
    parts = []
    if df.empty:
        value_cols = (["budget", "wait_s", "n_configs", "config_hash", "wait_se_s"] if kind == "wait" else
                      ["budget", "strength", "n_configs", "n_feasible", "config_hash", "strength_se"])
        return pd.DataFrame(columns=[*group_cols, *value_cols])
    for key, sub in df.groupby(group_cols, sort=True):
        key = key if isinstance(key, tuple) else (key,)
        if kind == "wait":
            env = budget_envelope(sub, budget_col, budgets)
        else:
            env = latency_conditioned_strength(sub, budget_col, budgets, w_max_s)
        for c, v in zip(group_cols, key):
            env.insert(0, c, v)
        parts.append(env)
    return pd.concat(parts, ignore_index=True) if parts else _envelope_long(df.iloc[:0], group_cols, budget_col,
                                                                           budgets, kind, w_max_s)


def _best_per(df, group_cols, kind, w_max_s):
    """Best value per group (min wait, or best latency-conditioned S) with no budget."""
    rows = []
    for key, sub in df.groupby(group_cols, sort=True):
        key = key if isinstance(key, tuple) else (key,)
        w = effective_wait_s(sub)
        rec = dict(zip(group_cols, key))
        rec["n_configs"] = int(len(sub))
        if kind == "wait":
            i = int(np.argmin(w))
            rec.update({"wait_s": float(w[i]), "config_hash": sub["config_hash"].iloc[i]})
        else:
            s = np.asarray(sub[STRENGTH_COL], dtype=np.float64)
            ok = (w <= w_max_s) & np.isfinite(s)
            if ok.any():
                i = int(np.flatnonzero(ok)[np.argmax(s[ok])])
                se = float(sub[STRENGTH_SE_COL].iloc[i]) if STRENGTH_SE_COL in sub else math.nan
                rec.update({"strength": float(s[i]), "n_feasible": int(ok.sum()),
                            "config_hash": sub["config_hash"].iloc[i], "strength_se": se})
            else:
                rec.update({"strength": math.nan, "n_feasible": 0, "config_hash": None, "strength_se": math.nan})
        rows.append(rec)
    return pd.DataFrame(rows)


def _thresholds_present(df, wanted):
    have = np.asarray(sorted(set(df["threshold"].astype(float))), dtype=float) if not df.empty else np.array([])
    return [t for t in wanted if have.size and np.isclose(have, t).any()]


def _eq(df, col, value):
    if col not in df:
        return np.zeros(len(df), dtype=bool)
    v = df[col]
    if isinstance(value, str):
        return np.array(v == value, dtype=bool)
    return np.isclose(np.asarray(v, dtype=float), value)


def autocorrelation_tables(waits, series, criterion="city", window_s=1.0):
    """The paper's autocorrelation tables over every configuration (MODEL.md s9).

    Parameters
    ----------
    waits, series : pandas.DataFrame
        The sweep's tables (:func:`satqnet_core.sweep.read_results`).
    criterion : str
    window_s : float

    Returns
    -------
    by_threshold : pandas.DataFrame
        Per threshold: configurations, ``tau_int`` of the down-run durations
        (events) mean and std over configurations with >= 2 runs, N_eff
        min/max (configurations with < 2 down runs count as N_eff = 0), and
        the medians over configurations of the p10/p50/p90 down-run
        durations (s, configurations with >= 1 run).
    timeseries : pandas.DataFrame
        For S and the LCC fraction: tau_int in seconds (tau in epochs times
        the step) mean and std, N_eff min/max, over configurations.
    """
    rows = []
    sel = select_waits(waits, criterion, window_s)
    if not sel.empty:
        for th, sub in sel.groupby("threshold", sort=True):
            tau = np.asarray(sub["down_runs.tau_int"], dtype=float)
            neff = np.nan_to_num(np.asarray(sub["down_runs.n_eff"], dtype=float), nan=0.0)
            has = np.asarray(sub["down_runs.count"], dtype=float) >= 1
            rows.append({
                "threshold": float(th),
                "configs": int(len(sub)),
                "tau_int_mean_events": float(np.nanmean(tau)) if np.isfinite(tau).any() else math.nan,
                "tau_int_std_events": float(np.nanstd(tau)) if np.isfinite(tau).any() else math.nan,
                "n_eff_min": float(neff.min()),
                "n_eff_max": float(neff.max()),
                "p10_s": float(np.nanmedian(sub["down_runs.p10_s"][has])) if has.any() else math.nan,
                "p50_s": float(np.nanmedian(sub["down_runs.p50_s"][has])) if has.any() else math.nan,
                "p90_s": float(np.nanmedian(sub["down_runs.p90_s"][has])) if has.any() else math.nan,
            })
    by_th = pd.DataFrame(rows, columns=["threshold", "configs", "tau_int_mean_events", "tau_int_std_events",
                                        "n_eff_min", "n_eff_max", "p10_s", "p50_s", "p90_s"])
    ts = []
    for label, col in (("average active-link strength S", "series.S"),
                       ("largest connected component fraction", "series.lcc_frac")):
        if series.empty or f"{col}.tau_int" not in series:
            continue
        tau_s = np.asarray(series[f"{col}.tau_int"], dtype=float) * np.asarray(series["step_s"], dtype=float)
        neff = np.asarray(series[f"{col}.n_eff"], dtype=float)
        fin = np.isfinite(tau_s)
        ts.append({"metric": label, "configs": int(fin.sum()),
                   "tau_int_mean_s": float(tau_s[fin].mean()) if fin.any() else math.nan,
                   "tau_int_std_s": float(tau_s[fin].std()) if fin.any() else math.nan,
                   "n_eff_min": float(np.nanmin(neff)) if np.isfinite(neff).any() else math.nan,
                   "n_eff_max": float(np.nanmax(neff)) if np.isfinite(neff).any() else math.nan})
    timeseries = pd.DataFrame(ts, columns=["metric", "configs", "tau_int_mean_s", "tau_int_std_s",
                                           "n_eff_min", "n_eff_max"])
    return by_th, timeseries


# The paper's Tables (paper.tex, tab:tau_int_waits_by_th and tab:tau_int_timeseries): "median p10/p50/p90
# down-run durations (seconds) across experiments", tau_int in events and N_eff range; per-second series.
PAPER_TABLE1 = {0.5: {"p10_s": 1.0, "p50_s": 5.0, "p90_s": 13.0, "tau": 0.5, "n_eff": (0, 56)},
                0.7: {"p10_s": 2.3, "p50_s": 23.0, "p90_s": 64.2, "tau": 0.5, "n_eff": (0, 55)},
                0.9: {"p10_s": 6.1, "p50_s": 73.0, "p90_s": 121.0, "tau": 0.5, "n_eff": (1, 55)}}
PAPER_TABLE2 = {"average active-link strength S": {"tau_s": (17.7, 6.5), "n_eff": (272, 538)},
                "largest connected component fraction": {"tau_s": (18.5, 8.8), "n_eff": (252, 659)}}

# Design families whose Tables 1 and 2 the report shows apart (label, column, predicate on the column)
AUTOCORR_SUBSETS = (
    ("BPC (T = 2)", "service.policy", lambda v: v == "bpc"),
    ("MPC (T = 3..7)", "service.policy", lambda v: v == "mpc"),
    ("N_sat < 1000", "n_satellites", lambda v: v < 1000),
    ("1000 <= N_sat < 2500", "n_satellites", lambda v: (v >= 1000) & (v < 2500)),
    ("N_sat >= 2500", "n_satellites", lambda v: v >= 2500),
    ("altitude <= 700 km", "constellation.altitude_km", lambda v: v <= 700),
    ("altitude 800-1000 km", "constellation.altitude_km", lambda v: (v > 700) & (v <= 1000)),
    ("altitude >= 1100 km", "constellation.altitude_km", lambda v: v > 1000),
)


def autocorrelation_by_subset(waits, series, criterion="city", window_s=1.0, subsets=AUTOCORR_SUBSETS,
                              thresholds=(0.5, 0.7, 0.9)):
    """:func:`autocorrelation_tables` per design family: one row per (family, quantity).

    Returns a long table: ``subset``, ``configs``, ``quantity`` (``down_runs@<theta>``, or a series
    metric) and the columns of the two tables (NaN where they do not apply). A family absent from the
    results (its column missing, or no configuration) gives no rows.
    """
    rows = []
    for label, col, pred in subsets:
        if series.empty or col not in series:
            continue
        hashes = set(series.loc[np.asarray(pred(series[col])), "config_hash"])
        if not hashes:
            continue
        by_th, ts = autocorrelation_tables(waits[waits["config_hash"].isin(hashes)],
                                           series[series["config_hash"].isin(hashes)], criterion, window_s)
        for r in by_th.itertuples():
            if any(math.isclose(r.threshold, t) for t in thresholds):
                rows.append({"subset": label, "configs": len(hashes), "quantity": f"down_runs@{r.threshold:g}",
                             "p10_s": r.p10_s, "p50_s": r.p50_s, "p90_s": r.p90_s,
                             "tau_int_mean": r.tau_int_mean_events, "tau_int_std": r.tau_int_std_events,
                             "n_eff_min": r.n_eff_min, "n_eff_max": r.n_eff_max})
        for r in ts.itertuples():
            rows.append({"subset": label, "configs": len(hashes), "quantity": r.metric,
                         "p10_s": math.nan, "p50_s": math.nan, "p90_s": math.nan,
                         "tau_int_mean": r.tau_int_mean_s, "tau_int_std": r.tau_int_std_s,
                         "n_eff_min": r.n_eff_min, "n_eff_max": r.n_eff_max})
    return pd.DataFrame(rows, columns=["subset", "configs", "quantity", "p10_s", "p50_s", "p90_s", "tau_int_mean",
                                       "tau_int_std", "n_eff_min", "n_eff_max"])


def grid_columns(df, exclude=()):
    """The grid keys (:data:`GRID_KEYS`) present in ``df`` and not in ``exclude``."""
    return [c for c in GRID_KEYS if c in df and c not in set(exclude)]


def _grid_points(df, cols):
    """One hashable grid point per row (floats rounded so 0.1 and 0.1000000001 agree)."""
    cells = []
    for c in cols:
        v = df[c]
        if pd.api.types.is_numeric_dtype(v):
            cells.append(np.round(np.asarray(v, dtype=np.float64), 9).tolist())
        else:
            cells.append([str(x) for x in v])
    return list(zip(*cells)) if cells else [()] * len(df)


def shared_grid(df, fam_col, families=None, exclude=()):
    """Rows at the grid points that every compared family ran (the shared-grid rule).

    A configuration's grid point is its tuple of :data:`GRID_KEYS` values
    other than ``exclude`` (the keys that define or vary inside a family,
    e.g. ``ground.alpha`` when the families are lattice exponents: the
    anisotropic envelope over alpha 0.5..1.2 stays one family). A point is
    shared when each family in ``families`` has at least one row there;
    envelopes over the shared rows compare the families on equal terms (an
    altitude or S that only one family ran cannot win its comparison).

    Parameters
    ----------
    df : pandas.DataFrame
        Rows with a family column ``fam_col`` and the grid keys.
    fam_col : str
    families : sequence of str, optional
        The families compared; default every value of ``fam_col``.
    exclude : sequence of str
        Grid keys left out of the grid point.

    Returns
    -------
    pandas.DataFrame
        The rows of ``families`` at shared points (empty when none is shared).
    """
    if df.empty:
        return df
    families = list(families) if families is not None else sorted(set(df[fam_col]))
    df = df[df[fam_col].isin(families)]
    cols = grid_columns(df, exclude)
    points = _grid_points(df, cols)
    fam = np.asarray(df[fam_col])
    shared = None
    for f in families:
        have = {p for p, g in zip(points, fam) if g == f}
        shared = have if shared is None else shared & have
    keep = np.array([p in shared for p in points], dtype=bool)
    return df[keep]


def _fmt_value(v):
    return f"{v:g}" if isinstance(v, (int, float, np.integer, np.floating)) else str(v)


def grid_text(df, exclude=()):
    """The grid of ``df`` in words: every grid key's values (a panel states its grid)."""
    if df.empty:
        return "grid: none"
    parts = []
    for c in grid_columns(df, exclude):
        name, unit = _GRID_LABELS.get(c, (c, ""))
        vals = sorted(set(df[c].tolist()), key=lambda x: (isinstance(x, str), x))
        if len(vals) > 8 and not any(isinstance(v, str) for v in vals):
            text = f"{_fmt_value(vals[0])}..{_fmt_value(vals[-1])} ({len(vals)} values)"
        else:
            text = ", ".join(_fmt_value(v) for v in vals)
        parts.append(f"{name} {{{text}}}{unit}")
    return "grid: " + "; ".join(parts)
