"""The ``offered_qos_profiles`` channel metadata that ``ros2 bag play`` republishes with.

A YAML list of QoS dicts in the integer enum form of rosbag2 metadata version <= 8: Humble's
rosbag2 only parses integers, Jazzy/Kilted auto-detect both forms and ``rosbags`` reads both,
so this one form replays everywhere. The integer values are ``rosbags``' QoS enums (the rmw
values, the same in Humble, Jazzy and Kilted). The text is laid out as yaml-cpp's dump in rosbag2
(block style, rosbag2's key order); ``rosbags.rosbag2.metadata.dump_qos_v8`` writes the same
values in flow style with sorted keys, equal as YAML but not the bytes ``ros2 bag record``
writes, so the layout stays here.
"""

from __future__ import annotations

from rosbags.interfaces import QosDurability, QosHistory, QosLiveliness, QosReliability


def offered_qos_profiles(depth: int, reliable: bool = True, transient_local: bool = False) -> str:
    """``offered_qos_profiles`` of one publisher: keep-last ``depth``, reliability, durability.

    Durations 0/0 mean "middleware default", which is what an rclpy publisher offers unless set.
    """
    reliability = QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT
    durability = QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE
    zero = "\n    sec: 0\n    nsec: 0"
    return (
        f"- history: {QosHistory.KEEP_LAST.value}\n"
        f"  depth: {int(depth)}\n"
        f"  reliability: {reliability.value}\n"
        f"  durability: {durability.value}\n"
        f"  deadline:{zero}\n"
        f"  lifespan:{zero}\n"
        f"  liveliness: {QosLiveliness.AUTOMATIC.value}\n"
        f"  liveliness_lease_duration:{zero}\n"
        "  avoid_ros_namespace_conventions: false"
    )
