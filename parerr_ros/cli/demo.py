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
    try:
        pose_topic, pose_type = node_pose_topic(args.params)
    except ValueError as error:
        print(f"parerr: --params {error}", file=sys.stderr)
        return 2
    import signal
    import subprocess
    import threading

    import rclpy
    from geometry_msgs.msg import Pose2D, PoseStamped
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
    pose_class = Pose2D if pose_type == "Pose2D" else PoseStamped
    publisher = node.create_publisher(pose_class, pose_topic, 100)
    client = node.create_client(ComputeErrorMap, "/parerr/compute_error_map")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        if not _wait(
            lambda: (
                (publisher.get_subscription_count() > 0 and client.service_is_ready())
                or process.poll() is not None
            ),
            30,
        ):
            print(
                f"parerr: the node did not come up within 30 s (no subscriber on {pose_topic} "
                "or no ~/compute_error_map service)",
                file=sys.stderr,
            )
            return 1
        if process.poll() is not None:
            print(f"parerr: the node exited (status {process.returncode})", file=sys.stderr)
            return 1
        future = client.call_async(
            ComputeErrorMap.Request(phi=0.0, resolution=args.map_resolution, method="")
        )
        for index, (x, y, phi) in enumerate(DEMO_POSES):
            publisher.publish(_demo_pose(pose_class, index, x, y, phi))
            time.sleep(0.05)
        _wait(lambda: len(received) == len(DEMO_POSES) and future.done(), 120)
        print(f"\n{len(received)} PoseError messages for {len(DEMO_POSES)} commanded poses:")
        for result in received if pose_type == "Pose2D" else _by_stamp(received):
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


def node_pose_topic(params: Path) -> tuple[str, str]:
    """``(topic, pose type)`` the node started on ``params`` subscribes: its entry's
    ``pose_topic`` and ``pose_type`` (the defaults where it has none), the topic resolved as the
    node resolves it (root namespace, node ``parerr``).

    Raises:
        ValueError: the file cannot be read as the node's params file (one line).
    """
    from rclpy.expand_topic_name import expand_topic_name

    from ..accuracy.yaml_bounds import YamlBoundsError, load_bounded_yaml
    from ..ros.arguments import MAX_PARAMS_FILE_BYTES, ArgumentError, entries_for_node
    from ..ros.parameters import NODE_NAME, PARAMETERS

    try:
        document = load_bounded_yaml(params, max_bytes=MAX_PARAMS_FILE_BYTES)
        entries = entries_for_node(document, NODE_NAME, "/")
    except (YamlBoundsError, ArgumentError) as error:
        raise ValueError(str(error)) from None
    values = {"pose_topic": PARAMETERS["pose_topic"][0], "pose_type": PARAMETERS["pose_type"][0]}
    for _, entry in entries:  # later entries override earlier ones, as in rcl
        values.update({key: entry[key] for key in values if key in entry})
    topic, pose_type = str(values["pose_topic"]), str(values["pose_type"])
    return expand_topic_name(topic, NODE_NAME, "/"), pose_type


def _demo_pose(pose_class, index: int, x: float, y: float, phi: float):
    from geometry_msgs.msg import Pose2D

    if pose_class is Pose2D:
        return Pose2D(x=x, y=y, theta=phi)
    message = pose_class()
    message.header.frame_id = "stage"
    message.header.stamp.nanosec = index + 1
    message.pose.position.x, message.pose.position.y = x, y
    message.pose.orientation.z = math.sin(phi / 2)
    message.pose.orientation.w = math.cos(phi / 2)
    return message


def _by_stamp(received: list) -> list:
    return sorted(received, key=lambda m: m.header.stamp.nanosec)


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
