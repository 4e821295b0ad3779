"""Conversions between ROS 2 messages and the numerical core's results.

Kept apart from the node so the CLI (``call-map``, ``replay --verify``) and the tests use the same
mapping. Imports ROS message modules, never rclpy itself.
"""

from __future__ import annotations

import array
import math
import time

import numpy as np
from geometry_msgs.msg import PoseStamped

from parerr_msgs.msg import PoseError
from parerr_msgs.srv import ComputeErrorMap

from .accuracy import PoseErrors, Status
from .accuracy.analysis import MethodUsed
from .accuracy.errormap import OUTSIDE, ErrorMap
from .accuracy.single_pose import PoseResult, SinglePoseEvaluator

#: Largest deviation of a commanded quaternion from a pure rotation about z that is accepted.
QUATERNION_TOLERANCE = 1e-6


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> tuple[float, str]:
    """Platform angle [rad] of a quaternion that rotates about z only.

    Returns ``(yaw, "")``, or ``(nan, reason)`` when the quaternion is not finite, not of unit
    norm, or tilts the platform out of the plane (a planar robot cannot follow that).
    """
    values = (x, y, z, w)
    if not all(math.isfinite(v) for v in values):
        return math.nan, "orientation quaternion has a NaN or infinite value"
    norm = math.sqrt(sum(v * v for v in values))
    if abs(norm - 1.0) > 1e-3:
        return math.nan, f"orientation quaternion is not normalised (|q| = {norm:.6g})"
    if math.hypot(x, y) / norm > QUATERNION_TOLERANCE:
        return math.nan, "orientation quaternion is not a rotation about z (platform tilted)"
    return 2.0 * math.atan2(z, w), ""


def wrap_angle(angle: float) -> float:
    """Angle in (-pi, pi]."""
    return math.atan2(math.sin(angle), math.cos(angle))


def pose_error_from_message(evaluator: SinglePoseEvaluator, message) -> PoseError:
    """The ``PoseError`` of one commanded ``PoseStamped`` or ``Pose2D`` (header not set).

    This is the node's whole compute path, shared with ``parerr replay --verify``.
    """
    started = time.perf_counter()
    if isinstance(message, PoseStamped):
        position, quaternion = message.pose.position, message.pose.orientation
        x, y = position.x, position.y
        phi, reason = yaw_from_quaternion(quaternion.x, quaternion.y, quaternion.z, quaternion.w)
    else:
        x, y, phi, reason = message.x, message.y, message.theta, ""
    if reason:
        result = invalid_pose_error(x, y, phi, reason, evaluator.method)
    else:
        result = fill_pose_result(PoseError(), evaluator.evaluate(x, y, phi))
    result.computation_time = time.perf_counter() - started
    return result


def fill_pose_result(message: PoseError, result: PoseResult) -> PoseError:
    """Copy a single-pose result into a ``PoseError`` (header left to the caller)."""
    message.x, message.y, message.phi = result.x, result.y, result.phi
    message.max_position_error = result.max_position_error
    message.max_orientation_error = result.max_orientation_error
    message.status = int(result.status)
    message.status_detail = result.status_detail
    message.method = result.method
    message.position_method = result.position_method.name.lower()
    message.orientation_method = result.orientation_method.name.lower()
    message.nominal_joints = list(result.nominal_joints)
    message.position_worst_joint_errors = list(result.position_worst_joint_errors)
    message.orientation_worst_joint_errors = list(result.orientation_worst_joint_errors)
    message.min_singularity_measure = result.min_singularity_measure
    return message


def fill_pose_error(message: PoseError, result: PoseErrors, index: int = 0) -> PoseError:
    """Copy one pose of a core result into a ``PoseError`` (header left to the caller)."""
    message.x, message.y, message.phi = (float(v) for v in result.poses[index])
    message.max_position_error = float(result.max_position_error[index])
    message.max_orientation_error = float(result.max_orientation_error[index])
    message.status = int(result.status[index])
    message.status_detail = result.details.get(index, "")
    message.method = result.method_description(index)
    message.position_method = _method_name(result.position_method[index])
    message.orientation_method = _method_name(result.orientation_method[index])
    message.nominal_joints = [float(v) for v in result.nominal_joints[index]]
    message.position_worst_joint_errors = [
        float(v) for v in result.position_worst_joint_errors[index]
    ]
    message.orientation_worst_joint_errors = [
        float(v) for v in result.orientation_worst_joint_errors[index]
    ]
    message.min_singularity_measure = float(result.min_type2_measure[index])
    return message


