"""Classic kinematic indices next to the exact local maxima: first-order estimate, conditioning.

Briot & Bonev's point is that the indices designers traditionally optimise (the first-order
error estimate of eq. 1, the condition number of J, dexterity) are only indirect measures of
accuracy. This module computes them on the same poses as the exact maps so the two can be
compared (:mod:`.comparison`), plus the singular loci drawn on the pictures. numpy only, no ROS.

First-order estimate
    Eq. 1 linearises the joint-to-pose map: dX ~= J dq with J = -A^-1 B. The estimate of the
    local maximum position error is ``max |J_xy dq|`` over the box ``|dq_i| <= eps_i``, and of
    the orientation error ``max |J_phi dq|`` (J_xy: the two position rows of J, J_phi: its
    orientation row). Both maxima are attained at one of the 8 box corners, so evaluating the
    corners gives the *exact* maximum of the linear model (no sampling error): ``u -> |M u|``
    is convex for any matrix M (a norm of a linear map), the box is the convex hull of its
    corners v_k, and for u = sum_k l_k v_k (l_k >= 0, sum l_k = 1) convexity gives
    ``|M u| <= sum_k l_k |M v_k| <= max_k |M v_k|``. For the orientation row this maximum is
    simply ``sum_j |J_phi,j| eps_j``. Any difference from the exact maxima of
    :func:`parerr_ros.accuracy.local_max_errors` is therefore the nonlinearity of the direct
    kinematics, nothing else.

Condition number and dexterity
    J mixes units (rows m, m, rad; columns rad or m per joint), so its condition number is
    only meaningful after homogenisation with a characteristic length L. We use
    ``L = design.platform_scale`` (RMS distance of the platform attachment points from the
    platform centre, 0.1 m for both paper robots; the same length makes the Type 2 measure
    dimensionless) and condition

        J_h = diag(1, 1, L) J diag(c_1, c_2, c_3),   c_j = 1/L (revolute joint), 1 (prismatic),

    i.e. a rotation is measured by the arc it sweeps at radius L, and a revolute joint error by
    the arc at radius L. For designs whose three joints are all revolute or all prismatic the
    column scaling is a common factor and does not change the condition number. We report
    ``condition = sigma_max / sigma_min`` of J_h (>= 1, inf at a Type 2 singularity),
    ``dexterity = 1 / condition`` in [0, 1], and, because the full condition number depends on
    the arbitrary L, also ``condition_position``: sigma_1 / sigma_2 of the 2 x 3 position rows
    (column-scaled only), which does not involve L for single-joint-type designs. (The
    orientation row alone is 1 x 3 and has condition number 1 by definition.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from parerr_ros.accuracy import RobotDesign, Status, kinematics
from parerr_ros.accuracy.box import box_corners

# ------------------------------------------------------------------ indices at poses


@dataclass
class ClassicIndices:
    """Classic indices at N poses; NaN where a leg cannot reach the pose.

    Attributes:
        poses: (N, 3) nominal poses [m, m, rad].
        jacobian: (N, 3, 3) J = dX/dq (columns per joint, joint units).
        first_order_position: (N,) max over the box of |J_xy dq| [m].
        first_order_orientation: (N,) max over the box of |J_phi dq| [rad].
        condition: (N,) condition number of the homogenised J (inf at Type 2 singularities).
        dexterity: (N,) 1 / condition, in [0, 1].
        condition_position: (N,) sigma_1 / sigma_2 of the (column-scaled) position rows.
        characteristic_length: L used for homogenisation [m].
    """

    poses: np.ndarray
    jacobian: np.ndarray
    first_order_position: np.ndarray
    first_order_orientation: np.ndarray
    condition: np.ndarray
    dexterity: np.ndarray
    condition_position: np.ndarray
    characteristic_length: float


def characteristic_length(design: RobotDesign) -> float:
    """The homogenising length L [m]: the design's platform scale (see the module docstring)."""
    return float(design.platform_scale)


def homogenised_jacobian(
    design: RobotDesign, jacobian: np.ndarray, length: float | None = None
) -> np.ndarray:
    """J_h = diag(1, 1, L) J diag(c) with c_j = 1/L for revolute joints, 1 for prismatic."""
    length = characteristic_length(design) if length is None else float(length)
    rows = np.array([1.0, 1.0, length])
    cols = np.array([1.0 if unit == "m" else 1.0 / length for unit in design.joint_units])
    return jacobian * rows[:, None] * cols[None, :]


