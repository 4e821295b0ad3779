"""Kinematic models of one leg: constraint, its gradients and inverse kinematics.

Every supported leg is a planar chain of three joints from the base to the platform attachment
point C, with exactly one actuated joint. With the actuated joint locked at q, the two passive
joints leave C on a curve, so the leg imposes one scalar constraint ``f(C, q) = 0`` on the
platform. Its gradient with respect to C is the direction of the leg's wrench on the platform (a
force line through C); its derivative with respect to q enters the inverse-kinematics Jacobian.

All functions are vectorized: ``C`` has shape ``(..., 2)`` and ``q`` shape ``(...)``.

Supported types (``actuated`` is the index of the actuated joint in the sequence):

========  ========  =============================================================
type      actuated  meaning
========  ========  =============================================================
``RPR``   0         actuated base revolute at A; passive slider along the line of
                    direction angle q through A; passive revolute at C.
``RPR``   1         passive base revolute at A; actuated leg length q = |C - A|.
``PRR``   0         actuated slider B = A + q u on a fixed guide u; passive link
                    of length L from B to C.
``RRR``   0         actuated base revolute, proximal link l1 at angle q, distal
                    link l2 to C.
========  ========  =============================================================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Leg kinds as (type, actuated index) pairs.
SUPPORTED_LEG_KINDS = (("RPR", 0), ("RPR", 1), ("PRR", 0), ("RRR", 0))


@dataclass(frozen=True)
class LegGeometry:
    """Geometry of one leg. Lengths in m, joint values in rad (revolute) or m (prismatic).

    Attributes:
        kind: ``(type, actuated)``, one of :data:`SUPPORTED_LEG_KINDS`.
        base: A, base joint position in the fixed frame, shape (2,) [m].
        platform: c, attachment point C in the platform frame, shape (2,) [m].
        mode: working mode (+1 or -1): which inverse-kinematics branch the leg uses.
        joint_limits: allowed range of the actuated joint [rad or m].
        guide: unit guide direction u (PRR only), shape (2,).
        link_length: passive link length L (PRR) [m].
        proximal_length: l1 (RRR) [m].
        distal_length: l2 (RRR) [m].
    """

    kind: tuple[str, int]
    base: np.ndarray
    platform: np.ndarray
    mode: int = 1
    joint_limits: tuple[float, float] = (-np.inf, np.inf)
    guide: np.ndarray | None = None
    link_length: float = 0.0
    proximal_length: float = 0.0
    distal_length: float = 0.0

    def __post_init__(self):
        # Every model below dispatches on the kind: an unknown one must not reach them.
        if self.kind not in SUPPORTED_LEG_KINDS:
            supported = ", ".join(f"{t} (actuated {a})" for t, a in SUPPORTED_LEG_KINDS)
            raise ValueError(f"unknown leg kind {self.kind!r} (supported: {supported})")

    @property
    def actuated_is_prismatic(self) -> bool:
        """True when the actuated joint is prismatic (its unit is m, else rad)."""
        return self.kind in (("RPR", 1), ("PRR", 0))

    # ------------------------------------------------------------------ constraint

    def constraint(self, c_point: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Residual f(C, q), shape (...). Zero when the leg closes."""
        d = c_point - self.base
        if self.kind == ("RPR", 0):
            return d[..., 0] * np.sin(q) - d[..., 1] * np.cos(q)
        if self.kind == ("RPR", 1):
            return 0.5 * (d[..., 0] ** 2 + d[..., 1] ** 2 - q**2)
        if self.kind == ("PRR", 0):
            r = d - q[..., None] * self.guide
            return 0.5 * (r[..., 0] ** 2 + r[..., 1] ** 2 - np.square(self.link_length))
        r = self._distal_vector(d, q)
        return 0.5 * (r[..., 0] ** 2 + r[..., 1] ** 2 - np.square(self.distal_length))

    def gradients(self, c_point: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Partial derivatives of f: (df/dC with shape (..., 2), df/dq with shape (...)).

        df/dC is the direction of the leg's wrench on the platform (a line through C).
        """
        d = c_point - self.base
        if self.kind == ("RPR", 0):
            s, c = np.sin(q), np.cos(q)
            return np.stack([s, -c], axis=-1), d[..., 0] * c + d[..., 1] * s
        if self.kind == ("RPR", 1):
            return d, -q
        if self.kind == ("PRR", 0):
            r = d - q[..., None] * self.guide
            return r, -(r @ self.guide)
        r = self._distal_vector(d, q)
        tangent = self.proximal_length * np.stack([-np.sin(q), np.cos(q)], axis=-1)
        return r, -np.einsum("...k,...k->...", r, tangent)

    def closure_terms(
        self, cx: np.ndarray, cy: np.ndarray, q: np.ndarray, sin_q=None, cos_q=None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`constraint` and :meth:`gradients` component-wise: (f, df/dCx, df/dCy, df/dq),
        each of shape (...), for C = (cx, cy) of shape (...). ``sin_q``, ``cos_q``: sin q and
        cos q when the caller has them (revolute actuated joints; computed otherwise)."""
        dx, dy = cx - self.base[0], cy - self.base[1]
        if self.kind == ("RPR", 1):
            return 0.5 * (dx**2 + dy**2 - q**2), dx, dy, -q
        if self.kind == ("PRR", 0):
            ux, uy = self.guide
            rx, ry = dx - q * ux, dy - q * uy
            return 0.5 * (rx**2 + ry**2 - np.square(self.link_length)), rx, ry, -(rx * ux + ry * uy)
        s = np.sin(q) if sin_q is None else sin_q
        c = np.cos(q) if cos_q is None else cos_q
        if self.kind == ("RPR", 0):
            return dx * s - dy * c, s, -c, dx * c + dy * s
        l1 = self.proximal_length
        rx, ry = dx - l1 * c, dy - l1 * s
        tangent = -(rx * (l1 * -s) + ry * (l1 * c))
        return 0.5 * (rx**2 + ry**2 - np.square(self.distal_length)), rx, ry, tangent

    def _distal_vector(self, d: np.ndarray, q: np.ndarray) -> np.ndarray:
        """C - B for the RRR leg, B being the elbow."""
        elbow = self.proximal_length * np.stack([np.cos(q), np.sin(q)], axis=-1)
        return d - elbow

    # ---------------------------------------------------------- inverse kinematics

    def inverse(self, c_point: np.ndarray) -> np.ndarray:
        """Actuated joint value for the leg's working mode, shape (...); NaN if unreachable.

        Joint limits are not applied here (see :meth:`within_limits`).
        """
        d = c_point - self.base
        dist = np.hypot(d[..., 0], d[..., 1])
        if self.kind == ("RPR", 0):
            q = np.arctan2(d[..., 1], d[..., 0])
            if self.mode < 0:
                q = q + np.pi
            return np.where(dist > 0.0, _wrap_into(q, self.joint_limits), np.nan)
        if self.kind == ("RPR", 1):
            return np.where(dist > 0.0, dist, np.nan)
        if self.kind == ("PRR", 0):
            normal = np.array([-self.guide[1], self.guide[0]])
            along = d @ self.guide
            across = d @ normal
            with np.errstate(invalid="ignore", over="ignore"):  # out of reach: NaN
                root = np.sqrt(np.square(self.link_length) - across**2)
            return along + self.mode * root
        # np.square: a Python float's ** raises OverflowError where numpy gives inf.
        l1, l2 = self.proximal_length, self.distal_length
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):  # out of reach: NaN
            cos_beta = (np.square(l1) + dist**2 - np.square(l2)) / (2.0 * l1 * dist)
            beta = np.arccos(np.where(np.abs(cos_beta) <= 1.0, cos_beta, np.nan))
        q = np.arctan2(d[..., 1], d[..., 0]) + self.mode * beta
        return _wrap_into(q, self.joint_limits)

    def within_limits(self, q: np.ndarray, margin: float | np.ndarray = 0.0) -> np.ndarray:
        """True where q - margin and q + margin both lie inside the joint limits."""
        low, high = self.joint_limits
        return (q - margin >= low) & (q + margin <= high)


def _wrap_into(angle: np.ndarray, limits: tuple[float, float]) -> np.ndarray:
    """Shift revolute angles by multiples of 2*pi into the limits' window where possible.

    The window is centred on the middle of the limits (or 0 when they are infinite), so a
    leg whose range straddles +-pi still gets continuous values.
    """
    low, high = limits
    centre = 0.5 * (low + high) if np.isfinite(low) and np.isfinite(high) else 0.0
    return centre + np.mod(angle - centre + np.pi, 2.0 * np.pi) - np.pi
