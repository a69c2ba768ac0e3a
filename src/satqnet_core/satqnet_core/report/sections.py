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
"""

import html
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..config import DEFAULTS, find_data_file
from ..ground import build_stations, lattice_points
from ..plots import plot_station_map
from ..sweep import read_results
from ..traffic import load_cities, map_cities_to_stations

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
    "write_report",
]

WAIT_COL = "forward_wait.mean_s"
STRENGTH_COL = "series.S.mean"
ALPHA_FAMILIES = ("longitudinal (alpha = -1)", "uniform (alpha = 0)", "anisotropic (alpha > 0)")
SHELL_FAMILIES = ("ADS (f_polar > 0)", "SS (f_polar = 0)")
SERVICE_FAMILIES = ("BPC (T = 2)", "MPC (T = 3..7)")
# Paper colours: anisotropic black, uniform blue, longitudinal red; ADS purple, SS orange.
_COLORS = {
    ALPHA_FAMILIES[0]: "tab:red", ALPHA_FAMILIES[1]: "tab:blue", ALPHA_FAMILIES[2]: "black",
    SHELL_FAMILIES[0]: "tab:purple", SHELL_FAMILIES[1]: "tab:orange",
    SERVICE_FAMILIES[0]: "tab:orange", SERVICE_FAMILIES[1]: "tab:purple",
}


@dataclass
class ReportOptions:
    """What the report's figures select and show.

    Attributes
    ----------
    criterion : {"city", "lcc"}
        Connectivity criterion of the waits (paper: city pairs).
    window_s : float
        Memory window W of the up/down series, s (paper: 1 s).
    w_max_s : float
        Latency bound W_max of the latency-conditioned strength, s.
    thresholds : tuple of float
        Thresholds theta of the wait-vs-budget panels.
    theta_full : float
        The "full connectivity" threshold of single-panel figures.
    budgets : tuple of int
        Satellite budgets of the per-theta panels.
    ads_budgets : tuple of int
        Satellite budgets of the ADS-vs-SS wait-vs-theta panels.
    terminal_budgets : tuple of int
        Terminal budgets N_sat * T of the service panels.
    t_max_terminals : int
        Terminal budget of the wait-vs-T figure.
    ref_terminals : int
        T of the ground, constellation and secondary figures.
    ref_polar_fraction : float
        f_polar of the ground, service and secondary figures.
    planes_panels : tuple of int
        Plane counts of the wait-vs-budget-per-altitude figure.
    spp_ref : int
        Satellites per plane of the vs-planes-per-altitude figure.
    altitude_ref_km : float
        Altitude of the vs-planes-per-S figure, km.
    station_map : bool
        Draw the station map (a snapped lattice may load the land mask).
    snap_alphas : tuple of float
        Exponents whose land-snapped station counts the lattice figure
        computes (the first snapped build of an exponent loads the land
        mask, ~1 GB and seconds; later ones hit the disk cache); empty: only
        the counts found in the results.
    dpi : int
        Resolution of the PNG figures.
    """

    criterion: str = "city"
    window_s: float = 1.0
    w_max_s: float = 1.0
    thresholds: tuple = (0.5, 1.0)
    theta_full: float = 1.0
    budgets: tuple = (1250, 2500, 5000)
    ads_budgets: tuple = (1250, 1500)
    terminal_budgets: tuple = (5000, 10000, 15000)
    t_max_terminals: int = 15000
    ref_terminals: int = 7
    ref_polar_fraction: float = 0.1
    planes_panels: tuple = (120, 240)
    spp_ref: int = 21
    altitude_ref_km: float = 1200.0
    station_map: bool = True
    snap_alphas: tuple = (-1.0, -0.5, 0.0, 0.25, 0.5, 0.8, 1.0, 1.25, 1.5, 2.0)
    dpi: int = 110


# --------------------------------------------------------------------------
# Envelope maths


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
        ``n_configs`` (configurations within B) and ``config_hash`` of the
        minimiser (ties: smaller budget, then hash).

    Notes
    -----
    O(n_budgets * n_rows).
    """
    rows = _budget_rows(df, budget_col).sort_values(["wait_s", "budget", "config_hash"], kind="mergesort")
    out = []
    for b in _budgets(df, budget_col, budgets):
        sub = rows[rows["budget"] <= b]
        if sub.empty:
            out.append({"budget": b, "wait_s": math.nan, "n_configs": 0, "config_hash": None})
            continue
        best = sub.iloc[0]
        out.append({"budget": b, "wait_s": float(best["wait_s"]), "n_configs": int(len(sub)),
                    "config_hash": best["config_hash"]})
    return pd.DataFrame(out, columns=["budget", "wait_s", "n_configs", "config_hash"])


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
        ``n_configs``, ``n_feasible`` and ``config_hash`` of the maximiser.
    """
    rows = _budget_rows(df, budget_col)
    rows = rows.sort_values(["strength", "budget", "config_hash"], ascending=[False, True, True], kind="mergesort")
    out = []
    for b in _budgets(df, budget_col, budgets):
        sub = rows[rows["budget"] <= b]
        feas = sub[(sub["wait_s"] <= w_max_s) & np.isfinite(sub["strength"])]
        if feas.empty:
            out.append({"budget": b, "strength": math.nan, "n_configs": int(len(sub)), "n_feasible": 0,
                        "config_hash": None})
            continue
        best = feas.iloc[0]
        out.append({"budget": b, "strength": float(best["strength"]), "n_configs": int(len(sub)),
                    "n_feasible": int(len(feas)), "config_hash": best["config_hash"]})
    return pd.DataFrame(out, columns=["budget", "strength", "n_configs", "n_feasible", "config_hash"])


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


# --------------------------------------------------------------------------
# Tables of envelopes


def _envelope_long(df, group_cols, budget_col, budgets, kind, w_max_s):
    """Envelope per group of ``group_cols`` (one row per group x budget)."""
    parts = []
    if df.empty:
        return pd.DataFrame()
    for key, sub in df.groupby(group_cols, sort=True):
        key = key if isinstance(key, tuple) else (key,)
        if kind == "wait":
            env = budget_envelope(sub, budget_col, budgets)
        else:
            env = latency_conditioned_strength(sub, budget_col, budgets, w_max_s)
        for c, v in zip(group_cols, key):
            env.insert(0, c, v)
        parts.append(env)
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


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
                rec.update({"strength": float(s[i]), "n_feasible": int(ok.sum()),
                            "config_hash": sub["config_hash"].iloc[i]})
            else:
                rec.update({"strength": math.nan, "n_feasible": 0, "config_hash": None})
        rows.append(rec)
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------
# Plot helpers


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _color(label, i):
    return _COLORS.get(label, f"C{i % 10}")


def _wait_axis(ax, waits_s):
    """Symmetric-log wait axis from 0 s (waits span 0 to hours; linear below 1 s).

    The top leaves room above the largest finite wait in ``waits_s`` (all
    panels' values when the panels share the axis) for the "never" markers.
    """
    w = np.asarray(waits_s, dtype=np.float64)
    w = w[np.isfinite(w)]
    top = max(10.0, float(w.max()) * 1.8) if w.size else 10.0
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set_ylim(0.0, top)
    ax.grid(alpha=0.3, which="both")


def _plot_curve(ax, x, y, label, color, steps=False):
    """Finite points as a line; +inf as triangles on the panel's top edge."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    fin = np.isfinite(y)
    if fin.any():
        ax.plot(x[fin], y[fin], marker="o", ms=3.5, lw=1.3, color=color, label=label,
                drawstyle="steps-post" if steps else "default")
    inf = np.isposinf(y)
    if inf.any():
        ax.scatter(x[inf], np.full(inf.sum(), 0.97), marker="^", s=22, color=color,
                   transform=ax.get_xaxis_transform(), clip_on=False,
                   label=None if fin.any() else f"{label} (never)")
        # Axes-fraction y: the x data limits must be told about these points.
        ax.update_datalim(np.column_stack([x[inf], np.zeros(inf.sum())]), updatey=False)
        ax.autoscale_view(scaley=False)


def _mark_empty(ax, text):
    """Say so in a panel that received no curve."""
    if not ax.lines and not ax.collections:
        ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", fontsize=8, color="0.4")


def _finish(ctx, fig, path, context):
    """Context line at the bottom, layout, PNG."""
    fig.text(0.5, 0.005, context, ha="center", va="bottom", fontsize=7, color="0.3")
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    fig.savefig(path, dpi=ctx.options.dpi)
    _plt().close(fig)


def _legend(axes):
    """One legend, on the first panel, with every curve of every panel."""
    axes = list(np.atleast_1d(axes).ravel())
    seen = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(label, handle)
    if seen:
        axes[0].legend(list(seen.values()), list(seen), fontsize=7, loc="best")


# --------------------------------------------------------------------------
# The report document


@dataclass
class _Doc:
    out: Path
    blocks: list = field(default_factory=list)
    n_fig: int = 0

    def h(self, level, text):
        self.blocks.append(("h", level, text))

    def p(self, text):
        self.blocks.append(("p", text))

    def missing(self, text):
        self.blocks.append(("p", f"*Not available:* {text}"))

    def fig(self, name, caption):
        self.n_fig += 1
        self.blocks.append(("fig", f"figures/{name}.png", f"Figure {self.n_fig}. {caption}", f"data/{name}.csv"))

    def table(self, header, rows, caption=""):
        self.blocks.append(("table", header, rows, caption))

    def markdown(self):
        lines = []
        for b in self.blocks:
            if b[0] == "h":
                lines += ["#" * b[1] + " " + b[2], ""]
            elif b[0] == "p":
                lines += [b[1], ""]
            elif b[0] == "fig":
                alt = b[2].split(".")[0]
                lines += [f"![{alt}]({b[1]})", "", f"{b[2]} Numbers: [{b[3]}]({b[3]}).", ""]
            elif b[0] == "table":
                if b[3]:
                    lines += [b[3], ""]
                lines.append("| " + " | ".join(b[1]) + " |")
                lines.append("|" + "|".join("---" for _ in b[1]) + "|")
                lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in b[2]]
                lines.append("")
        return "\n".join(lines)

    def html(self, title):
        e = html.escape
        parts = ["<!DOCTYPE html>", "<html><head><meta charset='utf-8'>", f"<title>{e(title)}</title>",
                 "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.4}"
                 "img{max-width:100%}table{border-collapse:collapse}td,th{border:1px solid #bbb;"
                 "padding:2px 8px;text-align:right}figcaption{font-size:0.9em;color:#333}</style>",
                 "</head><body>"]
        for b in self.blocks:
            if b[0] == "h":
                parts.append(f"<h{b[1]}>{e(b[2])}</h{b[1]}>")
            elif b[0] == "p":
                text = e(b[1])
                if text.startswith("*Not available:*"):
                    text = "<em>Not available:</em>" + text[len("*Not available:*"):]
                parts.append(f"<p>{text}</p>")
            elif b[0] == "fig":
                parts.append(f"<figure><img src='{e(b[1])}' alt='{e(b[2])}'><figcaption>{e(b[2])} "
                             f"Numbers: <a href='{e(b[3])}'>{e(b[3])}</a>.</figcaption></figure>")
            elif b[0] == "table":
                if b[3]:
                    parts.append(f"<p>{e(b[3])}</p>")
                parts.append("<table><tr>" + "".join(f"<th>{e(str(c))}</th>" for c in b[1]) + "</tr>")
                parts += ["<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in r) + "</tr>" for r in b[2]]
                parts.append("</table>")
        parts.append("</body></html>")
        return "\n".join(parts) + "\n"


class _Context:
    """What every figure's caption states: the sweep, horizon and configuration count."""

    def __init__(self, name, options):
        self.name = name
        self.options = options

    def line(self, df, extra=""):
        n = int(df["config_hash"].nunique()) if not df.empty else 0
        hz = sorted(set(np.asarray(df["time.horizon_s"], dtype=float).tolist())) if not df.empty else []
        if not hz:
            horizon = "horizon n/a"
        elif len(hz) == 1:
            horizon = f"horizon {hz[0]:g} s"
        else:
            horizon = f"horizons {hz[0]:g}-{hz[-1]:g} s"
        o = self.options
        text = f"sweep {self.name}; {horizon}; {n} configurations; criterion {o.criterion}, W = {o.window_s:g} s"
        return text + (f"; {extra}" if extra else "")


def _fmt_budget(b):
    return f"{b:g}"


def _section_header_note(doc, selection_text):
    doc.p(f"Selection: {selection_text}.")


def _theta_panels(doc, ctx, df, fam_col, families, budget_col, budgets, kind, name, title, ylabel,
                  budget_label):
    """Panels per budget: envelope value vs theta, one curve per family."""
    plt = _plt()
    o = ctx.options
    table = _envelope_long(df, [fam_col, "threshold"], budget_col, budgets, kind, o.w_max_s)
    value = "wait_s" if kind == "wait" else "strength"
    fig, axes = plt.subplots(1, len(budgets), figsize=(4.2 * len(budgets), 3.6), squeeze=False, sharey=True)
    for ax, b in zip(axes[0], budgets):
        for i, fam in enumerate(families):
            t = table[(table[fam_col] == fam) & np.isclose(table["budget"], b)] if not table.empty else table
            if t.empty or t["n_configs"].max() == 0:
                continue
            t = t.sort_values("threshold")
            _plot_curve(ax, t["threshold"], t[value], fam, _color(fam, i))
        ax.set_title(f"{budget_label} <= {_fmt_budget(b)}", fontsize=9)
        ax.set_xlabel("connectivity threshold theta")
        if kind == "wait":
            _wait_axis(ax, table[value] if not table.empty else [])
            _mark_empty(ax, "no configuration within this budget")
        else:
            ax.grid(alpha=0.3)
            _mark_empty(ax, f"no configuration within this budget\nmeets W_max = {o.w_max_s:g} s")
        ax.set_ylabel(ylabel)
    _legend(axes)
    fig.suptitle(title, fontsize=10)
    _finish(ctx, fig, doc.out / "figures" / f"{name}.png", ctx.line(df))
    table.to_csv(doc.out / "data" / f"{name}.csv", index=False)
    return table


def _budget_panels(doc, ctx, df, fam_col, families, budget_col, thresholds, name, title, xlabel,
                   mark_first=False):
    """Panels per theta: minimum mean wait vs budget, one curve per family."""
    plt = _plt()
    table = _envelope_long(df, [fam_col, "threshold"], budget_col, None, "wait", ctx.options.w_max_s)
    fig, axes = plt.subplots(1, len(thresholds), figsize=(4.6 * len(thresholds), 3.6), squeeze=False,
                             sharey=True)
    for ax, th in zip(axes[0], thresholds):
        for i, fam in enumerate(families):
            t = table[(table[fam_col] == fam) & np.isclose(table["threshold"], th)] if not table.empty else table
            if t.empty:
                continue
            t = t.sort_values("budget")
            color = _color(fam, i)
            _plot_curve(ax, t["budget"], t["wait_s"], fam, color, steps=True)
            fin = t[np.isfinite(t["wait_s"])]
            if mark_first and not fin.empty:
                ax.axvline(fin["budget"].iloc[0], color=color, ls=":", lw=0.9)
        ax.set_title(f"theta = {th:g}", fontsize=9)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("minimum mean forward wait (s)")
        _wait_axis(ax, table["wait_s"] if not table.empty else [])
        _mark_empty(ax, "no data")
    _legend(axes)
    fig.suptitle(title, fontsize=10)
    _finish(ctx, fig, doc.out / "figures" / f"{name}.png", ctx.line(df))
    table.to_csv(doc.out / "data" / f"{name}.csv", index=False)
    return table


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


# --------------------------------------------------------------------------
# Sections


def _section_ground(doc, ctx, base):
    o = ctx.options
    doc.h(2, "1. Ground-station geometry")
    sel = base[(base["service.policy"] == "mpc") & _eq(base, "service.terminals", o.ref_terminals)
               & _eq(base, "constellation.polar_fraction", o.ref_polar_fraction)] if not base.empty else base
    sel = _with_family(sel, "family", alpha_family, "ground.alpha")
    _section_header_note(doc, f"MPC, T = {o.ref_terminals}, ADS with f_polar = {o.ref_polar_fraction:g}; "
                              "families by lattice exponent alpha (-1, 0, > 0); best over every other swept key")
    fams = [f for f in ALPHA_FAMILIES if not sel.empty and (sel["family"] == f).any()]
    if len(fams) < 2:
        doc.missing("the sweep has fewer than two alpha families (-1, 0, > 0) at this selection.")
        return
    ths = _thresholds_present(sel, o.thresholds)
    if ths:
        _budget_panels(doc, ctx, sel, "family", fams, "n_satellites", ths, "ground_wait_vs_budget",
                       "minimum mean forward wait vs satellite budget", "satellite budget N_sat", mark_first=True)
        doc.fig("ground_wait_vs_budget",
                "Minimum mean forward wait vs satellite budget per ground geometry (envelope over N_sat <= B); "
                "dotted lines: the smallest budget at which the threshold is reached. " + ctx.line(sel) + ".")
    else:
        doc.missing(f"none of the thresholds {list(o.thresholds)} is in the results.")
    _theta_panels(doc, ctx, sel, "family", fams, "n_satellites", list(o.budgets), "wait",
                  "ground_wait_vs_theta", "minimum mean forward wait vs threshold at fixed satellite budgets",
                  "minimum mean forward wait (s)", "N_sat")
    doc.fig("ground_wait_vs_theta",
            "Minimum mean forward wait vs connectivity threshold at satellite budgets "
            f"{', '.join(_fmt_budget(b) for b in o.budgets)}. " + ctx.line(sel) + ".")
    _theta_panels(doc, ctx, sel, "family", fams, "n_satellites", list(o.budgets), "strength",
                  "ground_strength_vs_theta", f"latency-conditioned strength (W_max = {o.w_max_s:g} s)",
                  "best mean S (ebit/s)", "N_sat")
    doc.fig("ground_strength_vs_theta",
            f"Latency-conditioned active-link strength (best time-averaged S among configurations with mean "
            f"forward wait <= W_max = {o.w_max_s:g} s) vs threshold at satellite budgets <= "
            f"{', '.join(_fmt_budget(b) for b in o.budgets)}; gaps: no configuration meets the bound. "
            + ctx.line(sel) + ".")


def _section_constellation(doc, ctx, base):
    o = ctx.options
    doc.h(2, "2. Constellation structure: ADS vs single shell")
    sel = base[(base["service.policy"] == "mpc") & _eq(base, "service.terminals", o.ref_terminals)
               & (np.asarray(base["ground.alpha"], dtype=float) > 0)] if not base.empty else base
    sel = _with_family(sel, "family", shell_family, "constellation.polar_fraction")
    _section_header_note(doc, f"MPC, T = {o.ref_terminals}, anisotropic lattice (alpha > 0); ADS = any "
                              "f_polar > 0 (envelope), SS = f_polar 0")
    fams = [f for f in SHELL_FAMILIES if not sel.empty and (sel["family"] == f).any()]
    if len(fams) < 2:
        doc.missing("the sweep lacks ADS or single-shell (f_polar = 0) configurations at this selection.")
        return
    if _thresholds_present(sel, [o.theta_full]):
        _budget_panels(doc, ctx, sel, "family", fams, "n_satellites", [o.theta_full],
                       "constellation_wait_vs_budget", "minimum mean forward wait vs satellite budget",
                       "satellite budget N_sat")
        doc.fig("constellation_wait_vs_budget",
                f"ADS vs SS: minimum mean forward wait at theta = {o.theta_full:g} vs satellite budget. "
                + ctx.line(sel) + ".")
    else:
        doc.missing(f"threshold {o.theta_full:g} is not in the results.")
    _theta_panels(doc, ctx, sel, "family", fams, "n_satellites", list(o.ads_budgets), "wait",
                  "constellation_wait_vs_theta", "minimum mean forward wait vs threshold",
                  "minimum mean forward wait (s)", "N_sat")
    doc.fig("constellation_wait_vs_theta",
            f"ADS vs SS: minimum mean forward wait vs threshold at satellite budgets "
            f"{', '.join(_fmt_budget(b) for b in o.ads_budgets)}. " + ctx.line(sel) + ".")
    _theta_panels(doc, ctx, sel, "family", fams, "n_satellites", list(o.budgets), "strength",
                  "constellation_strength_vs_theta", f"latency-conditioned strength (W_max = {o.w_max_s:g} s)",
                  "best mean S (ebit/s)", "N_sat")
    doc.fig("constellation_strength_vs_theta",
            f"ADS vs SS: latency-conditioned strength (W_max = {o.w_max_s:g} s) vs threshold at satellite budgets "
            f"<= {', '.join(_fmt_budget(b) for b in o.budgets)}. " + ctx.line(sel) + ".")


def _section_service(doc, ctx, base):
    o = ctx.options
    doc.h(2, "3. Service capability: BPC vs MPC")
    aniso = base[(np.asarray(base["ground.alpha"], dtype=float) > 0)
                 & _eq(base, "constellation.polar_fraction", o.ref_polar_fraction)] if not base.empty else base
    sel = _with_family(aniso, "family", service_family, "service.policy", "service.terminals")
    _section_header_note(doc, f"anisotropic lattice (alpha > 0), ADS f_polar = {o.ref_polar_fraction:g}; "
                              "BPC = policy bpc with T = 2, MPC = envelope over T = 3..7")
    fams = [f for f in SERVICE_FAMILIES if not sel.empty and (sel["family"] == f).any()]
    if len(fams) < 2:
        doc.missing("the sweep lacks BPC (T = 2) or MPC (T = 3..7) configurations at this selection.")
    else:
        if _thresholds_present(sel, [o.theta_full]):
            _budget_panels(doc, ctx, sel, "family", fams, "n_satellites", [o.theta_full],
                           "service_wait_vs_budget", "minimum mean forward wait vs satellite budget",
                           "satellite budget N_sat")
            doc.fig("service_wait_vs_budget",
                    f"BPC vs MPC: minimum mean forward wait at theta = {o.theta_full:g} vs satellite budget. "
                    + ctx.line(sel) + ".")
            _budget_panels(doc, ctx, sel, "family", fams, "n_terminals", [o.theta_full],
                           "service_wait_vs_terminals", "minimum mean forward wait vs terminal budget",
                           "terminal budget N_sat x T")
            doc.fig("service_wait_vs_terminals",
                    f"BPC vs MPC: minimum mean forward wait at theta = {o.theta_full:g} vs terminal budget "
                    "N_sat x T (envelope over N_sat x T <= B). " + ctx.line(sel) + ".")
        else:
            doc.missing(f"threshold {o.theta_full:g} is not in the results.")
        _theta_panels(doc, ctx, sel, "family", fams, "n_satellites", list(o.budgets), "wait",
                      "service_wait_vs_theta_satellites", "minimum mean forward wait vs threshold",
                      "minimum mean forward wait (s)", "N_sat")
        doc.fig("service_wait_vs_theta_satellites",
                f"BPC vs MPC: minimum mean forward wait vs threshold at satellite budgets "
                f"{', '.join(_fmt_budget(b) for b in o.budgets)}. " + ctx.line(sel) + ".")
        _theta_panels(doc, ctx, sel, "family", fams, "n_terminals", list(o.terminal_budgets), "wait",
                      "service_wait_vs_theta_terminals", "minimum mean forward wait vs threshold",
                      "minimum mean forward wait (s)", "N_sat x T")
        doc.fig("service_wait_vs_theta_terminals",
                f"BPC vs MPC: minimum mean forward wait vs threshold at terminal budgets "
                f"{', '.join(_fmt_budget(b) for b in o.terminal_budgets)}. " + ctx.line(sel) + ".")
        _theta_panels(doc, ctx, sel, "family", fams, "n_terminals", list(o.terminal_budgets), "strength",
                      "service_strength_vs_theta", f"latency-conditioned strength (W_max = {o.w_max_s:g} s)",
                      "best mean S (ebit/s)", "N_sat x T")
        doc.fig("service_strength_vs_theta",
                f"BPC vs MPC: latency-conditioned strength (W_max = {o.w_max_s:g} s) vs threshold at terminal "
                f"budgets <= {', '.join(_fmt_budget(b) for b in o.terminal_budgets)}. " + ctx.line(sel) + ".")
    _section_wait_vs_t(doc, ctx, base)


def _section_wait_vs_t(doc, ctx, base):
    o = ctx.options
    plt = _plt()
    if base.empty:
        doc.missing("no results for the wait-vs-T figure.")
        return
    # T = 2 is one edge per satellite under either policy; T >= 3 is the MPC ring.
    m = (_eq(base, "constellation.polar_fraction", o.ref_polar_fraction)
         & (_eq(base, "service.policy", "mpc") | _eq(base, "service.terminals", 2))
         & (np.asarray(base["n_terminals"], dtype=float) <= o.t_max_terminals)
         & _eq(base, "threshold", o.theta_full))
    sel = _with_family(base[m], "family", alpha_family, "ground.alpha")
    if sel.empty or sel["service.terminals"].nunique() < 2:
        doc.missing(f"the wait-vs-T figure needs several T values with N_sat x T <= {o.t_max_terminals} "
                    f"at theta = {o.theta_full:g}.")
        return
    table = _best_per(sel, ["family", "service.terminals"], "wait", o.w_max_s)
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for i, fam in enumerate(ALPHA_FAMILIES):
        t = table[table["family"] == fam].sort_values("service.terminals")
        if not t.empty:
            _plot_curve(ax, t["service.terminals"], t["wait_s"], fam, _color(fam, i))
    ax.set_xlabel("terminals per satellite T")
    ax.xaxis.set_major_locator(_plt().MaxNLocator(integer=True))
    ax.set_ylabel("minimum mean forward wait (s)")
    _wait_axis(ax, table["wait_s"])
    _legend(ax)
    ax.set_title(f"theta = {o.theta_full:g}, N_sat x T <= {o.t_max_terminals}", fontsize=9)
    _finish(ctx, fig, doc.out / "figures" / "service_wait_vs_T.png", ctx.line(sel))
    table.to_csv(doc.out / "data" / "service_wait_vs_T.csv", index=False)
    doc.fig("service_wait_vs_T",
            f"Minimum mean forward wait at theta = {o.theta_full:g} vs terminals per satellite T under a terminal "
            f"budget N_sat x T <= {o.t_max_terminals}, per ground geometry (f_polar = {o.ref_polar_fraction:g}; "
            "T = 2 under either policy, T >= 3 MPC). " + ctx.line(sel) + ".")


def _section_secondary(doc, ctx, base):
    o = ctx.options
    plt = _plt()
    doc.h(2, "4. Secondary parameters: altitude, planes, satellites per plane")
    sel = base[(base["service.policy"] == "mpc") & _eq(base, "service.terminals", o.ref_terminals)
               & _eq(base, "constellation.polar_fraction", o.ref_polar_fraction)
               & (np.asarray(base["ground.alpha"], dtype=float) > 0)] if not base.empty else base
    _section_header_note(doc, f"MPC, T = {o.ref_terminals}, ADS f_polar = {o.ref_polar_fraction:g}, "
                              "anisotropic lattice (alpha > 0, best over alpha)")
    if sel.empty or "constellation.altitude_km" not in sel or sel["constellation.altitude_km"].nunique() < 2:
        doc.missing("the sweep has fewer than two altitudes at this selection.")
        return
    ths = _thresholds_present(sel, o.thresholds)
    if not ths:
        doc.missing(f"none of the thresholds {list(o.thresholds)} is in the results.")
        return
    alts = sorted(set(sel["constellation.altitude_km"].astype(float)))
    cmap = plt.get_cmap("coolwarm")

    def alt_color(h):
        return cmap((h - alts[0]) / max(alts[-1] - alts[0], 1e-9))

    # (a) wait vs budget per altitude, panels by plane count and theta.
    planes = [p for p in o.planes_panels if _eq(sel, "constellation.planes", p).any()]
    if planes:
        rows = []
        fig, axes = plt.subplots(len(planes), len(ths), figsize=(4.4 * len(ths), 3.3 * len(planes)), squeeze=False)
        for r, P in enumerate(planes):
            sp = sel[_eq(sel, "constellation.planes", P)]
            env = _envelope_long(sp, ["constellation.altitude_km", "threshold"], "n_satellites", None, "wait",
                                 o.w_max_s)
            env.insert(0, "constellation.planes", P)
            rows.append(env)
            for c, th in enumerate(ths):
                ax = axes[r][c]
                for h in alts:
                    t = env[np.isclose(env["constellation.altitude_km"], h) & np.isclose(env["threshold"], th)]
                    if not t.empty:
                        _plot_curve(ax, t["budget"], t["wait_s"], f"{h:g} km", alt_color(h), steps=True)
                ax.set_title(f"{P} planes, theta = {th:g}", fontsize=9)
                ax.set_xlabel("satellite budget N_sat")
                ax.set_ylabel("minimum mean forward wait (s)")
                _wait_axis(ax, env[np.isclose(env["threshold"], th)]["wait_s"])
                _mark_empty(ax, "no data")
        _legend(axes)
        used = sel[np.isin(np.asarray(sel["constellation.planes"]), planes)]
        _finish(ctx, fig, doc.out / "figures" / "secondary_wait_vs_budget.png", ctx.line(used))
        pd.concat(rows, ignore_index=True).to_csv(doc.out / "data" / "secondary_wait_vs_budget.csv", index=False)
        doc.fig("secondary_wait_vs_budget",
                f"Minimum mean forward wait vs satellite budget per altitude, for {', '.join(map(str, planes))} "
                "orbital planes (envelope over satellites per plane). " + ctx.line(used) + ".")
    else:
        doc.missing(f"no configurations with {list(o.planes_panels)} planes.")

    # (b) wait and strength vs planes at S = spp_ref, per altitude.
    sp = sel[_eq(sel, "constellation.sats_per_plane", o.spp_ref)]
    _vs_planes(doc, ctx, sp, "constellation.altitude_km", alts, lambda h: f"{h:g} km", alt_color, ths,
               "secondary_vs_planes_altitude",
               f"Mean forward wait (top) and latency-conditioned strength (bottom, W_max = {o.w_max_s:g} s) vs "
               f"number of orbital planes per altitude at S = {o.spp_ref} satellites per plane",
               f"no configurations with {o.spp_ref} satellites per plane over several plane counts.")
    # (c) vs planes per S at the reference altitude.
    sh = sel[_eq(sel, "constellation.altitude_km", o.altitude_ref_km)]
    spps = sorted(set(sh["constellation.sats_per_plane"].astype(int))) if not sh.empty else []
    cm2 = plt.get_cmap("viridis")

    def spp_color(s):
        return cm2((s - spps[0]) / max(spps[-1] - spps[0], 1e-9) * 0.9) if spps else "k"

    _vs_planes(doc, ctx, sh, "constellation.sats_per_plane", spps, lambda s: f"S = {int(s)}", spp_color, ths,
               "secondary_vs_planes_spp",
               f"Mean forward wait (top) and latency-conditioned strength (bottom, W_max = {o.w_max_s:g} s) vs "
               f"number of orbital planes per satellites-per-plane S at h = {o.altitude_ref_km:g} km",
               f"no configurations at {o.altitude_ref_km:g} km over several plane counts.")


def _vs_planes(doc, ctx, df, curve_col, curves, label, color, ths, name, caption, missing):
    o = ctx.options
    plt = _plt()
    if df.empty or df["constellation.planes"].nunique() < 2:
        doc.missing(missing)
        return
    wait = _best_per(df, [curve_col, "constellation.planes", "threshold"], "wait", o.w_max_s)
    strength = _best_per(df, [curve_col, "constellation.planes", "threshold"], "strength", o.w_max_s)
    fig, axes = plt.subplots(2, len(ths), figsize=(4.4 * len(ths), 6.4), squeeze=False)
    for c, th in enumerate(ths):
        for v in curves:
            tw = wait[np.isclose(wait[curve_col].astype(float), v) & np.isclose(wait["threshold"], th)]
            ts = strength[np.isclose(strength[curve_col].astype(float), v) & np.isclose(strength["threshold"], th)]
            if not tw.empty:
                tw = tw.sort_values("constellation.planes")
                _plot_curve(axes[0][c], tw["constellation.planes"], tw["wait_s"], label(v), color(v))
            if not ts.empty:
                ts = ts.sort_values("constellation.planes")
                _plot_curve(axes[1][c], ts["constellation.planes"], ts["strength"], label(v), color(v))
        axes[0][c].set_title(f"theta = {th:g}", fontsize=9)
        axes[0][c].set_ylabel("minimum mean forward wait (s)")
        _wait_axis(axes[0][c], wait[np.isclose(wait["threshold"], th)]["wait_s"])
        axes[1][c].set_ylabel(f"best mean S, wait <= {o.w_max_s:g} s (ebit/s)")
        axes[1][c].grid(alpha=0.3)
        axes[1][c].set_xlim(axes[0][c].get_xlim())
        _mark_empty(axes[0][c], "no data")
        _mark_empty(axes[1][c], f"no configuration meets W_max = {o.w_max_s:g} s")
        for r in (0, 1):
            axes[r][c].set_xlabel("orbital planes P")
    _legend(axes)
    _finish(ctx, fig, doc.out / "figures" / f"{name}.png", ctx.line(df))
    table = pd.merge(wait, strength, on=[curve_col, "constellation.planes", "threshold"], how="outer",
                     suffixes=("_wait", "_strength"))
    table.to_csv(doc.out / "data" / f"{name}.csv", index=False)
    doc.fig(name, caption + ". " + ctx.line(df) + ".")


def _lattice_params(series):
    """The most common lattice parameters of the results (default: the config defaults)."""
    g = dict(DEFAULTS["ground"])
    if series.empty:
        return g
    for key in ("d_eq_km", "row_spacing_deg", "min_spacing_km", "snap_radius_km"):
        col = f"ground.{key}"
        if col in series:
            g[key] = float(series[col].mode().iloc[0])
    return g


def _section_lattice(doc, ctx, series):
    o = ctx.options
    plt = _plt()
    doc.h(2, "5. Ground-station lattice")
    g = _lattice_params(series)
    alphas = np.round(np.arange(-1.0, 2.0 + 1e-9, 0.05), 2)
    raw = [int(lattice_points(a, g["d_eq_km"], g["row_spacing_deg"], g["min_spacing_km"])[0].size) for a in alphas]
    snapped = pd.DataFrame(columns=["ground.alpha", "n_stations"])
    if not series.empty and "ground.land" in series:
        m = _eq(series, "ground.land", "snap")
        for key in ("d_eq_km", "row_spacing_deg", "min_spacing_km", "snap_radius_km"):
            m &= _eq(series, f"ground.{key}", g[key])
        if "ground.regions" in series:
            m &= _eq(series, "ground.regions", "null")
        snapped = (series[m].groupby("ground.alpha", as_index=False)["n_stations"].first()
                   .sort_values("ground.alpha"))
    computed = _snapped_counts(o.snap_alphas, g)
    fig, ax = plt.subplots(figsize=(6, 3.8))
    ax.axvspan(0.5, 1.5, color="0.9", label="anisotropic design range 0.5-1.5")
    ax.plot(alphas, raw, color="0.4", lw=1.2, label="lattice points (before land handling)")
    if not computed.empty:
        ax.plot(computed["alpha"], computed["land_stations"], "-", color="black", lw=1.2,
                label=f"land stations (snap {g['snap_radius_km']:g} km)")
    if not snapped.empty:
        ax.plot(snapped["ground.alpha"], snapped["n_stations"], "o", color="tab:red", ms=5, mfc="none",
                label="land stations of the sweep's configurations")
    ax.set_xlabel("anisotropy exponent alpha")
    ax.set_ylabel("number of ground stations")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    ctx_text = (f"sweep {ctx.name}; d_eq {g['d_eq_km']:g} km, rows {g['row_spacing_deg']:g} deg, "
                f"floor {g['min_spacing_km']:g} km; {len(snapped)} snapped lattices in the results")
    _finish(ctx, fig, doc.out / "figures" / "lattice_station_count.png", ctx_text)
    out = pd.DataFrame({"alpha": alphas, "lattice_points": raw})
    if not computed.empty:
        out = out.merge(computed, on="alpha", how="outer")
    if not snapped.empty:
        out = out.merge(snapped.rename(columns={"ground.alpha": "alpha", "n_stations": "sweep_land_stations"}),
                        on="alpha", how="outer")
    out.sort_values("alpha").to_csv(doc.out / "data" / "lattice_station_count.csv", index=False)
    doc.fig("lattice_station_count",
            "Ground stations vs alpha: lattice points and land stations after snapping (MODEL.md s3; computed "
            f"for alpha in {', '.join(f'{a:g}' for a in o.snap_alphas) or 'none'}), and the land-station "
            "counts of the sweep's configurations. " + ctx_text + ".")

    lat = np.linspace(-89.0, 89.0, 179)
    al = np.linspace(-1.0, 2.0, 61)
    dens = al[:, None] * np.log2(np.cos(np.radians(lat)))[None, :]
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    im = ax.pcolormesh(lat, al, dens, cmap="RdBu_r", vmin=-6, vmax=6, shading="auto")
    ax.contour(lat, al, dens, levels=[-4, -2, -1, 0, 1, 2, 4], colors="k", linewidths=0.4)
    fig.colorbar(im, ax=ax, label="log2 relative East-West density")
    ax.set_xlabel("latitude (deg)")
    ax.set_ylabel("alpha")
    _finish(ctx, fig, doc.out / "figures" / "lattice_density.png",
            "rho(lat, alpha) = cos(lat)**alpha relative to the equator (MODEL.md s3), before the 50 km floor")
    pd.DataFrame(dens, index=pd.Index(al, name="alpha"), columns=[f"{x:g}" for x in lat]).to_csv(
        doc.out / "data" / "lattice_density.csv")
    doc.fig("lattice_density", "Relative East-West station density log2(cos(lat)**alpha), normalised to the "
                               "equator, vs latitude and alpha (analytic, before the minimum-spacing floor; "
                               "no simulation behind it).")
    if o.station_map:
        _station_map(doc, ctx, series)


def _snapped_counts(alphas, g):
    """Land-snapped station counts for the given exponents and lattice parameters."""
    rows = []
    for a in alphas:
        st = build_stations(alpha=float(a), d_eq_km=g["d_eq_km"], row_spacing_deg=g["row_spacing_deg"],
                            min_spacing_km=g["min_spacing_km"], land="snap", snap_radius_km=g["snap_radius_km"])
        rows.append({"alpha": float(a), "land_stations": st.n})
    return pd.DataFrame(rows, columns=["alpha", "land_stations"])


def _station_map(doc, ctx, series):
    if series.empty:
        g = dict(DEFAULTS["ground"])
        cities_path = find_data_file(DEFAULTS["traffic"]["cities"])
        source = "the default lattice (no configuration in the results)"
    else:
        i = int(np.argmin(np.abs(np.asarray(series["ground.alpha"], dtype=float) - 0.8)))
        row = series.iloc[i]
        g = {k: row[f"ground.{k}"] for k in DEFAULTS["ground"] if f"ground.{k}" in row}
        g["regions"] = json.loads(g["regions"]) if isinstance(g.get("regions"), str) else None
        cities_path = Path(str(row.get("traffic.cities_path", "")))
        if not cities_path.is_file():
            cities_path = find_data_file(str(row.get("traffic.cities", DEFAULTS["traffic"]["cities"])))
        source = f"sweep {ctx.name}, configuration {row['config_hash']} (the lattice with alpha nearest 0.8)"
    stations = build_stations(alpha=float(g["alpha"]), d_eq_km=float(g["d_eq_km"]),
                              row_spacing_deg=float(g["row_spacing_deg"]),
                              min_spacing_km=float(g["min_spacing_km"]), land=str(g["land"]),
                              snap_radius_km=float(g["snap_radius_km"]), regions=g.get("regions"))
    cities = load_cities(cities_path)
    city_station = map_cities_to_stations(cities, stations)
    title = (f"alpha = {float(g['alpha']):g}, d_eq = {float(g['d_eq_km']):g} km, land {g['land']}: "
             f"{stations.n} stations, {len(cities.lat_deg)} cities")
    plot_station_map(stations, cities, city_station, doc.out / "figures" / "lattice_station_map.png", title=title)
    pd.DataFrame(stations.to_records()).to_csv(doc.out / "data" / "lattice_station_map.csv", index=False)
    doc.fig("lattice_station_map", f"Ground stations and the traffic matrix ({title}); each city is joined to "
                                   f"its station. Source: {source}.")


def _fmt(v, spec=".3g"):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, spec)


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


