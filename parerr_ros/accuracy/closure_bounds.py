"""Certified item bounds in the closure form F(s, q) = 0 (:mod:`.closure_enclosures`).

The same statement as :func:`.cell_bounds.item_bounds` (for every nominal pose p0 of a cell and
every joint error dq of a sub-box, the actual pose is the unique one in p0 + d* + [-D, D], and
its error is bounded), proven by Krawczyk's test on the closure equations instead of the inverse
kinematics. With p0 = p_c + u, dq = dq_c + v, q0 = g(p0) and delta = d - d*:

    Phi(delta) = F(p0 + d* + delta, q0 + dq) = Phi(0) + A1 delta,   A1 in A(E, Q),
    Phi(0)     = n + S u + T v,

where n = F(p_c + d*, g(p_c) + dq_c) (Newton's residual), T in B(cell + d*, Q) (the mean value
along v) and S in A(cell + d*, g(cell) + dq_c) + B(cell + d*, g(cell) + dq_c) G(cell) (along u,
G = dg/dp), E = cell + d* + [-D, D], Q = g(cell) + [dq_lo, dq_hi]. With Y = A^-1 at the centre
solution,

    delta = -Y n - Y T v - Y S u + (I - Y A1) delta,
    K = |Y n| + |Y T| r + |Y S| h + |I - Y A(E, Q)| D  <  D

proves a unique delta in [-D, D], inside [-K, K]. Where df_i/dq_i excludes 0 over E x Q, the
solution keeps each leg's working mode (a mode change passes through df_i/dq_i = 0, a Type 1
singularity), so it is the solution of g(s) = q0 + dq that the inverse-kinematics form bounds.
The bound is the affine part d* - Y n - Y mid(T) v - Y mid(S) u maximised over the item's 64
vertices, plus the remainder |Y| rad n + |Y| rad(T) r + |Y| rad(S) h + |I - Y A(E, Q)| K.
"""

from __future__ import annotations

import numpy as np

from .closure_enclosures import closure_derivatives, closure_enclosure, point_closure
from .design import RobotDesign
from .interval_kinematics import gradient_enclosure
from .intervals import Interval
from .intervals import outward_down as _down
from .intervals import outward_up as _up
from .kinematics import adjugate3, det3
from .krawczyk_parts import (
    INFLATION,
    ROUNDING_MARGIN,
    CellReason,
    ItemBounds,
    ItemFrame,
    affine_maxima,
    contraction_magnitude,
    grown_boxes,
    krawczyk_tries,
    mid_radius,
    refusal_reasons,
    remainder_bound,
)

#: A failed test is the cell's fault (halve the cell, not the joint box) where the cell's
#: width makes at least this share of its contraction ratio: halving a cell makes 2 items,
#: splitting a joint box 8.
CELL_SHARE = 0.2

#: Newton steps on the closure equations towards the centre solution d*.
NEWTON_STEPS = 4


