"""Property-based tests of the message conversions (hypothesis; issue #9): the yaw of a
quaternion and angle wrapping (ros/conversions.py), and the hot path's hand-written CDR
(ros/cdr.py) against rclpy's own serialization."""

import math

import pytest
from geometry_msgs.msg import PoseStamped
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message

from parerr_msgs.msg import PoseError
from parerr_ros.accuracy import MethodUsed, PoseResult, Status
from parerr_ros.ros import cdr
from parerr_ros.ros.conversions import fill_pose_error, wrap_angle, yaw_from_quaternion

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
finite = st.floats(allow_nan=False, allow_infinity=False)
anything = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, 5e-324, -0.0, math.pi, -math.pi]),
)


def _in_range(angle: float) -> bool:
    return -math.pi < angle <= math.pi


@SETTINGS
@given(angle=finite)
def test_wrapped_angles_are_in_range_and_the_same_direction(angle):
    wrapped = wrap_angle(angle)
    assert _in_range(wrapped)
    if _in_range(angle):
        assert wrapped == angle  # unchanged, bit for bit
    if abs(angle) < 1e6:
        assert math.cos(wrapped) == pytest.approx(math.cos(angle), abs=1e-9)
        assert math.sin(wrapped) == pytest.approx(math.sin(angle), abs=1e-9)


@settings(max_examples=20, deadline=None)
@given(angle=st.sampled_from([math.inf, -math.inf, math.nan]))
def test_wrap_angle_of_a_non_finite_angle_is_nan(angle):
    assert math.isnan(wrap_angle(angle))


@SETTINGS
@given(yaw=st.floats(-100.0, 100.0), sign=st.sampled_from([1.0, -1.0]))
def test_yaw_of_a_z_rotation_and_of_its_negated_quaternion(yaw, sign):
    z, w = sign * math.sin(yaw / 2), sign * math.cos(yaw / 2)
    phi, reason = yaw_from_quaternion(0.0, 0.0, z, w)
    negated, reason_negated = yaw_from_quaternion(-0.0, -0.0, -z, -w)
    assert reason == reason_negated == ""
    assert _in_range(phi) and _in_range(negated)
    # The same rotation: the same angle (to rounding; +-pi are the same angle).
    assert math.cos(phi - negated) == pytest.approx(1.0, abs=1e-12)
    assert math.cos(phi - yaw) == pytest.approx(1.0, abs=1e-9)
    if abs(abs(phi) - math.pi) > 1e-9:
        assert phi == pytest.approx(negated, abs=1e-12)


@SETTINGS
@given(x=anything, y=anything, z=anything, w=anything)
def test_any_quaternion_gets_a_yaw_or_a_reason(x, y, z, w):
    phi, reason = yaw_from_quaternion(x, y, z, w)
    if reason:
        assert math.isnan(phi)
    else:
        assert _in_range(phi)


# ------------------------------------------------------------------------------ CDR

texts = st.text(max_size=40)  # any unicode, NUL excluded below (not representable in CDR)
frame_ids = texts.filter(lambda s: "\x00" not in s)
three = st.tuples(anything, anything, anything)


@st.composite
def results(draw) -> PoseResult:
    return PoseResult(
        x=draw(anything),
        y=draw(anything),
        phi=draw(anything),
        status=draw(st.sampled_from(list(Status))),
        status_detail=draw(frame_ids),
        method=draw(frame_ids),
        position_method=draw(st.sampled_from(list(MethodUsed))),
        orientation_method=draw(st.sampled_from(list(MethodUsed))),
        max_position_error=draw(anything),
        max_orientation_error=draw(anything),
        nominal_joints=draw(three),
        position_worst_joint_errors=draw(three),
        orientation_worst_joint_errors=draw(three),
        min_singularity_measure=draw(anything),
    )


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


@SETTINGS
@given(
    result=results(),
    sec=st.integers(-(2**31), 2**31 - 1),
    nanosec=st.integers(0, 2**32 - 1),
    frame_id=frame_ids,
    elapsed=anything,
)
def test_encoded_pose_error_round_trips_through_rclpy(result, sec, nanosec, frame_id, elapsed):
    raw = cdr.encode_pose_error(cdr.header_bytes(sec, nanosec, frame_id), result, elapsed)
    decoded = deserialize_message(raw, PoseError)
    expected = fill_pose_error(PoseError(), result)
    assert (decoded.header.stamp.sec, decoded.header.stamp.nanosec) == (sec, nanosec)
    assert decoded.header.frame_id == frame_id
    assert _same(decoded.computation_time, elapsed)
    for name in ("x", "y", "phi", "max_position_error", "max_orientation_error"):
        assert _same(getattr(decoded, name), getattr(expected, name)), name
    for name in (
        "nominal_joints",
        "position_worst_joint_errors",
        "orientation_worst_joint_errors",
    ):
        assert all(map(_same, getattr(decoded, name), getattr(expected, name))), name
    assert _same(decoded.min_singularity_measure, expected.min_singularity_measure)
    for name in ("status", "status_detail", "method", "position_method", "orientation_method"):
        assert getattr(decoded, name) == getattr(expected, name), name
    expected.header.stamp.sec, expected.header.stamp.nanosec = sec, nanosec
    expected.header.frame_id = frame_id
    expected.computation_time = elapsed
    assert len(raw) == len(serialize_message(expected))  # padding aside, the same bytes


@SETTINGS
@given(
    sec=st.integers(-(2**31), 2**31 - 1),
    nanosec=st.integers(0, 2**32 - 1),
    frame_id=frame_ids,
    values=st.tuples(*[anything] * 7),
)
def test_read_pose_stamped_matches_rclpy(sec, nanosec, frame_id, values):
    message = PoseStamped()
    message.header.stamp.sec, message.header.stamp.nanosec = sec, nanosec
    message.header.frame_id = frame_id
    position, orientation = message.pose.position, message.pose.orientation
    position.x, position.y, position.z = values[:3]
    orientation.x, orientation.y, orientation.z, orientation.w = values[3:]
    header, read = cdr.read_pose_stamped(serialize_message(message))
    assert all(map(_same, read, values))
    assert header == cdr.header_bytes(sec, nanosec, frame_id)
