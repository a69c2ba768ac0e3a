"""satqnet_ros: ROS 2 nodes that run the satqnet_core pipeline as a digital twin."""

__version__ = "0.1.0"