def first_order_max_errors(
    design: RobotDesign, jacobian: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 1 estimates: max over the box corners of |J_xy dq| [m] and |J_phi dq| [rad].

    Exact maxima of the linearised model over the whole box (module docstring).

    Args:
        jacobian: (..., 3, 3) J.
    Returns:
        position (...), orientation (...).
    """
    dq = box_corners() * design.eps  # (8, 3)
    dx = np.einsum("...ij,mj->...mi", jacobian, dq)  # (..., 8, 3)
    position = np.hypot(dx[..., 0], dx[..., 1]).max(axis=-1)
    orientation = np.abs(dx[..., 2]).max(axis=-1)
    return position, orientation


def condition_numbers(
    design: RobotDesign, jacobian: np.ndarray, length: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Condition numbers of the homogenised J and of its position rows, each (...).

    inf where J is singular or infinite, NaN where J has NaN entries.
    """
    homogenised = homogenised_jacobian(design, jacobian, length)
    shape = homogenised.shape[:-2]
    flat = homogenised.reshape(-1, 3, 3)
    full = np.full(len(flat), np.nan)
    position = np.full(len(flat), np.nan)
    finite = np.all(np.isfinite(flat), axis=(1, 2))
    full[~finite & ~np.any(np.isnan(flat), axis=(1, 2))] = np.inf
    if finite.any():
        with np.errstate(divide="ignore", invalid="ignore"):
            sigma = np.linalg.svd(flat[finite], compute_uv=False)  # (n, 3), descending
            full[finite] = sigma[:, 0] / sigma[:, -1]
            sigma_xy = np.linalg.svd(flat[finite][:, :2, :], compute_uv=False)  # (n, 2)
            position[finite] = sigma_xy[:, 0] / sigma_xy[:, 1]
    return full.reshape(shape), position.reshape(shape)


def classic_indices(
    design: RobotDesign, poses: np.ndarray, length: float | None = None
) -> ClassicIndices:
    """First-order estimates, condition numbers and dexterity at poses (N, 3) or (3,).

    Joint limits and singularity thresholds are not applied here: mask with the status of the
    exact analysis when comparing.
    """
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    q = kinematics.inverse_kinematics(design, poses)
    _, a_matrix, b_diagonal = kinematics.constraint_jacobians(design, poses, q)
    jacobian = kinematics.forward_jacobian(a_matrix, b_diagonal)
    position, orientation = first_order_max_errors(design, jacobian)
    condition, condition_xy = condition_numbers(design, jacobian, length)
    with np.errstate(divide="ignore"):
        dexterity = 1.0 / condition
    return ClassicIndices(
        poses=poses,
        jacobian=jacobian,
        first_order_position=position,
        first_order_orientation=orientation,
        condition=condition,
        dexterity=dexterity,
        condition_position=condition_xy,
        characteristic_length=characteristic_length(design) if length is None else float(length),
    )


# ------------------------------------------------------------------ index maps


@dataclass
class IndexMap:
    """Classic indices on the grid of an exact error map; grids (H, W), NaN unless OK.

    ``max_position_error`` / ``max_orientation_error`` are the exact maxima copied from the
    error map, so everything needed to compare lives in one object.
    """

    robot: str
    phi: float
    eps: np.ndarray
    joint_units: tuple[str, str, str]
    xs: np.ndarray
    ys: np.ndarray
    status: np.ndarray
    max_position_error: np.ndarray
    max_orientation_error: np.ndarray
    first_order_position: np.ndarray
    first_order_orientation: np.ndarray
    condition: np.ndarray
    dexterity: np.ndarray
    condition_position: np.ndarray
    characteristic_length: float

    @property
    def ok(self) -> np.ndarray:
        return self.status == Status.OK

    @property
    def relative_position_error(self) -> np.ndarray:
        """(first-order - exact) / exact for the position error [1]; NaN unless OK."""
        return _relative(self.first_order_position, self.max_position_error)

    @property
    def relative_orientation_error(self) -> np.ndarray:
        """(first-order - exact) / exact for the orientation error [1]; NaN unless OK."""
        return _relative(self.first_order_orientation, self.max_orientation_error)

    def save(self, path) -> None:
        """All grids to a compressed ``.npz`` (SI units)."""
        np.savez_compressed(
            path,
            robot=self.robot,
            phi=self.phi,
            eps=self.eps,
            xs=self.xs,
            ys=self.ys,
            status=self.status,
            max_position_error=self.max_position_error,
            max_orientation_error=self.max_orientation_error,
            first_order_position=self.first_order_position,
            first_order_orientation=self.first_order_orientation,
            condition=self.condition,
            dexterity=self.dexterity,
            condition_position=self.condition_position,
            characteristic_length=self.characteristic_length,
        )


def _relative(estimate: np.ndarray, exact: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        relative = (estimate - exact) / exact
    return np.where(np.isfinite(relative) & (exact > 0.0), relative, np.nan)


def index_map(error_map, design: RobotDesign, length: float | None = None) -> IndexMap:
    """Classic indices at the OK nodes of ``error_map`` (an :class:`.error_map.ErrorMap`)."""
    ok = error_map.status == Status.OK
    rows, cols = np.nonzero(ok)
    poses = np.stack(
        [error_map.xs[cols], error_map.ys[rows], np.full(rows.size, error_map.phi)], axis=1
    )
    shape = error_map.status.shape
    grids = {
        name: np.full(shape, np.nan)
        for name in (
            "first_order_position",
            "first_order_orientation",
            "condition",
            "dexterity",
            "condition_position",
        )
    }
    if rows.size:
        values = classic_indices(design, poses, length)
        for name, grid in grids.items():
            grid[rows, cols] = getattr(values, name)
    return IndexMap(
        robot=error_map.robot,
        phi=float(error_map.phi),
        eps=np.asarray(design.eps, dtype=float).copy(),
        joint_units=design.joint_units,
        xs=error_map.xs,
        ys=error_map.ys,
        status=error_map.status,
        max_position_error=np.where(ok, error_map.max_position_error, np.nan),
        max_orientation_error=np.where(ok, error_map.max_orientation_error, np.nan),
        characteristic_length=characteristic_length(design) if length is None else float(length),
        **grids,
    )


# ------------------------------------------------------------------ singular loci


def singularity_grids(
    design: RobotDesign, phi: float, xs: np.ndarray, ys: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Type 2 and per-leg Type 1 measures on the grid xs (W,) x ys (H,) at orientation phi.

    Returns:
        type2: (H, W) signed det(A_n) (:func:`.kinematics.type2_measure`), NaN where a leg
            cannot reach; its zero contour is the Type 2 locus.
        type1: (H, W, 3) |Type 1 measure| per leg, 0 where that leg cannot reach: for a fixed
            working mode the measure keeps its sign and vanishes on the boundary of the leg's
            reachable region, so the Type 1 loci are the boundaries of the region where this
            field is positive (contour it at a small positive level).
    """
    gx, gy = np.meshgrid(xs, ys)
    poses = np.stack([gx, gy, np.full(gx.shape, float(phi))], axis=-1)
    q = kinematics.inverse_kinematics(design, poses)
    with np.errstate(invalid="ignore", divide="ignore"):
        _, a_matrix, b_diagonal = kinematics.constraint_jacobians(design, poses, q)
        type2 = kinematics.type2_measure(design, a_matrix)
        type1 = np.abs(kinematics.type1_measure(design, a_matrix, b_diagonal))
    type2 = np.where(np.all(np.isfinite(q), axis=-1), type2, np.nan)
    type1 = np.where(np.isfinite(q) & np.isfinite(type1), type1, 0.0)
    return type2, type1


def type1_points(design: RobotDesign, phi: float) -> np.ndarray:
    """Isolated Type 1 points of the platform centre at orientation phi, (K, 2) [m].

    RPR legs (actuated base revolute or actuated length) are singular only where the platform
    joint C_i coincides with the base joint A_i, i.e. at P = A_i - R(phi) c_i; other leg types
    have Type 1 curves instead (see :func:`singularity_grids`).
    """
    points = []
    for leg in design.legs:
        if leg.kind[0] == "RPR":
            lever = kinematics.rotation_apply(np.asarray(float(phi)), leg.platform[None, :])[0]
            points.append(leg.base - lever)
    return np.array(points).reshape(-1, 2)
