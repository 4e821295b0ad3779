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

That is this module's own form, :func:`inverse_form_bounds`. :func:`item_bounds`, which the
certifier calls, proves the same statement in the closure form F(s, q) = 0
(:mod:`.closure_bounds`) by default, which contracts near a Type 2 singularity where this form
cannot; this form stays as a second method (``forms=``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .closure_bounds import closure_item_bounds
from .design import RobotDesign
from .interval_kinematics import (
    gradient_enclosure,
    hessian_enclosure,
    joint_difference,
    point_jacobian,
)
from .intervals import Interval
from .intervals import outward_down as _down
from .intervals import outward_up as _up
from .krawczyk_parts import (
    INFLATION,
    ROUNDING_MARGIN,
    CellReason,
    ItemBounds,
    ItemFrame,
    affine_maxima,
    contraction_magnitude,
    grown_boxes,
    half_width,
    krawczyk_tries,
    refusal_reasons,
    remainder_bound,
)

#: The forms :func:`item_bounds` tries by default, in order (see there): the closure form
#: alone. Tried after it, the inverse form proved none of the items it refused (0 of 139,091
#: on paper-3rpr's disk x 0-10 deg, 0 of 54,765 on paper-3prr's triangle) for 10-20 % of the
#: certifier's time; both forms give their refusals' reasons by the same rule.
ITEM_FORMS = ("closure",)

#: Newton steps (in joint space, with the point inverse) towards the centre solution.
NEWTON_STEPS = 5


def item_bounds(
    design: RobotDesign,
    cells: np.ndarray,
    dq_lo: np.ndarray,
    dq_hi: np.ndarray,
    forms: tuple[str, ...] | None = None,
    least_box: np.ndarray | None = None,
) -> ItemBounds:
    """Certified bounds over items, ``cells`` (N, 6) as x_lo, x_hi, y_lo, y_hi, phi_lo,
    phi_hi [m, rad] and joint-error sub-boxes ``dq_lo``, ``dq_hi`` (N, 3) [rad or m]: each item
    is tried in the ``forms`` in order (default :data:`ITEM_FORMS`), among the closure form
    (:mod:`.closure_bounds`) and the inverse-kinematics one (:func:`inverse_form_bounds`); an
    item keeps the first proof that holds. Both prove the same statement, so their items can
    mix in one certificate. ``least_box`` (N, 3): the smallest trial box of each item's
    Krawczyk test (uniqueness is then proven in a box at least that large)."""
    count = cells.shape[0]
    nan3 = np.full((count, 3), np.nan)
    merged = ItemBounds(
        reason=np.full(count, CellReason.NOT_PROVEN, dtype=np.int8),
        position=np.full(count, np.nan),
        orientation=np.full(count, np.nan),
        centre_error=nan3.copy(),
        box_radius=nan3.copy(),
        enclosure_radius=nan3.copy(),
        joint_reach=nan3.copy(),
        cell_limited=np.full(count, np.nan),
    )
    frame = ItemFrame.build(design, cells, dq_lo, dq_hi)
    if least_box is not None:
        frame = dataclasses.replace(frame, least_box=np.asarray(least_box, dtype=float))
    pending = np.arange(count)
    for form in ITEM_FORMS if forms is None else forms:
        if pending.size == 0:
            break
        prove = _FORMS.get(form)
        if prove is None:
            raise ValueError(f"unknown form {form!r} (known: {', '.join(_FORMS)})")
        result = prove(design, frame if pending.size == count else frame.subset(pending))
        for field in ItemBounds.__dataclass_fields__:
            if field != "cell_limited":
                getattr(merged, field)[pending] = getattr(result, field)
        if result.cell_limited is not None:  # the first form that says keeps its say
            said = np.isnan(merged.cell_limited[pending])
            merged.cell_limited[pending[said]] = result.cell_limited[said]
        pending = pending[result.reason != CellReason.CERTIFIED]
    return merged


def inverse_form_bounds(design: RobotDesign, frame: ItemFrame) -> ItemBounds:
    """Certified bounds over the items of ``frame`` (:func:`item_bounds`) in the
    inverse-kinematics form.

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
    x, y, phi = frame.cell
    centre, half = frame.centre, frame.half  # p_c, h
    dq_centre, dq_half = frame.dq_centre, frame.dq_half  # dq_c, r
    b_lo, b_hi = frame.gradient_lo, frame.gradient_hi
    unreachable, degenerate, limits = frame.unreachable, frame.degenerate, frame.limits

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
    at_centre = contraction_magnitude(inverse, m_lo, m_hi)  # |I - Y G(p_c + d*)|
    residual = joint_difference(design, q_moved, target)
    residual_mid = residual.mid
    residual_image = np.einsum("nij,nj->ni", inverse, residual_mid)  # Y n
    residual_spread = np.einsum("nij,nj->ni", inverse_abs, half_width(residual))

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

    def contraction_at(index, trial):
        grown = grown_boxes((x, y, phi), centre_error, index, trial)
        magnitude, e_degenerate = _contraction_over(
            design, inverse[index], grown, moved_point[index], at_centre[index]
        )
        return magnitude, ~e_degenerate

    pending = usable & ~(unreachable | degenerate | limits | slope_degenerate)
    pending &= np.isfinite(fixed).all(axis=1)
    outcome = krawczyk_tries(fixed, pending, contraction_at, frame.least_box)
    proven, box_radius, enclosure_radius = (
        outcome.proven,
        outcome.box_radius,
        outcome.enclosure_radius,
    )
    remainder = remainder_bound(
        (residual_spread, np.einsum("nij,nj->ni", slope_radius, half)), outcome
    )
    position, orientation = affine_maxima(
        centre_error - residual_image, inverse, slope, half, dq_half, remainder
    )
    joint_reach = INFLATION * (linear_abs + np.abs(residual_image) + residual_spread)

    reason = refusal_reasons(design, frame, proven, slope_degenerate)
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


_FORMS = {"closure": closure_item_bounds, "inverse": inverse_form_bounds}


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
    plain = contraction_magnitude(inverse, e_lo, e_hi)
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
