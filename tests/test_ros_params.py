"""Node parameters behave as ROS users expect: -p composes with a params file, errors are one line.

Defaults live in the declarations and config/twin.yaml holds only the
shared simulation config, so ``-p`` after ``--params-file`` sets a
node-specific parameter. A wrong ROS type, a value outside its range, an
unknown parameter and a missing params file each give one error line and
exit status 2, no traceback.
"""

import pathlib
import subprocess
import sys

import pytest
import yaml

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
pytest.importorskip("rclpy")
try:
    import satqnet_ros  # noqa: F401
except ImportError:  # source checkout without the colcon install space
    sys.path.insert(0, str(REPO_ROOT / "src" / "satqnet_ros"))

from satqnet_ros.twin import child_env  # noqa: E402

SMALL = ["time.horizon_s=60", "constellation.planes=12", "constellation.sats_per_plane=10",
         "analysis.windows_s=[1, 10, 60]"]


@pytest.fixture
def params_file(tmp_path):
    doc = yaml.safe_load((REPO_ROOT / "config" / "twin.yaml").read_text())
    doc["/**"]["ros__parameters"]["overrides"] = SMALL
    path = tmp_path / "twin.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_p_after_the_params_file_wins(rclpy_context, params_file):
    from satqnet_ros.controller_node import ControllerNode
    from satqnet_ros.orbit_node import OrbitNode

    args = ["--ros-args", "--params-file", str(params_file), "-p", "start_paused:=true",
            "-p", "lookahead_s:=30.0", "-p", "write_run_dir:=false", "-p", "block_epochs:=7"]
    ctl = ControllerNode(context=rclpy_context, cli_args=args)
    orbit = OrbitNode(context=rclpy_context, cli_args=args)
    try:
        from satqnet_ros.common import CONFIG_PARAMETERS
        from satqnet_ros.params import TWIN_NODE_PARAMETERS

        declared = {n for node in (ctl, orbit) for n in node._parameters} - set(CONFIG_PARAMETERS)
        assert declared - {"use_sim_time", "start_type_description_service", "executor", "config_file",
                           "overrides"} <= TWIN_NODE_PARAMETERS
        assert ctl.paused and ctl.get_parameter("lookahead_s").value == 30.0
        assert ctl.n_epochs == 60  # the params file's simulation config still applies
        assert orbit.get_parameter("block_epochs").value == 7
        assert orbit.get_parameter("use_sim_time").value is True  # the stages' default, not the file's
        assert ctl.get_parameter("use_sim_time").value is False
    finally:
        ctl.destroy_node()
        orbit.destroy_node()


@pytest.mark.parametrize("module, args, words", [
    ("orbit_node", ["-p", "block_epochs:=abc"], "block_epochs = 'abc' (STRING) is invalid: allowed an integer"),
    ("controller_node", ["-p", "resend_timeout_s:=fast"], "resend_timeout_s = 'fast'"),
    ("orbit_node", ["-p", "block_epochs:=100000"], "block_epochs = 100000 is invalid: allowed 1 .. 4096"),
    ("link_service_node", ["-p", "bogus:=1"], "bogus = 1 is invalid: allowed a parameter link_service_node declares"),
    ("connectivity_node", ["--params-file", "/nonexistent/twin.yaml"], "--params-file"),
])
def test_a_bad_parameter_is_one_line_and_exit_2(ros_domain_id, params_file, module, args, words):
    done = subprocess.run([sys.executable, "-m", f"satqnet_ros.{module}", "--ros-args",
                           "--params-file", str(params_file), *args],
                          capture_output=True, text=True, timeout=120, env=child_env())
    assert done.returncode == 2, done.stderr
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, done.stderr
    assert words in lines[0] and "invalid parameters" in lines[0]
    assert f"[satqnet.{module}]" in lines[0]  # the logger name of the node's normal output
