"""Build script of satqnet_ros, the ROS 2 nodes over satqnet_core.

Built with ``colcon build`` (ament_python). Each name in ``NODES`` is a module
``satqnet_ros/<name>.py`` with a ``main()`` and becomes the executable
``lib/satqnet_ros/<name>``; adding a node is one entry here. ``VERBS`` are the
``satqnet`` verbs of ``satqnet_ros/verbs.py`` (``register_<verb>``), declared
in the ``satqnet.verbs`` entry-point group that ``satqnet_core.cli`` reads. The shared
``config/`` (run configs and ``twin.yaml``) is installed by satqnet_core into
``share/satqnet_core/config``, where the launch file finds it; the Fast DDS
profiles of ``config/dds/`` land in ``share/satqnet_ros/dds``, where
``satqnet_ros.common.loopback_profile_path`` finds them in an install.
"""

import glob
import os

from setuptools import find_packages, setup

PACKAGE = "satqnet_ros"
HERE = os.path.dirname(os.path.abspath(__file__))
NODES = [
    "orbit_node",
    "link_service_node",
    "connectivity_node",
    "controller_node",
    "monitor",
    "viz_node",
    "scheduler_example",
]
VERBS = ["twin", "monitor"]


def _package_files(pattern):
    """Files matching ``pattern`` relative to this file (sources of ``data_files``)."""
    return sorted(glob.glob(pattern, root_dir=HERE))


setup(
    name=PACKAGE,
    version="0.1.0",
    description="ROS 2 nodes of the satqnet quantum-network backbone digital twin",
    license="Apache-2.0",
    maintainer="satqnet developers",
    maintainer_email="dev@satqnet.org",
    python_requires=">=3.11",
    packages=find_packages(include=[PACKAGE, PACKAGE + ".*"]),
    package_data={PACKAGE: ["web/*.html", "web/*.json"]},  # the page of `satqnet view` and its land mask
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/launch", _package_files("launch/*.launch.py")),
        ("share/" + PACKAGE + "/dds", _package_files(os.path.join("..", "..", "config", "dds", "*.xml"))),
    ],
    # rclpy, the message packages and satqnet_core are ROS dependencies
    # (package.xml exec_depend), provided by the ROS install and the colcon
    # workspace; pip metadata keeps to setuptools, as ament_python packages do.
    install_requires=["setuptools"],
    entry_points={
        "console_scripts": [f"{name} = {PACKAGE}.{name}:main" for name in NODES],
        # Verbs of the `satqnet` command (satqnet_core.cli.plugins), as ros2cli's
        # `ros2cli.command` group; module:register adds the verb's parser.
        "satqnet.verbs": [f"{verb} = {PACKAGE}.verbs:register_{verb}" for verb in VERBS] + [
            f"{verb} = {PACKAGE}.cli_{verb}:register" for verb in ("record", "replay", "view")],
    },
    zip_safe=False,
)