def _section_autocorr(doc, ctx, waits, series):
    o = ctx.options
    doc.h(2, "6. Autocorrelation")
    by_th, ts = autocorrelation_tables(waits, series, o.criterion, o.window_s)
    by_th.to_csv(doc.out / "data" / "autocorr_waits.csv", index=False)
    ts.to_csv(doc.out / "data" / "autocorr_timeseries.csv", index=False)
    if by_th.empty:
        doc.missing(f"no {o.criterion} waits at W = {o.window_s:g} s.")
    else:
        doc.table(["threshold", "configs", "tau_int (events)", "N_eff", "p10 / p50 / p90 down run (s)"],
                  [[f"{r.threshold:g}", r.configs,
                    f"{_fmt(r.tau_int_mean_events)} +- {_fmt(r.tau_int_std_events, '.2g')}",
                    f"{r.n_eff_min:.0f}-{r.n_eff_max:.0f}",
                    f"{_fmt(r.p10_s, '.1f')} / {_fmt(r.p50_s, '.1f')} / {_fmt(r.p90_s, '.1f')}"]
                   for r in by_th.itertuples()],
                  caption=f"Down-run durations ({o.criterion} criterion, W = {o.window_s:g} s): IPS tau_int of the "
                          "event sequence (mean +- std over configurations with >= 2 runs), N_eff range (0: fewer "
                          "than 2 runs), and the medians over configurations of the p10/p50/p90 durations. "
                          f"{ctx.line(select_waits(waits, o.criterion, o.window_s))}. "
                          "Numbers: data/autocorr_waits.csv.")
    if ts.empty:
        doc.missing("no series statistics.")
    else:
        doc.table(["metric", "configs", "tau_int (s)", "N_eff"],
                  [[r.metric, r.configs, f"{_fmt(r.tau_int_mean_s)} +- {_fmt(r.tau_int_std_s, '.2g')}",
                    f"{_fmt(r.n_eff_min, '.0f')}-{_fmt(r.n_eff_max, '.0f')}"] for r in ts.itertuples()],
                  caption="Per-second series: tau_int in seconds (mean +- std over configurations) and N_eff = "
                          f"N / (2 tau_int) range. {ctx.line(series)}. Numbers: data/autocorr_timeseries.csv.")


