"""Independent check of the local maxima: dense sampling of the whole box, then local search.

This deliberately assumes nothing from the paper's analysis: it samples faces and interior of
the input-error box on a regular grid, then refines the best samples of each error with a
bounded quasi-Newton maximisation (L-BFGS-B) using the exact gradient
d(err^2)/dq = 2 (dX/dq)^T (X - X0). Slow (about a thousand solves and a few scipy runs per
pose); meant for verification, not for maps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from . import kinematics
from .box import BATCH_SOLVES, box_grid, pose_errors, solve_box
from .design import RobotDesign

#: Grid points per axis through the box; 11 includes the corners and edge midpoints.
GRID_POINTS = 11
#: Best grid samples refined per pose and error.
REFINED_SAMPLES = 3


@dataclass
class ExhaustiveResult:
    """Per-pose maxima found by exhaustive search; arrays of length n (dq: (n, 3))."""

    max_position_error: np.ndarray
    max_orientation_error: np.ndarray
    position_worst_joint_errors: np.ndarray
    orientation_worst_joint_errors: np.ndarray
    failed: np.ndarray


def exhaustive_max_errors(
    design: RobotDesign,
    nominal: np.ndarray,
    q0: np.ndarray,
    jacobian: np.ndarray,
    grid_points: int = GRID_POINTS,
    refined_samples: int = REFINED_SAMPLES,
) -> ExhaustiveResult:
    """Maxima over the whole box by sampling plus bounded optimisation.

    Args:
        nominal: (n, 3) nominal poses; q0: (n, 3) their joints; jacobian: (n, 3, 3) J there.
    """
    grid = box_grid(grid_points)
    count = len(nominal)
    position = np.empty((count, len(grid)))
    orientation = np.empty((count, len(grid)))
    failed = np.zeros(count, dtype=bool)
    per_batch = max(1, BATCH_SOLVES // len(grid))
    for start in range(0, count, per_batch):
        rows = slice(start, start + per_batch)
        solution = solve_box(design, nominal[rows], q0[rows], jacobian[rows], grid)
        position[rows], orientation[rows] = pose_errors(solution.poses, nominal[rows])
        failed[rows] = ~solution.converged.all(axis=1)

    result = ExhaustiveResult(
        max_position_error=np.full(count, np.nan),
        max_orientation_error=np.full(count, np.nan),
        position_worst_joint_errors=np.full((count, 3), np.nan),
        orientation_worst_joint_errors=np.full((count, 3), np.nan),
        failed=failed,
    )
    for n in np.flatnonzero(~failed):
        for which, samples in (("position", position[n]), ("orientation", orientation[n])):
            best_value, best_unit = -np.inf, None
            for sample in np.argsort(samples)[::-1][:refined_samples]:
                value, unit = _refine(design, nominal[n], q0[n], grid[sample], which)
                value, unit = (
                    (samples[sample], grid[sample]) if samples[sample] >= value else (value, unit)
                )
                if value > best_value:
                    best_value, best_unit = value, unit
            if which == "position":
                result.max_position_error[n] = best_value
                result.position_worst_joint_errors[n] = best_unit * design.eps
            else:
                result.max_orientation_error[n] = best_value
                result.orientation_worst_joint_errors[n] = best_unit * design.eps
    return result


def _refine(design, nominal, q0, start_unit, which) -> tuple[float, np.ndarray]:
    """Maximise one error from a box point with L-BFGS-B; returns (error, unit point)."""
    eps = design.eps
    guess = nominal.copy()
    reference_scale = 1.0

    def negative_squared_error(unit):
        nonlocal guess
        q = q0 + unit * eps
        pose, converged = kinematics.direct_kinematics_newton(design, q, guess)
        if not converged:
            return 0.0, np.zeros(3)
        guess = pose
        _, a_matrix, b_diagonal = kinematics.constraint_jacobians(design, pose, q)
        jac = kinematics.forward_jacobian(a_matrix, b_diagonal)
        offset = pose - nominal
        if which == "position":
            value = offset[0] ** 2 + offset[1] ** 2
            gradient = 2.0 * (jac[:2].T @ offset[:2])
        else:
            value = offset[2] ** 2
            gradient = 2.0 * jac[2] * offset[2]
        # Scaled so the objective is of order one; L-BFGS-B tolerances are absolute.
        return -value * reference_scale, -gradient * eps * reference_scale

    first, _ = negative_squared_error(start_unit)
    reference_scale = 1.0 / -first if first < 0 else 1.0
    outcome = minimize(
        negative_squared_error,
        start_unit,
        jac=True,
        method="L-BFGS-B",
        bounds=[(-1.0, 1.0)] * 3,
        options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 200},
    )
    unit = np.clip(outcome.x, -1.0, 1.0)
    pose, converged = kinematics.direct_kinematics_newton(design, q0 + unit * eps, guess)
    if not converged:
        return -np.inf, start_unit
    offset = pose - nominal
    value = (
        np.hypot(offset[0], offset[1])
        if which == "position"
        else abs(np.angle(np.exp(1j * offset[2])))
    )
    return float(value), unit
