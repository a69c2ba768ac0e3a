"""Tests of satqnet_core.report and ``satqnet report``: envelope maths by hand, report files.

The envelope tests use tables written by hand, with expected values worked
out in the comments; the report tests use a synthetic results set (config
columns from real resolved configs, wait and strength values from a simple
formula) written as Parquet parts, so no simulation runs.
"""

import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from satqnet_core import cli
from satqnet_core.config import config_hash, load_config
from satqnet_core.report import (
    ReportOptions,
    alpha_family,
    autocorrelation_tables,
    budget_envelope,
    effective_wait_s,
    grid_text,
    latency_conditioned_strength,
    service_family,
    shell_family,
    shared_grid,
    write_report,
)
from satqnet_core.sweep import flatten_config


def hand_table():
    # hash, N_sat, T, mean forward wait (s; NaN = never up), mean S (ebit/s)
    rows = [("a", 100, 7, 50.0, 5.0),
            ("b", 200, 7, 20.0, 3.0),
            ("c", 300, 7, math.nan, 100.0),  # never up: must neither win the wait nor the strength
            ("d", 400, 2, 30.0, 4.0),
            ("e", 500, 7, 0.5, 1.0),
            ("f", 500, 2, 0.5, 2.0)]         # ties e on wait at the same budget; hash e < f
    df = pd.DataFrame(rows, columns=["config_hash", "n_satellites", "service.terminals",
                                     "forward_wait.mean_s", "series.S.mean"])
    df["n_terminals"] = df["n_satellites"] * df["service.terminals"]
    return df


def unshared_table():
    # Two lattice families on a grid of (altitude, S). Family "A" also ran 900 km (and alpha 1.2 there),
    # which "B" never did: that point has the smallest wait of all and would decide every envelope.
    rows = [("a1", "A", 0.8, 550, 20, 2400, 40.0),
            ("a2", "A", 0.8, 1200, 20, 2400, 9.0),
            ("a3", "A", 1.2, 900, 21, 2520, 0.5),   # unshared: B has no 900 km point
            ("a4", "A", 1.2, 1200, 20, 2400, 8.0),  # alpha is the family's own key: (1200, 20) stays shared
            ("b1", "B", -1.0, 550, 20, 2400, 30.0),
            ("b2", "B", -1.0, 1200, 20, 2400, 7.0)]
    return pd.DataFrame(rows, columns=["config_hash", "family", "ground.alpha", "constellation.altitude_km",
                                       "constellation.sats_per_plane", "n_satellites", "forward_wait.mean_s"])


def test_shared_grid_drops_a_point_only_one_family_ran():
    df = unshared_table()
    fams = ["A", "B"]
    # Without the rule A "wins" at N_sat <= 2520 with the 900 km point (0.5 s vs B's 7.0 s).
    naive = {f: budget_envelope(df[df["family"] == f], "n_satellites", [2520])["wait_s"].iloc[0] for f in fams}
    assert naive == {"A": 0.5, "B": 7.0}
    shared = shared_grid(df, "family", fams, exclude=("ground.alpha",))
    assert sorted(shared["config_hash"]) == ["a1", "a2", "a4", "b1", "b2"]
    fair = {f: budget_envelope(shared[shared["family"] == f], "n_satellites", [2520])["wait_s"].iloc[0]
            for f in fams}
    # On the shared grid B is the better family: 7.0 s (b2) vs 8.0 s (a4).
    assert fair == {"A": 8.0, "B": 7.0}
    assert grid_text(shared, ("ground.alpha",)) == "grid: altitude {550, 1200} km; S {20}"
    # With alpha in the grid point nothing of A (0.8, 1.2) matches B (-1): no shared point at all.
    assert shared_grid(df, "family", fams).empty
    # A family with no rows shares nothing.
    assert shared_grid(df, "family", ["A", "C"]).empty


def test_effective_wait_counts_never_up_as_infinite():
    w = effective_wait_s(hand_table())
    assert w.tolist() == [50.0, 20.0, math.inf, 30.0, 0.5, 0.5]


