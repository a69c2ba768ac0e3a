"""``satqnet sweep``: run a design-space sweep into a Parquet dataset.

Listed in :data:`satqnet_core.cli.VERBS`; the work is in
:mod:`satqnet_core.sweep`.
"""

import sys

from .args import add_config_args, positive_int

__all__ = ["register", "cmd_sweep"]


def register(subparsers):
    """Add the ``sweep`` verb to the ``satqnet`` parser."""
    p = subparsers.add_parser(
        "sweep", help="run a design-space sweep (process pool or Dask) into a Parquet dataset",
        description="Expand a sweep file into configurations, validate all of them, and run those not "
                    "already in the output directory; each finished configuration is written as it "
                    "completes, so an interrupted sweep resumes where it stopped. Exit status 1 when a "
                    "configuration failed (recorded under results/errors and retried by a rerun).")
    p.add_argument("sweep_file", metavar="SWEEP.yaml",
                   help="sweep file, or a preset name from config/sweeps/ (paper, paper-lite)")
    add_config_args(p)
    p.add_argument("--out", metavar="DIR", help="output directory (default runs/sweeps/<sweep name>)")
    p.add_argument("--workers", type=positive_int, metavar="N",
                   help="worker processes (default: all cores; with --dask local, LocalCluster workers)")
    p.add_argument("--dask", metavar="tcp://HOST:PORT|local",
                   help="run on a Dask cluster: a scheduler address, or 'local' for a LocalCluster on 127.0.0.1")
    p.add_argument("--no-retry-failed", dest="retry_failed", action="store_false",
                   help="skip configurations recorded as failed instead of retrying them")
    p.add_argument("--dry-run", action="store_true",
                   help="expand and validate, print the configuration counts, run nothing")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)
    return p


def cmd_sweep(args):
    """Expand, validate and run a sweep; exit 1 when a configuration failed."""
    from pathlib import Path

    from ..sweep import ResultStore, default_out_dir, expand_sweep, load_sweep, run_sweep

    spec = load_sweep(args.sweep_file, base=args.config)
    points = expand_sweep(spec, args.overrides)
    out = Path(args.out) if args.out else default_out_dir(spec)
    store = ResultStore(out)
    cached = sum(1 for p in points if store.is_done(p.config_hash))
    per_block = ", ".join(f"{b.name} {sum(1 for p in points if b.name in p.blocks)}" for b in spec.blocks)
    sat_epochs = sum(p.cost for p in points)
    print(f"sweep {spec.name}: {len(points)} configurations ({per_block}); "
          f"{cached} already in {out}; {sat_epochs:.3g} satellite-epochs in all")
    from ..sweep.fusion import fused_cost

    fc = fused_cost(points)
    print(f"fused: {fc['passes']} passes over {fc['satellite_epochs']:.3g} satellite-epochs (propagation and "
          f"visibility shared), {fc['edge_builders']} edge builders, {fc['forests']} window forests")
    if args.dry_run:
        return 0
    outcome = run_sweep(points, out, spec=spec, workers=args.workers, dask=args.dask,
                        retry_failed=args.retry_failed, progress=not args.quiet)
    print(outcome.line(spec.name))
    sys.stdout.flush()
    if outcome.interrupted:
        return 130
    return 1 if outcome.failed else 0
