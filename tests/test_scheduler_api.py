"""The twin as a service for schedulers: typed topics, query_wait, get_path, await_connectivity.

The four nodes run in one process on the test's own domain (conftest), on a
120 s scenario with 480 satellites, where city pairs come and go. Expected
answers come from the batch trace (all cities at the configured thresholds)
and from satqnet_core.queries, whose exactness against networkx references
is tests/test_queries.py's subject.
"""

import math
import pathlib
import sys

import numpy as np
import pytest

pytest.importorskip("rclpy")
REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
try:
    import satqnet_ros  # noqa: F401
except ImportError:  # source checkout without the colcon install space
    sys.path.insert(0, str(REPO_ROOT / "src" / "satqnet_ros"))

from action_msgs.msg import GoalStatus  # noqa: E402
from builtin_interfaces.msg import Time  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosutil import spin_until  # noqa: E402
from satqnet_interfaces.action import AwaitConnectivity  # noqa: E402
from satqnet_interfaces.msg import Cities, CityComponents, Metrics, Waits  # noqa: E402
from satqnet_interfaces.srv import GetPath, QueryWait  # noqa: E402
from std_srvs.srv import SetBool  # noqa: E402

from satqnet_core.config import load_config  # noqa: E402
from satqnet_core.engine import run_trace  # noqa: E402
from satqnet_core.queries import QueryEngine  # noqa: E402
from satqnet_core.results import summarize  # noqa: E402
from satqnet_core.scenario import Scenario  # noqa: E402
from satqnet_core.waits import forward_waits  # noqa: E402
from satqnet_ros import common, messages  # noqa: E402
from satqnet_ros.connectivity_node import ConnectivityNode  # noqa: E402
from satqnet_ros.controller_node import ControllerNode  # noqa: E402
from satqnet_ros.link_service_node import LinkServiceNode  # noqa: E402
from satqnet_ros.orbit_node import OrbitNode  # noqa: E402
from satqnet_ros.scheduler_api import QOS_FEEDBACK, QOS_SERVICE  # noqa: E402

QCFG = ["time.horizon_s=120", "constellation.planes=24", "constellation.sats_per_plane=20",
        "analysis.windows_s=[1, 10, 60]"]
DEADLINE_S = 120.0  # bounds a broken test on 2 shared cores; measures nothing
NS = "/satqnet/controller_node"


@pytest.fixture(scope="module")
def batch():
    cfg = load_config(None, QCFG)
    scenario = Scenario.from_config(cfg)
    trace = run_trace(scenario)
    return {"cfg": cfg, "scenario": scenario, "trace": trace, "summary": summarize(trace, cfg, scenario.counts()),
            "engine": QueryEngine(Scenario.from_config(cfg)), "sim": messages.SimTime.from_config(cfg)}


def _params(extra=None, sim_time=True):
    out = [Parameter("overrides", Parameter.Type.STRING_ARRAY, QCFG)]
    if sim_time:
        out.append(Parameter("use_sim_time", value=True))
    for k, v in (extra or {}).items():
        out.append(Parameter(k, value=v))
    return out


class _Twin:
    """Pipeline + controller + probe node on one executor."""

    def __init__(self, ctx, tmp_path, **ctl):
        import rclpy

        ctl.setdefault("out_dir", str(tmp_path / "run"))
        self.nodes = [OrbitNode(context=ctx, parameter_overrides=_params()),
                      LinkServiceNode(context=ctx, parameter_overrides=_params()),
                      ConnectivityNode(context=ctx, parameter_overrides=_params())]
        self.ctl = ControllerNode(context=ctx, parameter_overrides=_params(ctl, sim_time=False))
        self.probe = rclpy.create_node("probe", context=ctx)
        self.nodes += [self.ctl, self.probe]
        self.ex = SingleThreadedExecutor(context=ctx)
        for n in self.nodes:
            self.ex.add_node(n)
        self.pause = self.probe.create_client(SetBool, f"{NS}/pause")
        self.query = self.probe.create_client(QueryWait, f"{NS}/query_wait", qos_profile=QOS_SERVICE)
        self.get_path = self.probe.create_client(GetPath, f"{NS}/get_path", qos_profile=QOS_SERVICE)

    def until(self, predicate, timeout_s=DEADLINE_S):
        return spin_until(self.ex, predicate, timeout_s)

    def call(self, client, request):
        assert self.until(client.service_is_ready), f"{client.srv_name} not available"
        future = client.call_async(request)
        assert self.until(future.done)
        return future.result()

    def close(self):
        self.ex.shutdown()
        for n in self.nodes:
            n.destroy_node()


