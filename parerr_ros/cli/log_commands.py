"""``parerr replay`` and ``parerr log-info``: read, republish and verify the node's MCAP logs.

ROS and MCAP modules are imported inside the commands, so the offline commands start fast.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

POSE_TYPE_NAMES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/Pose2D")
POSE_ERROR_TYPE = "parerr_msgs/msg/PoseError"


def add_commands(commands) -> dict:
    """Add replay and log-info to the ``parerr`` sub-parsers."""
    replay = commands.add_parser(
        "replay", help="republish the commanded poses of an MCAP log, or --verify them"
    )
    replay.add_argument("log", type=Path, help="MCAP log written by the node (mcap_path)")
    replay.add_argument(
        "--rate", type=float, default=1.0, help="speed factor (2 = twice as fast; 0 = no pauses)"
    )
    replay.add_argument(
        "--topic", help="logged pose topic to replay (default: the one pose topic in the log)"
    )
    replay.add_argument("--remap", help="publish on this topic instead of the logged one")
    replay.add_argument(
        "--wait", type=float, default=5.0, help="seconds to wait for a subscriber before starting"
    )
    replay.add_argument(
        "--verify",
        action="store_true",
        help="recompute every logged pose and compare with the logged PoseError "
        "(no ROS graph needed)",
    )
    replay.add_argument(
        "--robot", help="design to verify against (default: the one recorded in the log)"
    )
    replay.add_argument(
        "--method", help="method to verify with (default: the one recorded in the log)"
    )
    replay.add_argument(
        "--tolerance",
        type=float,
        default=1e-9,
        help="relative tolerance of --verify (default 1e-9)",
    )

    info = commands.add_parser(
        "log-info", help="topics, types, counts and time span of an MCAP log"
    )
    info.add_argument("log", type=Path)
    info.add_argument("--json", action="store_true", help="print JSON")
    recover = commands.add_parser(
        "log-recover",
        help="write a finalized copy of a log whose writer was killed (every tool opens it)",
        description="Copy every complete message of BROKEN.mcap (a log cut short by SIGKILL, a "
        "crash or a full disk) into FIXED.mcap with a summary and footer, so that ros2 bag, "
        "Foxglove, rosbags and mcap-ros2-support open it. Times, sequence numbers, schemas "
        "and QoS metadata are kept byte for byte.",
    )
    recover.add_argument("log", type=Path, metavar="BROKEN.mcap", help="log to recover")
    recover.add_argument("fixed", type=Path, metavar="FIXED.mcap", help="new file to write")
    return {"replay": cmd_replay, "log-info": cmd_log_info, "log-recover": cmd_log_recover}


def _pose_topic(info: dict, wanted: str | None, parser) -> str:
    topics = [t["topic"] for t in info["topics"] if t["type"] in POSE_TYPE_NAMES]
    if wanted is not None:
        if wanted not in topics:
            parser.error(
                f"topic {wanted} is not a logged pose topic (have: {', '.join(topics) or 'none'})"
            )
        return wanted
    if len(topics) != 1:
        parser.error(
            f"the log has {len(topics)} pose topics ({', '.join(topics)}); choose one with --topic"
        )
    return topics[0]


def cmd_replay(args, parser) -> int:
    from ..logs import read_log_info

    if not args.log.is_file():
        parser.error(f"{args.log}: no such file")
    info = read_log_info(args.log)
    topic = _pose_topic(info, args.topic, parser)
    if args.verify:
        return _verify(args, info, topic)
    if not (math.isfinite(args.rate) and args.rate >= 0):
        parser.error(f"--rate must be >= 0 (got {args.rate})")
    return _republish(args, info, topic)


def _republish(args, info: dict, topic: str) -> int:
    import rclpy
    from geometry_msgs.msg import Pose2D, PoseStamped

    from ..logs import iter_messages

    pose_type = next(t["type"] for t in info["topics"] if t["topic"] == topic)
    message_class = PoseStamped if pose_type.endswith("PoseStamped") else Pose2D
    target = args.remap or topic
    rclpy.init()
    count = 0
    try:
        node = rclpy.create_node("parerr_replay")
        publisher = node.create_publisher(message_class, target, 1000)
        deadline = time.monotonic() + args.wait
        while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        if publisher.get_subscription_count() > 0:
            # Matching completes on the subscriber's side a little later; what is published
            # before that is lost by a volatile reader.
            time.sleep(0.5)
        else:
            print(
                f"parerr: no subscriber on {target} after {args.wait} s; replaying anyway",
                file=sys.stderr,
            )
        started = time.monotonic()
        first_ns = None
        for _, _, log_time_ns, _, message in iter_messages(args.log, topics=[topic]):
            if first_ns is None:
                first_ns = log_time_ns
            if args.rate > 0:
                due = started + (log_time_ns - first_ns) * 1e-9 / args.rate
                pause = due - time.monotonic()
                if pause > 0:
                    time.sleep(pause)
            publisher.publish(message)
            count += 1
        # Give DDS a moment to deliver the last messages before the publisher goes away.
        time.sleep(0.2)
    except KeyboardInterrupt:
        print(f"parerr: interrupted after {count} poses", file=sys.stderr)
        return 130
    finally:
        rclpy.try_shutdown()
    print(f"replayed {count} poses from {args.log} on {target}")
    return 0


def _verify(args, info: dict, topic: str) -> int:
    from ..accuracy import SinglePoseEvaluator, load_design
    from ..logs import iter_messages
    from ..ros.conversions import pose_error_from_message

    recorded = info.get("metadata", {}).get("parerr", {})
    robot = args.robot or recorded.get("robot")
    method = args.method or recorded.get("method") or "auto"
    edge_points = int(recorded.get("edge_points", 21))
    if robot is None:
        print("parerr: the log records no design; pass --robot", file=sys.stderr)
        return 2
    evaluator = SinglePoseEvaluator(load_design(robot), method, edge_points)
    error_topics = [t["topic"] for t in info["topics"] if t["type"] == POSE_ERROR_TYPE]
    poses, logged = [], []
    for message_topic, _, _, _, message in iter_messages(args.log, topics=[topic, *error_topics]):
        (poses if message_topic == topic else logged).append(message)
    if len(poses) != len(logged):
        print(
            f"parerr: {len(poses)} poses but {len(logged)} PoseError messages in the log; "
            "comparing the first pairs in order",
            file=sys.stderr,
        )
    differences = 0
    for index, (pose, old) in enumerate(zip(poses, logged, strict=False)):
        new = pose_error_from_message(evaluator, pose)
        problem = _difference(old, new, args.tolerance)
        if problem:
            differences += 1
            if differences <= 20:
                print(
                    f"pose {index} ({new.x:.6g} m, {new.y:.6g} m, "
                    f"{math.degrees(new.phi):.6g} deg): {problem}"
                )
    compared = min(len(poses), len(logged))
    print(
        f"verified {compared} poses against {robot} ({method}): {differences} differ "
        f"(relative tolerance {args.tolerance:g})"
    )
    return 1 if differences else 0


def _difference(old, new, tolerance: float) -> str:
    if old.status != new.status:
        return f"status {old.status} -> {new.status} ({new.status_detail})"
    problems = []
    for field, scale, unit in (
        ("max_position_error", 1e6, "µm"),
        ("max_orientation_error", 180 / math.pi, "deg"),
    ):
        a, b = getattr(old, field), getattr(new, field)
        if math.isnan(a) and math.isnan(b):
            continue
        if not math.isclose(a, b, rel_tol=tolerance, abs_tol=0.0):
            problems.append(f"{field} {a * scale:.9g} -> {b * scale:.9g} {unit}")
    return "; ".join(problems)


def cmd_log_info(args, parser) -> int:
    if not args.log.is_file():
        parser.error(f"{args.log}: no such file")
    if args.json:
        from ..logs import read_log_info

        print(json.dumps(read_log_info(args.log), indent=2, default=str))
        return 0
    print_log_info(args.log)
    return 0


def print_log_info(path: Path) -> None:
    """Human-readable summary of a log: topics, types, counts, time span."""
    from ..logs import read_log_info

    info = read_log_info(path)
    start = info["start_ns"]
    span = (
        f"from {time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime(start / 1e9))} UTC, "
        f"{info['duration_s']:.3f} s"
        if start is not None
        else "empty"
    )
    print(f"{path}: {info['message_count']} messages, {span}, profile {info['profile']}")
    for topic in info["topics"]:
        print(f"  {topic['topic']:44s} {topic['type']:46s} {topic['count']:8d}")
    recorded = info.get("metadata", {}).get("parerr")
    if recorded:
        print(f"  recorded with robot {recorded.get('robot')}, method {recorded.get('method')}")
    if info.get("problem"):
        print(f"  warning: {info['problem']}")
    if not info.get("complete", True):
        print(
            f"  this log was not finalized (its writer was stopped abruptly); most tools will "
            f"refuse it: run  parerr log-recover {path} FIXED.mcap"
        )


def cmd_log_recover(args, parser) -> int:
    from ..logs import recover

    if not args.log.is_file():
        parser.error(f"{args.log}: no such file")
    if args.fixed.exists():
        parser.error(f"{args.fixed}: exists already (recover writes a new file)")
    if args.fixed.resolve() == args.log.resolve():
        parser.error("FIXED.mcap must differ from BROKEN.mcap")
    result = recover(args.log, args.fixed)
    state = "was complete" if result["complete"] else f"was cut short ({result['problem']})"
    print(f"wrote {args.fixed}: {result['message_count']} messages; {args.log} {state}")
    return 0
