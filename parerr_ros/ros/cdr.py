"""The node's hot path in CDR bytes: read commanded poses, write ``PoseError`` replies.

At 1 kHz and more, turning every message into Python objects and back costs more than the
analysis itself. The node therefore takes the commanded pose as serialized bytes, reads the
few fields it needs with :mod:`struct`, and writes the reply's bytes directly; the same bytes
are published (rclpy's ``publish(bytes)``) and logged, with no second serialization.

Encoding: ROS 2 CDR as rmw_fastrtps writes it (XCDR1, little endian): a 4-byte encapsulation
header ``00 01 00 00``, then the fields in definition order, each aligned to its own size
relative to the first byte after the encapsulation; strings are a uint32 length counting the
terminating NUL, the bytes and the NUL; fixed-size arrays are their elements. The tests check
every function here against ``rclpy.serialization`` on random messages.
"""

from __future__ import annotations

import struct

_ENCAPSULATION_LE = b"\x00\x01\x00\x00"
_UINT32 = struct.Struct("<I")
_POSE_FIELDS = struct.Struct("<7d")  # position x, y, z; orientation x, y, z, w
_POSE2D_FIELDS = struct.Struct("<3d")
_ERROR_VALUES = struct.Struct("<5dB")  # x, y, phi, max position, max orientation; status
_ERROR_TAIL = struct.Struct("<11d")  # three float64[3], min singularity measure, time
_STAMP = struct.Struct("<iI")

#: Longest ``header.frame_id`` of a commanded pose accepted [bytes, UTF-8, without the NUL]: a
#: frame name is a few words; longer is refused as INVALID, so no oversized bytes are echoed
#: into the reply or the log.
MAX_FRAME_ID_BYTES = 256
#: Largest serialized commanded pose accepted [bytes]: a PoseStamped with the longest frame_id
#: is ~330 bytes, a Pose2D 28.
MAX_POSE_MESSAGE_BYTES = 4096


class CdrError(ValueError):
    """Bytes that are not a little-endian CDR message of the expected type."""


def _check_encapsulation(raw: bytes) -> None:
    if raw[:2] != b"\x00\x01":
        raise CdrError(f"not little-endian CDR (encapsulation {raw[:4].hex()})")


def _align(offset: int, size: int) -> int:
    return (offset + size - 1) & -size


def read_pose_stamped(raw: bytes) -> tuple[bytes, tuple[float, ...]]:
    """The header bytes and the 7 pose values of a serialized ``geometry_msgs/PoseStamped``.

    Returns:
        ``(header, (x, y, z, qx, qy, qz, qw))``: ``header`` is the serialized
        ``std_msgs/Header`` (stamp and frame_id, CDR payload bytes), which starts every message
        that has one, so it can be copied as is into the reply.
    """
    _check_encapsulation(raw)
    try:
        (frame_length,) = _UINT32.unpack_from(raw, 12)
        header_end = 12 + frame_length  # payload offset after frame_id's NUL
        values = _POSE_FIELDS.unpack_from(raw, 4 + _align(header_end, 8))
    except struct.error as error:
        raise CdrError(f"truncated PoseStamped ({len(raw)} bytes)") from error
    return raw[4 : 4 + header_end], values


def read_pose2d(raw: bytes) -> tuple[float, float, float]:
    """``(x, y, theta)`` of a serialized ``geometry_msgs/Pose2D``."""
    _check_encapsulation(raw)
    try:
        return _POSE2D_FIELDS.unpack_from(raw, 4)
    except struct.error as error:
        raise CdrError(f"truncated Pose2D ({len(raw)} bytes)") from error


def stamp_only_header(raw: bytes) -> bytes:
    """The header of a serialized stamped message with its stamp (zero when the bytes are too
    short to hold one) and an empty frame_id: what is echoed for a message refused unread."""
    try:
        sec, nanosec = _STAMP.unpack_from(raw, 4)
    except struct.error:
        sec = nanosec = 0
    return header_bytes(sec, nanosec)


def encode_pose_stamped(header: bytes, values: tuple[float, ...]) -> bytes:
    """A serialized ``geometry_msgs/PoseStamped`` from header bytes (as :func:`header_bytes`
    makes them) and ``(x, y, z, qx, qy, qz, qw)``."""
    padding = bytes(_align(len(header), 8) - len(header))
    return _ENCAPSULATION_LE + header + padding + _POSE_FIELDS.pack(*values)


def encode_pose2d(x: float, y: float, theta: float) -> bytes:
    """A serialized ``geometry_msgs/Pose2D``."""
    return _ENCAPSULATION_LE + _POSE2D_FIELDS.pack(x, y, theta)


def header_bytes(sec: int, nanosec: int, frame_id: str = "") -> bytes:
    """A serialized ``std_msgs/Header`` (CDR payload bytes, no encapsulation)."""
    text = frame_id.encode() + b"\x00"
    return struct.pack("<iII", sec, nanosec, len(text)) + text


def _string(buffer: bytearray, text: str) -> None:
    data = text.encode() + b"\x00"
    buffer.extend(bytes(_align(len(buffer) - 4, 4) - (len(buffer) - 4)))
    buffer.extend(_UINT32.pack(len(data)))
    buffer.extend(data)


def encode_pose_error(header: bytes, result, computation_time: float) -> bytes:
    """A serialized ``parerr_msgs/PoseError``.

    Args:
        header: serialized ``std_msgs/Header`` (as :func:`read_pose_stamped` returns).
        result: a :class:`~parerr_ros.accuracy.PoseResult` (or any object with its fields).
        computation_time: wall time spent on the pose [s].
    """
    buffer = bytearray(_ENCAPSULATION_LE)
    buffer.extend(header)
    buffer.extend(bytes(_align(len(header), 8) - len(header)))
    buffer.extend(
        _ERROR_VALUES.pack(
            result.x,
            result.y,
            result.phi,
            result.max_position_error,
            result.max_orientation_error,
            int(result.status),
        )
    )
    _string(buffer, result.status_detail)
    _string(buffer, result.method)
    _string(buffer, result.position_method.name.lower())
    _string(buffer, result.orientation_method.name.lower())
    buffer.extend(bytes(_align(len(buffer) - 4, 8) - (len(buffer) - 4)))
    buffer.extend(
        _ERROR_TAIL.pack(
            *result.nominal_joints,
            *result.position_worst_joint_errors,
            *result.orientation_worst_joint_errors,
            result.min_singularity_measure,
            computation_time,
        )
    )
    return bytes(buffer)
