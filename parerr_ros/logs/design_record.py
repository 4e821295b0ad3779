"""The ``parerr`` metadata record that makes a log self-describing.

One MCAP metadata record named :data:`DESIGN_METADATA_NAME` holds, as text under
:data:`DESIGN_METADATA_KEYS`, what the node evaluated with: the design file's YAML text, method,
edge points, eps, versions, ROS distribution, robot, design name and pose type.
:func:`design_metadata` builds it (the writer's
:meth:`~.writer.McapLogWriter.add_design_metadata` writes it); ``parerr replay --verify``
rebuilds the design from it and ``parerr log-info`` prints it.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

#: Name of the metadata record.
DESIGN_METADATA_NAME = "parerr"
#: Its keys (all values are text).
DESIGN_METADATA_KEYS = (
    "design_yaml",
    "method",
    "edge_points",
    "eps",
    "parerr_version",
    "ros_distro",
    "robot",
    "design_name",
    "pose_type",
)


def design_metadata(
    *,
    design_yaml: str,
    method: str,
    edge_points: int,
    eps: Sequence[float],
    ros_distro: str,
    robot: str = "",
    design_name: str = "",
    pose_type: str = "",
    parerr_version: str | None = None,
) -> dict[str, str]:
    """The record's text values, checked.

    ``design_yaml``: the design file's text as it was loaded (``replay --verify`` rebuilds
    the design from it, not from a path that may have changed); ``method`` and
    ``edge_points`` as the node evaluates; ``eps``: the design's joint error bounds
    [m or rad, per leg]; ``ros_distro``: e.g. ``"jazzy"``; ``robot``: what the user named
    (built-in name or path); ``design_name``; ``pose_type`` (``PoseStamped``/``Pose2D``);
    ``parerr_version`` defaults to this package's. Values are stored as text under
    :data:`DESIGN_METADATA_KEYS` (``eps`` as a JSON list).

    Raises:
        ValueError: ``design_yaml`` empty or not text.
    """
    if not isinstance(design_yaml, str) or not design_yaml.strip():
        raise ValueError("design_yaml must be the design's YAML text (non-empty)")
    if parerr_version is None:
        from .. import __version__ as parerr_version
    return {
        "design_yaml": design_yaml,
        "method": str(method),
        "edge_points": str(int(edge_points)),
        "eps": json.dumps([float(value) for value in eps]),
        "parerr_version": str(parerr_version),
        "ros_distro": str(ros_distro),
        "robot": str(robot),
        "design_name": str(design_name),
        "pose_type": str(pose_type),
    }
