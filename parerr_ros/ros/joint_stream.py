"""Joint readings in, exactly one ``PoseError`` out per ``sensor_msgs/JointState``, logged.

A stage controller has its joint commands and encoder readings, often no Cartesian pose. With
``joint_state_topic`` set, the node subscribes it and answers each ``JointState`` on
``~/joint_pose_error`` (private, beside ``~/pose_error``: a consumer of one stream never gets
the other's answers, and a log's ``~/pose_error`` keeps meaning "answers to commanded poses"):

1. the readings of ``joint_names`` (three names, in leg order) are taken from the message by
   name (a JointState may name more joints, in any order);
2. a missing name, a duplicated one, or a name without a position is ``STATUS_INVALID``; a NaN
   or infinite reading ``STATUS_INVALID``; a reading outside its joint's limits
   ``STATUS_UNREACHABLE``; each with a ``status_detail`` naming the joint;
3. the direct kinematics (:class:`~parerr_ros.accuracy.joint_readings.JointPoseSolver`)
   gives the pose, starting from the last message's pose, or from the design's home pose for
   the first message and after a failure; readings with no pose in the design's assembly and
   working modes are ``STATUS_NO_CONVERGENCE``;
4. that pose's local maximum errors are computed as for a commanded pose; the reply carries the
   computed pose in ``x``, ``y``, ``phi``, the readings in ``nominal_joints`` (also when the
   status is not OK: NaN where a reading is missing) and the JointState's header as it came.

The same guarantees as the pose stream (:mod:`.pose_stream`): every message that reaches the
node is answered once; sequence gaps are counted as dropped on ``/diagnostics``; the
JointState bytes and the reply bytes go to the MCAP log, whose writer never blocks.
"""

from __future__ import annotations

import math
import struct
import time

import numpy as np
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from sensor_msgs.msg import JointState

from parerr_msgs.msg import PoseError

from ..accuracy import MethodUsed, PoseResult, SinglePoseEvaluator, Status
from ..accuracy.joint_readings import (
    NO_POSE_TEXT,
    JointPoseSolver,
    check_joint_readings,
    joint_reading_text,
)
from . import cdr
from .diagnostics import DiagnosticsState
from .joint_cdr import read_joint_state
from .parameters import ConfigError
from .raw_stream import SequenceGaps, answer_queued

RCLError = rclpy_implementation.RCLError

#: The answers' topic, private to the node.
JOINT_POSE_ERROR_TOPIC = "~/joint_pose_error"

#: Most messages answered in one executor callback (as the pose stream).
MAX_BURST = 256


def readings_by_name(
    joint_names: tuple[str, ...], names: list[str], positions: tuple[float, ...]
) -> tuple[np.ndarray, str]:
    """The readings of ``joint_names`` (3,) from a JointState's names and positions, and why
    they cannot be used ("" when they can); NaN where a reading is missing."""
    index: dict[str, int] = {}
    repeated = []
    for i, name in enumerate(names):
        if name in index:
            repeated.append(name)
        index.setdefault(name, i)
    q = np.full(3, np.nan)
    missing, without_position = [], []
    for leg, name in enumerate(joint_names):
        i = index.get(name)
        if i is None:
            missing.append(name)
        elif i >= len(positions):
            without_position.append(name)
        else:
            q[leg] = positions[i]
    problems = []
    if missing:
        listed = ", ".join(repr(n) for n in names[:10]) or "none"
        problems.append(
            f"joint_names {', '.join(map(repr, missing))} missing from the JointState "
            f"(it names {listed}{', ...' if len(names) > 10 else ''})"
        )
    if without_position:
        problems.append(
            f"JointState has {len(names)} names but {len(positions)} positions: no position "
            f"for {', '.join(map(repr, without_position))}"
        )
    duplicated = sorted(set(repeated) & set(joint_names))
    if duplicated:
        problems.append(f"JointState names {', '.join(map(repr, duplicated))} more than once")
    return q, "; ".join(problems)


#: Largest serialized JointState accepted [bytes]: three joints' names and values take well
#: under 1 KiB; 64 KiB leaves room for a whole machine's joints in one message.
MAX_JOINT_STATE_BYTES = 65_536


def joint_state_refusal(raw: bytes) -> str:
    """Why a serialized JointState is refused unread ("" when it is read): larger than
    :data:`MAX_JOINT_STATE_BYTES`, or a ``frame_id`` over :data:`.cdr.MAX_FRAME_ID_BYTES`."""
    if len(raw) > MAX_JOINT_STATE_BYTES:
        return (
            f"JointState message is {len(raw)} bytes, more than the "
            f"{MAX_JOINT_STATE_BYTES} accepted"
        )
    try:
        (frame_length,) = struct.unpack_from("<I", raw, 12)
    except struct.error:
        return ""  # too short for a header: the reader names it malformed
    if frame_length - 1 > cdr.MAX_FRAME_ID_BYTES:
        return (
            f"header.frame_id is {frame_length - 1} bytes, more than the "
            f"{cdr.MAX_FRAME_ID_BYTES} accepted"
        )
    return ""


