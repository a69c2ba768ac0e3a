"""``satqnet view``: the JSON API and the page against a running pipeline; MCAP replay; bad input.

The browser test drives headless Chromium (Debian ``chromium`` +
``chromedriver``, selenium) and is skipped where they are not installed
(`make test` installs them); its screenshot is kept in test-artifacts/.
"""

import json
import os
import pathlib
import subprocess
import sys
import urllib.error
import urllib.parse
import urllib.request

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
ARTIFACTS = REPO_ROOT / "test-artifacts"
try:
    import satqnet_ros  # noqa: F401
except ImportError:
    sys.path.insert(0, str(REPO_ROOT / "src" / "satqnet_ros"))

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from rosutil import spin_until  # noqa: E402
from satqnet_interfaces.msg import Metrics  # noqa: E402
from satqnet_interfaces.srv import GetPath  # noqa: E402

from satqnet_core.config import load_config  # noqa: E402
from satqnet_core.scenario import Scenario  # noqa: E402
from satqnet_ros import common, messages  # noqa: E402
from satqnet_ros.connectivity_node import ConnectivityNode  # noqa: E402
from satqnet_ros.controller_node import ControllerNode  # noqa: E402
from satqnet_ros.live import metrics_rows  # noqa: E402
from satqnet_ros.link_service_node import LinkServiceNode  # noqa: E402
from satqnet_ros.orbit_node import OrbitNode  # noqa: E402
from satqnet_ros.record import start_recording  # noqa: E402
from satqnet_ros.twin import child_env  # noqa: E402
from satqnet_ros.view_server import LAND, ViewServer, ViewStore, land_grid, live_source, mcap_source  # noqa: E402

SMALL = ["time.horizon_s=120", "constellation.planes=12", "constellation.sats_per_plane=10",
         "analysis.windows_s=[1, 10, 60]"]
DEADLINE_S = 60.0
N_EPOCHS = 10
CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"


def _params():
    return [Parameter("overrides", Parameter.Type.STRING_ARRAY, SMALL), Parameter("use_sim_time", value=True)]


def _get(url):
    with urllib.request.urlopen(url, timeout=30) as r:
        return json.loads(r.read())


@pytest.fixture
def live(rclpy_context, tmp_path):
    """A pipeline driven N_EPOCHS epochs, a live view server and an MCAP recording of the same run."""
    ctx = rclpy_context
    sc = Scenario.from_config(load_config(None, SMALL))
    nodes = [OrbitNode(context=ctx, parameter_overrides=_params()),
             LinkServiceNode(context=ctx, parameter_overrides=_params()),
             ConnectivityNode(context=ctx, parameter_overrides=_params())]
    probe = rclpy.create_node("probe", context=ctx)
    nodes.append(probe)
    rec = start_recording(tmp_path / "view.mcap", context=ctx)
    nodes.append(rec.tap)
    ex = SingleThreadedExecutor(context=ctx)
    for n in nodes:
        ex.add_node(n)
    store = ViewStore(sc.cities.name, sc.city_station, (sc.link.min_rate_hz, sc.link.source_rate_hz))
    tap, stop = live_source(store, ctx)
    srv = ViewServer(store, "127.0.0.1", 0)
    heard = []
    probe.create_subscription(Metrics, "/satqnet/metrics", heard.append, common.QOS_TABLE)
    clock = probe.create_publisher(Clock, "/clock", common.QOS_CLOCK)
    sim = messages.SimTime.from_config(load_config(None, SMALL))
    try:
        want = {"/clock", "/satqnet/satellites", "/satqnet/edges", "/satqnet/metrics", "/satqnet/ground_stations"}
        assert spin_until(ex, lambda: want <= set(tap.types) and want <= set(rec.tap.types)
                          and store.stations is not None, DEADLINE_S)
        assert spin_until(ex, lambda: probe.count_subscribers("/satqnet/metrics") >= 3
                          and probe.count_subscribers("/clock") >= 3, DEADLINE_S)
        for k in range(N_EPOCHS):
            clock.publish(sim.clock(k))
            assert spin_until(ex, lambda: len(heard) == k + 1, DEADLINE_S)
        assert spin_until(ex, lambda: len(store.metrics) == N_EPOCHS and store.frame_key is not None
                          and rec.tap.counts["/satqnet/metrics"] == N_EPOCHS, DEADLINE_S)
        rows = np.concatenate([metrics_rows(m) for m in heard])
        yield {"srv": srv, "store": store, "rows": rows, "sc": sc, "mcap": tmp_path / "view.mcap", "close": rec.close}
    finally:
        stop.set()
        srv.close()
        rec.close()
        ex.shutdown()
        for n in nodes:
            n.destroy_node()
        tap.destroy_node()


