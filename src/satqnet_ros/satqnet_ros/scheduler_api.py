"""The controller as a service for schedulers: wait queries, paths, an await action, the city table.

:func:`attach` gives a controller node (one call, at the end of its
``__init__``):

- ``cities`` (satqnet_interfaces/Cities, reliable + transient local): the
  city table with each city's station, published once;
- ``~/query_wait`` (QueryWait): when is a fraction ``threshold`` of the pairs
  among ``cities`` connected in the window union of ``window_s``, waiting
  from ``start``? Exact, from :class:`satqnet_core.queries.QueryEngine`,
  which runs the core engine ahead of sim time (the controller's own
  forecaster, so each epoch is computed once for both);
- ``~/get_path`` (GetPath): a path between two cities' stations in G_k,
  "widest" (maximum bottleneck rate, ties by fewest hops; the default) or
  "hops" (fewest hops);
- ``~/await_connectivity`` (AwaitConnectivity action): feedback each epoch
  (the exact remaining wait), result once sim time reaches the first epoch
  at which the request is met (with the widest path of every pair), or the
  deadline / trace end (``met`` false); cancel and several goals at once.

Bad input (unknown city, a city twice, fewer than two cities, threshold
outside (0, 1], a window that is not a multiple of dt or beyond the horizon,
a start before t_start or after the horizon, an unknown path metric) gives
``ok = false`` and a one-line message naming the field (goals: rejected, the
line logged); nothing of the run changes: the engine only reads the
deterministic future, and the run's statistics come from the pipeline.

Time stamps: zero means now (the controller's current epoch, t_start before
the first); otherwise the epoch in effect at that sim time,
floor((t - t_start) / dt).
"""

import math

from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from satqnet_interfaces.action import AwaitConnectivity
from satqnet_interfaces.msg import Cities, PairPath
from satqnet_interfaces.srv import GetPath, QueryWait

from satqnet_core.errors import SatqnetError
from satqnet_core.queries import QueryEngine, QueryError

from . import common
from .typed_messages import cities_msg

__all__ = ["QOS_SERVICE", "QOS_FEEDBACK", "EXACT_PATH_CITIES", "SchedulerApi", "attach"]

EXACT_PATH_CITIES = 12  # goals over more cities get their paths from one spanning forest (pair_paths)

# Requests are kept 100 deep (rclpy's default is 10): a scheduler may have many in flight.
QOS_SERVICE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE)
# ~/await_connectivity feedback: one message per goal per epoch, and in lockstep the epochs come as fast as the
# pipeline; a client that wants every one subscribes with this profile too (rclpy's default keeps 10).
QOS_FEEDBACK = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def attach(node):
    """Give a :class:`~satqnet_ros.controller_node.ControllerNode` the scheduler interfaces."""
    return SchedulerApi(node)


