"""Example scheduler: entanglement requests served with ``~/query_wait`` against a naive poller.

A request is (city pair, hold time, arrival epoch). The requests of one pair
are served one at a time in arrival order: a request is *ready* at
max(arrival, the epoch its pair is released); it *starts* at the first epoch
>= ready at which the two cities' stations are connected in G_k, and holds
the pair for its hold time. Latency = start - arrival, in sim seconds.

Two schedulers serve the same queue side by side on one running twin:

- **query**: once sim time reaches a request's arrival (and the pair is
  free), one ``~/query_wait`` call (cities = the pair, threshold 1.0,
  start = ready) returns the exact start epoch: the twin's engine knows the
  future, so the request starts at the first connected epoch;
- **naive**: watches ``cities/components`` every epoch; when it sees the pair
  connected at epoch k it starts the request at k + 1 (the earliest epoch a
  decision taken on an observation can act on), provided the pair is still
  connected then, else it goes on watching.

:func:`run_example` composes the twin (four nodes, lockstep) and the
scheduler in one process and returns both mean latencies;
``scheduler_example`` (the executable) prints them. Requests whose start
is never reached before the trace end count as unserved.
"""

import argparse
import math
import sys
from dataclasses import dataclass

import numpy as np
from rclpy.node import Node
from satqnet_interfaces.msg import Cities, CityComponents
from satqnet_interfaces.srv import QueryWait

from . import common
from .messages import SimTime
from .scheduler_api import QOS_SERVICE

__all__ = ["Request", "make_requests", "SchedulerExample", "run_example", "main"]


@dataclass
class Request:
    """One entanglement request; epochs are sim-time epochs of the twin."""

    city_a: str
    city_b: str
    hold_epochs: int
    arrival: int
    start: dict = None  # strategy -> start epoch (None: not started)

    @property
    def pair(self):
        return (self.city_a, self.city_b)


