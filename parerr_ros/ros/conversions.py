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

from parerr_msgs.msg import ErrorMap as ErrorMapMessage
from parerr_msgs.msg import ErrorMapRequest, PoseError
from parerr_msgs.srv import ComputeErrorMap

from ..accuracy import MethodUsed, PoseResult, SinglePoseEvaluator, Status
from ..maps import ErrorMap

#: Largest angle [rad] taken from a request or a Pose2D: beyond, a float64 has less than
#: 1.2e-10 rad of resolution left (ulp(1e6) = 1.16e-10), so the value cannot be an angle meant.
MAX_ANGLE = 1e6
#: An angle [rad] beyond this is answered, with a warning: likely degrees.
PLAUSIBLE_ANGLE = 2.0 * math.pi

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
    return wrap_angle(2.0 * math.atan2(z, w)), ""


def angle_problems(name: str, angle: float) -> tuple[str, str]:
    """``(refusal, warning)`` for an angle [rad] from a request or a message ("" when none):
    refused when not finite or beyond :data:`MAX_ANGLE`, warned beyond 2 pi (likely degrees,
    still answered)."""
    if not math.isfinite(angle):
        return f"{name} must be finite (got {angle})", ""
    if abs(angle) > MAX_ANGLE:
        return f"{name} = {angle:.6g} rad is beyond {MAX_ANGLE:.0e} rad: not an angle", ""
    if abs(angle) > PLAUSIBLE_ANGLE:
        degrees_meant = math.radians(angle)
        return "", (
            f"{name} = {angle:.6g} rad is beyond 2 pi: angles are in radians "
            f"({angle:.6g} degrees would be {degrees_meant:.6g} rad)"
        )
    return "", ""


def wrap_angle(angle: float) -> float:
    """Angle in (-pi, pi]; an angle already inside is returned unchanged (bit for bit), a
    non-finite one is NaN."""
    if -math.pi < angle <= math.pi:
        return angle
    if not math.isfinite(angle):
        return math.nan
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def commanded_pose(message) -> tuple[float, float, float, str]:
    """``(x, y, phi, reason)`` of a ``PoseStamped`` or ``Pose2D``; reason "" when usable."""
    if isinstance(message, PoseStamped):
        position, quaternion = message.pose.position, message.pose.orientation
        phi, reason = yaw_from_quaternion(quaternion.x, quaternion.y, quaternion.z, quaternion.w)
        return position.x, position.y, phi, reason
    return message.x, message.y, message.theta, ""


def evaluate_commanded(
    evaluator: SinglePoseEvaluator, x: float, y: float, phi: float, reason: str
) -> PoseResult:
    """The result of one commanded pose: the evaluator's, or invalid for ``reason``."""
    if reason:
        return invalid_result(x, y, phi, reason, evaluator.method)
    return evaluator.evaluate(x, y, phi)


def pose_error_from_message(evaluator: SinglePoseEvaluator, message) -> PoseError:
    """The ``PoseError`` of one commanded ``PoseStamped`` or ``Pose2D`` (header not set).

    The same computation as the node's serialized hot path, for ``parerr replay --verify``.
    """
    started = time.perf_counter()
    result = evaluate_commanded(evaluator, *commanded_pose(message))
    message = fill_pose_error(PoseError(), result)
    message.computation_time = time.perf_counter() - started
    return message


def fill_pose_error(message: PoseError, result: PoseResult) -> PoseError:
    """Copy a result into a ``PoseError`` (header left to the caller): the one mapping."""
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


def invalid_result(x: float, y: float, phi: float, reason: str, method: str) -> PoseResult:
    """The result for input the core never saw (e.g. a tilted quaternion)."""
    nan3 = (math.nan, math.nan, math.nan)
    return PoseResult(
        x=float(x),
        y=float(y),
        phi=float(phi),
        status=Status.INVALID,
        status_detail=reason,
        method=method,
        position_method=MethodUsed.NONE,
        orientation_method=MethodUsed.NONE,
        max_position_error=math.nan,
        max_orientation_error=math.nan,
        nominal_joints=nan3,
        position_worst_joint_errors=nan3,
        orientation_worst_joint_errors=nan3,
        min_singularity_measure=math.nan,
    )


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


def map_request_message(request: ComputeErrorMap.Request, call_id: int) -> ErrorMapRequest:
    """The logged form of a map request: its fields and its call id."""
    return ErrorMapRequest(
        call_id=call_id,
        phi=request.phi,
        resolution=request.resolution,
        method=request.method,
        certify=request.certify,
        certify_gap=request.certify_gap,
    )


def map_message(response: ComputeErrorMap.Response, call_id: int, header) -> ErrorMapMessage:
    """The logged form of a map answer: ``ErrorMap`` carries every field of the response."""
    message = ErrorMapMessage(header=header, call_id=call_id, **ARRAYS_AS_GIVEN)
    for field in ComputeErrorMap.Response.get_fields_and_field_types():
        setattr(message, field, getattr(response, field))
    return message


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


#: Keyword arguments of a message whose ``array.array`` fields are taken as they are given. A
#: message made without them copies every array assigned to it (rosidl's setters do when the
#: message does not check its fields, the default); for a map's 8 MB grids that copy held the
#: GIL for milliseconds each time, in the process that answers the pose stream. With them the
#: setter checks the value's type and keeps it.
ARRAYS_AS_GIVEN = {"check_fields": True}


def float_array(values: np.ndarray) -> array.array:
    """Flattened float64 ``array.array``, what rclpy stores for ``float64[]`` fields."""
    result = array.array("d")
    result.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return result


def _or_nan(value: float | None) -> float:
    return math.nan if value is None else float(value)


__all__ = [
    "commanded_pose",
    "error_map_from_response",
    "evaluate_commanded",
    "fill_map_response",
    "fill_pose_error",
    "invalid_result",
    "map_message",
    "map_request_message",
    "pose_error_from_message",
    "wrap_angle",
    "yaw_from_quaternion",
]
