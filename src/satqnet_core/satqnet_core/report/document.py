"""The report as a whole: its options, the Markdown/HTML document and :func:`write_report`."""

import html
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import DEFAULTS
from ..sweep import read_results
from .envelopes import select_waits
from .sections import (
    _section_autocorr,
    _section_constellation,
    _section_ground,
    _section_lattice,
    _section_overview,
    _section_secondary,
    _section_service,
    _section_stranded,
)

__all__ = ["ReportOptions", "write_report"]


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
    fine_theta_min : float
        Lowest threshold of the fine-step ADS-vs-SS figure (theta in
        [fine_theta_min, 1]).
    stranded_top : int
        Cities named per family in the stranded-city table.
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
    fine_theta_min: float = 0.9
    stranded_top: int = 5
    dpi: int = 110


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

    def __init__(self, name, options, main_cities=None, all_cities_base=None):
        self.name = name
        self.options = options
        # the city list of the main figures (the most common one) and every row at all city lists
        self.main_cities = main_cities
        self.all_cities_base = all_cities_base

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


def write_report(results, out_dir, options=None):
    """Write the sweep report: ``report.md``, ``report.html``, ``figures/*.png``, ``data/*.csv``.

    Parameters
    ----------
    results : str or Path or dict
        A sweep output directory, or the dict of
        :func:`satqnet_core.sweep.read_results`.
    out_dir : str or Path
        Report folder (created). Its ``figures/`` and ``data/`` are the
        report's own: PNG and CSV files an earlier report left there are
        removed, so nothing stale sits beside the new report.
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
    # a figure or table of an earlier report that this one does not make must not linger beside it
    for old in [*(out / "figures").glob("*.png"), *(out / "data").glob("*.csv")]:
        old.unlink()
    name = res.get("manifest", {}).get("name") or (Path(results).name if not isinstance(results, dict) else "sweep")
    waits, series = res["waits"], res["series"]
    base_all = select_waits(waits, options.criterion, options.window_s)
    main_cities = None
    if not series.empty and "traffic.cities" in series:
        # the shipped city list when present, else the most common one
        lists = series["traffic.cities"].astype(str).value_counts().sort_index()
        default = str(DEFAULTS["traffic"]["cities"])
        main_cities = default if default in lists.index else str(
            lists.sort_values(ascending=False, kind="mergesort").index[0])
    ctx = _Context(name, options, main_cities, base_all)
    doc = _Doc(out)
    doc.h(1, f"satqnet sweep report: {name}")
    _section_overview(doc, ctx, res)
    base = base_all
    if main_cities is not None and not base.empty and "traffic.cities" in base:
        base = base[base["traffic.cities"].astype(str) == main_cities]
        if len(base) < len(base_all):
            doc.p(f"Every figure uses the city list {main_cities} (the shipped one, else the most common) except the "
                  "fine-threshold ADS-vs-SS figure, which compares the city lists.")
    if not waits.empty and base.empty:
        doc.missing(f"no {options.criterion} waits at W = {options.window_s:g} s in the results "
                    f"(windows present: {sorted(set(waits['window_s']))}).")
    _section_ground(doc, ctx, base)
    _section_constellation(doc, ctx, base)
    _section_stranded(doc, ctx, series)
    _section_service(doc, ctx, base)
    _section_secondary(doc, ctx, base)
    _section_lattice(doc, ctx, series)
    _section_autocorr(doc, ctx, waits, series)
    md = out / "report.md"
    md.write_text(doc.markdown())
    (out / "report.html").write_text(doc.html(f"satqnet sweep report: {name}"))
    return md
