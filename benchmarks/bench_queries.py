"""Latency of ~/query_wait and ~/get_path on the baseline while the twin runs in lockstep (not a test).

Two twin runs on the same machine and config (config/baseline.yaml with a
shorter horizon; one process, lockstep, forecast on with lookahead_s = 600):

1. without queries;
2. with a client in another OS process sending ``--rate-hz`` requests per
   wall second, alternating ``query_wait`` (a random pair of cities,
   threshold 1.0, W = dt, start = now: exact to the trace end) and
   ``get_path`` (a random pair, now, widest).

Prints p50/p99 round-trip latency of each service (client side, so DDS
included), the run's slowdown (wall time and steady epochs/s of run 2
against run 1) and whether both runs wrote the same summary (timing aside).

Usage::

    source install/setup.bash
    python benchmarks/bench_queries.py [--horizon-s 900] [--rate-hz 20] [--json out.json]
"""

import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("NUMBA_CACHE_DIR", str(REPO / ".numba_cache"))
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + (os.getpid() + random.randrange(100)) % 100))

__all__ = ["client", "main"]
NS = "/satqnet/controller_node"


def client(rate_hz, out_path, seed=0, startup_timeout_s=300.0):
    """Send requests at ``rate_hz`` until the controller's services disappear; write latencies (s) as JSON."""
    import numpy as np
    import rclpy
    from satqnet_interfaces.msg import Cities
    from satqnet_interfaces.srv import GetPath, QueryWait

    from satqnet_ros import common
    from satqnet_ros.scheduler_api import QOS_SERVICE

    common.apply_dds_environment()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("bench_client", context=ctx)
    ex = common.make_executor("single", ctx)
    ex.add_node(node)
    cities = []
    node.create_subscription(Cities, "/satqnet/cities", lambda m: cities.extend(c.name for c in m.cities),
                             common.QOS_LATCHED)
    qw = node.create_client(QueryWait, f"{NS}/query_wait", qos_profile=QOS_SERVICE)
    gp = node.create_client(GetPath, f"{NS}/get_path", qos_profile=QOS_SERVICE)
    t0 = time.monotonic()
    while not (cities and qw.service_is_ready() and gp.service_is_ready()):
        ex.spin_once(timeout_sec=0.05)
        if time.monotonic() - t0 > startup_timeout_s:
            raise SystemExit("bench client: no twin")
    rng = np.random.default_rng(seed)
    out = {"query_wait": [], "get_path": [], "not_ok": 0}
    period = 1.0 / rate_hz
    i, t_next, missing = 0, time.monotonic(), 0
    out["started_wall"] = time.time()
    while missing < 20:  # the twin is gone once its services are for a second
        if not (qw.service_is_ready() and gp.service_is_ready()):
            missing += 1
            ex.spin_once(timeout_sec=0.05)
            continue
        missing = 0
        a, b = (cities[int(x)] for x in rng.choice(len(cities), 2, replace=False))
        kind = "query_wait" if i % 2 == 0 else "get_path"
        if kind == "query_wait":
            fut = qw.call_async(QueryWait.Request(cities=[a, b], threshold=1.0))
        else:
            fut = gp.call_async(GetPath.Request(city_a=a, city_b=b))
        t_send = time.perf_counter()
        while not fut.done() and time.perf_counter() - t_send < 2.0:
            ex.spin_once(timeout_sec=0.001)
        if fut.done():
            out[kind].append(time.perf_counter() - t_send)
            out["not_ok"] += (kind == "query_wait" and not fut.result().ok)
        i += 1
        t_next += period
        time.sleep(max(0.0, t_next - time.monotonic()))
    Path(out_path).write_text(json.dumps(out))
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def _twin(overrides, out_dir):
    from satqnet_ros.twin import run_twin

    res = run_twin(None, overrides, processes=False, out_dir=out_dir,
                   controller={"lookahead_s": 600.0}, progress=False, executor="single")
    return res.summary


def _pct(xs, q):
    import numpy as np

    return float(np.percentile(np.asarray(xs) * 1e3, q)) if xs else float("nan")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--horizon-s", type=float, default=900.0)
    p.add_argument("--rate-hz", type=float, default=20.0)
    p.add_argument("--repeats", type=int, default=1, help="quiet/loaded pairs, alternated (medians reported)")
    p.add_argument("--json", help="write the numbers here")
    p.add_argument("--client", metavar="OUT", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.client:
        client(a.rate_hz, a.client)
        return 0
    overrides = [f"time.horizon_s={a.horizon_s:g}", "analysis.windows_s=[1, 10, 60]"]
    import numpy as np

    runs = {"quiet": [], "loaded": []}
    lat = {"query_wait": [], "get_path": [], "not_ok": 0}
    same = True
    with tempfile.TemporaryDirectory(prefix="bench_queries_") as tmp:
        for rep in range(a.repeats):
            quiet = _twin(overrides, Path(tmp) / f"quiet{rep}")
            lat_path = Path(tmp) / f"latency{rep}.json"
            proc = subprocess.Popen([sys.executable, __file__, "--rate-hz", str(a.rate_hz),
                                     "--client", str(lat_path)])
            try:
                loaded = _twin(overrides, Path(tmp) / f"loaded{rep}")
                proc.wait(timeout=120)
            finally:
                if proc.poll() is None:
                    proc.kill()
            one = json.loads(lat_path.read_text())
            for key in ("query_wait", "get_path"):
                lat[key] += one[key]
            lat["not_ok"] += one["not_ok"]
            runs["quiet"].append(quiet["timing"])
            runs["loaded"].append(loaded["timing"])
            diff = sorted(k for k in set(quiet) | set(loaded)
                          if k != "timing" and quiet.get(k) != loaded.get(k))
            if diff:
                print(f"run {rep}: the summaries differ in {diff}: "
                      + "; ".join(f"{k}: {quiet.get(k)} / {loaded.get(k)}" for k in diff if k == "integrity"),
                      file=sys.stderr)
            same &= not diff

    def med(kind, key):
        return float(np.median([t[key] for t in runs[kind]]))

    tq = {key: med("quiet", key) for key in ("wall_s", "steady_epochs_per_s")}
    tl = {key: med("loaded", key) for key in ("wall_s", "steady_epochs_per_s")}
    res = {
        "repeats": a.repeats,
        "each_steady_epochs_per_s": {k: [t["steady_epochs_per_s"] for t in v] for k, v in runs.items()},
        "config": "baseline", "horizon_s": a.horizon_s, "rate_hz": a.rate_hz, "lookahead_s": 600.0,
        "query_wait_ms": {"n": len(lat["query_wait"]), "p50": _pct(lat["query_wait"], 50),
                          "p99": _pct(lat["query_wait"], 99)},
        "get_path_ms": {"n": len(lat["get_path"]), "p50": _pct(lat["get_path"], 50),
                        "p99": _pct(lat["get_path"], 99)},
        "wall_s": {"quiet": tq["wall_s"], "loaded": tl["wall_s"]},
        "steady_epochs_per_s": {"quiet": tq["steady_epochs_per_s"], "loaded": tl["steady_epochs_per_s"]},
        "slowdown_steady": tq["steady_epochs_per_s"] / tl["steady_epochs_per_s"] - 1.0,
        "same_summary": same,
        "query_not_ok": lat["not_ok"],
    }
    print(json.dumps(res, indent=2))
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
