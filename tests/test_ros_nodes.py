"""The twin's nodes in one process: topics, services, modes, forecasts, bad input.

Every test gets its own ROS domain and rclpy context (conftest fixtures) and
a small scenario (120 satellites, 120 epochs), and compares against the
batch engine on the same config.
"""

import pathlib
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("rclpy")
REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
try:
    import satqnet_ros  # noqa: F401
except ImportError:  # source checkout without the colcon install space
    sys.path.insert(0, str(REPO_ROOT / "src" / "satqnet_ros"))

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from rosutil import same_summary, spin_until  # noqa: E402
from satqnet_interfaces.msg import Forecast, Metrics  # noqa: E402
from sensor_msgs.msg import PointCloud2, PointField  # noqa: E402
from std_srvs.srv import SetBool, Trigger  # noqa: E402

from satqnet_core.config import load_config  # noqa: E402
from satqnet_core.engine import run_trace  # noqa: E402
from satqnet_core.results import summarize  # noqa: E402
from satqnet_core.scenario import Scenario  # noqa: E402
from satqnet_core.waits import forward_waits  # noqa: E402
from satqnet_ros import common, messages, typed_messages  # noqa: E402
from satqnet_ros.connectivity_node import ConnectivityNode  # noqa: E402
from satqnet_ros.controller_node import ControllerNode  # noqa: E402
from satqnet_ros.link_service_node import LinkServiceNode, station_table  # noqa: E402
from satqnet_ros.monitor import MonitorNode, format_status  # noqa: E402
from satqnet_ros.orbit_node import OrbitNode  # noqa: E402
from satqnet_ros.twin import child_env  # noqa: E402

SMALL = ["time.horizon_s=120", "constellation.planes=12", "constellation.sats_per_plane=10",
         "analysis.windows_s=[1, 10, 60]"]
# Deadlines bound a broken test, they are not measurements (rosutil.spin_until).
DEADLINE_S = 60.0


@pytest.fixture(scope="module")
def batch():
    """Config, scenario, trace and summary.json content of the batch engine."""
    cfg = load_config(None, SMALL)
    scenario = Scenario.from_config(cfg)
    trace = run_trace(scenario)
    return {"cfg": cfg, "scenario": scenario, "trace": trace, "summary": summarize(trace, cfg, scenario.counts())}


def _params(extra=None, sim_time=True):
    out = [Parameter("overrides", Parameter.Type.STRING_ARRAY, SMALL)]
    if sim_time:
        out.append(Parameter("use_sim_time", value=True))
    for k, v in (extra or {}).items():
        out.append(Parameter(k, value=v))
    return out


def _pipeline(ctx):
    return [OrbitNode(context=ctx, parameter_overrides=_params()),
            LinkServiceNode(context=ctx, parameter_overrides=_params()),
            ConnectivityNode(context=ctx, parameter_overrides=_params())]


class _Graph:
    """Nodes on one executor, destroyed at the end of the test."""

    def __init__(self, ctx, nodes):
        self.ctx = ctx
        self.nodes = list(nodes)
        self.executor = SingleThreadedExecutor(context=ctx)
        for n in self.nodes:
            self.executor.add_node(n)

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def until(self, predicate, timeout_s=DEADLINE_S):
        return spin_until(self.executor, predicate, timeout_s)

    def call(self, client, request):
        assert self.until(client.service_is_ready), f"{client.srv_name} not available"
        future = client.call_async(request)
        assert self.until(future.done)
        return future.result()

    def close(self):
        self.executor.shutdown()
        for n in self.nodes:
            n.destroy_node()


@pytest.fixture
def graph(rclpy_context):
    made = []

    def make(nodes):
        g = _Graph(rclpy_context, nodes)
        made.append(g)
        return g

    yield make
    for g in made:
        g.close()


def test_late_joiner_gets_ground_stations(rclpy_context, graph, batch):
    import rclpy

    link = LinkServiceNode(context=rclpy_context, parameter_overrides=_params())
    g = graph([link])
    g.until(lambda: False, timeout_s=0.5)  # published long before anyone listens
    got = []
    listener = g.add(rclpy.create_node("late", context=rclpy_context))
    listener.create_subscription(PointCloud2, "/satqnet/ground_stations", got.append, common.QOS_LATCHED)
    assert g.until(lambda: bool(got))
    msg = got[0]
    rows = messages.from_cloud(msg, messages.STATION_DTYPE)
    assert rows.tobytes() == station_table(batch["scenario"]).tobytes()
    assert msg.header.frame_id == "earth"  # REP 105
    assert msg.header.stamp == messages.SimTime.from_config(batch["cfg"]).stamp(0)
    assert int(rows["n_cities"].sum()) == batch["scenario"].n_cities


