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
    joint_difference,
    limits_crossed,
    point_jacobian,
    pose_boxes,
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


def _krawczyk(design, centre, inverse, difference_mid, difference_rad, trial):
    """Krawczyk's test on X = centre +- D for the equations g(p) = v, v in an interval V with
    g(centre) - V = difference (mid, rad), all (N, 3). Returns (proven (N,), K radius about
    the point centre - Y mid (N, 3), that point (N, 3), |I - Y G(X)| (N, 3, 3))."""
    shift = np.einsum("nij,nj->ni", inverse, difference_mid)
    shift_rad = np.abs(inverse) @ difference_rad[..., None]
    shift_rad = shift_rad[..., 0]
    rounding = ROUNDING_MARGIN * (np.abs(inverse) @ np.abs(difference_mid)[..., None])[..., 0]
    g_lo, g_hi, _, _, degenerate = gradient_enclosure(
        design, *pose_boxes(centre, trial), joints=False
    )
    magnitude = _contraction_magnitude(inverse, g_lo, g_hi)
    radius = (shift_rad + rounding + np.einsum("nij,nj->ni", magnitude, trial)) * (
        1.0 + ROUNDING_MARGIN
    )
    reach = (np.abs(shift) + radius) * (1.0 + ROUNDING_MARGIN)
    proven = ~degenerate & np.isfinite(reach).all(axis=1) & (reach < trial).all(axis=1)
    return proven, radius, centre - shift, magnitude


