"""The colcon install space: ament index, install layout, commands, one DDS round trip.

These tests read the environment that ``source install/setup.bash`` makes.
Outside it (e.g. ``PYTHONPATH=src/satqnet_core pytest``) they skip, except
under ``make test``, which sets SATQNET_REQUIRE_INSTALL and turns a missing
install space into a failure.
"""

import ast
import importlib.metadata
import os
import pathlib
import shutil
import subprocess

import pytest

from rosutil import spin_until

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]

PACKAGES = ("satqnet_core", "satqnet_ros")  # ament_python
INTERFACE_PACKAGE = "satqnet_interfaces"  # ament_cmake + rosidl
INTERFACE_KINDS = ("msg", "srv", "action")
# The node executables of ARCHITECTURE.md "ROS package".
NODES = ("orbit_node", "link_service_node", "connectivity_node", "controller_node")
# satqnet_core must run without ROS (pip install -e src/satqnet_core): no
# rclpy, no generated interfaces. (A guarded ament_index_python lookup is fine.)
ROS_MODULE_ROOTS = {"rclpy", "rosidl_runtime_py", "rosidl_parser"}
ROS_MODULE_SUFFIXES = ("_msgs", "_srvs", "_interfaces")


def _missing_install(reason):
    if os.environ.get("SATQNET_REQUIRE_INSTALL"):
        pytest.fail(reason)
    pytest.skip(reason)


@pytest.fixture(scope="module")
def prefixes():
    """Install prefix of each package, as the ament index resolves it."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    except ImportError:
        _missing_install("ament_index_python is not importable")
    found = {}
    for package in PACKAGES + (INTERFACE_PACKAGE,):
        try:
            found[package] = pathlib.Path(get_package_prefix(package))
        except (PackageNotFoundError, OSError) as error:
            _missing_install(f"{package} not in the ament index ({error}); source install/setup.bash")
    return found


def _console_scripts(distribution):
    entry_points = importlib.metadata.distribution(distribution).entry_points
    return {ep.name: ep.value for ep in entry_points if ep.group == "console_scripts"}


def test_ament_index_resolves_the_python_packages(prefixes):
    from ament_index_python.packages import get_package_share_directory

    for package in PACKAGES:
        prefix = prefixes[package]
        share = pathlib.Path(get_package_share_directory(package))
        assert share == prefix / "share" / package
        assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / package).is_file()
        manifest = (share / "package.xml").read_text()
        assert f"<name>{package}</name>" in manifest
        assert "<build_type>ament_python</build_type>" in manifest


def test_interface_package_is_installed_and_indexed(prefixes):
    from ament_index_python.packages import get_package_share_directory, get_resource

    prefix = prefixes[INTERFACE_PACKAGE]
    share = pathlib.Path(get_package_share_directory(INTERFACE_PACKAGE))
    assert share == prefix / "share" / INTERFACE_PACKAGE
    index = prefix / "share" / "ament_index" / "resource_index"
    assert (index / "packages" / INTERFACE_PACKAGE).is_file()
    manifest = (share / "package.xml").read_text()
    assert f"<name>{INTERFACE_PACKAGE}</name>" in manifest
    assert "<build_type>ament_cmake</build_type>" in manifest
    assert "<member_of_group>rosidl_interface_packages</member_of_group>" in manifest
    source = REPO_ROOT / "src" / INTERFACE_PACKAGE
    expected = {f"{kind}/{p.name}" for kind in INTERFACE_KINDS for p in (source / kind).glob(f"*.{kind}")}
    assert expected, "no interface files in the source"
    content, _ = get_resource("rosidl_interfaces", INTERFACE_PACKAGE)
    indexed = {line.strip() for line in content.splitlines() if line.strip()}
    assert expected <= indexed
    for relative in expected:
        # installed next to the generated .idl, as ros2 interface show expects
        assert (share / relative).read_bytes() == (source / relative).read_bytes()
        assert (share / relative).with_suffix(".idl").is_file()
    # the Python bindings are importable from this install prefix
    spec = importlib.util.find_spec(f"{INTERFACE_PACKAGE}.msg")
    assert spec is not None and pathlib.Path(spec.origin).is_relative_to(prefix / "lib")


def test_core_share_carries_the_repository_config(prefixes):
    installed = prefixes["satqnet_core"] / "share" / "satqnet_core" / "config"
    repo = REPO_ROOT / "config"
    expected = {p.name for pattern in ("*.yaml", "*.csv") for p in repo.glob(pattern)}
    assert {p.name for p in installed.iterdir()} == expected
    for name in expected:
        assert (installed / name).read_bytes() == (repo / name).read_bytes()


def test_every_node_has_an_executable_in_lib(prefixes):
    scripts = _console_scripts("satqnet_ros")
    assert set(NODES) <= set(scripts)
    lib = prefixes["satqnet_ros"] / "lib" / "satqnet_ros"
    for name, target in scripts.items():
        assert target == f"satqnet_ros.{name}:main"
        executable = lib / name
        assert executable.is_file(), f"{executable} missing: rebuild with `make build`"
        assert os.access(executable, os.X_OK)


def test_satqnet_command_is_on_path(prefixes):
    assert _console_scripts("satqnet_core") == {"satqnet": "satqnet_core.cli:main"}
    found = shutil.which("satqnet")
    assert found is not None
    assert pathlib.Path(found) == prefixes["satqnet_core"] / "bin" / "satqnet"


# Every verb of the README's command table.
VERBS = ("grid", "run", "sweep", "report", "twin", "monitor", "bench")


def test_satqnet_help_lists_every_verb(prefixes):
    done = subprocess.run(["satqnet", "--help"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    listed = {line.split()[0] for line in done.stdout.splitlines() if line.startswith("    ") and line.split()}
    assert set(VERBS) <= listed
    assert "(needs satqnet_ros)" not in done.stdout  # the install provides the ROS verbs


def test_ros_verbs_are_entry_points_of_the_install(prefixes):
    """colcon's symlink install leaves an egg-info on the path that importlib.metadata reads."""
    entry_points = importlib.metadata.distribution("satqnet_ros").entry_points
    verbs = {ep.name: ep.value for ep in entry_points if ep.group == "satqnet.verbs"}
    assert verbs == {"twin": "satqnet_ros.verbs:register_twin", "monitor": "satqnet_ros.verbs:register_monitor",
                     "record": "satqnet_ros.cli_record:register", "replay": "satqnet_ros.cli_replay:register",
                     "view": "satqnet_ros.cli_view:register"}
    found = {ep.name: ep for ep in importlib.metadata.entry_points(group="satqnet.verbs")}
    assert set(found) == set(verbs)
    for ep in found.values():
        assert callable(ep.load())


