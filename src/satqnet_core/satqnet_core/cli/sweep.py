"""``satqnet sweep``: run a design-space sweep into a Parquet dataset.

Listed in :data:`satqnet_core.cli.VERBS`; the work is in
:mod:`satqnet_core.sweep`.
"""

import argparse
import sys

from .args import add_config_args, out_dir, positive_int

__all__ = ["register", "cmd_sweep"]


def _seed(text):
    """argparse type of --seed: an integer >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is not >= 0")
    return value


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
    p.add_argument("--sample", type=positive_int, metavar="N",
                   help="run a stratified random subsample of N configurations (at least one per block and "
                        "design family; deterministic per --seed)")
    p.add_argument("--seed", type=_seed, default=0, metavar="S", help="seed of --sample (default 0)")
    p.add_argument("--dry-run", action="store_true",
                   help="expand and validate, print the configuration counts, run nothing")
    p.add_argument("--cost-from", metavar="DIR",
                   help="estimate the sweep's core-hours from the measured wall times of a sample of it in DIR "
                        "(a sweep output directory, e.g. of --sample 300), per stratum, with a standard error "
                        "and the time on --workers workers; implies --dry-run")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)
    return p


def cmd_sweep(args):
    """Expand, validate and run a sweep; exit 1 when a configuration failed."""
    from pathlib import Path

    from ..sweep import ResultStore, default_out_dir, expand_sweep, load_sweep, run_sweep

    spec = load_sweep(args.sweep_file, base=args.config)
    points = expand_sweep(spec, args.overrides)
    if args.sample is not None:
        from ..sweep.sample import sample_points, strata

        n_all, n_strata = len(points), len(strata(points))
        points = sample_points(points, args.sample, args.seed)
        print(f"sample of {len(points)} out of {n_all} configurations ({n_strata} strata, seed {args.seed})")
    cost = _cost_from(points, args.cost_from) if args.cost_from else None
    out = Path(args.out) if args.out else default_out_dir(spec)
    if out.exists() or not (args.dry_run or args.cost_from):
        out_dir(out)
    store = ResultStore(out)
    cached = sum(1 for p in points if store.is_done(p.config_hash))
    per_block = ", ".join(f"{b.name} {sum(1 for p in points if b.name in p.blocks)}" for b in spec.blocks)
    sat_epochs = sum(p.cost for p in points)
    estimates = _preflight_points(points, args)
    print(f"sweep {spec.name}: {len(points)} configurations ({per_block}); "
          f"{cached} already in {out}; {sat_epochs:.3g} satellite-epochs in all")
    todo = [e for p, e in zip(points, estimates) if not store.is_done(p.config_hash)]
    workers = _fit_workers(todo, args) if todo else args.workers
    from ..sweep.fusion import fused_cost

    fc = fused_cost(points)
    print(f"fused: {fc['passes']} passes over {fc['satellite_epochs']:.3g} satellite-epochs (propagation and "
          f"visibility shared), {fc['edge_builders']} edge builders, {fc['forests']} window forests")
    if cost is not None:
        from ..sweep.cost import format_estimate

        print("\n".join(format_estimate(cost, args.cost_from, args.workers or _default_workers())))
    if args.dry_run or cost is not None:
        return 0
    outcome = run_sweep(points, out, spec=spec, workers=workers, dask=args.dask,
                        retry_failed=args.retry_failed, progress=not args.quiet)
    print(outcome.line(spec.name))
    sys.stdout.flush()
    if outcome.interrupted:
        return 130
    return 1 if outcome.failed else 0


def _cost_from(points, path):
    """:func:`~satqnet_core.sweep.cost.estimate_from_sample` of ``points`` from DIR; a bad DIR names --cost-from."""
    from ..errors import ConfigError
    from ..sweep.cost import estimate_from_sample

    try:
        return estimate_from_sample(points, path)
    except ConfigError as exc:
        raise ConfigError("--cost-from", path, exc.allowed) from None


def _default_workers():
    from ..sweep.runner import _default_workers as workers

    return workers()


def _preflight_points(points, args):
    """Preflight every configuration (caps and memory, :mod:`satqnet_core.budget`), naming the one refused."""
    from ..budget import BudgetError, preflight
    from ..errors import ConfigError

    out = []
    for p in points:
        where = ", ".join(f"{k}={v!r}" for k, v in p.values.items()) or "the base config"
        try:
            # local workers split the cores (one engine thread each at the default worker count)
            out.append(preflight(p.cfg, verb="sweep", yes=args.yes, stream=False, threads=1))
        except ConfigError as exc:
            raise ConfigError(f"{exc.key} (sweep point {where}, block {p.blocks[0]})", exc.value,
                              exc.allowed) from None
        except BudgetError as exc:
            raise BudgetError(f"sweep point {where} (block {p.blocks[0]}): {exc}") from None
    return out


def _fit_workers(estimates, args):
    """Print the sweep's estimate; fewer local workers when the largest configurations would not fit together.

    The configurations run longest first, so the largest ones share the
    machine: with W workers the W largest estimates must fit under the
    memory limit (:func:`satqnet_core.budget.memory_limit_bytes`). Unless
    ``--yes``, W is lowered until they do (at least 1: each one alone
    passed the preflight). A remote Dask cluster is not sized here.
    """
    from ..budget import format_bytes, format_duration, memory_limit_bytes

    asked = args.workers or _default_workers()
    sizes = sorted((e.memory_b for e in estimates), reverse=True)
    remote = bool(args.dask) and args.dask != "local"
    workers = asked
    if not remote and not args.yes:
        limit = memory_limit_bytes()
        while workers > 1 and sum(sizes[:workers]) > limit:
            workers -= 1
        if workers < asked:
            print(f"satqnet sweep: {asked} workers would need {format_bytes(sum(sizes[:asked]))} at once, above "
                  f"the limit of {format_bytes(limit)}; running {workers} (--yes keeps {asked})",
                  file=sys.stderr)
    top = sizes[:workers]
    print(f"estimated: largest configuration {format_bytes(top[0])}, {format_bytes(sum(top))} with "
          f"{workers} worker(s) at once; {format_duration(sum(e.time_s for e in estimates) / workers)} "
          f"of work on {workers} worker(s)")
    return workers if (args.workers or workers < asked) else None
