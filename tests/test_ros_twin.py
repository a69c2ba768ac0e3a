"""The whole twin: lockstep parity with `satqnet run`, in four OS processes and in one.

Parity means the summary.json of the twin equals the batch one on every key
but ``timing`` (wall-clock numbers). A restart of the link-service node in
the middle of a run must leave that equality intact: the controller resends
the clock and the connectivity node never counts an epoch twice.
"""

import json
import pathlib
import signal
import subprocess
import sys

import pytest

pytest.importorskip("rclpy")
REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
try:
    import satqnet_ros  # noqa: F401
except ImportError:  # source checkout without the colcon install space
    sys.path.insert(0, str(REPO_ROOT / "src" / "satqnet_ros"))

from rosutil import same_summary, spin_until  # noqa: E402

from satqnet_core.config import load_config  # noqa: E402
from satqnet_core.engine import run_trace  # noqa: E402
from satqnet_core.results import summarize  # noqa: E402
from satqnet_core.scenario import Scenario  # noqa: E402
from satqnet_ros.twin import child_env, node_command, node_parameters, write_params_file  # noqa: E402

SMALL = ["time.horizon_s=120", "constellation.planes=12", "constellation.sats_per_plane=10",
         "analysis.windows_s=[1, 10, 60]"]
NODES = ("orbit_node", "link_service_node", "connectivity_node", "controller_node")
# Deadlines bound a broken test (process start-up on 2 shared cores included), they measure nothing.
DEADLINE_S = 120.0


@pytest.fixture(scope="module")
def batch_summary():
    cfg = load_config(None, SMALL)
    scenario = Scenario.from_config(cfg)
    return summarize(run_trace(scenario), cfg, scenario.counts())


class _Processes:
    """Node processes of one test, stopped (SIGINT, then SIGKILL) at the end."""

    def __init__(self, params_file):
        self.params_file = pathlib.Path(params_file)
        self.procs = {}
        self.env = child_env()

    def start(self, name):
        # logs to files: a pipe nobody reads could fill up and stall a node
        log = open(self.params_file.with_name(f"{name}.{len(self.procs)}.log"), "w")
        self.procs[name] = subprocess.Popen(node_command(name, self.params_file), env=self.env,
                                            stdout=subprocess.DEVNULL, stderr=log)
        log.close()
        return self.procs[name]

    def log(self, name):
        return "\n".join(p.read_text() for p in sorted(self.params_file.parent.glob(f"{name}.*.log")))

    def logs(self):
        """Every node's log and exit status (for a failing assertion's message)."""
        return "\n".join(f"--- {n} (status {p.poll()}):\n{self.log(n)[-3000:]}" for n, p in self.procs.items())

    def stop_all(self):
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in self.procs.values():
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture
def processes(tmp_path, ros_domain_id):
    made = []

    def make(controller):
        params = node_parameters(None, SMALL, dict(controller, out_dir=str(tmp_path / "run")))
        pr = _Processes(write_params_file(tmp_path / "params.yaml", params))
        made.append(pr)
        return pr

    yield make
    for pr in made:
        pr.stop_all()


def test_four_processes_in_lockstep_reproduce_the_batch_summary(processes, tmp_path, batch_summary):
    pr = processes({})
    for name in NODES:
        pr.start(name)
    ctl = pr.procs["controller_node"]
    ctl.wait(timeout=DEADLINE_S)
    assert ctl.returncode == 0, pr.log("controller_node")
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert same_summary(summary, batch_summary)
    assert summary["timing"]["front_end"] == "twin/lockstep"
    assert summary["timing"]["dropped_epochs"] == 0
    assert list(summary)[-2:] == ["integrity", "timing"]
    integrity = summary["integrity"]
    assert (integrity["held"], integrity["rejected"], integrity["forged"]) == (0, 0, 0)
    assert set(integrity["by_stage"]) == {"orbit_node", "link_service_node", "connectivity_node"}
    assert not (tmp_path / "run" / "INCOMPLETE").exists()
    assert (tmp_path / "run" / "epochs.parquet").is_file()


