"""parerr_ros: accuracy analysis of planar parallel robots (ROS 2 node and CLI)."""

__version__ = "0.1.0"
