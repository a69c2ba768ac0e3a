"""Launch the satqnet twin: orbit, link-service, connectivity and controller nodes.

    ros2 launch satqnet_ros twin.launch.py [params_file:=FILE] [namespace:=satqnet]

Every node runs in ``namespace``; a twin in any namespace but the default
``satqnet`` gets its own clock ``/<namespace>/clock`` (every node remapped,
``satqnet_ros.common.clock_topic``), so several twins share one domain.

All four nodes read one params file (default: config/twin.yaml as installed
with satqnet_core); the launch ends when the controller exits (it does once
the run directory is written, unless shutdown_when_done is false).

DDS stays on loopback: the launch sets the environment of
``satqnet_ros.common.dds_environment`` for every node (the shipped Fast DDS
loopback profile, discovery range SYSTEM_DEFAULT); ``SATQNET_DDS=multihost``
in the calling shell opens it to other hosts (README "DDS").
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler,
                            SetEnvironmentVariable, UnsetEnvironmentVariable)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from satqnet_ros.common import clock_topic, dds_environment, normalize_namespace

PACKAGE = "satqnet_ros"
NODE_EXECUTABLES = ("orbit_node", "link_service_node", "connectivity_node", "controller_node")
PARAMS_FILE = os.path.join(get_package_share_directory("satqnet_core"), "config", "twin.yaml")


def _twin_nodes(context):
    namespace = normalize_namespace(LaunchConfiguration("namespace").perform(context))
    clock = clock_topic(namespace)
    remappings = [("/clock", clock)] if clock != "/clock" else []
    nodes = [Node(package=PACKAGE, executable=name, name=name, namespace=namespace,
                  parameters=[LaunchConfiguration("params_file")], remappings=remappings,
                  output="screen", emulate_tty=True)
             for name in NODE_EXECUTABLES]
    controller = nodes[-1]
    return [*nodes, RegisterEventHandler(OnProcessExit(
        target_action=controller, on_exit=[EmitEvent(event=Shutdown(reason="controller finished"))]))]


def generate_launch_description():
    dds = [SetEnvironmentVariable(key, value) if value is not None else UnsetEnvironmentVariable(key)
           for key, value in dds_environment(os.environ).items()]
    return LaunchDescription([
        *dds,
        DeclareLaunchArgument("params_file", default_value=PARAMS_FILE,
                              description="ROS params file of the four nodes"),
        DeclareLaunchArgument("namespace", default_value="satqnet",
                              description="namespace of every topic; any but satqnet runs on <namespace>/clock"),
        OpaqueFunction(function=_twin_nodes),
    ])