def test_api_serves_the_twin_metrics_frame_and_paths(live):
    srv, rows, sc = live["srv"], live["rows"], live["sc"]
    st = _get(srv.url + "api/state")
    assert [m["k"] for m in st["metrics"]] == rows["k"].tolist()
    assert [m["city_frac"] for m in st["metrics"]] == rows["city_frac"].tolist()
    assert st["thresholds"]["city"] == [0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
    assert _get(srv.url + f"api/state?since={N_EPOCHS - 2}")["metrics"] == st["metrics"][-2:]
    fr = _get(srv.url + "api/frame")
    assert len(fr["sat_lat_deg"]) == sc.n_satellites and len(fr["a"]) == int(rows["n_edges"][-1])
    stations = _get(srv.url + "api/stations")
    assert len(stations["lat_deg"]) == sc.n_stations and stations["city_names"] == list(sc.cities.name)
    names = list(sc.cities.name)
    p = _get(srv.url + "api/path?a=" + urllib.parse.quote(names[0]) + "&b=" + urllib.parse.quote(names[1]))
    assert p["connected"] == (len(p["stations"]) > 0) and len(p["satellites"]) == max(0, len(p["stations"]) - 1)
    assert p["source"] == "view"  # no controller in this pipeline: the view's own fewest-hop path
    if p["connected"]:
        assert p["stations"][0] == int(sc.city_station[0]) and p["stations"][-1] == int(sc.city_station[1])
        assert p["bottleneck_hz"] == min(p["rates_hz"]) > 0
    with pytest.raises(urllib.error.HTTPError) as err:
        _get(srv.url + "api/path?a=Atlantis&b=" + urllib.parse.quote(names[1]))
    assert err.value.code == 400
    land = _get(srv.url + "api/land")
    assert len(land["rows"]) == 90 and 0.2 < "".join(land["rows"]).count("1") / (90 * 180) < 0.45
    page = urllib.request.urlopen(srv.url, timeout=30).read().decode()
    assert "<script>" in page and "http://" not in page and "https://" not in page  # nothing fetched elsewhere


def test_city_pair_query_asks_the_controller_where_it_runs(rclpy_context, tmp_path):
    """With the controller running, /api/path is its get_path answer (widest path) at the frame's epoch."""
    ctx = rclpy_context
    cfg = load_config(None, SMALL)
    sc = Scenario.from_config(cfg)
    nodes = [OrbitNode(context=ctx, parameter_overrides=_params()),
             LinkServiceNode(context=ctx, parameter_overrides=_params()),
             ConnectivityNode(context=ctx, parameter_overrides=_params()),
             ControllerNode(context=ctx, parameter_overrides=[
                 Parameter("overrides", Parameter.Type.STRING_ARRAY, SMALL),
                 Parameter("out_dir", value=str(tmp_path / "run")), Parameter("start_paused", value=True)])]
    ctl = nodes[-1]
    probe = rclpy.create_node("probe", context=ctx)
    nodes.append(probe)
    ex = SingleThreadedExecutor(context=ctx)
    for n in nodes:
        ex.add_node(n)
    from satqnet_ros.scheduler_api import QOS_SERVICE
    from std_srvs.srv import SetBool

    pause = probe.create_client(SetBool, "/satqnet/controller_node/pause")
    get_path = probe.create_client(GetPath, "/satqnet/controller_node/get_path", qos_profile=QOS_SERVICE)
    store = ViewStore(sc.cities.name, sc.city_station)
    tap, stop = live_source(store, ctx)
    srv = ViewServer(store, "127.0.0.1", 0)
    names = list(sc.cities.name)
    try:
        assert spin_until(ex, lambda: pause.service_is_ready() and store.path_service.client.service_is_ready()
                          and {"/satqnet/edges", "/satqnet/satellites"} <= set(tap.types)
                          and store.stations is not None, DEADLINE_S)
        f = pause.call_async(SetBool.Request(data=False))
        assert spin_until(ex, lambda: ctl.done.done(), DEADLINE_S * 2)
        assert f.result().success
        assert spin_until(ex, lambda: len(store.metrics) == sc.n_epochs and store.frame()["k"] == sc.n_epochs - 1,
                          DEADLINE_S)
        k = sc.n_epochs - 1
        sim = messages.SimTime.from_config(cfg)
        answers = {}
        for a, b in [(0, 1), (0, len(names) - 1), (2, 3)]:
            # the view's query runs in an HTTP thread while this one spins the controller
            import threading

            def ask(a=a, b=b):
                answers[(a, b)] = _get(srv.url + "api/path?a=" + urllib.parse.quote(names[a]) + "&b="
                                       + urllib.parse.quote(names[b]))

            th = threading.Thread(target=ask)
            th.start()
            assert spin_until(ex, lambda: not th.is_alive(), DEADLINE_S)
            fr = get_path.call_async(GetPath.Request(city_a=names[a], city_b=names[b], stamp=sim.stamp(k)))
            assert spin_until(ex, fr.done, DEADLINE_S)
            r, p = fr.result(), answers[(a, b)]
            assert p["source"] == "controller" and p["epoch"] == k
            assert p["connected"] == r.ok
            assert (p["stations"], p["satellites"], p["rates_hz"]) == (
                list(r.stations), list(r.satellites), list(r.rates_hz))
            if r.ok:
                assert p["stations"][0] == int(sc.city_station[a]) and p["stations"][-1] == int(sc.city_station[b])
                assert p["bottleneck_hz"] == min(p["rates_hz"])
    finally:
        stop.set()
        srv.close()
        ex.shutdown()
        for n in nodes:
            n.destroy_node()
        tap.destroy_node()


def test_view_replays_an_mcap(live):
    live["close"]()
    sc = live["sc"]
    store = ViewStore(sc.cities.name, sc.city_station)
    stop = mcap_source(store, live["mcap"], rate=None)
    import time

    deadline = time.monotonic() + DEADLINE_S
    while not store.status.startswith("replayed") and time.monotonic() < deadline:
        time.sleep(0.05)
    stop.set()
    assert store.status.startswith("replayed")
    assert [m["k"] for m in store.metrics] == live["rows"]["k"].tolist()
    assert store.frame()["k"] == N_EPOCHS - 1
    names = list(sc.cities.name)
    p = store.path(names[0], names[1])  # a replayed file has no controller: the view's own path
    assert p["source"] == "view" and p["connected"] == (len(p["stations"]) > 0)


def test_bad_input_is_one_line_exit_2(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\xff" * 5)
    for argv in ([str(bad)], [str(tmp_path / "none.mcap")], ["--host", "0.0.0.0"], ["--port", "70000"]):
        r = subprocess.run([sys.executable, "-m", "satqnet_ros.cli_view", "view", *argv, "--duration", "1",
                            "--set", "time.horizon_s=60"],
                           env=child_env(), capture_output=True, text=True, timeout=120)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("satqnet view: error:"), (argv, r.stderr)


@pytest.mark.skipif(not (os.path.exists(CHROMIUM) and os.path.exists(CHROMEDRIVER)),
                    reason="headless Chromium not installed (apt-get install chromium chromium-driver)")
def test_headless_chromium_shows_the_twin_metrics(live):
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.support.ui import WebDriverWait

    rows = live["rows"]
    o = webdriver.ChromeOptions()
    o.binary_location = CHROMIUM
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1280,1400"):
        o.add_argument(a)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=o)
    try:
        driver.get(live["srv"].url)
        last = N_EPOCHS - 1
        WebDriverWait(driver, DEADLINE_S).until(
            lambda d: d.find_element("id", "epoch").text == str(last)
            and d.find_element("id", "forecast").text.count("\n") >= 0)
        assert driver.find_element("id", "city_frac").text == f"{rows['city_frac'][-1]:.4f}"
        assert driver.find_element("id", "lcc_frac").text == f"{rows['lcc_frac'][-1]:.4f}"
        assert driver.find_element("id", "n_edges").text == str(int(rows["n_edges"][-1]))
        assert driver.find_element("id", "status").text == "live"
        names = list(live["sc"].cities.name)
        WebDriverWait(driver, DEADLINE_S).until(lambda d: len(d.find_element("id", "city_a")
                                                              .find_elements("tag name", "option")) == len(names))
        driver.find_element("id", "query").click()
        WebDriverWait(driver, DEADLINE_S).until(lambda d: d.find_element("id", "path_result").text != "")
        ARTIFACTS.mkdir(exist_ok=True)
        driver.save_screenshot(str(ARTIFACTS / "view.png"))
    finally:
        driver.quit()
    assert (ARTIFACTS / "view.png").stat().st_size > 10_000


def test_shipped_land_grid_is_the_one_made_from_the_mask():
    assert json.loads(LAND.read_text()) == land_grid()