@pytest.fixture
def twin(rclpy_context, tmp_path):
    made = []

    def make(**ctl):
        t = _Twin(rclpy_context, tmp_path, **ctl)
        made.append(t)
        return t

    yield make
    for t in made:
        t.close()


def _without_timing(summary):
    return {k: v for k, v in summary.items() if k not in ("timing", "integrity")}


def _wait_request(cities=(), threshold=1.0, window_s=0.0, start=None):
    r = QueryWait.Request(cities=list(cities), threshold=float(threshold), window_s=float(window_s))
    if start is not None:
        r.start = start
    return r


def _pairs(batch):
    """City pairs (computed, not hard-coded) with a finite wait > 0 from epoch 0, and with none at all."""
    q, n = batch["engine"], batch["scenario"].n_cities
    finite, never = [], []
    for a in range(n):
        for b in range(a + 1, n):
            w = q.wait(np.array([a, b]), 1.0, 1, 0).wait_s
            if 5.0 <= w <= 60.0:
                finite.append((a, b))
            elif math.isinf(w):
                never.append((a, b))
        if len(finite) >= 2 and never:
            break
    assert finite and never
    return finite, never


def test_typed_topics_cities_and_components(twin, batch):
    t = twin(start_paused=True)
    got = {"cities": [], "components": {}, "metrics": {}, "waits": []}
    p = t.probe
    p.create_subscription(CityComponents, "/satqnet/cities/components",
                          lambda m: got["components"].setdefault(m.k, m), common.QOS_TABLE)
    p.create_subscription(Metrics, "/satqnet/metrics", lambda m: got["metrics"].setdefault(m.k, m), common.QOS_TABLE)
    p.create_subscription(Waits, "/satqnet/waits", got["waits"].append, common.QOS_TABLE)
    t.until(lambda: False, timeout_s=0.5)
    # a late joiner gets the latched city table
    p.create_subscription(Cities, "/satqnet/cities", got["cities"].append, common.QOS_LATCHED)
    assert t.until(lambda: bool(got["cities"]))
    sc = batch["scenario"]
    table = got["cities"][0].cities
    assert [c.id for c in table] == list(range(sc.n_cities))
    assert [c.station for c in table] == sc.city_station.tolist()
    assert [c.name for c in table] == [str(x) for x in sc.cities.name]
    assert t.call(t.pause, SetBool.Request(data=False)).success
    assert t.until(lambda: t.ctl.done.done())
    assert _without_timing(t.ctl.summary) == batch["summary"]
    assert t.until(lambda: len(got["components"]) == sc.n_epochs and len(got["metrics"]) == sc.n_epochs)
    trace = batch["trace"]
    labels = batch["engine"].labels(0, sc.n_epochs)[:, sc.city_station]
    total = sc.n_cities * (sc.n_cities - 1) // 2
    for k in range(sc.n_epochs):
        lab = np.asarray(got["components"][k].labels)
        assert np.array_equal(lab, labels[k])
        # one comparison per pair: the pairs they connect are the batch's city_pairs
        same = lab[:, None] == lab[None, :]
        assert (int(same.sum()) - sc.n_cities) // 2 == round(trace.city_frac[k] * total)
        m = got["metrics"][k]
        assert (m.city_frac, m.lcc_frac, m.n_edges) == (trace.city_frac[k], trace.lcc_frac[k], trace.n_edges[k])
        assert list(m.up) == [bool(trace.up(c, ti, 0)[k]) for c in ("city", "lcc")
                              for ti in range(len(trace.thresholds))]
    last = got["waits"][-1]
    assert len(last.entries) == 2 * len(trace.thresholds) * len(trace.windows_n)


