"""The twin names what is missing and recovers from a killed stage.

- A missing stage is named, by node, in the log and in /diagnostics (WARN or
  ERROR, the same words) within resend_timeout_s; a stage on another config
  is named and refused (epoch 0 never goes out).
- kill -9 of any stage in the middle of a lockstep run, then a restart of it,
  still ends with the batch summary: orbit and link-service nodes get the
  clock again, a fresh connectivity node is re-driven from its first epoch, a
  new controller resets the leftover connectivity node and runs from t_start.
  The seconds from the restart to the next metrics are printed (pytest -s),
  never asserted.
"""

import json
import pathlib
import signal
import subprocess
import sys
import time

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
from satqnet_ros.twin import child_env, node_command, node_parameters, write_params_file  # noqa: E402

SMALL = ["time.horizon_s=300", "constellation.planes=12", "constellation.sats_per_plane=10",
         "analysis.windows_s=[1, 10, 60]"]
NODES = ("orbit_node", "link_service_node", "connectivity_node", "controller_node")
DEADLINE_S = 120.0  # bounds a broken test (process start-up on 2 shared cores); measures nothing


@pytest.fixture(scope="module")
def batch_summary():
    cfg = load_config(None, SMALL)
    scenario = Scenario.from_config(cfg)
    return summarize(run_trace(scenario), cfg, scenario.counts())


def _params(overrides=SMALL, **controller):
    return node_parameters(None, overrides, controller)


def _in_process(context, names, overrides=SMALL, **controller):
    from rclpy.parameter import Parameter

    from satqnet_ros.connectivity_node import ConnectivityNode
    from satqnet_ros.controller_node import ControllerNode
    from satqnet_ros.link_service_node import LinkServiceNode
    from satqnet_ros.orbit_node import OrbitNode

    classes = dict(zip(NODES, (OrbitNode, LinkServiceNode, ConnectivityNode, ControllerNode)))
    params = _params(overrides, **controller)
    nodes = []
    for name in names:
        p = [Parameter(k, Parameter.Type.STRING_ARRAY, list(v)) if k == "overrides" else Parameter(k, value=v)
             for k, v in params[name].items()]
        nodes.append(classes[name](context=context, parameter_overrides=p))
    return nodes


def _diagnostics(probe, statuses):
    from diagnostic_msgs.msg import DiagnosticArray

    probe.create_subscription(DiagnosticArray, "/diagnostics",
                              lambda m: statuses.update({s.name: s for s in m.status}), 10)


