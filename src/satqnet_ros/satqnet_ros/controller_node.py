"""Controller node: owns sim time, tracks waiting times, writes the run directory.

Modes (parameter ``mode``):

- ``lockstep`` (default): publishes /clock for epoch k+1 only once the
  ``metrics`` row of epoch k has arrived, so no epoch is ever skipped; when
  none arrives within ``resend_timeout_s`` the current clock is published
  again (a restarted pipeline node picks it up; the connectivity node never
  counts an epoch twice);
- ``realtime``: after epoch 0 has gone through the pipeline, epoch k is
  published at wall time k*dt/real_time_factor; stages that fall behind skip
  to the newest epoch and the connectivity node holds the skipped ones
  (``held`` rows, counted as dropped epochs);
- ``external``: /clock belongs to someone else; the node only follows it
  (forecasts) and the result topics (waits, run directory).

Per (criterion, threshold, window) in sim time it publishes ``waits``: up or
down at the latest final window start, the open down run so far, the last
completed down run, the running mean forward wait (MODEL.md s8). On every
clock epoch it publishes ``waits/forecast``: the forward wait W_k at W = dt
per threshold, computed exactly by running the core engine ahead of sim time
(own Scenario + LinkService + window forest) up to ``lookahead_s``; each
epoch is computed once, so the cost per epoch is O(1) amortised. +inf: no up
epoch before the trace end (as in the batch); NaN: none within the
look-ahead, which ends before the trace does.

At the horizon the node rebuilds the :class:`~satqnet_core.engine.Trace`
from what it received (per-epoch metrics, window rows, accumulation rows),
writes ``summary.json`` with :func:`satqnet_core.results.summarize` (the same
numbers as ``satqnet run``) and ``epochs.parquet``, then completes its
``done`` future (the executable exits) unless ``shutdown_when_done`` is false.

Services: ``~/pause`` (SetBool), ``~/step`` (Trigger: one epoch while
paused), ``~/reset`` (Trigger: back to t_start with every statistic cleared;
calls ``<connectivity_node>/reset`` first and restarts once it confirms).
"""

import collections
import math
import time
from pathlib import Path

import numpy as np
from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2
from std_srvs.srv import SetBool, Trigger

from satqnet_core.engine import LinkService, Trace
from satqnet_core.errors import ConfigError
from satqnet_core.graph import WindowForest
from satqnet_core.results import RunDir, default_run_dir, summarize, write_epochs_parquet
from satqnet_core.scenario import Scenario

from . import common
from .messages import (ACCUMULATION_DTYPE, CRITERIA, CRITERION_CODE, FORECAST_DTYPE, WAITS_DTYPE, WINDOW_DTYPE,
                       MessageError, SimTime, from_cloud, metrics_dtype, to_cloud)
from .orbit_node import BATCH_BLOCK_EPOCHS

__all__ = ["ControllerNode", "WaitTracker", "Forecaster", "main"]

MODES = ("lockstep", "realtime", "external")