def _section_overview(doc, ctx, res):
    o = ctx.options
    waits, series, errors, man = res["waits"], res["series"], res["errors"], res["manifest"]
    doc.p(f"Sweep **{ctx.name}**" + (f": {man['description']}" if man.get("description") else "") + ".")
    n = int(series["config_hash"].nunique()) if not series.empty else 0
    text = f"{n} configurations with results"
    if man.get("n_points"):
        text += f" out of {man['n_points']} in the sweep file"
    text += f"; {len(errors)} failed." if not errors.empty else "; none failed."
    doc.p(text)
    if not series.empty:
        hz = sorted(set(series["time.horizon_s"].astype(float)))
        sats = series["n_satellites"].astype(int)
        doc.p(f"Horizons: {', '.join(f'{h:g} s' for h in hz)}; satellite budgets {sats.min()}-{sats.max()}; "
              f"thresholds: {', '.join(f'{t:g}' for t in sorted(set(waits['threshold'])))}; "
              f"windows: {', '.join(f'{w:g} s' for w in sorted(set(waits['window_s'])))}." if not waits.empty else "")
    doc.p(f"Figures use the {o.criterion} criterion (city-pair fraction) with window W = {o.window_s:g} s unless "
          f"stated; latency-conditioned strength uses W_max = {o.w_max_s:g} s. Wait = mean forward wait "
          "(MODEL.md s8); budget envelope = minimum over configurations within the budget (MODEL.md s10). A "
          "configuration that never reaches the threshold counts as an infinite wait (triangles on a panel's top "
          "edge) and never meets a latency bound.")
    if man.get("blocks"):
        doc.table(["block", "configurations"], [[k, v] for k, v in man["blocks"].items()],
                  caption="Blocks of the sweep file (a configuration in several blocks counts in each).")
    if not errors.empty:
        doc.table(["config hash", "error"],
                  [[r["config_hash"], str(r.get("error", ""))[:160]] for _, r in errors.head(20).iterrows()],
                  caption="Failed configurations (first 20; all in results/errors).")


