"""The report's sections: what each selects from the results and which figures it draws.

Each ``_section_*`` adds headings, text, figures and tables to the document
for one part of the paper's results (ground geometry, constellation
structure, service policy, secondary parameters, the lattice,
autocorrelation); a section whose selection is empty says so instead.
"""

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from ..config import DEFAULTS, find_data_file
from ..errors import ConfigError
from ..ground import build_stations, lattice_points
from ..plots import plot_station_map
from ..traffic import load_cities, map_cities_to_stations
from .envelopes import (
    ALPHA_FAMILIES,
    SERVICE_FAMILIES,
    SHELL_FAMILIES,
    _best_per,
    _envelope_long,
    _eq,
    _thresholds_present,
    _with_family,
    alpha_family,
    grid_text,
    shared_grid,
    PAPER_TABLE1,
    PAPER_TABLE2,
    autocorrelation_by_subset,
    autocorrelation_tables,
    select_waits,
    service_family,
    shell_family,
)
from .figures import (
    _budget_panels,
    _color,
    _finish,
    _fmt_budget,
    _legend,
    _mark_empty,
    _plot_curve,
    _plt,
    _theta_panels,
    _vs_planes,
    _wait_axis,
)


def _section_header_note(doc, selection_text):
    doc.p(f"Selection: {selection_text}.")


def _shared(doc, sel, fams, exclude, fam_col="family"):
    """The shared grid of a family comparison (envelopes.shared_grid) and its description."""
    n0 = int(sel["config_hash"].nunique())
    shared = shared_grid(sel, fam_col, fams, exclude)
    n1 = int(shared["config_hash"].nunique()) if not shared.empty else 0
    grid = "shared " + grid_text(shared, exclude)
    if shared.empty:
        doc.missing("the compared families share no grid point (no configuration of one family has a "
                    "counterpart with the same altitude, planes, S, ... in every other).")
    else:
        doc.p(f"Shared grid (every compared family ran these points; {n0 - n1} of {n0} configurations of the "
              f"selection lie off it and are left out): {grid_text(shared, exclude)[6:]}.")
    return shared, grid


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
    sel, grid = _shared(doc, sel, fams, ("ground.alpha",))
    if sel.empty:
        return
    ths = _thresholds_present(sel, o.thresholds)
    if ths:
        _budget_panels(doc, ctx, sel, "family", fams, "n_satellites", ths, "ground_wait_vs_budget",
                       "minimum mean forward wait vs satellite budget", "satellite budget N_sat", mark_first=True,
                       grid=grid)
        doc.fig("ground_wait_vs_budget",
                "Minimum mean forward wait vs satellite budget per ground geometry (envelope over N_sat <= B); "
                "dotted lines: the smallest budget at which the threshold is reached. " + ctx.line(sel, grid) + ".")
    else:
        doc.missing(f"none of the thresholds {list(o.thresholds)} is in the results.")
    _theta_panels(doc, ctx, sel, "family", fams, "n_satellites", list(o.budgets), "wait",
                  "ground_wait_vs_theta", "minimum mean forward wait vs threshold at fixed satellite budgets",
                  "minimum mean forward wait (s)", "N_sat", grid=grid)
    doc.fig("ground_wait_vs_theta",
            "Minimum mean forward wait vs connectivity threshold at satellite budgets "
            f"{', '.join(_fmt_budget(b) for b in o.budgets)}. " + ctx.line(sel, grid) + ".")
    _theta_panels(doc, ctx, sel, "family", fams, "n_satellites", list(o.budgets), "strength",
                  "ground_strength_vs_theta", f"latency-conditioned strength (W_max = {o.w_max_s:g} s)",
                  "best mean S (ebit/s)", "N_sat", grid=grid)
    doc.fig("ground_strength_vs_theta",
            f"Latency-conditioned active-link strength (best time-averaged S among configurations with mean "
            f"forward wait <= W_max = {o.w_max_s:g} s) vs threshold at satellite budgets <= "
            f"{', '.join(_fmt_budget(b) for b in o.budgets)}; gaps: no configuration meets the bound. "
            + ctx.line(sel, grid) + ".")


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
    sel, grid = _shared(doc, sel, fams, ("constellation.polar_fraction",))
    if sel.empty:
        return
    if _thresholds_present(sel, [o.theta_full]):
        _budget_panels(doc, ctx, sel, "family", fams, "n_satellites", [o.theta_full],
                       "constellation_wait_vs_budget", "minimum mean forward wait vs satellite budget",
                       "satellite budget N_sat", grid=grid)
        doc.fig("constellation_wait_vs_budget",
                f"ADS vs SS: minimum mean forward wait at theta = {o.theta_full:g} vs satellite budget. "
                + ctx.line(sel, grid) + ".")
    else:
        doc.missing(f"threshold {o.theta_full:g} is not in the results.")
    _theta_panels(doc, ctx, sel, "family", fams, "n_satellites", list(o.ads_budgets), "wait",
                  "constellation_wait_vs_theta", "minimum mean forward wait vs threshold",
                  "minimum mean forward wait (s)", "N_sat", grid=grid)
    doc.fig("constellation_wait_vs_theta",
            f"ADS vs SS: minimum mean forward wait vs threshold at satellite budgets "
            f"{', '.join(_fmt_budget(b) for b in o.ads_budgets)}. " + ctx.line(sel, grid) + ".")
    _theta_panels(doc, ctx, sel, "family", fams, "n_satellites", list(o.budgets), "strength",
                  "constellation_strength_vs_theta", f"latency-conditioned strength (W_max = {o.w_max_s:g} s)",
                  "best mean S (ebit/s)", "N_sat", grid=grid)
    doc.fig("constellation_strength_vs_theta",
            f"ADS vs SS: latency-conditioned strength (W_max = {o.w_max_s:g} s) vs threshold at satellite budgets "
            f"<= {', '.join(_fmt_budget(b) for b in o.budgets)}. " + ctx.line(sel, grid) + ".")
    _constellation_fine(doc, ctx, ctx.all_cities_base)