def test_budget_envelope_by_hand():
    env = budget_envelope(hand_table(), "n_satellites", [50, 100, 250, 300, 450, 500])
    # B = 50: nothing within budget (NaN); 100: a; 250: min(a, b) = b; 300: c is inf, b stays;
    # 450: d (30) does not beat b (20); 500: e and f tie at 0.5, e has the smaller hash.
    assert env["wait_s"].iloc[0] != env["wait_s"].iloc[0]
    assert env["wait_s"].iloc[1:].tolist() == [50.0, 20.0, 20.0, 20.0, 0.5]
    assert pd.isna(env["config_hash"].iloc[0]) and env["config_hash"].iloc[1:].tolist() == ["a", "b", "b", "b", "e"]
    assert env["n_configs"].tolist() == [0, 1, 2, 3, 4, 6]
    # Default budgets: every distinct N_sat.
    assert budget_envelope(hand_table())["budget"].tolist() == [100, 200, 300, 400, 500]


def test_budget_envelope_all_never_up_is_infinite_not_zero():
    only_c = hand_table().iloc[[2]]
    env = budget_envelope(only_c, "n_satellites", [300])
    assert env["wait_s"].iloc[0] == math.inf and env["n_configs"].iloc[0] == 1


def test_terminal_budget_envelope_by_hand():
    # N_sat * T: a 700, b 1400, c 2100, d 800, e 3500, f 1000.
    env = budget_envelope(hand_table(), "n_terminals", [750, 900, 1000, 3000])
    # 750: a (50); 900: a, d -> d (30); 1000: + f (0.5); 3000: f still (b 20, c inf).
    assert env["wait_s"].tolist() == [50.0, 30.0, 0.5, 0.5]
    assert env["config_hash"].tolist() == ["a", "d", "f", "f"]


def test_latency_conditioned_strength_by_hand():
    df = hand_table()
    s = latency_conditioned_strength(df, "n_satellites", [100, 250, 300, 500], w_max_s=25.0)
    # W_max 25 s: feasible are b (20 s), e and f (0.5 s); c has S = 100 but never connects.
    # 100: a only (50 s) -> none; 250: b -> 3; 300: b (c excluded) -> 3; 500: max(3, 1, 2) = 3.
    assert np.isnan(s["strength"].iloc[0]) and s["n_feasible"].iloc[0] == 0
    assert s["strength"].iloc[1:].tolist() == [3.0, 3.0, 3.0]
    assert s["n_feasible"].tolist() == [0, 1, 1, 3]
    s = latency_conditioned_strength(df, "n_satellites", [100, 300, 400], w_max_s=60.0)
    # W_max 60 s: a (5) is feasible from 100 on; d (4) does not beat it; c never.
    assert s["strength"].tolist() == [5.0, 5.0, 5.0] and s["config_hash"].tolist() == ["a", "a", "a"]
    s = latency_conditioned_strength(df, "n_terminals", [1000], w_max_s=1.0)
    # Terminal budget 1000: a 700, d 800, f 1000; only f meets 1 s -> S = 2.
    assert s["strength"].tolist() == [2.0] and s["config_hash"].tolist() == ["f"]


def test_families():
    assert [alpha_family(a) for a in (-1, 0, 0.5, 1.5, -0.5)] == [
        "longitudinal (alpha = -1)", "uniform (alpha = 0)", "anisotropic (alpha > 0)",
        "anisotropic (alpha > 0)", None]
    assert shell_family(0.0) == "SS (f_polar = 0)" and shell_family(0.05) == "ADS (f_polar > 0)"
    assert service_family("bpc", 2) == "BPC (T = 2)" and service_family("mpc", 7) == "MPC (T = 3..7)"
    assert service_family("mpc", 2) is None and service_family("bpc", 4) is None


def test_autocorrelation_tables_by_hand():
    waits = pd.DataFrame({
        "config_hash": ["x", "y", "z", "x"], "criterion": ["city"] * 4, "window_s": [1.0] * 4,
        "threshold": [0.5, 0.5, 0.5, 1.0], "time.horizon_s": [100.0] * 4,
        "down_runs.count": [4, 10, 0, 3], "down_runs.tau_int": [0.5, 1.5, math.nan, 0.5],
        "down_runs.n_eff": [4.0, 3.0, math.nan, 3.0],
        "down_runs.p10_s": [1.0, 3.0, math.nan, 2.0], "down_runs.p50_s": [5.0, 9.0, math.nan, 4.0],
        "down_runs.p90_s": [10.0, 20.0, math.nan, 8.0]})
    series = pd.DataFrame({"config_hash": ["x", "y"], "time.horizon_s": [100.0] * 2, "step_s": [2.0, 2.0],
                           "series.S.tau_int": [10.0, 20.0], "series.S.n_eff": [5.0, 2.5],
                           "series.lcc_frac.tau_int": [4.0, 4.0], "series.lcc_frac.n_eff": [12.5, 12.5]})
    by_th, ts = autocorrelation_tables(waits, series)
    r = by_th.set_index("threshold").loc[0.5]
    # tau over x, y: mean 1.0, std 0.5; N_eff 0 (z: no runs) .. 4; medians of p10/50/90 over x, y.
    assert (r["configs"], r["tau_int_mean_events"], r["tau_int_std_events"]) == (3, 1.0, 0.5)
    assert (r["n_eff_min"], r["n_eff_max"]) == (0.0, 4.0)
    assert (r["p10_s"], r["p50_s"], r["p90_s"]) == (2.0, 7.0, 15.0)
    s = ts.set_index("metric").loc["average active-link strength S"]
    # tau in seconds = epochs x 2 s step: 20 and 40 -> mean 30, std 10.
    assert (s["tau_int_mean_s"], s["tau_int_std_s"], s["n_eff_min"], s["n_eff_max"]) == (30.0, 10.0, 2.5, 5.0)


