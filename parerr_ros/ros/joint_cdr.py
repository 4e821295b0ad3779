"""``sensor_msgs/JointState`` read from its CDR bytes: header, joint names and positions.

The joint stream takes JointState messages as serialized bytes, like the pose stream takes its
poses (see :mod:`.cdr` for the encoding: XCDR1 little endian, fields aligned to their size
relative to the first byte after the 4-byte encapsulation), so the bytes it logs are the bytes
it received and no message object is built per reading. Velocities and efforts are not read.
The tests check :func:`read_joint_state` against ``rclpy.serialization`` on random messages.
"""

from __future__ import annotations

import struct

from .cdr import CdrError

_UINT32 = struct.Struct("<I")
_PAYLOAD = 4  # the encapsulation header before the payload


def _align(offset: int, size: int) -> int:
    return (offset + size - 1) & -size


def _count(raw: bytes, offset: int, what: str) -> tuple[int, int]:
    """A sequence length at payload offset ``offset`` (aligned); returns (count, next offset)."""
    offset = _align(offset, 4)
    (count,) = _UINT32.unpack_from(raw, _PAYLOAD + offset)
    if count > len(raw):  # each element takes at least one byte: a corrupt length
        raise CdrError(f"JointState {what} has {count} elements in {len(raw)} bytes")
    return count, offset + 4


def read_joint_state(raw: bytes) -> tuple[bytes, list[str], tuple[float, ...]]:
    """The header bytes, joint names and positions of a serialized ``sensor_msgs/JointState``.

    Returns:
        ``(header, names, positions)``: ``header`` is the serialized ``std_msgs/Header``
        (CDR payload bytes), to be copied into the reply as it came.
    Raises:
        CdrError: not little-endian CDR, truncated, or a name that is not UTF-8.
    """
    if raw[:2] != b"\x00\x01":
        raise CdrError(f"not little-endian CDR (encapsulation {raw[:4].hex()})")
    try:
        (frame_length,) = _UINT32.unpack_from(raw, _PAYLOAD + 8)
        header_end = 12 + frame_length
        if _PAYLOAD + header_end > len(raw):
            raise struct.error("frame_id")
        count, offset = _count(raw, header_end, "name")
        names = []
        for _ in range(count):
            offset = _align(offset, 4)
            (length,) = _UINT32.unpack_from(raw, _PAYLOAD + offset)
            start = _PAYLOAD + offset + 4
            if length == 0 or start + length > len(raw):
                raise struct.error("name")
            names.append(raw[start : start + length - 1].decode("utf-8"))
            offset += 4 + length
        count, offset = _count(raw, offset, "position")
        if count:
            offset = _align(offset, 8)
        positions = struct.unpack_from(f"<{count}d", raw, _PAYLOAD + offset)
    except struct.error as error:
        raise CdrError(f"truncated JointState ({len(raw)} bytes)") from error
    except UnicodeDecodeError as error:
        raise CdrError(f"JointState joint name is not UTF-8: {error}") from error
    return raw[_PAYLOAD : _PAYLOAD + header_end], names, positions