def _city_list_label(path_value, cities_path, main_names):
    """'all cities' for the main city list, else the cities it leaves out."""
    try:
        names = set(load_cities(cities_path).name.tolist()) if cities_path else None
    except (OSError, ConfigError):  # a results set from another machine: the file may be absent
        names = None
    if names is None:
        return f"cities {Path(str(path_value)).name}"
    if main_names is None or names == main_names:
        return "all cities"
    gone = sorted(main_names - names)
    return "without " + ", ".join(gone) if gone else f"cities {Path(str(path_value)).name}"


def _constellation_fine(doc, ctx, base_all):
    """ADS vs SS at theta 0.90-1.00 in fine steps, per city list (with / without the stranded cities)."""
    o = ctx.options
    if base_all is None or base_all.empty:
        return
    sel = base_all[(base_all["service.policy"] == "mpc") & _eq(base_all, "service.terminals", o.ref_terminals)
                   & (np.asarray(base_all["ground.alpha"], dtype=float) > 0)
                   & (np.asarray(base_all["threshold"], dtype=float) >= o.fine_theta_min - 1e-9)]
    sel = _with_family(sel, "shell", shell_family, "constellation.polar_fraction")
    if sel.empty or sel["threshold"].nunique() < 3 or sel["shell"].nunique() < 2:
        doc.missing(f"the ADS-vs-SS figure at fine thresholds needs >= 3 thresholds in [{o.fine_theta_min:g}, 1] "
                    "for both shells (sweep analysis.thresholds, e.g. 0.90, 0.91, ..., 1.00).")
        return
    paths = sel["traffic.cities"].astype(str) if "traffic.cities" in sel else pd.Series("default", index=sel.index)
    full = sel["traffic.cities_path"].astype(str) if "traffic.cities_path" in sel else paths
    main = ctx.main_cities
    main_path = full[paths == main].iloc[0] if (paths == main).any() else None
    try:
        main_names = set(load_cities(main_path).name.tolist()) if main_path else None
    except (OSError, ConfigError):
        main_names = None
    labels = {v: _city_list_label(v, full[paths == v].iloc[0], main_names) for v in sorted(set(paths))}
    sel = sel.assign(family=[f"{sh}, {labels[c]}" for sh, c in zip(sel["shell"], paths)])
    fams = sorted(set(sel["family"]), key=lambda f: (not f.endswith("all cities"), f))
    sel, grid = _shared(doc, sel, fams, ("constellation.polar_fraction",))
    if sel.empty:
        return
    table = _theta_panels(doc, ctx, sel, "family", fams, "n_satellites", list(o.ads_budgets), "wait",
                          "constellation_wait_vs_theta_fine", "ADS vs SS near full connectivity",
                          "minimum mean forward wait (s)", "N_sat", grid=grid)
    ss_main = sel[(sel["shell"] == SHELL_FAMILIES[1])
                  & ((sel["traffic.cities"].astype(str) == main) if "traffic.cities" in sel else True)]
    drivers = _stranded_names(ss_main) if "stranded.never_in_majority" in sel else []
    removed = sorted({lab[len("without "):] for lab in labels.values() if lab.startswith("without ")})
    why = []
    if removed:
        why.append(f"the reduced city list leaves out {'; '.join(removed)}")
    if drivers:
        stations = set()
        for t in ss_main.get("stranded.stations", []):
            stations.update(json.loads(t) if isinstance(t, str) else [])
        why.append("cities never in the majority component in the single-shell configurations: "
                   + ", ".join(f"{n} ({k} of {m})" for n, k, m in drivers[:6])
                   + (f", at station(s) {', '.join(str(x) for x in sorted(stations))}" if stations else ""))
    doc.fig("constellation_wait_vs_theta_fine",
            f"ADS vs SS: minimum mean forward wait vs threshold in fine steps from {o.fine_theta_min:g} to 1, at "
            f"satellite budgets {', '.join(_fmt_budget(b) for b in o.ads_budgets)}, per city list"
            + (f" ({'; '.join(why)})" if why else "") + ". " + ctx.line(sel, grid) + ".")
    return table


