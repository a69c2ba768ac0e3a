"""MCAP recording and replay of the twin's topics.

A small pipeline (orbit, link service, connectivity) is driven epoch by epoch
from a probe's /clock; the recorder and a raw probe subscriber hear the same
topics. The MCAP is decoded back with mcap_ros2 and compared with what was
published; a cut file replays its prefix; bad input is one line, exit 2;
``satqnet replay`` of the recorded edges drives a fresh connectivity node to
the recorded metrics.
"""

import pathlib
import subprocess
import sys

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("mcap_ros2")
REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
try:
    import satqnet_ros  # noqa: F401
except ImportError:
    sys.path.insert(0, str(REPO_ROOT / "src" / "satqnet_ros"))

from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from rosutil import spin_until  # noqa: E402
from satqnet_interfaces.msg import Cities, CityComponents, Metrics  # noqa: E402

from satqnet_core.config import load_config  # noqa: E402
from satqnet_core.scenario import Scenario  # noqa: E402
from satqnet_ros import common, messages  # noqa: E402
from satqnet_ros.connectivity_node import ConnectivityNode  # noqa: E402
from satqnet_ros.link_service_node import LinkServiceNode  # noqa: E402
from satqnet_ros.live import metrics_rows  # noqa: E402
from satqnet_ros.msgdefs import message_class  # noqa: E402
from satqnet_ros.orbit_node import OrbitNode  # noqa: E402
from satqnet_ros.record import McapSource, RecordError, mcap_channels, start_recording  # noqa: E402
from satqnet_ros.twin import child_env  # noqa: E402
from satqnet_ros.typed_messages import cities_msg  # noqa: E402

SMALL = ["time.horizon_s=120", "constellation.planes=12", "constellation.sats_per_plane=10",
         "analysis.windows_s=[1, 10, 60]"]
DEADLINE_S = 60.0
N_EPOCHS = 12
TOPICS = ["/clock", "/satqnet/satellites", "/satqnet/ground_stations", "/satqnet/edges", "/satqnet/metrics",
          "/satqnet/metrics/windows", "/satqnet/metrics/accumulation", "/satqnet/cities",
          "/satqnet/cities/components"]
TYPED = {"/satqnet/metrics": Metrics, "/satqnet/cities": Cities, "/satqnet/cities/components": CityComponents}


def _same(dyn, ref, where="msg"):
    """Field by field: an mcap_ros2 decoded message equals an rclpy one (nested messages and arrays too)."""
    if not hasattr(ref, "get_fields_and_field_types"):
        if isinstance(ref, (list, tuple)) or hasattr(ref, "tolist") and not isinstance(ref, (int, float, bool)):
            ref_l = list(ref)
            dyn_l = list(dyn)
            assert len(dyn_l) == len(ref_l), where
            for i, (d, r) in enumerate(zip(dyn_l, ref_l)):
                _same(d, r, f"{where}[{i}]")
            return
        if isinstance(ref, bytes):
            assert bytes(dyn) == ref, where
            return
        assert dyn == ref or (ref != ref and dyn != dyn), (where, dyn, ref)  # NaN == NaN
        return
    for name in ref.get_fields_and_field_types():
        _same(getattr(dyn, name), getattr(ref, name), f"{where}.{name}")