@pytest.mark.parametrize("missing", NODES)
def test_a_missing_stage_is_named_in_the_log_and_the_diagnostics(rclpy_context, missing, capfd):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.executors import SingleThreadedExecutor

    names = [n for n in NODES if n != missing]
    nodes = _in_process(rclpy_context, names, resend_timeout_s=0.5, write_run_dir=False, forecast=False)
    probe = rclpy.create_node("probe", context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    for n in nodes + [probe]:
        ex.add_node(n)
    statuses = {}
    _diagnostics(probe, statuses)
    reporter = "orbit_node" if missing == "controller_node" else "controller_node"
    words = f"{missing} is missing"

    def named():
        st = statuses.get(f"satqnet: /satqnet/{reporter}")
        return st is not None and words in st.message and st.level >= DiagnosticStatus.WARN

    try:
        assert spin_until(ex, named, 30.0), {k: v.message for k, v in statuses.items()}
    finally:
        ex.shutdown()
        for n in nodes + [probe]:
            n.destroy_node()
    if missing != "controller_node":
        assert nodes[-1].k_pub == -1  # epoch 0 never went out
    assert words in capfd.readouterr().err


def test_a_stage_on_another_config_is_named_and_refused(rclpy_context, capfd):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.executors import SingleThreadedExecutor

    from satqnet_core.config import config_hash

    other = [*SMALL[:-1], "analysis.windows_s=[1, 10]"]
    nodes = (_in_process(rclpy_context, ["orbit_node"])
             + _in_process(rclpy_context, ["link_service_node"], overrides=other)
             + _in_process(rclpy_context, ["connectivity_node", "controller_node"], resend_timeout_s=0.5,
                           write_run_dir=False, forecast=False))
    probe = rclpy.create_node("probe", context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    for n in nodes + [probe]:
        ex.add_node(n)
    statuses = {}
    _diagnostics(probe, statuses)
    words = (f"link_service_node runs config {config_hash(load_config(None, other))}, "
             f"the controller {config_hash(load_config(None, SMALL))}: refused")

    def named():
        st = statuses.get("satqnet: /satqnet/controller_node")
        return st is not None and words in st.message and st.level == DiagnosticStatus.ERROR

    try:
        assert spin_until(ex, named, 30.0), {k: v.message for k, v in statuses.items()}
        assert nodes[-1].k_pub == -1
    finally:
        ex.shutdown()
        for n in nodes + [probe]:
            n.destroy_node()
    assert words in capfd.readouterr().err


class _Twin:
    """Four node processes; logs to files (a pipe nobody reads could stall a node)."""

    def __init__(self, tmp_path):
        self.dir = tmp_path
        self.env = child_env()
        self.procs = {}
        self.n = 0

    def params(self, tag, **controller):
        return write_params_file(self.dir / f"{tag}.yaml", _params(**controller))

    def start(self, name, params_file):
        self.n += 1
        log = open(self.dir / f"{name}.{self.n}.log", "w")
        self.procs[name] = subprocess.Popen(node_command(name, params_file), env=self.env,
                                            stdout=subprocess.DEVNULL, stderr=log)
        log.close()
        return self.procs[name]

    def log(self, name):
        return "\n".join(p.read_text() for p in sorted(self.dir.glob(f"{name}.*.log")))

    def stop(self):
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in self.procs.values():
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def _summary(path):
    summary = json.loads((path / "summary.json").read_text())
    return {k: v for k, v in summary.items() if k not in ("timing", "integrity")}


@pytest.mark.parametrize("stage", NODES)
def test_kill_9_and_restart_of_a_stage_mid_run_keeps_the_batch_summary(stage, tmp_path, rclpy_context,
                                                                        batch_summary):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from satqnet_interfaces.msg import Metrics
    from std_srvs.srv import SetBool

    from satqnet_ros import common

    twin = _Twin(tmp_path)
    first = twin.params("twin", start_paused=True, resend_timeout_s=0.5, out_dir=str(tmp_path / "run"))
    for name in NODES:
        twin.start(name, first)
    probe = rclpy.create_node("probe", context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(probe)
    seen = []
    sub = probe.create_subscription(Metrics, "/satqnet/metrics", lambda m: seen.append((time.monotonic(), int(m.k))),
                                    common.QOS_TABLE)
    pause = probe.create_client(SetBool, "/satqnet/controller_node/pause")

    def call(request):
        assert spin_until(ex, pause.service_is_ready, DEADLINE_S)
        future = pause.call_async(request)
        assert spin_until(ex, future.done, DEADLINE_S)
        return future.result()

    try:
        assert spin_until(ex, lambda: sub.get_publisher_count() >= 1, DEADLINE_S)
        assert call(SetBool.Request(data=False)).success
        assert spin_until(ex, lambda: any(k >= 20 for _, k in seen), DEADLINE_S)
        assert call(SetBool.Request(data=True)).success
        spin_until(ex, lambda: False, 0.5)  # the epoch in flight lands
        k_kill = max(k for _, k in seen)
        assert k_kill < 299, "the run ended before the kill: raise the horizon"
        twin.procs[stage].send_signal(signal.SIGKILL)
        twin.procs[stage].wait(timeout=30)
        if stage == "controller_node":
            # a new controller (not paused) against the leftover nodes: a new run from t_start
            params = twin.params("again", resend_timeout_s=0.5, out_dir=str(tmp_path / "run2"))
            t_restart = time.monotonic()
            twin.start(stage, params)
        else:
            t_restart = time.monotonic()
            twin.start(stage, first)
            spin_until(ex, lambda: False, 1.0)
            assert call(SetBool.Request(data=False)).success
        ctl = twin.procs["controller_node"]
        assert spin_until(ex, lambda: ctl.poll() is not None, DEADLINE_S), twin.log("controller_node")
        resumed = [t for t, _ in seen if t > t_restart]
        # the probe may match a restarted connectivity node only after its re-drive
        print(f"\n{stage}: killed after epoch {k_kill}; metrics again "
              + (f"{resumed[0] - t_restart:.2f} s after the restart began" if resumed else "(not seen by the probe)"))
    finally:
        ex.shutdown()
        probe.destroy_node()
        twin.stop()
    assert ctl.returncode == 0, twin.log("controller_node")
    out = tmp_path / ("run2" if stage == "controller_node" else "run")
    assert _summary(out) == batch_summary
    if stage == "controller_node":
        assert (tmp_path / "run" / "INCOMPLETE").is_file()  # the killed run stays marked
        assert "of an earlier run: resetting it" in twin.log("controller_node")
    elif stage == "connectivity_node":
        assert "re-driving epochs 0.." in twin.log("controller_node")
        assert json.loads((out / "summary.json").read_text())["timing"]["redrives"] == 1


def test_a_new_controller_after_a_finished_run_starts_a_new_one(tmp_path, batch_summary, ros_domain_id):
    twin = _Twin(tmp_path)
    params = twin.params("twin", out_dir=str(tmp_path / "run"))
    try:
        for name in NODES:
            twin.start(name, params)
        assert twin.procs["controller_node"].wait(timeout=DEADLINE_S) == 0, twin.log("controller_node")
        second = twin.params("again", out_dir=str(tmp_path / "run2"))
        assert twin.start("controller_node", second).wait(timeout=DEADLINE_S) == 0, twin.log("controller_node")
    finally:
        twin.stop()
    assert _summary(tmp_path / "run") == _summary(tmp_path / "run2") == batch_summary
    assert "connectivity_node holds epochs 0..299 of an earlier run: resetting it" in twin.log("controller_node")