def test_autocorrelation_by_subset_splits_the_configurations():
    from satqnet_core.report.envelopes import autocorrelation_by_subset

    waits = pd.DataFrame({
        "config_hash": ["x", "y", "z"], "criterion": ["city"] * 3, "window_s": [1.0] * 3,
        "threshold": [0.5] * 3, "time.horizon_s": [100.0] * 3,
        "down_runs.count": [4, 10, 5], "down_runs.tau_int": [0.5, 1.5, 0.5],
        "down_runs.n_eff": [4.0, 3.0, 5.0],
        "down_runs.p10_s": [1.0, 3.0, 7.0], "down_runs.p50_s": [5.0, 9.0, 11.0],
        "down_runs.p90_s": [10.0, 20.0, 30.0]})
    series = pd.DataFrame({"config_hash": ["x", "y", "z"], "time.horizon_s": [100.0] * 3, "step_s": [1.0] * 3,
                           "service.policy": ["bpc", "mpc", "mpc"], "n_satellites": [500, 500, 3000],
                           "series.S.tau_int": [10.0, 20.0, 40.0], "series.S.n_eff": [5.0, 2.5, 1.25]})
    subsets = (("BPC", "service.policy", lambda v: v == "bpc"), ("MPC", "service.policy", lambda v: v == "mpc"),
               ("big", "n_satellites", lambda v: v >= 1000), ("none", "n_satellites", lambda v: v > 10**6),
               ("absent", "ground.alpha", lambda v: v > 0))
    sub = autocorrelation_by_subset(waits, series, subsets=subsets, thresholds=(0.5,))
    assert list(dict.fromkeys(sub["subset"])) == ["BPC", "MPC", "big"]  # empty and missing families give no rows
    mpc = sub[(sub["subset"] == "MPC") & (sub["quantity"] == "down_runs@0.5")].iloc[0]
    # y and z: medians of p10/p50/p90 (3, 7) -> 5, (9, 11) -> 10, (20, 30) -> 25; tau mean 1.0; N_eff 3..5
    assert (mpc["configs"], mpc["p10_s"], mpc["p50_s"], mpc["p90_s"]) == (2, 5.0, 10.0, 25.0)
    assert (mpc["tau_int_mean"], mpc["n_eff_min"], mpc["n_eff_max"]) == (1.0, 3.0, 5.0)
    s_big = sub[(sub["subset"] == "big") & (sub["quantity"] == "average active-link strength S")].iloc[0]
    assert (s_big["configs"], s_big["tau_int_mean"], s_big["tau_int_std"]) == (1, 40.0, 0.0)


# --------------------------------------------------------------------------
# Report files


FIGURES_FULL = [
    "ground_wait_vs_budget", "ground_wait_vs_theta", "ground_strength_vs_theta",
    "constellation_wait_vs_budget", "constellation_wait_vs_theta", "constellation_strength_vs_theta",
    "constellation_wait_vs_theta_fine",
    "service_wait_vs_budget", "service_wait_vs_terminals", "service_wait_vs_theta_satellites",
    "service_wait_vs_theta_terminals", "service_strength_vs_theta", "service_wait_vs_T",
    "secondary_wait_vs_budget", "secondary_vs_planes_altitude", "secondary_vs_planes_spp",
    "lattice_station_count", "lattice_density", "lattice_station_map",
]


