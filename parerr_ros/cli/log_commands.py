"""``parerr replay``, ``log-info`` and ``log-recover``: read, republish, verify and recover logs.

ROS and MCAP modules are imported inside the commands, so the offline commands start fast.
``replay --verify`` (recompute and compare) is :mod:`.log_verify`.

Damaged and hostile files: a file that is not MCAP, or holds a record or a chunk whose
decompressed content is over 128 MiB (``parerr_ros.logs.MAX_RECORD_BYTES``), is refused with
one line and exit 2 before anything large is read. Damaged chunks are skipped and counted; a
command that could not use the whole log says so and exits 1 (``log-info``, ``log-recover``,
``replay --verify``). An unclosed log (writer killed) whose only loss is its unfinished last
record is the documented case of ``log-recover``: reported, exit 0.
"""

from __future__ import annotations

import json
import math
import sys
import time
import warnings
from pathlib import Path

from .log_verify import verify_log

POSE_TYPE_NAMES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/Pose2D")
LIMIT_TEXT = (
    "A file that is not MCAP, or holds a record or a chunk that decompresses to more than "
    "128 MiB, is refused (exit 2); damaged chunks are skipped, counted and reported (exit 1)."
)


def add_commands(commands) -> dict:
    """Add replay and log-info to the ``parerr`` sub-parsers."""
    replay = commands.add_parser(
        "replay",
        help="republish the commanded poses of an MCAP log, or --verify them",
        description="Republish the commanded poses of a log, or (--verify) recompute each "
        "with the design stored in the log and compare it with the logged PoseError, paired "
        "by header stamp and frame. Exit 1 when a pose differs or a message could not be "
        "checked (damaged chunk, undecodable message, pose without answer). " + LIMIT_TEXT,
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
        "--robot",
        help="design to verify against (default: the design YAML text stored in the log)",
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
        "log-info",
        help="topics, types, counts and time span of an MCAP log",
        description="Topics, types, counts, time span and the recorded design of a log. "
        + LIMIT_TEXT,
    )
    info.add_argument("log", type=Path)
    info.add_argument("--json", action="store_true", help="print JSON")
    recover = commands.add_parser(
        "log-recover",
        help="write a finalized copy of a log whose writer was killed (every tool opens it)",
        description="Copy every complete message of BROKEN.mcap (a log cut short by SIGKILL, a "
        "crash or a full disk) into FIXED.mcap with a summary and footer, so that ros2 bag, "
        "Foxglove, rosbags and mcap-ros2-support open it. Times, sequence numbers, schemas "
        "and QoS metadata and the design record are kept byte for byte. Damaged chunks are "
        "skipped and every intact chunk after them is kept; what was lost is counted, and the "
        "exit status is 1 when anything inside the file was lost. FIXED.mcap is written "
        "completely or not at all. " + LIMIT_TEXT,
    )
    recover.add_argument("log", type=Path, metavar="BROKEN.mcap", help="log to recover")
    recover.add_argument("fixed", type=Path, metavar="FIXED.mcap", help="new file to write")
    recover.add_argument("--force", action="store_true", help="replace FIXED.mcap if it exists")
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
        return verify_log(args, info, topic)
    if not (math.isfinite(args.rate) and args.rate >= 0):
        parser.error(f"--rate must be >= 0 (got {args.rate})")
    return _republish(args, info, topic)


def _republish(args, info: dict, topic: str) -> int:
    import rclpy
    from geometry_msgs.msg import Pose2D, PoseStamped

    from ..logs import LogScan, iter_messages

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
        scan = LogScan()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # reported below
            messages = list(iter_messages(args.log, topics=[topic], result=scan))
        for _, _, log_time_ns, _, message in messages:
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
    if scan.problem:
        print(f"parerr: not everything was replayed: {scan.problem}", file=sys.stderr)
        return 1
    return 0


def cmd_log_info(args, parser) -> int:
    """Exit 0 for a usable log (also an unclosed one), 1 when damage or orphans were skipped."""
    from ..logs import read_log_info

    if not args.log.is_file():
        parser.error(f"{args.log}: no such file")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the problem is printed with the summary
        info = read_log_info(args.log)
    if args.json:
        print(json.dumps(info, indent=2, default=str))
    else:
        print_log_info(args.log, info)
    return 1 if info["damaged_chunks"] or info["orphan_messages"] else 0


def print_log_info(path: Path, info: dict | None = None) -> None:
    """Human-readable summary of a log: topics, types, counts, time span, recorded design."""
    from ..logs import DESIGN_METADATA_NAME, read_log_info

    if info is None:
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
    recorded = info.get("metadata", {}).get(DESIGN_METADATA_NAME)
    if recorded:
        print(
            f"  recorded with design {recorded.get('design_name') or recorded.get('robot')} "
            f"(robot {recorded.get('robot')!r}), method {recorded.get('method')}, "
            f"edge points {recorded.get('edge_points')}, eps {recorded.get('eps', '?')}, "
            f"parerr {recorded.get('parerr_version', '?')}, "
            f"ROS {recorded.get('ros_distro') or '?'}; design text "
            + ("stored" if recorded.get("design_yaml") else "not stored")
        )
    if info.get("problem"):
        print(f"  warning: {info['problem']}")
    if not info.get("complete", True):
        print(
            "  this log has no footer (its writer did not close it); most tools will refuse "
            f"it: run  parerr log-recover {path} FIXED.mcap"
        )


def cmd_log_recover(args, parser) -> int:
    """Exit 0 when every message was copied (an unfinished tail of an unclosed log aside),
    1 when something inside the file was lost or the output could not be written."""
    from ..logs import recover
    from .output import new_output

    if not args.log.is_file():
        parser.error(f"{args.log}: no such file")
    if args.fixed.resolve() == args.log.resolve():
        parser.error("FIXED.mcap must differ from BROKEN.mcap")
    try:
        with new_output(args.fixed, args.force) as temporary:
            result = recover(args.log, temporary, overwrite=True)
    except OSError as error:
        print(f"parerr: cannot write {args.fixed}: {error.strerror or error}", file=sys.stderr)
        return 1
    state = "was complete" if result["complete"] else "had no footer (not closed)"
    lost = (
        f"; LOST: {result['damaged_chunks']} damaged chunk(s), "
        f"{result['bytes_skipped'] - result['tail_bytes']} bytes skipped, "
        f"{result['orphan_messages']} message(s) on undefined channels"
        if result["lost"]
        else ""
    )
    tail = (
        f"; its last {result['tail_bytes']} bytes were an unfinished record (not recoverable)"
        if result["tail_bytes"] and not result["lost"]
        else ""
    )
    print(f"wrote {args.fixed}: {result['message_count']} messages; {args.log} {state}{lost}{tail}")
    if result["problem"] and result["lost"]:
        print(f"parerr: {result['problem']}", file=sys.stderr)
    return 1 if result["lost"] else 0
