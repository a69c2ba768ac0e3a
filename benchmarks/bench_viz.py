"""Cost of watching the twin: lockstep with and without markers + MCAP recording + Foxglove (not a test).

Runs the baseline (config/baseline.yaml with a shorter horizon) in one
process, alternately plain and with the viz node, the MCAP recorder and the
Foxglove WebSocket server attached (``satqnet twin --record --foxglove``),
``--repeat`` times each, on the same machine and config; prints the steady
epochs/s of each, the slowdown (best of each kind), the MCAP size per epoch
and projected to a 4 h run (14400 epochs), and whether both runs reproduce
the same summary.

Usage::

    PYTHONPATH=src/satqnet_core:src/satqnet_ros python benchmarks/bench_viz.py [--horizon-s 600] [--json out.json]
"""

import argparse
import json
import os
import random
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
for sub in ("src/satqnet_core", "src/satqnet_ros"):
    if str(REPO / sub) not in sys.path:
        sys.path.insert(0, str(REPO / sub))
os.environ.setdefault("NUMBA_CACHE_DIR", str(REPO / ".numba_cache"))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + (os.getpid() + random.randrange(100)) % 100))


def _free_port():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run(overrides, out_dir, watched):
    """One lockstep run; watched = what ``satqnet twin --record --foxglove`` attaches."""
    import argparse

    from satqnet_ros.twin import run_twin
    from satqnet_ros.twin_extras import add_twin_arguments, twin_attachments

    attachments = []
    if watched:
        p = argparse.ArgumentParser()
        add_twin_arguments(p)
        args = p.parse_args(["--record", "--foxglove", f"127.0.0.1:{_free_port()}"])
        attachments = twin_attachments(args, out_dir, None, overrides)
    import time

    cpu0 = time.process_time()  # all threads of this process: the work the watchers add, whatever the load
    res = run_twin(None, overrides, out_dir=out_dir, progress=False, attachments=attachments)
    cpu_s = time.process_time() - cpu0
    if res.returncode != 0:
        raise RuntimeError(f"twin run failed (status {res.returncode})")
    summary = dict(res.summary)
    timing = summary.pop("timing")
    mcap = Path(out_dir) / "twin.mcap"
    return summary, {"steady_epochs_per_s": timing["steady_epochs_per_s"], "wall_s": res.wall_s, "cpu_s": cpu_s,
                     "mcap_bytes": mcap.stat().st_size if mcap.exists() else None}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--horizon-s", type=float, default=600.0)
    p.add_argument("--repeat", type=int, default=2)
    p.add_argument("--json", metavar="FILE")
    args = p.parse_args(argv)
    windows = [w for w in (1, 10, 60, 3600, 14400) if w <= args.horizon_s]
    overrides = [f"time.horizon_s={args.horizon_s:g}", f"analysis.windows_s={windows}"]
    K = int(round(args.horizon_s))
    rows = {"plain": [], "watched": []}
    summaries = {}
    with tempfile.TemporaryDirectory(prefix="bench_viz_") as tmp:
        for i in range(args.repeat):
            for label in ("plain", "watched"):
                s, t = run(overrides, Path(tmp) / f"{label}{i}", label == "watched")
                summaries[label] = s
                rows[label].append(t)
                print(f"{label:<8} run {i}: {t['steady_epochs_per_s']:.1f} epochs/s steady, wall {t['wall_s']:.1f} s, "
                      f"CPU {t['cpu_s']:.1f} s"
                      + (f", MCAP {t['mcap_bytes'] / 1e6:.1f} MB" if t["mcap_bytes"] else ""), flush=True)
    best = {k: max(r["steady_epochs_per_s"] for r in v) for k, v in rows.items()}
    slowdown = 1.0 - best["watched"] / best["plain"]
    cpu = {k: min(r["cpu_s"] for r in v) for k, v in rows.items()}
    extra_cpu = cpu["watched"] / cpu["plain"] - 1.0
    per_epoch = rows["watched"][-1]["mcap_bytes"] / K
    out = {"epochs": K, "best_steady_epochs_per_s": best, "slowdown": slowdown, "min_cpu_s": cpu,
           "extra_cpu": extra_cpu,
           "mcap_bytes_per_epoch": per_epoch, "mcap_gb_per_4h": per_epoch * 14400 / 1e9,
           "same_summary": summaries["plain"] == summaries["watched"], "runs": rows}
    print(f"baseline, {K} epochs: plain {best['plain']:.1f}, watched {best['watched']:.1f} epochs/s steady "
          f"-> slowdown {100 * slowdown:.1f} %; CPU {cpu['plain']:.1f} -> {cpu['watched']:.1f} s "
          f"({100 * extra_cpu:+.1f} %); MCAP {per_epoch / 1e3:.1f} kB/epoch = "
          f"{out['mcap_gb_per_4h']:.2f} GB per 4 h; same summary: {out['same_summary']}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