def _stranded_names(series, col="stranded.never_in_majority"):
    """(city, configurations where it is stranded, configurations) sorted by count, from a JSON column."""
    per_cfg = series.drop_duplicates("config_hash")
    counts = {}
    for text in per_cfg[col]:
        for name in (json.loads(text) if isinstance(text, str) else []):
            counts[name] = counts.get(name, 0) + 1
    n = len(per_cfg)
    return sorted(((c, k, n) for c, k in counts.items()), key=lambda t: (-t[1], t[0]))


def _section_stranded(doc, ctx, series):
    o = ctx.options
    doc.h(2, "Stranded cities per design family")
    col = "stranded.never_in_majority"
    if series.empty or col not in series:
        doc.missing("the results hold no stranded-city columns (summary.json `stranded`; the sweep store "
                    "must record them as `stranded.*` in the series parts).")
        return
    ser = series[series["traffic.cities"].astype(str) == ctx.main_cities] if "traffic.cities" in series else series
    rows = []
    kinds = (("lattice", alpha_family, ("ground.alpha",)),
             ("shell", shell_family, ("constellation.polar_fraction",)),
             ("service", service_family, ("service.policy", "service.terminals")))
    for kind, fn, cols in kinds:
        fam = _with_family(ser, "family", fn, *cols)
        for f, sub in fam.groupby("family", sort=True):
            names = _stranded_names(sub, col)
            n = int(sub["config_hash"].nunique())
            with_any = sum(1 for t in sub.drop_duplicates("config_hash")[col]
                           if isinstance(t, str) and json.loads(t))
            stations = set()
            if "stranded.stations" in sub:
                for t in sub["stranded.stations"]:
                    stations.update(json.loads(t) if isinstance(t, str) else [])
            rows.append([kind, f, n, f"{with_any} ({with_any / n:.0%})" if n else "-",
                         ", ".join(f"{c} {k}/{m}" for c, k, m in names[:o.stranded_top]) or "none",
                         ", ".join(str(x) for x in sorted(stations)[:12]) or "-"])
    pd.DataFrame(rows, columns=["kind", "family", "configs", "with stranded", "cities", "stations"]).to_csv(
        doc.out / "data" / "stranded_cities.csv", index=False)
    doc.table(["kind", "family", "configurations", "with a stranded city", "most often stranded (configs)",
               "their stations"], rows,
              caption="Cities never in the cities' majority component (W = dt; README, summary.json `stranded`) "
                      "per design family: how many configurations strand at least one city (then theta = 1 is "
                      "never met in any single epoch) and the cities most often stranded. "
                      f"{ctx.line(ser)}. Numbers: data/stranded_cities.csv.")


