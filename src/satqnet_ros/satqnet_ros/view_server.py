"""``satqnet view``: a browser view of the twin, served on 127.0.0.1, no ROS or internet in the browser.

A :class:`ViewStore` keeps what the page shows: the ground stations, the
newest satellites and edges, every metrics row, the newest forecast. It is
fed either live, by a :class:`~satqnet_ros.tap.TopicTap` spun in a thread
(:func:`live_source`), or from an MCAP file replayed at its recorded pace
(:func:`mcap_source`). :class:`ViewServer` (``http.server``, one thread per
request) serves the hand-written page ``web/view.html`` and a small JSON API:

- ``/api/state?since=N``: metrics rows after the N-th, newest forecast,
  thresholds, source status;
- ``/api/frame``: satellites (lat/lon), links (station pairs, rate) of the
  newest epoch with both;
- ``/api/stations``: station lat/lon, cities per station, city names;
- ``/api/land``: a 2-degree land mask for the map (``web/land_2deg.json``,
  made once from the shipped GLOBE mask by :func:`land_grid`, which needs
  about 1 GB while it runs: ``python -m satqnet_ros.view_server``);
- ``/api/path?a=CITY&b=CITY``: a path of a city pair in the newest frame's
  epoch. Live, where the twin's controller runs, it is the scheduler
  interface's answer (``controller_node/get_path``: widest path, with the
  hop rates; ``"source": "controller"``, :class:`ControllerPaths`); without
  a controller (a pipeline alone, a replayed file) the fewest-hop path over
  the newest edges (:func:`satqnet_core.scene.station_path`,
  ``"source": "view"``).
"""

import json
import threading
import time
import urllib.parse
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np

from satqnet_core.errors import SatqnetError

from .live import forecast_record, forecast_rows, frame_record, metrics_record, metrics_rows, stations_record
from .messages import EDGE_DTYPE, SATELLITE_DTYPE, STATION_DTYPE, from_cloud

__all__ = ["ViewStore", "ViewServer", "ControllerPaths", "live_source", "mcap_source", "land_grid", "PAGE", "LAND",
           "DEFAULT_PORT"]

PAGE = Path(__file__).resolve().parent / "web" / "view.html"
LAND = PAGE.with_name("land_2deg.json")
DEFAULT_PORT = 8766
_MAX_METRICS = 200_000  # rows kept (a 55 h run at 1 s epochs)
_PATH_TIMEOUT_S = 5.0  # a controller that does not answer in time: the view's own path


def land_grid(step_deg=2.0):
    """Land (1) / sea (0) rows from 90 N down, columns from 180 W, cell centres on a step_deg grid."""
    from global_land_mask import globe

    lat = np.arange(90.0 - step_deg / 2, -90.0, -step_deg)
    lon = np.arange(-180.0 + step_deg / 2, 180.0, step_deg)
    lo, la = np.meshgrid(lon, lat)
    return {"step_deg": step_deg, "rows": ["".join("1" if v else "0" for v in row)
                                           for row in globe.is_land(la, lo)]}