def invalid_pose_error(x: float, y: float, phi: float, reason: str, method: str) -> PoseError:
    """A ``PoseError`` for input the core never saw (e.g. a tilted quaternion)."""
    message = PoseError()
    message.x, message.y, message.phi = float(x), float(y), float(phi)
    message.max_position_error = math.nan
    message.max_orientation_error = math.nan
    message.status = PoseError.STATUS_INVALID
    message.status_detail = reason
    message.method = method
    message.position_method = message.orientation_method = "none"
    nan3 = [math.nan] * 3
    message.nominal_joints = nan3
    message.position_worst_joint_errors = nan3
    message.orientation_worst_joint_errors = nan3
    message.min_singularity_measure = math.nan
    return message


def _method_name(code: int) -> str:
    return MethodUsed(int(code)).name.lower()


def fill_map_response(
    response: ComputeErrorMap.Response, error_map: ErrorMap
) -> ComputeErrorMap.Response:
    """Copy an error map into the service response (row-major grids, NaN where no value)."""
    summary = error_map.summary()
    response.success = True
    response.robot = error_map.robot
    response.phi = error_map.phi
    response.method = error_map.method
    response.origin_x = float(error_map.xs[0]) if len(error_map.xs) else math.nan
    response.origin_y = float(error_map.ys[0]) if len(error_map.ys) else math.nan
    response.resolution = error_map.resolution
    response.width = len(error_map.xs)
    response.height = len(error_map.ys)
    # array.array is what rclpy stores for numeric sequences: no per-element conversion.
    response.max_position_error = float_array(error_map.max_position_error)
    response.max_orientation_error = float_array(error_map.max_orientation_error)
    response.status = array.array("B", error_map.status.astype(np.uint8).tobytes())
    counts = summary["counts"]
    response.n_poses = summary["n_poses"]
    response.n_ok = counts["ok"]
    response.n_unreachable = counts["unreachable"]
    response.n_singular = counts["singular"]
    response.n_invalid = counts["invalid"]
    response.n_no_convergence = counts["no_convergence"]
    position, orientation = summary["position_error"], summary["orientation_error"]
    response.min_position_error = _or_nan(position["min"])
    response.max_position_error_value = _or_nan(position["max"])
    response.mean_position_error = _or_nan(position["mean"])
    response.min_orientation_error = _or_nan(orientation["min"])
    response.max_orientation_error_value = _or_nan(orientation["max"])
    response.mean_orientation_error = _or_nan(orientation["mean"])
    response.computation_time = error_map.seconds
    response.message = (
        f"{summary['n_poses']} poses, {counts['ok']} ok, in {error_map.seconds:.2f} s"
    )
    return response


def error_map_from_response(response: ComputeErrorMap.Response) -> ErrorMap:
    """Rebuild an :class:`ErrorMap` from a service response (inverse of fill_map_response)."""
    shape = (response.height, response.width)
    xs = response.origin_x + response.resolution * np.arange(response.width)
    ys = response.origin_y + response.resolution * np.arange(response.height)
    status = np.asarray(response.status, dtype=np.uint8).reshape(shape).copy()
    return ErrorMap(
        robot=response.robot,
        phi=response.phi,
        method=response.method,
        edge_points=0,
        xs=xs,
        ys=ys,
        max_position_error=np.asarray(response.max_position_error, dtype=float).reshape(shape),
        max_orientation_error=np.asarray(response.max_orientation_error, dtype=float).reshape(
            shape
        ),
        status=status,
        position_method=np.zeros(shape, dtype=np.uint8),
        orientation_method=np.zeros(shape, dtype=np.uint8),
        seconds=response.computation_time,
    )


def float_array(values: np.ndarray) -> array.array:
    """Flattened float64 ``array.array``, what rclpy stores for ``float64[]`` fields."""
    result = array.array("d")
    result.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return result


def _or_nan(value: float | None) -> float:
    return math.nan if value is None else float(value)


__all__ = [
    "OUTSIDE",
    "Status",
    "error_map_from_response",
    "fill_map_response",
    "fill_pose_error",
    "invalid_pose_error",
    "wrap_angle",
    "yaw_from_quaternion",
]
