"""The typed interfaces of satqnet_interfaces (msg, srv, action).

After ``source install/setup.bash``: every interface of src/satqnet_interfaces
imports, has the field names of the contract (issue 11, README "Interfaces"),
survives a CDR round trip through ``rclpy.serialization``, and a service and an
action carry requests, feedback, results and a cancel between two nodes.
Outside the install space these tests skip, except under ``make test``
(SATQNET_REQUIRE_INSTALL), where a missing package is a failure.
"""

import importlib
import itertools
import math
import os
import pathlib
import threading

import pytest

from rosutil import spin_until

pytest.importorskip("rclpy")

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = "satqnet_interfaces"
SOURCE = REPO_ROOT / "src" / PACKAGE
KINDS = ("msg", "srv", "action")

try:
    importlib.import_module(f"{PACKAGE}.msg")
except ImportError as error:  # no install space in this environment
    _reason = f"{PACKAGE} is not importable ({error}); build it and source install/setup.bash"
    if os.environ.get("SATQNET_REQUIRE_INSTALL"):
        raise RuntimeError(_reason) from error
    pytest.skip(_reason, allow_module_level=True)

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from rosidl_parser import definition  # noqa: E402


def _source_interfaces():
    """(kind, name) of every interface file in the package source."""
    return sorted((kind, path.stem) for kind in KINDS for path in (SOURCE / kind).glob(f"*.{kind}"))


def _load(kind, name):
    return getattr(importlib.import_module(f"{PACKAGE}.{kind}"), name)


def _message_types():
    """Every message class, including the parts of services and actions."""
    out = {}
    for kind, name in _source_interfaces():
        cls = _load(kind, name)
        if kind == "msg":
            out[name] = cls
        elif kind == "srv":
            out[f"{name}.Request"], out[f"{name}.Response"] = cls.Request, cls.Response
        else:
            for part in ("Goal", "Result", "Feedback"):
                out[f"{name}.{part}"] = getattr(cls, part)
    return out


# ---------------------------------------------------------------- contract

def test_source_holds_the_contracted_interfaces():
    expected = {
        ("msg", n) for n in ("Metrics", "WaitStatus", "Waits", "Forecast", "Cities", "City",
                             "CityComponents", "PairPath")
    } | {("srv", "QueryWait"), ("srv", "GetPath"), ("action", "AwaitConnectivity")}
    assert set(_source_interfaces()) == expected


def test_every_interface_imports_and_is_indexed():
    from ament_index_python.packages import get_resource

    content, _ = get_resource("rosidl_interfaces", PACKAGE)
    indexed = {line.strip() for line in content.splitlines() if line.strip()}
    # the index lists the interface files and the .idl files rosidl generated
    assert {f"{kind}/{name}.{kind}" for kind, name in _source_interfaces()} <= indexed
    for kind, name in _source_interfaces():
        cls = _load(kind, name)
        assert cls.__module__.startswith(f"{PACKAGE}.{kind}")


def _fields(cls):
    return cls.get_fields_and_field_types()


