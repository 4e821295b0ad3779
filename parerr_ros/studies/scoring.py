"""One design's row over the required workspace, and its feasibility.

:func:`score_mapping` builds a design from its mapping and computes the row's metrics over the
required workspace's grid nodes (:func:`required_poses`) from the per-node values of
:func:`.corners_first.node_values` (``auto`` corners first); :func:`judge` says whether a row
meets the study's constraints. The Dask tasks that call it are in :mod:`.tasks`. Metrics are SI:
errors in m and rad, strokes in each joint's unit (m or rad).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from parerr_ros.accuracy import Status, design_from_mapping
from parerr_ros.accuracy.workspace import grid_points

from .corners_first import node_values

NODE_STATUSES = tuple(status.name.lower() for status in Status)


@dataclass(frozen=True)
class ScoringSettings:
    """What every candidate is scored on: orientations [rad], grid step [m], method; with
    ``certify``, also the certified worst position error over the workspace and the range of
    the orientations, to the relative gap ``certify_gap`` within ``certify_seconds`` [s]."""

    orientations: tuple[float, ...]
    step: float
    method: str
    edge_points: int | None = None
    certify: bool = False
    certify_gap: float = 0.05
    certify_seconds: float = 120.0
    #: ``auto`` corners first, on the decisive nodes only (False: ``auto`` on every node, the
    #: same numbers slower; the bench's check).
    corners_first: bool = True


def metric_names(orientation_count: int) -> list[str]:
    """Names of the numeric columns :func:`score_mapping` returns, in table order."""
    names = [
        "worst_position_error",
        "p95_position_error",
        "worst_orientation_error",
        "fraction_ok",
        "min_singularity_measure",
        "stroke",
        "required_stroke",
    ]
    names += [f"worst_position_error_o{k}" for k in range(orientation_count)]
    names += [f"worst_orientation_error_o{k}" for k in range(orientation_count)]
    for leg in (1, 2, 3):
        names += [f"stroke_{leg}", f"joint_low_{leg}", f"joint_high_{leg}", f"eps_{leg}"]
    return names


#: Columns of the certified bound (studies whose objective is certified_worst_position_error):
#: the upper bound [m], its certified lower bound [m], the flagged area fraction [1] (floats)
#: and whether the gap was reached with no flagged cell (bool).
CERTIFIED_FLOATS = (
    "certified_worst_position_error",
    "certified_position_lower",
    "certified_flagged_fraction",
    "certified_seconds",
)
CERTIFIED_BOOL = "certified_reached"


def count_names() -> list[str]:
    """Integer columns: node count and the count of nodes per core status."""
    return ["n_nodes", *(f"n_{name}" for name in NODE_STATUSES)]


def required_poses(design, settings: ScoringSettings) -> np.ndarray:
    """Grid nodes strictly inside the design's workspace at every orientation, (N, 3)."""
    xs, ys, inside = grid_points(design.workspace, settings.step)
    rows, cols = np.nonzero(inside)
    blocks = [
        np.stack([xs[cols], ys[rows], np.full(rows.size, phi)], axis=1)
        for phi in settings.orientations
    ]
    return np.concatenate(blocks) if blocks else np.zeros((0, 3))


#: The required poses of the last workspaces seen in this process, by (workspace, settings):
#: every candidate of a study has the same required workspace, so its grid and mask are
#: computed once per worker. Read-only arrays (several designs share them).
_POSES: dict[tuple, np.ndarray] = {}


def _workspace_key(workspace) -> tuple:
    """The workspace's exact values (its kind and each field's float64 bytes and shape): a
    repr would print 8 digits (two workspaces 1e-9 apart would share a key), and it cost
    0.3 ms per design."""
    return (workspace.kind,) + tuple(
        (field.name, np.shape(value), np.asarray(value, dtype=float).tobytes())
        for field in fields(workspace)
        for value in (getattr(workspace, field.name),)
    )


def cached_required_poses(design, settings: ScoringSettings) -> np.ndarray:
    """:func:`required_poses`, computed once per workspace and settings in this process."""
    key = (_workspace_key(design.workspace), settings.orientations, settings.step)
    poses = _POSES.get(key)
    if poses is None:
        if len(_POSES) >= 8:
            _POSES.clear()
        poses = required_poses(design, settings)
        poses.setflags(write=False)
        _POSES[key] = poses
    return poses


def joint_span(values: np.ndarray, revolute: bool) -> tuple[float, float]:
    """Smallest interval [low, high] holding every finite joint value (NaN, NaN if none).

    For a revolute joint the values are angles: the interval is the shortest arc covering
    them, so a range through ±pi is not reported as nearly 2 pi.
    """
    values = values[np.isfinite(values)]
    if values.size == 0:
        return math.nan, math.nan
    if not revolute:
        return float(values.min()), float(values.max())
    angles = np.sort(np.mod(values, 2.0 * math.pi))
    gaps = np.diff(np.concatenate([angles, angles[:1] + 2.0 * math.pi]))
    widest = int(np.argmax(gaps))
    low = float(angles[(widest + 1) % angles.size])
    width = 2.0 * math.pi - float(gaps[widest])
    low = math.atan2(math.sin(low), math.cos(low))
    return low, low + width