def test_malformed_edges_are_logged_not_fatal(rclpy_context, graph, capfd):
    import rclpy

    conn = ConnectivityNode(context=rclpy_context, parameter_overrides=_params())
    probe = rclpy.create_node("probe", context=rclpy_context)
    g = graph([conn, probe])
    pub = probe.create_publisher(PointCloud2, "/satqnet/edges", common.QOS_EPOCH)
    metrics = []
    probe.create_subscription(Metrics, "/satqnet/metrics", metrics.append, common.QOS_TABLE)
    sim = messages.SimTime.from_config(conn.cfg)
    bad = PointCloud2(height=1, width=1, point_step=12, row_step=12)
    bad.header.stamp = sim.stamp(0)
    bad.fields = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1) for i, n in enumerate("xyz")]
    bad.data = [0] * 12
    timer = probe.create_timer(0.05, lambda: pub.publish(bad))
    assert g.until(lambda: conn.rejected >= 1)
    probe.destroy_timer(timer)
    assert conn.next_epoch == 0
    good = messages.to_cloud(np.zeros(0, messages.EDGE_DTYPE), sim.stamp(0))
    timer = probe.create_timer(0.05, lambda: pub.publish(good))
    assert g.until(lambda: conn.next_epoch == 1 and bool(metrics))
    probe.destroy_timer(timer)
    g.until(lambda: False, timeout_s=0.3)  # further copies of epoch 0 arrive: duplicates, not counted
    assert conn.next_epoch == 1
    row = metrics[0]
    assert (row.k, row.n_edges, row.mean_rate_hz, row.held) == (0, 0, 0.0, False)
    assert len(row.up) == len(row.up_threshold) == len(row.up_criterion) == 2 * len(conn.thresholds)
    err = capfd.readouterr().err
    assert "edges message rejected" in err and "do not match the expected" in err


def test_runtime_changes_are_refused_with_the_reason(rclpy_context, graph, tmp_path):
    ctl = ControllerNode(context=rclpy_context, parameter_overrides=_params(
        {"write_run_dir": False, "forecast": False}, sim_time=False))
    graph([ctl])
    (res,) = ctl.set_parameters([Parameter("time.horizon_s", value=60.0)])
    assert not res.successful and "read-only" in res.reason and "time.horizon_s" in res.reason
    (res,) = ctl.set_parameters([Parameter("mode", value="realtime")])
    assert not res.successful and "read-only" in res.reason
    for name, value in (("use_sim_time", True), ("out_dir", "/tmp/x"), ("start_paused", True)):
        (res,) = ctl.set_parameters([Parameter(name, value=value)])
        assert not res.successful and ("read-only" in res.reason or "read at startup" in res.reason), name
    (res,) = ctl.set_parameters([Parameter("real_time_factor", value=-1.0)])
    assert not res.successful  # outside the descriptor's FloatingPointRange
    (res,) = ctl.set_parameters([Parameter("real_time_factor", value=10.0)])
    assert res.successful
    ctl.k_pub = 5  # as if the run were under way
    (res,) = ctl.set_parameters([Parameter("wait_for_pipeline", value=False)])
    assert not res.successful and "before epoch 0 only" in res.reason


