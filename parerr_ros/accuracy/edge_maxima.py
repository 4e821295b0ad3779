"""Exact edge maxima for ``auto``: where the paper's conditions send an error to the box edges,
the best of the n samples per edge is refined into the edge's maximum.

The paper discretises each of the 12 edges at n points (``edges`` keeps exactly that). A
maximum of the third kind lies between two samples in general, so the sampled value is below
it (by up to 2.8e-5 relative on a parallel-wrenches pose, the issue's check found). Here every
local maximum of the sampled sequence along an edge that comes within
:data:`CANDIDATE_TOLERANCE` of the pose's best sample is bracketed by its two neighbours and
maximised by golden-section search (:data:`GOLDEN_STEPS` steps shrink the bracket by 1e-10, far
below what the value can feel: the error is flat at an interior maximum). The larger of the
refined and sampled values is kept, with the joint errors that attain it, and the method is
:attr:`.MethodUsed.EDGES_REFINED`.

Both backends' ``auto`` results pass through :func:`refine_edge_maxima` (in
:func:`.methods.local_max_errors` and the numpy backend's single-pose evaluator), or
:func:`refine_edge_values` on the compiled single-pose path's kernel row; the solves are the numpy
ones (Newton from the first-order prediction, continuation where it leaves the mode), which
agree with the kernel's to Newton's tolerance. Each golden step starts from the solution of
the bracket point it keeps (one continuation sub-step, with its mode test): near a singularity
a fresh start from the nominal pose would run a whole continuation at every step (seconds per
design in the shipped study).
"""

from __future__ import annotations

import itertools

import numpy as np

from . import box, kinematics
from .design import RobotDesign
from .results import MethodUsed, PoseErrors, Status

#: Local maxima of the samples within this fraction of the best sample are refined.
CANDIDATE_TOLERANCE = 1e-3
#: Golden-section steps per bracket (0.618^48 = 1e-10 of the bracket).
GOLDEN_STEPS = 48

_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0


def _edges(points_per_edge: int) -> np.ndarray:
    """The 12 edges sampled at n points, corners included: (12, n, 3) in units of eps."""
    t = np.linspace(-1.0, 1.0, points_per_edge)
    edges = []
    for axis in range(3):
        others = [k for k in range(3) if k != axis]
        for signs in itertools.product((-1.0, 1.0), repeat=2):
            points = np.empty((points_per_edge, 3))
            points[:, axis] = t
            points[:, others[0]] = signs[0]
            points[:, others[1]] = signs[1]
            edges.append(points)
    return np.stack(edges)


def _solve_at(design, nominal, q0, jacobian, units) -> tuple[np.ndarray, np.ndarray]:
    """Direct kinematics at one box point per row, in the nominal assembly mode: nominal (M, 3),
    q0 (M, 3), jacobian (M, 3, 3), units (M, 3) in units of eps -> solved (M, 3), converged
    (M,). Newton from the first-order prediction, continuation where it leaves the mode."""
    dq = units * design.eps
    predicted = nominal + np.einsum("nij,nj->ni", jacobian, dq)
    solved, converged = kinematics.direct_kinematics_newton(design, q0 + dq, predicted)
    solved, converged, _ = box.keep_nominal_mode(
        design, nominal, q0, dq, predicted, solved, converged
    )
    return solved, converged


def _step_from(design, nominal, q0, jacobian, anchor_units, anchor_pose, mode, units):
    """:func:`_solve_at` warm-started from a nearby solved box point (``anchor_units``,
    ``anchor_pose``, both (M, 3), in the nominal mode): one continuation sub-step from it
    (:func:`.kinematics.continuation_step`, with its test of the nominal ``mode``); the rows
    that fail it are solved by :func:`_solve_at`."""
    q_anchor = q0 + anchor_units * design.eps
    q = q0 + units * design.eps
    _, a_matrix, b_diagonal = kinematics.constraint_jacobians(design, anchor_pose, q_anchor)
    with np.errstate(invalid="ignore"):
        solved, converged, _, _ = kinematics.continuation_step(
            design, anchor_pose, a_matrix, b_diagonal, q, q - q_anchor, mode
        )
    bad = np.flatnonzero(~converged)
    if bad.size:
        solved[bad], converged[bad] = _solve_at(
            design, nominal[bad], q0[bad], jacobian[bad], units[bad]
        )
    return solved, converged


