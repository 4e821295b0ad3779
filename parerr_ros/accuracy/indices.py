"""Classic kinematic indices next to the exact local maxima: first-order estimate, conditioning.

Briot & Bonev's point is that the indices designers traditionally optimise (the first-order
error estimate of eq. 1, the condition number of J, dexterity) are only indirect measures of
accuracy. This module computes them on the same poses as the exact maps so the two can be
compared, plus the singular loci drawn on the pictures. numpy (and scipy.stats) only, no ROS.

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
    :mod:`.analysis` is therefore the nonlinearity of the direct kinematics, nothing else.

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

import math
from dataclasses import dataclass

import numpy as np

from . import kinematics
from .analysis import Status
from .box import box_corners
from .design import RobotDesign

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


# ------------------------------------------------------------------ maps and comparison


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
    """Classic indices at the OK nodes of ``error_map`` (an :class:`.errormap.ErrorMap`)."""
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


def spearman(a: np.ndarray, b: np.ndarray) -> float | None:
    """Spearman rank correlation over the finite pairs; None if undefined (constant/too few)."""
    from scipy.stats import spearmanr

    a, b = np.ravel(a), np.ravel(b)
    keep = np.isfinite(a) & np.isfinite(b)
    if keep.sum() < 3 or np.ptp(a[keep]) == 0.0 or np.ptp(b[keep]) == 0.0:
        return None
    return float(spearmanr(a[keep], b[keep]).statistic)


def _location(imap: IndexMap, flat_index: int) -> dict:
    row, col = np.unravel_index(flat_index, imap.status.shape)
    return {"x": float(imap.xs[col]), "y": float(imap.ys[row])}


def _relative_stats(imap: IndexMap, relative: np.ndarray) -> dict:
    finite = np.isfinite(relative)
    if not finite.any():
        return {"n": 0}
    values = relative[finite]
    low = int(np.nanargmin(np.where(finite, relative, np.inf)))
    high = int(np.nanargmax(np.where(finite, relative, -np.inf)))
    magnitude = np.abs(values)
    return {
        "n": int(values.size),
        "min": float(relative.flat[low]),
        "min_at": _location(imap, low),
        "max": float(relative.flat[high]),
        "max_at": _location(imap, high),
        "median_abs": float(np.median(magnitude)),
        "fraction_under": float(np.mean(values < 0.0)),
        "fraction_abs_above_1pct": float(np.mean(magnitude > 0.01)),
        "fraction_abs_above_10pct": float(np.mean(magnitude > 0.10)),
    }


def _range(values: np.ndarray) -> dict:
    finite = values[np.isfinite(values)]
    if not finite.size:
        return {"min": None, "max": None}
    return {"min": float(finite.min()), "max": float(finite.max())}


def compare_summary(imap: IndexMap) -> dict:
    """JSON-ready comparison of the classic indices with the exact maxima (SI units).

    Relative errors are (first-order - exact) / exact: negative means eq. 1 under-estimates
    the true worst case. Correlations are Spearman's rho over the OK nodes.
    """
    ok = imap.ok & np.isfinite(imap.dexterity)
    exact_pos = np.where(ok, imap.max_position_error, np.nan)
    exact_ori = np.where(ok, imap.max_orientation_error, np.nan)
    dexterity = np.where(ok, imap.dexterity, np.nan)
    summary = {
        "robot": imap.robot,
        "phi": imap.phi,
        "eps": imap.eps.tolist(),
        "joint_units": list(imap.joint_units),
        "resolution": float(imap.xs[1] - imap.xs[0]) if len(imap.xs) > 1 else None,
        "n_poses": int((imap.status != 255).sum()),
        "n_ok": int(ok.sum()),
        "characteristic_length": imap.characteristic_length,
        "exact_position_error": _range(exact_pos),
        "exact_orientation_error": _range(exact_ori),
        "first_order_position": _range(np.where(ok, imap.first_order_position, np.nan)),
        "first_order_orientation": _range(np.where(ok, imap.first_order_orientation, np.nan)),
        "dexterity": _range(dexterity),
        "condition": _range(np.where(ok, imap.condition, np.nan)),
        "condition_position": _range(np.where(ok, imap.condition_position, np.nan)),
        "relative_error_position": _relative_stats(
            imap, np.where(ok, imap.relative_position_error, np.nan)
        ),
        "relative_error_orientation": _relative_stats(
            imap, np.where(ok, imap.relative_orientation_error, np.nan)
        ),
        "spearman": {
            "dexterity_vs_exact_position": spearman(dexterity, exact_pos),
            "dexterity_vs_exact_orientation": spearman(dexterity, exact_ori),
            "condition_position_vs_exact_position": spearman(
                np.where(ok, imap.condition_position, np.nan), exact_pos
            ),
            "first_order_vs_exact_position": spearman(imap.first_order_position, exact_pos),
            "first_order_vs_exact_orientation": spearman(imap.first_order_orientation, exact_ori),
        },
    }
    if ok.any():
        best_dex = int(np.nanargmax(np.where(ok, dexterity, -np.inf)))
        best_pos = int(np.nanargmin(np.where(ok, exact_pos, np.inf)))
        best_ori = int(np.nanargmin(np.where(ok, exact_ori, np.inf)))
        where_dex, where_pos, where_ori = (
            _location(imap, best_dex),
            _location(imap, best_pos),
            _location(imap, best_ori),
        )
        summary["best_dexterity"] = {
            **where_dex,
            "dexterity": float(dexterity.flat[best_dex]),
            "exact_position_error": float(exact_pos.flat[best_dex]),
            "exact_orientation_error": float(exact_ori.flat[best_dex]),
            "position_error_percentile": float(
                100.0 * np.mean(exact_pos[ok] < exact_pos.flat[best_dex])
            ),
        }
        summary["most_accurate_position"] = {
            **where_pos,
            "exact_position_error": float(exact_pos.flat[best_pos]),
            "dexterity": float(dexterity.flat[best_pos]),
            "distance_to_best_dexterity": math.dist(where_pos.values(), where_dex.values()),
        }
        summary["most_accurate_orientation"] = {
            **where_ori,
            "exact_orientation_error": float(exact_ori.flat[best_ori]),
            "dexterity": float(dexterity.flat[best_ori]),
            "distance_to_best_dexterity": math.dist(where_ori.values(), where_dex.values()),
        }
    summary["findings"] = comparison_findings(summary)
    return summary


def _mm(point: dict) -> str:
    return f"({point['x'] * 1e3:.0f}, {point['y'] * 1e3:.0f}) mm"


def _rho_text(rho: float | None) -> str:
    return "undefined" if rho is None else f"{rho:+.2f}"


def comparison_findings(summary: dict) -> list[str]:
    """Short sentences on where the classic indices mislead, from :func:`compare_summary`."""
    findings = []
    if summary["n_ok"] == 0:
        return ["no analysable pose in the map"]
    for key, label in (("position", "position"), ("orientation", "orientation")):
        stats = summary[f"relative_error_{key}"]
        if not stats.get("n"):
            continue
        text = f"eq. 1 (first order) vs exact max {label} error: "
        parts = []
        if stats["min"] < 0:
            parts.append(
                f"under-estimates by up to {-stats['min'] * 100:.3g} % at {_mm(stats['min_at'])}"
            )
        if stats["max"] > 0:
            parts.append(
                f"over-estimates by up to {stats['max'] * 100:.3g} % at {_mm(stats['max_at'])}"
            )
        text += "; ".join(parts) or "identical"
        text += (
            f" (median |rel. error| {stats['median_abs'] * 100:.2g} %, "
            f"{stats['fraction_abs_above_1pct'] * 100:.0f} % of poses off by > 1 %, "
            f"{stats['fraction_under'] * 100:.0f} % under-estimated)"
        )
        findings.append(text)
    rho = summary["spearman"]
    dex, pos = summary["dexterity"], summary["exact_position_error"]
    findings.append(
        f"dexterity 1/cond ranges {dex['min']:.3g}..{dex['max']:.3g} "
        f"(x{dex['max'] / dex['min']:.3g}) while the exact max position error ranges "
        f"{pos['min'] * 1e6:.4g}..{pos['max'] * 1e6:.4g} µm (x{pos['max'] / pos['min']:.3g}); "
        f"Spearman rho(dexterity, position error) = "
        f"{_rho_text(rho['dexterity_vs_exact_position'])}, "
        f"rho(dexterity, orientation error) = {_rho_text(rho['dexterity_vs_exact_orientation'])} "
        f"(-1 would mean 'more dexterous = more accurate' holds everywhere)"
    )
    best, acc = summary["best_dexterity"], summary["most_accurate_position"]
    ori = summary["most_accurate_orientation"]
    findings.append(
        f"best dexterity {best['dexterity']:.3g} at {_mm(best)}: exact position error there "
        f"{best['exact_position_error'] * 1e6:.4g} µm "
        f"({best['position_error_percentile']:.0f} % of the map's poses are more accurate); "
        f"the most accurate position ({acc['exact_position_error'] * 1e6:.4g} µm, dexterity "
        f"{acc['dexterity']:.3g}) is at {_mm(acc)}, "
        f"{acc['distance_to_best_dexterity'] * 1e3:.0f} mm away; the smallest orientation "
        f"error ({math.degrees(ori['exact_orientation_error']):.3g} deg, dexterity "
        f"{ori['dexterity']:.3g}) is at {_mm(ori)}, "
        f"{ori['distance_to_best_dexterity'] * 1e3:.0f} mm away"
    )
    return findings


def format_comparison(summary: dict) -> str:
    """Human-readable comparison (µm, degrees, %)."""
    eps_text = ", ".join(
        f"{e * 1e6:.4g} µm" if unit == "m" else f"{e:.3g} rad"
        for e, unit in zip(summary["eps"], summary["joint_units"], strict=True)
    )
    if len(set(eps_text.split(", "))) == 1:
        eps_text = eps_text.split(", ")[0]
    lines = [
        f"{summary['robot']} at phi = {math.degrees(summary['phi']):.4g} deg, eps = {eps_text}, "
        f"{summary['n_ok']} of {summary['n_poses']} poses analysable",
    ]
    if summary["n_ok"]:
        pos, fpos = summary["exact_position_error"], summary["first_order_position"]
        ori, fori = summary["exact_orientation_error"], summary["first_order_orientation"]
        dex, cond = summary["dexterity"], summary["condition_position"]
        lines += [
            f"  exact max position error [µm]:      {pos['min'] * 1e6:10.4f} .. "
            f"{pos['max'] * 1e6:.4f}",
            f"  first-order estimate [µm]:          {fpos['min'] * 1e6:10.4f} .. "
            f"{fpos['max'] * 1e6:.4f}",
            f"  exact max orientation error [deg]:  {math.degrees(ori['min']):10.6f} .. "
            f"{math.degrees(ori['max']):.6f}",
            f"  first-order estimate [deg]:         {math.degrees(fori['min']):10.6f} .. "
            f"{math.degrees(fori['max']):.6f}",
            f"  dexterity 1/cond(J_h), L = {summary['characteristic_length'] * 1e3:.4g} mm: "
            f"{dex['min']:.4f} .. {dex['max']:.4f};  cond(J_xy): {cond['min']:.4f} .. "
            f"{cond['max']:.4f}",
        ]
    lines += [f"  - {finding}" for finding in summary["findings"]]
    return "\n".join(lines)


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
