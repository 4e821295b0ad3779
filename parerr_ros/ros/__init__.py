"""The ROS 2 side of parerr: the node, its parameters, diagnostics, conversions and worker.

Modules here import rclpy and the message packages; nothing below this floor does.
"""