# The fields named in the contract, with their IDL types (further fields are allowed).
CONTRACT = {
    "Metrics": {"header": "std_msgs/Header", "k": "uint32", "lcc_frac": "double",
                "city_frac": "double", "mean_rate_hz": "double", "total_rate_hz": "double",
                "n_edges": "uint32", "city_pairs": "uint32", "lcc_size": "uint32",
                "held": "boolean", "up_criterion": "sequence<uint8>",
                "up_threshold": "sequence<double>", "up": "sequence<boolean>"},
    "WaitStatus": {"criterion": "uint8", "threshold": "double", "window_s": "double", "k": "uint32",
                   "up": "boolean", "open_down_s": "double", "last_down_s": "double",
                   "mean_wait_s": "double", "n_down_runs": "uint32", "up_fraction": "double"},
    "Waits": {"header": "std_msgs/Header", "entries": "sequence<satqnet_interfaces/WaitStatus>"},
    "Forecast": {"header": "std_msgs/Header", "k": "uint32", "criterion": "sequence<uint8>",
                 "threshold": "sequence<double>", "wait_s": "sequence<double>",
                 "lookahead_s": "double"},
    "City": {"id": "uint32", "name": "string", "country": "string", "lat_deg": "double",
             "lon_deg": "double", "station": "uint32"},
    "Cities": {"header": "std_msgs/Header", "cities": "sequence<satqnet_interfaces/City>"},
    "CityComponents": {"header": "std_msgs/Header", "k": "uint32", "labels": "sequence<uint32>",
                       "window_s": "sequence<double>", "window_labels": "sequence<uint32>"},
    "QueryWait.Request": {"cities": "sequence<string>", "threshold": "double", "window_s": "double",
                          "start": "builtin_interfaces/Time"},
    "QueryWait.Response": {"ok": "boolean", "message": "string", "wait_s": "double",
                           "epoch": "uint32", "censored": "boolean"},
    "GetPath.Request": {"city_a": "string", "city_b": "string", "stamp": "builtin_interfaces/Time",
                        "metric": "string"},
    "GetPath.Response": {"ok": "boolean", "message": "string", "stations": "sequence<uint32>",
                         "satellites": "sequence<uint32>", "rates_hz": "sequence<double>",
                         "bottleneck_hz": "double"},
    "AwaitConnectivity.Goal": {"cities": "sequence<string>", "threshold": "double",
                               "window_s": "double", "deadline_s": "double"},
    "AwaitConnectivity.Feedback": {"predicted_wait_s": "double", "epoch": "uint32"},
    "AwaitConnectivity.Result": {"met": "boolean", "epoch": "uint32", "wait_s": "double",
                                 "paths": "sequence<satqnet_interfaces/PairPath>"},
    "PairPath": {"city_a": "string", "city_b": "string", "stations": "sequence<uint32>",
                 "satellites": "sequence<uint32>", "rates_hz": "sequence<double>",
                 "bottleneck_hz": "double"},
}


@pytest.mark.parametrize("type_name", sorted(CONTRACT))
def test_contract_fields_and_types(type_name):
    fields = _fields(_message_types()[type_name])
    missing = {n: t for n, t in CONTRACT[type_name].items() if fields.get(n) != t}
    assert missing == {}, f"{type_name}: expected {missing}, found {fields}"


def test_criterion_codes_agree_with_the_point_cloud_tables():
    from satqnet_interfaces.msg import Forecast, Metrics, WaitStatus

    try:
        from satqnet_ros.messages import CRITERION_CODE
    except ImportError:
        pytest.skip("satqnet_ros is not importable")
    for cls in (Metrics, WaitStatus, Forecast):
        assert cls.CRITERION_CITY == CRITERION_CODE["city"]
        assert cls.CRITERION_LCC == CRITERION_CODE["lcc"]


# --------------------------------------------------------------- round trip

def _value(slot_type, counter):
    """A non-default value of an IDL type; ``counter`` makes every field differ."""
    n = next(counter)
    if isinstance(slot_type, definition.BasicType):
        t = slot_type.typename
        if t == "boolean":
            return n % 2 == 0
        if t in ("float", "double"):
            return (n + 0.5) * (1e6 if t == "double" else 1.0) + (1e-9 if t == "double" else 0.0)
        if t.startswith(("int", "uint")) or t in ("octet", "char"):
            return n % 120 + 1
        raise AssertionError(f"unhandled basic type {t}")
    if isinstance(slot_type, definition.AbstractString):
        return f"field {n}: Zürich"  # non-ASCII in a UTF-8 string survives
    if isinstance(slot_type, definition.AbstractSequence):
        return [_value(slot_type.value_type, counter) for _ in range(3)]
    if isinstance(slot_type, definition.NamespacedType):
        cls = getattr(importlib.import_module(".".join(slot_type.namespaces)), slot_type.name)
        return _filled(cls, counter)
    raise AssertionError(f"unhandled type {slot_type!r}")


def _filled(cls, counter):
    msg = cls()
    for name, slot_type in zip(msg.__slots__, cls.SLOT_TYPES):
        setattr(msg, name.lstrip("_"), _value(slot_type, counter))
    return msg


@pytest.mark.parametrize("type_name", sorted(_message_types()))
def test_serialization_round_trip(type_name):
    cls = _message_types()[type_name]
    msg = _filled(cls, itertools.count(1))
    assert msg != cls(), "filled message equals the default: the filler set nothing"
    data = serialize_message(msg)
    assert isinstance(data, bytes) and len(data) > 0
    back = deserialize_message(data, cls)
    assert back == msg