#: Newton steps (in joint space, with the point inverse) towards the centre solution.
NEWTON_STEPS = 8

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
        dq_image: (N, 3) |Y_j| r_j, the size in pose space of each joint-error half width
            (position part [m]; for choosing what to halve).
    """

    reason: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    centre_error: np.ndarray
    box_radius: np.ndarray
    enclosure_radius: np.ndarray
    dq_image: np.ndarray


def item_bounds(
    design: RobotDesign, cells: np.ndarray, dq_lo: np.ndarray, dq_hi: np.ndarray
) -> ItemBounds:
    """Certified bounds over items: ``cells`` (N, 6) as x_lo, x_hi, y_lo, y_hi, phi_lo,
    phi_hi [m, rad] and joint-error sub-boxes ``dq_lo``, ``dq_hi`` (N, 3) [rad or m].

    With d* the error at the item's centre (p_c, dq_c) and Y = (dg/dp)^-1 at p_c + d*, the
    error of (p0, dq) is d = d* + delta where g(p0 + d* + delta) - g(p0) = dq. By the mean value
    theorem, w = g(p0 + d*) - g(p0) lies in G2 d* (G2 over the hull of cell and cell + d*) and
    in dq_c + n + (G_a - G_b)(p0 - p_c) (n = g(p_c + d*) - g(p_c) - dq_c, Newton's residual,
    G_a over cell + d*, G_b over the cell): in the intersection [w] of both enclosures. With
    g(p0 + d* + delta) - g(p0 + d*) = G1 delta, G1 in G(E), E = cell + d* + [-D, D]:

        delta = Y (dq - dq_c) + c0 + rho,  c0 = Y (dq_c - mid [w]),
        |rho| <= s + |I - Y G(E)| K,  s = |Y| rad [w],

    and Krawczyk's test |c0| + |Y| r + s + |I - Y G(E)| D = K < D
    proves that delta is unique in [-D, D] and lies in [-K, K]. The bound is the largest norm
    of d* + c0 + Y (dq - dq_c) over the 8 corners of the sub-box, plus |rho|.
    """
    count = cells.shape[0]
    x, y, phi = (Interval.hull(cells[:, 2 * k], cells[:, 2 * k + 1]) for k in range(3))
    centre = np.stack([x.mid, y.mid, phi.mid], axis=1)
    dq_centre = 0.5 * (dq_lo + dq_hi)
    dq_half = _up(np.maximum(dq_hi - dq_centre, dq_centre - dq_lo))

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
    inverse_abs = np.abs(inverse)
    usable = np.isfinite(inverse).all(axis=(1, 2)) & np.isfinite(centre_error).all(axis=1)
    centre_error = np.where(usable[:, None], centre_error, 0.0)
    inverse = np.where(usable[:, None, None], inverse, 0.0)
    inverse_abs = np.abs(inverse)

    # w = g(p0 + d*) - g(p0) over the cell, enclosed two ways and intersected:
    # (1) one mean value over the hull of cell and cell + d*: w in G2 d* (tight for small d*);
    # (2) w = dq_c + n + (G_a - G_b)(p0 - p_c), n = g(p_c + d*) - g(p_c) - dq_c Newton's
    #     residual, G_a in G(cell + d*), G_b in G(cell) (tight for small cells: it shrinks with
    #     the cell, not with |d*|^2, so large errors near singularities still get tight bounds)
    half = np.stack([_half_width(v) for v in (x, y, phi)], axis=1)
    error_abs = np.abs(centre_error)
    hull = [
        Interval(
            _down(np.minimum(v.lo, v.lo + centre_error[:, k])),
            _up(np.maximum(v.hi, v.hi + centre_error[:, k])),
        )
        for k, v in enumerate((x, y, phi))
    ]
    g2_lo, g2_hi, _, _, hull_degenerate = gradient_enclosure(design, *hull, joints=False)
    g2_mid = 0.5 * (g2_lo + g2_hi)
    g2_rad = _up(np.maximum(g2_hi - g2_mid, g2_mid - g2_lo))
    first_mid = np.einsum("nij,nj->ni", g2_mid, centre_error)
    first_rad = (
        np.einsum("nij,nj->ni", g2_rad, error_abs)
        + ROUNDING_MARGIN * np.einsum("nij,nj->ni", np.abs(g2_mid), error_abs)
    ) * (1.0 + ROUNDING_MARGIN)
    moved = [
        Interval(_down(v.lo + centre_error[:, k]), _up(v.hi + centre_error[:, k]))
        for k, v in enumerate((x, y, phi))
    ]
    a_lo, a_hi, _, _, moved_degenerate = gradient_enclosure(design, *moved, joints=False)
    slope_change = np.maximum(np.abs(a_hi - b_lo), np.abs(a_lo - b_hi))  # |G_a - G_b| bound
    # g at p_c + d* as the exact sum (a tiny box: the float sum is rounded)
    moved_point = centre + centre_error
    _, _, q_moved, _, _ = gradient_enclosure(
        design,
        *[Interval(_down(moved_point[:, k]), _up(moved_point[:, k])) for k in range(3)],
    )
    newton_residual = joint_difference(design, q_moved, target)
    second_mid = dq_centre + newton_residual.mid
    second_rad = (
        _half_width(newton_residual)
        + np.einsum("nij,nj->ni", slope_change, half)
        + ROUNDING_MARGIN * np.abs(second_mid)
    ) * (1.0 + ROUNDING_MARGIN)
    w_lo = _down(np.maximum(first_mid - first_rad, second_mid - second_rad))
    w_hi = _up(np.minimum(first_mid + first_rad, second_mid + second_rad))
    w_mid = 0.5 * (w_lo + w_hi)
    w_rad = _up(np.maximum(w_hi - w_mid, w_mid - w_lo))
    offset = np.einsum("nij,nj->ni", inverse, dq_centre - w_mid)  # c0
    rounding = ROUNDING_MARGIN * np.einsum(
        "nij,nj->ni", inverse_abs, np.abs(dq_centre) + np.abs(w_mid)
    )
    spread = np.einsum("nij,nj->ni", inverse_abs, w_rad)
    fixed = (np.abs(offset) + rounding + spread + np.einsum("nij,nj->ni", inverse_abs, dq_half)) * (
        1.0 + ROUNDING_MARGIN
    )
    # an empty intersection would mean a broken enclosure: never certify then
    usable &= (w_lo <= w_hi).all(axis=1)
    g2_degenerate = moved_degenerate | hull_degenerate

    trial = INFLATION * fixed + 1e-300
    proven = np.zeros(count, dtype=bool)
    box_radius = np.full((count, 3), np.nan)
    enclosure_radius = np.full((count, 3), np.nan)
    contraction = np.full((count, 3, 3), np.nan)
    pending = usable & ~(unreachable | degenerate | limits | g2_degenerate)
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
        e_lo, e_hi, _, _, e_degenerate = gradient_enclosure(design, *grown, joints=False)
        magnitude = _contraction_magnitude(inverse[index], e_lo, e_hi)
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

    remainder = (spread + rounding + np.einsum("nij,nj->ni", contraction, enclosure_radius)) * (
        1.0 + ROUNDING_MARGIN
    )
    linear_centre = centre_error + offset
    corners = dq_half[:, None, :] * _CORNER_SIGNS  # (N, 8, 3)
    linear = linear_centre[:, None, :] + np.einsum("nij,nvj->nvi", inverse, corners)
    scale = np.abs(linear_centre) + np.einsum("nij,nj->ni", inverse_abs, dq_half)
    planar = np.hypot(linear[..., 0], linear[..., 1]).max(axis=1)
    position = (
        planar
        + np.hypot(remainder[:, 0], remainder[:, 1])
        + ROUNDING_MARGIN * np.hypot(scale[:, 0], scale[:, 1])
    ) * (1.0 + ROUNDING_MARGIN)
    orientation = (
        np.abs(linear_centre[:, 2])
        + np.einsum("nj,nj->n", inverse_abs[:, 2, :], dq_half)
        + remainder[:, 2]
        + ROUNDING_MARGIN * scale[:, 2]
    ) * (1.0 + ROUNDING_MARGIN)
    dq_image = np.hypot(inverse[:, 0, :], inverse[:, 1, :]) * dq_half

    reason = np.zeros(count, dtype=np.int8)
    reason[~proven] = CellReason.NOT_PROVEN
    reason[~proven & _determinant_sign_changes(design, x, y, phi)] = CellReason.TYPE2
    reason[degenerate | (g2_degenerate & ~proven)] = CellReason.TYPE1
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
        dq_image=dq_image,
    )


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
