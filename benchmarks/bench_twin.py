"""Lockstep throughput of the ROS 2 twin against the batch engine (not a test).

Runs the baseline (config/baseline.yaml with a shorter horizon) three ways in
one go, on the same machine and config:

1. the batch engine (``run_trace``; a warm-up run first loads the numba
   cache, as every twin node process does at startup);
2. the twin in one process (four nodes, one executor);
3. the twin in four OS processes.

and prints epochs/s, the twin's steady rate (from the first to the last
metrics row, i.e. without process start-up and the forecast's first
look-ahead) and each as a ratio to the batch. The twins must also reproduce
the batch summary.json (timing aside); the script says so.

Usage::

    PYTHONPATH=src/satqnet_core:src/satqnet_ros python benchmarks/bench_twin.py \
        [--horizon-s 300] [--no-forecast] [--set key=value ...] [--json out.json]
"""

import argparse
import json
import os
import random
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
for sub in ("src/satqnet_core", "src/satqnet_ros"):
    if str(REPO / sub) not in sys.path:
        sys.path.insert(0, str(REPO / sub))
os.environ.setdefault("NUMBA_CACHE_DIR", str(REPO / ".numba_cache"))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# A domain of its own (1..100, as tests/conftest.py), so nothing else is heard.
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + (os.getpid() + random.randrange(100)) % 100))

__all__ = ["batch_rate", "twin_rate", "main"]


def batch_rate(cfg):
    """(summary without timing, epochs/s) of the batch engine on a resolved config."""
    from satqnet_core.engine import run_trace
    from satqnet_core.results import summarize
    from satqnet_core.scenario import Scenario

    scenario = Scenario.from_config(cfg)
    run_trace(scenario)  # warm-up: numba cache load
    t0 = time.perf_counter()
    trace = run_trace(scenario)
    rate = scenario.n_epochs / (time.perf_counter() - t0)
    counts = {"n_satellites": scenario.n_satellites, "n_stations": scenario.n_stations,
              "n_cities": scenario.n_cities, "period_s": scenario.constellation.primary_period_s}
    return summarize(trace, cfg, counts), rate


def twin_rate(overrides, processes, forecast, out_dir):
    """(summary without timing, timing block) of one lockstep twin run."""
    from satqnet_ros.twin import run_twin

    res = run_twin(None, overrides, processes=processes, out_dir=out_dir,
                   controller={"forecast": forecast}, progress=False)
    if res.returncode != 0:
        raise RuntimeError(f"twin run failed (status {res.returncode})")
    summary = dict(res.summary)
    timing = summary.pop("timing")
    timing["total_wall_s"] = res.wall_s
    return summary, timing


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--horizon-s", type=float, default=300.0)
    p.add_argument("--no-forecast", action="store_true", help="controller without waits/forecast")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--json", metavar="FILE", help="write the numbers as JSON")
    args = p.parse_args(argv)

    from satqnet_core.config import load_config

    windows = [w for w in (1, 10, 60, 3600, 14400) if w <= args.horizon_s]
    overrides = [f"time.horizon_s={args.horizon_s:g}", f"analysis.windows_s={windows}"] + args.overrides
    cfg = load_config(None, overrides)
    batch_summary, batch_eps = batch_rate(cfg)
    rows = {"batch": {"epochs_per_s": batch_eps}}
    with tempfile.TemporaryDirectory(prefix="bench_twin_") as tmp:
        for label, procs in (("one_process", False), ("four_processes", True)):
            summary, timing = twin_rate(overrides, procs, not args.no_forecast, Path(tmp) / label)
            rows[label] = dict(timing, parity=summary == batch_summary)
    K = int(round(args.horizon_s / cfg["time"]["step_s"]))
    print(f"baseline, {K} epochs, forecast {'off' if args.no_forecast else 'on'}, "
          f"ROS_DOMAIN_ID {os.environ['ROS_DOMAIN_ID']}")
    print(f"{'front end':<16}{'epochs/s':>10}{'steady':>10}{'ratio':>8}{'steady ratio':>14}  parity")
    print(f"{'batch':<16}{batch_eps:>10.1f}{'':>10}{1.0:>8.2f}{'':>14}")
    for label in ("one_process", "four_processes"):
        r = rows[label]
        print(f"{label:<16}{r['epochs_per_s']:>10.1f}{r['steady_epochs_per_s']:>10.1f}"
              f"{r['epochs_per_s'] / batch_eps:>8.2f}{r['steady_epochs_per_s'] / batch_eps:>14.2f}  "
              f"{'same summary' if r['parity'] else 'DIFFERENT SUMMARY'}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0 if all(rows[k]["parity"] for k in ("one_process", "four_processes")) else 1


if __name__ == "__main__":
    sys.exit(main())
