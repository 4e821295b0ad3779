"""Certified upper bounds of the local maximum errors over a cell of nominal poses.

A cell is a box of nominal poses ``[x] x [y] x [phi]``. For every nominal pose p0 in it and every
joint-error vector dq in the input-error box B (|dq_i| <= eps_i), the actual pose p0 + d solves
g(p0 + d) = g(p0) + dq, where g is the inverse kinematics in the design's working modes. With
Y = (dg/dp)^-1 at the cell's centre and G(E) an interval enclosure of dg/dp over the box
E = cell + [-D, D], Krawczyk's test

    |Y| eps + |I - Y G(E)| D  <  D   (componentwise, K below)

proves, for every p0 and dq at once, that the solution d in [-D, D] exists, is unique (the
assembly mode reached continuously from p0: no other solution nearby, no Type 2 singularity in
E) and lies in [-K, K]. The mean value theorem gives d = Y dq + (I - Y G~) d with G~ in G(E), so

    |d_xy|  <=  max over the corners c of B of |(Y c)_xy|  +  |rho_xy|,
    |d_phi| <=  sum_j |Y_phi,j| eps_j + rho_phi,            rho = |I - Y G(E)| K.

The first term is the linear part, whose maximum over the box is at a corner (a norm of a
linear map is convex); the second is the certified remainder. Rounding is covered by the
outward-rounded enclosure (:mod:`.intervals`) and a relative margin of
:data:`ROUNDING_MARGIN` on the few floating-point sums of nonnegative terms that follow it
(their error is below 4 ulp, 1e-15). The derivation and its assumptions are in
``docs/certified-bound.md``.

A cell gets no bound (a reason instead) where g or its derivative cannot be enclosed (a leg
cannot reach, or a Type 1 singularity may lie in E), the joint box may leave the joint limits,
or the test fails (a Type 2 singularity nearby, or the cell too large for the test).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from .design import RobotDesign
from .interval_kinematics import (
    gradient_enclosure,
    hessian_enclosure,
    joint_difference,
    limits_crossed,
    point_jacobian,
)
from .intervals import Interval
from .intervals import outward_down as _down
from .intervals import outward_up as _up
from .kinematics import det3

#: Relative margin on the floating-point sums after the interval enclosure (see module doc).
ROUNDING_MARGIN = 1e-13

#: Krawczyk tries per cell (each inflates the trial box D by :data:`INFLATION`).
KRAWCZYK_TRIES = 4
INFLATION = 1.5


class CellReason(enum.IntEnum):
    """Why a cell has no bound (0: it has one). Ordered by precedence when several apply."""

    CERTIFIED = 0
    UNREACHABLE = 1
    JOINT_LIMITS = 2
    TYPE1 = 3
    TYPE2 = 4
    NOT_PROVEN = 5

    @property
    def label(self) -> str:
        return _LABELS[self]


_LABELS = {
    CellReason.CERTIFIED: "certified",
    CellReason.UNREACHABLE: "unreachable pose (a leg cannot reach)",
    CellReason.JOINT_LIMITS: "joint limits crossed",
    CellReason.TYPE1: "Type 1 singularity (a leg's inverse kinematics degenerates)",
    CellReason.TYPE2: "Type 2 singularity (det of dg/dp changes sign)",
    CellReason.NOT_PROVEN: "uniqueness of the assembly-mode solution not provable",
}


#: Newton steps (in joint space, with the point inverse) towards the centre solution.
NEWTON_STEPS = 5

_CORNER_SIGNS = np.array([[1.0 if (i >> b) & 1 else -1.0 for b in range(3)] for i in range(8)])


@dataclass(frozen=True)
class ItemBounds:
    """Bounds over N items, each a cell of nominal poses times a sub-box of joint errors.

    Attributes:
        reason: (N,) :class:`CellReason` codes; the bounds hold where it is CERTIFIED.
        position, orientation: (N,) upper bounds of |d_xy| [m] and |d_phi| [rad] over the item.
        centre_error: (N, 3) d*, the error at the item's centre (nominal pose and joint errors).
        box_radius: (N, 3) D: for every (p0, dq) of the item the actual pose is the only one in
            p0 + d* + [-D, D] [m, m, rad].
        enclosure_radius: (N, 3) K <= D: it lies in p0 + d* + [-K, K].
        joint_reach: (N, 3) the trial radius D that the joint sub-box alone asks for,
            INFLATION (|Y| r + |Y n|) [m, m, rad]: against the cell's half widths, it says
            whether a failed test is the cell's width or the joint box's.
    """

    reason: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    centre_error: np.ndarray
    box_radius: np.ndarray
    enclosure_radius: np.ndarray
    joint_reach: np.ndarray


def item_bounds(
    design: RobotDesign, cells: np.ndarray, dq_lo: np.ndarray, dq_hi: np.ndarray
) -> ItemBounds:
    """Certified bounds over items: ``cells`` (N, 6) as x_lo, x_hi, y_lo, y_hi, phi_lo,
    phi_hi [m, rad] and joint-error sub-boxes ``dq_lo``, ``dq_hi`` (N, 3) [rad or m].

    With d* the error at the item's centre (p_c, dq_c), u = p0 - p_c, v = dq - dq_c and
    Y = (dg/dp)^-1 at p_c + d*, the error of (p0, dq) is d = d* + delta, where

        delta = Y (v - n - S u) + (I - Y G1) delta,

    n = g(p_c + d*) - g(p_c) - dq_c (Newton's residual), S u = w(u) - w(0) for
    w(u) = g(p0 + d*) - g(p0), and G1 in G(E), E = cell + d* + [-D, D]. The slope S lies in
    sum_k H_k d*_k (H_k = d(dg/dp)/dp_k over the hull of cell and cell + d*), so Y S = P + [-R, R]
    with P a point matrix; and |I - Y G(E)| has a plain and a mean-value enclosure (about the
    centre of E, with H_k over E), of which the smaller is used. Krawczyk's test

        K = |Y n| + |P| h + R h + |Y| r + |I - Y G(E)| D  <  D

    proves that delta is unique in [-D, D] and lies in [-K, K]. The bound is the largest norm
    of the affine part d* - Y n + Y v - P u over the 64 vertices of the item (u, v), plus the
    remainder |Y| rad n + R h + |I - Y G(E)| K.
    """
    count = cells.shape[0]
    x, y, phi = (Interval.hull(cells[:, 2 * k], cells[:, 2 * k + 1]) for k in range(3))
    centre = np.stack([x.mid, y.mid, phi.mid], axis=1)
    half = np.stack([_half_width(v) for v in (x, y, phi)], axis=1)  # h
    dq_centre = 0.5 * (dq_lo + dq_hi)
    dq_half = _up(np.maximum(dq_hi - dq_centre, dq_centre - dq_lo))  # r

    b_lo, b_hi, q_cell, unreachable, degenerate = gradient_enclosure(design, x, y, phi)
    limits = limits_crossed(design, q_cell)

    # d*: g(p_c + d*) = g(p_c) + dq_c, by Newton in joint space
    _, q_centre, inverse = point_jacobian(design, centre)
    target = Interval(q_centre.lo + dq_centre, q_centre.hi + dq_centre)
    with np.errstate(invalid="ignore", over="ignore"):
        star = centre + np.einsum("nij,nj->ni", inverse, dq_centre)
        for _ in range(NEWTON_STEPS):
            _, q_star, inverse = point_jacobian(design, star)
            star = star - np.einsum(
                "nij,nj->ni", inverse, joint_difference(design, q_star, target).mid
            )
        _, _, inverse = point_jacobian(design, star)
        centre_error = star - centre
    usable = np.isfinite(inverse).all(axis=(1, 2)) & np.isfinite(centre_error).all(axis=1)
    centre_error = np.where(usable[:, None], centre_error, 0.0)
    inverse = np.where(usable[:, None, None], inverse, 0.0)
    inverse_abs = np.abs(inverse)
    moved_point = centre + centre_error  # p_c + d*, the centre of E and Y's point

    # n = g(p_c + d*) - g(p_c) - dq_c, from an enclosure of g at the float point p_c + d*
    m_lo, m_hi, q_moved, _, _ = gradient_enclosure(
        design, *[Interval.point(v) for v in moved_point.T]
    )
    at_centre = _contraction_magnitude(inverse, m_lo, m_hi)  # |I - Y G(p_c + d*)|
    residual = joint_difference(design, q_moved, target)
    residual_mid = residual.mid
    residual_image = np.einsum("nij,nj->ni", inverse, residual_mid)  # Y n
    residual_spread = np.einsum("nij,nj->ni", inverse_abs, _half_width(residual))

    slope, slope_radius, slope_degenerate = _slope_image(
        design, inverse, x, y, phi, centre_error, b_lo, b_hi
    )
    slope_abs = np.abs(slope)
    linear_abs = np.einsum("nij,nj->ni", inverse_abs, dq_half)  # |Y| r
    fixed = (
        np.abs(residual_image)
        + residual_spread
        + np.einsum("nij,nj->ni", slope_abs + slope_radius, half)
        + linear_abs
        + ROUNDING_MARGIN
        * (
            np.einsum("nij,nj->ni", inverse_abs, np.abs(residual_mid))
            + np.einsum("nij,nj->ni", slope_abs, half)
        )
    ) * (1.0 + ROUNDING_MARGIN)

    trial = INFLATION * fixed + 1e-300
    proven = np.zeros(count, dtype=bool)
    box_radius = np.full((count, 3), np.nan)
    enclosure_radius = np.full((count, 3), np.nan)
    contraction = np.full((count, 3, 3), np.nan)
    pending = usable & ~(unreachable | degenerate | limits | slope_degenerate)
    pending &= np.isfinite(fixed).all(axis=1)
    for _ in range(KRAWCZYK_TRIES):
        index = np.flatnonzero(pending)
        if index.size == 0:
            break
        grown = [
            Interval(
                _down(v.lo[index] + centre_error[index, k] - trial[index, k]),
                _up(v.hi[index] + centre_error[index, k] + trial[index, k]),
            )
            for k, v in enumerate((x, y, phi))
        ]
        magnitude, e_degenerate = _contraction_over(
            design, inverse[index], grown, moved_point[index], at_centre[index]
        )
        radius = (fixed[index] + np.einsum("nij,nj->ni", magnitude, trial[index])) * (
            1.0 + ROUNDING_MARGIN
        )
        ok = ~e_degenerate & np.isfinite(radius).all(axis=1) & (radius < trial[index]).all(1)
        done = index[ok]
        proven[done] = True
        box_radius[done] = trial[done]
        enclosure_radius[done] = radius[ok]
        contraction[done] = magnitude[ok]
        pending[done] = False
        retry = index[~ok]
        bigger = np.where(np.isfinite(radius[~ok]), radius[~ok], 0.0)
        trial[retry] = INFLATION * np.maximum(bigger, trial[retry])

    remainder = (
        residual_spread
        + np.einsum("nij,nj->ni", slope_radius, half)
        + np.einsum("nij,nj->ni", contraction, enclosure_radius)
    ) * (1.0 + ROUNDING_MARGIN)
    position, orientation = _affine_maxima(
        centre_error - residual_image, inverse, slope, half, dq_half, remainder
    )
    joint_reach = INFLATION * (linear_abs + np.abs(residual_image) + residual_spread)

    reason = np.zeros(count, dtype=np.int8)
    reason[~proven] = CellReason.NOT_PROVEN
    unproven = np.flatnonzero(~proven)
    if unproven.size:
        changes = _determinant_sign_changes(design, x[unproven], y[unproven], phi[unproven])
        reason[unproven[changes]] = CellReason.TYPE2
    reason[degenerate | (slope_degenerate & ~proven)] = CellReason.TYPE1
    reason[limits] = CellReason.JOINT_LIMITS
    reason[unreachable] = CellReason.UNREACHABLE
    proven = reason == CellReason.CERTIFIED
    return ItemBounds(
        reason=reason,
        position=np.where(proven, position, np.nan),
        orientation=np.where(proven, orientation, np.nan),
        centre_error=centre_error,
        box_radius=box_radius,
        enclosure_radius=enclosure_radius,
        joint_reach=joint_reach,
    )


def _slope_image(design, inverse, x, y, phi, centre_error, b_lo, b_hi):
    """Y S = P + [-R, R] for the slopes S of u -> g(p_c + u + d*) - g(p_c + u) over the cell:
    (P (N, 3, 3), R (N, 3, 3), degenerate (N,)).

    S lies in sum_k H_k d*_k, H_k = d(dg/dp)/dp_k over the hull of cell and cell + d* (each
    entry of G(p + d*) - G(p) is a mean value of its gradient along the segment); where that
    enclosure cannot be made, P = 0 and R = |Y| |G(cell + d*) - G(cell)| (plain enclosures)."""
    hull = [
        Interval(
            _down(np.minimum(v.lo, v.lo + centre_error[:, k])),
            _up(np.maximum(v.hi, v.hi + centre_error[:, k])),
        )
        for k, v in enumerate((x, y, phi))
    ]
    h_lo, h_hi, _, _, _ = hessian_enclosure(design, *hull)
    h_mid = 0.5 * (h_lo + h_hi)
    h_rad = _up(np.maximum(h_hi - h_mid, h_mid - h_lo))
    error_abs = np.abs(centre_error)
    along_mid = np.einsum("nijk,nk->nij", h_mid, centre_error)
    along_rad = (
        np.einsum("nijk,nk->nij", h_rad, error_abs)
        + ROUNDING_MARGIN * np.einsum("nijk,nk->nij", np.abs(h_mid), error_abs)
    ) * (1.0 + ROUNDING_MARGIN)
    inverse_abs = np.abs(inverse)
    slope = inverse @ along_mid
    slope_radius = (
        inverse_abs @ along_rad + ROUNDING_MARGIN * (inverse_abs @ np.abs(along_mid))
    ) * (1.0 + ROUNDING_MARGIN)
    hessian_ok = np.isfinite(slope).all(axis=(1, 2)) & np.isfinite(slope_radius).all(axis=(1, 2))

    slope = np.where(hessian_ok[:, None, None], slope, 0.0)
    degenerate = np.zeros(len(slope), dtype=bool)
    fallback = np.flatnonzero(~hessian_ok)
    if fallback.size:
        moved = [
            Interval(
                _down(v.lo[fallback] + centre_error[fallback, k]),
                _up(v.hi[fallback] + centre_error[fallback, k]),
            )
            for k, v in enumerate((x, y, phi))
        ]
        a_lo, a_hi, _, _, degenerate[fallback] = gradient_enclosure(design, *moved, joints=False)
        # |G_a - G_b| bound
        change = np.maximum(np.abs(a_hi - b_lo[fallback]), np.abs(a_lo - b_hi[fallback]))
        slope_radius[fallback] = (inverse_abs[fallback] @ change) * (1.0 + ROUNDING_MARGIN)
    return slope, slope_radius, degenerate


def _contraction_over(design, inverse, grown, centre_point, at_centre):
    """An upper bound of |I - Y G(p)| over the boxes ``grown`` (x, y, phi Intervals), (N, 3, 3):
    the smaller of the plain enclosure and the mean-value one about ``centre_point`` (N, 3),
    a point of each box: G(p) in G(c) + sum_k H_k(E) (p - c)_k, with |I - Y G(c)| bounded by
    ``at_centre``. Also (N,) degenerate."""
    h_lo, h_hi, e_lo, e_hi, degenerate = hessian_enclosure(design, *grown)
    plain = _contraction_magnitude(inverse, e_lo, e_hi)
    reach = np.stack(
        [
            _up(np.maximum(v.hi - centre_point[:, k], centre_point[:, k] - v.lo))
            for k, v in enumerate(grown)
        ],
        axis=1,
    )
    h_mid = 0.5 * (h_lo + h_hi)
    h_rad = _up(np.maximum(h_hi - h_mid, h_mid - h_lo))
    inverse_abs = np.abs(inverse)
    # |Y H_k| <= |Y mid H_k| + |Y| rad H_k, summed over k with the box's reach along p_k
    product = np.einsum("nil,nljk->nijk", inverse, h_mid)
    spread = np.einsum("nil,nljk->nijk", inverse_abs, h_rad + ROUNDING_MARGIN * np.abs(h_mid))
    mean_value = at_centre + np.einsum(
        "nijk,nk->nij", (np.abs(product) + spread) * (1.0 + ROUNDING_MARGIN), reach
    ) * (1.0 + ROUNDING_MARGIN)
    mean_value = np.where(np.isfinite(mean_value), mean_value, np.inf)
    return np.minimum(plain, mean_value), degenerate


def _affine_maxima(constant, inverse, slope, half, dq_half, remainder):
    """Upper bounds of |d_xy| and |d_phi| over an item, d = constant + Y v - P u + rho with
    |u| <= h, |v| <= r, |rho| <= remainder: the affine part's largest norm is at one of the 64
    vertices (a norm of an affine map is convex), and each sum is rounded up."""
    signs = _CORNER_SIGNS
    joint_corners = np.einsum("nij,nvj->nvi", inverse, dq_half[:, None, :] * signs)  # (N, 8, 3)
    pose_corners = np.einsum("nij,nvj->nvi", slope, half[:, None, :] * signs)  # (N, 8, 3)
    planar_sq = sum(
        (
            constant[:, None, None, axis]
            + joint_corners[:, :, None, axis]
            - pose_corners[:, None, :, axis]
        )
        ** 2
        for axis in (0, 1)
    )  # (N, 8, 8): the squared planar norm at each vertex pair
    planar = np.sqrt(planar_sq.reshape(len(constant), -1).max(axis=1))
    scale = (
        np.abs(constant)
        + np.einsum("nij,nj->ni", np.abs(inverse), dq_half)
        + np.einsum("nij,nj->ni", np.abs(slope), half)
    )
    position = (
        planar
        + np.hypot(remainder[:, 0], remainder[:, 1])
        + ROUNDING_MARGIN * np.hypot(scale[:, 0], scale[:, 1])
    ) * (1.0 + ROUNDING_MARGIN)
    orientation = (scale[:, 2] + remainder[:, 2] + ROUNDING_MARGIN * scale[:, 2]) * (
        1.0 + ROUNDING_MARGIN
    )
    return position, orientation


def _half_width(interval: Interval) -> np.ndarray:
    """An upper bound of the distance from ``interval.mid`` to either end."""
    mid = interval.mid
    return _up(np.maximum(interval.hi - mid, mid - interval.lo))


def _determinant_sign_changes(design, x, y, phi) -> np.ndarray:
    """(N,) True where det(dg/dp) has other signs at the cell's vertices than at its centre:
    the cell then holds a Type 2 singularity (or a Type 1 one, flagged first), by continuity."""
    centre = [Interval.point(v.mid) for v in (x, y, phi)]
    c_lo, c_hi, _, _, _ = gradient_enclosure(design, *centre, joints=False)
    det_centre = det3(0.5 * (c_lo + c_hi))
    changes = np.zeros(det_centre.shape, dtype=bool)
    for vx in (x.lo, x.hi):
        for vy in (y.lo, y.hi):
            for vphi in (phi.lo, phi.hi):
                vertex = [Interval.point(v) for v in (vx, vy, vphi)]
                g_lo, g_hi, _, _, _ = gradient_enclosure(design, *vertex, joints=False)
                changes |= det3(0.5 * (g_lo + g_hi)) * det_centre < 0.0
    return changes


def _contraction_magnitude(inverse: np.ndarray, g_lo: np.ndarray, g_hi: np.ndarray) -> np.ndarray:
    """An upper bound of |I - Y G| over G in [g_lo, g_hi], (N, 3, 3), rounding included:
    |I - Y G_mid| + |Y| G_rad, plus a margin covering the float products and sums."""
    g_mid = 0.5 * (g_lo + g_hi)
    g_rad = _up(np.maximum(g_hi - g_mid, g_mid - g_lo))
    identity = np.eye(3)
    inverse_abs = np.abs(inverse)
    magnitude = np.abs(identity - inverse @ g_mid) + inverse_abs @ g_rad
    rounding = ROUNDING_MARGIN * (identity + inverse_abs @ np.abs(g_mid) + inverse_abs @ g_rad)
    return (magnitude + rounding) * (1.0 + ROUNDING_MARGIN)