def synthetic_results(root, keep=lambda o: True, reduced_cities=None):
    """Parquet parts of a synthetic sweep: real config columns, formula-made values.

    Single-shell configurations at 550 km strand Stockholm and Helsinki (the
    ``stranded.*`` columns); ``reduced_cities`` (a CSV path) adds the ADS/SS
    pairs at alpha 0.8, MPC T = 7 once more with that city list.
    """
    grid = []
    for alpha in (-1.0, 0.0, 0.8):
        for fpol in (0.0, 0.1):
            for policy, T in (("bpc", 2), ("mpc", 3), ("mpc", 7)):
                for h in (550.0, 1200.0):
                    for P in (30, 120, 240):
                        for S in (10, 21):
                            grid.append(dict(alpha=alpha, fpol=fpol, policy=policy, T=T, h=h, P=P, S=S))
    if reduced_cities is not None:
        grid += [dict(g, cities=str(reduced_cities)) for g in grid
                 if g["alpha"] == 0.8 and g["policy"] == "mpc" and g["T"] == 7]
    waits, series = [], []
    for o in grid:
        if not keep(o):
            continue
        extra = [f"traffic.cities={o['cities']}"] if "cities" in o else []
        cfg = load_config(None, [
            "time.horizon_s=600", "analysis.windows_s=[1, 10, 60, 600]", "ground.land=none",
            "ground.d_eq_km=1500", "ground.row_spacing_deg=10",
            f"ground.alpha={o['alpha']}", f"constellation.polar_fraction={o['fpol']}",
            f"service.policy={o['policy']}", f"service.terminals={o['T']}",
            f"constellation.altitude_km={o['h']}", f"constellation.planes={o['P']}",
            f"constellation.sats_per_plane={o['S']}"] + extra)
        stranded = ["Stockholm", "Helsinki"] if o["fpol"] == 0 and o["h"] == 550.0 and "cities" not in o else []
        n = o["P"] * o["S"]
        row = flatten_config(cfg)
        row.update({"config_hash": config_hash(cfg), "n_satellites": n, "n_terminals": n * o["T"],
                    "n_stations": 100, "n_cities": 120, "n_epochs": 600, "step_s": 1.0,
                    "series.S.mean": 1e8 / o["h"] ** 2, "series.S.tau_int": 17.0, "series.S.n_eff": 17.6,
                    "series.lcc_frac.tau_int": 18.0, "series.lcc_frac.n_eff": 16.7,
                    "series.S.se": 1e6 / o["h"] ** 2,
                    "stranded.never_in_majority": json.dumps(stranded),
                    "stranded.stations": json.dumps([876] if stranded else [])})
        series.append(row)
        for theta in (0.5, 0.8, 0.9, 0.95, 1.0):
            w = dict(row)
            wait = 3e5 * theta / (n * o["T"] * (2 + o["alpha"]) * (1 + 5 * o["fpol"])) - 1.0
            if stranded and theta == 1.0:
                wait = math.nan  # the stranded cities keep theta = 1 out of reach
            w.update({"criterion": "city", "threshold": theta, "window_s": 1.0,
                      "forward_wait.mean_s": max(wait, 0.0) if n * o["T"] > 1500 else math.nan,
                      "down_runs.count": 12, "down_runs.tau_int": 0.5, "down_runs.n_eff": 12.0,
                      "down_runs.p10_s": 1.0, "down_runs.p50_s": 5.0, "down_runs.p90_s": 13.0})
            waits.append(w)
    for table, rows in (("waits", waits), ("series", series)):
        d = Path(root) / "results" / table
        d.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.Table.from_pandas(pd.DataFrame(rows)), str(d / "part-synthetic.parquet"))
    return len(series)


def referenced_images(md_text):
    return re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md_text)


@pytest.fixture
def coarse_land(monkeypatch):
    """A 10-degree all-sea background for the station map: loading the 1 km mask costs ~5 s."""
    from satqnet_core import plots

    def grid(step_deg=10.0):
        lat = np.arange(-85.0, 90.0, step_deg)
        lon = np.arange(-175.0, 180.0, step_deg)
        return lat, lon, np.zeros((lat.size, lon.size), dtype=bool)

    monkeypatch.setattr(plots, "land_mask_grid", grid)