def closure_item_bounds(design: RobotDesign, frame: ItemFrame) -> ItemBounds:
    """Closure-form bounds over the items of ``frame`` (:func:`.cell_bounds.item_bounds`), as
    an :class:`ItemBounds` (its reasons by :func:`.krawczyk_parts.refusal_reasons`)."""
    x, y, phi = frame.cell
    count = len(frame.centre)
    centre, half = frame.centre, frame.half
    dq_lo, dq_hi, dq_centre, dq_half = frame.dq_lo, frame.dq_hi, frame.dq_centre, frame.dq_half
    g_lo, g_hi, q_cell = frame.gradient_lo, frame.gradient_hi, frame.joints
    unreachable, degenerate, limits = frame.unreachable, frame.degenerate, frame.limits
    # g(p_c) enclosed, and the target joints g(p_c) + dq_c
    _, _, q_c, _, _ = gradient_enclosure(design, *[Interval.point(v) for v in centre.T])
    target = Interval(_down(q_c.lo + dq_centre), _up(q_c.hi + dq_centre))
    target_mid, target_half = mid_radius(target.lo, target.hi)  # |c| <= target_half

    # d*: F(p_c + d*, g(p_c) + dq_c) = 0 by Newton on the closure equations
    star = centre.copy()
    with np.errstate(all="ignore"):
        _, a_point, b_point = point_closure(design, centre, target_mid)
        star = centre - np.einsum(
            "nij,nj->ni", _inverse(a_point), b_point * dq_centre
        )  # first order: -A^-1 B dq
        for _ in range(NEWTON_STEPS):
            residual, a_point, _ = point_closure(design, star, target_mid)
            star = star - np.einsum("nij,nj->ni", _inverse(a_point), residual)
        _, a_star, _ = point_closure(design, star, target_mid)
        inverse = _inverse(a_star)
    centre_error = star - centre
    usable = np.isfinite(inverse).all(axis=(1, 2)) & np.isfinite(centre_error).all(axis=1)
    centre_error = np.where(usable[:, None], centre_error, 0.0)
    inverse = np.where(usable[:, None, None], inverse, 0.0)
    inverse_abs = np.abs(inverse)
    moved = centre + centre_error
    # |I - Y A(e, q_e)| at e = p_c + d*, q_e = mid of g(p_c) + dq_c, enclosed
    e_lo, e_hi = closure_enclosure(
        design, *[Interval.point(v) for v in moved.T], Interval.point(target_mid), residual=False
    ).a_bounds()
    at_centre = contraction_magnitude(inverse, e_lo, e_hi)

    # n = F(p_c + d*, g(p_c) + dq_c), enclosed
    at_star = closure_enclosure(design, *[Interval.point(v) for v in moved.T], target)
    n_lo, n_hi = at_star.residual_bounds()
    n_mid, n_rad = mid_radius(n_lo, n_hi)
    residual_image = np.einsum("nij,nj->ni", inverse, n_mid)
    residual_spread = np.einsum("nij,nj->ni", inverse_abs, n_rad)

    # T over (cell + d*, Q); S from the derivatives of A and B over the segments
    # (p, g(p)) -> (p + d*, g(p) + dq_c), p in the cell (it vanishes with d* and dq_c)
    shifted = [
        Interval(_down(v.lo + centre_error[:, k]), _up(v.hi + centre_error[:, k]))
        for k, v in enumerate((x, y, phi))
    ]
    joints_all = Interval(
        _down(np.minimum(q_cell.lo + dq_lo, target.lo)),
        _up(np.maximum(q_cell.hi + dq_hi, target.hi)),
    )
    t_lo, t_hi = closure_enclosure(design, *shifted, joints_all, residual=False).b_bounds()
    t_mid, t_rad = mid_radius(t_lo, t_hi)
    s_mid, s_rad = _slope(design, x, y, phi, centre_error, q_cell, dq_centre, g_lo, g_hi)
    g_interval = Interval(g_lo, g_hi)

    joint_coefficient = -inverse * t_mid[:, None, :]  # -Y mid(T)
    joint_spread = inverse_abs * t_rad[:, None, :]  # |Y| rad(T)
    slope = inverse @ s_mid  # Y mid(S)
    slope_spread = inverse_abs @ s_rad + ROUNDING_MARGIN * (inverse_abs @ np.abs(s_mid))
    linear_abs = np.einsum("nij,nj->ni", np.abs(joint_coefficient) + joint_spread, dq_half)
    fixed = (
        np.abs(residual_image)
        + residual_spread
        + linear_abs
        + np.einsum("nij,nj->ni", np.abs(slope) + slope_spread, half)
        + ROUNDING_MARGIN
        * (
            np.einsum("nij,nj->ni", inverse_abs, np.abs(n_mid))
            + np.einsum("nij,nj->ni", inverse_abs * np.abs(t_mid)[:, None, :], dq_half)
        )
    ) * (1.0 + ROUNDING_MARGIN)

    cell_limited = np.full(count, np.nan)  # the items that never reach the test: not said

    def contraction_at(index, trial):
        grown = grown_boxes((x, y, phi), centre_error, index, trial)
        magnitude, cell_part, mode_kept = _contraction(
            design,
            inverse[index],
            grown,
            joints_all[index],
            at_centre[index],
            g_interval[index],
            half[index],
            trial,
            target_half[index],
            dq_half[index],
        )
        # which a failed test is more limited by: the cell's width, or the joint box's image;
        # a try whose box reaches a possible mode change (near a Type 1 singularity, or a
        # trial box grown too far) says nothing: the last try that did, or the other form's
        # rule, decides
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            ratio = fixed[index] / trial + np.einsum("nij,nj->ni", magnitude, trial) / trial
            cell_ratio = (np.einsum("nij,nj->ni", cell_part, trial) / trial).max(axis=1)
            by_cell = cell_ratio >= CELL_SHARE * ratio.max(axis=1)
        cell_limited[index] = np.where(mode_kept, by_cell.astype(float), cell_limited[index])
        return magnitude, mode_kept

    pending = usable & ~(unreachable | degenerate | limits) & np.isfinite(fixed).all(axis=1)
    outcome = krawczyk_tries(fixed, pending, contraction_at, frame.least_box)
    proven = outcome.proven
    remainder = remainder_bound(
        (
            residual_spread,
            np.einsum("nij,nj->ni", joint_spread, dq_half),
            np.einsum("nij,nj->ni", slope_spread, half),
        ),
        outcome,
    )
    position, orientation = affine_maxima(
        centre_error - residual_image, joint_coefficient, slope, half, dq_half, remainder
    )
    joint_reach = INFLATION * (linear_abs + np.abs(residual_image) + residual_spread)
    # a leg whose B_i may vanish over (cell + d*, Q): its inverse kinematics may degenerate
    type1 = ((t_lo <= 0.0) & (t_hi >= 0.0)).any(axis=1) | ~np.isfinite(t_lo + t_hi).all(axis=1)
    reason = refusal_reasons(design, frame, proven, type1)
    proven = reason == CellReason.CERTIFIED
    return ItemBounds(
        reason=reason,
        position=np.where(proven, position, np.nan),
        orientation=np.where(proven, orientation, np.nan),
        centre_error=centre_error,
        box_radius=outcome.box_radius,
        enclosure_radius=outcome.enclosure_radius,
        joint_reach=joint_reach,
        cell_limited=np.where(proven, np.nan, cell_limited),
    )


