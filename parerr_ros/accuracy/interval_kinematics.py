"""Interval enclosures of a design's inverse kinematics over boxes of poses: the joint values,
their gradient dq/dp (the rows of dg/dp) for the four leg kinds, whether a leg may not reach or
degenerate (Type 1) in the box, and joint differences and limits (:mod:`.cell_bounds`).

Every quantity is enclosed with outward rounding (:mod:`.intervals`), so the enclosures hold
for the model in exact arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .design import RobotDesign
from .interval_jets import Jet, arctan2, derivative_side
from .intervals import Interval
from .intervals import outward_down as _down
from .intervals import outward_up as _up
from .kinematics import adjugate3, det3


@dataclass(frozen=True)
class _LegEnclosure:
    """Enclosures over a box for one leg: the joint value q and its gradient dq/dp (3 rows of
    the pose x, y, phi); ``unreachable`` / ``degenerate`` where they cannot be made."""

    q: Interval
    gradient: tuple[Interval, Interval, Interval]
    unreachable: np.ndarray
    degenerate: np.ndarray


def leg_enclosure(
    leg, x: Interval, y: Interval, cos_phi: Interval, sin_phi: Interval, joints: bool = True
):
    """:class:`_LegEnclosure` of one leg over the boxes ``x x y x phi`` (arrays (N,)).

    The gradient of the leg's inverse kinematics with respect to the attachment point C is
    (see :mod:`.legs`): RPR actuated at the base, (-d_y, d_x) / |d|^2 with d = C - A; RPR with
    actuated length, d / |d|; PRR, u - mode s n / sqrt(L^2 - s^2) with s = d . n; RRR,
    r / (r . t) with r . t = -mode l1 |d| sin(beta). Its phi component is that gradient dotted
    with dC/dphi = (-lever_y, lever_x).
    """
    cx, cy = leg.platform
    lever_x = cos_phi * cx - sin_phi * cy
    lever_y = sin_phi * cx + cos_phi * cy
    dx = x + lever_x - leg.base[0]
    dy = y + lever_y - leg.base[1]
    type_, actuated = leg.kind
    if leg.kind == ("PRR", 0):
        ux, uy = leg.guide
        nx, ny = -uy, ux
        across = dx * nx + dy * ny
        along = dx * ux + dy * uy
        radicand = Interval.point(leg.link_length).square() - across.square()
        root = radicand.sqrt()
        factor = (-leg.mode) * across / root
        grad_x = factor * nx + ux
        grad_y = factor * ny + uy
        q = along + leg.mode * root
        unreachable = radicand.hi <= 0.0
        degenerate = ~(radicand.lo > 0.0)
    else:
        distance_sq = dx.square() + dy.square()
        unreachable = ~(distance_sq.hi > 0.0)
        degenerate = ~(distance_sq.lo > 0.0)
        if leg.kind == ("RPR", 0):
            grad_x = -dy / distance_sq
            grad_y = dx / distance_sq
            q = arctan2(dy, dx) if joints else None  # arctan2 only where the joint is wanted
            if joints and leg.mode < 0:  # + pi as an interval that holds the real pi
                q = q + Interval.hull(np.pi, np.nextafter(np.pi, np.inf))
        elif leg.kind == ("RPR", 1):
            distance = distance_sq.sqrt()
            grad_x, grad_y = dx / distance, dy / distance
            q = distance
        elif leg.kind == ("RRR", 0):
            l1, l2 = leg.proximal_length, leg.distal_length
            distance = distance_sq.sqrt()
            lengths = Interval.point(l1).square() - Interval.point(l2).square()
            cos_beta = (distance_sq + lengths) / (distance * (2.0 * l1))
            unreachable = unreachable | (cos_beta.lo >= 1.0) | (cos_beta.hi <= -1.0)
            degenerate = degenerate | ~((cos_beta.lo > -1.0) & (cos_beta.hi < 1.0))
            q = arctan2(dy, dx) + leg.mode * cos_beta.arccos()
            sin_beta = (1.0 - cos_beta.square()).sqrt()
            rx = dx - l1 * q.cos()
            ry = dy - l1 * q.sin()
            along_tangent = (-leg.mode * l1) * (distance * sin_beta)
            grad_x, grad_y = rx / along_tangent, ry / along_tangent
        else:
            raise ValueError(f"no interval model for leg kind {type_}/{actuated}")
    grad_phi = grad_y * lever_x - grad_x * lever_y
    shape = np.shape(x.lo)
    return _LegEnclosure(
        q,
        (grad_x, grad_y, grad_phi),
        np.broadcast_to(unreachable, shape),
        np.broadcast_to(degenerate, shape),
    )


def gradient_enclosure(
    design: RobotDesign, x: Interval, y: Interval, phi: Interval, joints: bool = True
):
    """dg/dp over the boxes ``x x y x phi`` (arrays (N,)): (lo (N, 3, 3), hi (N, 3, 3), the
    joint values as an Interval (N, 3), or None unless ``joints``, unreachable (N,), degenerate
    (N,)); row i = leg i."""
    cos_phi, sin_phi = phi.cos(), phi.sin()
    legs = [leg_enclosure(leg, x, y, cos_phi, sin_phi, joints) for leg in design.legs]
    lo = np.stack([np.stack([g.lo for g in leg.gradient], axis=-1) for leg in legs], axis=-2)
    hi = np.stack([np.stack([g.hi for g in leg.gradient], axis=-1) for leg in legs], axis=-2)
    q = None
    if joints:
        q = Interval(
            np.stack([leg.q.lo for leg in legs], -1), np.stack([leg.q.hi for leg in legs], -1)
        )
    unreachable = np.any([leg.unreachable for leg in legs], axis=0)
    degenerate = np.any([leg.degenerate for leg in legs], axis=0)
    return lo, hi, q, unreachable, degenerate


def hessian_enclosure(design: RobotDesign, x: Interval, y: Interval, phi: Interval):
    """Second derivatives of the inverse kinematics over the boxes ``x x y x phi`` (arrays
    (N,)): (lo, hi) (N, 3, 3, 3), entry [n, i, j, k] enclosing d^2 q_i / dp_j dp_k (p = x, y,
    phi), the derivative along p_k of the gradient row :func:`gradient_enclosure` encloses.
    NaN entries where an enclosure cannot be made (a division by an interval holding 0). Also
    the jets' values, which are :func:`gradient_enclosure`'s dq/dp (lo, hi (N, 3, 3)) and its
    degenerate flags (N,), from the same operations: one pass gives both."""
    shape = np.shape(x.lo)
    x, y, phi = (Jet.variable(v, k) for k, v in enumerate((x, y, phi)))
    sin_phi, cos_phi = phi.sin_cos()
    legs = [leg_enclosure(leg, x, y, cos_phi, sin_phi, joints=False) for leg in design.legs]
    bounds = []
    for side in ("lo", "hi"):
        bounds.append(
            np.stack([np.stack([getattr(g, side) for g in leg.gradient], -1) for leg in legs], -2)
        )
    for side in ("lo", "hi"):
        bounds.append(
            np.stack(
                [
                    np.stack(
                        [
                            np.stack(
                                [derivative_side(d, side, shape) for d in entry.derivatives],
                                axis=-1,
                            )
                            for entry in leg.gradient
                        ],
                        axis=-2,
                    )
                    for leg in legs
                ],
                axis=-3,
            )
        )
    degenerate = np.any([leg.degenerate for leg in legs], axis=0)
    return bounds[2], bounds[3], bounds[0], bounds[1], degenerate


def revolute_joints(design: RobotDesign) -> np.ndarray:
    return np.array([not leg.actuated_is_prismatic for leg in design.legs])


def joint_difference(design: RobotDesign, a: Interval, b: Interval) -> Interval:
    """a - b (N, 3), revolute joints reduced by the multiple of 2 pi that brings the middle
    of the difference into [-pi, pi] (angle intervals come from arctan2 about other centres)."""
    difference = a - b
    turns = np.where(revolute_joints(design), np.round(difference.mid / (2.0 * np.pi)), 0.0)
    shift = turns * (2.0 * np.pi)  # exact enough: covered by the outward subtraction below
    slack = np.abs(turns) * 1e-15 * 2.0 * np.pi
    return Interval(_down(difference.lo - shift - slack), _up(difference.hi - shift + slack))


def limits_crossed(design: RobotDesign, q: Interval) -> np.ndarray:
    """(N,) True where some joint's box [q - eps, q + eps] may leave its limits."""
    crossed = np.zeros(q.lo.shape[0], dtype=bool)
    for i, (leg, eps) in enumerate(zip(design.legs, design.eps, strict=True)):
        low, high = leg.joint_limits
        if not (np.isfinite(low) or np.isfinite(high)):
            continue
        lo, hi = q.lo[:, i], q.hi[:, i]
        if not leg.actuated_is_prismatic:
            # the analysis wraps revolute angles into the limits' window (legs._wrap_into):
            # shift each interval by the multiple of 2 pi that the window gives its middle
            centre = 0.5 * (low + high) if np.isfinite(low) and np.isfinite(high) else 0.0
            middle = 0.5 * (lo + hi)
            shift = centre + np.mod(middle - centre + np.pi, 2.0 * np.pi) - np.pi - middle
            lo, hi = lo + shift - 1e-12, hi + shift + 1e-12
        crossed |= ~((lo - eps >= low) & (hi + eps <= high))
    return crossed


def point_jacobian(design: RobotDesign, poses: np.ndarray):
    """(dg/dp (N, 3, 3), g as an Interval (N, 3)) at points (N, 3), and its inverse Y."""
    g_lo, g_hi, q, _, _ = gradient_enclosure(
        design, *[Interval.point(poses[:, k]) for k in range(3)]
    )
    g = 0.5 * (g_lo + g_hi)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inverse = adjugate3(g) / det3(g)[:, None, None]
    return g, q, inverse