def _section_service(doc, ctx, base):
    o = ctx.options
    doc.h(2, "3. Service capability: BPC vs MPC")
    aniso = base[(np.asarray(base["ground.alpha"], dtype=float) > 0)
                 & _eq(base, "constellation.polar_fraction", o.ref_polar_fraction)] if not base.empty else base
    sel = _with_family(aniso, "family", service_family, "service.policy", "service.terminals")
    _section_header_note(doc, f"anisotropic lattice (alpha > 0), ADS f_polar = {o.ref_polar_fraction:g}; "
                              "BPC = policy bpc with T = 2, MPC = envelope over T = 3..7")
    fams = [f for f in SERVICE_FAMILIES if not sel.empty and (sel["family"] == f).any()]
    if len(fams) >= 2:
        sel, grid = _shared(doc, sel, fams, ("service.policy", "service.terminals"))
    if len(fams) < 2:
        doc.missing("the sweep lacks BPC (T = 2) or MPC (T = 3..7) configurations at this selection.")
    elif not sel.empty:
        if _thresholds_present(sel, [o.theta_full]):
            _budget_panels(doc, ctx, sel, "family", fams, "n_satellites", [o.theta_full],
                           "service_wait_vs_budget", "minimum mean forward wait vs satellite budget",
                           "satellite budget N_sat", grid=grid)
            doc.fig("service_wait_vs_budget",
                    f"BPC vs MPC: minimum mean forward wait at theta = {o.theta_full:g} vs satellite budget. "
                    + ctx.line(sel, grid) + ".")
            _budget_panels(doc, ctx, sel, "family", fams, "n_terminals", [o.theta_full],
                           "service_wait_vs_terminals", "minimum mean forward wait vs terminal budget",
                           "terminal budget N_sat x T", grid=grid)
            doc.fig("service_wait_vs_terminals",
                    f"BPC vs MPC: minimum mean forward wait at theta = {o.theta_full:g} vs terminal budget "
                    "N_sat x T (envelope over N_sat x T <= B). " + ctx.line(sel, grid) + ".")
        else:
            doc.missing(f"threshold {o.theta_full:g} is not in the results.")
        _theta_panels(doc, ctx, sel, "family", fams, "n_satellites", list(o.budgets), "wait",
                      "service_wait_vs_theta_satellites", "minimum mean forward wait vs threshold",
                      "minimum mean forward wait (s)", "N_sat", grid=grid)
        doc.fig("service_wait_vs_theta_satellites",
                f"BPC vs MPC: minimum mean forward wait vs threshold at satellite budgets "
                f"{', '.join(_fmt_budget(b) for b in o.budgets)}. " + ctx.line(sel, grid) + ".")
        _theta_panels(doc, ctx, sel, "family", fams, "n_terminals", list(o.terminal_budgets), "wait",
                      "service_wait_vs_theta_terminals", "minimum mean forward wait vs threshold",
                      "minimum mean forward wait (s)", "N_sat x T", grid=grid)
        doc.fig("service_wait_vs_theta_terminals",
                f"BPC vs MPC: minimum mean forward wait vs threshold at terminal budgets "
                f"{', '.join(_fmt_budget(b) for b in o.terminal_budgets)}. " + ctx.line(sel, grid) + ".")
        _theta_panels(doc, ctx, sel, "family", fams, "n_terminals", list(o.terminal_budgets), "strength",
                      "service_strength_vs_theta", f"latency-conditioned strength (W_max = {o.w_max_s:g} s)",
                      "best mean S (ebit/s)", "N_sat x T", grid=grid)
        doc.fig("service_strength_vs_theta",
                f"BPC vs MPC: latency-conditioned strength (W_max = {o.w_max_s:g} s) vs threshold at terminal "
                f"budgets <= {', '.join(_fmt_budget(b) for b in o.terminal_budgets)}. " + ctx.line(sel, grid) + ".")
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
    if not sel.empty:
        sel = shared_grid(sel, "family", sorted(set(sel["family"])), ("ground.alpha",))
    grid = "shared " + grid_text(sel, ("ground.alpha",))
    if sel.empty or sel["service.terminals"].nunique() < 2:
        doc.missing(f"the wait-vs-T figure needs several T values with N_sat x T <= {o.t_max_terminals} "
                    f"at theta = {o.theta_full:g}.")
        return
    table = _best_per(sel, ["family", "service.terminals"], "wait", o.w_max_s)
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for i, fam in enumerate(ALPHA_FAMILIES):
        t = table[table["family"] == fam].sort_values("service.terminals")
        if not t.empty:
            _plot_curve(ax, t["service.terminals"], t["wait_s"], fam, _color(fam, i), i=i)
    ax.set_xlabel("terminals per satellite T")
    ax.xaxis.set_major_locator(_plt().MaxNLocator(integer=True))
    ax.set_ylabel("minimum mean forward wait (s)")
    _wait_axis(ax, table["wait_s"])
    _legend(ax)
    ax.set_title(f"theta = {o.theta_full:g}, N_sat x T <= {o.t_max_terminals}", fontsize=9)
    _finish(ctx, fig, doc.out / "figures" / "service_wait_vs_T.png", ctx.line(sel, grid))
    table.to_csv(doc.out / "data" / "service_wait_vs_T.csv", index=False)
    doc.fig("service_wait_vs_T",
            f"Minimum mean forward wait at theta = {o.theta_full:g} vs terminals per satellite T under a terminal "
            f"budget N_sat x T <= {o.t_max_terminals}, per ground geometry (f_polar = {o.ref_polar_fraction:g}; "
            "T = 2 under either policy, T >= 3 MPC). " + ctx.line(sel, grid) + ".")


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

    def alt_color(h):
        # discrete colours (with _plot_curve's marker/line cycle): neighbouring altitudes stay apart
        return f"C{alts.index(h) % 10}"

    # (a) wait vs budget per altitude, panels by plane count and theta.
    planes = [p for p in o.planes_panels if _eq(sel, "constellation.planes", p).any()]
    if planes:
        rows = []
        fig, axes = plt.subplots(len(planes), len(ths), figsize=(4.4 * len(ths), 3.3 * len(planes)), squeeze=False)
        used = []
        for r, P in enumerate(planes):
            sp = sel[_eq(sel, "constellation.planes", P)]
            sp = shared_grid(sp, "constellation.altitude_km", sorted(set(sp["constellation.altitude_km"])),
                             ("constellation.altitude_km",))
            used.append(sp)
            env = _envelope_long(sp, ["constellation.altitude_km", "threshold"], "n_satellites", None, "wait",
                                 o.w_max_s)
            env.insert(0, "constellation.planes", P)
            rows.append(env)
            for c, th in enumerate(ths):
                ax = axes[r][c]
                for h in alts:
                    t = env[np.isclose(env["constellation.altitude_km"], h) & np.isclose(env["threshold"], th)]
                    if not t.empty:
                        _plot_curve(ax, t["budget"], t["wait_s"], f"{h:g} km", alt_color(h), steps=True,
                                    i=alts.index(h))
                ax.set_title(f"{P} planes, theta = {th:g}", fontsize=9)
                ax.set_xlabel("satellite budget N_sat")
                ax.set_ylabel("minimum mean forward wait (s)")
                _wait_axis(ax, env[np.isclose(env["threshold"], th)]["wait_s"])
                _mark_empty(ax, "no data")
        _legend(axes)
        used = pd.concat(used)
        grid = "per panel, altitudes on a shared " + grid_text(used, ("constellation.altitude_km",))
        _finish(ctx, fig, doc.out / "figures" / "secondary_wait_vs_budget.png", ctx.line(used, grid))
        pd.concat(rows, ignore_index=True).to_csv(doc.out / "data" / "secondary_wait_vs_budget.csv", index=False)
        doc.fig("secondary_wait_vs_budget",
                f"Minimum mean forward wait vs satellite budget per altitude, for {', '.join(map(str, planes))} "
                "orbital planes (envelope over satellites per plane; each panel keeps the points every "
                "altitude ran). " + ctx.line(used, grid) + ".")
    else:
        doc.missing(f"no configurations with {list(o.planes_panels)} planes.")

    # (b) wait and strength vs planes at S = spp_ref (else the swept S nearest to it), per altitude.
    spps_all = sorted(set(sel["constellation.sats_per_plane"].astype(int)))
    s_ref = o.spp_ref if o.spp_ref in spps_all else min(spps_all, key=lambda v: (abs(v - o.spp_ref), v))
    sp = sel[_eq(sel, "constellation.sats_per_plane", s_ref)]
    sp = shared_grid(sp, "constellation.altitude_km", alts, ("constellation.altitude_km",))
    s_text = f"S = {s_ref}" + ("" if s_ref == o.spp_ref else f" (the swept value nearest to {o.spp_ref})")
    _vs_planes(doc, ctx, sp, "constellation.altitude_km", alts, lambda h: f"{h:g} km", alt_color, ths,
               "secondary_vs_planes_altitude",
               f"Mean forward wait (top) and latency-conditioned strength (bottom, W_max = {o.w_max_s:g} s) vs "
               f"number of orbital planes per altitude at {s_text} satellites per plane",
               f"no configurations with {s_ref} satellites per plane over several plane counts.",
               grid="shared " + grid_text(sp, ("constellation.altitude_km",)))
    # (c) vs planes per S at the reference altitude.
    sh = sel[_eq(sel, "constellation.altitude_km", o.altitude_ref_km)]
    spps = sorted(set(sh["constellation.sats_per_plane"].astype(int))) if not sh.empty else []
    sh = shared_grid(sh, "constellation.sats_per_plane", spps, ("constellation.sats_per_plane",))
    def spp_color(s):
        return f"C{spps.index(int(s)) % 10}" if spps else "k"

    _vs_planes(doc, ctx, sh, "constellation.sats_per_plane", spps, lambda s: f"S = {int(s)}", spp_color, ths,
               "secondary_vs_planes_spp",
               f"Mean forward wait (top) and latency-conditioned strength (bottom, W_max = {o.w_max_s:g} s) vs "
               f"number of orbital planes per satellites-per-plane S at h = {o.altitude_ref_km:g} km",
               f"no configurations at {o.altitude_ref_km:g} km over several plane counts.",
               grid="shared " + grid_text(sh, ("constellation.sats_per_plane",)))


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
    _autocorr_beside_paper(doc, ctx, waits, series, by_th, ts)


