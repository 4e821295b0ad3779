"""The node's parameters: declared up front with descriptions and ranges, read once, validated.

Every parameter is read-only: it is fixed for the node's lifetime, so a runtime ``SetParameters``
is refused by rclpy with a reason instead of being accepted and ignored. Numeric bounds are
descriptor ranges (``IntegerRange`` / ``FloatingPointRange``), which rclpy enforces on the
params file and on ``-p`` overrides; what a range cannot say (a method name, a topic name, a
design file) is checked here, and every problem is reported in one :class:`ConfigError`.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node

from ..accuracy import (
    MAX_EDGE_POINTS,
    DesignError,
    DesignWarning,
    RobotDesign,
    load_design,
    resolve_method,
)

#: The node's name: the key of its entry in a params file (``parerr:``).
NODE_NAME = "parerr"

POSE_TYPE_NAMES = ("PoseStamped", "Pose2D")
#: Values of mcap_compression (after "" -> "none"): rosbag2's default and its usual choice.
MCAP_COMPRESSIONS = ("none", "zstd")

#: Bounds of the numeric parameters: (low, high), both included.
BOUNDS = {
    "edge_points": (2, MAX_EDGE_POINTS),
    "map_resolution": (1e-5, 1.0),
    "qos_depth": (1, 100_000),
    "position_error_limit": (0.0, 1.0),
    "orientation_error_limit": (0.0, math.pi),
    "diagnostics_period": (0.01, 3600.0),
}

#: name -> (default, description).
PARAMETERS = {
    "robot": ("paper-3prr", "built-in design name (parerr robots) or path of a design YAML file"),
    "method": ("auto", "error method: corners, edges, auto or exhaustive"),
    "edge_points": (21, "points per input-error box edge, corners included (edges/auto)"),
    "pose_topic": ("commanded_pose", "topic of the commanded platform poses"),
    "pose_type": ("PoseStamped", "message type of pose_topic: PoseStamped or Pose2D"),
    "joint_state_topic": ("", "topic of sensor_msgs/JointState joint readings (empty: off)"),
    "joint_names": (
        ["joint1", "joint2", "joint3"],
        "the three actuated joints' names in joint_state_topic's messages, in leg order",
    ),
    "mcap_path": ("", "MCAP log file to write (empty: no log); must not exist yet"),
    "mcap_compression": ("", "chunk compression of the MCAP log: none (also empty) or zstd"),
    "map_resolution": (0.005, "default grid step of compute_error_map [m]"),
    "qos_depth": (1000, "queue depth of the pose subscription and the pose_error publisher"),
    "position_error_limit": (0.0, "WARN on /diagnostics above this position error [m]; 0 = off"),
    "orientation_error_limit": (
        0.0,
        "WARN on /diagnostics above this orientation error [rad]; 0 = off",
    ),
    "diagnostics_period": (1.0, "period of the /diagnostics summary [s]"),
    "map_frame_id": ("stage", "frame_id of the published error-map images"),
    "strict": (
        True,
        "refuse to start on unknown parameter names or a params file with no entry for the "
        "node (false: warn and start)",
    ),
}


class ConfigError(ValueError):
    """A parameter value the node cannot start with."""


@dataclass(frozen=True)
class NodeSettings:
    """The validated parameters (SI units), plus the design that ``robot`` names."""

    robot: str
    design: RobotDesign
    method: str
    edge_points: int
    pose_topic: str
    pose_type: str
    joint_state_topic: str
    joint_names: tuple[str, str, str]
    mcap_path: str
    mcap_compression: str
    map_resolution: float
    qos_depth: int
    position_error_limit: float
    orientation_error_limit: float
    diagnostics_period: float
    map_frame_id: str
    strict: bool


def _descriptor(name: str, text: str, default) -> ParameterDescriptor:
    descriptor = ParameterDescriptor(description=text, read_only=True)
    if name in BOUNDS:
        low, high = BOUNDS[name]
        if isinstance(default, int):
            descriptor.integer_range = [IntegerRange(from_value=low, to_value=high, step=1)]
        else:
            descriptor.floating_point_range = [
                FloatingPointRange(from_value=low, to_value=high, step=0.0)
            ]
        descriptor.description += f" (range {low}..{high})"
    return descriptor


def declare_parameters(node: Node) -> None:
    """Declare every parameter with its default, description and range.

    Raises:
        ConfigError: a params file or override value of the wrong type or out of its range
            (every such problem, each with the parameter's name).
    """
    problems = []
    for name, (default, text) in PARAMETERS.items():
        try:
            node.declare_parameter(name, default, _descriptor(name, text, default))
        except InvalidParameterTypeException:
            if isinstance(default, float):
                problems.append(
                    f"{name}: must be a floating-point number, written with a decimal point "
                    f"(e.g. {default!r})"
                )
            else:
                problems.append(f"{name}: must be a {type(default).__name__} (e.g. {default!r})")
        except InvalidParameterValueException as error:
            low, high = BOUNDS[name]
            reason = str(error).split("Reason: ", 1)[-1]
            problems.append(f"{name}: must be within {low}..{high} ({reason})")
    if problems:
        raise ConfigError("; ".join(problems))


def read_settings(node: Node) -> NodeSettings:
    """The node's settings, or :class:`ConfigError` listing every problem with its field."""
    values = {name: node.get_parameter(name).value for name in PARAMETERS}
    problems = []
    for name, (default, _) in PARAMETERS.items():
        expected = float if isinstance(default, float) else type(default)
        value = values[name]
        if expected is float and isinstance(value, int) and not isinstance(value, bool):
            values[name] = value = float(value)
        if not isinstance(value, expected) or (isinstance(value, bool) and expected is not bool):
            problems.append(f"{name}: must be a {expected.__name__} (got {value!r})")
    if problems:
        raise ConfigError("; ".join(problems))
    if values["pose_type"] not in POSE_TYPE_NAMES:
        problems.append(f"pose_type: must be PoseStamped or Pose2D (got {values['pose_type']!r})")
    values["mcap_compression"] = values["mcap_compression"] or "none"
    if values["mcap_compression"] not in MCAP_COMPRESSIONS:
        problems.append(
            f"mcap_compression: must be none (or empty) or zstd "
            f"(got {values['mcap_compression']!r})"
        )
    if not values["pose_topic"]:
        problems.append("pose_topic: must not be empty")
    values["joint_names"] = names = tuple(values["joint_names"])
    if len(names) != 3 or not all(isinstance(name, str) for name in names):
        problems.append(f"joint_names: must be three joint names, in leg order (got {names!r})")
    elif not all(names):
        problems.append(f"joint_names: must be three non-empty names (got {names!r})")
    elif len(set(names)) != 3:
        problems.append(f"joint_names: must be three different names (got {names!r})")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", DesignWarning)
            values["design"] = design = load_design(values["robot"])
    except DesignError as error:
        problems.append(f"robot: {error}")
    else:
        try:
            values["method"], values["edge_points"] = resolve_method(
                design, values["method"], values["edge_points"]
            )
        except ValueError as error:
            problems.append(f"method/edge_points: {error}")
        for caught_warning in caught:  # implausible units: logged, the node starts
            if issubclass(caught_warning.category, DesignWarning):
                node.get_logger().warning(f"robot: {caught_warning.message}")
            else:
                warnings.warn_explicit(
                    caught_warning.message,
                    caught_warning.category,
                    caught_warning.filename,
                    caught_warning.lineno,
                )
    if problems:
        raise ConfigError("; ".join(problems))
    return NodeSettings(**values)
