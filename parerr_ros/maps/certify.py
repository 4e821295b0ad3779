"""The certified worst case over a region: bounds L <= max <= U of the local maximum errors over
every nominal pose of a region, every orientation of a range and every joint-error vector of
the input-error box.

Branch and bound over items, an item being a cell of nominal poses (x, y, phi) times a sub-box
of joint errors; each item's upper bound comes from :func:`.accuracy.cell_bounds.item_bounds`
(interval enclosures with outward rounding, Krawczyk's test, a certified remainder; see
``docs/certified-bound.md``). The lower bound L is the largest local maximum the exact method
(``auto``, exact edge maxima) finds at poses of the region: attained, with its pose and joint
errors.

1. Certification. Each cell's joint-error box is split as an octree where Krawczyk's test
   fails (down to 1/16 per axis, and only where the errors are large against the cell). A
   cell is certified when every leaf passes the test and the solutions of face-adjacent
   leaves are proven to be the same branch (the enclosure of one lies in the other's
   uniqueness box), the branch through the nominal pose at dq = 0: then the actual pose of
   every (p0, dq) is the one reached continuously from p0. A cell that fails is halved; at
   the smallest cell size it is flagged with its reason (Type 1 or Type 2 singularity,
   unreachable pose, joint limits crossed, uniqueness not provable), and the bound covers
   the rest.
2. Refinement. Items whose upper bound exceeds (1 + gap) L are halved (the cell or the joint
   sub-box, whichever is larger in pose space) until the relative gap (U - L) / L is reached,
   or the budget of items or time is spent.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..accuracy import Status, local_max_errors
from ..accuracy.cell_bounds import CellReason, item_bounds, point_jacobian
from ..accuracy.design import RobotDesign
from ..accuracy.workspace import DiskWorkspace, PolygonWorkspace, RectangleWorkspace, Workspace

#: Octree levels of a cell's joint box in the certification (4: down to 1/16 per axis).
MAX_JOINT_LEVEL = 4
#: Cells per axis of the starting grid over the region's bounding box.
START_CELLS = 16
#: Cell halvings below the starting size before a failing cell is flagged.
MAX_CELL_DEPTH = 9
#: Cell halvings in the refinement beyond the smallest certified cell.
REFINE_EXTRA_DEPTH = 8
#: Joint sub-box halvings below the full box in the refinement.
MAX_JOINT_DEPTH = 12
#: Items evaluated in one vectorized batch.
BATCH = 40_000
#: A failing cell is tried with a finer joint box only when it is at most this many times
#: the size of the joint box's image in pose space.
CELL_TO_JOINT = 4.0


@dataclass
class Attained:
    """A lower bound with where it is attained: pose (x, y, phi) [m, rad], joint errors."""

    value: float = 0.0
    pose: tuple[float, float, float] | None = None
    joint_errors: tuple[float, float, float] | None = None


@dataclass
class CertifiedBound:
    """The answer of :func:`certify` (SI units)."""

    position_lower: Attained
    orientation_lower: Attained
    position_upper: float
    orientation_upper: float
    certified_cells: int
    flagged_cells: int
    flagged_fraction: float
    flagged_reasons: dict[str, dict]
    seconds: float
    items: int
    gap: float
    complete: bool  # False when a budget stopped the refinement
    cell_map: dict = field(default_factory=dict)  # cells and their bounds, for the picture

    @staticmethod
    def relative_gap(lower: float, upper: float) -> float:
        if not (lower > 0.0 and math.isfinite(upper)):
            return math.inf
        return (upper - lower) / lower

    @property
    def position_gap(self) -> float:
        return self.relative_gap(self.position_lower.value, self.position_upper)

    @property
    def orientation_gap(self) -> float:
        return self.relative_gap(self.orientation_lower.value, self.orientation_upper)

    @property
    def reached(self) -> bool:
        """The gap is reached on both errors with no flagged cell."""
        return (
            self.flagged_cells == 0
            and self.position_gap <= self.gap
            and self.orientation_gap <= self.gap
        )

    def summary(self) -> dict:
        """The JSON answer of ``parerr certify --json`` (SI units)."""

        def one(lower: Attained, upper: float) -> dict:
            attained = None
            if lower.pose is not None:
                attained = {
                    "x": lower.pose[0],
                    "y": lower.pose[1],
                    "phi": lower.pose[2],
                    "joint_errors": list(lower.joint_errors),
                }
            gap = self.relative_gap(lower.value, upper)
            return {
                "lower": lower.value if lower.pose is not None else None,
                "upper": upper if math.isfinite(upper) else None,
                "relative_gap": gap if math.isfinite(gap) else None,
                "attained_at": attained,
            }

        return {
            "position_error": one(self.position_lower, self.position_upper),
            "orientation_error": one(self.orientation_lower, self.orientation_upper),
            "cells": {
                "certified": self.certified_cells,
                "flagged": self.flagged_cells,
                "flagged_area_fraction": self.flagged_fraction,
                "flagged_reasons": self.flagged_reasons,
            },
            "gap_target": self.gap,
            "gap_reached": self.reached,
            "complete": self.complete,
            "items": self.items,
            "seconds": self.seconds,
        }


# ------------------------------------------------------------------------- region geometry


def region_polygon(region: Workspace) -> np.ndarray:
    """The region as a polygon (K, 2) for areas: a disk by its circumscribed 720-gon (its area
    is larger by 1.3e-5 relative, so flagged fractions are not understated)."""
    if isinstance(region, PolygonWorkspace):
        return np.asarray(region.vertices, dtype=float)
    if isinstance(region, RectangleWorkspace):
        (x0, y0), (x1, y1) = region.lower, region.upper
        return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)
    angles = np.linspace(0.0, 2.0 * np.pi, 720, endpoint=False)
    radius = region.radius / math.cos(math.pi / 720)
    return region.center + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)


def _clipped_area(polygon: np.ndarray, box: np.ndarray) -> float:
    """Area of ``polygon`` inside the rectangle box = (x_lo, x_hi, y_lo, y_hi)
    (Sutherland-Hodgman against the rectangle's four half-planes)."""
    points = [tuple(p) for p in polygon]
    for axis, bound, keep_above in (
        (0, box[0], True),
        (0, box[1], False),
        (1, box[2], True),
        (1, box[3], False),
    ):
        if not points:
            return 0.0
        clipped = []
        for index, current in enumerate(points):
            previous = points[index - 1]
            inside_now = (current[axis] >= bound) if keep_above else (current[axis] <= bound)
            inside_before = (previous[axis] >= bound) if keep_above else (previous[axis] <= bound)
            if inside_now != inside_before:
                t = (bound - previous[axis]) / (current[axis] - previous[axis])
                clipped.append(
                    (
                        previous[0] + t * (current[0] - previous[0]),
                        previous[1] + t * (current[1] - previous[1]),
                    )
                )
            if inside_now:
                clipped.append(current)
        points = clipped
    if len(points) < 3:
        return 0.0
    xs = np.array([p[0] for p in points])
    ys = np.array([p[1] for p in points])
    return 0.5 * abs(float(np.dot(xs, np.roll(ys, -1)) - np.dot(np.roll(xs, -1), ys)))


def cells_meet_region(region: Workspace, cells: np.ndarray) -> np.ndarray:
    """(N,) True where the cell's (x, y) rectangle meets the region (exact for the three
    region kinds, boundaries included)."""
    x_lo, x_hi, y_lo, y_hi = cells[:, 0], cells[:, 1], cells[:, 2], cells[:, 3]
    if isinstance(region, DiskWorkspace):
        nearest_x = np.clip(region.center[0], x_lo, x_hi)
        nearest_y = np.clip(region.center[1], y_lo, y_hi)
        return np.hypot(nearest_x - region.center[0], nearest_y - region.center[1]) <= region.radius
    if isinstance(region, RectangleWorkspace):
        return (
            (x_lo <= region.upper[0])
            & (x_hi >= region.lower[0])
            & (y_lo <= region.upper[1])
            & (y_hi >= region.lower[1])
        )
    vertices = np.asarray(region.vertices, dtype=float)
    meets = np.zeros(len(cells), dtype=bool)
    for cx, cy in ((x_lo, y_lo), (x_hi, y_lo), (x_lo, y_hi), (x_hi, y_hi)):
        meets |= _inside_polygon(vertices, cx, cy)
    starts, ends = vertices, np.roll(vertices, -1, axis=0)
    for (ax, ay), (bx, by) in zip(starts, ends, strict=True):
        meets |= _segment_meets_box(ax, ay, bx, by, x_lo, x_hi, y_lo, y_hi)
    return meets


def _inside_polygon(vertices: np.ndarray, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    inside = np.zeros(np.shape(px), dtype=bool)
    for (ax, ay), (bx, by) in zip(vertices, np.roll(vertices, -1, axis=0), strict=True):
        crosses = (ay > py) != (by > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = ax + (py - ay) * (bx - ax) / (by - ay)
        inside ^= crosses & (px < x_cross)
    return inside


def _segment_meets_box(ax, ay, bx, by, x_lo, x_hi, y_lo, y_hi) -> np.ndarray:
    """Liang-Barsky: the segment a-b meets each box (arrays)."""
    t0 = np.zeros(np.shape(x_lo))
    t1 = np.ones(np.shape(x_lo))
    ok = np.ones(np.shape(x_lo), dtype=bool)
    for p, q in (
        (-(bx - ax), ax - x_lo),
        (bx - ax, x_hi - ax),
        (-(by - ay), ay - y_lo),
        (by - ay, y_hi - ay),
    ):
        if p == 0.0:
            ok &= q >= 0.0
            continue
        r = q / p
        if p < 0.0:
            t0 = np.maximum(t0, r)
        else:
            t1 = np.minimum(t1, r)
    return ok & (t0 <= t1)


def project_into_region(region: Workspace, points: np.ndarray) -> np.ndarray:
    """The points (N, 2) moved into the region (strictly inside, by its boundary margin)."""
    inside = region.contains(points)
    if inside.all():
        return points
    moved = points.copy()
    margin = 1e-9
    if isinstance(region, DiskWorkspace):
        offset = points - region.center
        distance = np.hypot(offset[:, 0], offset[:, 1])
        scale = np.where(
            distance > 0, (region.radius - 4 * margin) / np.maximum(distance, 1e-300), 0
        )
        moved = np.where(inside[:, None], points, region.center + offset * scale[:, None])
    elif isinstance(region, RectangleWorkspace):
        moved = np.clip(points, region.lower + 4 * margin, region.upper - 4 * margin)
    else:
        vertices = np.asarray(region.vertices, dtype=float)
        centroid = vertices.mean(axis=0)
        best = np.full(len(points), np.inf)
        for (ax, ay), (bx, by) in zip(vertices, np.roll(vertices, -1, axis=0), strict=True):
            dx, dy = bx - ax, by - ay
            t = np.clip(
                ((points[:, 0] - ax) * dx + (points[:, 1] - ay) * dy) / (dx * dx + dy * dy), 0, 1
            )
            foot = np.stack([ax + t * dx, ay + t * dy], axis=1)
            distance = np.hypot(*(points - foot).T)
            closer = (~inside) & (distance < best)
            best = np.where(closer, distance, best)
            moved = np.where(
                closer[:, None],
                foot
                + 4e-9 * (centroid - foot) / np.linalg.norm(centroid - foot, axis=1, keepdims=True),
                moved,
            )
    return moved


# ---------------------------------------------------------------------------- the driver


def _split(cells: np.ndarray, lever: float) -> np.ndarray:
    """Halve each cell (N, 6) along its widest axis (phi scaled by the platform lever):
    the (2N, 6) children, first halves then second halves."""
    widths = np.stack(
        [cells[:, 1] - cells[:, 0], cells[:, 3] - cells[:, 2], (cells[:, 5] - cells[:, 4]) * lever],
        axis=1,
    )
    axis = np.argmax(widths, axis=1)
    low, high = cells.copy(), cells.copy()
    rows = np.arange(len(cells))
    middle = 0.5 * (cells[rows, 2 * axis] + cells[rows, 2 * axis + 1])
    low[rows, 2 * axis + 1] = middle
    high[rows, 2 * axis] = middle
    return np.concatenate([low, high])


def _split_leaves(cell, lo, hi):
    """Each joint leaf (unit box lo..hi, (N, 3)) into its 8 octants, with its cell index."""
    middle = 0.5 * (lo + hi)
    parts_lo, parts_hi = [], []
    for index in range(8):
        upper = np.array([(index >> bit) & 1 for bit in range(3)], dtype=bool)
        parts_lo.append(np.where(upper, middle, lo))
        parts_hi.append(np.where(upper, hi, middle))
    return np.tile(cell, 8), np.concatenate(parts_lo), np.concatenate(parts_hi)


def _select(results, mask) -> dict:
    """The per-leaf arrays the certification keeps, of the leaves where ``mask`` holds."""
    merged = _merge(
        [
            {
                "position": b.position,
                "orientation": b.orientation,
                "centre": b.centre_error,
                "box": b.box_radius,
                "enclosure": b.enclosure_radius,
            }
            for b in results
        ]
    )
    return {name: values[mask] for name, values in merged.items()}


def _unproven(count: int):
    """Placeholder bounds of ``count`` leaves that were not evaluated (budget spent)."""
    from types import SimpleNamespace

    nan1, nan3 = np.full(count, np.nan), np.full((count, 3), np.nan)
    return SimpleNamespace(
        reason=np.full(count, CellReason.NOT_PROVEN, dtype=np.int8),
        position=nan1,
        orientation=nan1,
        centre_error=nan3,
        box_radius=nan3,
        enclosure_radius=nan3,
    )


def _merge(parts: list[dict]) -> dict:
    return {name: np.concatenate([part[name] for part in parts]) for name in parts[0]}


def _same_branch(lo, hi, centre, box, enclosure) -> bool:
    """True when one cell's proven joint leaves (unit boxes lo, hi (n, 3); their d*, D, K)
    carry one branch: for every face-adjacent pair, one leaf's enclosure lies in the other's
    uniqueness box, and the leaves touching dq = 0 hold the nominal pose (|d*| <= D)."""
    touch_zero = np.all((lo <= 0.0) & (hi >= 0.0), axis=1)
    if not np.all(np.abs(centre[touch_zero]) <= box[touch_zero]):
        return False
    if len(lo) == 1:
        return True
    # face-adjacent: touching along one axis, overlapping with positive length along the others
    meets = (hi[:, None, :] == lo[None, :, :]) | (lo[:, None, :] == hi[None, :, :])
    overlaps = (lo[:, None, :] < hi[None, :, :]) & (lo[None, :, :] < hi[:, None, :])
    adjacent = np.zeros((len(lo), len(lo)), dtype=bool)
    for axis in range(3):
        others = [k for k in range(3) if k != axis]
        adjacent |= meets[..., axis] & overlaps[..., others[0]] & overlaps[..., others[1]]
    first, second = np.nonzero(np.triu(adjacent, 1))
    gap = np.abs(centre[first] - centre[second])
    forward = np.all(gap + enclosure[first] <= box[second], axis=1)
    backward = np.all(gap + enclosure[second] <= box[first], axis=1)
    return bool(np.all(forward | backward))


def certify(
    design: RobotDesign,
    region: Workspace,
    phi_range: tuple[float, float],
    *,
    gap: float = 0.01,
    max_items: int = 50_000_000,
    max_seconds: float = 600.0,
    progress: Callable[[float, str], None] | None = None,
) -> CertifiedBound:
    """Certified bounds of the local maximum position and orientation errors over ``region``
    (the platform centre) x ``phi_range`` [rad] (equal ends: one orientation) x the joint box.

    Raises:
        ValueError: a gap that is not positive, or an empty orientation range.
    """
    if not (gap > 0.0 and math.isfinite(gap)):
        raise ValueError(f"gap must be a positive number (got {gap!r})")
    phi_lo, phi_hi = float(phi_range[0]), float(phi_range[1])
    if not (math.isfinite(phi_lo) and math.isfinite(phi_hi) and phi_lo <= phi_hi):
        raise ValueError(f"orientation range must be finite with lo <= hi (got {phi_range!r})")
    started = time.monotonic()
    eps = np.asarray(design.eps, dtype=float)
    lever = max(design.platform_lever, 1e-3)
    lower, upper = region.bounds()
    side = float(max(upper - lower)) / START_CELLS
    nx = max(1, math.ceil((upper[0] - lower[0]) / side))
    ny = max(1, math.ceil((upper[1] - lower[1]) / side))
    nphi = 1 if phi_hi == phi_lo else max(1, math.ceil((phi_hi - phi_lo) * lever / side))
    xs = lower[0] + side * np.arange(nx + 1)
    ys = lower[1] + side * np.arange(ny + 1)
    ps = np.linspace(phi_lo, phi_hi, nphi + 1)
    grid = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nphi), indexing="ij"), -1)
    grid = grid.reshape(-1, 3)
    cells = np.stack(
        [
            xs[grid[:, 0]],
            xs[grid[:, 0] + 1],
            ys[grid[:, 1]],
            ys[grid[:, 1] + 1],
            ps[grid[:, 2]],
            ps[grid[:, 2] + 1],
        ],
        axis=1,
    )
    cells = cells[cells_meet_region(region, cells)]
    min_side = side / 2**MAX_CELL_DEPTH
    polygon = region_polygon(region)
    region_area = _clipped_area(polygon, np.array([lower[0], upper[0], lower[1], upper[1]]))
    phi_width = phi_hi - phi_lo

    position_lower = Attained()
    orientation_lower = Attained()

    def report(fraction: float, text: str) -> None:
        if progress is not None:
            progress(min(max(fraction, 0.0), 1.0), text)

    def lower_bounds(points: np.ndarray) -> None:
        """Raise L by the exact local maxima at these nominal poses (N, 3), moved into the
        region."""
        if not len(points):
            return
        points = points.copy()
        points[:, :2] = project_into_region(region, points[:, :2])
        points[:, 2] = np.clip(points[:, 2], phi_lo, phi_hi)
        result = local_max_errors(design, points, method="auto")
        ok = result.status == Status.OK
        for values, joints, attained in (
            (result.max_position_error, result.position_worst_joint_errors, position_lower),
            (
                result.max_orientation_error,
                result.orientation_worst_joint_errors,
                orientation_lower,
            ),
        ):
            candidates = np.where(ok, values, -np.inf)
            best = int(np.argmax(candidates))
            if candidates[best] > attained.value:
                attained.value = float(candidates[best])
                attained.pose = tuple(float(v) for v in points[best])
                attained.joint_errors = tuple(float(v) for v in joints[best])

    # ---------------------------------------------------------------- 1. certification
    flagged_cells: list[np.ndarray] = []
    flagged_codes: list[int] = []
    parts: dict[str, list] = {
        name: [] for name in ("cells", "lo", "hi", "pos", "ori", "centre", "box")
    }
    certified_cells = 0
    evaluated = 0
    depth = 0
    pending = cells
    hard_reasons = (CellReason.UNREACHABLE, CellReason.JOINT_LIMITS, CellReason.TYPE1)
    while len(pending):
        # L from every cell centre in the region: a lower bound of the region's worst case
        # wherever it is; U covers the certified cells (the flagged ones are reported)
        lower_bounds(_centres(pending))
        status = np.full(len(pending), -1)
        last_reason = np.full(len(pending), int(CellReason.NOT_PROVEN))
        # a finer joint box helps where the errors are large against the cell (the map is
        # nonlinear over the joint box); elsewhere a failing cell is halved at once
        joint_size = _joint_size(design, pending, eps)
        escalate = _cell_size(pending, lever) <= CELL_TO_JOINT * joint_size
        # joint leaves of every cell, in units of eps: each failing leaf is split in 8
        leaf_cell = np.arange(len(pending))
        leaf_lo = np.full((len(pending), 3), -1.0)
        leaf_hi = np.full((len(pending), 3), 1.0)
        proven_leaves: list[tuple] = []
        for level in range(MAX_JOINT_LEVEL + 1):
            if not leaf_cell.size or time.monotonic() - started > max_seconds:
                break
            reason = np.empty(leaf_cell.size, dtype=np.int8)
            results = []
            for start in range(0, leaf_cell.size, BATCH):
                if time.monotonic() - started > max_seconds:
                    reason[start:] = CellReason.NOT_PROVEN  # not evaluated: not proven
                    break
                part = slice(start, start + BATCH)
                bounds = item_bounds(
                    design, pending[leaf_cell[part]], leaf_lo[part] * eps, leaf_hi[part] * eps
                )
                reason[part] = bounds.reason
                results.append(bounds)
            solved = sum(len(b.reason) for b in results)
            if solved < leaf_cell.size:  # stopped by the budget: the rest is not proven
                results.append(_unproven(leaf_cell.size - solved))
            evaluated += leaf_cell.size
            good = reason == 0
            proven_leaves.append(
                (leaf_cell[good], leaf_lo[good], leaf_hi[good], _select(results, good))
            )
            bad_cells = np.unique(leaf_cell[~good])
            worst = np.zeros(len(pending), dtype=np.int8)
            np.maximum.at(worst, leaf_cell[~good], reason[~good])
            hard = np.isin(worst, hard_reasons)
            give_up = np.zeros(len(pending), dtype=bool)
            give_up[bad_cells] = hard[bad_cells] | ~escalate[bad_cells] | (level == MAX_JOINT_LEVEL)
            last_reason[bad_cells] = worst[bad_cells]
            status[give_up] = np.where(hard[give_up], worst[give_up], last_reason[give_up])
            split = ~good & ~give_up[leaf_cell]
            leaf_cell, leaf_lo, leaf_hi = _split_leaves(
                leaf_cell[split], leaf_lo[split], leaf_hi[split]
            )
        status[np.isin(np.arange(len(pending)), leaf_cell) & (status < 0)] = CellReason.NOT_PROVEN
        # cells whose every leaf is proven: the branch check over their leaves
        done = np.flatnonzero(status < 0)
        if done.size and proven_leaves:
            cell_of = np.concatenate([p[0] for p in proven_leaves])
            lo_all = np.concatenate([p[1] for p in proven_leaves])
            hi_all = np.concatenate([p[2] for p in proven_leaves])
            merged = _merge([p[3] for p in proven_leaves])
            order = np.argsort(cell_of, kind="stable")
            cell_of, lo_all, hi_all = cell_of[order], lo_all[order], hi_all[order]
            merged = {name: values[order] for name, values in merged.items()}
            starts = np.searchsorted(cell_of, done, side="left")
            ends = np.searchsorted(cell_of, done, side="right")
            certified_now = []
            for cell, first, last in zip(done, starts, ends, strict=True):
                rows = slice(first, last)
                if _same_branch(
                    lo_all[rows],
                    hi_all[rows],
                    merged["centre"][rows],
                    merged["box"][rows],
                    merged["enclosure"][rows],
                ):
                    status[cell] = 0
                    certified_now.append((cell, rows))
                else:
                    status[cell] = CellReason.NOT_PROVEN
            if certified_now:
                certified_cells += len(certified_now)
                for cell, rows in certified_now:
                    count = rows.stop - rows.start
                    parts["cells"].append(np.repeat(pending[cell][None], count, axis=0))
                    parts["lo"].append(lo_all[rows] * eps)
                    parts["hi"].append(hi_all[rows] * eps)
                    for name, key in (
                        ("pos", "position"),
                        ("ori", "orientation"),
                        ("centre", "centre"),
                        ("box", "box"),
                    ):
                        parts[name].append(merged[key][rows])
        status = np.where(status < 0, last_reason, status)
        failing = status > 0
        small = _cell_size(pending, lever) <= 2.0 * min_side * 1.000001
        out_of_budget = time.monotonic() - started > max_seconds or evaluated > max_items
        final = failing & (small | out_of_budget)
        flagged_cells.extend(pending[final])
        flagged_codes.extend(status[final].tolist())
        children = _split(pending[failing & ~final], lever)
        pending = children[cells_meet_region(region, children)]
        depth += 1
        report(
            0.4 * min(depth / MAX_CELL_DEPTH, 1.0),
            f"certifying: {certified_cells} cells certified, {len(flagged_cells)} flagged, "
            f"{len(pending)} being halved",
        )

    # ---------------------------------------------------------------- 2. refinement
    items = {
        name: np.concatenate(v) if v else np.empty((0,) + _SHAPES[name])
        for name, v in parts.items()
    }
    anchor_centre, anchor_box = items["centre"].copy(), items["box"].copy()
    frozen = np.zeros(len(items["pos"]), dtype=bool)
    complete = True
    min_joint = eps / 2**MAX_JOINT_DEPTH
    while len(items["pos"]):
        position_upper = float(np.max(items["pos"]))
        orientation_upper = float(np.max(items["ori"]))
        gaps = (
            CertifiedBound.relative_gap(position_lower.value, position_upper),
            CertifiedBound.relative_gap(orientation_lower.value, orientation_upper),
        )
        report(
            0.4 + 0.6 * min(1.0, gap / max(max(gaps), 1e-300)),
            f"refining: gaps {gaps[0]:.3%} (position), {gaps[1]:.3%} (orientation), "
            f"{len(items['pos'])} items",
        )
        if max(gaps) <= gap:
            break
        if time.monotonic() - started > max_seconds or evaluated > max_items:
            complete = False
            break
        target = 1.0 + 0.98 * gap
        select = ~frozen & (
            (items["pos"] > target * position_lower.value)
            | (items["ori"] > target * orientation_lower.value)
        )
        index = np.flatnonzero(select)
        if not index.size:
            break
        index = index[np.argsort(-(items["pos"][index] / max(position_lower.value, 1e-300)))][
            : BATCH // 2
        ]
        half = _half_sizes(items["cells"][index], lever)
        joint_half = 0.5 * (items["hi"][index] - items["lo"][index])
        image = _joint_image(design, items, index, joint_half)
        split_cell = half.max(axis=1) >= image.max(axis=1)
        can_cell = _cell_size(items["cells"][index], lever) > min_side / 2**REFINE_EXTRA_DEPTH
        can_joint = (joint_half > 0.5 * min_joint).any(axis=1)
        split_cell = np.where(
            can_cell & ~can_joint, True, np.where(can_joint & ~can_cell, False, split_cell)
        )
        stuck = ~(can_cell | can_joint)
        frozen[index[stuck]] = True
        index, split_cell, image = index[~stuck], split_cell[~stuck], image[~stuck]
        if not index.size:
            continue
        child_cells, child_lo, child_hi, parent = [], [], [], []
        cell_rows = index[split_cell]
        if cell_rows.size:
            halves = _split(items["cells"][cell_rows], lever)
            child_cells.append(halves)
            child_lo.append(np.tile(items["lo"][cell_rows], (2, 1)))
            child_hi.append(np.tile(items["hi"][cell_rows], (2, 1)))
            parent.append(np.tile(cell_rows, 2))
        joint_rows = index[~split_cell]
        if joint_rows.size:
            axis = np.argmax(image[~split_cell], axis=1)
            lo, hi = items["lo"][joint_rows], items["hi"][joint_rows]
            rows = np.arange(joint_rows.size)
            middle = 0.5 * (lo[rows, axis] + hi[rows, axis])
            first_hi, second_lo = hi.copy(), lo.copy()
            first_hi[rows, axis] = middle
            second_lo[rows, axis] = middle
            child_cells.append(np.tile(items["cells"][joint_rows], (2, 1)))
            child_lo.append(np.concatenate([lo, second_lo]))
            child_hi.append(np.concatenate([first_hi, hi]))
            parent.append(np.tile(joint_rows, 2))
        child_cells = np.concatenate(child_cells)
        child_lo, child_hi = np.concatenate(child_lo), np.concatenate(child_hi)
        parent = np.concatenate(parent)
        bounds = item_bounds(design, child_cells, child_lo, child_hi)
        evaluated += len(parent)
        # the child's solution (in its enclosure) is the anchor's, unique in the anchor's box
        inside = (
            np.abs(bounds.centre_error - anchor_centre[parent]) + bounds.enclosure_radius
            <= anchor_box[parent]
        ).all(axis=1)
        valid = (bounds.reason == 0) & inside
        # children outside the region are dropped, not bounded
        meets = cells_meet_region(region, child_cells)
        # a parent is replaced only when both its children are valid
        parent_ok = np.ones(len(items["pos"]), dtype=bool)
        np.logical_and.at(parent_ok, parent, valid | ~meets)
        replaced = np.zeros(len(items["pos"]), dtype=bool)
        replaced[index] = parent_ok[index]
        frozen[index[~parent_ok[index]]] = True
        take = parent_ok[parent] & meets
        if cell_rows.size:
            new_cells = child_cells[: 2 * cell_rows.size][take[: 2 * cell_rows.size]]
            lower_bounds(_centres(new_cells))
        keep = ~replaced
        items = {
            "cells": np.concatenate([items["cells"][keep], child_cells[take]]),
            "lo": np.concatenate([items["lo"][keep], child_lo[take]]),
            "hi": np.concatenate([items["hi"][keep], child_hi[take]]),
            "pos": np.concatenate([items["pos"][keep], bounds.position[take]]),
            "ori": np.concatenate([items["ori"][keep], bounds.orientation[take]]),
            "centre": np.concatenate([items["centre"][keep], bounds.centre_error[take]]),
            "box": np.concatenate([items["box"][keep], bounds.box_radius[take]]),
        }
        anchor_centre = np.concatenate([anchor_centre[keep], anchor_centre[parent[take]]])
        anchor_box = np.concatenate([anchor_box[keep], anchor_box[parent[take]]])
        frozen = np.concatenate([frozen[keep], np.zeros(int(take.sum()), dtype=bool)])

    position_upper = float(np.max(items["pos"])) if len(items["pos"]) else math.inf
    orientation_upper = float(np.max(items["ori"])) if len(items["ori"]) else math.inf
    if not len(items["pos"]):
        complete = False
    flagged_reasons: dict[str, dict] = {}
    flagged_measure = 0.0
    total = region_area * (phi_width if phi_width > 0 else 1.0)
    for cell, code in zip(flagged_cells, flagged_codes, strict=True):
        area = _clipped_area(polygon, cell[:4])
        measure = area * ((cell[5] - cell[4]) if phi_width > 0 else 1.0)
        flagged_measure += measure
        entry = flagged_reasons.setdefault(
            CellReason(code).label, {"cells": 0, "area_fraction": 0.0}
        )
        entry["cells"] += 1
        entry["area_fraction"] += measure / total
    return CertifiedBound(
        position_lower=position_lower,
        orientation_lower=orientation_lower,
        position_upper=position_upper,
        orientation_upper=orientation_upper,
        certified_cells=certified_cells,
        flagged_cells=len(flagged_cells),
        # the clipped areas add up to the region's up to rounding: never report more than all
        flagged_fraction=min(flagged_measure / total, 1.0) if total > 0 else 0.0,
        flagged_reasons=flagged_reasons,
        seconds=time.monotonic() - started,
        items=evaluated,
        gap=gap,
        complete=complete,
        cell_map={
            "cells": items["cells"],
            "position_upper": items["pos"],
            "orientation_upper": items["ori"],
            "flagged": np.array(flagged_cells).reshape(-1, 6),
        },
    )