def _autocorr_beside_paper(doc, ctx, waits, series, by_th, ts):
    """Tables 1 and 2 beside the paper's, and per design family (where a median over 'experiments' lands)."""
    o = ctx.options
    if by_th.empty and ts.empty:
        return
    horizon = sorted(set(series["time.horizon_s"].astype(float))) if "time.horizon_s" in series else []
    h_text = "horizon " + ", ".join(f"{h:g} s" for h in horizon) if horizon else "horizon unknown"
    rows = []
    for th, ref in PAPER_TABLE1.items():
        ours = by_th[np.isclose(by_th["threshold"], th)]
        if ours.empty:
            continue
        r = ours.iloc[0]
        rows.append([f"{th:g}", f"{ref['p10_s']:g} / {ref['p50_s']:g} / {ref['p90_s']:g}",
                     f"{_fmt(r.p10_s, '.1f')} / {_fmt(r.p50_s, '.1f')} / {_fmt(r.p90_s, '.1f')}",
                     f"{ref['tau']:g} +- 0.0", f"{_fmt(r.tau_int_mean_events)} +- {_fmt(r.tau_int_std_events, '.2g')}",
                     f"{ref['n_eff'][0]}-{ref['n_eff'][1]}", f"{r.n_eff_min:.0f}-{r.n_eff_max:.0f}"])
    for metric, ref in PAPER_TABLE2.items():
        ours = ts[ts["metric"] == metric]
        if ours.empty:
            continue
        r = ours.iloc[0]
        rows.append([metric, "", "", f"{ref['tau_s'][0]:g} +- {ref['tau_s'][1]:g} s",
                     f"{_fmt(r.tau_int_mean_s)} +- {_fmt(r.tau_int_std_s, '.2g')} s",
                     f"{ref['n_eff'][0]}-{ref['n_eff'][1]}", f"{_fmt(r.n_eff_min, '.0f')}-{_fmt(r.n_eff_max, '.0f')}"])
    if rows:
        doc.table(["threshold / metric", "paper p10 / p50 / p90 (s)", "ours", "paper tau_int", "ours",
                   "paper N_eff", "ours"], rows,
                  caption="Tables 1 and 2 beside the paper's (paper.tex, tab:tau_int_waits_by_th and "
                          f"tab:tau_int_timeseries; its horizon 4 h). Ours: {h_text}, the medians and means over "
                          f"this sweep's configurations with the paper's method. {ctx.line(series)}.")
    sub = autocorrelation_by_subset(waits, series, o.criterion, o.window_s)
    sub.to_csv(doc.out / "data" / "autocorr_by_subset.csv", index=False)
    if sub.empty:
        return
    out = []
    for label, g in sub.groupby("subset", sort=False):
        cells = [label, int(g["configs"].iloc[0])]
        for th in (0.5, 0.7, 0.9):
            r = g[g["quantity"] == f"down_runs@{th:g}"]
            cells.append("-" if r.empty else f"{_fmt(r.p10_s.iloc[0], '.1f')} / {_fmt(r.p50_s.iloc[0], '.1f')} / "
                         f"{_fmt(r.p90_s.iloc[0], '.1f')} ({r.n_eff_min.iloc[0]:.0f}-{r.n_eff_max.iloc[0]:.0f})")
        for metric in PAPER_TABLE2:
            r = g[g["quantity"] == metric]
            cells.append("-" if r.empty else f"{_fmt(r.tau_int_mean.iloc[0])} +- {_fmt(r.tau_int_std.iloc[0], '.2g')}")
        out.append(cells)
    doc.table(["design family", "configs", "theta 0.5: p10/p50/p90 s (N_eff)", "theta 0.7", "theta 0.9",
               "tau_int S (s)", "tau_int LCC (s)"], out,
              caption="The same statistics per design family (a configuration is in every family it matches): "
                      "where in the design space the paper's numbers lie. Numbers: data/autocorr_by_subset.csv.")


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
        doc.p(f"Swept values (from the results, every block together): {grid_text(series)[6:]}; "
              f"N_sat {sats.min()}-{sats.max()}. Blocks need not share these values: each family comparison "
              "below keeps only the grid points all its families ran (shared grid) and says which.")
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
