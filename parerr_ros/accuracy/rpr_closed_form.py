"""Closed-form direct kinematics of the 3-RPR with actuated base revolute joints: both
solutions of the assembly, an independent check of the Newton and continuation solvers of
:mod:`.kinematics` (tests), which never use it.
"""

from __future__ import annotations

import numpy as np

from .design import RobotDesign
from .kinematics import det3, solve3


def rpr_closed_form_solutions(design: RobotDesign, q: np.ndarray) -> np.ndarray:
    """Both direct-kinematics solutions of a 3-RPR with actuated base revolute joints.

    Each closure (C_i - A_i) x (cos q_i, sin q_i) = 0 is linear in v = (x, y, cos phi, sin phi):
    three equations M v = r. Their solutions form the line v_p + t n (n spans the null space of
    M); cos^2 + sin^2 = 1 is then a quadratic in t with up to two real roots.

    Args:
        q: (..., 3) base angles [rad].
    Returns:
        (..., 2, 3) poses; NaN where the roots are complex.
    """
    if any(leg.kind != ("RPR", 0) for leg in design.legs):
        raise ValueError(
            "closed-form direct kinematics needs three RPR legs with actuated base revolute"
        )
    sin, cos = np.sin(q), np.cos(q)
    bases = np.stack([leg.base for leg in design.legs])  # (3, 2)
    cx, cy = design.platform_points[:, 0], design.platform_points[:, 1]
    m = np.stack([sin, -cos, cx * sin - cy * cos, -cy * sin - cx * cos], axis=-1)  # (..., 3, 4)
    r = bases[:, 0] * sin - bases[:, 1] * cos
    # Null vector: signed 3 x 3 minors of M.
    minors = [det3(np.delete(m, k, axis=-1)) for k in range(4)]
    null = np.stack([minors[0], -minors[1], minors[2], -minors[3]], axis=-1)
    null /= np.linalg.norm(null, axis=-1, keepdims=True)
    gram = np.einsum("...ik,...jk->...ij", m, m)
    particular = np.einsum("...ki,...k->...i", m, solve3(gram, r))
    pc, ps = particular[..., 2], particular[..., 3]
    nc, ns = null[..., 2], null[..., 3]
    qa = nc**2 + ns**2
    qb = 2.0 * (pc * nc + ps * ns)
    qc = pc**2 + ps**2 - 1.0
    with np.errstate(invalid="ignore"):
        root = np.sqrt(qb**2 - 4.0 * qa * qc)
    solutions = []
    for sign in (1.0, -1.0):
        t = (-qb + sign * root) / (2.0 * qa)
        v = particular + t[..., None] * null
        solutions.append(
            np.stack([v[..., 0], v[..., 1], np.arctan2(v[..., 3], v[..., 2])], axis=-1)
        )
    return np.stack(solutions, axis=-2)


def rpr_closed_form_nearest(design: RobotDesign, q: np.ndarray, near: np.ndarray) -> np.ndarray:
    """The closed-form 3-RPR solution nearest to ``near`` (..., 3); returns (..., 3)."""
    solutions = rpr_closed_form_solutions(design, q)
    offset = solutions - near[..., None, :]
    angle = np.angle(np.exp(1j * offset[..., 2]))
    distance = np.hypot(offset[..., 0], offset[..., 1]) + design.platform_scale * np.abs(angle)
    distance = np.where(np.isnan(distance), np.inf, distance)
    pick = np.argmin(distance, axis=-1)
    return np.take_along_axis(solutions, pick[..., None, None], axis=-2)[..., 0, :]
