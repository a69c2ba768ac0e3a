"""Consumers of the twin: wait_for_subscribers before epoch 0, the latest records for late joiners.

A scheduler named in ``wait_for_subscribers`` gets every epoch from k = 0
(the controller holds epoch 0 until its subscription is matched); a
subscriber that joins after the run asks for transient-local durability and
still gets the latest records of ``metrics`` and ``waits``.
"""

import pathlib
import sys

import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
pytest.importorskip("rclpy")
try:
    import satqnet_ros  # noqa: F401
except ImportError:  # source checkout without the colcon install space
    sys.path.insert(0, str(REPO_ROOT / "src" / "satqnet_ros"))

from rosutil import spin_until  # noqa: E402

SMALL = ["time.horizon_s=120", "constellation.planes=12", "constellation.sats_per_plane=10",
         "analysis.windows_s=[1, 10, 60]"]
DEADLINE_S = 60.0  # bounds a broken test; measures nothing


def test_wait_for_subscribers_and_late_joiners(rclpy_context, tmp_path):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from satqnet_interfaces.msg import Metrics, Waits

    from satqnet_ros import common
    from satqnet_ros.connectivity_node import ConnectivityNode
    from satqnet_ros.controller_node import ControllerNode
    from satqnet_ros.link_service_node import LinkServiceNode
    from satqnet_ros.orbit_node import OrbitNode
    from satqnet_ros.twin import node_parameters

    params = node_parameters(None, SMALL, {"wait_for_subscribers": ["scheduler"], "forecast": False,
                                           "shutdown_when_done": False, "out_dir": str(tmp_path / "run")})
    nodes = []
    for name, cls in (("orbit_node", OrbitNode), ("link_service_node", LinkServiceNode),
                      ("connectivity_node", ConnectivityNode), ("controller_node", ControllerNode)):
        p = [Parameter(k, Parameter.Type.STRING_ARRAY, list(v)) if k == "overrides" else Parameter(k, value=v)
             for k, v in params[name].items()]
        nodes.append(cls(context=rclpy_context, parameter_overrides=p))
    ctl = nodes[-1]
    ex = SingleThreadedExecutor(context=rclpy_context)
    for n in nodes:
        ex.add_node(n)
    extra = []
    try:
        spin_until(ex, lambda: False, 3.0)
        assert ctl.k_pub == -1  # no scheduler yet: epoch 0 waits
        assert "scheduler does not subscribe /satqnet/metrics" in ctl._watch_text
        scheduler = rclpy.create_node("scheduler", context=rclpy_context)
        extra.append(scheduler)
        ex.add_node(scheduler)
        got = []
        scheduler.create_subscription(Metrics, "/satqnet/metrics", lambda m: got.append(int(m.k)), common.QOS_TABLE)
        assert spin_until(ex, lambda: ctl.finished, DEADLINE_S)
        assert spin_until(ex, lambda: set(got) == set(range(ctl.n_epochs)), 5.0), sorted(set(got))[:5]
        assert got[0] == 0  # from the first epoch on

        late = rclpy.create_node("late_joiner", context=rclpy_context)
        extra.append(late)
        ex.add_node(late)
        late_metrics, late_waits = [], []
        late.create_subscription(Metrics, "/satqnet/metrics", late_metrics.append, common.QOS_RESULTS)
        late.create_subscription(Waits, "/satqnet/waits", late_waits.append, common.QOS_RESULTS)
        assert spin_until(ex, lambda: len(late_metrics) == ctl.n_epochs and late_waits, DEADLINE_S)
        assert int(late_metrics[-1].k) == ctl.n_epochs - 1
    finally:
        ex.shutdown()
        for n in nodes + extra:
            n.destroy_node()
