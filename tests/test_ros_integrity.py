"""Forged messages never turn into a silent wrong summary (issue 15).

A lockstep twin (four nodes in this process) is paused mid-run, an outside
node publishes one of the forged messages of the issue, the run resumes:
the controller ends it with status 1 and one ``integrity failure`` line (or,
if nothing touched the result, its summary equals the batch one). Content
checks refuse NaN/inf rates and out-of-range ids with a counted reason.
"""

import math
import pathlib
import sys

import numpy as np
import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
pytest.importorskip("rclpy")
try:
    import satqnet_ros  # noqa: F401
except ImportError:  # source checkout without the colcon install space
    sys.path.insert(0, str(REPO_ROOT / "src" / "satqnet_ros"))

from rosutil import spin_until  # noqa: E402

from satqnet_core.config import load_config  # noqa: E402
from satqnet_core.engine import run_trace  # noqa: E402
from satqnet_core.results import summarize  # noqa: E402
from satqnet_core.scenario import Scenario  # noqa: E402
from satqnet_ros.integrity import check_edge_rows  # noqa: E402

SMALL = ["time.horizon_s=120", "constellation.planes=12", "constellation.sats_per_plane=10",
         "analysis.windows_s=[1, 10, 60]"]
DEADLINE_S = 60.0  # bounds a broken test; measures nothing


@pytest.fixture(scope="module")
def batch_summary():
    cfg = load_config(None, SMALL)
    scenario = Scenario.from_config(cfg)
    return summarize(run_trace(scenario), cfg, scenario.counts())


def _nodes(context, **controller):
    from rclpy.parameter import Parameter

    from satqnet_ros.connectivity_node import ConnectivityNode
    from satqnet_ros.controller_node import ControllerNode
    from satqnet_ros.link_service_node import LinkServiceNode
    from satqnet_ros.orbit_node import OrbitNode
    from satqnet_ros.twin import node_parameters

    params = node_parameters(None, SMALL, controller)
    out = []
    for name, cls in (("orbit_node", OrbitNode), ("link_service_node", LinkServiceNode),
                      ("connectivity_node", ConnectivityNode), ("controller_node", ControllerNode)):
        p = [Parameter(k, Parameter.Type.STRING_ARRAY, list(v)) if k == "overrides" else Parameter(k, value=v)
             for k, v in params[name].items()]
        out.append(cls(context=context, parameter_overrides=p))
    return out


def _forged(kind, sim, k):
    """(message type, topic, message) of one forgery of issue 15, relative to the current epoch k."""
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import PointCloud2

    from satqnet_ros import messages

    if kind == "empty edges 30 epochs ahead":
        return PointCloud2, "/satqnet/edges", messages.to_cloud(np.zeros(0, messages.EDGE_DTYPE), sim.stamp(k + 30))
    if kind == "clock jump":
        return Clock, "/clock", sim.clock(k + 60)
    if kind == "NaN and inf rates":
        rows = np.zeros(2, messages.EDGE_DTYPE)
        rows["station_b"] = 1
        rows["rate_hz"] = [math.nan, math.inf]
        return PointCloud2, "/satqnet/edges", messages.to_cloud(rows, sim.stamp(k + 1))
    if kind == "forged metrics row":
        from satqnet_interfaces.msg import Metrics

        msg = Metrics(k=k + 1, mean_rate_hz=1e9)
        msg.header.stamp = sim.stamp(k + 1)
        msg.header.frame_id = messages.FRAME_ID
        return Metrics, "/satqnet/metrics", msg
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["empty edges 30 epochs ahead", "clock jump", "NaN and inf rates",
                                  "forged metrics row"])
def test_a_forged_message_ends_a_lockstep_run_with_one_line(kind, rclpy_context, tmp_path, capfd,
                                                            batch_summary):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from satqnet_ros import common, messages

    nodes = _nodes(rclpy_context, start_paused=True, resend_timeout_s=0.5, forecast=False,
                   out_dir=str(tmp_path / "run"))
    ctl = nodes[-1]
    forger = rclpy.create_node("forger", context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    for n in nodes + [forger]:
        ex.add_node(n)
    try:
        assert spin_until(ex, lambda: ctl.watch.beats_after(0.0), DEADLINE_S)
        for _ in range(10):  # paused lockstep: ten epochs through the pipeline
            k = ctl.k_pub + 1
            ctl.paused = True
            ctl._publish_epoch(k)
            assert spin_until(ex, lambda k=k: ctl.got_metrics[k], DEADLINE_S)
        sim = messages.SimTime.from_config(ctl.cfg)
        msg_type, topic, msg = _forged(kind, sim, ctl.k_pub)
        qos = common.QOS_CLOCK if msg_type.__name__ == "Clock" else common.QOS_TABLE
        pub = forger.create_publisher(msg_type, topic, qos)
        assert spin_until(ex, lambda: pub.get_subscription_count() >= 1, DEADLINE_S)
        pub.publish(msg)
        spin_until(ex, lambda: False, 0.3)
        ctl.paused = False
        ctl._advance()
        assert spin_until(ex, ctl.done.done, DEADLINE_S)
    finally:
        ex.shutdown()
        for n in nodes + [forger]:
            n.destroy_node()
    err = capfd.readouterr().err
    if ctl.done.result() == 0:  # nothing forged touched the result: then it is the batch one
        assert {k: v for k, v in ctl.summary.items() if k not in ("timing", "integrity")} == batch_summary
        return
    assert ctl.done.result() == 1
    lines = [line for line in err.splitlines() if "integrity failure" in line]
    assert len(lines) == 1, err
    assert "/forger" in lines[0] and "lockstep" in lines[0]
    assert ctl.summary is None and not (tmp_path / "run" / "summary.json").exists()
    assert "integrity failure" in (tmp_path / "run" / "INCOMPLETE").read_text()
    if kind == "NaN and inf rates":
        assert nodes[2].rejected >= 1 and "not finite" in err


@pytest.mark.parametrize("mutate, words", [
    (lambda r: r["rate_hz"].__setitem__(0, math.nan), "not finite"),
    (lambda r: r["rate_hz"].__setitem__(0, -1.0), "not finite and >= 0"),
    (lambda r: r["station_b"].__setitem__(0, 10 ** 6), "station index"),
    (lambda r: r["satellite"].__setitem__(0, 10 ** 6), "satellite index"),
])
def test_edge_content_checks(mutate, words):
    from satqnet_ros import messages

    rows = np.zeros(3, messages.EDGE_DTYPE)
    rows["station_b"] = 1
    rows["rate_hz"] = 5.0
    assert check_edge_rows(rows, 10, 20) is None
    mutate(rows)
    assert words in check_edge_rows(rows, 10, 20)


def test_a_clean_lockstep_run_has_a_zero_integrity_block(rclpy_context, tmp_path, batch_summary):
    from rclpy.executors import SingleThreadedExecutor

    nodes = _nodes(rclpy_context, forecast=False, out_dir=str(tmp_path / "run"))
    ex = SingleThreadedExecutor(context=rclpy_context)
    for n in nodes:
        ex.add_node(n)
    try:
        assert spin_until(ex, nodes[-1].done.done, DEADLINE_S)
    finally:
        ex.shutdown()
        for n in nodes:
            n.destroy_node()
    ctl = nodes[-1]
    assert ctl.done.result() == 0
    block = ctl.summary["integrity"]
    assert (block["held"], block["rejected"], block["forged"]) == (0, 0, 0)
    assert {k: v for k, v in ctl.summary.items() if k not in ("timing", "integrity")} == batch_summary
