"""``parerr demo``: start parerr_node, feed it poses like a stage controller would, show results.

This is what ``make run`` does: the node runs as its own process on a params file, a small
publisher sends commanded poses (valid ones, one NaN, one out of reach), the map service is
called while poses keep flowing, the node is stopped with SIGINT and its MCAP log summarised.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

DEMO_POSES = [
    (0.0, 0.0, 0.0),
    (0.05, 0.02, math.radians(10.0)),
    (-0.08, -0.05, math.radians(-5.0)),
    (0.1, -0.1, 0.0),
    (math.nan, 0.0, 0.0),
    (0.4, 0.4, 0.0),
]


def add_commands(commands) -> dict:
    """Add demo to the ``parerr`` sub-parsers."""
    demo = commands.add_parser("demo", help="run parerr_node with a demo publisher (make run)")
    demo.add_argument("--params", type=Path, default=Path("config/parerr.yaml"), help="params file")
    demo.add_argument(
        "--log",
        type=Path,
        default=Path("out/demo.mcap"),
        help="MCAP log to write (refused if it exists, unless --force)",
    )
    demo.add_argument("--map-resolution", type=float, default=0.005, help="map grid step [m]")
    demo.add_argument(
        "--force",
        action="store_true",
        help="replace an existing --log file (default: refuse before starting the node)",
    )
    return {"demo": cmd_demo}


def cmd_demo(args, parser) -> int:
    from .output import check_new_outputs

    if not args.params.is_file():
        parser.error(f"--params {args.params}: no such file")
    check_new_outputs([args.log], args.force)  # before the node starts: nothing to undo
    import signal
    import subprocess
    import threading

    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import SingleThreadedExecutor

    from parerr_msgs.msg import PoseError
    from parerr_msgs.srv import ComputeErrorMap

    from ..ros.conversions import error_map_from_response
    from .log_commands import print_log_info
    from .output import format_map_summary

    if args.log.exists():
        args.log.unlink()  # --force: the node never overwrites a log itself
    node_command = [
        str(Path(sys.executable).parent / "parerr_node"),
        "--ros-args",
        "--params-file",
        str(args.params),
        "-p",
        f"mcap_path:={args.log}",
    ]
    print(f"starting: {' '.join(node_command)}")
    process = subprocess.Popen(node_command)
    rclpy.init()
    node = rclpy.create_node("parerr_demo")
    received: list[PoseError] = []
    node.create_subscription(PoseError, "/parerr/pose_error", received.append, 100)
    publisher = node.create_publisher(PoseStamped, "/commanded_pose", 100)
    client = node.create_client(ComputeErrorMap, "/parerr/compute_error_map")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        if not _wait(
            lambda: publisher.get_subscription_count() > 0 and client.service_is_ready(), 30
        ):
            print("parerr: the node did not come up", file=sys.stderr)
            return 1
        future = client.call_async(
            ComputeErrorMap.Request(phi=0.0, resolution=args.map_resolution, method="")
        )
        for index, (x, y, phi) in enumerate(DEMO_POSES):
            message = PoseStamped()
            message.header.frame_id = "stage"
            message.header.stamp.nanosec = index + 1
            message.pose.position.x, message.pose.position.y = x, y
            message.pose.orientation.z, message.pose.orientation.w = (
                math.sin(phi / 2),
                math.cos(phi / 2),
            )
            publisher.publish(message)
            time.sleep(0.05)
        _wait(lambda: len(received) == len(DEMO_POSES) and future.done(), 120)
        print(f"\n{len(received)} PoseError messages for {len(DEMO_POSES)} commanded poses:")
        for result in sorted(received, key=lambda m: m.header.stamp.nanosec):
            print(_pose_line(result))
        if future.done() and future.result().success:
            print("\nerror map from ~/compute_error_map (computed while the poses were served):")
            print(format_map_summary(error_map_from_response(future.result()).summary()))
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
        process.send_signal(signal.SIGINT)
        code = process.wait(timeout=20)
    print(f"\nnode stopped with SIGINT (exit code {code}); log {args.log}:")
    print_log_info(args.log)
    return 0 if code == 0 else 1


STATUS_NAMES = ("OK", "UNREACHABLE", "SINGULAR", "INVALID", "NO_CONVERGENCE")


def _pose_line(result) -> str:
    where = (
        f"x = {result.x * 1e3:8.2f} mm, y = {result.y * 1e3:8.2f} mm, "
        f"phi = {math.degrees(result.phi):6.2f} deg"
    )
    if result.status != 0:
        return f"  {where}: {STATUS_NAMES[result.status]} ({result.status_detail})"
    return (
        f"  {where}: max position error {result.max_position_error * 1e6:7.3f} µm, "
        f"max orientation error {math.degrees(result.max_orientation_error):.6f} deg  "
        f"[{result.method}]"
    )


def _wait(condition, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True