class WaitTracker:
    """Streaming down-run and forward-wait state of many up/down series (M8).

    Series are indexed (criterion, threshold, window); the values of one
    window arrive in epoch order (:meth:`update`), one epoch at a time.

    Parameters
    ----------
    need : (2, T) int array
        Required city pairs (row 0) and LCC size (row 1) per threshold.
    n_windows : int
    step_s : float
    """

    def __init__(self, need, n_windows, step_s):
        self.need = np.asarray(need, np.int64)
        self.step_s = float(step_s)
        shape = self.need.shape + (int(n_windows),)
        self.k = np.full(n_windows, -1, np.int64)
        self.up = np.zeros(shape, bool)
        self.run_start = np.full(shape, -1, np.int64)
        self.last_down = np.full(shape, -1, np.int64)
        self.n_runs = np.zeros(shape, np.int64)
        self.n_up = np.zeros(shape, np.int64)
        self.wait_sum = np.zeros(shape, np.float64)  # finite forward waits so far, in epochs
        self.wait_count = np.zeros(shape, np.int64)

    def update(self, w, k, city_pairs, lcc_size):
        """Window ``w``'s union starting at epoch k (the next one) became known."""
        up = np.stack([city_pairs >= self.need[0], lcc_size >= self.need[1]])
        rs = self.run_start[:, :, w]
        closing = up & (rs >= 0)
        length = np.where(closing, k - rs, 0)
        # a down run of L epochs closes: its epochs waited L, L-1, ..., 1 epochs (M8 forward wait)
        self.wait_sum[:, :, w] += length * (length + 1) / 2.0
        self.wait_count[:, :, w] += length + up
        self.last_down[:, :, w] = np.where(closing, length, self.last_down[:, :, w])
        self.n_runs[:, :, w] += closing
        self.n_up[:, :, w] += up
        self.run_start[:, :, w] = np.where(up, -1, np.where(rs >= 0, rs, k))
        self.up[:, :, w] = up
        self.k[w] = k

    def table(self, thresholds, window_s, criteria):
        """The ``waits`` rows of the windows that have a value (criteria x thresholds x windows)."""
        rows = []
        dt = self.step_s
        for c in criteria:
            ci = CRITERION_CODE[c]
            for w, ws in enumerate(window_s):
                k = int(self.k[w])
                if k < 0:
                    continue
                t = np.empty(len(thresholds), WAITS_DTYPE)
                t["criterion"] = ci
                t["threshold"] = thresholds
                t["window_s"] = ws
                t["k"] = k
                up = self.up[ci, :, w]
                rs = self.run_start[ci, :, w]
                t["up"] = up
                t["open_down_s"] = np.where(up, 0.0, (k - rs + 1) * dt)
                ld = self.last_down[ci, :, w]
                t["last_down_s"] = np.where(ld >= 0, ld * dt, np.nan)
                cnt = self.wait_count[ci, :, w]
                with np.errstate(invalid="ignore", divide="ignore"):
                    t["mean_wait_s"] = np.where(cnt > 0, self.wait_sum[ci, :, w] * dt / cnt, np.nan)
                t["n_down_runs"] = self.n_runs[ci, :, w]
                t["up_fraction"] = self.n_up[ci, :, w] / (k + 1)
                rows.append(t)
        return np.concatenate(rows) if rows else np.zeros(0, WAITS_DTYPE)


