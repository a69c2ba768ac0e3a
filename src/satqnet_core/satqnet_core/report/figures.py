"""Figure helpers of the report: matplotlib (Agg) panels over envelope tables.

A panel figure computes its table (:mod:`.envelopes`), draws it, writes the
PNG under ``figures/`` and the same numbers as CSV under ``data/``, and
returns the table. Infinite waits are drawn as triangles on a panel's top
edge, missing envelopes as gaps.
"""

import textwrap

import numpy as np
import pandas as pd

from .envelopes import ALPHA_FAMILIES, SERVICE_FAMILIES, SHELL_FAMILIES, _best_per, _envelope_long

# Paper colours: anisotropic black, uniform blue, longitudinal red; ADS purple, SS orange.
_COLORS = {
    ALPHA_FAMILIES[0]: "tab:red", ALPHA_FAMILIES[1]: "tab:blue", ALPHA_FAMILIES[2]: "black",
    SHELL_FAMILIES[0]: "tab:purple", SHELL_FAMILIES[1]: "tab:orange",
    SERVICE_FAMILIES[0]: "tab:orange", SERVICE_FAMILIES[1]: "tab:purple",
}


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


_MARKERS = ("o", "s", "D", "v", "P", "X", "<", ">", "h", "*")
_LINESTYLES = ("-", "--", "-.", ":")


def _style(i):
    """Marker and line style of the i-th series of a panel (so series differ beyond colour)."""
    return _MARKERS[i % len(_MARKERS)], _LINESTYLES[(i // 2) % len(_LINESTYLES)] if i else "-"


def _plot_curve(ax, x, y, label, color, steps=False, i=0, se=None):
    """Finite points as a line (+-1 SE band when ``se`` is given); +inf as triangles on the top edge.

    ``i`` picks the series' marker and line style (:func:`_style`).
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    marker, ls = _style(i)
    fin = np.isfinite(y)
    if fin.any():
        ax.plot(x[fin], y[fin], marker=marker, ms=3.5, lw=1.3, ls=ls, color=color, label=label,
                drawstyle="steps-post" if steps else "default")
        if se is not None:
            e = np.asarray(se, dtype=np.float64)
            ok = fin & np.isfinite(e)
            if ok.any():
                ax.fill_between(x[ok], (y - e)[ok], (y + e)[ok], color=color, alpha=0.18, lw=0,
                                step="post" if steps else None)
                ax._satqnet_se = True
    inf = np.isposinf(y)
    if inf.any():
        ax.scatter(x[inf], np.full(inf.sum(), 0.97), marker="^", s=22, color=color,
                   transform=ax.get_xaxis_transform(), clip_on=False,
                   label=None if fin.any() else f"{label} (never)")
        ax._satqnet_never = True
        # Axes-fraction y: the x data limits must be told about these points.
        ax.update_datalim(np.column_stack([x[inf], np.zeros(inf.sum())]), updatey=False)
        ax.autoscale_view(scaley=False)


def _mark_empty(ax, text):
    """Say so in a panel that received no curve."""
    if not ax.lines and not ax.collections:
        ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", fontsize=8, color="0.4")


def _finish(ctx, fig, path, context):
    """Context line(s) at the bottom (wrapped to the figure's width), layout, PNG."""
    lines = textwrap.wrap(context, width=max(60, int(fig.get_figwidth() * 19))) or [""]
    fig.text(0.5, 0.005, "\n".join(lines), ha="center", va="bottom", fontsize=7, color="0.3")
    bottom = min(0.3, (0.12 + 0.11 * len(lines)) / fig.get_figheight())
    fig.tight_layout(rect=(0, bottom, 1, 1))
    fig.savefig(path, dpi=ctx.options.dpi)
    _plt().close(fig)


def _legend(axes):
    """One legend, on the first panel, with every curve of every panel.

    It also explains the "never" triangles and the +-1 SE bands when any
    panel shows them.
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    axes = list(np.atleast_1d(axes).ravel())
    seen = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(label, handle)
    if any(getattr(ax, "_satqnet_never", False) for ax in axes):
        seen["never reaches theta (triangle on the top edge)"] = Line2D(
            [], [], ls="none", marker="^", color="0.35", ms=5)
    if any(getattr(ax, "_satqnet_se", False) for ax in axes):
        seen["+-1 SE of the plotted configuration"] = Patch(color="0.5", alpha=0.25)
    if seen:
        axes[0].legend(list(seen.values()), list(seen), fontsize=7, loc="best")


def _fmt_budget(b):
    return f"{b:g}"


def _theta_panels(doc, ctx, df, fam_col, families, budget_col, budgets, kind, name, title, ylabel,
                  budget_label, grid=""):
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
            se = t["strength_se"] if kind != "wait" and "strength_se" in t else None
            _plot_curve(ax, t["threshold"], t[value], fam, _color(fam, i), i=i, se=se)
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
    _finish(ctx, fig, doc.out / "figures" / f"{name}.png", ctx.line(df, grid))
    table.to_csv(doc.out / "data" / f"{name}.csv", index=False)
    return table


def _budget_panels(doc, ctx, df, fam_col, families, budget_col, thresholds, name, title, xlabel,
                   mark_first=False, grid=""):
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
            _plot_curve(ax, t["budget"], t["wait_s"], fam, color, steps=True, i=i,
                        se=t["wait_se_s"] if "wait_se_s" in t else None)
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
    _finish(ctx, fig, doc.out / "figures" / f"{name}.png", ctx.line(df, grid))
    table.to_csv(doc.out / "data" / f"{name}.csv", index=False)
    return table


def _vs_planes(doc, ctx, df, curve_col, curves, label, color, ths, name, caption, missing, grid=""):
    o = ctx.options
    plt = _plt()
    if df.empty or df["constellation.planes"].nunique() < 2:
        doc.missing(missing)
        return
    wait = _best_per(df, [curve_col, "constellation.planes", "threshold"], "wait", o.w_max_s)
    strength = _best_per(df, [curve_col, "constellation.planes", "threshold"], "strength", o.w_max_s)
    fig, axes = plt.subplots(2, len(ths), figsize=(4.4 * len(ths), 6.4), squeeze=False)
    for c, th in enumerate(ths):
        for i, v in enumerate(curves):
            tw = wait[np.isclose(wait[curve_col].astype(float), v) & np.isclose(wait["threshold"], th)]
            ts = strength[np.isclose(strength[curve_col].astype(float), v) & np.isclose(strength["threshold"], th)]
            if not tw.empty:
                tw = tw.sort_values("constellation.planes")
                _plot_curve(axes[0][c], tw["constellation.planes"], tw["wait_s"], label(v), color(v), i=i)
            if not ts.empty:
                ts = ts.sort_values("constellation.planes")
                _plot_curve(axes[1][c], ts["constellation.planes"], ts["strength"], label(v), color(v), i=i,
                            se=ts["strength_se"] if "strength_se" in ts else None)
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
    _finish(ctx, fig, doc.out / "figures" / f"{name}.png", ctx.line(df, grid))
    table = pd.merge(wait, strength, on=[curve_col, "constellation.planes", "threshold"], how="outer",
                     suffixes=("_wait", "_strength"))
    table.to_csv(doc.out / "data" / f"{name}.csv", index=False)
    doc.fig(name, caption + ". " + ctx.line(df, grid) + ".")