def test_round_trip_keeps_inf_and_nan():
    from satqnet_interfaces.msg import WaitStatus
    from satqnet_interfaces.srv import QueryWait

    response = QueryWait.Response(ok=True, message="", wait_s=math.inf, epoch=0, censored=True)
    assert deserialize_message(serialize_message(response), QueryWait.Response) == response
    status = WaitStatus(last_down_s=math.nan, mean_wait_s=math.nan, threshold=0.5)
    back = deserialize_message(serialize_message(status), WaitStatus)
    assert math.isnan(back.last_down_s) and math.isnan(back.mean_wait_s)
    assert back.threshold == 0.5


# ---------------------------------------------------------- service, action

def _nodes(ctx, *names):
    import rclpy

    return [rclpy.create_node(name, context=ctx) for name in names]


def test_query_wait_service_between_two_nodes(rclpy_context):
    from rclpy.executors import SingleThreadedExecutor
    from satqnet_interfaces.srv import QueryWait

    dt_s = 1.0

    def serve(request, response):
        # trivial server: met after (number of cities) epochs; bad threshold refused
        if not 0.0 < request.threshold <= 1.0:
            response.ok = False
            response.message = f"threshold: {request.threshold} is outside (0, 1]"
            return response
        response.ok = True
        response.epoch = request.start.sec + len(request.cities)
        response.wait_s = len(request.cities) * dt_s
        return response

    server, client_node = _nodes(rclpy_context, "query_wait_server", "query_wait_client")
    executor = SingleThreadedExecutor(context=rclpy_context)
    try:
        server.create_service(QueryWait, "~/query_wait", serve)
        client = client_node.create_client(QueryWait, "/query_wait_server/query_wait")
        for node in (server, client_node):
            executor.add_node(node)
        assert spin_until(executor, client.service_is_ready, timeout_s=30.0)

        request = QueryWait.Request(cities=["London", "Tokyo", "7"], threshold=1.0, window_s=0.0)
        request.start.sec = 100
        future = client.call_async(request)
        assert spin_until(executor, future.done, timeout_s=30.0)
        answer = future.result()
        assert (answer.ok, answer.epoch, answer.wait_s) == (True, 103, 3.0)

        future = client.call_async(QueryWait.Request(cities=["London", "Tokyo"], threshold=1.5))
        assert spin_until(executor, future.done, timeout_s=30.0)
        assert not future.result().ok
        assert future.result().message.startswith("threshold:")
    finally:
        executor.shutdown()
        for node in (server, client_node):
            node.destroy_node()


class _AwaitServer:
    """A trivial AwaitConnectivity server: epochs tick every ``tick_s`` of wall time.

    A goal with threshold t is met after round(10 * t) epochs; threshold 1.0 is
    "never" (runs until cancelled). Out-of-range thresholds are rejected.
    """

    def __init__(self, node, tick_s=0.02):
        from rclpy.action import ActionServer, CancelResponse, GoalResponse
        from rclpy.callback_groups import ReentrantCallbackGroup
        from satqnet_interfaces.action import AwaitConnectivity

        self.tick_s = tick_s
        self._stop = threading.Event()
        self.server = ActionServer(
            node, AwaitConnectivity, "~/await_connectivity", self._execute,
            goal_callback=lambda goal: (GoalResponse.ACCEPT if 0.0 < goal.threshold <= 1.0
                                        else GoalResponse.REJECT),
            cancel_callback=lambda handle: CancelResponse.ACCEPT,
            callback_group=ReentrantCallbackGroup())

    def stop(self):
        self._stop.set()

    def _execute(self, handle):
        from satqnet_interfaces.action import AwaitConnectivity
        from satqnet_interfaces.msg import PairPath

        goal = handle.request
        met_epoch = None if goal.threshold >= 1.0 else round(10 * goal.threshold)
        epoch = 0
        while not self._stop.is_set():
            if handle.is_cancel_requested:
                handle.canceled()
                return AwaitConnectivity.Result(met=False, epoch=epoch, wait_s=float(epoch))
            if met_epoch is not None and epoch >= met_epoch:
                break
            remaining = math.inf if met_epoch is None else float(met_epoch - epoch)
            handle.publish_feedback(AwaitConnectivity.Feedback(epoch=epoch, predicted_wait_s=remaining))
            epoch += 1
            self._stop.wait(self.tick_s)
        if met_epoch is None:  # stopped by the test's teardown
            handle.abort()
            return AwaitConnectivity.Result(met=False, epoch=epoch)
        paths = [PairPath(city_a=a, city_b=b, connected=True, stations=[0, 1], satellites=[5],
                          rates_hz=[2.5e3], bottleneck_hz=2.5e3)
                 for a, b in itertools.combinations(goal.cities, 2)]
        handle.succeed()
        return AwaitConnectivity.Result(met=True, epoch=epoch, wait_s=float(epoch), paths=paths)