class SchedulerApi:
    """Services, action and city table of one controller (see the module docstring).

    Parameters
    ----------
    node : ControllerNode
        Provides ``scenario``, ``sim`` (SimTime), ``forecaster`` (or None),
        ``current_k`` and ``epoch_hooks`` (called with k at each new epoch).
    """

    def __init__(self, node):
        self.node = node
        lookahead_n = int(node.get_parameter("lookahead_s").value / node.scenario.step_s)
        # paths at the current epoch from the cache: the forecaster runs lookahead_n epochs ahead
        self.engine = QueryEngine(node.scenario, node.forecaster,
                                  keep_edges_epochs=min(node.scenario.n_epochs, lookahead_n + 64))
        self.n_epochs = self.engine.n_epochs
        self.step_s = self.engine.step_s
        self.rejected = 0
        self.answered = 0
        self._goals = set()
        self._last_k = -1
        self._cities_pub = node.create_publisher(Cities, "cities", common.QOS_LATCHED)
        self._cities_pub.publish(cities_msg(node.scenario, node.sim.stamp(0)))
        node.create_service(QueryWait, "~/query_wait", self._on_query_wait, qos_profile=QOS_SERVICE)
        node.create_service(GetPath, "~/get_path", self._on_get_path, qos_profile=QOS_SERVICE)
        self._action = ActionServer(node, AwaitConnectivity, "~/await_connectivity",
                                    execute_callback=self._execute, goal_callback=self._on_goal,
                                    cancel_callback=self._on_cancel, feedback_pub_qos_profile=QOS_FEEDBACK)
        node.epoch_hooks.append(self._on_epoch)

    # ---------------------------------------------------------------- time

    @property
    def now_epoch(self):
        return max(int(self.node.current_k), 0)

    def _epoch_of(self, stamp, key):
        """Epoch of a request stamp (zero: now); QueryError before t_start or after the horizon."""
        ns = int(stamp.sec) * 10**9 + int(stamp.nanosec)
        if ns == 0:
            return self.now_epoch
        sim = self.node.sim
        rel = ns - sim.t0_ns
        last = self.n_epochs - 1
        allowed = f"zero (now) or a sim time from t_start to the horizon (epochs 0..{last} of {self.step_s:g} s)"
        if rel < 0 or rel // sim.step_ns > last:
            raise QueryError(key, f"{stamp.sec}.{stamp.nanosec:09d}", allowed)
        return int(rel // sim.step_ns)

    def _on_epoch(self, k):
        reset = k < self._last_k  # a reset: the goals' start epochs are gone
        self._last_k = k
        for goal in list(self._goals):
            if reset:
                goal.finish("reset", k)
            else:
                goal.step(k)

    def _on_cancel(self, handle):
        for goal in list(self._goals):
            if goal.handle is handle or goal.handle.goal_id == handle.goal_id:
                goal.finish("cancel", self.now_epoch)
        return CancelResponse.ACCEPT

    # ------------------------------------------------------------ services

    def _parse_wait(self, cities, threshold, window_s):
        e = self.engine
        return e.city_set(list(cities)), e.check_threshold(threshold), e.window_epochs(window_s)

    def _refuse(self, response, exc):
        self.rejected += 1
        response.ok = False
        response.message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return response

    def _on_query_wait(self, request, response):
        try:
            ids, theta, n = self._parse_wait(request.cities, request.threshold, request.window_s)
            k = self._epoch_of(request.start, "start")
            ans = self.engine.wait(ids, theta, n, k)
        except (SatqnetError, ValueError, OverflowError) as exc:
            return self._refuse(response, exc)
        self.answered += 1
        response.ok = True
        response.censored = ans.censored
        response.wait_s = ans.wait_s
        response.epoch = 0 if ans.censored else int(ans.epoch)
        response.message = (f"not met before the trace end (from epoch {k})" if ans.censored else
                            f"met at epoch {ans.epoch}: {ans.need_pairs} of {ans.total_pairs} pairs")
        return response

    def _on_get_path(self, request, response):
        try:
            a = self.engine.city_index(request.city_a, "city_a")
            b = self.engine.city_index(request.city_b, "city_b")
            if a == b:
                raise QueryError("city_b", request.city_b, "a city other than city_a")
            k = self._epoch_of(request.stamp, "stamp")
            path = self.engine.path(a, b, k, request.metric or "widest")
        except (SatqnetError, ValueError, OverflowError) as exc:
            return self._refuse(response, exc)
        self.answered += 1
        response.epoch = k
        if not path.connected:
            response.ok = False
            response.message = f"no path between {request.city_a!r} and {request.city_b!r} in G_{k}"
            return response
        response.ok = True
        response.stations = path.stations
        response.satellites = path.satellites
        response.rates_hz = path.rates_hz
        response.bottleneck_hz = path.bottleneck_hz
        response.message = f"{len(path.satellites)} hops, bottleneck {path.bottleneck_hz:.6g} ebit/s"
        return response

    # -------------------------------------------------------------- action

    def _parse_goal(self, goal):
        ids, theta, n = self._parse_wait(goal.cities, goal.threshold, goal.window_s)
        d = float(goal.deadline_s)
        if not (math.isfinite(d) and d >= 0):
            raise QueryError("deadline_s", goal.deadline_s, ">= 0 s of sim time (0: until the trace end)")
        return ids, theta, n, d

    def _on_goal(self, goal):
        try:
            self._parse_goal(goal)
        except (SatqnetError, ValueError, OverflowError) as exc:
            self.rejected += 1
            self.node.get_logger().warn(f"await_connectivity goal rejected: {exc}", throttle_duration_sec=1.0)
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def pair_paths(self, ids, k):
        """The widest path of every pair among ``ids`` in G_k (PairPath messages).

        Up to :data:`EXACT_PATH_CITIES` cities each pair gets :meth:`QueryEngine.path`
        (widest, then fewest hops, as ``~/get_path``); above, all pairs come from one
        maximum spanning forest (widest, hops not minimised), so a goal over all
        cities costs one forest and a search per city, not one search per pair.
        """
        out = []
        names = self.engine.city_names
        ids = [int(x) for x in ids]
        forest = self.engine.forest_paths(ids, k) if len(ids) > EXACT_PATH_CITIES else None
        for i, a in enumerate(ids):
            for b in ids[i + 1:]:
                p = forest[(a, b)] if forest is not None else self.engine.path(a, b, k)
                out.append(PairPath(city_a=names[a], city_b=names[b], connected=p.connected, stations=p.stations,
                                    satellites=p.satellites, rates_hz=p.rates_hz, bottleneck_hz=p.bottleneck_hz))
        return out

    async def _execute(self, handle):
        ids, theta, n, deadline_s = self._parse_goal(handle.request)
        goal = _Goal(self, handle, ids, theta, n, deadline_s)
        self._goals.add(goal)
        try:
            goal.step(self.now_epoch)
            outcome = await goal.done
        finally:
            self._goals.discard(goal)
        if outcome == "cancel":
            handle.canceled()
        elif outcome == "reset":
            handle.abort()
        else:
            handle.succeed()
        return goal.result


class _Goal:
    """One accepted AwaitConnectivity goal, stepped by the controller's epochs.

    Feedback and the decision are made in the epoch hook itself, so no epoch
    is missed whatever order the executor runs the goal's coroutine in; the
    coroutine only waits for ``done`` and sets the final status.
    """

    def __init__(self, api, handle, ids, theta, n, deadline_s):
        self.api, self.handle = api, handle
        self.ids, self.theta, self.n = ids, theta, n
        self.k0 = api.now_epoch
        self.last = api.n_epochs - 1
        if deadline_s > 0:
            self.last = min(self.last, self.k0 + int(math.floor(deadline_s / api.step_s + 1e-9)))
        self.found = None  # first epoch >= the epoch searched from at which the goal is met (None: never)
        self.searched = False
        self.last_feedback = -1
        self.result = AwaitConnectivity.Result()
        self.done = Future()

    def finish(self, outcome, k=None):
        if self.done.done():
            return
        if k is not None:
            self.result.epoch, self.result.wait_s = int(k), (k - self.k0) * self.api.step_s
        self.done.set_result(outcome)

    def step(self, k):
        """Sim time is at epoch k: finish when met or past the deadline, else publish feedback."""
        if self.done.done():
            return
        dt = self.api.step_s
        if not self.searched or (self.found is not None and k > self.found):
            # from k the answer changes only once epoch `found` has passed (no up epoch before it)
            self.found = self.api.engine.wait(self.ids, self.theta, self.n, k).epoch
            self.searched = True
        if self.found is not None and self.found <= k:
            self.result.met = True
            self.result.paths = self.api.pair_paths(self.ids, int(self.found))
            self.finish("met", self.found)
        elif k >= self.last:
            self.finish("deadline", k)
        elif k != self.last_feedback:
            fb = AwaitConnectivity.Feedback()
            fb.epoch = int(k)
            fb.predicted_wait_s = math.inf if self.found is None else (self.found - k) * dt
            self.handle.publish_feedback(fb)
            self.last_feedback = k