def test_query_wait_and_get_path_answer_exactly(twin, batch):
    t = twin(start_paused=True)
    sc, trace, sim, q = batch["scenario"], batch["trace"], batch["sim"], batch["engine"]
    finite, never = _pairs(batch)
    names = q.city_names
    # all cities, a configured threshold and window, several starts: the batch's forward waits
    for wi, n in enumerate(trace.windows_n):
        for ti in (0, len(trace.thresholds) - 1):
            expected = forward_waits(trace.up("city", ti, wi), sc.step_s)
            for k in (0, 17, sc.n_epochs - 1):
                r = t.call(t.query, _wait_request((), trace.thresholds[ti], n * sc.step_s, sim.stamp(k)))
                assert r.ok, r.message
                assert r.wait_s == expected[k] and r.censored == math.isinf(expected[k])
    # a pair by names, now (= t_start while paused before epoch 0)
    a, b = finite[0]
    r = t.call(t.query, _wait_request([names[a], names[b]], 1.0))
    expected = q.wait(np.array([a, b]), 1.0, 1, 0)
    assert r.ok and (r.wait_s, r.epoch, r.censored) == (expected.wait_s, expected.epoch, False)
    r = t.call(t.query, _wait_request([str(x) for x in never[0]], 1.0, 0.0, sim.stamp(3)))
    assert r.ok and r.censored and math.isinf(r.wait_s)
    # an off-grid stamp is the epoch in effect then
    off = Time(sec=sim.stamp(20).sec, nanosec=sim.stamp(20).nanosec + 400_000_000)
    r = t.call(t.query, _wait_request([names[a], names[b]], 1.0, 0.0, off))
    assert r.ok and r.wait_s == q.wait(np.array([a, b]), 1.0, 1, 20).wait_s

    k = expected.epoch
    for metric in ("", "widest", "hops"):
        r = t.call(t.get_path, GetPath.Request(city_a=names[a], city_b=names[b], stamp=sim.stamp(k), metric=metric))
        p = q.path(a, b, k, metric or "widest")
        assert r.ok, r.message
        assert (r.epoch, list(r.stations), list(r.satellites), list(r.rates_hz)) == (
            k, p.stations, p.satellites, p.rates_hz)
        assert r.bottleneck_hz == min(r.rates_hz)
    r = t.call(t.get_path, GetPath.Request(city_a=names[never[0][0]], city_b=names[never[0][1]]))
    assert not r.ok and "no path" in r.message


BAD_QUERIES = [
    (dict(cities=["Atlantis", "London"]), "cities"),
    (dict(cities=["London", "London"]), "cities"),
    (dict(cities=["London"]), "cities"),
    (dict(threshold=0.0), "threshold"),
    (dict(threshold=1.0000001), "threshold"),
    (dict(threshold=float("nan")), "threshold"),
    (dict(window_s=1.5), "window_s"),
    (dict(window_s=1e9), "window_s"),
    (dict(window_s=-1.0), "window_s"),
    (dict(start=Time(sec=1, nanosec=0)), "start"),  # before t_start
    (dict(start="after"), "start"),
]


def _bad_query(spec, sim, n_epochs):
    kw = dict(spec)
    if kw.get("start") == "after":
        kw["start"] = sim.stamp(n_epochs + 5)
    return _wait_request(**kw)


