"""Inverse and direct kinematics, constraint Jacobians and singularity measures.

Notation (Briot & Bonev): a pose is X = (x, y, phi); the active joints are q = (q1, q2, q3).
The closure equations F(X, q) = 0 (one per leg, see :mod:`.legs`) give, by differentiation,

    A dX + B dq = 0,   A = dF/dX (3 x 3),   B = dF/dq (diagonal),

so the first-order map of joint errors to pose errors is J = -A^-1 B. Row i of A is the wrench
of leg i on the platform: a force along df_i/dC_i through C_i, whose moment about the platform
centre P is the third entry. det A = 0 is a Type 2 singularity, B_ii = 0 a Type 1 singularity.

All functions are vectorized over leading axes ``...``; shapes are given in the docstrings.
"""

from __future__ import annotations

import numpy as np

from .design import RobotDesign


def rotation_apply(phi: np.ndarray, points: np.ndarray) -> np.ndarray:
    """R(phi) c for angles (...) and platform-frame points (K, 2); returns (..., K, 2)."""
    cos, sin = np.cos(phi)[..., None], np.sin(phi)[..., None]
    px, py = points[:, 0], points[:, 1]
    return np.stack([cos * px - sin * py, sin * px + cos * py], axis=-1)


def attachment_points(design: RobotDesign, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World attachment points C_i and lever vectors R(phi) c_i.

    Args:
        poses: (..., 3) poses [m, m, rad].
    Returns:
        points: (..., 3, 2) C_i [m]; levers: (..., 3, 2) C_i - P [m].
    """
    levers = rotation_apply(poses[..., 2], design.platform_points)
    return poses[..., None, :2] + levers, levers


def inverse_kinematics(design: RobotDesign, poses: np.ndarray) -> np.ndarray:
    """Active-joint values in each leg's working mode, (..., 3); NaN where a leg cannot reach.

    Joint limits are not applied; see :func:`joints_within_limits`.
    """
    points, _ = attachment_points(design, poses)
    return np.stack([leg.inverse(points[..., i, :]) for i, leg in enumerate(design.legs)], axis=-1)


def joints_within_limits(design: RobotDesign, q: np.ndarray, margin: np.ndarray) -> np.ndarray:
    """(..., 3) mask: joint i stays within its limits over [q_i - margin_i, q_i + margin_i]."""
    return np.stack(
        [leg.within_limits(q[..., i], margin[i]) for i, leg in enumerate(design.legs)], axis=-1
    )


def closure_residual(design: RobotDesign, poses: np.ndarray, q: np.ndarray) -> np.ndarray:
    """F(X, q), (..., 3)."""
    points, _ = attachment_points(design, poses)
    return np.stack(
        [leg.constraint(points[..., i, :], q[..., i]) for i, leg in enumerate(design.legs)], axis=-1
    )


def constraint_jacobians(
    design: RobotDesign, poses: np.ndarray, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residual and the Jacobians of the closure equations.

    Returns:
        residual: (..., 3) F(X, q);
        a_matrix: (..., 3, 3) A = dF/dX, row i = (wrench direction g_i, moment of g_i about P);
        b_diagonal: (..., 3) diagonal of B = dF/dq.
    """
    points, levers = attachment_points(design, poses)
    residual, rows, b_diagonal = [], [], []
    for i, leg in enumerate(design.legs):
        c_i, q_i = points[..., i, :], q[..., i]
        grad_c, grad_q = leg.gradients(c_i, q_i)
        moment = levers[..., i, 0] * grad_c[..., 1] - levers[..., i, 1] * grad_c[..., 0]
        rows.append(np.concatenate([grad_c, moment[..., None]], axis=-1))
        residual.append(leg.constraint(c_i, q_i))
        b_diagonal.append(grad_q)
    return np.stack(residual, axis=-1), np.stack(rows, axis=-2), np.stack(b_diagonal, axis=-1)


# ------------------------------------------------------------------- 3 x 3 algebra


def det3(m: np.ndarray) -> np.ndarray:
    """Determinants of (..., 3, 3) matrices, closed form, (...)."""
    return (
        m[..., 0, 0] * (m[..., 1, 1] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 1])
        - m[..., 0, 1] * (m[..., 1, 0] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 0])
        + m[..., 0, 2] * (m[..., 1, 0] * m[..., 2, 1] - m[..., 1, 1] * m[..., 2, 0])
    )


def adjugate3(m: np.ndarray) -> np.ndarray:
    """Adjugate (transposed cofactor matrix) of (..., 3, 3) matrices; m @ adj = det * I."""
    a, b, c = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    d, e, f = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    g, h, k = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    return np.stack(
        [
            np.stack([e * k - f * h, c * h - b * k, b * f - c * e], axis=-1),
            np.stack([f * g - d * k, a * k - c * g, c * d - a * f], axis=-1),
            np.stack([d * h - e * g, b * g - a * h, a * e - b * d], axis=-1),
        ],
        axis=-2,
    )


