"""``satqnet run``: one simulation of a config, written as a run directory."""

import sys
import time
from pathlib import Path

from .args import add_config_args, config_from_args, preflight

__all__ = ["register", "cmd_run", "describe_scenario"]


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
    from ..plots import write_run_plots
    from ..results import RunDir, default_run_dir, format_summary_table, write_epochs_parquet
    from ..run import run_config
    from ..scenario import Scenario

    cfg = config_from_args(args)
    preflight(cfg, args, "run", plots=not args.no_plots)
    if args.out:
        RunDir.check(args.out, force=args.force)  # a bad --out fails now, not after the scenario
    t0 = time.perf_counter()
    scenario = Scenario.from_config(cfg)
    t_build = time.perf_counter() - t0
    print(describe_scenario(scenario))
    out = Path(args.out) if args.out else default_run_dir(cfg)
    run_dir = RunDir(out, cfg, force=args.force)
    bar = _Progress(scenario.n_epochs, "sim epochs", disable=args.quiet)
    try:
        result = run_config(cfg, progress=bar, scenario=scenario, threads=args.threads)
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


def _threads_arg(text):
    import argparse

    from ..engine import resolve_threads

    try:
        return resolve_threads(text, "--threads")
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def register(sub):
    """Add the ``run`` verb."""
    p = sub.add_parser("run", help="run one simulation (default: the baseline) and write a run directory")
    add_config_args(p)
    p.add_argument("--out", metavar="DIR", help="run directory (default runs/<UTC timestamp>-<config hash>)")
    p.add_argument("--force", action="store_true",
                   help="replace a finished run in --out (by default a finished run is never overwritten)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--threads", metavar="N", type=_threads_arg, default=None,
                   help="engine threads (default: SATQNET_THREADS, else every core); results never depend on it")
    p.set_defaults(func=cmd_run)