def test_pause_step_and_reset(rclpy_context, graph, batch, tmp_path):
    import rclpy

    ctl = ControllerNode(context=rclpy_context, parameter_overrides=_params(
        {"start_paused": True, "out_dir": str(tmp_path / "run"), "lookahead_s": 30.0}, sim_time=False))
    pipe = _pipeline(rclpy_context)
    conn = pipe[2]
    probe = rclpy.create_node("probe", context=rclpy_context)
    g = graph(pipe + [ctl, probe])
    ns = "/satqnet/controller_node"
    pause = probe.create_client(SetBool, f"{ns}/pause")
    step = probe.create_client(Trigger, f"{ns}/step")
    reset = probe.create_client(Trigger, f"{ns}/reset")
    statuses = {}
    probe.create_subscription(DiagnosticArray, "/diagnostics",
                              lambda m: statuses.update({s.name: s for s in m.status}), 10)

    g.until(lambda: False, timeout_s=0.5)
    assert ctl.k_pub == -1  # paused at t_start
    for k in range(3):
        res = g.call(step, Trigger.Request())
        assert res.success, res.message
        assert g.until(lambda: ctl.got_metrics[k])
    assert (ctl.n_metrics, conn.next_epoch) == (3, 3)

    res = g.call(pause, SetBool.Request(data=False))
    assert res.success
    assert not g.call(step, Trigger.Request()).success  # not paused
    assert g.until(lambda: ctl.n_metrics >= 40)
    assert g.call(pause, SetBool.Request(data=True)).success
    g.until(lambda: ctl.got_metrics[ctl.k_pub])
    stopped = ctl.k_pub
    g.until(lambda: False, timeout_s=0.3)
    assert ctl.k_pub == stopped < ctl.n_epochs - 1  # paused mid-run

    res = g.call(reset, Trigger.Request())
    assert res.success, res.message
    assert g.until(lambda: not ctl._resetting)
    assert (ctl.k_pub, ctl.n_metrics, conn.next_epoch) == (-1, 0, 0)
    assert (tmp_path / "run" / "INCOMPLETE").is_file()

    assert g.call(pause, SetBool.Request(data=False)).success
    assert g.until(lambda: ctl.done.done())
    assert ctl.done.result() == 0
    assert same_summary(ctl.summary, batch["summary"])
    assert ctl.summary["timing"]["dropped_epochs"] == 0
    assert (tmp_path / "run" / "summary.json").is_file() and not (tmp_path / "run" / "INCOMPLETE").exists()
    names = [f"satqnet: /satqnet/{n}" for n in ("orbit_node", "link_service_node", "connectivity_node",
                                                 "controller_node")]
    assert g.until(lambda: all(n in statuses for n in names))  # ~1 Hz wall-clock status for humans
    ctl_values = {kv.key: kv.value for kv in statuses[names[-1]].values}
    assert ctl_values["mode"] == "lockstep"


def test_external_clock_forecast_and_waits(rclpy_context, graph, batch, tmp_path):
    import rclpy

    K = batch["scenario"].n_epochs
    ctl = ControllerNode(context=rclpy_context, parameter_overrides=_params(
        {"mode": "external", "lookahead_s": 1e6, "out_dir": str(tmp_path / "run")}, sim_time=False))
    pipe = _pipeline(rclpy_context)
    clock = rclpy.create_node("external_clock", context=rclpy_context)
    monitor = MonitorNode(context=rclpy_context)
    g = graph(pipe + [ctl, clock, monitor])
    forecasts = {}

    def on_forecast(msg):
        rows = typed_messages.forecast_table(msg)
        forecasts[int(rows["k"][0])] = rows

    clock.create_subscription(Forecast, "/satqnet/waits/forecast", on_forecast, common.QOS_TABLE)
    pub = clock.create_publisher(Clock, "/clock", common.QOS_CLOCK)
    sim = messages.SimTime.from_config(batch["cfg"])
    for k in range(K):
        # the test is the clock: epoch k+1 once epoch k's metrics and forecast are out
        timer = clock.create_timer(0.5, lambda k=k: pub.publish(sim.clock(k)))
        pub.publish(sim.clock(k))
        assert g.until(lambda k=k: ctl.got_metrics[k] and k in forecasts), f"epoch {k}"
        clock.destroy_timer(timer)
    assert g.until(lambda: ctl.done.done())
    assert ctl.done.result() == 0
    assert same_summary(ctl.summary, batch["summary"])
    assert ctl.summary["timing"]["front_end"] == "twin/external"

    trace, dt = batch["trace"], batch["scenario"].step_s
    w1 = list(trace.windows_n).index(1)
    for crit, code in messages.CRITERION_CODE.items():
        for ti, theta in enumerate(trace.thresholds):
            expected = forward_waits(trace.up(crit, ti, w1), dt)
            got = np.array([forecasts[k][(forecasts[k]["criterion"] == code)
                                         & (forecasts[k]["threshold"] == theta)]["wait_s"][0] for k in range(K)])
            np.testing.assert_array_equal(got, expected, err_msg=f"{crit} {theta}")  # exact, inf included

    assert monitor.metrics is not None and monitor.waits is not None and monitor.forecast is not None
    text = format_status(monitor.metrics, monitor.waits, monitor.forecast)
    assert "epoch" in text and "theta" in text