def _params():
    return [Parameter("overrides", Parameter.Type.STRING_ARRAY, SMALL), Parameter("use_sim_time", value=True)]


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """Record N_EPOCHS epochs of a small pipeline; also keep the raw bytes a probe heard."""
    import os

    from conftest import next_domain_id

    domain = next_domain_id()
    old = os.environ.get("ROS_DOMAIN_ID")
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    path = tmp_path_factory.mktemp("rec") / "twin.mcap"
    nodes = [OrbitNode(context=ctx, parameter_overrides=_params()),
             LinkServiceNode(context=ctx, parameter_overrides=_params()),
             ConnectivityNode(context=ctx, parameter_overrides=_params())]
    probe = rclpy.create_node("probe", context=ctx)
    nodes.append(probe)
    ex = SingleThreadedExecutor(context=ctx)
    for n in nodes:
        ex.add_node(n)
    rec = start_recording(path, context=ctx, topics=[t.lstrip("/").removeprefix("satqnet/")
                                                     if t.startswith("/satqnet/") else t for t in TOPICS],
                          chunk_size=16 << 10)  # small chunks: a cut file keeps a prefix
    ex.add_node(rec.tap)
    heard = {t: [] for t in TOPICS}
    clock = probe.create_publisher(Clock, "/clock", common.QOS_CLOCK)
    sim = messages.SimTime.from_config(load_config(None, SMALL))
    # the controller's latched city table (no controller here: the probe publishes the same message)
    cities = probe.create_publisher(Cities, "/satqnet/cities", common.QOS_LATCHED)
    cities.publish(cities_msg(Scenario.from_config(load_config(None, SMALL)), sim.stamp(0)))
    try:
        assert spin_until(ex, lambda: not rec.tap.missing(), DEADLINE_S), rec.tap.missing()
        from satqnet_ros.tap import TopicTap

        probe_tap = TopicTap(lambda topic, _t, data, _ns: heard[topic].append(bytes(data)), topics=TOPICS,
                             node_name="probe_tap", context=ctx)
        ex.add_node(probe_tap)
        nodes.append(probe_tap)
        # every tapped topic matched by both taps before the first epoch
        assert spin_until(ex, lambda: all(probe.count_subscribers(t) >= 2 + (t in ("/clock", "/satqnet/satellites",
                                                                                 "/satqnet/edges"))
                                          for t in TOPICS), DEADLINE_S)
        assert spin_until(ex, lambda: len(heard["/satqnet/ground_stations"]) == 1
                          and len(heard["/satqnet/cities"]) == 1, DEADLINE_S)
        for k in range(N_EPOCHS):
            clock.publish(sim.clock(k))
            assert spin_until(ex, lambda: len(heard["/satqnet/metrics"]) == k + 1
                              and len(heard["/satqnet/cities/components"]) == k + 1
                              and len(heard["/clock"]) == k + 1, DEADLINE_S)
        # the recorder's tap saw everything the probe saw
        assert spin_until(ex, lambda: all(rec.tap.counts[t] == len(heard[t]) for t in TOPICS), DEADLINE_S)
    finally:
        rec.close()
        ex.shutdown()
        rec.tap.destroy_node()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
        if old is None:
            os.environ.pop("ROS_DOMAIN_ID", None)
        else:
            os.environ["ROS_DOMAIN_ID"] = old
    return {"path": path, "heard": heard}