class Forecaster:
    """Exact forward waits at W = dt by running the core engine ahead of sim time.

    Parameters
    ----------
    scenario : Scenario
        Its own instance (the engine objects keep buffers).

    Notes
    -----
    Each epoch is computed once (positions in the batch's 64-epoch blocks,
    :class:`LinkService` edges, instantaneous metrics from a
    :class:`WindowForest` with the single window n = 1); the up epochs of each
    series are kept in a queue, so a forecast costs O(1) amortised.
    """

    def __init__(self, scenario):
        self.scenario = scenario
        self.n_epochs = scenario.n_epochs
        self.link = LinkService.from_scenario(scenario)
        self.forest = WindowForest(scenario.n_stations, scenario.station_cities, [1],
                                   scenario.thresholds, scenario.n_epochs)
        self.need = np.stack([self.forest.need_pairs, self.forest.need_lcc])
        self._block = (-1, -1)
        self._pos = None
        self.reset()

    def reset(self):
        self.forest.reset()
        self._ups = [[collections.deque() for _ in range(self.need.shape[1])] for _ in range(2)]

    @property
    def computed(self):
        """Number of epochs computed (0..computed-1)."""
        return self.forest.next_epoch

    def _positions(self, k):
        k0 = (k // BATCH_BLOCK_EPOCHS) * BATCH_BLOCK_EPOCHS
        if self._block[0] != k0:
            self._pos = self.scenario.satellite_ecef_m(k0, min(self.n_epochs, k0 + BATCH_BLOCK_EPOCHS))
            self._block = (k0, 0)
        return self._pos[k - k0]

    def advance_to(self, last):
        """Compute every epoch up to ``last`` (clipped at the trace end)."""
        last = min(int(last), self.n_epochs - 1)
        while self.forest.next_epoch <= last:
            e = self.forest.next_epoch
            edges = self.link.edges(self._positions(e))
            pairs, lcc = self.forest.push(edges.a, edges.b)
            for ci, value in ((0, pairs), (1, lcc)):
                for ti in np.flatnonzero(value >= self.need[ci]):
                    self._ups[ci][ti].append(e)

    def waits_s(self, k, lookahead_n):
        """(2, T) forward waits W_k in seconds from epoch k (see module docstring)."""
        self.advance_to(k + lookahead_n)
        out = np.empty(self.need.shape, np.float64)
        horizon_known = self.forest.next_epoch >= self.n_epochs
        for ci in range(2):
            for ti, q in enumerate(self._ups[ci]):
                while q and q[0] < k:
                    q.popleft()
                if q and q[0] - k <= lookahead_n:
                    out[ci, ti] = (q[0] - k) * self.scenario.step_s
                else:
                    out[ci, ti] = math.inf if horizon_known and not q else math.nan
        return out


class ControllerNode(Node):
    """Sim-time owner and result collector (see module docstring)."""

    def __init__(self, **kwargs):
        kwargs.setdefault("namespace", common.NAMESPACE)
        super().__init__("controller_node", **kwargs)
        common.declare_config_parameters(self)
        self.declare_parameter("mode", "lockstep", common.describe(
            "lockstep | realtime | external; read at startup"))
        self.declare_parameter("real_time_factor", 1.0, common.float_range(
            1e-3, 1e6, "realtime mode: sim seconds per wall second"))
        self.declare_parameter("resend_timeout_s", 2.0, common.float_range(
            0.01, 3600.0, "wall seconds without the metrics of the current epoch before /clock is sent again"))
        self.declare_parameter("lookahead_s", 600.0, common.float_range(
            0.0, 1e9, "sim seconds the forecast runs the engine ahead of the clock"))
        self.declare_parameter("forecast", True, common.describe(
            "publish waits/forecast (costs one extra engine epoch per epoch); read at startup"))
        self.declare_parameter("start_paused", False, common.describe(
            "start paused at t_start (then ~/step or ~/pause false)"))
        self.declare_parameter("write_run_dir", True, common.describe(
            "write summary.json and epochs.parquet at the horizon"))
        self.declare_parameter("out_dir", "", common.describe(
            "run directory ('' = runs/<UTC timestamp>-<config hash>)"))
        self.declare_parameter("shutdown_when_done", True, common.describe(
            "exit once the run directory is written"))
        self.declare_parameter("finish_timeout_s", 30.0, common.float_range(
            0.1, 3600.0, "wall seconds to wait for missing rows after the last epoch"))
        self.declare_parameter("wait_for_pipeline", True, common.describe(
            "publish epoch 0 only once /clock, satellites and edges have subscribers and metrics a publisher"))
        self.declare_parameter("connectivity_node", "connectivity_node", common.describe(
            "name of the connectivity node whose ~/reset is called on reset; read at startup"))
        self.add_on_set_parameters_callback(
            lambda params: common.refuse_config_changes(params, self._check_param))

        self.mode = self.get_parameter("mode").value
        if self.mode not in MODES:
            raise ConfigError("mode", self.mode, " | ".join(MODES))
        self.cfg = common.load_node_config(self)
        self.scenario = Scenario.from_config(self.cfg)
        self.sim = SimTime.from_config(self.cfg)
        self.n_epochs = self.scenario.n_epochs
        self.step_s = self.scenario.step_s
        self.thresholds = np.asarray(self.scenario.thresholds, np.float64)
        self.windows_n = np.asarray(sorted(self.scenario.windows_n), np.int64)
        self.window_s = self.windows_n * self.step_s
        self.criteria = self.cfg["analysis"]["criteria"]
        self._metrics_dtype = metrics_dtype(self.thresholds, self.criteria)
        self.forecaster = Forecaster(self.scenario) if self.get_parameter("forecast").value else None
        self._need = WindowForest(self.scenario.n_stations, self.scenario.station_cities, [1],
                                  self.thresholds, 1) if self.forecaster is None else self.forecaster.forest
        self.paused = bool(self.get_parameter("start_paused").value)
        self.done = Future()
        self.summary = None
        self.run_path = None

        if self.mode != "external":
            self._clock_pub = self.create_publisher(Clock, "/clock", common.QOS_CLOCK)
        else:
            self._clock_sub = self.create_subscription(Clock, "/clock", self._on_external_clock,
                                                       common.QOS_CLOCK_SUB)
        self._waits_pub = self.create_publisher(PointCloud2, "waits", common.QOS_TABLE)
        self._forecast_pub = self.create_publisher(PointCloud2, "waits/forecast", common.QOS_TABLE)
        self._subs = [
            self.create_subscription(PointCloud2, "metrics", self._on_metrics, common.QOS_TABLE),
            self.create_subscription(PointCloud2, "metrics/windows", self._on_windows, common.QOS_TABLE),
            self.create_subscription(PointCloud2, "metrics/accumulation", self._on_accumulation, common.QOS_TABLE),
        ]
        self.create_service(SetBool, "~/pause", self._on_pause)
        self.create_service(Trigger, "~/step", self._on_step)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self._reset_client = self.create_client(
            Trigger, f"{self.get_parameter('connectivity_node').value}/reset")
        self._timer = common.WallTimer.create(self, 0.02, self._tick)
        self._rt_timer = None
        self._diag = common.Diagnostics(self, self._diagnostics)
        self._resetting = False
        self._start_run()
        self.get_logger().info(f"{self.mode} mode, {self.n_epochs} epochs of {self.step_s:g} s"
                               + (" (paused)" if self.paused else ""))

    # ------------------------------------------------------------------ state

    def _check_param(self, p):
        if p.name in ("mode", "forecast", "connectivity_node"):
            return f"{p.name} is read at startup only"
        return None

    def _start_run(self):
        K, n_w, n_t = self.n_epochs, len(self.windows_n), len(self.thresholds)
        self.k_pub = -1
        self._t_pub = 0.0
        self.got_metrics = np.zeros(K, bool)
        self.n_metrics = 0
        self.lcc_frac = np.zeros(K)
        self.city_frac = np.zeros(K)
        self.S = np.zeros(K)
        self.E = np.zeros(K)
        self.n_edges = np.zeros(K, np.int64)
        self.held = np.zeros(K, bool)
        self.win_pairs = np.zeros((n_w, K), np.int64)
        self.win_lcc = np.zeros((n_w, K), np.int64)
        self.got_win = np.zeros((n_w, K), bool)
        self.accum = np.full((2 * n_t, K), -1, np.int64)
        self.got_acc = np.zeros((2 * n_t, K), bool)
        self._win_next = np.zeros(n_w, np.int64)
        self.tracker = WaitTracker(np.stack([self._need.need_pairs, self._need.need_lcc]), n_w, self.step_s)
        if self.forecaster is not None:
            self.forecaster.reset()
        self.resends = 0
        self.clock_skips = 0
        self.rejected = 0
        self.current_k = -1
        self.finished = False
        self._rt_started = False
        self._t_last_metrics = None
        self._t_first_metrics = None
        self._wall0 = time.perf_counter()
        self._run_dir = None

    def _ensure_run_dir(self):
        """Open the run directory (marked INCOMPLETE) when the run's first epoch starts."""
        if self._run_dir is None and self.get_parameter("write_run_dir").value:
            out = self.get_parameter("out_dir").value
            self.run_path = Path(out) if out else default_run_dir(self.cfg)
            self._run_dir = RunDir(self.run_path, self.cfg)

    @property
    def epochs_done(self):
        """Epochs whose metrics arrived (for progress bars)."""
        return self.n_metrics

    # ------------------------------------------------------------------ clock

    def _publish_epoch(self, k):
        self._clock_pub.publish(self.sim.clock(k))
        self.k_pub = k
        self._on_epoch(k)
        # the resend timeout runs from here: our own look-ahead work is not the pipeline's delay
        self._t_pub = time.monotonic()

    def _on_epoch(self, k):
        """Sim time is now epoch k: forecast from it."""
        self.current_k = k
        self._ensure_run_dir()
        if self.forecaster is None:
            return
        dt = self.step_s
        lookahead_n = int(math.floor(self.get_parameter("lookahead_s").value / dt + 1e-9))
        w = self.forecaster.waits_s(k, lookahead_n)
        horizon_s = (min(self.n_epochs - 1, k + lookahead_n) - k) * dt
        rows = []
        for c in self.criteria:
            ci = CRITERION_CODE[c]
            t = np.empty(len(self.thresholds), FORECAST_DTYPE)
            t["criterion"] = ci
            t["threshold"] = self.thresholds
            t["k"] = k
            t["wait_s"] = w[ci]
            t["lookahead_s"] = horizon_s
            rows.append(t)
        self._forecast_pub.publish(to_cloud(np.concatenate(rows), self.sim.stamp(k)))

    def _on_external_clock(self, msg):
        try:
            k = self.sim.epoch(msg.clock)
        except MessageError as exc:
            self.rejected += 1
            self.get_logger().error(f"/clock rejected: {exc}", throttle_duration_sec=5.0)
            return
        if 0 <= k < self.n_epochs and k != self.current_k:
            self._on_epoch(k)

    def _pipeline_ready(self):
        if not self.get_parameter("wait_for_pipeline").value:
            return True
        return (self.count_subscribers("/clock") > 0 and self.count_subscribers("satellites") > 0
                and self.count_subscribers("edges") > 0 and self.count_publishers("metrics") > 0)

    def _tick(self):
        if self.mode == "external" or self._resetting or self.finished:
            self._check_finish()
            return
        now = time.monotonic()
        if self.k_pub < 0:
            if not self.paused and self._pipeline_ready():
                self._publish_epoch(0)
            return
        waiting = not self.got_metrics[self.k_pub]
        lockstep_like = self.mode == "lockstep" or not self._rt_started or self.k_pub == self.n_epochs - 1
        if waiting and lockstep_like and now - self._t_pub > self.get_parameter("resend_timeout_s").value:
            self.resends += 1
            self.get_logger().warn(f"no metrics for epoch {self.k_pub} in "
                                   f"{now - self._t_pub:.1f} s: sending /clock again")
            self._clock_pub.publish(self.sim.clock(self.k_pub))
            self._t_pub = now
        self._check_finish()

    def _realtime_tick(self):
        if not self._rt_started or self.paused or self._resetting or self.k_pub >= self.n_epochs - 1:
            return
        rtf = self.get_parameter("real_time_factor").value
        target = min(self.n_epochs - 1,
                     int(math.floor((time.monotonic() - self._rt_anchor) * rtf / self.step_s + 1e-9)))
        if target > self.k_pub:
            self.clock_skips += target - self.k_pub - 1
            self._publish_epoch(target)

    def _start_realtime(self):
        rtf = self.get_parameter("real_time_factor").value
        self._rt_anchor = time.monotonic() - self.k_pub * self.step_s / rtf
        self._rt_started = True
        if self._rt_timer is not None:
            self.destroy_timer(self._rt_timer)
        self._rt_timer = common.WallTimer.create(self, max(1e-4, self.step_s / rtf), self._realtime_tick)

    def _advance(self):
        """Metrics of the published epoch are in: move on as the mode says."""
        if self.paused or self._resetting or self.k_pub >= self.n_epochs - 1:
            return
        if self.mode == "lockstep":
            self._publish_epoch(self.k_pub + 1)
        elif self.mode == "realtime" and not self._rt_started:
            self._start_realtime()

    # ---------------------------------------------------------------- results

    def _decode(self, msg, dtype, what):
        try:
            return from_cloud(msg, dtype)
        except MessageError as exc:
            self.rejected += 1
            self.get_logger().error(f"{what} message rejected: {exc}", throttle_duration_sec=5.0)
            return None

    def _on_metrics(self, msg):
        rows = self._decode(msg, self._metrics_dtype, "metrics")
        if rows is None or rows.shape[0] != 1:
            return
        r = rows[0]
        k = int(r["k"])
        if k >= self.n_epochs or self._resetting:
            return
        if not self.got_metrics[k]:
            self.got_metrics[k] = True
            self.n_metrics += 1
            self.lcc_frac[k] = r["lcc_frac"]
            self.city_frac[k] = r["city_frac"]
            self.S[k] = r["S"]
            self.E[k] = r["E"]
            self.n_edges[k] = r["n_edges"]
            self.held[k] = bool(r["held"])
            self._t_last_metrics = time.monotonic()
            if self._t_first_metrics is None:
                self._t_first_metrics = self._t_last_metrics
        if k == self.k_pub:
            self._advance()
        self._check_finish()

    def _on_windows(self, msg):
        rows = self._decode(msg, WINDOW_DTYPE, "windows")
        if rows is None or self._resetting or not rows.shape[0]:
            return
        w = np.searchsorted(self.window_s, rows["window_s"])
        k = rows["k"].astype(np.int64)
        ok = (w < len(self.window_s)) & (k < self.n_epochs)
        ok[ok] &= self.window_s[w[ok]] == rows["window_s"][ok]
        if not ok.all():
            self.rejected += 1
            self.get_logger().error("windows rows with an unknown window or epoch ignored", throttle_duration_sec=5.0)
        w, k, rows = w[ok], k[ok], rows[ok]
        self.win_pairs[w, k] = rows["city_pairs"]
        self.win_lcc[w, k] = rows["lcc_size"]
        self.got_win[w, k] = True
        for wi in np.unique(w):
            p = int(self._win_next[wi])
            while p < self.n_epochs and self.got_win[wi, p]:
                self.tracker.update(wi, p, self.win_pairs[wi, p], self.win_lcc[wi, p])
                p += 1
            self._win_next[wi] = p
        self._waits_pub.publish(to_cloud(self.tracker.table(self.thresholds, self.window_s, self.criteria),
                                         msg.header.stamp))
        self._check_finish()

    def _on_accumulation(self, msg):
        rows = self._decode(msg, ACCUMULATION_DTYPE, "accumulation")
        if rows is None or self._resetting or not rows.shape[0]:
            return
        n_t = len(self.thresholds)
        ti = np.searchsorted(self.thresholds, rows["threshold"])
        k = rows["k"].astype(np.int64)
        ok = (ti < n_t) & (k < self.n_epochs) & (rows["criterion"] < len(CRITERIA))
        ok[ok] &= self.thresholds[ti[ok]] == rows["threshold"][ok]
        if not ok.all():
            self.rejected += 1
            self.get_logger().error("accumulation rows with an unknown threshold or epoch ignored",
                                    throttle_duration_sec=5.0)
        r = rows["criterion"][ok].astype(np.int64) * n_t + ti[ok]
        self.accum[r, k[ok]] = rows["accumulation_epochs"][ok]
        self.got_acc[r, k[ok]] = True
        self._check_finish()

    def trace(self):
        """The :class:`Trace` rebuilt from the received rows."""
        need = self._need
        return Trace(step_s=self.step_s, n_stations=self.scenario.n_stations, total_pairs=need.total_pairs,
                     windows_n=self.windows_n.copy(), thresholds=self.thresholds.copy(),
                     lcc_frac=self.lcc_frac.copy(), city_frac=self.city_frac.copy(), S=self.S.copy(),
                     E=self.E.copy(), n_edges=self.n_edges.copy(), win_pairs=self.win_pairs.copy(),
                     win_lcc=self.win_lcc.copy(), accum=self.accum.copy(), need_pairs=need.need_pairs.copy(),
                     need_lcc=need.need_lcc.copy())

    def _check_finish(self):
        if self.finished or self.n_metrics < self.n_epochs:
            return
        if not (self.got_win.all() and self.got_acc.all()):
            if time.monotonic() - self._t_last_metrics > self.get_parameter("finish_timeout_s").value:
                self.finished = True
                reason = "window or accumulation rows missing after the last epoch"
                self.get_logger().error(reason)
                if self._run_dir is not None:
                    self._run_dir.mark_interrupted(reason)
                if not self.done.done():
                    self.done.set_result(1)
            return
        self.finished = True
        self._ensure_run_dir()
        wall_s = time.perf_counter() - self._wall0
        steady_s = self._t_last_metrics - self._t_first_metrics
        trace = self.trace()
        sc = self.scenario
        counts = {"n_satellites": sc.n_satellites, "n_stations": sc.n_stations,
                  "n_cities": sc.n_cities, "period_s": sc.constellation.primary_period_s}
        summary = summarize(trace, self.cfg, counts, timing=None)
        summary["timing"] = {"front_end": f"twin/{self.mode}", "wall_s": round(wall_s, 4),
                             "epochs_per_s": round(self.n_epochs / max(wall_s, 1e-9), 4),
                             "steady_epochs_per_s": round((self.n_epochs - 1) / max(steady_s, 1e-9), 4),
                             "clock_resends": int(self.resends), "dropped_epochs": int(self.held.sum()),
                             "clock_skips": int(self.clock_skips)}
        self.summary = summary
        if self._run_dir is not None:
            write_epochs_parquet(trace, self._run_dir.path / "epochs.parquet")
            self._run_dir.write_summary(summary)
            self._run_dir.finish()
            self.get_logger().info(f"run complete: {self._run_dir.path}/summary.json")
        else:
            self.get_logger().info("run complete")
        if self.get_parameter("shutdown_when_done").value and not self.done.done():
            self.done.set_result(0)

    # --------------------------------------------------------------- services

    def _on_pause(self, request, response):
        if self.mode == "external":
            response.success = False
            response.message = "external mode: /clock belongs to another node"
            return response
        was = self.paused
        self.paused = bool(request.data)
        response.success = True
        if self.paused:
            response.message = f"paused after epoch {self.k_pub}"
        else:
            response.message = f"running from epoch {self.k_pub + 1}"
            if was and self.k_pub >= 0 and self.got_metrics[self.k_pub]:
                if self.mode == "realtime" and self._rt_started:
                    self._start_realtime()
                else:
                    self._advance()
        return response

    def _on_step(self, request, response):
        response.success = False
        if self.mode == "external":
            response.message = "external mode: /clock belongs to another node"
        elif not self.paused:
            response.message = "not paused: call ~/pause with data: true first"
        elif self._resetting:
            response.message = "a reset is in progress"
        elif self.k_pub >= self.n_epochs - 1:
            response.message = "at the horizon: nothing left to step"
        elif self.k_pub >= 0 and not self.got_metrics[self.k_pub]:
            response.message = f"epoch {self.k_pub} is still in flight"
        else:
            self._publish_epoch(self.k_pub + 1)
            response.success = True
            response.message = f"published epoch {self.k_pub}"
        return response

    def _on_reset(self, request, response):
        if self._resetting:
            response.success = False
            response.message = "a reset is already in progress"
            return response
        if not self._reset_client.service_is_ready():
            response.success = False
            response.message = f"{self._reset_client.srv_name} is not available"
            return response
        self._resetting = True
        if self._rt_timer is not None:
            self.destroy_timer(self._rt_timer)
            self._rt_timer = None
        if self._run_dir is not None and not self.finished:
            self._run_dir.mark_interrupted("reset before the horizon")
        future = self._reset_client.call_async(Trigger.Request())
        future.add_done_callback(self._after_reset)
        response.success = True
        response.message = "reset requested: the run restarts at t_start once the connectivity node confirms"
        return response

    def _after_reset(self, future):
        result = future.result()
        if result is None or not result.success:
            self._resetting = False
            self.get_logger().error(f"reset refused by {self._reset_client.srv_name}: "
                                    f"{getattr(result, 'message', 'no response')}")
            return
        self._start_run()
        self._resetting = False
        self.get_logger().info("reset: back to t_start")

    # ---------------------------------------------------------------- misc

    def _diagnostics(self):
        level = common.WARN if (self.rejected or self.held.any()) else common.OK
        state = "paused" if self.paused else ("done" if self.finished else "running")
        return level, f"{state}: epoch {self.k_pub}/{self.n_epochs}", {
            "mode": self.mode, "epoch": self.k_pub, "metrics_received": self.n_metrics,
            "clock_resends": self.resends, "dropped_epochs": int(self.held.sum()),
            "clock_skips": self.clock_skips, "rejected": self.rejected,
            "run_dir": str(self.run_path) if self.run_path else ""}

    def close(self):
        """Mark an unfinished run directory as interrupted (node shutdown)."""
        if self._run_dir is not None and not self.finished:
            self._run_dir.mark_interrupted("controller stopped before the horizon")


def main(args=None):
    """Executable ``controller_node``."""
    return common.run_node(ControllerNode, args, "controller_node")


if __name__ == "__main__":
    raise SystemExit(main())
