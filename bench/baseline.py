"""The naive reference implementation the benchmark ratios are measured against.

What a researcher would write first: for each nominal pose, inverse kinematics, then for each
of the 8 corners (or every edge point) of the input-error box one direct-kinematics solve with
``scipy.optimize.fsolve`` started from the nominal pose, in plain Python loops. The closure
equations are the library's own (``kinematics.closure_residual``), so both sides solve the same
model. ``xtol=1e-13``: with fsolve's default (1.5e-8) the 3-PRR maxima differ from the exact
ones by ~2e-8 relative, and the answers must agree to 1e-9.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy.optimize import fsolve

from parerr_ros.accuracy import kinematics
from parerr_ros.accuracy.box import box_corners, box_edge_points

XTOL = 1e-13

# At a few edge points fsolve reports slow progress near 1e-13 (its answers still agree to
# 1e-12); the filter is set once, outside the timed loop.
warnings.filterwarnings("ignore", "The iteration is not making good progress", RuntimeWarning)


def naive_max_errors(design, poses: np.ndarray, points: np.ndarray | None = None) -> np.ndarray:
    """(N, 2) maximum position [m] and orientation [rad] errors over the box points
    (``points`` in units of eps; the 8 corners by default), one fsolve per point."""
    points = box_corners() if points is None else points
    out = np.empty((len(poses), 2))
    for n, pose in enumerate(poses):
        q0 = kinematics.inverse_kinematics(design, pose)
        worst_position = worst_orientation = 0.0
        for unit in points:
            q = q0 + unit * design.eps
            solved = fsolve(
                lambda x, q=q: kinematics.closure_residual(design, x, q), pose, xtol=XTOL
            )
            dx, dy, dphi = solved - pose
            worst_position = max(worst_position, math.hypot(dx, dy))
            worst_orientation = max(worst_orientation, abs(dphi))
        out[n] = worst_position, worst_orientation
    return out


def naive_edge_max_errors(design, poses: np.ndarray, edge_points: int) -> np.ndarray:
    """As :func:`naive_max_errors` over every point of the 12 edges (corners included)."""
    return naive_max_errors(design, poses, box_edge_points(edge_points))