def test_link_service_restart_mid_run_loses_and_repeats_nothing(processes, tmp_path, rclpy_context,
                                                                 batch_summary):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from satqnet_interfaces.msg import Metrics
    from std_srvs.srv import SetBool, Trigger

    from satqnet_ros import common, messages

    pr = processes({"start_paused": True, "resend_timeout_s": 0.5})
    for name in NODES:
        pr.start(name)
    probe = rclpy.create_node("probe", context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(probe)
    try:
        seen_k = []
        # transient-local, as the connectivity node publishes metrics: a probe whose reader the writer
        # matches only after epoch 0 went out still gets it from the writer's history
        metrics_sub = probe.create_subscription(
            Metrics, "/satqnet/metrics", lambda m: seen_k.append(m.k), common.QOS_RESULTS)
        clocks = []
        clock_sub = probe.create_subscription(Clock, "/clock", clocks.append, common.QOS_CLOCK)
        # the probe must be matched with the connectivity node (and the controller's clock) before the
        # first epoch goes out
        assert spin_until(ex, lambda: metrics_sub.get_publisher_count() >= 1
                          and clock_sub.get_publisher_count() >= 1, DEADLINE_S)
        step = probe.create_client(Trigger, "/satqnet/controller_node/step")
        pause = probe.create_client(SetBool, "/satqnet/controller_node/pause")

        def call(client, request):
            assert spin_until(ex, client.service_is_ready, DEADLINE_S)
            future = client.call_async(request)
            assert spin_until(ex, future.done, DEADLINE_S)
            return future.result()

        def step_accepted():
            # The probe can see the metrics of epoch k before the controller
            # process does; a step asked for in between is refused as "still
            # in flight", so ask again until the controller takes it.
            reply = call(step, Trigger.Request())
            assert reply.success or "still in flight" in reply.message, reply.message
            return reply.success

        for k in range(10):  # paused lockstep: epochs 0..9 go through the original pipeline
            assert spin_until(ex, step_accepted, DEADLINE_S), f"step to epoch {k}\n{pr.logs()}"
            assert spin_until(ex, lambda k=k: k in seen_k, DEADLINE_S), f"epoch {k}\n{pr.logs()}"

        link = pr.procs["link_service_node"]
        link.kill()
        link.wait(timeout=30)
        assert call(pause, SetBool.Request(data=False)).success
        sim = messages.SimTime.from_config(load_config(None, SMALL))
        # the controller waits on epoch 10 and sends its clock again and again
        assert spin_until(ex, lambda: sum(c.clock == sim.stamp(10) for c in clocks) >= 3, DEADLINE_S)
        assert max(seen_k) == 9
        pr.start("link_service_node")
        ctl = pr.procs["controller_node"]
        assert spin_until(ex, lambda: ctl.poll() is not None, DEADLINE_S)
    finally:
        ex.shutdown()
        probe.destroy_node()
    assert ctl.returncode == 0, pr.log("controller_node")
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert same_summary(summary, batch_summary)
    assert summary["timing"]["clock_resends"] >= 2
    assert summary["timing"]["dropped_epochs"] == 0


def test_satqnet_twin_verb_in_one_process(tmp_path, ros_domain_id, capsys, batch_summary):
    from satqnet_core.cli import main

    out = tmp_path / "run"
    rc = main(["twin", *[a for s in SMALL for a in ("--set", s)], "--out", str(out), "--quiet"])
    text = capsys.readouterr().out
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert same_summary(summary, batch_summary)
    assert f"run directory: {out}" in text and "criterion city" in text


def test_satqnet_twin_rejects_bad_config_before_starting(tmp_path, capsys):
    from satqnet_core.cli import main

    rc = main(["twin", "--set", "time.horizon_s=-1", "--out", str(tmp_path / "run")])
    assert rc == 2
    assert "time.horizon_s" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_satqnet_monitor_without_a_twin_says_so(ros_domain_id, capsys):
    from satqnet_core.cli import main

    assert main(["monitor", "--timeout", "0.5"]) == 1
    assert "no metrics on /satqnet" in capsys.readouterr().err
