"""The node's hot path: each commanded pose in, exactly one ``PoseError`` out, logged.

Poses arrive as serialized bytes (a raw subscription) and replies leave as bytes (see
:mod:`.cdr`): at 1 kHz, building message objects costs more than the analysis. The bytes that
are published are the bytes that are logged. The log writer only queues them (its own thread
writes the file), so a slow or failing disk never holds up a reply.

Drops: the subscription keeps the last ``qos_depth`` poses; when the node falls that far
behind, the middleware overwrites the oldest. Each received pose carries its publisher's
sequence number, so a gap is a pose that never reached the node: it is counted (per publisher,
:class:`.SequenceGaps`, on every distribution) and reported on ``/diagnostics``, instead of
vanishing in silence. Every pose that does reach
the node is answered, so the answers plus the drops account for every commanded pose, and the
queue (hence the latency) stays bounded by ``qos_depth``.

Bounds: a commanded pose over :data:`.cdr.MAX_POSE_MESSAGE_BYTES` (4 KiB), a ``frame_id`` over
:data:`.cdr.MAX_FRAME_ID_BYTES` (256 bytes) or bytes that are not the type's CDR are answered
``STATUS_INVALID`` with the reason, the reply's header keeping the stamp with an empty
``frame_id``; the log gets a small well-formed stand-in (that stamp, NaN values) instead of the
bytes, so a hostile publisher can neither grow the log nor make it unreadable. A Pose2D
``theta`` beyond 2 pi is answered as the angle it is, with a WARN (at most every 10 s): it is
likely in degrees; beyond :data:`.conversions.MAX_ANGLE` (or not finite) it is INVALID.
"""

from __future__ import annotations

import math
import time

from geometry_msgs.msg import Pose2D, PoseStamped
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node

from parerr_msgs.msg import PoseError

from ..accuracy import SinglePoseEvaluator
from . import cdr
from .conversions import (
    PLAUSIBLE_ANGLE,
    angle_problems,
    evaluate_commanded,
    yaw_from_quaternion,
)
from .diagnostics import DiagnosticsState
from .parameters import NodeSettings
from .raw_stream import SequenceGaps, answer_queued

RCLError = rclpy_implementation.RCLError

POSE_TYPES = {"PoseStamped": PoseStamped, "Pose2D": Pose2D}

#: What is logged for a PoseStamped refused unread: NaN position, identity orientation.
STAND_IN = (math.nan, math.nan, math.nan, 0.0, 0.0, 0.0, 1.0)

#: Most poses answered in one executor callback; then timers and services get their turn.
MAX_BURST = 256


class PoseStream:
    """Subscribes the commanded poses and publishes one ``PoseError`` for each."""

    def __init__(
        self,
        node: Node,
        settings: NodeSettings,
        evaluator: SinglePoseEvaluator,
        diagnostics: DiagnosticsState,
        log=None,
    ) -> None:
        self._clock = node.get_clock()
        self._logger = node.get_logger()
        self._evaluator = evaluator
        self._diagnostics = diagnostics
        self._log = log
        self._stamped = settings.pose_type == "PoseStamped"
        self.pose_class = POSE_TYPES[settings.pose_type]
        self.publisher = node.create_publisher(PoseError, "~/pose_error", settings.qos_depth)
        self.subscription = node.create_subscription(
            self.pose_class, settings.pose_topic, self._on_pose, settings.qos_depth, raw=True
        )
        self._pose_topic = self.subscription.topic_name
        self._error_topic = self.publisher.topic_name
        self._gaps = SequenceGaps()

    def set_log(self, log) -> None:
        """Log to ``log`` from now on (None: stop logging)."""
        self._log = log

    def _on_pose(self, raw: bytes, info: dict) -> None:
        self._answer(raw, info)
        # Poses that queued up meanwhile are taken here, not through another executor round:
        # one round costs more than answering a pose, so under load the node answers bursts
        # at a higher rate and catches up instead of falling further behind.
        answer_queued(self.subscription, self.pose_class, self._answer, MAX_BURST - 1)

    def _answer(self, raw: bytes, info: dict) -> None:
        started = time.perf_counter()
        header, x, y, phi, reason, logged = self._read(raw)
        result = evaluate_commanded(self._evaluator, x, y, phi, reason)
        reply = cdr.encode_pose_error(header, result, time.perf_counter() - started)
        try:
            self.publisher.publish(reply)
        except RCLError:
            # The middleware refused the reply (its queue to a reader that does not keep up is
            # full): the pose is counted as dropped, the node goes on.
            self._diagnostics.add_dropped(1)
        log = self._log
        if log is not None:
            now_ns = time.time_ns()
            received_ns = info.get("received_timestamp") or now_ns
            log.write_serialized(
                self._pose_topic, logged, received_ns, info.get("source_timestamp") or received_ns
            )
            log.write_serialized(self._error_topic, reply, now_ns, now_ns)
        self._diagnostics.update(result)
        missing = self._gaps.missing(info)
        if missing:
            self._diagnostics.add_dropped(missing)

    def _read(self, raw: bytes) -> tuple[bytes, float, float, float, str, bytes]:
        """Header bytes, x, y, phi, why the pose is unusable ("" when it is usable) and the
        bytes to log: the message itself, or for one refused unread (oversized, malformed) a
        small well-formed stand-in with its stamp and NaN values, so that the log stays small
        and every logged message stays readable."""
        if len(raw) > cdr.MAX_POSE_MESSAGE_BYTES:
            return self._refused(
                raw,
                f"commanded pose message is {len(raw)} bytes, more than the "
                f"{cdr.MAX_POSE_MESSAGE_BYTES} accepted",
            )
        try:
            if self._stamped:
                header, (x, y, _, qx, qy, qz, qw) = cdr.read_pose_stamped(raw)
                frame_id_bytes = len(header) - 13  # stamp, length, the NUL
                if frame_id_bytes > cdr.MAX_FRAME_ID_BYTES:
                    return self._refused(
                        raw,
                        f"header.frame_id is {frame_id_bytes} bytes, more than the "
                        f"{cdr.MAX_FRAME_ID_BYTES} accepted",
                    )
                phi, reason = yaw_from_quaternion(qx, qy, qz, qw)
                return header, x, y, phi, reason, raw
            x, y, phi = cdr.read_pose2d(raw)
        except cdr.CdrError as error:
            return self._refused(raw, f"malformed commanded pose: {error}")
        header = self._receive_time_header()
        if abs(phi) > PLAUSIBLE_ANGLE:  # rare: the check costs nothing for the others
            refusal, warning = angle_problems("Pose2D theta", phi)
            if refusal:
                return header, x, y, math.nan, refusal, raw
            self._logger.warning(
                f"{warning}; answered as that angle (this warning repeats at most every 10 s)",
                throttle_duration_sec=10.0,
            )
        return header, x, y, phi, "", raw

    def _refused(self, raw: bytes, reason: str) -> tuple[bytes, float, float, float, str, bytes]:
        nan = math.nan
        if self._stamped:
            header = cdr.stamp_only_header(raw)
            return header, nan, nan, nan, reason, cdr.encode_pose_stamped(header, STAND_IN)
        return self._receive_time_header(), nan, nan, nan, reason, cdr.encode_pose2d(nan, nan, nan)

    def _receive_time_header(self) -> bytes:
        # Pose2D has no header: the reply is stamped with the receive time.
        sec, nanosec = divmod(self._clock.now().nanoseconds, 1_000_000_000)
        return cdr.header_bytes(sec, nanosec)
