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
from rclpy.task import Future
from satqnet_interfaces.action import AwaitConnectivity
from satqnet_interfaces.msg import Cities, PairPath
from satqnet_interfaces.srv import GetPath, QueryWait

from satqnet_core.errors import SatqnetError
from satqnet_core.queries import QueryEngine, QueryError

from . import common
from .typed_messages import cities_msg

__all__ = ["SchedulerApi", "attach"]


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
        self.engine = QueryEngine(node.scenario, node.forecaster)
        self.n_epochs = self.engine.n_epochs
        self.step_s = self.engine.step_s
        self.rejected = 0
        self.answered = 0
        self._goals = set()
        self._epoch_future = Future()
        self._last_k = -1
        self._cities_pub = node.create_publisher(Cities, "cities", common.QOS_LATCHED)
        self._cities_pub.publish(cities_msg(node.scenario, node.sim.stamp(0)))
        node.create_service(QueryWait, "~/query_wait", self._on_query_wait)
        node.create_service(GetPath, "~/get_path", self._on_get_path)
        self._action = ActionServer(node, AwaitConnectivity, "~/await_connectivity",
                                    execute_callback=self._execute, goal_callback=self._on_goal,
                                    cancel_callback=self._on_cancel)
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

    def _wake(self):
        future, self._epoch_future = self._epoch_future, Future()
        future.set_result(self._last_k)

    def _on_epoch(self, k):
        if k < self._last_k:  # a reset: the goals' start epochs are gone
            self._goals.clear()
        self._last_k = k
        self._wake()

    def _on_cancel(self, _handle):
        self._wake()  # a waiting goal sees the request now, not at the next epoch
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
        """The widest path of every pair among ``ids`` in G_k (PairPath messages)."""
        out = []
        names = self.engine.city_names
        for i, a in enumerate(ids):
            for b in ids[i + 1:]:
                p = self.engine.path(int(a), int(b), k)
                out.append(PairPath(city_a=names[a], city_b=names[b], connected=p.connected, stations=p.stations,
                                    satellites=p.satellites, rates_hz=p.rates_hz, bottleneck_hz=p.bottleneck_hz))
        return out

    async def _execute(self, handle):
        ids, theta, n, deadline_s = self._parse_goal(handle.request)
        k0 = self.now_epoch
        last = self.n_epochs - 1
        if deadline_s > 0:
            last = min(last, k0 + int(math.floor(deadline_s / self.step_s + 1e-9)))
        self._goals.add(handle)
        found = None  # first epoch >= k at which the goal is met (None: never before the trace end)
        searched_from = None
        result = AwaitConnectivity.Result()
        try:
            while True:
                k = self.now_epoch
                if handle not in self._goals:  # the run was reset
                    handle.abort()
                    result.epoch, result.wait_s = k, math.nan
                    return result
                if searched_from is None or (found is not None and k > found):
                    ans = self.engine.wait(ids, theta, n, k)
                    found, searched_from = ans.epoch, k
                if found is not None and found <= k:
                    result.met, result.epoch = True, int(found)
                    result.wait_s = (found - k0) * self.step_s
                    result.paths = self.pair_paths(ids, int(found))
                    handle.succeed()
                    return result
                if handle.is_cancel_requested:
                    handle.canceled()
                    result.epoch, result.wait_s = k, (k - k0) * self.step_s
                    return result
                if k >= last:
                    handle.succeed()
                    result.epoch, result.wait_s = k, (k - k0) * self.step_s
                    return result
                fb = AwaitConnectivity.Feedback()
                fb.epoch = k
                fb.predicted_wait_s = math.inf if found is None else (found - k) * self.step_s
                handle.publish_feedback(fb)
                await self._epoch_future
        finally:
            self._goals.discard(handle)
