"""The ``satqnet`` command line: a thin layer, one verb per function.

Every verb accepts ``--config FILE`` and ``--set key.path=value`` (any
config key); bad input is reported as one line naming the key, the value and
what is allowed, with exit status 2 and nothing computed lost.
"""

import argparse
import csv
import sys
import time
from pathlib import Path

from . import __version__
from .errors import SatqnetError

__all__ = ["main", "build_parser", "positive_float", "positive_int"]


def positive_float(text):
    """argparse type: a number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{value:g} is not > 0")
    return value


def positive_int(text):
    """argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is not >= 1")
    return value


def _add_config_args(p):
    p.add_argument("--config", metavar="FILE", help="run config YAML (default: the embedded config/baseline.yaml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override any config key, e.g. --set time.horizon_s=600 (repeatable)")


def _load(args):
    from .config import load_config

    return load_config(args.config, args.overrides)


def cmd_grid(args):
    """Write the ground-station lattice as CSV."""
    from .scenario import build_ground

    cfg = _load(args)
    stations = build_ground(cfg)
    rec = stations.to_records()
    cols = ["id", "lat_deg", "lon_deg", "row", "snapped", "x_m", "y_m", "z_m"]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for i in range(len(rec["id"])):
            row = []
            for c in cols:
                v = rec[c][i]
                if c in ("lat_deg", "lon_deg"):
                    row.append(f"{float(v):.6f}")
                elif c in ("x_m", "y_m", "z_m"):
                    row.append(f"{float(v):.3f}")
                elif c == "snapped":
                    row.append(int(bool(v)))
                else:
                    row.append(int(v))
            w.writerow(row)
    g = cfg["ground"]
    print(f"{len(rec['id'])} stations (alpha {g['alpha']:g}, d_eq {g['d_eq_km']:g} km, land {g['land']}) -> {out}")
    return 0


def describe_scenario(scenario):
    """Short text description of the lattice and constellation."""
    c = scenario.constellation
    lines = [f"constellation: {c.n_satellites} satellites in {len(c.shells)} shell(s)"]
    for s in c.shells:
        lines.append(f"  shell h = {s.altitude_km:g} km, i = {s.inclination_deg:g} deg, "
                     f"{s.planes} planes x {s.sats_per_plane} satellites")
    st = scenario.stations
    lines.append(f"ground: {scenario.n_stations} stations ({int(st.snapped.sum())} snapped to land), "
                 f"{scenario.n_cities} cities on {len(set(scenario.city_station.tolist()))} stations")
    lines.append(f"service: {scenario.policy.upper()} T = {scenario.terminals}; "
                 f"{scenario.n_epochs} epochs of {scenario.step_s:g} s")
    return "\n".join(lines)


class _Progress:
    """tqdm progress bar in simulated time (epochs and epochs/s)."""

    def __init__(self, total, desc, disable=False):
        from tqdm import tqdm

        self.bar = tqdm(total=total, desc=desc, unit="epoch", dynamic_ncols=True, disable=disable,
                        mininterval=0.5, file=sys.stderr)

    def __call__(self, n):
        self.bar.update(n)

    def close(self):
        self.bar.close()


def cmd_run(args):
    """Run one simulation and write its run directory."""
    from .plots import write_run_plots
    from .results import RunDir, default_run_dir, format_summary_table, write_epochs_parquet
    from .run import run_config
    from .scenario import Scenario

    cfg = _load(args)
    t0 = time.perf_counter()
    scenario = Scenario.from_config(cfg)
    t_build = time.perf_counter() - t0
    print(describe_scenario(scenario))
    out = Path(args.out) if args.out else default_run_dir(cfg)
    run_dir = RunDir(out, cfg)
    bar = _Progress(scenario.n_epochs, "sim epochs", disable=args.quiet)
    try:
        result = run_config(cfg, progress=bar, scenario=scenario)
    except KeyboardInterrupt:
        bar.close()
        run_dir.mark_interrupted("KeyboardInterrupt before the last epoch")
        print(f"\ninterrupted: {out} is marked INCOMPLETE (no summary written)", file=sys.stderr)
        return 130
    bar.close()
    trace, summary = result.trace, result.summary
    timing = dict(result.timing, scenario_s=t_build)
    timing["epochs_per_s"] = scenario.n_epochs / max(timing["total_s"], 1e-9)
    write_epochs_parquet(trace, run_dir.path / "epochs.parquet")
    if not args.no_plots:
        write_run_plots(run_dir.path, trace, scenario, summary)
    timing["wall_s"] = time.perf_counter() - t0
    summary["timing"] = {k: round(float(v), 4) for k, v in timing.items()}
    run_dir.write_summary(summary)
    run_dir.finish()
    print()
    print(format_summary_table(summary))
    print()
    print(f"wall {timing['wall_s']:.1f} s ({timing['epochs_per_s']:.0f} epochs/s in the engine)")
    print(f"run directory: {out}")
    return 0


def build_parser():
    parser = argparse.ArgumentParser(
        prog="satqnet",
        description="Digital twin and design-space simulator for satellite-serviced quantum-network backbones.")
    parser.add_argument("--version", action="version", version=f"satqnet {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("grid", help="write the ground-station lattice as CSV")
    _add_config_args(p)
    p.add_argument("--out", default="stations.csv", help="output CSV (default stations.csv)")
    p.set_defaults(func=cmd_grid)

    p = sub.add_parser("run", help="run one simulation (default: the baseline) and write a run directory")
    _add_config_args(p)
    p.add_argument("--out", metavar="DIR", help="run directory (default runs/<UTC timestamp>-<config hash>)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_run)

    for mod in ("sweep", "report", "twin", "monitor", "bench"):
        try:
            m = __import__(f"satqnet_core.cli_{mod}", fromlist=["register"])
        except ImportError:
            continue
        m.register(sub, _add_config_args)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except SatqnetError as exc:
        print(f"satqnet {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"satqnet {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