def test_a_flood_of_bad_requests_leaves_the_run_bit_identical(twin, batch):
    t = twin(start_paused=True)
    sim, K = batch["sim"], batch["scenario"].n_epochs
    assert t.until(t.query.service_is_ready) and t.until(t.get_path.service_is_ready)
    for spec, key in BAD_QUERIES:  # each one line naming its field
        r = t.call(t.query, _bad_query(spec, sim, K))
        assert not r.ok and r.message.startswith(key + " = ") and "\n" not in r.message, r.message
    for req, key in ((GetPath.Request(city_a="London", city_b="Atlantis"), "city_b"),
                     (GetPath.Request(city_a="London", city_b="London"), "city_b"),
                     (GetPath.Request(city_a="London", city_b="Paris", metric="fastest"), "metric"),
                     (GetPath.Request(city_a="London", city_b="Paris", stamp=sim.stamp(K)), "stamp")):
        r = t.call(t.get_path, req)
        assert not r.ok and r.message.startswith(key + " = "), r.message
    futures, mid_run = [], [0]
    rng = np.random.default_rng(11)

    def answered(f):
        if 0 <= t.ctl.k_pub < K - 1:
            mid_run[0] += 1

    for i in range(1000):
        if i == 500:
            assert t.call(t.pause, SetBool.Request(data=False)).success
        if i % 4 == 3:
            f = t.get_path.call_async(GetPath.Request(city_a="London", city_b=str(10**6 + i)))
        else:
            spec, _ = BAD_QUERIES[int(rng.integers(len(BAD_QUERIES)))]
            f = t.query.call_async(_bad_query(spec, sim, K))
        f.add_done_callback(answered)
        futures.append(f)
        # a scheduler in a hurry, but one within the service queues' depth
        assert t.until(lambda: sum(not f.done() for f in futures) < 50)
    assert t.until(lambda: all(f.done() for f in futures) and t.ctl.done.done())
    assert not any(f.result().ok for f in futures)
    assert t.ctl.scheduler.rejected >= 1000
    assert mid_run[0] > 0  # some were answered while the run was going
    assert t.ctl.done.result() == 0
    assert _without_timing(t.ctl.summary) == batch["summary"]


def test_await_connectivity_feedback_result_cancel_and_several_goals(twin, batch):
    t = twin(start_paused=True)
    sc, q = batch["scenario"], batch["engine"]
    names = q.city_names
    finite, never = _pairs(batch)
    client = ActionClient(t.probe, AwaitConnectivity, f"{NS}/await_connectivity",
                          feedback_sub_qos_profile=QOS_FEEDBACK)
    assert t.until(lambda: client.server_is_ready())
    feedback = {}

    def send(cities, threshold=1.0, window_s=0.0, deadline_s=0.0, tag=None):
        goal = AwaitConnectivity.Goal(cities=list(cities), threshold=threshold, window_s=window_s,
                                      deadline_s=deadline_s)
        fb = feedback.setdefault(tag, [])
        future = client.send_goal_async(goal, feedback_callback=lambda m: fb.append(m.feedback))
        assert t.until(future.done)
        return future.result()

    assert not send(["London", "Atlantis"], tag="bad").accepted
    assert not send(["London", "Paris"], threshold=2.0, tag="bad").accepted
    assert not send(["London", "Paris"], deadline_s=-1.0, tag="bad").accepted
    goals = {}
    for tag, (a, b) in (("met0", finite[0]), ("met1", finite[-1])):
        goals[tag] = send([names[a], names[b]], tag=tag)
    goals["deadline"] = send([names[x] for x in never[0]], deadline_s=5.0, tag="deadline")
    goals["cancel"] = send([names[x] for x in never[0]], tag="cancel")
    assert all(h.accepted for h in goals.values())
    results = {tag: h.get_result_async() for tag, h in goals.items()}
    assert t.call(t.pause, SetBool.Request(data=False)).success
    assert t.until(lambda: len(feedback["cancel"]) >= 3)
    cancel = goals["cancel"].cancel_goal_async()
    assert t.until(lambda: cancel.done() and all(f.done() for f in results.values()))
    assert results["cancel"].result().status == GoalStatus.STATUS_CANCELED
    assert t.until(lambda: t.ctl.done.done())
    assert _without_timing(t.ctl.summary) == batch["summary"]  # goals change nothing of the run

    for tag in ("met0", "met1"):
        a, b = finite[0] if tag == "met0" else finite[-1]
        expected = q.wait(np.array([a, b]), 1.0, 1, 0)
        res = results[tag].result()
        assert res.status == GoalStatus.STATUS_SUCCEEDED
        r = res.result
        assert r.met and r.epoch == expected.epoch and r.wait_s == expected.wait_s
        (pp,) = r.paths
        p = q.path(a, b, expected.epoch)
        assert (pp.city_a, pp.city_b, pp.connected, list(pp.stations)) == (names[a], names[b], True, p.stations)
        fb = feedback[tag]
        assert [f.epoch for f in fb] == list(range(len(fb)))  # one per epoch from the start
        assert [f.predicted_wait_s for f in fb] == [(expected.epoch - f.epoch) * sc.step_s for f in fb]
    res = results["deadline"].result()
    assert res.status == GoalStatus.STATUS_SUCCEEDED and not res.result.met and res.result.epoch == 5
    assert all(math.isinf(f.predicted_wait_s) for f in feedback["deadline"])


