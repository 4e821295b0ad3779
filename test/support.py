"""What several test files share: waiting, commanded-pose builders, a node process and its client.

Import it as ``import support`` (pytest puts test/ on the path). ROS is imported inside the
functions that need it, so tests of the numerical core can use the rest without ROS.
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

#: Generous: a loaded CI machine must never hit it.
TIMEOUT = 60.0

#: The node's console script in this venv.
NODE = Path(sys.executable).parent / "parerr_node"


def wait_until(predicate: Callable[[], object], timeout: float = TIMEOUT, what: str = "") -> None:
    """Return once ``predicate()`` is true; AssertionError after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what or predicate}")
        time.sleep(0.01)


def pose_stamped(x, y, phi, frame: str = "stage", stamp_ns: int = 0, quaternion=None):
    """A ``geometry_msgs/PoseStamped`` at (x [m], y [m]) rotated by phi [rad] about z.

    ``quaternion`` (x, y, z, w) replaces the one phi gives (to send bad orientations); the
    stamp is ``stamp_ns`` nanoseconds.
    """
    from geometry_msgs.msg import PoseStamped

    message = PoseStamped()
    message.header.frame_id = frame
    message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    message.pose.position.x, message.pose.position.y = float(x), float(y)
    qx, qy, qz, qw = quaternion or (0.0, 0.0, math.sin(phi / 2), math.cos(phi / 2))
    message.pose.orientation.x, message.pose.orientation.y = qx, qy
    message.pose.orientation.z, message.pose.orientation.w = qz, qw
    return message


def pose2d(x, y, theta):
    """A ``geometry_msgs/Pose2D`` (x [m], y [m], theta [rad])."""
    from geometry_msgs.msg import Pose2D

    return Pose2D(x=float(x), y=float(y), theta=float(theta))


# ------------------------------------------------------------------ a node process


def write_params(path: Path, **values) -> Path:
    """A params file for the node named ``parerr`` with ``values``."""
    lines = ["parerr:", "  ros__parameters:"]
    for key, value in values.items():
        lines.append(f"    {key}: {value!r}" if isinstance(value, str) else f"    {key}: {value}")
    path.write_text("\n".join(lines) + "\n")
    return path


def start_node(params: Path) -> subprocess.Popen:
    """``parerr_node`` on ``params``, its stdout and stderr piped (text)."""
    return subprocess.Popen(
        [str(NODE), "--ros-args", "--params-file", str(params)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def stop(process: subprocess.Popen, sig=signal.SIGINT) -> tuple[int, str]:
    """Send ``sig`` and wait: ``(exit status, stderr)``; AssertionError if it does not stop."""
    process.send_signal(sig)
    try:
        _, stderr = process.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        process.kill()
        _, stderr = process.communicate()
        raise AssertionError(f"node did not stop on {sig!r}: {stderr}") from None
    return process.returncode, stderr


class NodeClient:
    """A test node in this process talking to a node process: publishes commanded poses,
    collects the ``PoseError`` answers by stamp nanoseconds (``received``)."""

    def __init__(self):
        import rclpy
        from geometry_msgs.msg import PoseStamped
        from rclpy.executors import SingleThreadedExecutor

        from parerr_msgs.msg import PoseError
        from parerr_msgs.srv import ComputeErrorMap

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("process_tester", context=self.context)
        self.received: dict = {}
        self.subscription = self.node.create_subscription(
            PoseError, "/parerr/pose_error", self._on_error, 1000
        )
        self.publisher = self.node.create_publisher(PoseStamped, "/commanded_pose", 1000)
        self.map_client = self.node.create_client(ComputeErrorMap, "/parerr/compute_error_map")
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _on_error(self, message):
        self.received[message.header.stamp.nanosec] = message

    def wait_connected(self, process, communicate=True):
        """Until both directions are matched with the node process (AssertionError if it
        exits or is not discovered within a minute)."""
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if (
                self.publisher.get_subscription_count() > 0
                and self.node.count_publishers("/parerr/pose_error") > 0
                # matched on this side too, else the first PoseErrors can be lost
                and self.subscription.get_publisher_count() > 0
            ):
                return
            if process.poll() is not None:
                stderr = process.communicate()[1] if communicate else "(stderr read elsewhere)"
                raise AssertionError(f"node exited: {stderr}")
            time.sleep(0.05)
        raise AssertionError("node not discovered")

    def call(self, service_type, name: str, request, timeout: float = 180.0):
        """One service call to the node process, its response."""
        service = self.node.create_client(service_type, name)
        assert service.wait_for_service(timeout_sec=30), f"no service {name}"
        future = service.call_async(request)
        wait_until(future.done, timeout, f"{name} reply")
        return future.result()

    def close(self):
        import rclpy

        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def stamped(index: int, pose):
    """The ``index``-th commanded pose of a stream: stamp 1 s + (index + 1) ns, so the answers
    are keyed by ``index + 1`` in :attr:`NodeClient.received`."""
    x, y, phi = pose
    return pose_stamped(x, y, phi, stamp_ns=1_000_000_000 + index + 1)