def _slope(design, x, y, phi, centre_error, q_cell, dq_centre, g_lo, g_hi):
    """mid and radius (N, 3, 3) of S, the slope in u of F(p + d*, g(p) + dq_c) over the cell:
    S(p) = [A(p + d*, g(p) + dq_c) - A(p, g(p))] + [B(p + d*, g(p) + dq_c) - B(p, g(p))] G(p)
    (A + B G vanishes at closed poses), each difference a mean value of the derivatives of A and
    B over the hull of (cell, g(cell)) and (cell + d*, g(cell) + dq_c)."""
    hull = [
        Interval(
            _down(np.minimum(v.lo, v.lo + centre_error[:, k])),
            _up(np.maximum(v.hi, v.hi + centre_error[:, k])),
        )
        for k, v in enumerate((x, y, phi))
    ]
    joints = Interval(
        _down(np.minimum(q_cell.lo, q_cell.lo + dq_centre)),
        _up(np.maximum(q_cell.hi, q_cell.hi + dq_centre)),
    )
    jets = closure_derivatives(design, *hull, joints)
    a_pose = Interval(*jets.a_by_pose)  # (N, i, j, k)
    a_joint = Interval(*jets.a_by_joint)  # (N, i, j)
    b_pose = Interval(*jets.b_by_pose)  # (N, i, k)
    b_joint = Interval(*jets.b_by_joint)  # (N, i)
    change_a = a_joint * dq_centre[:, :, None]
    change_b = b_joint * dq_centre
    for k in range(3):
        change_a = change_a + a_pose[:, :, :, k] * centre_error[:, k, None, None]
        change_b = change_b + b_pose[:, :, k] * centre_error[:, k, None]
    slope = change_a + Interval(change_b.lo[:, :, None], change_b.hi[:, :, None]) * Interval(
        g_lo, g_hi
    )
    return mid_radius(slope.lo, slope.hi)


def _contraction(design, inverse, grown, joints, at_centre, gradient, half, trial, c_half, r):
    """(M, its part from the cell's width (N, 3, 3), mode kept (N,)): M bounds |I - Y A1| for
    the mean values A1 of A over the segments from p0 + d* to p0 + d* + delta at q0 + dq, over
    the items; mode kept where every B_i excludes 0 over the boxes (each leg keeps its working
    mode). A1 - A(e, q_e) is a mean of
    sum_k dA/ds_k (u + t delta)_k + sum_i dA/dq_i (G u + c + v)_i, so
    |I - Y A1| <= |I - Y A(e, q_e)| + sum_k |Y N_k| h_k + sum_k |Y dA/ds_k| D_k
    + sum_i |Y_.i| |dA_i./dq_i| (|c_i| + r_i), with N_k = dA/ds_k + dA/dq G_.k: the products
    with Y keep the cancellations between the legs that a plain enclosure of A over the box
    loses."""
    jets = closure_derivatives(design, *grown, joints)
    mode_kept = ((jets.b[0] > 0.0) | (jets.b[1] < 0.0)).all(axis=1)
    a_pose = Interval(*jets.a_by_pose)  # (N, i, j, k)
    a_joint = Interval(*jets.a_by_joint)  # (N, i, j)
    inverse_abs = np.abs(inverse)

    def image(lo, hi):  # |Y M| over M in [lo, hi] (N, i, j) -> (N, m, j), rounded up
        mid, rad = mid_radius(lo, hi)
        # the margin on |Y| |mid| covers the rounding of Y mid; the last factor that of the
        # sums, also of distributing |Y| over rad + margin |mid|
        return (np.abs(inverse @ mid) + inverse_abs @ (rad + ROUNDING_MARGIN * np.abs(mid))) * (
            1.0 + ROUNDING_MARGIN
        )

    total = at_centre.copy()
    cell_part = np.zeros_like(at_centre)
    for k in range(3):
        coupled = a_pose[:, :, :, k] + a_joint * Interval(
            gradient.lo[:, :, k : k + 1], gradient.hi[:, :, k : k + 1]
        )
        term = image(coupled.lo, coupled.hi) * half[:, None, k : k + 1]
        cell_part = cell_part + term
        total = total + term
        total = (
            total + image(a_pose.lo[:, :, :, k], a_pose.hi[:, :, :, k]) * trial[:, None, k : k + 1]
        )
    joint_magnitude = np.maximum(np.abs(a_joint.lo), np.abs(a_joint.hi))  # (N, i, j)
    total = total + np.einsum("nmi,nij,ni->nmj", inverse_abs, joint_magnitude, _up(c_half + r)) * (
        1.0 + ROUNDING_MARGIN
    )
    total = total * (1.0 + ROUNDING_MARGIN)
    return np.where(np.isfinite(total), total, np.inf), cell_part, mode_kept


def _inverse(m):
    """Y = m^-1 (N, 3, 3) by the adjugate: any real matrix is valid, its accuracy only makes
    the test tighter."""
    return adjugate3(m) / det3(m)[:, None, None]