class ViewStore:
    """What the page shows, updated from ROS message bytes (thread-safe).

    Parameters
    ----------
    city_names : sequence of str
    city_station : ndarray (n_cities,) int
    rate_range_hz : (float, float), optional
        Link colour scale (min_rate_hz, source rate); default: the frame's own range.
    """

    def __init__(self, city_names=(), city_station=(), rate_range_hz=None):
        from satqnet_core.scene import station_path

        self._path_fn = station_path
        self.city_names = [str(n) for n in city_names]
        self.city_station = np.asarray(city_station, np.int64)
        self.rate_range_hz = None if rate_range_hz is None else [float(v) for v in rate_range_hz]
        self._lock = threading.Lock()
        self.stations = None
        self.metrics = []
        self.forecast = None
        self._sats = {}
        self._edges = {}
        self.frame_key = None
        self.status = "waiting for the twin"
        self.messages = 0
        self.path_service = None  # ControllerPaths (live, where the controller runs) or None

    def feed(self, topic, type_name, data, log_time_ns=None):
        """Take one serialized message of a twin topic (a TopicTap sink)."""
        tail = topic.rsplit("/satqnet/", 1)[-1] if topic.startswith("/satqnet/") else topic
        if tail not in ("satellites", "edges", "ground_stations", "metrics", "waits/forecast"):
            return
        from rclpy.serialization import deserialize_message
        from satqnet_interfaces.msg import Forecast, Metrics
        from sensor_msgs.msg import PointCloud2

        msg_type = {"metrics": Metrics, "waits/forecast": Forecast}.get(tail, PointCloud2)
        msg = deserialize_message(bytes(data), msg_type)
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        with self._lock:
            self.messages += 1
            if tail == "metrics":
                if len(self.metrics) < _MAX_METRICS:
                    self.metrics.append(metrics_record(metrics_rows(msg)))
            elif tail == "waits/forecast":
                self.forecast = forecast_record(forecast_rows(msg))
            elif tail == "ground_stations":
                self.stations = from_cloud(msg, STATION_DTYPE).copy()
            else:
                buf = self._sats if tail == "satellites" else self._edges
                buf[key] = msg
                while len(buf) > 8:
                    buf.pop(next(iter(buf)))
                both = [k for k in self._edges if k in self._sats]
                if both:
                    self.frame_key = max(both)

    def state(self, since=0):
        with self._lock:
            rows = self.metrics[since:]
            return {"status": self.status, "n_metrics": len(self.metrics), "since": since, "metrics": rows,
                    "forecast": self.forecast,
                    "thresholds": rows[-1]["thresholds"] if rows else
                    (self.metrics[-1]["thresholds"] if self.metrics else {})}

    def _frame_tables(self):
        with self._lock:
            if self.frame_key is None:
                return None
            return (from_cloud(self._sats[self.frame_key], SATELLITE_DTYPE),
                    from_cloud(self._edges[self.frame_key], EDGE_DTYPE),
                    self.metrics[-1]["k"] if self.metrics else None, self.frame_key)

    def frame(self):
        t = self._frame_tables()
        if t is None:
            return {"k": None}
        return frame_record(t[0], t[1], t[2])

    def stations_json(self):
        with self._lock:
            st = self.stations
        out = stations_record(st) if st is not None else {"lat_deg": [], "lon_deg": [], "n_cities": []}
        out["city_names"] = self.city_names
        out["city_station"] = self.city_station.tolist()
        out["rate_range_hz"] = self.rate_range_hz
        return out

    def path(self, a, b):
        """Stations and serving satellites of a path between cities a and b in the newest frame's epoch.

        The controller's widest path (``get_path``) where :attr:`path_service`
        reaches one, else the fewest-hop path over the frame's edges.
        """
        from satqnet_core.scene import pair_stations

        pair = pair_stations(self.city_names, self.city_station, [a, b], key="path")
        t = self._frame_tables()
        if t is None or self.stations is None:
            return {"connected": False, "stations": [], "satellites": [], "reason": "no epoch yet", "source": "view"}
        _sats, edges, _k, stamp = t
        if self.path_service is not None:
            answer = self.path_service(a, b, stamp)
            if answer is not None:
                return answer
        hops = self._path_fn(len(self.stations), edges["station_a"], edges["station_b"], pair[0], pair[1])
        via = {}
        rate = {}
        for u, v, s, r in zip(edges["station_a"].tolist(), edges["station_b"].tolist(), edges["satellite"].tolist(),
                              edges["rate_hz"].tolist()):
            via[(u, v)] = via[(v, u)] = s
            rate[(u, v)] = rate[(v, u)] = r
        rates = [rate[(u, v)] for u, v in zip(hops[:-1], hops[1:])]
        return {"connected": bool(hops), "stations": hops,
                "satellites": [via[(u, v)] for u, v in zip(hops[:-1], hops[1:])],
                "rates_hz": rates, "bottleneck_hz": min(rates) if rates else 0.0, "source": "view"}


class ControllerPaths:
    """The view's city-pair query through the controller's ``~/get_path`` service (the scheduler interface).

    ``paths(a, b, stamp)`` -> the /api/path answer (``"source": "controller"``),
    or None where no controller answers (the caller then finds its own path).
    Called from the HTTP threads while ``node`` is spun in another thread.

    Parameters
    ----------
    node : rclpy.node.Node
        The node the client lives on (the view's tap).
    service : str
        Absolute service name.
    """

    def __init__(self, node, service="/satqnet/controller_node/get_path"):
        from satqnet_interfaces.srv import GetPath

        from .scheduler_api import QOS_SERVICE

        self._request = GetPath.Request
        self.client = node.create_client(GetPath, service, qos_profile=QOS_SERVICE)
        self._lock = threading.Lock()

    def __call__(self, a, b, stamp):
        from builtin_interfaces.msg import Time

        if not self.client.service_is_ready():
            return None
        done = threading.Event()
        request = self._request(city_a=a, city_b=b, stamp=Time(sec=stamp[0], nanosec=stamp[1]), metric="widest")
        with self._lock:  # rclpy clients are not thread-safe; the HTTP server runs one thread per request
            future = self.client.call_async(request)
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(_PATH_TIMEOUT_S) or future.result() is None:
            return None
        r = future.result()
        if not r.ok and not r.message.startswith("no path"):
            raise SatqnetError(f"path: {r.message}")
        return {"connected": bool(r.ok), "stations": [int(s) for s in r.stations] if r.ok else [],
                "satellites": [int(s) for s in r.satellites] if r.ok else [],
                "rates_hz": [float(x) for x in r.rates_hz] if r.ok else [],
                "bottleneck_hz": float(r.bottleneck_hz) if r.ok else 0.0, "epoch": int(r.epoch),
                "source": "controller", "message": r.message}


