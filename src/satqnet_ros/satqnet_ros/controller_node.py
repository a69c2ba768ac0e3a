"""Controller node: owns sim time, tracks waiting times, writes the run directory.

Modes (parameter ``mode``):

- ``lockstep`` (default): publishes /clock for epoch k only once the
  ``metrics`` row of epoch k - ``lockstep_window`` has arrived, so no epoch
  is ever skipped and at most ``lockstep_window`` epochs are in the pipeline
  at once (1 = strictly one epoch at a time; more lets the four stages work
  on consecutive epochs in parallel, with the same results: every stage
  handles its epochs in order and the connectivity node pushes them in
  order). When no metrics arrive within ``resend_timeout_s`` the clocks of
  the epochs in flight are published again (a restarted pipeline node picks
  them up; the connectivity node never counts an epoch twice);
- ``realtime``: after epoch 0 has gone through the pipeline, epoch k is
  published at wall time k*dt/real_time_factor; stages that fall behind skip
  to the newest epoch and the connectivity node holds the skipped ones
  (``held`` rows, counted as dropped epochs);
- ``external``: /clock belongs to someone else; the node only follows it
  (forecasts) and the result topics (waits, run directory).

Per (criterion, threshold, window) in sim time it publishes ``waits``: up or
down at the latest final window start, the open down run so far, the last
completed down run, the running mean forward wait (MODEL.md s8). The rows it
receives go into a :class:`satqnet_core.streaming.TraceCollector`, whose
:class:`~satqnet_core.streaming.WaitTracker` gives those values. On every
clock epoch it publishes ``waits/forecast``: the forward wait W_k at W = dt
per threshold from a :class:`satqnet_core.streaming.Forecaster`, which runs
the core engine ahead of sim time up to ``lookahead_s`` (each epoch computed
once). +inf: no up epoch before the trace end (as in the batch); NaN: none
within the look-ahead, which ends before the trace does.

At the horizon the collector assembles the :class:`~satqnet_core.engine.Trace`
and :meth:`satqnet_core.run.RunResult.from_trace` summarises it (the same
numbers as ``satqnet run``); the node writes ``summary.json`` and
``epochs.parquet``, then completes its ``done`` future (the executable exits)
unless ``shutdown_when_done`` is false.

Services: ``~/pause`` (SetBool), ``~/step`` (Trigger: one epoch while
paused), ``~/reset`` (Trigger: back to t_start with every statistic cleared;
calls ``<connectivity_node>/reset`` first and restarts once it confirms).
For schedulers (:mod:`satqnet_ros.scheduler_api`): ``~/query_wait``,
``~/get_path``, the ``~/await_connectivity`` action and the latched
``cities`` table.
"""

import math
import re
import time

import numpy as np
from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2
from std_srvs.srv import SetBool, Trigger

from satqnet_core.errors import ConfigError
from satqnet_core.results import RunDir, write_epochs_parquet
from satqnet_core.run import RunResult
from satqnet_core.scenario import Scenario
from satqnet_core.streaming import Forecaster, TraceCollector
from satqnet_interfaces.msg import Forecast, Metrics, Waits

from . import common, scheduler_api
from .integrity import Counters, PublisherPin, integrity_block, verdict
from .messages import (ACCUMULATION_DTYPE, CRITERION_CODE, WAITS_DTYPE, WINDOW_DTYPE, MessageError,
                       SimTime, from_cloud)
from .pipeline_watch import HEARTBEAT_PERIOD_S, Heartbeat, PipelineWatch, missing_subscribers, startup_line
from .rundir import check_out_dir, claim_run_dir, twin_run_dir
from .typed_messages import forecast_msg, waits_msg

__all__ = ["ControllerNode", "main"]

MODES = ("lockstep", "realtime", "external")