def test_await_connectivity_action_goal_feedback_result_cancel(rclpy_context):
    from action_msgs.msg import GoalStatus
    from rclpy.action import ActionClient
    from rclpy.executors import MultiThreadedExecutor
    from satqnet_interfaces.action import AwaitConnectivity

    server_node, client_node = _nodes(rclpy_context, "await_server", "await_client")
    executor = MultiThreadedExecutor(num_threads=4, context=rclpy_context)
    await_server = _AwaitServer(server_node)
    client = ActionClient(client_node, AwaitConnectivity, "/await_server/await_connectivity")
    feedback = {"met": [], "never": []}
    try:
        for node in (server_node, client_node):
            executor.add_node(node)
        assert spin_until(executor, client.server_is_ready, timeout_s=30.0)
        # feedback is a volatile topic: sent before the client's subscription
        # is matched, it is lost; wait until both ends see each other
        topic = "/await_server/await_connectivity/_action/feedback"
        assert spin_until(executor, lambda: server_node.count_subscribers(topic) >= 1
                          and client_node.count_publishers(topic) >= 1, timeout_s=30.0)

        def send(goal, key=None):
            callback = None if key is None else (lambda msg: feedback[key].append(msg.feedback))
            future = client.send_goal_async(goal, feedback_callback=callback)
            assert spin_until(executor, future.done, timeout_s=30.0)
            return future.result()

        cities = ["London", "Tokyo", "New York"]
        # two goals at once: one that is met after 5 epochs, one that never is
        met = send(AwaitConnectivity.Goal(cities=cities, threshold=0.5, window_s=0.0, deadline_s=60.0),
                   "met")
        never = send(AwaitConnectivity.Goal(cities=cities[:2], threshold=1.0), "never")
        assert met.accepted and never.accepted
        rejected = send(AwaitConnectivity.Goal(cities=cities, threshold=0.0))
        assert not rejected.accepted

        met_result = met.get_result_async()
        assert spin_until(executor, met_result.done, timeout_s=60.0)
        assert met_result.result().status == GoalStatus.STATUS_SUCCEEDED
        result = met_result.result().result
        assert (result.met, result.epoch, result.wait_s) == (True, 5, 5.0)
        assert {(p.city_a, p.city_b) for p in result.paths} == {
            ("London", "Tokyo"), ("London", "New York"), ("Tokyo", "New York")}
        assert all(p.bottleneck_hz == min(p.rates_hz) for p in result.paths)
        # feedback arrives in order; a few early messages may be lost to discovery
        assert spin_until(executor, lambda: len(feedback["met"]) >= 1, timeout_s=30.0)
        epochs = [f.epoch for f in feedback["met"]]
        assert epochs == sorted(epochs) and set(epochs) <= set(range(5))
        assert all(f.predicted_wait_s == 5.0 - f.epoch for f in feedback["met"])

        # the other goal is still running: it gives feedback until cancelled
        assert spin_until(executor, lambda: len(feedback["never"]) >= 1, timeout_s=30.0)
        assert all(math.isinf(f.predicted_wait_s) for f in feedback["never"])
        cancel = never.cancel_goal_async()
        assert spin_until(executor, cancel.done, timeout_s=30.0)
        assert len(cancel.result().goals_canceling) == 1
        never_result = never.get_result_async()
        assert spin_until(executor, never_result.done, timeout_s=30.0)
        assert never_result.result().status == GoalStatus.STATUS_CANCELED
        assert never_result.result().result.met is False
    finally:
        await_server.stop()
        client.destroy()
        await_server.server.destroy()
        executor.shutdown()
        for node in (server_node, client_node):
            node.destroy_node()