def test_report_from_synthetic_results_writes_every_figure(tmp_path, coarse_land):
    root = tmp_path / "sweep"
    n = synthetic_results(root)
    out = tmp_path / "report"
    # Low resolution: rendering 18 PNGs dominates the test's time.
    assert cli.main(["report", str(root), "--out", str(out), "--no-snap-counts", "--dpi", "40"]) == 0
    md = (out / "report.md").read_text()
    images = referenced_images(md)
    assert images == [f"figures/{name}.png" for name in FIGURES_FULL]
    for name in FIGURES_FULL:
        assert (out / "figures" / f"{name}.png").stat().st_size > 500
        assert (out / "data" / f"{name}.csv").is_file()
    assert "Not available" not in md
    html = (out / "report.html").read_text()
    assert all(f"src='figures/{name}.png'" in html for name in FIGURES_FULL)
    # Captions state the sweep, the horizon and the configurations behind each figure:
    # ground geometry keeps MPC T = 7, f_polar = 0.1: 3 alphas x 2 altitudes x 3 x 2 = 36.
    caption = next(line for line in md.splitlines() if line.startswith("Figure 1."))
    assert "sweep sweep" in caption and "horizon 600 s" in caption and "36 configurations" in caption
    assert f"{n} configurations with results" in md
    assert (out / "data" / "autocorr_waits.csv").is_file() and "| 0.5 | " in md
    # Stranded cities per family: the single shell strands Stockholm and Helsinki in its 550 km half.
    stranded = pd.read_csv(out / "data" / "stranded_cities.csv")
    ss = stranded[stranded["family"] == "SS (f_polar = 0)"].iloc[0]
    assert ss["configs"] == 108 and ss["with stranded"] == "54 (50%)"
    assert ss["cities"] == "Helsinki 54/108, Stockholm 54/108" and ss["stations"] == "876"
    assert stranded[stranded["family"] == "ADS (f_polar > 0)"].iloc[0]["cities"] == "none"
    # the fine-threshold ADS-vs-SS figure and the grid of every comparison
    fine = pd.read_csv(out / "data" / "constellation_wait_vs_theta_fine.csv")
    assert sorted(set(fine["threshold"])) == [0.9, 0.95, 1.0]
    assert "Shared grid" in md and "shared grid: altitude {550, 1200} km" in md

    # The CSV holds the plotted numbers: the anisotropic envelope at theta = 1 and N_sat <= 5040
    # is the largest-budget configuration (wait ~ 1/(N_sat T (2 + alpha)) in the synthetic model).
    env = pd.read_csv(out / "data" / "ground_wait_vs_budget.csv")
    row = env[(env["family"] == "anisotropic (alpha > 0)") & np.isclose(env["threshold"], 1.0)
              & np.isclose(env["budget"], 5040)]
    assert row["wait_s"].iloc[0] == pytest.approx(3e5 / (5040 * 7 * 2.8 * 1.5) - 1.0, rel=1e-12)


def test_fine_ads_figure_compares_city_lists_and_main_figures_keep_the_main_list(tmp_path, coarse_land):
    src = Path(load_config()["traffic"]["cities_path"])
    lines = src.read_text().splitlines()
    reduced = tmp_path / "cities_without_nordic.csv"
    reduced.write_text("\n".join(line for line in lines if not line.startswith(("Stockholm,", "Helsinki,"))) + "\n")
    root = tmp_path / "sweep"
    synthetic_results(root, keep=lambda o: o["alpha"] == 0.8 and o["policy"] == "mpc" and o["T"] == 7,
                      reduced_cities=reduced)
    opts = ReportOptions(snap_alphas=(), station_map=False, dpi=40)
    md = write_report(root, tmp_path / "report", opts).read_text()
    fine = pd.read_csv(tmp_path / "report" / "data" / "constellation_wait_vs_theta_fine.csv")
    assert sorted(set(fine["family"])) == [
        "ADS (f_polar > 0), all cities", "ADS (f_polar > 0), without Helsinki, Stockholm",
        "SS (f_polar = 0), all cities", "SS (f_polar = 0), without Helsinki, Stockholm"]
    # without the two cities the single shell reaches theta = 1 within 1500 satellites; with them it never does
    at = fine[np.isclose(fine["threshold"], 1.0) & np.isclose(fine["budget"], 1500)].set_index("family")["wait_s"]
    assert math.isfinite(at["SS (f_polar = 0), without Helsinki, Stockholm"])
    caption = next(line for line in md.splitlines() if "fine steps" in line)
    assert "leaves out Helsinki, Stockholm" in caption and "Helsinki (6 of 12)" in caption
    assert "at station(s) 876" in caption
    # the main ADS-vs-SS envelopes use only the main city list: 2 shells x 2 altitudes x 3 x 2 = 24 configurations
    main = next(line for line in md.splitlines() if line.startswith("Figure") and "ADS vs SS: minimum mean forward "
                "wait at theta" in line)
    assert "24 configurations" in main