def make_requests(city_names, n_requests, n_epochs, seed=0, hold_epochs=(5, 10, 20), n_pairs=8):
    """A reproducible queue: ``n_requests`` over ``n_pairs`` random pairs, arrivals in the first half."""
    rng = np.random.default_rng(seed)
    pairs = []
    while len(pairs) < n_pairs:
        a, b = sorted(int(x) for x in rng.choice(len(city_names), 2, replace=False))
        if (a, b) not in pairs:
            pairs.append((a, b))
    out = []
    for _ in range(int(n_requests)):
        a, b = pairs[int(rng.integers(len(pairs)))]
        out.append(Request(city_names[a], city_names[b], int(rng.choice(hold_epochs)),
                           int(rng.integers(0, max(1, n_epochs // 2))), {}))
    return sorted(out, key=lambda r: r.arrival)


class SchedulerExample(Node):
    """Serves one request queue with both strategies (module docstring)."""

    def __init__(self, controller="/satqnet/controller_node", n_requests=40, seed=0, **kwargs):
        kwargs.setdefault("namespace", common.NAMESPACE)
        super().__init__("scheduler_example", **kwargs)
        self.n_requests, self.seed = int(n_requests), int(seed)
        self.requests = []
        self.k = -1
        self.calls = 0
        self._index = None
        self._query = self.create_client(QueryWait, f"{controller}/query_wait", qos_profile=QOS_SERVICE)
        self._free = {"query": {}, "naive": {}}  # pair -> epoch the pair is released
        self._busy = set()  # pairs with a query_wait call in flight
        self._watch = {}  # naive: pair -> epoch at which it saw the pair connected
        self.create_subscription(Cities, "cities", self._on_cities, common.QOS_LATCHED)
        self.create_subscription(CityComponents, "cities/components", self._on_components, common.QOS_TABLE)

    def _on_cities(self, msg):
        if self.requests:
            return
        names = [c.name for c in msg.cities]
        self._index = {c.name: c.id for c in msg.cities}
        self._names = names

    def setup(self, n_epochs, step_s, sim):
        """The run's size (from the config the twin runs) and its sim-time map."""
        self.n_epochs, self.step_s, self.sim = int(n_epochs), float(step_s), sim

    def _pending(self, strategy):
        """The head request of every pair not started yet, by strategy (arrival order)."""
        heads = {}
        for r in self.requests:
            if strategy not in r.start and r.pair not in heads:
                heads[r.pair] = r
        return heads.values()

    def _on_components(self, msg):
        if self._index is None:
            return
        if not self.requests:
            self.requests = make_requests(self._names, self.n_requests, self.n_epochs, self.seed)
        k = int(msg.k)
        if k <= self.k:
            return
        self.k = k
        labels = msg.labels
        for r in self._pending("naive"):
            ready = max(r.arrival, self._free["naive"].get(r.pair, 0))
            connected = labels[self._index[r.city_a]] == labels[self._index[r.city_b]]
            seen = self._watch.get(r.pair)
            if seen is not None and seen == k - 1 and connected and k >= ready:
                r.start["naive"] = k
                self._free["naive"][r.pair] = k + r.hold_epochs
                del self._watch[r.pair]
            elif connected and k >= ready:
                self._watch[r.pair] = k
        for r in self._pending("query"):
            ready = max(r.arrival, self._free["query"].get(r.pair, 0))
            if r.pair in self._busy or r.arrival > k or self._free["query"].get(r.pair, 0) > k:
                continue  # a scheduler learns of a request at its arrival, of a release when it happens
            self._busy.add(r.pair)
            req = QueryWait.Request(cities=[r.city_a, r.city_b], threshold=1.0, window_s=0.0,
                                    start=self.sim.stamp(ready))
            self.calls += 1
            self._query.call_async(req).add_done_callback(lambda f, r=r: self._on_answer(r, f))

    def _on_answer(self, r, future):
        self._busy.discard(r.pair)
        res = future.result()
        if res is None or not res.ok:
            self.get_logger().error(f"query_wait failed: {getattr(res, 'message', 'no response')}")
            r.start["query"] = None
            return
        if res.censored:
            r.start["query"] = None
            self._free["query"][r.pair] = self.n_epochs
            return
        r.start["query"] = int(res.epoch)
        self._free["query"][r.pair] = int(res.epoch) + r.hold_epochs

    def report(self):
        """Per strategy: served requests, unserved ones and the mean latency of the served, sim s."""
        out = {}
        for strategy in ("query", "naive"):
            lat = [(r.start[strategy] - r.arrival) * self.step_s for r in self.requests
                   if r.start.get(strategy) is not None]
            out[strategy] = {"served": len(lat), "unserved": len(self.requests) - len(lat),
                             "mean_latency_s": float(np.mean(lat)) if lat else math.nan}
        both = [r for r in self.requests if r.start.get("query") is not None and r.start.get("naive") is not None]
        out["both"] = {"served": len(both)}
        for strategy in ("query", "naive"):
            out["both"][f"{strategy}_mean_latency_s"] = (
                float(np.mean([(r.start[strategy] - r.arrival) * self.step_s for r in both])) if both else math.nan)
        out["query_wait_calls"] = self.calls
        return out


def run_example(overrides=(), n_requests=40, seed=0, config_file=None, timeout_s=600.0):
    """Run the twin (lockstep, one process) with the example scheduler; return :meth:`SchedulerExample.report`."""
    import time

    import rclpy
    from rclpy.parameter import Parameter

    from satqnet_core.config import load_config

    from .connectivity_node import ConnectivityNode
    from .controller_node import ControllerNode
    from .link_service_node import LinkServiceNode
    from .orbit_node import OrbitNode

    common.apply_dds_environment()
    cfg = load_config(config_file, list(overrides))
    base = [Parameter("config_file", value=str(config_file or ""))]
    if overrides:
        base.append(Parameter("overrides", Parameter.Type.STRING_ARRAY, [str(s) for s in overrides]))
    context = rclpy.Context()
    rclpy.init(args=["scheduler_example"], context=context)
    nodes = []
    try:
        for cls in (OrbitNode, LinkServiceNode, ConnectivityNode):
            nodes.append(cls(context=context, parameter_overrides=base + [Parameter("use_sim_time", value=True)]))
        ctl = ControllerNode(context=context, parameter_overrides=base + [
            Parameter("write_run_dir", value=False), Parameter("start_paused", value=True)])
        sched = SchedulerExample(n_requests=n_requests, seed=seed, context=context)
        sched.setup(ctl.n_epochs, ctl.step_s, SimTime.from_config(cfg))
        nodes += [ctl, sched]
        ex = common.make_executor("single", context)
        for n in nodes:
            ex.add_node(n)
        t0 = time.monotonic()
        # start once the scheduler has the city table and hears the components
        while sched._index is None or ctl.count_subscribers("cities/components") < 1:
            ex.spin_once(timeout_sec=0.05)
        ctl.paused = False  # the controller's timer publishes epoch 0 now
        while not ctl.done.done() or sched._busy:
            ex.spin_once(timeout_sec=0.05)
            if time.monotonic() - t0 > timeout_s:
                raise TimeoutError(f"the example run took longer than {timeout_s:g} s")
        rep = sched.report()
        rep["requests"] = sched.requests
        return rep
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=context)


def main(args=None):
    """Executable ``scheduler_example``: print both schedulers' mean latency."""
    p = argparse.ArgumentParser(prog="scheduler_example", description=__doc__.splitlines()[0])
    p.add_argument("--config", default=None, help="run config YAML (default: the baseline)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
    p.add_argument("--requests", type=int, default=40)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(args)
    rep = run_example(a.set, a.requests, a.seed, a.config)
    for s in ("query", "naive"):
        r = rep[s]
        print(f"{s:>6}: {r['served']} served, {r['unserved']} unserved, mean latency {r['mean_latency_s']:.2f} s")
    both = rep["both"]
    print(f"served by both ({both['served']}): query {both['query_mean_latency_s']:.2f} s, "
          f"naive {both['naive_mean_latency_s']:.2f} s")
    print(f"query_wait calls: {rep['query_wait_calls']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