@pytest.mark.parametrize("module, args, key", [
    ("orbit_node", ["-p", "time.horizon_s:=-5.0"], "time.horizon_s"),
    ("controller_node", ["-p", "mode:=sideways"], "mode"),
    ("link_service_node", ["-p", "config_file:=/nonexistent/run.yaml"], "config_file"),
])
def test_invalid_parameter_exits_with_one_clear_error(ros_domain_id, module, args, key):
    done = subprocess.run([sys.executable, "-m", f"satqnet_ros.{module}", "--ros-args", *args],
                          capture_output=True, text=True, timeout=120, env=child_env())
    assert done.returncode == 2, done.stderr
    errors = [line for line in done.stderr.splitlines() if "ERROR" in line]
    assert len(errors) == 1, done.stderr
    assert key in errors[0] and "allowed" in errors[0]
    assert "Traceback" not in done.stderr


def test_connectivity_holds_skipped_epochs_and_ignores_stale_ones(rclpy_context, graph):
    import rclpy

    conn = ConnectivityNode(context=rclpy_context, parameter_overrides=_params())
    probe = rclpy.create_node("probe", context=rclpy_context)
    g = graph([conn, probe])
    pub = probe.create_publisher(PointCloud2, "/satqnet/edges", common.QOS_EPOCH)
    rows = {}
    probe.create_subscription(Metrics, "/satqnet/metrics", lambda m: rows.setdefault(m.k, m), common.QOS_TABLE)
    sim = messages.SimTime.from_config(conn.cfg)
    e0 = np.zeros(2, messages.EDGE_DTYPE)
    e0["station_a"], e0["station_b"], e0["satellite"], e0["rate_hz"] = [0, 1], [1, 2], [4, 4], [10.0, 30.0]

    def send_until(k, table, done):
        msg = messages.to_cloud(table, sim.stamp(k))
        timer = probe.create_timer(0.05, lambda: pub.publish(msg))
        assert g.until(done)
        probe.destroy_timer(timer)

    send_until(5, e0, lambda: conn.stale >= 1)  # before epoch 0 of the run: a stale message
    assert conn.next_epoch == 0
    send_until(0, e0, lambda: 0 in rows)
    send_until(3, np.zeros(0, messages.EDGE_DTYPE), lambda: 3 in rows)
    assert conn.next_epoch == 4 and conn.held == 2
    for k in (1, 2):  # held at epoch 0's edges
        assert rows[k].held
        assert (rows[k].n_edges, rows[k].total_rate_hz, rows[k].mean_rate_hz) == (2, 40.0, 20.0)
    assert not rows[3].held and rows[3].n_edges == 0
    send_until(1, e0, lambda: conn.duplicates >= 1)  # already pushed: never counted again
    assert conn.next_epoch == 4 and conn.conn.n_edges[1] == 2


