"""The hot path's hand-written CDR against rclpy's own serialization (the independent check)."""

import math
import random

import pytest
from geometry_msgs.msg import Pose2D, PoseStamped
from rclpy.serialization import deserialize_message, serialize_message

from parerr_msgs.msg import PoseError
from parerr_ros.accuracy import MethodUsed, PoseResult, Status
from parerr_ros.ros import cdr
from parerr_ros.ros.conversions import fill_pose_error

FRAMES = ["", "s", "st", "sta", "stag", "stage", "stage_frame_long_name", "ü/ß"]


def random_pose_stamped(rng: random.Random, frame_id: str) -> PoseStamped:
    message = PoseStamped()
    message.header.stamp.sec = rng.randint(-(2**31), 2**31 - 1)
    message.header.stamp.nanosec = rng.randint(0, 999_999_999)
    message.header.frame_id = frame_id
    position, orientation = message.pose.position, message.pose.orientation
    position.x, position.y, position.z = (rng.uniform(-1, 1) for _ in range(3))
    orientation.x, orientation.y, orientation.z, orientation.w = (
        rng.uniform(-1, 1) for _ in range(4)
    )
    return message


@pytest.mark.parametrize("frame_id", FRAMES)
def test_read_pose_stamped_matches_rclpy(frame_id):
    rng = random.Random(len(frame_id))
    for _ in range(20):
        message = random_pose_stamped(rng, frame_id)
        header, values = cdr.read_pose_stamped(serialize_message(message))
        p, q = message.pose.position, message.pose.orientation
        assert values == (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
        assert header == cdr.header_bytes(
            message.header.stamp.sec, message.header.stamp.nanosec, frame_id
        )


def test_read_pose2d_matches_rclpy():
    message = Pose2D(x=0.125, y=-3e-7, theta=math.pi)
    assert cdr.read_pose2d(serialize_message(message)) == (0.125, -3e-7, math.pi)


def test_truncated_or_foreign_bytes_are_refused():
    raw = serialize_message(random_pose_stamped(random.Random(1), "stage"))
    with pytest.raises(cdr.CdrError):
        cdr.read_pose_stamped(raw[:30])
    with pytest.raises(cdr.CdrError):
        cdr.read_pose_stamped(b"\x00\x00" + raw[2:])  # big-endian encapsulation
    with pytest.raises(cdr.CdrError):
        cdr.read_pose2d(b"")


def random_result(rng: random.Random, nan: bool = False) -> PoseResult:
    def value():
        return math.nan if nan else rng.choice([rng.uniform(-1, 1), 1e-300, -0.0, 1e300])

    def text():
        return "".join(rng.choice("ab µ°") for _ in range(rng.randint(0, 9)))

    return PoseResult(
        x=value(),
        y=value(),
        phi=value(),
        status=rng.choice(list(Status)),
        status_detail=text(),
        method=text(),
        position_method=rng.choice(list(MethodUsed)),
        orientation_method=rng.choice(list(MethodUsed)),
        max_position_error=value(),
        max_orientation_error=value(),
        nominal_joints=(value(), value(), value()),
        position_worst_joint_errors=(value(), value(), value()),
        orientation_worst_joint_errors=(value(), value(), value()),
        min_singularity_measure=value(),
    )


@pytest.mark.parametrize("frame_id", FRAMES)
def test_encoded_pose_error_is_what_rclpy_serializes(frame_id):
    rng = random.Random(frame_id)
    for _ in range(20):
        result = random_result(rng)
        sec, nanosec = rng.randint(0, 2**31 - 1), rng.randint(0, 999_999_999)
        raw = cdr.encode_pose_error(cdr.header_bytes(sec, nanosec, frame_id), result, 1.5e-5)
        expected = fill_pose_error(PoseError(), result)
        expected.header.stamp.sec, expected.header.stamp.nanosec = sec, nanosec
        expected.header.frame_id = frame_id
        expected.computation_time = 1.5e-5
        # Same length, same message back; the bytes may differ only in alignment padding,
        # whose content CDR leaves unspecified (Fast CDR does not zero it).
        assert len(raw) == len(serialize_message(expected))
        assert deserialize_message(raw, PoseError) == expected


def test_encoded_nan_values_stay_nan():
    result = random_result(random.Random(7), nan=True)
    decoded = deserialize_message(
        cdr.encode_pose_error(cdr.header_bytes(1, 2, "stage"), result, 0.0), PoseError
    )
    assert math.isnan(decoded.max_position_error) and math.isnan(decoded.phi)
    assert all(math.isnan(v) for v in decoded.orientation_worst_joint_errors)
    assert decoded.status == int(result.status) and decoded.method == result.method
