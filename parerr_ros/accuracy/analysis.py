"""Local maximum position and orientation errors at nominal poses (Briot & Bonev).

For a nominal pose X0 with joints q0 and joint errors bounded by |dq_i| <= eps_i, the actual
pose is the direct-kinematics solution at q0 + dq reached from X0. The local maxima of

    position error    |(x, y) - (x0, y0)|     and    orientation error    |phi - phi0|

over the box are computed by one of four methods:

``corners``
    the 8 corners of the box (exact when the paper's section III conditions do not hold);
``edges``
    n points on each of the 12 edges, corners included (maxima of the third kind);
``auto``
    the paper's procedure: corners, and edges for an error where one of its conditions holds
    somewhere in the box (orientation: two leg wrenches parallel; position: two wrenches meeting
    at the platform centre, or the direction of dX/dq_i varying by more than a threshold);
``exhaustive``
    an independent check: a dense grid through the whole box followed by bounded local
    maximisation (:mod:`.exhaustive`). Slow; for verification.

Poses that cannot be analysed get a status instead of an exception (see :class:`Status`).

Speed: ``corners``, ``edges`` and ``auto`` run in a compiled per-pose kernel (:mod:`.compiled`
around :mod:`._kernels`, numba) on all cores when numba is installed, else in the vectorized
numpy code of this module; both give the same results. ``PARERR_NO_NUMBA=1`` forces numpy,
``PARERR_THREADS=n`` limits the threads. :class:`.single_pose.SinglePoseEvaluator` is the
low-latency path for one pose at a time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from . import kinematics
from .box import box_corners, box_edge_interiors
from .design import METHODS, RobotDesign

#: Leg pairs (i, j), index of the third leg k: condition for pair (i, j) concerns dX/dq_k.
LEG_PAIRS = ((0, 1, 2), (0, 2, 1), (1, 2, 0))

#: Largest number of (pose, box point) direct-kinematics solves done in one numpy batch.
BATCH_SOLVES = 200_000


class Status(IntEnum):
    """Outcome of the analysis of one pose; values match ``parerr_msgs/PoseError``."""

    OK = 0
    UNREACHABLE = 1
    SINGULAR = 2
    INVALID = 3
    NO_CONVERGENCE = 4


class MethodUsed(IntEnum):
    """How one error value was obtained."""

    NONE = 0  # no value (status not OK)
    CORNERS = 1
    EDGES = 2
    EXHAUSTIVE = 3


@dataclass
class PoseErrors:
    """Results for N poses. Units: m for positions, rad for angles, joint units per leg.

    Attributes:
        poses: (N, 3) nominal poses.
        status: (N,) :class:`Status` values.
        details: reason text for poses whose status is not OK, by pose index.
        nominal_joints: (N, 3) q0 (NaN where unreachable).
        max_position_error: (N,) [m], NaN unless OK.
        max_orientation_error: (N,) [rad], NaN unless OK.
        position_worst_joint_errors: (N, 3) dq attaining the position maximum.
        orientation_worst_joint_errors: (N, 3) dq attaining the orientation maximum.
        position_method, orientation_method: (N,) :class:`MethodUsed` values.
        parallel_wrenches: (N, 3) the pair (1-2, 1-3, 2-3) can become parallel in the box.
        wrenches_meet_centre: (N, 3) the pair can meet at the platform centre in the box.
        direction_variation: (N, 3) largest change of the direction of dX/dq_i along a box
            edge on which only q_i moves [rad].
        min_type2_measure: (N,) smallest |normalised det A| over nominal and corners.
        method: method requested; edge_points: points per edge used by edges/auto.
    """

    poses: np.ndarray
    status: np.ndarray
    details: dict[int, str]
    nominal_joints: np.ndarray
    max_position_error: np.ndarray
    max_orientation_error: np.ndarray
    position_worst_joint_errors: np.ndarray
    orientation_worst_joint_errors: np.ndarray
    position_method: np.ndarray
    orientation_method: np.ndarray
    parallel_wrenches: np.ndarray
    wrenches_meet_centre: np.ndarray
    direction_variation: np.ndarray
    min_type2_measure: np.ndarray
    method: str
    edge_points: int
    direction_threshold: float = field(default=math.radians(1.0))

    def __len__(self) -> int:
        return len(self.status)

    def method_description(self, index: int) -> str:
        """Which method gave each value and, for ``auto``, why, e.g.
        ``auto: position=corners; orientation=edges (parallel wrenches 1-2)``."""
        return _method_description(
            self.method,
            int(self.status[index]),
            int(self.position_method[index]),
            int(self.orientation_method[index]),
            self.wrenches_meet_centre[index],
            self.direction_variation[index],
            self.parallel_wrenches[index],
            self.direction_threshold,
        )

    def position_reasons(self, index: int) -> list[str]:
        """Conditions of section III.B that fired at this pose."""
        return _position_reasons(
            self.wrenches_meet_centre[index],
            self.direction_variation[index],
            self.direction_threshold,
        )

    def orientation_reasons(self, index: int) -> list[str]:
        """Conditions of section III.A that fired at this pose."""
        return _orientation_reasons(self.parallel_wrenches[index])

    def record(self, index: int) -> dict:
        """One pose as a JSON-ready dict (SI units)."""
        status = Status(self.status[index])

        def number(value: float) -> float | None:
            return float(value) if np.isfinite(value) else None

        def vector(values: np.ndarray) -> list[float | None]:
            return [number(v) for v in values]

        x, y, phi = self.poses[index]
        return {
            "x": number(x),
            "y": number(y),
            "phi": number(phi),
            "status": status.name.lower(),
            "status_detail": self.details.get(index, ""),
            "method": self.method_description(index),
            "position_method": MethodUsed(self.position_method[index]).name.lower(),
            "orientation_method": MethodUsed(self.orientation_method[index]).name.lower(),
            "max_position_error": number(self.max_position_error[index]),
            "max_orientation_error": number(self.max_orientation_error[index]),
            "nominal_joints": vector(self.nominal_joints[index]),
            "position_worst_joint_errors": vector(self.position_worst_joint_errors[index]),
            "orientation_worst_joint_errors": vector(self.orientation_worst_joint_errors[index]),
            "min_singularity_measure": number(self.min_type2_measure[index]),
        }


def _method_description(
    method, status, position_method, orientation_method, meet, variation, parallel, threshold
) -> str:
    if status != Status.OK:
        return method
    pos = MethodUsed(position_method).name.lower()
    ori = MethodUsed(orientation_method).name.lower()
    if method != "auto":
        return method if pos == ori else f"{method}: position={pos}; orientation={ori}"
    pos_reasons = _position_reasons(meet, variation, threshold)
    ori_reasons = _orientation_reasons(parallel)
    pos_text = f"{pos} ({', '.join(pos_reasons)})" if pos_reasons else pos
    ori_text = f"{ori} ({', '.join(ori_reasons)})" if ori_reasons else ori
    return f"auto: position={pos_text}; orientation={ori_text}"


def _position_reasons(meet, variation, threshold) -> list[str]:
    reasons = [
        f"wrenches {i + 1}-{j + 1} meet at platform centre"
        for p, (i, j, _) in enumerate(LEG_PAIRS)
        if meet[p]
    ]
    for k in range(3):
        if variation[k] > threshold:
            reasons.append(f"direction of dX/dq{k + 1} varies {math.degrees(variation[k]):.3g} deg")
    return reasons


def _orientation_reasons(parallel) -> list[str]:
    return [
        f"parallel wrenches {i + 1}-{j + 1}" for p, (i, j, _) in enumerate(LEG_PAIRS) if parallel[p]
    ]


def resolve_method(
    design: RobotDesign, method: str | None, edge_points: int | None
) -> tuple[str, int]:
    """The method and points per edge to use (None = the design's defaults), validated.

    Raises:
        ValueError: unknown method or edge_points < 2.
    """
    method = method or design.analysis.method
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)} (got {method!r})")
    edge_points = edge_points or design.analysis.edge_points
    if edge_points < 2:
        raise ValueError(f"edge_points must be >= 2 (got {edge_points})")
    return method, edge_points


def local_max_errors(
    design: RobotDesign,
    poses: np.ndarray,
    method: str | None = None,
    edge_points: int | None = None,
) -> PoseErrors:
    """Local maximum position and orientation errors at each nominal pose.

    Args:
        design: the robot.
        poses: (N, 3) or (3,) nominal poses (x [m], y [m], phi [rad]).
        method: ``corners``, ``edges``, ``auto`` or ``exhaustive``; None = design default.
        edge_points: points per box edge including corners; None = design default.
    Returns:
        :class:`PoseErrors` for the N poses (never raises for bad poses: see ``status``).
    """
    method, edge_points = resolve_method(design, method, edge_points)
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ValueError(f"poses must have shape (N, 3) (got {poses.shape})")
    from .compiled import compiled_kernel_used, local_max_errors_compiled

    if compiled_kernel_used(method):
        return local_max_errors_compiled(design, poses, method, edge_points)
    return _local_max_errors_numpy(design, poses, method, edge_points)


def _local_max_errors_numpy(
    design: RobotDesign, poses: np.ndarray, method: str, edge_points: int
) -> PoseErrors:
    """The vectorized numpy implementation (every method); poses already validated."""
    count = len(poses)
    result = _empty_result(poses, method, edge_points, design)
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


def _empty_result(
    poses: np.ndarray, method: str, edge_points: int, design: RobotDesign
) -> PoseErrors:
    count = len(poses)
    nan1, nan3 = np.full(count, np.nan), np.full((count, 3), np.nan)
    return PoseErrors(
        poses=poses,
        status=np.zeros(count, dtype=np.uint8),
        details={},
        nominal_joints=nan3.copy(),
        max_position_error=nan1.copy(),
        max_orientation_error=nan1.copy(),
        position_worst_joint_errors=nan3.copy(),
        orientation_worst_joint_errors=nan3.copy(),
        position_method=np.zeros(count, dtype=np.uint8),
        orientation_method=np.zeros(count, dtype=np.uint8),
        parallel_wrenches=np.zeros((count, 3), dtype=bool),
        wrenches_meet_centre=np.zeros((count, 3), dtype=bool),
        direction_variation=nan3.copy(),
        min_type2_measure=nan1.copy(),
        method=method,
        edge_points=edge_points,
        direction_threshold=design.analysis.direction_threshold,
    )


INVALID_TEXT = "pose has a NaN or infinite value"
CORNER_NO_CONVERGENCE_TEXT = "direct kinematics did not converge at a box corner"
EDGE_NO_CONVERGENCE_TEXT = "direct kinematics did not converge at a box edge or interior point"


def _unreachable_text(design: RobotDesign, leg_index: int, value: float) -> str:
    """Detail of an UNREACHABLE pose: leg cannot reach (value NaN) or joint box off limits."""
    if np.isnan(value):
        return f"leg {leg_index + 1} cannot reach the pose"
    low, high = design.legs[leg_index].joint_limits
    eps = design.eps[leg_index]
    return (
        f"joint {leg_index + 1} range [{value - eps:.6g}, {value + eps:.6g}] "
        f"leaves its limits [{low:.6g}, {high:.6g}]"
    )


def _singular_text(which: int, flip: bool, value: float, threshold: float) -> str:
    """Detail of a SINGULAR pose; which = 2 (Type 2) or 1 (Type 1)."""
    if which == 2:
        reason = (
            "det A changes sign in the box"
            if flip
            else f"Type 2 measure {value:.3g} below {threshold:g}"
        )
        return f"near a Type 2 singularity: {reason}"
    reason = (
        "a leg Jacobian entry changes sign"
        if flip
        else f"Type 1 measure {value:.3g} below {threshold:g}"
    )
    return f"near a Type 1 singularity: {reason}"


def _flag_unreachable(design, q0, finite, status, details) -> None:
    """Mark poses a leg cannot reach, or whose joint box leaves the joint limits.

    The first leg (in order) that cannot reach or leaves its limits gives the detail.
    """
    within = kinematics.joints_within_limits(design, np.nan_to_num(q0), design.eps)
    bad = np.isnan(q0) | ~within
    for index in np.flatnonzero(finite & bad.any(axis=1)):
        leg_index = int(np.argmax(bad[index]))
        status[index] = Status.UNREACHABLE
        details[int(index)] = _unreachable_text(design, leg_index, q0[index, leg_index])


@dataclass
class _BoxSolution:
    """Direct-kinematics solutions at box points for n poses."""

    poses: np.ndarray  # (n, M, 3)
    converged: np.ndarray  # (n, M)
    a_matrix: np.ndarray  # (n, M, 3, 3)
    b_diagonal: np.ndarray  # (n, M, 3)


def solve_box(
    design: RobotDesign,
    nominal: np.ndarray,
    q0: np.ndarray,
    jacobian: np.ndarray,
    unit_points: np.ndarray,
    *,
    with_jacobians: bool = False,
) -> _BoxSolution:
    """Direct kinematics at q0 + eps * u for every nominal pose and box point u.

    Newton starts from the first-order prediction X0 + J dq, which keeps it in the nominal
    assembly mode and converges in two or three steps.

    Args:
        nominal: (n, 3) poses; q0: (n, 3) joints; jacobian: (n, 3, 3) J at the nominal poses;
        unit_points: (M, 3) box points in units of eps.
    """
    dq = unit_points * design.eps  # (M, 3)
    q = q0[:, None, :] + dq
    predicted = nominal[:, None, :] + np.einsum("nij,mj->nmi", jacobian, dq)
    solved, converged = kinematics.direct_kinematics_newton(design, q, predicted)
    # A solution far from the first-order prediction left the nominal assembly mode.
    first_order = _pose_distance(design, predicted, nominal[:, None, :])
    deviation = _pose_distance(design, solved, predicted)
    converged &= deviation <= 0.5 * first_order + 1e-12
    a_matrix = b_diagonal = None
    if with_jacobians:
        _, a_matrix, b_diagonal = kinematics.constraint_jacobians(design, solved, q)
    return _BoxSolution(solved, converged, a_matrix, b_diagonal)


def _pose_distance(design: RobotDesign, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    offset = a - b
    return np.hypot(offset[..., 0], offset[..., 1]) + design.platform_scale * np.abs(offset[..., 2])


def pose_errors(solved: np.ndarray, nominal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position and orientation errors of solutions (n, M, 3) from nominal (n, 3): (n, M) each."""
    offset = solved - nominal[:, None, :]
    position = np.hypot(offset[..., 0], offset[..., 1])
    orientation = np.abs(np.angle(np.exp(1j * offset[..., 2])))
    return position, orientation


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
    box = solve_box(design, nominal, q0, jacobian, corners, with_jacobians=True)
    type2 = kinematics.type2_measure(design, box.a_matrix)  # (n, 8)
    type1 = kinematics.type1_measure(design, box.a_matrix, box.b_diagonal)  # (n, 8, 3)
    with np.errstate(invalid="ignore"):
        min_type2 = np.minimum(np.abs(type2_nominal), np.nanmin(np.abs(type2), axis=1))
        type2_flip = np.any(np.sign(type2) != np.sign(type2_nominal)[:, None], axis=1)
        min_type1 = np.minimum(
            np.abs(type1_nominal).min(axis=1), np.nanmin(np.abs(type1), axis=(1, 2))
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
            details[index] = _singular_text(
                2, type2_flip[local], min_type2[local], thresholds.type2_threshold
            )
        elif near_type1[local]:
            status[index] = Status.SINGULAR
            details[index] = _singular_text(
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
        from .exhaustive import exhaustive_max_errors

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


# ------------------------------------------------------------------ compiled path
