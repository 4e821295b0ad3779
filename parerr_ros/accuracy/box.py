"""The input-error bounding box: its points, in units of eps (each coordinate in [-1, 1]),
and the direct kinematics at them (:func:`solve_box`, used by the numpy backend and by the
exhaustive check).

The box is q_i in [q_i0 - eps_i, q_i0 + eps_i]. Its 8 corners are the extrema of the fourth
kind; its 12 edges carry the maxima of the third kind (paper, section II).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from . import kinematics
from .design import RobotDesign

#: Largest number of (pose, box point) direct-kinematics solves done in one numpy batch.
BATCH_SOLVES = 200_000


def box_corners() -> np.ndarray:
    """The 8 corners, (8, 3), in lexicographic sign order (-1, -1, -1) ... (1, 1, 1)."""
    return np.array(list(itertools.product((-1.0, 1.0), repeat=3)))


def box_edge_interiors(points_per_edge: int) -> np.ndarray:
    """Interior points of the 12 edges, ((points_per_edge - 2) * 12, 3).

    Each edge is sampled at ``points_per_edge`` evenly spaced points including both corners
    (the paper's n = 21 is 20 intervals); the corners themselves are left out here so that
    ``np.vstack([box_corners(), box_edge_interiors(n)])`` lists every edge point once.
    """
    if points_per_edge < 2:
        raise ValueError(f"points_per_edge must be >= 2 (got {points_per_edge})")
    inner = np.linspace(-1.0, 1.0, points_per_edge)[1:-1]
    edges = []
    for axis in range(3):
        others = [k for k in range(3) if k != axis]
        for signs in itertools.product((-1.0, 1.0), repeat=2):
            points = np.empty((inner.size, 3))
            points[:, axis] = inner
            points[:, others[0]] = signs[0]
            points[:, others[1]] = signs[1]
            edges.append(points)
    return np.vstack(edges)


def box_edge_points(points_per_edge: int) -> np.ndarray:
    """All distinct points on the 12 edges, corners first, (8 + 12 (n - 2), 3)."""
    return np.vstack([box_corners(), box_edge_interiors(points_per_edge)])


def box_grid(points_per_axis: int) -> np.ndarray:
    """A full grid through the box (faces and interior), (points_per_axis ** 3, 3)."""
    axis = np.linspace(-1.0, 1.0, points_per_axis)
    return np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)


@dataclass
class BoxSolution:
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
) -> BoxSolution:
    """Direct kinematics at q0 + eps * u for every nominal pose and box point u.

    Newton starts from the first-order prediction X0 + J dq, which keeps it in the nominal
    assembly mode and converges in two or three steps. Where it fails or lands too far from
    that prediction (large joint errors), the point is solved again by continuation from the
    nominal pose (:func:`.kinematics.direct_kinematics_continuation`).

    Args:
        nominal: (n, 3) poses; q0: (n, 3) joints; jacobian: (n, 3, 3) J at the nominal poses;
        unit_points: (M, 3) box points in units of eps.
    """
    dq = unit_points * design.eps  # (M, 3)
    q = q0[:, None, :] + dq
    predicted = nominal[:, None, :] + np.einsum("nij,mj->nmi", jacobian, dq)
    solved, converged = kinematics.direct_kinematics_newton(design, q, predicted)
    solved, converged, _ = keep_nominal_mode(
        design, nominal[:, None, :], q0[:, None, :], dq, predicted, solved, converged
    )
    a_matrix = b_diagonal = None
    if with_jacobians:
        _, a_matrix, b_diagonal = kinematics.constraint_jacobians(design, solved, q)
    return BoxSolution(solved, converged, a_matrix, b_diagonal)


def keep_nominal_mode(
    design: RobotDesign,
    nominal: np.ndarray,
    q0: np.ndarray,
    dq: np.ndarray,
    predicted: np.ndarray,
    solved: np.ndarray,
    converged: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The assembly-mode test of solves from the first-order prediction, and its fallback.

    A Newton solution farther from the prediction X0 + J dq than half the prediction's own
    step left the nominal assembly mode (or is a large-error point that the first-order start
    cannot judge). Those, and the solves that did not converge, are solved again by
    continuation from the nominal pose (:func:`.kinematics.direct_kinematics_continuation`).
    Converged solves that pass the test are returned unchanged.

    Args:
        nominal, q0, dq, predicted, solved: (..., 3), broadcast together (nominal pose, its
        joints, joint errors, X0 + J dq, Newton's solution); converged: (...) Newton's flag.
    Returns:
        solved (..., 3), converged (...), and retried (...): the elements solved again (their
        A and B changed).
    """
    shape = np.broadcast_shapes(
        np.shape(nominal), np.shape(q0), np.shape(dq), np.shape(predicted), np.shape(solved)
    )
    solved = np.array(np.broadcast_to(solved, shape), dtype=float)
    converged = np.array(np.broadcast_to(converged, shape[:-1]), dtype=bool)
    first_order = kinematics.pose_distance(design, predicted, nominal)
    deviation = kinematics.pose_distance(design, solved, predicted)
    retried = ~(converged & (deviation <= 0.5 * first_order + 1e-12))
    if retried.any():
        # Large joint errors: the first-order start is too far. Follow the path from X0.
        solved[retried], converged[retried] = kinematics.direct_kinematics_continuation(
            design,
            np.broadcast_to(q0, shape)[retried],
            np.broadcast_to(dq, shape)[retried],
            np.broadcast_to(nominal, shape)[retried],
        )
    return solved, converged, retried


def pose_errors(solved: np.ndarray, nominal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position and orientation errors of solutions (n, M, 3) from nominal (n, 3): (n, M) each."""
    offset = solved - nominal[:, None, :]
    position = np.hypot(offset[..., 0], offset[..., 1])
    orientation = np.abs(np.angle(np.exp(1j * offset[..., 2])))
    return position, orientation