class ControllerNode(Node):
    """Sim-time owner and result collector (see module docstring)."""

    def __init__(self, **kwargs):
        kwargs.setdefault("namespace", common.NAMESPACE)
        super().__init__("controller_node", **kwargs)
        common.declare_config_parameters(self)
        self.declare_parameter("mode", "lockstep", common.describe(
            "lockstep | realtime | external; read at startup", read_only=True))
        self.declare_parameter("real_time_factor", 1.0, common.float_range(
            1e-3, 1e6, "realtime mode: sim seconds per wall second"))
        self.declare_parameter("lockstep_window", common.LOCKSTEP_WINDOW_DEFAULT, common.int_range(
            1, common.EPOCH_QUEUE_DEPTH, "lockstep mode: epochs in the pipeline at once (1 = one at a time)"))
        self.declare_parameter("resend_timeout_s", 2.0, common.float_range(
            0.01, 3600.0, "wall seconds without the metrics of the current epoch before /clock is sent again"))
        self.declare_parameter("lookahead_s", 600.0, common.float_range(
            0.0, 1e9, "sim seconds the forecast runs the engine ahead of the clock"))
        self.declare_parameter("forecast", True, common.describe(
            "publish waits/forecast (costs one extra engine epoch per epoch); read at startup", read_only=True))
        self.declare_parameter("start_paused", False, common.describe(
            "start paused at t_start (then ~/step or ~/pause false); read at startup", read_only=True))
        self.declare_parameter("write_run_dir", True, common.describe(
            "write summary.json and epochs.parquet at the horizon; read at startup", read_only=True))
        self.declare_parameter("out_dir", "", common.describe(
            "run directory, new or empty ('' = runs/<UTC timestamp>-<config hash>-<namespace>, made unique); "
            "read at startup", read_only=True))
        self.declare_parameter("shutdown_when_done", True, common.describe(
            "exit once the run directory is written"))
        self.declare_parameter("finish_timeout_s", 30.0, common.float_range(
            0.1, 3600.0, "wall seconds to wait for missing rows after the last epoch"))
        self.declare_parameter("wait_for_pipeline", True, common.describe(
            "publish epoch 0 only once /clock, satellites and edges have subscribers and metrics a publisher"))
        self.declare_parameter("wait_for_subscribers", [""], common.describe(
            "before epoch 0, wait for these subscriptions of `metrics` besides the controller's: node names, "
            "or a number N = at least N subscriptions ([''] = none)"))
        self.declare_parameter("connectivity_node", "connectivity_node", common.describe(
            "name of the connectivity node whose ~/reset is called on reset; read at startup", read_only=True))
        self.add_on_set_parameters_callback(
            lambda params: common.refuse_config_changes(params, self._check_param))
        self.add_post_set_parameters_callback(self._after_set_parameters)

        self.mode = self.get_parameter("mode").value
        if self.mode not in MODES:
            raise ConfigError("mode", self.mode, " | ".join(MODES))
        self.cfg = common.load_node_config(self)
        self.scenario = Scenario.from_config(self.cfg)
        self.sim = SimTime.from_config(self.cfg)
        self.n_epochs = self.scenario.n_epochs
        self.step_s = self.scenario.step_s
        self.collector = TraceCollector(self.scenario)
        self.thresholds = self.collector.thresholds
        self.window_s = self.collector.window_s
        self.criteria = self.cfg["analysis"]["criteria"]
        self.forecaster = Forecaster(self.scenario) if self.get_parameter("forecast").value else None
        self.paused = bool(self.get_parameter("start_paused").value)
        self.done = Future()
        self.summary = None
        self.run_path = None
        self._run_path_finished = False
        if self.get_parameter("write_run_dir").value and self.get_parameter("out_dir").value:
            check_out_dir(self.get_parameter("out_dir").value)

        if self.mode != "external":
            self._clock_pub = self.create_publisher(Clock, "/clock", common.QOS_CLOCK)
        else:
            self._clock_sub = self.create_subscription(Clock, "/clock", self._on_external_clock,
                                                       common.QOS_CLOCK_SUB)
        self._waits_pub = self.create_publisher(Waits, "waits", common.QOS_RESULTS)
        self._forecast_pub = self.create_publisher(Forecast, "waits/forecast", common.QOS_RESULTS)
        self._subs = [
            self.create_subscription(Metrics, "metrics", self._on_metrics, common.QOS_TABLE),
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
        self._diag = common.Diagnostics(self, self._diagnostics,
                                        stamp=lambda: self.sim.stamp(min(max(self.k_pub, 0), self.n_epochs - 1)))
        self._resetting = False
        self.watch = PipelineWatch(self, self.cfg, on_restart=self._on_stage_restart)
        self._t_started = time.monotonic()
        self._watch_text = ""
        self._watch_logged = ("", 0.0)
        self._leftover_checked = False
        self._leftover_pending = False
        self._refused = False
        self._closing = None
        self.integrity = Counters()
        self._pins = [PublisherPin(self, topic, "connectivity_node", self.integrity)
                      for topic in ("metrics", "metrics/windows", "metrics/accumulation")]
        if self.mode != "external":
            self._pins.append(PublisherPin(self, "/clock", "controller_node", self.integrity))
        self.epoch_hooks = []  # called with k whenever sim time moves to epoch k
        self.scheduler = scheduler_api.attach(self)
        self._start_run()
        self._heartbeat = Heartbeat(self, self.cfg, lambda: self.k_pub, info={"mode": self.mode})
        startup_line(self, self.cfg, f"{self.mode} mode, {self.n_epochs} epochs of {self.step_s:g} s"
                     + (" (paused)" if self.paused else ""))

    # ------------------------------------------------------------------ state

    def _check_param(self, p):
        if p.name in ("mode", "forecast", "connectivity_node"):
            return f"{p.name} is read at startup only"
        if p.name in ("wait_for_pipeline", "wait_for_subscribers") and self.k_pub >= 0:
            return f"{p.name} applies before epoch 0 only (the run is at epoch {self.k_pub}; ~/reset to start again)"
        return None

    def _after_set_parameters(self, params):
        # a new real_time_factor paces from the current epoch on (not from t_start)
        if any(p.name == "real_time_factor" for p in params) and self._rt_started and not self.paused:
            self._start_realtime()

    def _start_run(self):
        self.k_pub = -1
        self._answered = -1  # the last published epoch whose metrics came back after it went out (in order)
        self._t_pub = 0.0
        self.collector.reset()
        if self.forecaster is not None:
            self.forecaster.reset()
        self.resends = 0
        self.redrives = 0
        self._redrive_until = -1
        self.clock_skips = 0
        self.rejected = 0
        self.current_k = -1
        self._hooked = -1  # the last epoch whose epoch_hooks ran
        self.finished = False
        self._rt_started = False
        self._t_last_metrics = None
        self._t_first_metrics = None
        self._wall0 = time.perf_counter()
        self._run_dir = None

    def _ensure_run_dir(self):
        """Open the run directory (marked INCOMPLETE) when the run's first epoch starts.

        A run claims a directory of its own (:func:`satqnet_ros.rundir.claim_run_dir`);
        a run restarted by ``~/reset`` before the horizon reuses its unfinished one.
        """
        if self._run_dir is None and self.get_parameter("write_run_dir").value:
            if self.run_path is None or self._run_path_finished:
                out = self.get_parameter("out_dir").value
                first = self.run_path is None
                self.run_path = (claim_run_dir(out, reuse_empty=first) if out
                                 else claim_run_dir(twin_run_dir(self.cfg, self.get_namespace())))
                self._run_path_finished = False
            self._run_dir = RunDir(self.run_path, self.cfg)

    @property
    def epochs_done(self):
        """Epochs whose metrics arrived (for progress bars)."""
        return self.collector.n_metrics

    @property
    def n_metrics(self):
        return self.collector.n_metrics

    @property
    def got_metrics(self):
        """(K,) bool: the metrics of epoch k arrived."""
        return self.collector.got_metrics

    @property
    def held(self):
        """(K,) bool: epoch k was held upstream (a dropped epoch, realtime mode)."""
        return self.collector.held

    # ------------------------------------------------------------------ clock

    def _publish_epoch(self, k):
        self._clock_pub.publish(self.sim.clock(k))
        self.k_pub = k
        self._on_epoch(k)
        # the resend timeout runs from here: our own look-ahead work is not the pipeline's delay
        self._t_pub = time.monotonic()

    def _on_epoch(self, k):
        """Epoch k's clock went out: forecast from it (and, but in lockstep, sim time is now k)."""
        self._ensure_run_dir()
        if k <= self._redrive_until:
            return  # a re-driven epoch had its hooks and its forecast the first time
        if self.mode != "lockstep":
            self._now(k)
        if self.forecaster is None:
            return
        dt = self.step_s
        lookahead_n = int(math.floor(self.get_parameter("lookahead_s").value / dt + 1e-9))
        w = self.forecaster.waits_s(k, lookahead_n)
        horizon_s = (min(self.n_epochs - 1, k + lookahead_n) - k) * dt
        codes = [CRITERION_CODE[c] for c in self.criteria]
        self._forecast_pub.publish(forecast_msg(
            k, np.repeat(codes, len(self.thresholds)), np.tile(self.thresholds, len(codes)),
            np.concatenate([w[ci] for ci in codes]), horizon_s, self.sim.stamp(k)))

    def _now(self, k):
        """Sim time moves to epoch k: the scheduler's "now" and its per-epoch hooks (each epoch once, in order).

        In lockstep that is when the metrics of k are in (the clocks of up to
        ``lockstep_window`` - 1 later epochs may be out already, feeding the
        pipeline); otherwise when k's clock goes out.
        """
        first = self._hooked + 1 if self.mode == "lockstep" else k
        for j in range(first, k + 1):
            self.current_k = j
            for hook in self.epoch_hooks:
                hook(j)
        self._hooked = max(self._hooked, k)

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
        problems = self.watch.problems(-1, self._stale_s())
        if problems:
            self._report(problems, self._t_started)
            return False
        if not (self.count_subscribers("/clock") > 0 and self.count_subscribers("satellites") > 0
                and self.count_subscribers("edges") > 0 and self.count_publishers("metrics") > 0):
            return False
        waiting = missing_subscribers(self, "metrics", self.get_parameter("wait_for_subscribers").value)
        if waiting:
            self._report(waiting, self._t_started)
            return False
        if not self._leftover_checked:
            return self._check_leftover()
        self._watch_text = ""
        return True

    # --------------------------------------------------------- pipeline watch

    def _stale_s(self):
        return max(self.get_parameter("resend_timeout_s").value, 4 * HEARTBEAT_PERIOD_S)

    def _report(self, problems, since):
        """Name the stages in the way (diagnostics at once, the log after resend_timeout_s, on change or every 10 s)."""
        text = "; ".join(problems)
        self._watch_text = text
        now = time.monotonic()
        if now - since < self.get_parameter("resend_timeout_s").value:
            return
        key = re.sub(r"[0-9.]+ s\b", "", text)  # a new line when the stages' state changes, not their seconds
        last, t_last = self._watch_logged
        if key != last or now - t_last > 10.0:
            # rclpy wants one severity per call site
            if "refused" in text:
                self.get_logger().error(f"waiting for the pipeline: {text}")
            else:
                self.get_logger().warn(f"waiting for the pipeline: {text}")
            self._watch_logged = (key, now)

    def _check_leftover(self):
        """A connectivity node that holds epochs of an earlier run is reset before epoch 0."""
        conn = self.watch.stages["connectivity_node"]
        if conn.epoch < 0:
            self._leftover_checked = True
            return True
        if not self._leftover_pending and self._reset_client.service_is_ready():
            self.get_logger().info(f"connectivity_node holds epochs 0..{conn.epoch} of an earlier run: "
                                   "resetting it for a new run")
            self._leftover_pending = True
            self._reset_client.call_async(Trigger.Request()).add_done_callback(self._after_leftover_reset)
        return False

    def _after_leftover_reset(self, future):
        self._leftover_pending = False
        result = future.result()
        if result is not None and result.success:
            self._leftover_checked = True

    def _on_stage_restart(self, stage):
        """A stage came back mid-run: re-drive a fresh connectivity node, resend the clock to the others."""
        if self.mode != "lockstep" or self.k_pub < 0 or self.finished or self._resetting:
            return
        if stage.name == "connectivity_node" and stage.epoch < self.k_pub:
            e = stage.epoch + 1
            self.get_logger().warn(f"connectivity_node restarted with epochs up to {stage.epoch}: re-driving "
                                   f"epochs {e}..{self.k_pub} (the results already in are kept)")
            self.redrives += 1
            self._redrive_until = max(self._redrive_until, self.k_pub)
            self.k_pub = self._answered = e - 1
            if not (self.paused or self._refused):
                self._fill_window()
        elif self._answered != self.k_pub and not self.paused:
            self._resend_in_flight()

    def _tick(self):
        for pin in self._pins:
            pin.check()
        if self.mode == "lockstep" and self.k_pub >= 0 and not self.finished:
            reason = self._integrity()[1]
            if reason:
                self._fail(reason)
                return
        if self.mode == "external" or self._resetting or self.finished:
            self._check_finish()
            return
        now = time.monotonic()
        if self.k_pub < 0:
            if not self.paused and self._pipeline_ready():
                if self.mode == "lockstep":
                    self._fill_window()
                else:
                    self._publish_epoch(0)
            return
        if self._refused:
            if not self.watch.mismatched():
                self._refused = False
                self._watch_text = ""
                self._advance()
            return
        waiting = self._answered != self.k_pub  # (a re-driven epoch's metrics are known, yet awaited)
        lockstep_like = self.mode == "lockstep" or not self._rt_started or self.k_pub == self.n_epochs - 1
        if waiting and lockstep_like and now - self._t_pub > self.get_parameter("resend_timeout_s").value:
            self.resends += 1
            problems = self.watch.problems(self.k_pub, self._stale_s())
            self._watch_text = "; ".join(problems)
            first = self._first_awaited()
            epochs = f"epoch {first}" if first == self.k_pub else f"epochs {first}..{self.k_pub}"
            self.get_logger().warn(f"no metrics for {epochs} in {now - self._t_pub:.1f} s: "
                                   f"{self._watch_text or 'every stage is up'}; sending /clock again")
            self._resend_in_flight()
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
        if self.watch.mismatched():
            self._refused = True
            self._report(self.watch.mismatched(), 0.0)
            return
        if self.mode == "lockstep":
            self._fill_window()
        elif self.mode == "realtime" and not self._rt_started:
            self._start_realtime()

    def _fill_window(self):
        """Lockstep: publish the next epochs until ``lockstep_window`` of them are in flight."""
        last = min(self.n_epochs - 1, self._answered + int(self.get_parameter("lockstep_window").value))
        while self.k_pub < last:
            self._publish_epoch(self.k_pub + 1)

    def _first_awaited(self):
        """The first epoch whose metrics are awaited: lockstep waits on every epoch in flight, the others on k_pub."""
        return self._answered + 1 if self.mode == "lockstep" else self.k_pub

    def _resend_in_flight(self):
        """Publish the clocks of the epochs whose metrics are awaited again, in order."""
        for k in range(max(self._first_awaited(), 0), self.k_pub + 1):
            self._clock_pub.publish(self.sim.clock(k))
        self._t_pub = time.monotonic()

    # ---------------------------------------------------------------- results

    def _decode(self, msg, dtype, what):
        try:
            return from_cloud(msg, dtype)
        except MessageError as exc:
            self.rejected += 1
            self.get_logger().error(f"{what} message rejected: {exc}", throttle_duration_sec=5.0)
            return None

    def _on_metrics(self, msg):
        k = int(msg.k)
        if k >= self.n_epochs or self._resetting:
            return
        if self.mode == "lockstep" and k > self.k_pub:
            self.rejected += 1
            self.get_logger().error(f"metrics of epoch {k} rejected: its clock has not gone out (epoch {self.k_pub})",
                                    throttle_duration_sec=5.0)
            return
        if self.collector.add_metrics(k, msg.lcc_frac, msg.city_frac, msg.mean_rate_hz, msg.total_rate_hz,
                                      msg.n_edges, msg.held):
            self._watch_text = ""
            self._t_last_metrics = time.monotonic()
            if self._t_first_metrics is None:
                self._t_first_metrics = self._t_last_metrics
        if self.mode == "lockstep" and self._answered < k <= self.k_pub:
            # the connectivity node answers in epoch order: every epoch up to k is in
            self._answered = k
            self._now(k)
            self._advance()
        elif k == self.k_pub:
            self._answered = k
            self._advance()
        self._check_finish()

    def _on_windows(self, msg):
        rows = self._decode(msg, WINDOW_DTYPE, "windows")
        if rows is None or self._resetting or not rows.shape[0]:
            return
        if self.collector.add_windows(rows["window_s"], rows["k"], rows["city_pairs"], rows["lcc_size"]):
            self.rejected += 1
            self.get_logger().error("windows rows with an unknown window or epoch ignored", throttle_duration_sec=5.0)
        self._waits_pub.publish(waits_msg(self._waits_table(), msg.header.stamp))
        self._check_finish()

    def _waits_table(self):
        """The ``waits`` rows of the windows that have a value (criteria x windows x thresholds)."""
        state = self.collector.tracker.state()
        rows = []
        for c in self.criteria:
            ci = CRITERION_CODE[c]
            for w, ws in enumerate(self.window_s):
                if state["k"][w] < 0:
                    continue
                t = np.empty(len(self.thresholds), WAITS_DTYPE)
                t["criterion"] = ci
                t["threshold"] = self.thresholds
                t["window_s"] = ws
                t["k"] = state["k"][w]
                for name in ("up", "open_down_s", "last_down_s", "mean_wait_s", "n_down_runs", "up_fraction"):
                    t[name] = state[name][ci, :, w]
                rows.append(t)
        return np.concatenate(rows) if rows else np.zeros(0, WAITS_DTYPE)

    def _on_accumulation(self, msg):
        rows = self._decode(msg, ACCUMULATION_DTYPE, "accumulation")
        if rows is None or self._resetting or not rows.shape[0]:
            return
        if self.collector.add_accumulation(rows["criterion"], rows["threshold"], rows["k"],
                                           rows["accumulation_epochs"]):
            self.rejected += 1
            self.get_logger().error("accumulation rows with an unknown threshold or epoch ignored",
                                    throttle_duration_sec=5.0)
        self._check_finish()

    def _station_use(self):
        """Per-station use over the whole run, from the forecaster's engine (run to the end if it is off)."""
        forecaster = self.forecaster if self.forecaster is not None else Forecaster(self.scenario)
        forecaster.advance_to(self.n_epochs - 1)
        return forecaster.station_use

    def _check_finish(self):
        if self.finished or self.n_metrics < self.n_epochs:
            return
        if not self.collector.rows_complete:
            if time.monotonic() - self._t_last_metrics > self.get_parameter("finish_timeout_s").value:
                self.finished = True
                reason = "window or accumulation rows missing after the last epoch"
                self.get_logger().error(reason)
                if self._run_dir is not None:
                    self._run_dir.mark_interrupted(reason)
                if not self.done.done():
                    self.done.set_result(1)
            return
        if (self.mode == "lockstep" and not self.watch.beats_after(self._t_last_metrics)
                and time.monotonic() - self._t_last_metrics < self._stale_s()):
            return  # the stages' counters up to the last epoch are on their way
        block, reason = self._integrity()
        if reason:
            self._fail(reason)
            return
        self.finished = True
        self._ensure_run_dir()
        wall_s = time.perf_counter() - self._wall0
        steady_s = self._t_last_metrics - self._t_first_metrics
        result = RunResult.from_trace(self.scenario, self.collector.trace(station_use=self._station_use()))
        summary = result.summary
        summary["integrity"] = block
        summary["timing"] = {"front_end": f"twin/{self.mode}", "wall_s": round(wall_s, 4),
                             "epochs_per_s": round(self.n_epochs / max(wall_s, 1e-9), 4),
                             "steady_epochs_per_s": round((self.n_epochs - 1) / max(steady_s, 1e-9), 4),
                             "clock_resends": int(self.resends), "redrives": int(self.redrives),
                             "dropped_epochs": int(self.held.sum()),
                             "clock_skips": int(self.clock_skips)}
        self.summary = summary
        self._run_path_finished = True
        if self._run_dir is not None:
            write_epochs_parquet(result.trace, self._run_dir.path / "epochs.parquet")
            self._run_dir.write_summary(summary)
            self._run_dir.finish()
            self.get_logger().info(f"run complete: {self._run_dir.path}/summary.json")
        else:
            self.get_logger().info("run complete")
        if self.get_parameter("shutdown_when_done").value and not self.done.done():
            self.done.set_result(0)

    def _integrity(self):
        """The ``integrity`` block so far and the reason it fails this run (None = it does not)."""
        own = {"held": int(self.held.sum()), "rejected": int(self.rejected), "duplicates": 0,
               "forged": self.integrity.forged}
        block = integrity_block(own, {name: st.counters for name, st in self.watch.stages.items()})
        foreign = self.integrity.foreign + [f for st in self.watch.stages.values() for f in st.foreign]
        return block, verdict(block, self.mode, foreign)

    def _fail(self, reason):
        """End the run now with status 1 and one line; the run directory stays INCOMPLETE with the reason."""
        self.finished = True
        self.get_logger().error(reason)
        if self._run_dir is not None:
            self._run_dir.mark_interrupted(reason)
        if not self.done.done():
            self.done.set_result(1)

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
        self._leftover_checked = True  # the connectivity node has just been cleared
        self._resetting = False
        self.get_logger().info("reset: back to t_start")

    # ---------------------------------------------------------------- misc

    def _diagnostics(self):
        level = common.WARN if (self.rejected or self.held.any() or self._watch_text) else common.OK
        if "refused" in self._watch_text or "missing" in self._watch_text:
            level = common.ERROR
        state = self._closing or ("paused" if self.paused else ("done" if self.finished else "running"))
        message = f"{state}: epoch {self.k_pub}/{self.n_epochs}"
        if self._watch_text and not self._closing:
            message += f": {self._watch_text}"
        return level, message, {
            "mode": self.mode, "epoch": self.k_pub, "metrics_received": self.n_metrics,
            "clock_resends": self.resends, "dropped_epochs": int(self.held.sum()),
            "clock_skips": self.clock_skips, "rejected": self.rejected,
            "run_dir": str(self.run_path) if self.run_path else ""}

    def close(self):
        """Mark an unfinished run directory as interrupted (node shutdown)."""
        if self._run_dir is not None and not self.finished:
            self._run_dir.mark_interrupted("controller stopped before the horizon")
        self._closing = "done" if self.finished else "interrupted"
        try:
            self._diag.publish()  # the last status says how the run ended
        except Exception:  # noqa: BLE001 - the context may be shut down already (Ctrl-C)
            pass


def main(args=None):
    """Executable ``controller_node``."""
    return common.run_node(ControllerNode, args, "controller_node")


if __name__ == "__main__":
    raise SystemExit(main())