def live_source(store, context=None, topics=None, path_service="/satqnet/controller_node/get_path"):
    """A tap feeding ``store`` from the running twin, spun in a daemon thread; returns (tap, stop).

    ``path_service``: the controller's ``get_path`` the view's city-pair query
    asks first (None: the view's own path only).
    """
    from .common import make_executor
    from .tap import TopicTap

    tap = TopicTap(store.feed, topics=topics, node_name="satqnet_view", context=context)
    if path_service:
        store.path_service = ControllerPaths(tap, path_service)
    ex = make_executor("single", context)
    ex.add_node(tap)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            try:
                ex.spin_once(timeout_sec=0.1)
            except Exception:  # noqa: BLE001 - context shut down under us: end the thread
                return
            store.status = "live" if store.messages else "waiting for the twin"

    threading.Thread(target=spin, name="view-tap", daemon=True).start()
    return tap, stop


def mcap_source(store, path, rate=1.0):
    """Replay ``path`` into ``store`` in a daemon thread (rate None: at once); returns the stop event.

    Raises RecordError for unreadable input before the thread starts.
    """
    from .record import read_mcap

    source = read_mcap(path)
    stop = threading.Event()

    def run():
        t0_wall = time.monotonic()
        t0 = None
        store.status = f"replaying {Path(path).name}"
        for m in source:
            if stop.is_set():
                return
            if t0 is None:
                t0 = m.log_time_ns
            if rate is not None:
                delay = t0_wall + (m.log_time_ns - t0) * 1e-9 / rate - time.monotonic()
                if delay > 0:
                    stop.wait(delay)
            store.feed(m.topic, m.type_name, m.data)
        store.status = (f"replay stopped: {source.stopped}" if source.stopped
                        else f"replayed {Path(path).name} ({source.count} messages)")

    threading.Thread(target=run, name="view-mcap", daemon=True).start()
    return stop


class ViewServer:
    """The HTTP server of the page and its API on ``host:port`` (port 0: any free one)."""

    def __init__(self, store, host="127.0.0.1", port=DEFAULT_PORT):
        store_ref = store
        page = PAGE.read_bytes()
        land = LAND.read_bytes()

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def _send(self, body, ctype="application/json", code=200):
                self.send_response(code)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def do_GET(self):
                url = urllib.parse.urlparse(self.path)
                q = urllib.parse.parse_qs(url.query)
                try:
                    if url.path in ("/", "/index.html"):
                        return self._send(page, "text/html; charset=utf-8")
                    if url.path == "/api/state":
                        body = store_ref.state(int(q.get("since", ["0"])[0]))
                    elif url.path == "/api/frame":
                        body = store_ref.frame()
                    elif url.path == "/api/stations":
                        body = store_ref.stations_json()
                    elif url.path == "/api/land":
                        return self._send(land)
                    elif url.path == "/api/path":
                        body = store_ref.path(q.get("a", [""])[0], q.get("b", [""])[0])
                    else:
                        return self._send(b'{"error": "not found"}', code=404)
                except (SatqnetError, ValueError) as exc:
                    return self._send(json.dumps({"error": str(exc)}).encode(), code=400)
                self._send(json.dumps(body, allow_nan=False).encode())

        try:
            self.httpd = ThreadingHTTPServer((host, port), Handler)
        except OSError as exc:
            raise SatqnetError(f"--port {port}: cannot listen on {host}:{port} ({exc.strerror})") from None
        self.httpd.daemon_threads = True
        self.host = host
        self.port = self.httpd.server_address[1]
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="view-http", daemon=True)
        self._thread.start()

    @property
    def url(self):
        return f"http://{self.host}:{self.port}/"

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


if __name__ == "__main__":
    # python -m satqnet_ros.view_server: rewrite web/land_2deg.json from the GLOBE mask
    LAND.write_text(json.dumps(land_grid()) + "\n")
    print(LAND)