def joint_state_stand_in(raw: bytes) -> bytes:
    """What the log gets for a refused JointState: a small well-formed one with its stamp, an
    empty frame_id and no joints (the log stays small and every message stays readable)."""
    header = cdr.stamp_only_header(raw)
    padding = bytes((-len(header)) % 4)
    return b"\x00\x01\x00\x00" + header + padding + struct.pack("<4I", 0, 0, 0, 0)


def reading_failure(q: np.ndarray, status: Status, reason: str, method: str) -> PoseResult:
    """The answer to readings that give no pose: NaN pose and errors, the readings kept."""
    nan3 = (math.nan, math.nan, math.nan)
    return PoseResult(
        x=math.nan,
        y=math.nan,
        phi=math.nan,
        status=status,
        status_detail=reason,
        method=method,
        position_method=MethodUsed.NONE,
        orientation_method=MethodUsed.NONE,
        max_position_error=math.nan,
        max_orientation_error=math.nan,
        nominal_joints=tuple(float(v) for v in q),
        position_worst_joint_errors=nan3,
        orientation_worst_joint_errors=nan3,
        min_singularity_measure=math.nan,
    )


class JointStream:
    """Subscribes ``JointState`` readings and publishes one ``PoseError`` for each.

    Raises:
        ConfigError: the design's home pose is unreachable or singular (no assembly mode).
    """

    def __init__(
        self,
        node: Node,
        topic: str,
        joint_names: tuple[str, str, str],
        qos_depth: int,
        evaluator: SinglePoseEvaluator,
        diagnostics: DiagnosticsState,
        log=None,
    ) -> None:
        self._clock = node.get_clock()
        self._evaluator = evaluator
        self._design = evaluator.design
        try:
            self._solver = JointPoseSolver(evaluator.design)
        except ValueError as error:  # the design's home pose names no assembly mode
            raise ConfigError(f"joint_state_topic: {error}") from error
        self._joint_names = tuple(joint_names)
        self._diagnostics = diagnostics
        self._log = log
        self._last_pose: np.ndarray | None = None
        self._gaps = SequenceGaps()
        self.publisher = node.create_publisher(PoseError, JOINT_POSE_ERROR_TOPIC, qos_depth)
        self.subscription = node.create_subscription(
            JointState, topic, self._on_joint_state, qos_depth, raw=True
        )
        self._joint_topic = self.subscription.topic_name
        self._error_topic = self.publisher.topic_name

    @property
    def home_pose(self) -> np.ndarray:
        """The pose the first solve starts from (see :class:`JointPoseSolver`)."""
        return self._solver.home_pose

    def set_log(self, log) -> None:
        """Log to ``log`` from now on (None: stop logging)."""
        self._log = log

    def _on_joint_state(self, raw: bytes, info: dict) -> None:
        self._answer(raw, info)
        answer_queued(self.subscription, JointState, self._answer, MAX_BURST - 1)

    def _answer(self, raw: bytes, info: dict) -> None:
        started = time.perf_counter()
        header, result = self._result(raw)
        reply = cdr.encode_pose_error(header, result, time.perf_counter() - started)
        try:
            self.publisher.publish(reply)
        except RCLError:  # the middleware refused the reply: counted, the node goes on
            self._diagnostics.add_dropped(1)
        log = self._log
        if log is not None:
            now_ns = time.time_ns()
            received_ns = info.get("received_timestamp") or now_ns
            logged = raw if not joint_state_refusal(raw) else joint_state_stand_in(raw)
            log.write_serialized(
                self._joint_topic, logged, received_ns, info.get("source_timestamp") or received_ns
            )
            log.write_serialized(self._error_topic, reply, now_ns, now_ns)
        self._diagnostics.update(result)
        missing = self._gaps.missing(info)
        if missing:
            self._diagnostics.add_dropped(missing)

    def _result(self, raw: bytes) -> tuple[bytes, PoseResult]:
        """The reply's header bytes and the result for one serialized JointState."""
        method = self._evaluator.method
        refusal = joint_state_refusal(raw)
        if refusal:  # refused unread: the stamp echoed with an empty frame_id
            return cdr.stamp_only_header(raw), reading_failure(
                np.full(3, np.nan), Status.INVALID, refusal, method
            )
        try:
            header, names, positions = read_joint_state(raw)
        except cdr.CdrError as error:
            sec, nanosec = divmod(self._clock.now().nanoseconds, 1_000_000_000)
            reason = f"malformed JointState: {error}"
            return cdr.header_bytes(sec, nanosec), reading_failure(
                np.full(3, np.nan), Status.INVALID, reason, method
            )
        q, reason = readings_by_name(self._joint_names, names, positions)
        if reason:
            return header, reading_failure(q, Status.INVALID, reason, method)
        status, leg = check_joint_readings(self._design, q)
        if status != Status.OK:
            leg = int(leg)
            text = joint_reading_text(self._design, int(status), leg, float(q[leg]))
            reason = f"{text} ({self._joint_names[leg]!r})"
            return header, reading_failure(q, Status(int(status)), reason, method)
        pose, found = self._solver.solve_one(q, self._last_pose)
        if not found:
            self._last_pose = None  # the next message starts from the home pose
            return header, reading_failure(q, Status.NO_CONVERGENCE, NO_POSE_TEXT, method)
        self._last_pose = pose
        x, y, phi = pose.tolist()
        return header, self._evaluator.evaluate(x, y, phi)
