"""``parerr replay --verify``: recompute a log's commanded poses and compare the answers.

The design comes from the log's ``parerr`` metadata record (its YAML text, through the core's
bounded loader) unless ``--robot`` names another; each commanded pose is paired with its logged
``PoseError`` (header stamp and frame, or order and x, y for ``Pose2D``) and recomputed by the
node's own path (:func:`parerr_ros.ros.conversions.pose_error_from_message`). What could not be
checked (damaged chunks, undecodable messages, poses without answer) is counted and makes the
exit status 1, as a difference does.
"""

from __future__ import annotations

import collections
import math
import sys
import warnings
from pathlib import Path

POSE_ERROR_TYPE = "parerr_msgs/msg/PoseError"


def _design_from_log(recorded: dict):
    """The design rebuilt from the YAML text stored in the log (through the core's loader,
    with its bounds: the text goes through a temporary file)."""
    import tempfile

    from ..accuracy import load_design

    with tempfile.TemporaryDirectory(prefix="parerr-verify-") as folder:
        path = Path(folder) / "design-from-log.yaml"
        path.write_text(recorded["design_yaml"])
        return load_design(path)


def _pair_key(message) -> tuple:
    """What pairs a commanded pose with its answer: the header stamp and frame."""
    header = message.header
    return header.stamp.sec, header.stamp.nanosec, header.frame_id


def _pairs(poses: list, answers: list, stamped: bool) -> tuple[list, int, int]:
    """(pose, answer) pairs, poses without answer, answers without pose.

    PoseStamped: by header stamp and frame (FIFO among equal keys), so one missing message
    does not shift the others. Pose2D has no header: in order, an answer taken only when its
    x, y are the pose's (the node copies them), so a missing message skips one, not all.
    """
    if stamped:
        waiting: dict[tuple, collections.deque] = collections.defaultdict(collections.deque)
        for answer in answers:
            waiting[_pair_key(answer)].append(answer)
        pairs, lone_poses = [], 0
        for pose in poses:
            queue = waiting.get(_pair_key(pose))
            if queue:
                pairs.append((pose, queue.popleft()))
            else:
                lone_poses += 1
        return pairs, lone_poses, sum(len(queue) for queue in waiting.values())

    def same(pose, answer) -> bool:
        return all(
            a == b or (math.isnan(a) and math.isnan(b))
            for a, b in ((pose.x, answer.x), (pose.y, answer.y))
        )

    pairs, i, j, lone_poses, lone_answers = [], 0, 0, 0, 0
    while i < len(poses) and j < len(answers):
        if same(poses[i], answers[j]):
            pairs.append((poses[i], answers[j]))
            i, j = i + 1, j + 1
        elif i + 1 < len(poses) and same(poses[i + 1], answers[j]):
            lone_poses, i = lone_poses + 1, i + 1
        else:
            lone_answers, j = lone_answers + 1, j + 1
    return pairs, lone_poses + len(poses) - i, lone_answers + len(answers) - j


def verify_log(args, info: dict, topic: str) -> int:
    """``replay --verify``: every commanded pose on ``topic`` recomputed and compared with its
    logged answer; 0 when all agree and everything was checked, 1 otherwise, 2 without a
    design. ``info``: the log's :func:`~parerr_ros.logs.read_log_info`."""
    from ..accuracy import SinglePoseEvaluator, load_design
    from ..logs import DESIGN_METADATA_NAME, LogScan, iter_messages
    from ..ros.conversions import pose_error_from_message

    recorded = info.get("metadata", {}).get(DESIGN_METADATA_NAME, {})
    if args.robot:
        design, source = load_design(args.robot), args.robot
    elif recorded.get("design_yaml"):
        design = _design_from_log(recorded)
        source = f"{design.name} (the design stored in the log)"
    else:
        print(
            "parerr: the log holds no design text (no 'parerr' metadata record with "
            "design_yaml); pass --robot",
            file=sys.stderr,
        )
        return 2
    method = args.method or recorded.get("method") or "auto"
    edge_points = int(recorded.get("edge_points", 21))
    evaluator = SinglePoseEvaluator(design, method, edge_points)
    error_topics = [t["topic"] for t in info["topics"] if t["type"] == POSE_ERROR_TYPE]
    poses, logged = [], []
    scan = LogScan()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # reported below, with the counts
        for message_topic, _, _, _, message in iter_messages(
            args.log, topics=[topic, *error_topics], result=scan
        ):
            (poses if message_topic == topic else logged).append(message)
    pose_type = next(t["type"] for t in info["topics"] if t["topic"] == topic)
    stamped = pose_type.endswith("PoseStamped")
    pairs, lone_poses, lone_answers = _pairs(poses, logged, stamped)
    differences = 0
    for pose, old in pairs:
        new = pose_error_from_message(evaluator, pose)
        problem = _difference(old, new, args.tolerance)
        if problem:
            differences += 1
            if differences <= 20:
                where = (
                    f"stamp {pose.header.stamp.sec}.{pose.header.stamp.nanosec:09d} "
                    if stamped
                    else ""
                )
                print(
                    f"pose {where}({new.x:.6g} m, {new.y:.6g} m, "
                    f"{math.degrees(new.phi):.6g} deg): {problem}"
                )
    print(
        f"verified {len(pairs)} poses against {source} ({method}): {differences} differ "
        f"(relative tolerance {args.tolerance:g})"
    )
    unchecked = {
        "commanded poses without a logged answer": lone_poses,
        "answers without a logged commanded pose": lone_answers,
        "messages whose bytes do not deserialize (skipped)": scan.undecodable,
        "messages on channels the log never defines": scan.orphans,
        "damaged chunks skipped": scan.scan.damaged_chunks,
    }
    missing = {what: count for what, count in unchecked.items() if count}
    if missing:
        print(
            "parerr: not everything was checked: "
            + ", ".join(f"{count} {what}" for what, count in missing.items()),
            file=sys.stderr,
        )
    return 1 if differences or missing else 0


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