def score_mapping(mapping: dict, settings: ScoringSettings) -> dict:
    """Metrics of one design mapping over the required workspace.

    Raises:
        DesignError: the mapping is not a valid design.
    """
    design = design_from_mapping(mapping)
    poses = cached_required_poses(design, settings)
    count = len(settings.orientations)
    per_orientation = len(poses) // max(count, 1)
    blocks = [slice(k * per_orientation, (k + 1) * per_orientation) for k in range(count)]
    # Many designs per worker: the backend for a long-running caller (compiled when available),
    # the same for every design, whatever its number of poses.
    result = node_values(
        design,
        poses,
        settings.method,
        settings.edge_points,
        blocks,
        corners_first=settings.corners_first,
    )
    ok = result.status == Status.OK
    position, orientation = result.position, result.orientation
    row: dict = {"n_nodes": int(len(poses))}
    counts = np.bincount(result.status, minlength=len(Status))
    for status in Status:
        row[f"n_{status.name.lower()}"] = int(counts[status])
    row["worst_position_error"] = _nanmax(position)
    row["p95_position_error"] = float(np.percentile(position[ok], 95.0)) if ok.any() else math.nan
    row["worst_orientation_error"] = _nanmax(orientation)
    row["fraction_ok"] = float(ok.mean()) if len(ok) else 0.0
    row["min_singularity_measure"] = _nanmin(np.abs(result.min_type2_measure))
    for k, block in enumerate(blocks):
        row[f"worst_position_error_o{k}"] = _nanmax(position[block])
        row[f"worst_orientation_error_o{k}"] = _nanmax(orientation[block])
    strokes, required = [], []
    for leg_index, leg in enumerate(design.legs):
        low, high = joint_span(result.nominal_joints[:, leg_index], not leg.actuated_is_prismatic)
        eps = float(design.eps[leg_index])
        n = leg_index + 1
        row[f"stroke_{n}"], row[f"joint_low_{n}"], row[f"joint_high_{n}"] = high - low, low, high
        row[f"eps_{n}"] = eps
        strokes.append(high - low)
        required.append(high - low + 2.0 * eps)
    row["stroke"] = _nanmax(np.array(strokes))
    row["required_stroke"] = _nanmax(np.array(required))
    if settings.certify:
        row.update(certified_row(design, settings))
    return row


def certified_row(design, settings: ScoringSettings) -> dict:
    """The certified bound of the max position error over the design's workspace and the
    range of the study's orientations (:func:`parerr_ros.maps.certify.certify`)."""
    from parerr_ros.maps.certify import certify

    phi = (min(settings.orientations), max(settings.orientations))
    bound = certify(
        design,
        design.workspace,
        phi,
        gap=settings.certify_gap,
        max_seconds=settings.certify_seconds,
    )
    upper = float(bound.position_upper)
    return {
        "certified_worst_position_error": upper if math.isfinite(upper) else math.nan,
        "certified_position_lower": float(bound.position_lower.value),
        "certified_flagged_fraction": float(bound.flagged_fraction),
        "certified_seconds": float(bound.seconds),
        CERTIFIED_BOOL: bool(bound.reached),
    }


def _nanmax(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(finite.max()) if finite.size else math.nan


def _nanmin(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(finite.min()) if finite.size else math.nan


def judge(row: dict, constraints, labels: dict[str, str] | None = None) -> tuple[bool, str]:
    """Feasibility of a scored row under the study's constraints, with the reasons if not.

    Args:
        row: a row from :func:`score_batch`; constraints: a :class:`~.spec.Constraints`.
    Returns:
        (feasible, reason text; empty when feasible).
    """
    if row.get("status") != "ok":
        return False, row.get("reason", "") or row.get("status", "")
    reasons = []
    fraction = row["fraction_ok"]
    if not fraction >= constraints.min_fraction_ok:
        bad = [
            f"{row[f'n_{name}']} {name}"
            for name in NODE_STATUSES
            if name != "ok" and row.get(f"n_{name}", 0)
        ]
        reasons.append(
            f"{row['n_ok']} of {row['n_nodes']} nodes OK ({', '.join(bad)}), "
            f"below {constraints.min_fraction_ok:g}"
        )
    for leg in (1, 2, 3):
        need = row[f"stroke_{leg}"] + 2.0 * row[f"eps_{leg}"]
        limit = constraints.max_stroke[leg - 1]
        if not need <= limit:
            reasons.append(f"leg {leg} needs a {need:.6g} stroke (incl. ±eps), over {limit:.6g}")
    for metric, bound in constraints.upper.items():
        if not row[metric] <= bound:
            reasons.append(f"{metric} {row[metric]:.6g} > {bound:.6g}")
    for metric, bound in constraints.lower.items():
        if not row[metric] >= bound:
            reasons.append(f"{metric} {row[metric]:.6g} < {bound:.6g}")
    return not reasons, "; ".join(reasons)