def _error_values(solved, converged, nominal, which: int) -> np.ndarray:
    """Error ``which`` (0 position, 1 orientation) of solutions (M, 3) from nominal (M, 3):
    (M,), -inf where the direct kinematics did not converge."""
    position, orientation = box.pose_errors(solved[:, None, :], nominal)
    values = (position if which == 0 else orientation)[:, 0]
    return np.where(converged, values, -np.inf)


def refine_edge_maxima(design: RobotDesign, result: PoseErrors) -> PoseErrors:
    """Refine, in place, the ``auto`` values that came from the edges; returns ``result``."""
    if result.method != "auto":
        return result
    refine_edge_values(
        design,
        result.poses,
        result.nominal_joints,
        result.status,
        result.edge_points,
        (
            result.max_position_error,
            result.position_worst_joint_errors,
            result.position_method,
        ),
        (
            result.max_orientation_error,
            result.orientation_worst_joint_errors,
            result.orientation_method,
        ),
    )
    return result


def refine_edge_values(
    design: RobotDesign,
    poses: np.ndarray,
    nominal_joints: np.ndarray,
    status: np.ndarray,
    edge_points: int,
    position: tuple[np.ndarray, np.ndarray, np.ndarray],
    orientation: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> None:
    """:func:`refine_edge_maxima` on result columns of N ``auto`` poses: poses (N, 3), their
    nominal joints (N, 3) and status (N,); ``position`` and ``orientation``: each error's
    (values (N,), worst joint errors (N, 3), method used (N,)), refined in place where the
    pose is OK and the method is EDGES (the compiled single-pose path passes its kernel row)."""
    for which, (values, joints, methods) in enumerate((position, orientation)):
        rows = np.flatnonzero((status == Status.OK) & (methods == MethodUsed.EDGES))
        if rows.size:
            _refine(
                design, poses, nominal_joints, edge_points, rows, which, values, joints, methods
            )


def _refine(design, poses, nominal_joints, n, rows, which, values, joints, methods) -> None:
    nominal = poses[rows]
    q0 = nominal_joints[rows]
    _, a_matrix, b_diagonal = kinematics.constraint_jacobians(design, nominal, q0)
    jacobian = kinematics.forward_jacobian(a_matrix, b_diagonal)
    edges = _edges(n)  # (12, n, 3)
    count = rows.size
    repeated = np.repeat(nominal, 12 * n, axis=0)
    samples = _error_values(
        *_solve_at(
            design,
            repeated,
            np.repeat(q0, 12 * n, axis=0),
            np.repeat(jacobian, 12 * n, axis=0),
            np.tile(edges.reshape(-1, 3), (count, 1)),
        ),
        repeated,
        which,
    ).reshape(count, 12, n)
    best = samples.reshape(count, -1).max(axis=1)
    padded = np.pad(samples, ((0, 0), (0, 0), (1, 1)), constant_values=-np.inf)
    local = (samples >= padded[..., :-2]) & (samples >= padded[..., 2:])
    candidate = local & (samples >= best[:, None, None] * (1.0 - CANDIDATE_TOLERANCE))
    pose_index, edge_index, sample_index = np.nonzero(candidate & np.isfinite(samples))
    if not pose_index.size:
        return
    t = np.linspace(-1.0, 1.0, n)
    low = t[np.maximum(sample_index - 1, 0)]
    high = t[np.minimum(sample_index + 1, n - 1)]
    axis = edge_index // 4
    base = edges[edge_index, 0].copy()  # the fixed coordinates of each candidate's edge

    at_nominal = nominal[pose_index]
    at_q0 = q0[pose_index]
    at_jacobian = jacobian[pose_index]
    _, nominal_a, _ = kinematics.constraint_jacobians(design, at_nominal, at_q0)
    mode = np.sign(kinematics.det3(nominal_a))
    rows_of = np.arange(pose_index.size)

    def units_at(position_on_edge: np.ndarray) -> np.ndarray:
        units = base.copy()
        units[rows_of, axis] = position_on_edge
        return units

    def evaluate(position_on_edge, anchor=None):
        """Errors at the given edge positions, and the solutions (for the next anchor). Each
        golden step moves a little from a point already solved (the one kept): a warm
        continuation sub-step from it, instead of a fresh solve from the nominal pose that
        near a singularity falls back to a whole continuation every step."""
        units = units_at(position_on_edge)
        if anchor is None:
            solved, converged = _solve_at(design, at_nominal, at_q0, at_jacobian, units)
        else:
            anchor_position, anchor_pose, anchor_ok = anchor
            solved = np.empty_like(units)
            converged = np.zeros(len(units), dtype=bool)
            warm = np.flatnonzero(anchor_ok)
            cold = np.flatnonzero(~anchor_ok)
            if warm.size:
                solved[warm], converged[warm] = _step_from(
                    design,
                    at_nominal[warm],
                    at_q0[warm],
                    at_jacobian[warm],
                    units_at(anchor_position)[warm],
                    anchor_pose[warm],
                    mode[warm],
                    units[warm],
                )
            if cold.size:
                solved[cold], converged[cold] = _solve_at(
                    design, at_nominal[cold], at_q0[cold], at_jacobian[cold], units[cold]
                )
        return _error_values(solved, converged, at_nominal, which), solved, converged

    # golden section on [low, high], all candidates at once
    inner_low = high - _GOLDEN * (high - low)
    inner_high = low + _GOLDEN * (high - low)
    value_low, pose_low, ok_low = evaluate(inner_low)
    value_high, pose_high, ok_high = evaluate(inner_high)
    for _ in range(GOLDEN_STEPS):
        left = value_low > value_high  # the maximum is in [low, inner_high]
        high = np.where(left, inner_high, high)
        low = np.where(left, low, inner_low)
        keep = np.where(left, inner_low, inner_high)
        kept_value = np.where(left, value_low, value_high)
        kept_pose = np.where(left[:, None], pose_low, pose_high)
        kept_ok = np.where(left, ok_low, ok_high)
        fresh = np.where(left, high - _GOLDEN * (high - low), low + _GOLDEN * (high - low))
        fresh_value, fresh_pose, fresh_ok = evaluate(fresh, (keep, kept_pose, kept_ok))
        inner_low = np.where(left, fresh, keep)
        value_low = np.where(left, fresh_value, kept_value)
        pose_low = np.where(left[:, None], fresh_pose, kept_pose)
        ok_low = np.where(left, fresh_ok, kept_ok)
        inner_high = np.where(left, keep, fresh)
        value_high = np.where(left, kept_value, fresh_value)
        pose_high = np.where(left[:, None], kept_pose, fresh_pose)
        ok_high = np.where(left, kept_ok, fresh_ok)
    found = np.where(value_low >= value_high, inner_low, inner_high)
    found_value = np.maximum(value_low, value_high)

    # the best candidate of each pose, kept when above the value the backend gave
    order = np.lexsort((-found_value, pose_index))
    first = np.ones(order.size, dtype=bool)
    first[1:] = pose_index[order][1:] != pose_index[order][:-1]
    winners = order[first]
    target = rows[pose_index[winners]]
    better = found_value[winners] > values[target]
    target, winners = target[better], winners[better]
    values[target] = found_value[winners]
    units = base[winners].copy()
    units[np.arange(winners.size), axis[winners]] = found[winners]
    joints[target] = units * design.eps
    methods[target] = MethodUsed.EDGES_REFINED
    # the rest of the rows came from the edges too, at their samples: still refined (the
    # sampled value is the edge maximum within the tolerance there)
    methods[rows[~np.isin(rows, target)]] = MethodUsed.EDGES_REFINED
