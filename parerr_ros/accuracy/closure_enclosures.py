"""Interval enclosures of a design's closure equations F(s, q) = 0 and their partial
derivatives over boxes of actual poses s = (x, y, phi) and joint values q, for the four leg kinds
(:mod:`.legs`): the closure form of the certified bounds (:mod:`.cell_bounds`).

Leg i's closure equation is f_i(C_i(s), q_i) = 0 with C_i = (x, y) + R(phi) c_i; its row of
A = dF/ds is (df/dCx, df/dCy, df/dCy lever_x - df/dCx lever_y), (lever_x, lever_y) = R(phi) c_i,
and B = dF/dq is diagonal with entries df_i/dq_i. Unlike the inverse-kinematics form g(s) = q,
no leg length divides these rows, so A moves little over an error box near a Type 2 singularity.

Every quantity is enclosed with outward rounding (:mod:`.intervals`); with jets
(:mod:`.interval_jets`) as inputs the same formulas enclose the derivatives of A and B.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .design import RobotDesign
from .interval_jets import Jet, derivative_side
from .intervals import Interval


@dataclass(frozen=True)
class ClosureEnclosure:
    """Enclosures over N boxes: the residual F (3 Intervals (N,)), A's rows (3 x 3 Intervals)
    and B's diagonal (3 Intervals), leg by leg."""

    residual: tuple
    a_rows: tuple
    b_diagonal: tuple

    def a_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """A as (lo, hi) arrays (N, 3, 3), row i = leg i."""
        return _stack_rows(self.a_rows)

    def b_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """B's diagonal as (lo, hi) arrays (N, 3)."""
        return (
            np.stack([v.lo for v in self.b_diagonal], axis=-1),
            np.stack([v.hi for v in self.b_diagonal], axis=-1),
        )

    def residual_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """F as (lo, hi) arrays (N, 3)."""
        return (
            np.stack([v.lo for v in self.residual], axis=-1),
            np.stack([v.hi for v in self.residual], axis=-1),
        )


def _stack_rows(rows) -> tuple[np.ndarray, np.ndarray]:
    lo = np.stack([np.stack([e.lo for e in row], axis=-1) for row in rows], axis=-2)
    hi = np.stack([np.stack([e.hi for e in row], axis=-1) for row in rows], axis=-2)
    return lo, hi


def _sin_cos(v):
    """(sin v, cos v) of a float array, an Interval or a jet."""
    if isinstance(v, np.ndarray):
        return np.sin(v), np.cos(v)
    if isinstance(v, Jet):
        return v.sin_cos()
    return v.sin(), v.cos()


def _square(v):
    return v * v if isinstance(v, np.ndarray) else v.square()


def leg_closure(leg, x, y, cos_phi, sin_phi, q, residual: bool = True):
    """(f, its row of A (3 entries), df/dq) of one leg over boxes of s = (x, y, phi) (with
    cos phi and sin phi enclosed) and of its joint value q: Intervals or jets of one shape, or
    float arrays (the same formulas at points, unrounded). f is None unless ``residual``."""
    cx, cy = leg.platform
    lever_x = cos_phi * cx - sin_phi * cy
    lever_y = sin_phi * cx + cos_phi * cy
    dx = x + lever_x - leg.base[0]
    dy = y + lever_y - leg.base[1]
    value = None
    if leg.kind == ("RPR", 0):
        sin_q, cos_q = _sin_cos(q)
        if residual:
            value = dx * sin_q - dy * cos_q
        grad_x, grad_y = sin_q, -cos_q
        grad_q = dx * cos_q + dy * sin_q
    elif leg.kind == ("RPR", 1):
        if residual:
            value = 0.5 * (_square(dx) + _square(dy) - _square(q))
        grad_x, grad_y, grad_q = dx, dy, -q
    elif leg.kind == ("PRR", 0):
        ux, uy = (float(v) for v in leg.guide)
        rx, ry = dx - q * ux, dy - q * uy
        if residual:
            value = 0.5 * (_square(rx) + _square(ry) - float(leg.link_length) ** 2)
        grad_x, grad_y = rx, ry
        grad_q = -(rx * ux + ry * uy)
    elif leg.kind == ("RRR", 0):
        l1 = float(leg.proximal_length)
        sin_q, cos_q = _sin_cos(q)
        rx, ry = dx - l1 * cos_q, dy - l1 * sin_q
        if residual:
            value = 0.5 * (_square(rx) + _square(ry) - float(leg.distal_length) ** 2)
        grad_x, grad_y = rx, ry
        grad_q = l1 * (rx * sin_q - ry * cos_q)
    else:
        raise ValueError(f"no closure model for leg kind {leg.kind}")
    grad_phi = grad_y * lever_x - grad_x * lever_y
    return value, (grad_x, grad_y, grad_phi), grad_q


