"""The numpy backend: the vectorized implementation of every method (:mod:`.methods`).

Poses are analysed in chunks, all box points of a chunk in one vectorized Newton solve
(:func:`.box.solve_box`); ``exhaustive`` adds the independent search of :mod:`.exhaustive`.
Same function names as :mod:`._compiled_backend`; chosen by :func:`.methods.select_backend`.
"""

from __future__ import annotations

import numpy as np

from . import kinematics
from ._numpy_corners import solve_corners
from .box import BATCH_SOLVES, box_corners, box_edge_interiors, pose_errors, solve_box
from .design import RobotDesign
from .edge_maxima import refine_edge_maxima
from .results import (
    CORNER_NO_CONVERGENCE_TEXT,
    EDGE_NO_CONVERGENCE_TEXT,
    INVALID_TEXT,
    LEG_PAIRS,
    MethodUsed,
    PoseErrors,
    PoseResult,
    Status,
    singular_text,
    unreachable_text,
)

NAME = "numpy"


def local_max_errors(
    design: RobotDesign, poses: np.ndarray, method: str, edge_points: int
) -> PoseErrors:
    """Local maximum errors at poses (N, 3), any method; arguments already validated."""
    count = len(poses)
    result = PoseErrors.empty(poses, method, edge_points, design)
    status, details = result.status, result.details

    finite = np.all(np.isfinite(poses), axis=1)
    for index in np.flatnonzero(~finite):
        status[index], details[int(index)] = Status.INVALID, INVALID_TEXT

    q0 = np.full((count, 3), np.nan)
    q0[finite] = kinematics.inverse_kinematics(design, poses[finite])
    result.nominal_joints[:] = q0
    _flag_unreachable(design, q0, finite, status, details)

    work = np.flatnonzero(status == Status.OK)
    if work.size:
        _analyse(design, poses[work], q0[work], work, method, edge_points, result)
    return result


def pose_evaluator(design: RobotDesign, method: str, edge_points: int):
    """A function (x, y, phi) -> :class:`PoseResult` of that one pose: this backend's columns
    for one pose (its working storage is a :class:`PoseErrors`), ``auto``'s edge values
    refined (:func:`.edge_maxima.refine_edge_maxima`), read out as a :class:`PoseResult`."""

    def evaluate(x: float, y: float, phi: float) -> PoseResult:
        poses = np.array([[x, y, phi]], dtype=float)
        result = local_max_errors(design, poses, method, edge_points)
        return PoseResult.from_pose_errors(refine_edge_maxima(design, result), 0)

    return evaluate


def _flag_unreachable(design, q0, finite, status, details) -> None:
    """Mark poses a leg cannot reach, or whose joint box leaves the joint limits.

    The first leg (in order) that cannot reach or leaves its limits gives the detail.
    """
    within = kinematics.joints_within_limits(design, np.nan_to_num(q0), design.eps)
    bad = np.isnan(q0) | ~within
    for index in np.flatnonzero(finite & bad.any(axis=1)):
        leg_index = int(np.argmax(bad[index]))
        status[index] = Status.UNREACHABLE
        details[int(index)] = unreachable_text(design, leg_index, q0[index, leg_index])