def test_mcap_round_trip_equals_what_was_published(recording):
    heard = recording["heard"]
    with open(recording["path"], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert reader.get_header().profile == "ros2"
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        got = {t: [] for t in TOPICS}
        decoded = {t: [] for t in TOPICS}
        for schema, channel, message, ros_msg in reader.iter_decoded_messages():
            got[channel.topic].append(bytes(message.data))
            decoded[channel.topic].append((schema.name, ros_msg))
    for t in TOPICS:
        assert got[t] == heard[t], t  # byte for byte, in order
    assert len(got["/clock"]) == N_EPOCHS and len(got["/satqnet/ground_stations"]) == 1
    assert len(got["/satqnet/cities"]) == 1 and len(got["/satqnet/cities/components"]) == N_EPOCHS
    # decoded by mcap_ros2 from the ros2msg schema = deserialized by rclpy, every field (typed topics included)
    for t in TOPICS:
        for (type_name, dyn), raw in zip(decoded[t], heard[t]):
            _same(dyn, deserialize_message(raw, message_class(type_name)), t)
    for t, cls in TYPED.items():
        assert {name for name, _ in decoded[t]} == {f"satqnet_interfaces/msg/{cls.__name__}"}
    metrics = [deserialize_message(raw, Metrics) for raw in heard["/satqnet/metrics"]]
    assert [m.k for m in metrics] == list(range(N_EPOCHS))
    assert [dyn.k for _, dyn in decoded["/satqnet/cities/components"]] == list(range(N_EPOCHS))
    assert [c.name for c in decoded["/satqnet/cities"][0][1].cities][:2] == \
        [c.name for c in deserialize_message(heard["/satqnet/cities"][0], Cities).cities][:2]
    kinds = mcap_channels(recording["path"])
    assert kinds["/satqnet/ground_stations"][1] == "transient_local"
    assert kinds["/satqnet/cities"] == ("satqnet_interfaces/msg/Cities", "transient_local")
    # the result topics are transient-local, so a late joiner gets their latest records
    assert kinds["/satqnet/metrics"] == ("satqnet_interfaces/msg/Metrics", "transient_local")
    assert kinds["/satqnet/cities/components"] == ("satqnet_interfaces/msg/CityComponents", "transient_local")
    assert kinds["/satqnet/edges"] == ("sensor_msgs/msg/PointCloud2", "volatile")


def test_truncated_mcap_gives_its_prefix_and_says_where(recording, tmp_path):
    data = recording["path"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    full = [m.data for m in McapSource(recording["path"])]
    src = McapSource(cut)
    part = [m.data for m in src]
    assert 0 < len(part) < len(full) and part == full[: len(part)]
    assert "truncated" in src.stopped and "byte" in src.stopped
    assert McapSource(recording["path"]).stopped is None


def test_bad_input_is_one_line_exit_2(recording, tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_text("not an mcap file\n")
    with pytest.raises(RecordError, match="not an MCAP"):
        McapSource(bad)
    env = child_env()
    for argv in ([str(bad)], [str(tmp_path / "missing.mcap")],
                 [str(recording["path"]), "--topics", "/satqnet/nothing"]):
        r = subprocess.run([sys.executable, "-m", "satqnet_ros.cli_replay", "replay", *argv, "--delay", "0"],
                           env=env, capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, r.stderr
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("satqnet replay: error:"), r.stderr


def test_replay_drives_a_connectivity_node_to_the_recorded_metrics(recording, rclpy_context, tmp_path):
    conn = ConnectivityNode(context=rclpy_context, parameter_overrides=_params())
    probe = rclpy.create_node("probe2", context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(conn)
    ex.add_node(probe)
    got = []
    probe.create_subscription(Metrics, "/satqnet/metrics", got.append, common.QOS_TABLE)
    env = child_env()
    proc = subprocess.Popen([sys.executable, "-m", "satqnet_ros.cli_replay", "replay", str(recording["path"]),
                             "--topics", "/satqnet/edges", "--wait-subscribers", "--delay", "60",
                             "--rate", "0.2"],  # a margin over the depth-1 edges subscription
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert spin_until(ex, lambda: len(got) >= N_EPOCHS or proc.poll() is not None and len(got) >= N_EPOCHS,
                          DEADLINE_S * 2), (len(got), proc.poll())
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
        assert f"replayed {N_EPOCHS} messages on 1 topics" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        ex.shutdown()
        conn.destroy_node()
        probe.destroy_node()
    recorded = [deserialize_message(m.data, Metrics) for m in McapSource(recording["path"])
                if m.topic == "/satqnet/metrics"]
    assert got[:N_EPOCHS] == recorded  # every field, the header stamps included
    rows = np.concatenate([metrics_rows(m) for m in got[:N_EPOCHS]])
    assert rows["held"].sum() == 0 and rows["k"].tolist() == list(range(N_EPOCHS))


def test_replay_republishes_the_typed_topics_with_their_types(recording, rclpy_context):
    probe = rclpy.create_node("probe3", context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(probe)
    got = {t: [] for t in TYPED}
    for t, cls in TYPED.items():
        probe.create_subscription(cls, t, got[t].append, common.QOS_LATCHED if t == "/satqnet/cities"
                                  else common.QOS_TABLE)
    types = {}
    proc = subprocess.Popen([sys.executable, "-m", "satqnet_ros.cli_replay", "replay", str(recording["path"]),
                             "--topics", *TYPED, "--wait-subscribers", "--delay", "60", "--rate", "0.5"],
                            env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        def done():
            for name, ts in probe.get_topic_names_and_types():
                if name in TYPED:
                    types[name] = ts
            return all(len(got[t]) >= (1 if t == "/satqnet/cities" else N_EPOCHS) for t in TYPED)

        assert spin_until(ex, done, DEADLINE_S * 2), ({t: len(v) for t, v in got.items()}, proc.poll())
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
        assert f"replayed {2 * N_EPOCHS + 1} messages on 3 topics" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        ex.shutdown()
        probe.destroy_node()
    assert types == {t: [f"satqnet_interfaces/msg/{cls.__name__}"] for t, cls in TYPED.items()}
    for t, cls in TYPED.items():
        recorded = [deserialize_message(m.data, cls) for m in McapSource(recording["path"]) if m.topic == t]
        assert got[t] == recorded, t


def test_record_without_the_topic_is_one_line_exit_2(ros_domain_id, tmp_path):
    out = tmp_path / "r.mcap"
    for extra in (["--topics", "edges"], []):
        r = subprocess.run([sys.executable, "-m", "satqnet_ros.cli_record", "record", "--out", str(out),
                            "--wait", "1", *extra], env=child_env(), capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, r.stderr
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("satqnet record: error:"), r.stderr
        assert ("/satqnet/edges" in lines[0]) == bool(extra)
        assert not out.exists()


def test_twin_with_record_and_markers_writes_every_topic(tmp_path, ros_domain_id):
    import argparse

    from satqnet_core.engine import run_trace
    from satqnet_core.results import summarize
    from satqnet_core.scenario import Scenario
    from satqnet_ros.twin import run_twin
    from satqnet_ros.twin_extras import add_twin_arguments, twin_attachments

    p = argparse.ArgumentParser()
    add_twin_arguments(p)
    args = p.parse_args(["--record"])
    out = tmp_path / "run"
    res = run_twin(None, SMALL, out_dir=out, progress=False, executor="single",
                   attachments=twin_attachments(args, out, None, SMALL))
    assert res.returncode == 0
    cfg = load_config(None, SMALL)
    sc = Scenario.from_config(cfg)
    batch = summarize(run_trace(sc), cfg, sc.counts())
    strip = lambda s: {k: v for k, v in s.items() if k not in ("timing", "integrity")}  # noqa: E731
    assert strip(res.summary) == strip(batch)  # recording and markers change nothing
    path = out / "twin.mcap"
    kinds = mcap_channels(path)
    assert {"/clock", "/satqnet/satellites", "/satqnet/edges", "/satqnet/metrics", "/satqnet/waits",
            "/satqnet/waits/forecast", "/satqnet/ground_stations", "/satqnet/markers", "/diagnostics"} <= set(kinds)
    assert kinds["/satqnet/markers"][0] == "visualization_msgs/msg/MarkerArray"
    for topic, type_name in (("/satqnet/metrics", "Metrics"), ("/satqnet/waits", "Waits"),
                             ("/satqnet/waits/forecast", "Forecast"), ("/satqnet/cities", "Cities"),
                             ("/satqnet/cities/components", "CityComponents")):
        assert kinds[topic][0] == f"satqnet_interfaces/msg/{type_name}", topic
    assert kinds["/satqnet/cities"][1] == "transient_local"
    n = {}
    ks = set()
    for m in McapSource(path):
        n[m.topic] = n.get(m.topic, 0) + 1
        if m.topic == "/satqnet/metrics":
            ks.add(deserialize_message(m.data, Metrics).k)
    assert ks == set(range(sc.n_epochs)) and n["/satqnet/ground_stations"] == 1 and n["/satqnet/cities"] == 1
    assert n["/satqnet/cities/components"] == sc.n_epochs
    # the controller's typed topics decode with mcap_ros2 to what rclpy reads from the same bytes
    typed = ["/satqnet/waits", "/satqnet/waits/forecast", "/satqnet/cities"]
    seen = set()
    with open(path, "rb") as f:
        for schema, channel, message, dyn in make_reader(f, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages(topics=typed):
            if channel.topic in seen and channel.topic != "/satqnet/waits/forecast":
                continue
            seen.add(channel.topic)
            _same(dyn, deserialize_message(message.data, message_class(schema.name)), channel.topic)
    assert seen == set(typed)
