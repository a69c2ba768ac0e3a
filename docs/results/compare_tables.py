"""Tables 1 and 2 (the paper's method) of several sweep results side by side (the experiments of FINDINGS.md).

Usage::

    python docs/results/compare_tables.py runs/sweeps/exp-4h runs/sweeps/exp-1h ... [--csv out.csv]

For each results directory: the medians over configurations of the p10/p50/p90 down-run durations at
theta 0.5, 0.7 and 0.9 with the N_eff range (Table 1; city criterion, W = 1 s), and tau_int of S and of
the LCC fraction, mean +- std over configurations, with the N_eff range (Table 2), computed by
``satqnet_core.report.envelopes.autocorrelation_tables`` exactly as `satqnet report` does.
"""

import argparse
import sys

import pandas as pd

from satqnet_core.report.envelopes import PAPER_TABLE1, PAPER_TABLE2, autocorrelation_tables
from satqnet_core.sweep import read_results


LABEL = {"average active-link strength S": "S tau_int s", "largest connected component fraction": "LCC tau_int s"}


def rows_of(path):
    res = read_results(path)
    by_th, ts = autocorrelation_tables(res["waits"], res["series"])
    out = {"results": str(path), "configs": int(res["series"]["config_hash"].nunique())}
    for th in PAPER_TABLE1:
        r = by_th[by_th["threshold"].round(6) == th]
        if not r.empty:
            r = r.iloc[0]
            out[f"theta {th:g}"] = (f"{r.p10_s:.1f} / {r.p50_s:.1f} / {r.p90_s:.1f} "
                                    f"({r.n_eff_min:.0f}-{r.n_eff_max:.0f})")
    for metric in PAPER_TABLE2:
        r = ts[ts["metric"] == metric]
        if not r.empty:
            r = r.iloc[0]
            out[LABEL[metric]] = (f"{r.tau_int_mean_s:.1f} +- {r.tau_int_std_s:.1f} "
                                                      f"({r.n_eff_min:.0f}-{r.n_eff_max:.0f})")
    return out


def paper_row():
    out = {"results": "paper (4 h)", "configs": ""}
    for th, r in PAPER_TABLE1.items():
        out[f"theta {th:g}"] = f"{r['p10_s']:g} / {r['p50_s']:g} / {r['p90_s']:g} ({r['n_eff'][0]}-{r['n_eff'][1]})"
    for metric, r in PAPER_TABLE2.items():
        out[LABEL[metric]] = (f"{r['tau_s'][0]:g} +- {r['tau_s'][1]:g} "
                                                  f"({r['n_eff'][0]}-{r['n_eff'][1]})")
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("results", nargs="+", help="sweep output directories")
    p.add_argument("--csv", help="also write the table as CSV")
    args = p.parse_args(argv)
    table = pd.DataFrame([paper_row()] + [rows_of(r) for r in args.results])
    cols = list(table.columns)
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for row in table.itertuples(index=False):
        print("| " + " | ".join("" if pd.isna(v) else str(v) for v in row) + " |")
    if args.csv:
        table.to_csv(args.csv, index=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