def solve3(m: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve m x = rhs for (..., 3, 3) m and (..., 3) rhs by Cramer's rule (closed form)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.einsum("...ij,...j->...i", adjugate3(m), rhs) / det3(m)[..., None]


def forward_jacobian(a_matrix: np.ndarray, b_diagonal: np.ndarray) -> np.ndarray:
    """J = -A^-1 B, (..., 3, 3): column j is dX/dq_j."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # singular: inf/NaN
        inverse = adjugate3(a_matrix) / det3(a_matrix)[..., None, None]
        return -inverse * b_diagonal[..., None, :]


# -------------------------------------------------------------- direct kinematics


def newton_next_step_bound(step_xy, step_phi, wrench_norm, inverse_norm, lever, curvature, scale):
    """What one Newton step s from X leaves, for the closure equations of every leg model.

    Each F_i is, in the attachment point's offset d = (x, y) + R(phi) c_i - base, either
    linear (RPR with actuated revolute) or 1/2 |d - const|^2 - const (every other model), so
    its Taylor remainder after the step is at most 1/2 |s_phi|^2 |c_i| |g_i| (the rotation's
    second-order term against the wrench direction g_i) + 1/2 |Delta d|^2 for the quadratic
    models, with |Delta d| <= |s_x| + |s_y| + |c_i| |s_phi|. F at the new pose is exactly that
    remainder (A s = F), so the next step is at most ||A1^-1|| times it, and ||A1^-1|| <=
    ||A0^-1|| / (1 - contraction) <= (1 + 2 contraction) ||A0^-1|| (Banach's lemma) while the
    change of A over the step keeps ``contraction`` = ||A0^-1|| ||A1 - A0||_inf <= 1/2 (row i
    of A is (g_i, g_i x R(phi) c_i); g_i changes by Delta d for the quadratic models and not
    at all for the linear one).

    Works on floats (the compiled kernel) and on arrays alike. Arguments (each scalar or
    (...)): step_xy = |s_x| + |s_y| [m]; step_phi = |s_phi| [rad]; wrench_norm = max_i
    (|A_i0| + |A_i1|); inverse_norm = ||A^-1||_inf at X; lever = max_i |c_i| [m];
    curvature: 1.0 if a leg's equation is quadratic, 0.0 if all are linear
    (:func:`closure_curvature`); scale: the platform scale of the step measure
    max(|s_x|, |s_y|) + scale |s_phi|.

    Returns:
        (next_step, contraction): a bound on the scaled size of the next Newton step, which
        holds when the contraction factor is <= 1/2.
    """
    reach = step_xy + lever * step_phi
    turn = lever * step_phi * wrench_norm
    residual = 0.5 * (step_phi * turn + curvature * reach * reach)  # bound on |F| after s
    contraction = inverse_norm * (turn + curvature * reach * (2.0 + reach + lever))
    next_step = (1.0 + scale) * inverse_norm * residual * (1.0 + 2.0 * contraction)
    return next_step, contraction


def closure_curvature(design: RobotDesign) -> float:
    """1.0 if a leg's closure equation is quadratic in the attachment point, 0.0 if every
    leg is an RPR with actuated revolute (linear), for :func:`newton_next_step_bound`."""
    return 0.0 if all(leg.kind == ("RPR", 0) for leg in design.legs) else 1.0


def inverse_norm3(a_matrix: np.ndarray) -> np.ndarray:
    """||A^-1||_inf (largest absolute row sum) of (..., 3, 3) matrices, (...)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.abs(adjugate3(a_matrix)).sum(axis=-1).max(axis=-1) / np.abs(det3(a_matrix))


#: Newton's stopping tolerance on a step [m and rad, scaled] (:func:`newton_step_done`).
NEWTON_TOLERANCE = 1e-15


def newton_step_done(design, s0, s1, s2, wrench_norm, inverse_norm, tolerance=NEWTON_TOLERANCE):
    """Where the Newton step (s0, s1, s2), computed at a matrix A, ends the iteration: the step
    is below ``tolerance``, or :func:`newton_next_step_bound` shows that the next one would
    be (the new pose then is within ``tolerance`` of the one the rule "iterate until a step
    is below tolerance" returns, one system evaluation earlier). Components (...) each, with
    wrench_norm = max_i (|A_i0| + |A_i1|) and inverse_norm = ||A^-1||_inf; (...) bool."""
    scale = design.platform_scale
    size = np.maximum(np.abs(s0), np.abs(s1)) + scale * np.abs(s2)
    next_step, contraction = newton_next_step_bound(
        np.abs(s0) + np.abs(s1),
        np.abs(s2),
        wrench_norm,
        inverse_norm,
        design.platform_lever,
        closure_curvature(design),
        scale,
    )
    return (size <= tolerance) | ((contraction <= 0.5) & (next_step <= tolerance))


def direct_kinematics_newton(
    design: RobotDesign,
    q: np.ndarray,
    start: np.ndarray,
    *,
    tolerance: float = NEWTON_TOLERANCE,
    max_iterations: int = 30,
) -> tuple[np.ndarray, np.ndarray]:
    """Newton-Raphson on F(X, q) = 0 from ``start``; the assembly mode is the one of ``start``.

    Args:
        q: (..., 3) active joints; start: (..., 3) initial poses (e.g. nominal + J dq).
        tolerance: stop when a Newton step, or the bound on the step after it
            (:func:`newton_step_done`), is below this [m and rad, scaled].
    Returns:
        poses: (..., 3); converged: (...) bool (step and residual small, finite).
    """
    # Near singularities some iterates blow up to inf/NaN; they are reported as not converged.
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        return _newton(design, q, start, tolerance, max_iterations)


def _newton(design, q, start, tolerance, max_iterations):
    # Each element stops on its own: later iterations only touch the elements still moving
    # (a few stragglers near the 1e-15 rounding floor must not keep the whole batch busy).
    start = np.asarray(start, dtype=float)
    shape = start.shape
    poses = np.array(start, dtype=float, copy=True).reshape(-1, 3)
    q_all = np.broadcast_to(np.asarray(q, dtype=float), shape).reshape(-1, 3)
    scale = design.platform_scale
    active = None  # None: all elements
    for _ in range(max_iterations):
        if active is None:
            current, q_current = poses, q_all
        else:
            current, q_current = poses[active], q_all[active]
        residual, a_matrix, _ = constraint_jacobians(design, current, q_current)
        step = solve3(a_matrix, residual)
        current = current - step
        if active is None:
            poses = current
        else:
            poses[active] = current
        wrench_norm = np.abs(a_matrix[..., :, :2]).sum(axis=-1).max(axis=-1)
        done = newton_step_done(
            design, *np.moveaxis(step, -1, 0), wrench_norm, inverse_norm3(a_matrix), tolerance
        )
        moving = ~done
        active = np.flatnonzero(moving) if active is None else active[moving]
        if not active.size:
            break
    residual = closure_residual(design, poses, q_all)
    converged = np.all(np.isfinite(poses), axis=-1) & (
        np.abs(residual).max(axis=-1) <= 1e-12 * max(scale, 1.0) ** 2
    )
    return poses.reshape(shape), converged.reshape(shape[:-1])


#: Continuation fallback of the direct kinematics (:func:`direct_kinematics_continuation`):
#: the first and largest sub-step, as a fraction of the path, and the smallest one (after
#: halving) before it gives up. Both are powers of two, so the path fractions are exact. The
#: compiled kernel uses the same values.
CONTINUATION_FIRST_STEP = 1.0 / 8.0
CONTINUATION_MIN_STEP = 1.0 / 1024.0


def pose_distance(design: RobotDesign, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|(x, y)_a - (x, y)_b| + platform scale * |phi_a - phi_b| (unwrapped), (...) [m]."""
    offset = a - b
    return np.hypot(offset[..., 0], offset[..., 1]) + design.platform_scale * np.abs(offset[..., 2])


def direct_kinematics_continuation(
    design: RobotDesign, q0: np.ndarray, dq: np.ndarray, nominal: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Direct kinematics at q0 + dq by continuation from the nominal pose (where q = q0).

    The fallback of the first-order start X0 + J dq when Newton from it fails or leaves the
    nominal assembly mode (large joint errors). The joints go from q0 to q0 + dq along the
    straight path q0 + t dq in sub-steps h: Newton at t + h starts from the solution X at t
    plus its first-order step -A^-1 B (h dq). A sub-step is accepted when Newton converges,
    the solution stays within half the first-order step of that prediction, and det A keeps
    its sign at the nominal pose: the path never crosses a Type 2 singularity and ends in the
    nominal assembly mode. A rejected sub-step is halved and tried again; an accepted one
    doubles the next (at most :data:`CONTINUATION_FIRST_STEP`, the first). Below
    :data:`CONTINUATION_MIN_STEP` the element has failed.

    Args:
        q0: (..., 3) joints of the nominal poses; dq: (..., 3) joint errors;
        nominal: (..., 3) the nominal poses (solutions at q0).
    Returns:
        poses: (..., 3), the end of the path (failed: the solution of the last sub-step
        tried); converged: (...) bool.
    """
    shape = np.broadcast_shapes(np.shape(q0), np.shape(dq), np.shape(nominal))
    q0 = np.broadcast_to(np.asarray(q0, dtype=float), shape).reshape(-1, 3)
    dq = np.broadcast_to(np.asarray(dq, dtype=float), shape).reshape(-1, 3)
    nominal = np.broadcast_to(np.asarray(nominal, dtype=float), shape).reshape(-1, 3)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        poses, converged = _continuation(design, q0, dq, nominal)
    return poses.reshape(shape), converged.reshape(shape[:-1])


def continuation_step(design, previous, a_matrix, b_diagonal, q, step, mode):
    """One sub-step of :func:`direct_kinematics_continuation` from solved poses ``previous``
    (n, 3), with their A (n, 3, 3) and B diagonal (n, 3), to the joints ``q`` = theirs +
    ``step`` (n, 3): Newton from the first-order prediction, accepted where it converges
    within half the first-order step of that prediction and det A keeps the sign ``mode``
    (n,) of the nominal assembly mode. Returns solved (n, 3), accepted (n,), and A, B there."""
    predicted = previous - solve3(a_matrix, b_diagonal * step)
    solved, converged = direct_kinematics_newton(design, q, predicted)
    _, a_new, b_new = constraint_jacobians(design, solved, q)
    deviation = pose_distance(design, solved, predicted)
    first_order = pose_distance(design, predicted, previous)
    accepted = converged & (deviation <= 0.5 * first_order + 1e-12) & (np.sign(det3(a_new)) == mode)
    return solved, accepted, a_new, b_new


def _continuation(design, q0, dq, nominal):
    """The adaptive continuation of :func:`direct_kinematics_continuation` on (n, 3) arrays."""
    count = len(nominal)
    _, a_matrix, b_diagonal = constraint_jacobians(design, nominal, q0)
    mode = np.sign(det3(a_matrix))
    poses = np.array(nominal, dtype=float, copy=True)
    done = np.zeros(count, dtype=bool)
    t = np.zeros(count)
    h = np.full(count, CONTINUATION_FIRST_STEP)
    active = np.arange(count)  # elements still on their way; a, b, t, h are theirs
    t, h = t[active], h[active]
    while active.size:
        step = h[:, None] * dq[active]
        q = q0[active] + (t + h)[:, None] * dq[active]
        solved, good, a_new, b_new = continuation_step(
            design, poses[active], a_matrix, b_diagonal, q, step, mode[active]
        )
        poses[active[good]] = solved[good]
        a_matrix = np.where(good[:, None, None], a_new, a_matrix)
        b_diagonal = np.where(good[:, None], b_new, b_diagonal)
        t = np.where(good, t + h, t)
        h = np.where(good, np.minimum(2.0 * h, CONTINUATION_FIRST_STEP), 0.5 * h)
        h = np.minimum(h, 1.0 - t)
        finished = t >= 1.0
        done[active[finished]] = True
        given_up = ~good & (h < CONTINUATION_MIN_STEP)
        poses[active[given_up]] = solved[given_up]
        keep = ~(finished | given_up)
        active, t, h = active[keep], t[keep], h[keep]
        a_matrix, b_diagonal = a_matrix[keep], b_diagonal[keep]
    return poses, done


# -------------------------------------------------------------- singularity measures


def type2_measure(design: RobotDesign, a_matrix: np.ndarray) -> np.ndarray:
    """Signed, dimensionless Type 2 measure det(A_n), (...).

    A_n has the rows of A scaled to unit wrench direction and the moment column divided by the
    platform scale, so |det A_n| <= ~1 for well-conditioned poses and 0 at a Type 2 singularity
    (three wrenches concurrent or parallel). Its sign is the assembly mode's.
    """
    norms = np.linalg.norm(a_matrix[..., :2], axis=-1)  # (..., 3)
    scaled = a_matrix / norms[..., None]
    scaled = scaled * np.array([1.0, 1.0, 1.0 / design.platform_scale])
    return det3(scaled)


def type1_measure(design: RobotDesign, a_matrix: np.ndarray, b_diagonal: np.ndarray) -> np.ndarray:
    """Signed, dimensionless Type 1 measure per leg, (..., 3); 0 at a Type 1 singularity.

    B_ii / |g_i| divided by the leg's length scale (1 for an actuated slider): for a 3-PRR leg
    this is the cosine between link and guide, for an RRR leg the sine of the elbow angle.
    """
    norms = np.linalg.norm(a_matrix[..., :2], axis=-1)
    scales = []
    for leg in design.legs:
        if leg.actuated_is_prismatic:
            scales.append(1.0)
        elif leg.kind == ("RRR", 0):
            scales.append(leg.proximal_length)
        else:
            scales.append(design.base_scale)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):  # inf/NaN: flagged
        return b_diagonal / norms / np.array(scales)
