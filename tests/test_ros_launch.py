"""launch/twin.launch.py and config/twin.yaml name only things that exist.

``launch``/``launch_ros`` are not installable here, so the launch file is read
as Python source (AST), never imported.
"""

import ast
import pathlib
import sys

import pytest
import yaml

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
ROS_PKG = REPO_ROOT / "src" / "satqnet_ros"
LAUNCH = ROS_PKG / "launch" / "twin.launch.py"
PARAMS = REPO_ROOT / "config" / "twin.yaml"


def _constant(tree, name):
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == name for t in node.targets):
            return node.value
    raise AssertionError(f"{name} not assigned")


def _setup_nodes():
    return ast.literal_eval(_constant(ast.parse((ROS_PKG / "setup.py").read_text()), "NODES"))


def test_launch_file_parses_and_names_packaged_executables():
    tree = ast.parse(LAUNCH.read_text(), filename=str(LAUNCH))
    executables = ast.literal_eval(_constant(tree, "NODE_EXECUTABLES"))
    assert ast.literal_eval(_constant(tree, "PACKAGE")) == "satqnet_ros"
    assert set(executables) == {"orbit_node", "link_service_node", "connectivity_node", "controller_node"}
    assert set(executables) <= set(_setup_nodes())  # console_scripts of setup.py
    for name in executables:
        module = ast.parse((ROS_PKG / "satqnet_ros" / f"{name}.py").read_text())
        assert any(isinstance(n, ast.FunctionDef) and n.name == "main" for n in module.body), name
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in tree.body)


def test_launch_params_file_is_the_shipped_twin_yaml():
    tree = ast.parse(LAUNCH.read_text())
    call = _constant(tree, "PARAMS_FILE")
    parts = [a.value for a in call.args if isinstance(a, ast.Constant)]
    share_pkg = [a.args[0].value for a in call.args if isinstance(a, ast.Call)]
    assert parts == ["config", "twin.yaml"] and share_pkg == ["satqnet_core"]
    assert PARAMS.is_file()  # satqnet_core installs config/*.yaml under share/satqnet_core/config


def test_twin_yaml_holds_only_the_shared_simulation_config():
    doc = yaml.safe_load(PARAMS.read_text())
    assert list(doc) == ["/**"]  # no node-specific section can win over -p
    assert set(doc["/**"]) == {"ros__parameters"}
    common = doc["/**"]["ros__parameters"]
    assert set(common) <= {"config_file", "overrides"}
    from satqnet_core.config import load_config

    cfg = load_config(None, common.get("overrides", []))  # the overrides are valid `--set` strings
    assert cfg["time"]["horizon_s"] > 0


def test_twin_yaml_parameters_are_declared_by_the_nodes():
    pytest.importorskip("rclpy")
    try:
        import satqnet_ros  # noqa: F401
    except ImportError:
        sys.path.insert(0, str(ROS_PKG))
    from satqnet_ros import common

    doc = yaml.safe_load(PARAMS.read_text())
    assert set(doc["/**"]["ros__parameters"]) <= {"config_file", "overrides", "executor", *common.CONFIG_PARAMETERS}


def test_launch_remaps_the_clock_of_a_namespaced_twin():
    src = LAUNCH.read_text()
    assert "OpaqueFunction" in src and 'remappings=remappings' in src and "clock_topic(namespace)" in src
