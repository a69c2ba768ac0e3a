"""``satqnet report``: envelope analyses, figures and a Markdown/HTML report of a sweep.

Listed in :data:`satqnet_core.cli.VERBS`; the work is in
:mod:`satqnet_core.report`.
"""

import argparse

from .args import out_dir, positive_float

__all__ = ["register", "cmd_report"]


def _float_list(text):
    try:
        values = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers") from None
    if not values:
        raise argparse.ArgumentTypeError("an empty list")
    return values


def register(subparsers):
    """Add the ``report`` verb to the ``satqnet`` parser."""
    p = subparsers.add_parser(
        "report", help="envelope analyses, figures (PNG + CSV) and a Markdown/HTML report of sweep results",
        description="Read a sweep's Parquet dataset and write report.md, report.html, figures/*.png and "
                    "data/*.csv (budget envelopes, latency-conditioned strength, lattice, autocorrelation).")
    p.add_argument("results", metavar="RESULTS", help="sweep output directory (holding results/)")
    p.add_argument("--out", metavar="DIR", help="report folder (default RESULTS/report)")
    p.add_argument("--criterion", choices=("city", "lcc"), default="city",
                   help="connectivity criterion of the waits (default city)")
    p.add_argument("--window-s", type=positive_float, default=1.0,
                   help="memory window W of the up/down series, s (default 1)")
    p.add_argument("--w-max-s", type=positive_float, default=1.0,
                   help="latency bound W_max of the latency-conditioned strength, s (default 1)")
    p.add_argument("--budgets", type=_float_list, default=(1250, 2500, 5000), metavar="B1,B2,...",
                   help="satellite budgets of the per-threshold panels (default 1250,2500,5000)")
    p.add_argument("--terminal-budgets", type=_float_list, default=(5000, 10000, 15000), metavar="B1,B2,...",
                   help="terminal budgets N_sat x T of the service panels (default 5000,10000,15000)")
    p.add_argument("--dpi", type=int, default=110, help="PNG resolution (default 110)")
    p.add_argument("--no-station-map", dest="station_map", action="store_false",
                   help="skip the station map (a snapped lattice may need the land mask)")
    p.add_argument("--no-snap-counts", dest="snap_counts", action="store_false",
                   help="do not compute land-snapped station counts over alpha for the lattice figure "
                        "(the first run loads the land mask: ~1 GB, seconds per new alpha)")
    p.add_argument("--keep-results", action="store_true",
                   help="also write a compact copy of the results (one Parquet file per table, sweep.json) into "
                        "the report folder, so `satqnet report <that folder>` regenerates the report from it")
    p.set_defaults(func=cmd_report)
    return p


def cmd_report(args):
    """Write the report of a sweep's results."""
    from pathlib import Path

    from ..report import ReportOptions, write_report

    opts = ReportOptions(criterion=args.criterion, window_s=args.window_s, w_max_s=args.w_max_s,
                         budgets=tuple(args.budgets), terminal_budgets=tuple(args.terminal_budgets),
                         station_map=args.station_map, dpi=args.dpi)
    if not args.snap_counts:
        opts.snap_alphas = ()
    from ..errors import ConfigError

    if not Path(args.results).is_dir():
        raise ConfigError("RESULTS", args.results, "a sweep output directory (holding results/)")
    out = out_dir(Path(args.out) if args.out else Path(args.results) / "report")
    if args.keep_results:
        from ..sweep import compact_results

        compact_results(args.results, out)
    md = write_report(args.results, out, opts)
    print(f"report: {md} (and report.html, {len(list((out / 'figures').glob('*.png')))} figures, "
          f"CSV in {out / 'data'})")
    return 0