_SHAPES = {"cells": (6,), "lo": (3,), "hi": (3,), "pos": (), "ori": (), "centre": (3,), "box": (3,)}


def _centres(cells: np.ndarray) -> np.ndarray:
    return np.stack([0.5 * (cells[:, 2 * k] + cells[:, 2 * k + 1]) for k in range(3)], axis=1)


def _half_sizes(cells: np.ndarray, lever: float) -> np.ndarray:
    """(N, 3) half widths of the cells in pose-space metres (phi times the lever)."""
    return 0.5 * np.stack(
        [cells[:, 1] - cells[:, 0], cells[:, 3] - cells[:, 2], (cells[:, 5] - cells[:, 4]) * lever],
        axis=1,
    )


def _cell_size(cells: np.ndarray, lever: float) -> np.ndarray:
    return 2.0 * _half_sizes(cells, lever).max(axis=1)


def _joint_size(design, cells: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """(N,) the largest pose-space image of a joint's full error at the cells' centres."""
    centre = _centres(cells)
    _, _, inverse = point_jacobian(design, centre)
    lever = max(design.platform_lever, 1e-3)
    size = np.sqrt(inverse[:, 0, :] ** 2 + inverse[:, 1, :] ** 2 + (lever * inverse[:, 2, :]) ** 2)
    return np.nan_to_num((size * eps).max(axis=1), nan=np.inf)


def _joint_image(design, items, index, joint_half) -> np.ndarray:
    """(N, 3) the pose-space size of each joint half width, |J_j| r_j at the item's centre
    (position part, with the orientation part times the lever)."""
    centre = _centres(items["cells"][index]) + items["centre"][index]
    _, _, inverse = point_jacobian(design, centre)
    lever = max(design.platform_lever, 1e-3)
    size = np.sqrt(inverse[:, 0, :] ** 2 + inverse[:, 1, :] ** 2 + (lever * inverse[:, 2, :]) ** 2)
    return np.nan_to_num(size * joint_half, nan=np.inf)