def test_connectivity_keeps_early_epochs_in_lockstep(rclpy_context, graph):
    """Lockstep (the controller's heartbeat says so): an epoch that overtook a lost one waits for it, no hold."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    from satqnet_ros.pipeline_watch import HEARTBEAT_TOPIC, QOS_HEARTBEAT

    conn = ConnectivityNode(context=rclpy_context, parameter_overrides=_params())
    probe = rclpy.create_node("probe", context=rclpy_context)
    g = graph([conn, probe])
    beat = probe.create_publisher(DiagnosticStatus, f"/satqnet/{HEARTBEAT_TOPIC}", QOS_HEARTBEAT)
    beat_msg = DiagnosticStatus(name="controller_node", hardware_id="test",
                                values=[KeyValue(key="mode", value="lockstep")])
    beat_timer = probe.create_timer(0.05, lambda: beat.publish(beat_msg))
    assert g.until(lambda: conn.controller_mode == "lockstep")
    probe.destroy_timer(beat_timer)
    pub = probe.create_publisher(PointCloud2, "/satqnet/edges", common.QOS_EPOCH)
    rows = {}
    probe.create_subscription(Metrics, "/satqnet/metrics", lambda m: rows.setdefault(m.k, m), common.QOS_TABLE)
    sim = messages.SimTime.from_config(conn.cfg)

    def edges(n):  # epoch with n edges 0-1, 1-2, ... (satellite 4, rate 10 Hz)
        t = np.zeros(n, messages.EDGE_DTYPE)
        t["station_a"], t["station_b"], t["satellite"], t["rate_hz"] = np.arange(n), np.arange(n) + 1, 4, 10.0
        return t

    def send_until(k, table, done):
        msg = messages.to_cloud(table, sim.stamp(k))
        timer = probe.create_timer(0.05, lambda: pub.publish(msg))
        assert g.until(done)
        probe.destroy_timer(timer)

    send_until(0, edges(1), lambda: 0 in rows)
    send_until(3, edges(3), lambda: 3 in conn._early)  # epochs 1 and 2 lost on the way: 3 waits
    send_until(2, edges(2), lambda: 2 in conn._early)
    g.until(lambda: False, timeout_s=0.3)
    assert conn.next_epoch == 1 and sorted(rows) == [0] and conn.held == 0
    send_until(1, edges(5), lambda: 3 in rows)  # the lost epoch comes again: 1, 2, 3 go out in order
    assert conn.next_epoch == 4 and conn.held == 0 and not conn._early
    assert [rows[k].n_edges for k in range(4)] == [1, 5, 2, 3]
    assert not any(rows[k].held for k in range(4))


@pytest.mark.parametrize("window", [1, 3])
def test_lockstep_window_bounds_the_epochs_in_flight(rclpy_context, graph, batch, tmp_path, window):
    """A clock goes out only while fewer than lockstep_window epochs await their metrics; the batch summary."""
    import rclpy

    ctl = ControllerNode(context=rclpy_context, parameter_overrides=_params(
        {"out_dir": str(tmp_path / "run"), "lookahead_s": 30.0, "lockstep_window": window}, sim_time=False))
    in_flight = []
    publish = ctl._publish_epoch

    def counted(k):
        in_flight.append(k - ctl._answered)  # epochs awaited once k is out
        assert ctl.got_metrics[:ctl._answered + 1].all()  # everything up to the frontier is in
        publish(k)

    ctl._publish_epoch = counted
    probe = rclpy.create_node("probe", context=rclpy_context)
    g = graph(_pipeline(rclpy_context) + [ctl, probe])
    assert g.until(lambda: ctl.done.done())
    assert ctl.done.result() == 0
    assert same_summary(ctl.summary, batch["summary"])
    assert ctl.summary["timing"]["dropped_epochs"] == 0
    assert len(in_flight) == ctl.n_epochs  # each epoch once (no resend, no re-drive here)
    assert max(in_flight) == window and min(in_flight) >= 1


def test_realtime_mode_paces_and_accounts_for_drops(rclpy_context, graph, batch, tmp_path):
    ctl = ControllerNode(context=rclpy_context, parameter_overrides=_params(
        {"mode": "realtime", "real_time_factor": 60.0, "out_dir": str(tmp_path / "run"),
         "lookahead_s": 10.0}, sim_time=False))
    g = graph(_pipeline(rclpy_context) + [ctl])
    assert g.until(lambda: ctl.done.done())
    assert ctl.done.result() == 0
    timing = ctl.summary["timing"]
    assert timing["front_end"] == "twin/realtime"
    assert timing["dropped_epochs"] == int(ctl.held.sum())
    assert ctl.summary["integrity"]["held"] == int(ctl.held.sum())  # held epochs reported, the run still exits 0
    # 120 sim s at 60x take 2 wall s at least: the clock followed the wall, not the pipeline
    assert timing["wall_s"] >= (batch["scenario"].n_epochs - 1) / 60.0
    if timing["dropped_epochs"] == 0:  # the pipeline kept up: nothing differs from the batch
        assert same_summary(ctl.summary, batch["summary"])
    assert ctl.summary["n_epochs"] == batch["scenario"].n_epochs


def test_message_criterion_codes_are_the_core_row_order():
    # the controller passes message criterion codes to streaming.TraceCollector as its row indices
    from satqnet_core.streaming import CRITERIA

    assert messages.CRITERIA == CRITERIA
