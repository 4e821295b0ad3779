"""The numpy backend's direct kinematics at the 8 box corners, component-wise.

Same algorithm and tests as :func:`.box.solve_box` with :func:`.kinematics.direct_kinematics_newton`
(Newton from X0 + J dq, each solve until its step, or the bound on the next one, is below
1e-15, at most 30 steps; the residual test at the solution; the assembly-mode test against
the first-order prediction), but the pose, F, A and B are kept as separate flat arrays (one
per component) and the 3x3 systems are solved by Cramer's rule on those, so that no
(..., 3, 3) arrays are stacked per step. The leg models are those of :mod:`.legs`
(:meth:`.legs.LegGeometry.closure_terms`). The poses where a corner fails either test are
solved again, all 8 corners, by :func:`.box.solve_box` (the general solver with its
fallbacks), so they get exactly its answers.
"""

from __future__ import annotations

import numpy as np

from .box import BoxSolution, box_corners, solve_box
from .design import RobotDesign
from .kinematics import newton_step_done


def _closure(design: RobotDesign, x, y, phi, q, trig):
    """Per leg (F_i, g_x, g_y, moment of g about P, B_ii) at flat poses; q: (M, 3);
    trig: (sin q, cos q), each (M, 3), or None for legs that do not use them."""
    cos, sin = np.cos(phi), np.sin(phi)
    out = []
    for i, leg in enumerate(design.legs):
        px, py = design.platform_points[i]
        lx, ly = cos * px - sin * py, sin * px + cos * py
        sin_q, cos_q = (None, None) if trig is None else (trig[0][:, i], trig[1][:, i])
        f, gx, gy, fq = leg.closure_terms(x + lx, y + ly, q[:, i], sin_q, cos_q)
        out.append((f, gx, gy, lx * gy - ly * gx, fq))
    return out


def _cramer(rows, r0, r1, r2):
    """Solve A s = r for flat 3x3 systems given by rows ((a, b, c), (d, e, f), (g, h, k));
    returns s0, s1, s2 and ||A^-1||_inf."""
    (a, b, c), (d, e, f), (g, h, k) = rows
    adjugate = (
        (e * k - f * h, c * h - b * k, b * f - c * e),
        (f * g - d * k, a * k - c * g, c * d - a * f),
        (d * h - e * g, b * g - a * h, a * e - b * d),
    )
    (m0, m1, m2), (m3, m4, m5), (m6, m7, m8) = adjugate
    det = a * m0 + b * m3 + c * m6
    s0 = (m0 * r0 + m1 * r1 + m2 * r2) / det
    s1 = (m3 * r0 + m4 * r1 + m5 * r2) / det
    s2 = (m6 * r0 + m7 * r1 + m8 * r2) / det
    row_sums = [np.abs(row[0]) + np.abs(row[1]) + np.abs(row[2]) for row in adjugate]
    return s0, s1, s2, np.maximum(np.maximum(row_sums[0], row_sums[1]), row_sums[2]) / np.abs(det)


def solve_corners(
    design: RobotDesign, nominal: np.ndarray, q0: np.ndarray, jacobian: np.ndarray
) -> BoxSolution:
    """Direct kinematics at the 8 corners q0 + eps * u of every nominal pose, with A and B.

    Args:
        nominal: (n, 3) poses; q0: (n, 3) joints; jacobian: (n, 3, 3) J at the nominal poses.
    Returns:
        :class:`.box.BoxSolution` with poses (n, 8, 3), converged (n, 8), a_matrix (n, 8, 3, 3)
        and b_diagonal (n, 8, 3), as ``solve_box(..., box_corners(), with_jacobians=True)``.
    """
    parts = []
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        for start in range(0, len(nominal), CHUNK_POSES):
            rows = slice(start, start + CHUNK_POSES)
            parts.append(_solve(design, nominal[rows], q0[rows], jacobian[rows]))
    if len(parts) == 1:
        return parts[0]
    return BoxSolution(
        *(np.concatenate([getattr(part, name) for part in parts]) for name in BOX_FIELDS)
    )


#: Poses solved at a time: their flat arrays (8 solves each) stay in the CPU's caches.
CHUNK_POSES = 4096
BOX_FIELDS = ("poses", "converged", "a_matrix", "b_diagonal")


def _solve(design, nominal, q0, jacobian):
    count = len(nominal)
    dq = box_corners() * design.eps  # (8, 3)
    q = (q0[:, None, :] + dq).reshape(-1, 3)
    predicted = (nominal[:, None, :] + np.einsum("nij,mj->nmi", jacobian, dq)).reshape(-1, 3)
    x, y, p = predicted[:, 0].copy(), predicted[:, 1].copy(), predicted[:, 2].copy()
    scale = design.platform_scale
    revolute = any(leg.kind in (("RPR", 0), ("RRR", 0)) for leg in design.legs)
    trig = (np.sin(q), np.cos(q)) if revolute else None  # q is fixed during the solves
    active = slice(None)  # all solves at first, then the indices of those still moving
    for _ in range(30):
        part = None if trig is None else (trig[0][active], trig[1][active])
        legs = _closure(design, x[active], y[active], p[active], q[active], part)
        rows = [leg[1:4] for leg in legs]
        s0, s1, s2, inverse_norm = _cramer(rows, legs[0][0], legs[1][0], legs[2][0])
        x[active] -= s0
        y[active] -= s1
        p[active] -= s2
        wrench_norm = np.abs(rows[0][0]) + np.abs(rows[0][1])
        for row in rows[1:]:
            wrench_norm = np.maximum(wrench_norm, np.abs(row[0]) + np.abs(row[1]))
        done = newton_step_done(design, s0, s1, s2, wrench_norm, inverse_norm)
        active = np.flatnonzero(~done) if isinstance(active, slice) else active[~done]
        if not active.size:
            break
    legs = _closure(design, x, y, p, q, trig)
    poses = np.stack([x, y, p], axis=-1)
    residual = np.stack([leg[0] for leg in legs], axis=-1)
    converged = np.all(np.isfinite(poses), axis=-1) & (
        np.abs(residual).max(axis=-1) <= 1e-12 * max(scale, 1.0) ** 2
    )
    a_matrix = np.stack([np.stack(leg[1:4], axis=-1) for leg in legs], axis=-2)
    b_diagonal = np.stack([leg[4] for leg in legs], axis=-1)
    # A solution far from the first-order prediction left the nominal assembly mode.
    offset = predicted - nominal.repeat(8, axis=0)
    first_order = np.hypot(offset[:, 0], offset[:, 1]) + scale * np.abs(offset[:, 2])
    offset = poses - predicted
    deviation = np.hypot(offset[:, 0], offset[:, 1]) + scale * np.abs(offset[:, 2])
    converged &= deviation <= 0.5 * first_order + 1e-12
    poses, converged = poses.reshape(count, 8, 3), converged.reshape(count, 8)
    a_matrix, b_diagonal = a_matrix.reshape(count, 8, 3, 3), b_diagonal.reshape(count, 8, 3)
    # Poses with a corner that failed either test: all their corners by solve_box (the general
    # solver and its fallbacks), so that they get exactly its answers.
    hard = np.flatnonzero(~converged.all(axis=1))
    if hard.size:
        again = solve_box(
            design, nominal[hard], q0[hard], jacobian[hard], box_corners(), with_jacobians=True
        )
        poses[hard], converged[hard] = again.poses, again.converged
        a_matrix[hard], b_diagonal[hard] = again.a_matrix, again.b_diagonal
    return BoxSolution(poses, converged, a_matrix, b_diagonal)