def test_kept_results_regenerate_the_same_report(tmp_path):
    """--keep-results: a compact copy (one file per table) beside the report; the report of the copy is the same."""
    from satqnet_core.sweep import read_results

    root = tmp_path / "sweep"
    synthetic_results(root, keep=lambda o: o["P"] == 120)
    (root / "results" / "waits" / "part-other.parquet").write_bytes(b"not parquet")  # a damaged part is skipped
    out = tmp_path / "report"
    args = ["--no-snap-counts", "--no-station-map", "--dpi", "30"]
    assert cli.main(["report", str(root), "--out", str(out), "--keep-results"] + args) == 0
    assert sorted(p.name for p in (out / "results" / "waits").iterdir()) == ["part-compact.parquet"]
    a, b = read_results(root), read_results(out)
    for table in ("waits", "series"):
        pd.testing.assert_frame_equal(a[table].reset_index(drop=True), b[table].reset_index(drop=True))
    again = tmp_path / "again"
    assert cli.main(["report", str(out), "--out", str(again)] + args) == 0
    drop_source = [line for line in (out / "report.md").read_text().splitlines() if str(tmp_path) not in line]
    assert [line for line in (again / "report.md").read_text().splitlines() if str(tmp_path) not in line] == drop_source
    for csv in (out / "data").glob("*.csv"):
        assert (again / "data" / csv.name).read_text() == csv.read_text(), csv.name
    # in place (the committed layout): the report folder is its own results; an earlier report's leftovers go
    (out / "figures" / "stale_figure.png").write_bytes(b"old")
    (out / "data" / "stale_table.csv").write_text("old\n")
    assert cli.main(["report", str(out), "--out", str(out), "--keep-results"] + args) == 0
    assert not (out / "figures" / "stale_figure.png").exists() and not (out / "data" / "stale_table.csv").exists()
    pd.testing.assert_frame_equal(read_results(out)["waits"], b["waits"])


def test_report_says_what_is_missing_instead_of_crashing(tmp_path):
    root = tmp_path / "sweep"
    # No BPC, no single shell, one altitude.
    synthetic_results(root, keep=lambda o: o["policy"] == "mpc" and o["fpol"] > 0 and o["h"] == 550.0)
    opts = ReportOptions(snap_alphas=(), station_map=False, dpi=40)
    md = write_report(root, tmp_path / "report", opts).read_text()
    sections = md.split("\n## ")
    text = {s.split("\n", 1)[0]: s for s in sections}
    assert "Not available" in text["2. Constellation structure: ADS vs single shell"]
    assert "lacks BPC" in text["3. Service capability: BPC vs MPC"]
    assert "fewer than two altitudes" in text["4. Secondary parameters: altitude, planes, satellites per plane"]
    assert "figures/ground_wait_vs_budget.png" in md and "figures/service_wait_vs_T.png" in md
    for path in referenced_images(md):
        assert (tmp_path / "report" / path).is_file()


def test_report_of_an_empty_sweep(tmp_path):
    (tmp_path / "sweep" / "results" / "series").mkdir(parents=True)
    md = write_report(tmp_path / "sweep", tmp_path / "report",
                      ReportOptions(snap_alphas=(), station_map=False, dpi=40))
    text = md.read_text()
    assert "0 configurations with results" in text and text.count("Not available") >= 4


def test_legend_explains_never_markers_and_se_bands_and_series_differ_beyond_colour():
    from satqnet_core.report.figures import _legend, _plot_curve, _plt

    plt = _plt()
    fig, axes = plt.subplots(1, 2)
    _plot_curve(axes[0], [1, 2, 3], [5.0, 2.0, math.inf], "A", "C0", i=0, se=[0.5, 0.2, math.nan])
    _plot_curve(axes[0], [1, 2, 3], [6.0, 3.0, 1.0], "B", "C1", i=1)
    _plot_curve(axes[1], [1, 2], [math.inf, math.inf], "C", "C2", i=2)  # never up anywhere
    _legend(axes)
    labels = [t.get_text() for t in axes[0].get_legend().get_texts()]
    assert labels == ["A", "B", "C (never)", "never reaches theta (triangle on the top edge)",
                      "+-1 SE of the plotted configuration"]
    a, b = axes[0].lines[:2]
    assert (a.get_marker(), a.get_linestyle()) != (b.get_marker(), b.get_linestyle())
    plt.close(fig)
