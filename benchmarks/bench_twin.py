"""Lockstep throughput of the ROS 2 twin against the batch engine (not a test).

Runs the baseline (config/baseline.yaml with a shorter horizon) three ways in
one go, on the same machine and config:

1. the batch engine (``run_trace``; a warm-up run first loads the numba
   cache, as every twin node process does at startup);
2. the twin in one process (four nodes, one executor);
3. the twin in four OS processes;

each twin with every ``--windows`` value of the controller's
``lockstep_window`` (1 = one epoch in flight, the previous code path; the
default adds the current default), all in the same run.

and prints epochs/s, the twin's steady rate (from the first to the last
metrics row, i.e. without process start-up and the forecast's first
look-ahead) and each as a ratio to the batch. The twins must also reproduce
the batch summary.json (timing aside); the script says so.

Usage::

    PYTHONPATH=src/satqnet_core:src/satqnet_ros python benchmarks/bench_twin.py \
        [--horizon-s 300] [--no-forecast] [--windows 1,8] [--processes one,four] [--set key=value ...]
        [--json out.json]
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
    """(summary without timing, epochs/s) of the batch engine on a resolved config (``run_config``)."""
    from satqnet_core.run import run_config

    run_config(cfg)  # warm-up: numba cache load
    t0 = time.perf_counter()
    result = run_config(cfg)
    rate = result.scenario.n_epochs / (time.perf_counter() - t0)
    return {k: v for k, v in result.summary.items() if k != "timing"}, rate


def twin_rate(overrides, processes, forecast, out_dir, window=None):
    """(summary without timing, timing block) of one lockstep twin run."""
    from satqnet_ros.twin import run_twin

    controller = {"forecast": forecast}
    if window is not None:
        controller["lockstep_window"] = int(window)
    res = run_twin(None, overrides, processes=processes, out_dir=out_dir, controller=controller, progress=False)
    if res.returncode != 0:
        raise RuntimeError(f"twin run failed (status {res.returncode})")
    summary = dict(res.summary)
    timing = summary.pop("timing")
    summary.pop("integrity", None)  # the twin's own block (held, rejected, forged ...)
    timing["total_wall_s"] = res.wall_s
    return summary, timing


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--horizon-s", type=float, default=300.0)
    p.add_argument("--no-forecast", action="store_true", help="controller without waits/forecast")
    p.add_argument("--windows", default=None, help="comma-separated lockstep_window values (default: 1 and the "
                   "controller's default)")
    p.add_argument("--processes", default="one,four", help="comma-separated: one, four (default both)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--json", metavar="FILE", help="write the numbers as JSON")
    args = p.parse_args(argv)

    from satqnet_core.config import load_config

    windows = [w for w in (1, 10, 60, 3600, 14400) if w <= args.horizon_s]
    overrides = [f"time.horizon_s={args.horizon_s:g}", f"analysis.windows_s={windows}"] + args.overrides
    from satqnet_ros.common import LOCKSTEP_WINDOW_DEFAULT

    windows_w = sorted({int(w) for w in args.windows.split(",")} if args.windows else {1, LOCKSTEP_WINDOW_DEFAULT})
    kinds = [k.strip() for k in args.processes.split(",")]
    if not kinds or any(k not in ("one", "four") for k in kinds):
        p.error(f"--processes: {args.processes!r}; allowed: one, four, or both comma-separated")
    cfg = load_config(None, overrides)
    batch_summary, batch_eps = batch_rate(cfg)
    rows = {"batch": {"epochs_per_s": batch_eps}}
    labels = []
    with tempfile.TemporaryDirectory(prefix="bench_twin_") as tmp:
        for kind in kinds:
            for w in windows_w:
                label = f"{'one_process' if kind == 'one' else 'four_processes'} w={w}"
                summary, timing = twin_rate(overrides, kind == "four", not args.no_forecast,
                                            Path(tmp) / label.replace(" ", "_").replace("=", ""), w)
                rows[label] = dict(timing, parity=summary == batch_summary, lockstep_window=w)
                labels.append(label)
    K = int(round(args.horizon_s / cfg["time"]["step_s"]))
    print(f"baseline, {K} epochs, forecast {'off' if args.no_forecast else 'on'}, "
          f"ROS_DOMAIN_ID {os.environ['ROS_DOMAIN_ID']}")
    print(f"{'front end':<22}{'epochs/s':>10}{'steady':>10}{'ratio':>8}{'steady ratio':>14}  parity")
    print(f"{'batch':<22}{batch_eps:>10.1f}{'':>10}{1.0:>8.2f}{'':>14}")
    for label in labels:
        r = rows[label]
        print(f"{label:<22}{r['epochs_per_s']:>10.1f}{r['steady_epochs_per_s']:>10.1f}"
              f"{r['epochs_per_s'] / batch_eps:>8.2f}{r['steady_epochs_per_s'] / batch_eps:>14.2f}  "
              f"{'same summary' if r['parity'] else 'DIFFERENT SUMMARY'}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0 if all(rows[k]["parity"] for k in labels) else 1


if __name__ == "__main__":
    sys.exit(main())