def write_report(results, out_dir, options=None):
    """Write the sweep report: ``report.md``, ``report.html``, ``figures/*.png``, ``data/*.csv``.

    Parameters
    ----------
    results : str or Path or dict
        A sweep output directory, or the dict of
        :func:`satqnet_core.sweep.read_results`.
    out_dir : str or Path
        Report folder (created).
    options : ReportOptions, optional

    Returns
    -------
    Path
        The ``report.md`` path.
    """
    options = options or ReportOptions()
    res = results if isinstance(results, dict) else read_results(results)
    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    (out / "data").mkdir(parents=True, exist_ok=True)
    name = res.get("manifest", {}).get("name") or (Path(results).name if not isinstance(results, dict) else "sweep")
    ctx = _Context(name, options)
    doc = _Doc(out)
    doc.h(1, f"satqnet sweep report: {name}")
    _section_overview(doc, ctx, res)
    waits, series = res["waits"], res["series"]
    base = select_waits(waits, options.criterion, options.window_s)
    if not waits.empty and base.empty:
        doc.missing(f"no {options.criterion} waits at W = {options.window_s:g} s in the results "
                    f"(windows present: {sorted(set(waits['window_s']))}).")
    _section_ground(doc, ctx, base)
    _section_constellation(doc, ctx, base)
    _section_service(doc, ctx, base)
    _section_secondary(doc, ctx, base)
    _section_lattice(doc, ctx, series)
    _section_autocorr(doc, ctx, waits, series)
    md = out / "report.md"
    md.write_text(doc.markdown())
    (out / "report.html").write_text(doc.html(f"satqnet sweep report: {name}"))
    return md
