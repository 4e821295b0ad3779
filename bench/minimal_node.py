"""The floor for the node soak: the least a Python rclpy node can do per commanded pose.

Subscribes ``/commanded_pose`` (``PoseStamped``), copies the header into a ``PoseError`` and
publishes it on ``/parerr/pose_error``: no computation, no log. A plain rclpy node, the way
ros2/examples writes one (single-threaded executor, message objects).
"""

from __future__ import annotations

import sys

import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from parerr_msgs.msg import PoseError


class MinimalNode(Node):
    def __init__(self, depth: int = 1000) -> None:
        super().__init__("parerr")
        self.publisher = self.create_publisher(PoseError, "~/pose_error", depth)
        self.create_subscription(PoseStamped, "/commanded_pose", self.on_pose, depth)

    def on_pose(self, message: PoseStamped) -> None:
        reply = PoseError()
        reply.header = message.header
        self.publisher.publish(reply)


def main() -> int:
    rclpy.init()
    node = MinimalNode()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