def _analyse(design, nominal, q0, indices, method, edge_points, result: PoseErrors) -> None:
    """Analyse poses whose joints are reachable; fills ``result`` at ``indices``."""
    for start in range(0, len(nominal), max(1, BATCH_SOLVES // 8)):
        chunk = slice(start, start + max(1, BATCH_SOLVES // 8))
        _analyse_chunk(
            design, nominal[chunk], q0[chunk], indices[chunk], method, edge_points, result
        )


def _analyse_chunk(design, nominal, q0, indices, method, edge_points, result: PoseErrors) -> None:
    status, details = result.status, result.details
    thresholds = design.analysis
    _, a0, b0 = kinematics.constraint_jacobians(design, nominal, q0)
    jacobian = kinematics.forward_jacobian(a0, b0)
    type2_nominal = kinematics.type2_measure(design, a0)
    type1_nominal = kinematics.type1_measure(design, a0, b0)

    corners = box_corners()
    box = solve_corners(design, nominal, q0, jacobian)  # = solve_box at the corners, faster
    type2 = kinematics.type2_measure(design, box.a_matrix)  # (n, 8)
    type1 = kinematics.type1_measure(design, box.a_matrix, box.b_diagonal)  # (n, 8, 3)
    with np.errstate(invalid="ignore"):
        # fmin.reduce is nanmin without its warning for an all-NaN slice (NaN there too).
        min_type2 = np.minimum(np.abs(type2_nominal), np.fmin.reduce(np.abs(type2), axis=1))
        type2_flip = np.any(np.sign(type2) != np.sign(type2_nominal)[:, None], axis=1)
        min_type1 = np.minimum(
            np.abs(type1_nominal).min(axis=1), np.fmin.reduce(np.abs(type1), axis=(1, 2))
        )
        type1_flip = np.any(np.sign(type1) != np.sign(type1_nominal)[:, None, :], axis=(1, 2))
    result.min_type2_measure[indices] = min_type2

    near_type2 = (min_type2 < thresholds.type2_threshold) | type2_flip
    near_type1 = ~near_type2 & ((min_type1 < thresholds.type1_threshold) | type1_flip)
    corner_failed = ~near_type2 & ~near_type1 & ~box.converged.all(axis=1)
    ok = ~(near_type2 | near_type1 | corner_failed)
    for local in np.flatnonzero(~ok):
        index = int(indices[local])
        if near_type2[local]:
            status[index] = Status.SINGULAR
            details[index] = singular_text(
                2, type2_flip[local], min_type2[local], thresholds.type2_threshold
            )
        elif near_type1[local]:
            status[index] = Status.SINGULAR
            details[index] = singular_text(
                1, type1_flip[local], min_type1[local], thresholds.type1_threshold
            )
        else:
            status[index] = Status.NO_CONVERGENCE
            details[index] = CORNER_NO_CONVERGENCE_TEXT

    if not ok.any():
        return
    keep = np.flatnonzero(ok)
    nominal, q0, indices, jacobian = nominal[keep], q0[keep], indices[keep], jacobian[keep]
    corner_poses = box.poses[keep]
    if method != "corners":  # the conditions only choose between corners and edges
        _record_conditions(design, nominal, q0, jacobian, box, keep, indices, result)

    position, orientation = pose_errors(corner_poses, nominal)  # (n, 8)
    points = corners
    use_edges_position = np.zeros(len(nominal), dtype=bool)
    use_edges_orientation = np.zeros(len(nominal), dtype=bool)
    if method == "edges":
        use_edges_position[:] = use_edges_orientation[:] = True
    elif method == "auto":
        use_edges_position = result.wrenches_meet_centre[indices].any(axis=1) | (
            result.direction_variation[indices] > thresholds.direction_threshold
        ).any(axis=1)
        use_edges_orientation = result.parallel_wrenches[indices].any(axis=1)

    pos_method = np.where(use_edges_position, MethodUsed.EDGES, MethodUsed.CORNERS)
    ori_method = np.where(use_edges_orientation, MethodUsed.EDGES, MethodUsed.CORNERS)
    need_edges = use_edges_position | use_edges_orientation
    edge_failed = np.zeros(len(nominal), dtype=bool)
    if need_edges.any():
        interior = box_edge_interiors(edge_points)
        points = np.vstack([corners, interior])
        subset = np.flatnonzero(need_edges)
        edge_pos = np.full((len(nominal), len(interior)), -np.inf)
        edge_ori = np.full((len(nominal), len(interior)), -np.inf)
        per_batch = max(1, BATCH_SOLVES // len(interior))
        for start in range(0, subset.size, per_batch):
            rows = subset[start : start + per_batch]
            solution = solve_box(design, nominal[rows], q0[rows], jacobian[rows], interior)
            p, o = pose_errors(solution.poses, nominal[rows])
            edge_failed[rows] = ~solution.converged.all(axis=1)
            edge_pos[rows] = np.where(use_edges_position[rows, None], p, -np.inf)
            edge_ori[rows] = np.where(use_edges_orientation[rows, None], o, -np.inf)
        position = np.concatenate([position, edge_pos], axis=1)
        orientation = np.concatenate([orientation, edge_ori], axis=1)

    best_position = np.argmax(position, axis=1)
    best_orientation = np.argmax(orientation, axis=1)
    rows = np.arange(len(nominal))
    result.max_position_error[indices] = position[rows, best_position]
    result.max_orientation_error[indices] = orientation[rows, best_orientation]
    result.position_worst_joint_errors[indices] = points[best_position] * design.eps
    result.orientation_worst_joint_errors[indices] = points[best_orientation] * design.eps
    result.position_method[indices] = pos_method
    result.orientation_method[indices] = ori_method

    if method == "exhaustive":
        from .exhaustive import exhaustive_max_errors  # scipy.optimize: only when needed

        found = exhaustive_max_errors(design, nominal, q0, jacobian)
        better_pos = found.max_position_error >= result.max_position_error[indices]
        better_ori = found.max_orientation_error >= result.max_orientation_error[indices]
        result.max_position_error[indices] = np.where(
            better_pos, found.max_position_error, result.max_position_error[indices]
        )
        result.max_orientation_error[indices] = np.where(
            better_ori, found.max_orientation_error, result.max_orientation_error[indices]
        )
        result.position_worst_joint_errors[indices] = np.where(
            better_pos[:, None],
            found.position_worst_joint_errors,
            result.position_worst_joint_errors[indices],
        )
        result.orientation_worst_joint_errors[indices] = np.where(
            better_ori[:, None],
            found.orientation_worst_joint_errors,
            result.orientation_worst_joint_errors[indices],
        )
        result.position_method[indices] = MethodUsed.EXHAUSTIVE
        result.orientation_method[indices] = MethodUsed.EXHAUSTIVE
        edge_failed |= found.failed

    for local in np.flatnonzero(edge_failed):
        index = int(indices[local])
        status[index] = Status.NO_CONVERGENCE
        details[index] = EDGE_NO_CONVERGENCE_TEXT
        _clear(result, index)


def _clear(result: PoseErrors, index: int) -> None:
    result.max_position_error[index] = np.nan
    result.max_orientation_error[index] = np.nan
    result.position_worst_joint_errors[index] = np.nan
    result.orientation_worst_joint_errors[index] = np.nan
    result.position_method[index] = MethodUsed.NONE
    result.orientation_method[index] = MethodUsed.NONE


def _zero_in_range(values: np.ndarray, axis) -> np.ndarray:
    """True where the range of ``values`` over ``axis``, widened by half its spread, holds 0.

    The quantities tested vary almost linearly over the tiny box, so their extremes are at the
    corners; the widening covers the small curvature between corners.
    """
    low, high = values.min(axis=axis), values.max(axis=axis)
    margin = 0.5 * (high - low)
    return (low - margin <= 0.0) & (high + margin >= 0.0)


def _record_conditions(
    design, nominal, q0, jacobian, box, keep, indices, result: PoseErrors
) -> None:
    """Evaluate the section III conditions over the box (nominal pose and 8 corners)."""
    _, a0, _ = kinematics.constraint_jacobians(design, nominal, q0)
    a_all = np.concatenate([a0[:, None], box.a_matrix[keep]], axis=1)  # (n, 9, 3, 3)
    norms = np.linalg.norm(a_all[..., :2], axis=-1)  # (n, 9, 3)
    directions = a_all[..., :2] / norms[..., None]
    # Signed distance from P to each wrench line: the moment of the unit wrench about P.
    lever_arms = a_all[..., 2] / norms
    for pair, (i, j, _) in enumerate(LEG_PAIRS):
        cross = (
            directions[..., i, 0] * directions[..., j, 1]
            - directions[..., i, 1] * directions[..., j, 0]
        )
        result.parallel_wrenches[indices, pair] = _zero_in_range(cross, axis=1)
        result.wrenches_meet_centre[indices, pair] = _zero_in_range(
            lever_arms[..., i], axis=1
        ) & _zero_in_range(lever_arms[..., j], axis=1)

    # Direction change of dX/dq_k along each box edge on which only q_k moves: the curvature
    # of the platform path when the other two actuators are held (paper, III.B condition b).
    corner_jacobian = kinematics.forward_jacobian(box.a_matrix[keep], box.b_diagonal[keep])
    corners = box_corners()
    for k in range(3):
        low = np.flatnonzero(corners[:, k] < 0)
        high = low + 2 ** (2 - k)  # the corner with only coordinate k flipped
        start = corner_jacobian[:, low][..., :2, k]  # (n, 4, 2)
        end = corner_jacobian[:, high][..., :2, k]
        cross = start[..., 0] * end[..., 1] - start[..., 1] * end[..., 0]
        dot = np.einsum("...i,...i->...", start, end)
        result.direction_variation[indices, k] = np.abs(np.arctan2(cross, dot)).max(axis=1)