def point_closure(design: RobotDesign, poses: np.ndarray, q: np.ndarray):
    """F (N, 3), A (N, 3, 3) and B's diagonal (N, 3) at the poses (N, 3) and joint values
    (N, 3) in plain floating point (no enclosure: for Newton steps and preconditioners)."""
    x, y, phi = poses.T
    cos_phi, sin_phi = np.cos(phi), np.sin(phi)
    terms = [leg_closure(leg, x, y, cos_phi, sin_phi, q[:, i]) for i, leg in enumerate(design.legs)]
    residual = np.stack([t[0] for t in terms], axis=-1)
    a = np.stack([np.stack(t[1], axis=-1) for t in terms], axis=-2)
    b = np.stack([t[2] for t in terms], axis=-1)
    return residual, a, b


def closure_enclosure(
    design: RobotDesign,
    x: Interval,
    y: Interval,
    phi: Interval,
    q: Interval,
    residual: bool = True,
) -> ClosureEnclosure:
    """:class:`ClosureEnclosure` over the boxes ``x x y x phi`` (Intervals (N,)) of actual
    poses and ``q`` (Interval (N, 3)) of joint values [rad or m]; its ``residual`` is None
    unless asked for."""
    cos_phi, sin_phi = phi.cos(), phi.sin()
    terms = [
        leg_closure(leg, x, y, cos_phi, sin_phi, q[:, i], residual)
        for i, leg in enumerate(design.legs)
    ]
    return ClosureEnclosure(
        residual=tuple(t[0] for t in terms) if residual else None,
        a_rows=tuple(t[1] for t in terms),
        b_diagonal=tuple(t[2] for t in terms),
    )


class ClosureDerivatives:
    """Enclosures over N boxes of s x q of A and B and of their first derivatives, each as
    (lo, hi) arrays: ``a`` (N, 3, 3); ``a_by_pose`` (N, 3, 3, 3), [n, i, j, k] = d A_ij / d s_k;
    ``a_by_joint`` (N, 3, 3), [n, i, j] = d A_ij / d q_i (row i depends on q_i only); ``b``
    (N, 3); ``b_by_pose`` (N, 3, 3), [n, i, k] = d B_i / d s_k; ``b_by_joint`` (N, 3),
    d B_i / d q_i. Each is stacked from the jets when first read (callers read a few)."""

    def __init__(self, rows: list, joints: list, shape: tuple) -> None:
        self._rows, self._joints, self._shape = rows, joints, shape

    def _bounds(self, arrange) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of ``arrange(of)``, ``of`` giving one side of a jet's part as an array."""
        return tuple(
            arrange(lambda part, side=side: derivative_side(part, side, self._shape))
            for side in ("lo", "hi")
        )

    @cached_property
    def a(self) -> tuple[np.ndarray, np.ndarray]:
        return self._bounds(
            lambda of: np.stack([np.stack([of(e.value) for e in r], -1) for r in self._rows], -2)
        )

    @cached_property
    def a_by_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self._bounds(
            lambda of: np.stack(
                [
                    np.stack([np.stack([of(d) for d in e.derivatives[:3]], -1) for e in r], -2)
                    for r in self._rows
                ],
                -3,
            )
        )

    @cached_property
    def a_by_joint(self) -> tuple[np.ndarray, np.ndarray]:
        return self._bounds(
            lambda of: np.stack(
                [np.stack([of(e.derivatives[3]) for e in r], -1) for r in self._rows], -2
            )
        )

    @cached_property
    def b(self) -> tuple[np.ndarray, np.ndarray]:
        return self._bounds(lambda of: np.stack([of(b.value) for b in self._joints], -1))

    @cached_property
    def b_by_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self._bounds(
            lambda of: np.stack(
                [np.stack([of(d) for d in b.derivatives[:3]], -1) for b in self._joints], -2
            )
        )

    @cached_property
    def b_by_joint(self) -> tuple[np.ndarray, np.ndarray]:
        return self._bounds(lambda of: np.stack([of(b.derivatives[3]) for b in self._joints], -1))


def closure_derivatives(
    design: RobotDesign, x: Interval, y: Interval, phi: Interval, q: Interval
) -> ClosureDerivatives:
    """:class:`ClosureDerivatives` over the boxes ``x x y x phi`` (Intervals (N,)) and ``q``
    (Interval (N, 3)), by first-order jets in (x, y, phi, q_i) through :func:`leg_closure`."""
    pose = [Jet.variable(v, k, 4) for k, v in enumerate((x, y, phi))]
    sin_phi, cos_phi = pose[2].sin_cos()
    rows, joints = [], []
    for i, leg in enumerate(design.legs):
        _, row, grad_q = leg_closure(
            leg,
            pose[0],
            pose[1],
            cos_phi,
            sin_phi,
            Jet.variable(q[:, i], 3, 4),
            residual=False,
        )
        rows.append(row)
        joints.append(grad_q)
    return ClosureDerivatives(rows, joints, np.shape(x.lo))
