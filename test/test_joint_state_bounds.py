"""JointState bounds on the live topic: oversized messages and frame_ids are refused unread
(answered INVALID), and the log gets a small well-formed stand-in with the stamp."""

from __future__ import annotations

import pytest

pytest.importorskip("rclpy")

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from parerr_ros.ros import cdr  # noqa: E402
from parerr_ros.ros.joint_stream import (  # noqa: E402
    MAX_JOINT_STATE_BYTES,
    joint_state_refusal,
    joint_state_stand_in,
)


def _message(frame_id="stage", joints=3):
    message = JointState()
    message.header.stamp.sec, message.header.stamp.nanosec = 1234, 5678
    message.header.frame_id = frame_id
    message.name = [f"joint{i}" for i in range(joints)]
    message.position = [0.1 * i for i in range(joints)]
    return serialize_message(message)


def test_an_ordinary_joint_state_is_read():
    assert joint_state_refusal(_message()) == ""
    assert joint_state_refusal(_message(frame_id="f" * cdr.MAX_FRAME_ID_BYTES)) == ""


def test_a_long_frame_id_is_refused():
    reason = joint_state_refusal(_message(frame_id="f" * (cdr.MAX_FRAME_ID_BYTES + 1)))
    assert "frame_id" in reason and str(cdr.MAX_FRAME_ID_BYTES) in reason


def test_an_oversized_message_is_refused():
    raw = _message(joints=6000)
    assert len(raw) > MAX_JOINT_STATE_BYTES
    assert str(MAX_JOINT_STATE_BYTES) in joint_state_refusal(raw)


@pytest.mark.parametrize("raw", [_message(frame_id="f" * 100_000), _message(joints=6000)])
def test_the_logged_stand_in_is_small_readable_and_keeps_the_stamp(raw):
    stand_in = joint_state_stand_in(raw)
    assert len(stand_in) < 64
    decoded = deserialize_message(stand_in, JointState)
    assert (decoded.header.stamp.sec, decoded.header.stamp.nanosec) == (1234, 5678)
    assert decoded.header.frame_id == "" and list(decoded.name) == []