def test_example_scheduler_starts_each_request_at_its_first_connected_epoch(ros_domain_id, batch):
    from satqnet_ros.scheduler_example import run_example

    rep = run_example(QCFG, n_requests=16, seed=3, timeout_s=DEADLINE_S)
    q, reqs = batch["engine"], rep["requests"]
    free = {}
    for r in reqs:  # arrival order: replay the query scheduler's rule with the core engine
        ready = max(r.arrival, free.get(r.pair, 0))
        if ready >= q.n_epochs:  # its pair is busy to the trace end
            assert r.start.get("query") is None and r.start.get("naive") is None
            continue
        ans = q.wait(q.city_set([r.city_a, r.city_b]), 1.0, 1, ready)
        assert r.start["query"] == ans.epoch
        free[r.pair] = q.n_epochs if ans.censored else ans.epoch + r.hold_epochs
        if r.start.get("naive") is not None:
            # the naive one acts an epoch after an observation: never earlier than the exact start
            assert r.start["query"] is not None and r.start["naive"] > r.start["query"]
    assert rep["query"]["served"] >= rep["naive"]["served"] >= 1
    assert rep["both"]["query_mean_latency_s"] < rep["both"]["naive_mean_latency_s"]


def test_services_and_action_under_the_events_executor(rclpy_context, tmp_path, batch):
    # `satqnet twin` spins rclpy's EventsExecutor by default: the action server and services must work there
    import rclpy

    ex = common.make_executor("events", rclpy_context)
    if "Events" not in type(ex).__name__:
        pytest.skip("this rclpy has no EventsExecutor")
    nodes = [c(context=rclpy_context, parameter_overrides=_params()) for c in (OrbitNode, LinkServiceNode,
                                                                              ConnectivityNode)]
    ctl = ControllerNode(context=rclpy_context, parameter_overrides=_params(
        {"start_paused": True, "out_dir": str(tmp_path / "run")}, sim_time=False))
    probe = rclpy.create_node("probe", context=rclpy_context)
    nodes += [ctl, probe]
    try:
        for n in nodes:
            ex.add_node(n)
        q, names = batch["engine"], batch["engine"].city_names
        (a, b), = _pairs(batch)[0][:1]
        qw = probe.create_client(QueryWait, f"{NS}/query_wait", qos_profile=QOS_SERVICE)
        client = ActionClient(probe, AwaitConnectivity, f"{NS}/await_connectivity",
                              feedback_sub_qos_profile=QOS_FEEDBACK)
        assert spin_until(ex, lambda: qw.service_is_ready() and client.server_is_ready(), DEADLINE_S)
        f = qw.call_async(_wait_request([names[a], names[b]]))
        assert spin_until(ex, f.done, DEADLINE_S)
        expected = q.wait(np.array([a, b]), 1.0, 1, 0)
        assert f.result().ok and f.result().epoch == expected.epoch
        fb = []
        g = client.send_goal_async(AwaitConnectivity.Goal(cities=[names[a], names[b]], threshold=1.0),
                                   feedback_callback=lambda m: fb.append(m.feedback.epoch))
        assert spin_until(ex, g.done, DEADLINE_S) and g.result().accepted
        r = g.result().get_result_async()
        ctl.paused = False  # the controller's timer publishes epoch 0
        assert spin_until(ex, r.done, DEADLINE_S)
        assert r.result().status == GoalStatus.STATUS_SUCCEEDED and r.result().result.epoch == expected.epoch
        assert fb == list(range(expected.epoch))
        assert spin_until(ex, ctl.done.done, DEADLINE_S)
        assert _without_timing(ctl.summary) == batch["summary"]
    finally:
        ex.shutdown()
        for n in nodes:
            n.destroy_node()
