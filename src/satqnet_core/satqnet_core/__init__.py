"""satqnet_core: ROS-free engine of the satqnet quantum-network backbone simulator."""

__version__ = "0.1.0"