def _imported_roots(path):
    roots = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


def test_core_imports_nothing_from_ros():
    sources = sorted((REPO_ROOT / "src" / "satqnet_core" / "satqnet_core").rglob("*.py"))
    assert sources
    offenders = {
        path.name: sorted(
            root for root in _imported_roots(path)
            if root in ROS_MODULE_ROOTS or root.endswith(ROS_MODULE_SUFFIXES)
        )
        for path in sources
    }
    assert {name: roots for name, roots in offenders.items() if roots} == {}


def test_string_round_trip_on_loopback(rclpy_context, ros_domain_id):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    # the shipped profile confines discovery and data to 127.0.0.1 (README "DDS: loopback by default")
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
    assert pathlib.Path(os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"]).name == "fastdds_loopback.xml"
    assert rclpy_context.get_domain_id() == ros_domain_id
    node = rclpy.create_node("packaging_smoke", context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    try:
        received = []
        node.create_subscription(String, "satqnet_smoke", lambda msg: received.append(msg.data), 10)
        publisher = node.create_publisher(String, "satqnet_smoke", 10)
        # Volatile QoS drops what is sent before discovery: keep sending until heard.
        node.create_timer(0.05, lambda: publisher.publish(String(data="satqnet")))
        executor.add_node(node)
        assert spin_until(executor, lambda: bool(received), timeout_s=30.0)
        assert received[0] == "satqnet"
    finally:
        executor.shutdown()
        node.destroy_node()
