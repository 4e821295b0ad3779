"""Issue 24's node hardening, in-process parts: sequence gaps without a publisher identity
(rclpy 7.1, Jazzy) and with one (rclpy 9, Kilted)."""

from __future__ import annotations

import math
import random

import pytest

from parerr_ros.ros.raw_stream import SequenceGaps


def _info(sequence: int, gid: bytes | None = None) -> dict:
    """A message info as rclpy gives it: Jazzy has no ``publisher_gid`` key at all."""
    info = {"source_timestamp": 1, "received_timestamp": 2, "publication_sequence_number": sequence}
    if gid is not None:
        info["publisher_gid"] = {"implementation_identifier": "rmw_fastrtps_cpp", "data": gid}
    return info


def _stream(kept: list[int], gid=None) -> list[dict]:
    return [_info(sequence, gid) for sequence in kept]


def _count(gaps: SequenceGaps, infos: list[dict]) -> int:
    return sum(gaps.missing(info) for info in infos)


def _kept(n: int, lost: set[int]) -> list[int]:
    return [sequence for sequence in range(1, n + 1) if sequence not in lost]


@pytest.mark.parametrize("with_gid", [False, True])
def test_one_publisher_gaps_are_counted_with_or_without_its_gid(with_gid):
    rng = random.Random(7)
    lost = set(rng.sample(range(2, 1000), 137))  # never the first or the last
    gaps = SequenceGaps()
    assert _count(gaps, _stream(_kept(1000, lost), b"A" * 16 if with_gid else None)) == 137


def test_publishers_with_gids_are_counted_apart_in_any_interleaving():
    rng = random.Random(3)
    streams, truth = [], 0
    for name in b"ABCDE":
        lost = set(rng.sample(range(2, 500), rng.randrange(0, 60)))
        truth += len(lost)
        streams.append(_stream(_kept(500, lost), bytes([name]) * 16))
    merged = []
    while any(streams):  # random merge, each publisher's order kept
        stream = rng.choice([s for s in streams if s])
        merged.append(stream.pop(0))
    assert _count(SequenceGaps(), merged) == truth


def test_publishers_without_gids_at_one_rate_are_told_apart():
    """Jazzy: three publishers at the same rate, interleaved in turn, one losing a burst of 40
    and another 5 single messages; no false gap from the interleaving itself."""
    lost = {"a": set(range(100, 140)), "b": {10, 20, 30, 40, 50}, "c": set()}
    kept = {name: _kept(300, lost[name]) for name in lost}
    merged = []
    for round_ in range(300):
        for name in lost:
            merged += [_info(s) for s in kept[name] if s == round_ + 1]
    assert _count(SequenceGaps(), merged) == 45
    # Interleaving alone, no loss: nothing counted.
    assert _count(SequenceGaps(), [_info(1 + i // 3) for i in range(900)]) == 0


@pytest.mark.parametrize("frame_id", ["", "s", "stage", "ü/ß" * 9])
def test_stand_ins_are_what_rclpy_deserializes(frame_id):
    """The bounded stand-ins the pose stream logs for a refused message: well-formed CDR."""
    from geometry_msgs.msg import Pose2D, PoseStamped
    from rclpy.serialization import deserialize_message, serialize_message

    from parerr_ros.ros import cdr

    original = PoseStamped()
    original.header.stamp.sec, original.header.stamp.nanosec = -7, 123_456_789
    original.header.frame_id = frame_id
    header = cdr.stamp_only_header(serialize_message(original))
    assert header == cdr.header_bytes(-7, 123_456_789)
    values = (0.25, -0.5, 1.5, 0.0, 0.6, 0.0, 0.8)
    decoded = deserialize_message(cdr.encode_pose_stamped(header, values), PoseStamped)
    assert (decoded.header.stamp.sec, decoded.header.stamp.nanosec) == (-7, 123_456_789)
    assert decoded.header.frame_id == ""
    p, q = decoded.pose.position, decoded.pose.orientation
    assert (p.x, p.y, p.z, q.x, q.y, q.z, q.w) == values
    with_frame = cdr.header_bytes(1, 2, frame_id)
    decoded = deserialize_message(cdr.encode_pose_stamped(with_frame, values), PoseStamped)
    assert decoded.header.frame_id == frame_id and decoded.pose.orientation.w == 0.8
    decoded = deserialize_message(cdr.encode_pose2d(0.1, -0.2, 3.0), Pose2D)
    assert (decoded.x, decoded.y, decoded.theta) == (0.1, -0.2, 3.0)
    assert cdr.stamp_only_header(b"\x00\x01\x00\x00\x01") == cdr.header_bytes(0, 0)


def test_angle_problems_refuse_non_angles_and_warn_beyond_two_pi():
    from parerr_ros.ros.conversions import angle_problems

    assert angle_problems("phi", 3.0) == ("", "")
    assert angle_problems("phi", -2 * math.pi) == ("", "")  # a whole turn is plausible
    refusal, warning = angle_problems("phi", 30.0)
    assert refusal == "" and "phi = 30 rad is beyond 2 pi" in warning and "0.523599 rad" in warning
    for value in (1e308, -2e6, math.inf, math.nan):
        refusal, warning = angle_problems("phi", value)
        assert refusal.startswith("phi") and warning == "", value
