"""Session-wide test environment.

DDS traffic of every test stays on this machine, and each ROS test gets a
domain id of its own, so tests never hear each other or anything outside.
rclpy is imported only inside the fixtures: the satqnet_core tests run without
ROS installed.
"""

import itertools
import os
import pathlib

import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]

# Set at import time, before any test module or subprocess can start DDS:
# the shipped Fast DDS loopback profile (shared memory + UDP on 127.0.0.1
# only) with the discovery range SYSTEM_DEFAULT, as satqnet_ros.common
# .dds_environment sets them (LOCALHOST would make rmw_fastrtps add a UDP
# transport of its own that binds 0.0.0.0 and the eth0 address).
os.environ["SATQNET_DDS"] = "loopback"
os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(REPO_ROOT / "config" / "dds" / "fastdds_loopback.xml")
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"
os.environ.pop("ROS_LOCALHOST_ONLY", None)
os.environ.pop("ROS_STATIC_PEERS", None)
os.environ.setdefault("NUMBA_CACHE_DIR", str(REPO_ROOT / ".numba_cache"))
os.environ.setdefault("MPLBACKEND", "Agg")

# Fast DDS maps domain d to UDP ports 7400 + 250*d + ...; ids up to 101 stay
# below Linux's ephemeral port range. 0 is everyone's default: avoided.
_DOMAIN_ID_MIN = 1
_DOMAIN_ID_COUNT = 100
# Offset by the pid so two pytest processes on one machine seldom share ids.
_domain_id_offset = os.getpid() % _DOMAIN_ID_COUNT
_domain_id_counter = itertools.count()


def _hypothesis_profiles():
    # CI (CI=true, as .ci/run is started) draws the same examples every run, so a
    # submission's verdict never depends on the seed; elsewhere they are random,
    # so the fuzz suites keep exploring. HYPOTHESIS_PROFILE picks one explicitly.
    try:
        from hypothesis import settings
    except ImportError:
        return
    # no deadline: a per-example time limit is a timed assertion, and fails on a loaded machine
    settings.register_profile("ci", derandomize=True, print_blob=True, deadline=None)
    settings.register_profile("dev", print_blob=True, deadline=None)
    default = "ci" if os.environ.get("CI", "").lower() in ("1", "true", "yes") else "dev"
    settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", default))


_hypothesis_profiles()


def pytest_configure(config):
    # rosidl's parser imports lark, which imports the deprecated sre_* modules.
    config.addinivalue_line("filterwarnings", "ignore::DeprecationWarning:lark.utils")


def next_domain_id():
    """A ROS domain id in 1..100, different for each call within a session."""
    step = next(_domain_id_counter)
    return _DOMAIN_ID_MIN + (_domain_id_offset + step) % _DOMAIN_ID_COUNT


@pytest.fixture
def ros_domain_id(monkeypatch):
    """This test's ROS domain id, also exported as ROS_DOMAIN_ID for subprocesses."""
    domain_id = next_domain_id()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    return domain_id


@pytest.fixture
def rclpy_context(ros_domain_id):
    """An initialised ``rclpy.Context`` on this test's domain, shut down afterwards.

    Create nodes and executors with ``context=rclpy_context`` (STYLE.md 11).
    """
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)
