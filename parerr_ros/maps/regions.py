"""Regions of the platform centre as the certifier needs them: which cells (rectangles) meet a
region, cells trimmed to the bounding box of their part in it, the area of a region inside a
rectangle, and points moved into a region. Exact for the three workspace kinds (disk,
rectangle, polygon); areas of a disk by its circumscribed 720-gon.
"""

from __future__ import annotations

import math

import numpy as np

from ..accuracy.workspace import DiskWorkspace, PolygonWorkspace, RectangleWorkspace, Workspace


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


def clipped_area(polygon: np.ndarray, box: np.ndarray) -> float:
    """Area of ``polygon`` inside the rectangle box = (x_lo, x_hi, y_lo, y_hi)
    (Sutherland-Hodgman against the rectangle's four half-planes, over all vertices at once)."""
    points = np.asarray(polygon, dtype=float)
    for axis, bound, keep_above in (
        (0, box[0], True),
        (0, box[1], False),
        (1, box[2], True),
        (1, box[3], False),
    ):
        if not len(points):
            return 0.0
        previous = np.roll(points, 1, axis=0)
        inside = points[:, axis] >= bound if keep_above else points[:, axis] <= bound
        inside_before = np.roll(inside, 1)
        crossing = inside != inside_before
        with np.errstate(divide="ignore", invalid="ignore"):  # only crossings are kept
            t = (bound - previous[:, axis]) / (points[:, axis] - previous[:, axis])
            cut = previous + t[:, None] * (points - previous)
        # each vertex gives its edge's crossing (if any), then itself (if inside), in order
        slots = np.stack([cut, points], axis=1).reshape(-1, 2)
        keep = np.stack([crossing, inside], axis=1).reshape(-1)
        points = slots[keep]
    if len(points) < 3:
        return 0.0
    xs, ys = points[:, 0], points[:, 1]
    return 0.5 * abs(float(np.dot(xs, np.roll(ys, -1)) - np.dot(np.roll(xs, -1), ys)))


def clipped_areas(polygon: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(N,) areas of ``polygon`` inside each rectangle of ``boxes`` (N, 4 or more: x_lo, x_hi,
    y_lo, y_hi first). A rectangle that meets no edge's bounding box lies wholly inside or
    wholly outside: its area or 0, by its centre; the others are clipped (:func:`clipped_area`)."""
    boxes = np.asarray(boxes, dtype=float).reshape(-1, boxes.shape[-1] if len(boxes) else 4)
    areas = np.zeros(len(boxes))
    if not len(boxes):
        return areas
    start, end = polygon, np.roll(polygon, -1, axis=0)
    edge_lo, edge_hi = np.minimum(start, end), np.maximum(start, end)
    crossing = np.zeros(len(boxes), dtype=bool)
    for first in range(0, len(boxes), 4096):  # (4096, K) comparisons at a time
        part = boxes[first : first + 4096]
        crossing[first : first + 4096] = (
            (part[:, None, 0] <= edge_hi[None, :, 0])
            & (part[:, None, 1] >= edge_lo[None, :, 0])
            & (part[:, None, 2] <= edge_hi[None, :, 1])
            & (part[:, None, 3] >= edge_lo[None, :, 1])
        ).any(axis=1)
    plain = np.flatnonzero(~crossing)
    centres = np.stack(
        [0.5 * (boxes[plain, 0] + boxes[plain, 1]), 0.5 * (boxes[plain, 2] + boxes[plain, 3])],
        axis=1,
    )
    whole = (boxes[plain, 1] - boxes[plain, 0]) * (boxes[plain, 3] - boxes[plain, 2])
    inside = _inside_polygon(polygon, centres[:, 0], centres[:, 1])  # never on the boundary
    areas[plain] = np.where(inside, whole, 0.0)
    for row in np.flatnonzero(crossing):
        areas[row] = clipped_area(polygon, boxes[row, :4])
    return areas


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


def trim_cells_to_region(region: Workspace, cells: np.ndarray) -> np.ndarray:
    """The cells (N, 6) with their (x, y) rectangles shrunk to a box that holds their part in
    the region: for a disk, the exact bounding box of rectangle and disk, rounded outward; for a
    rectangle, the intersection; for a polygon, the intersection with its bounding box. A bound
    over the trimmed cell still covers every pose of the region the cell held, and fewer poses
    beyond the region (at the 3-RPR's rim, 5 mm from its singular circle, those had the
    largest upper bounds). Cells that do not meet the region are returned as they are."""
    trimmed = np.array(cells, dtype=float, copy=True)
    x_lo, x_hi, y_lo, y_hi = (trimmed[:, k] for k in range(4))
    if isinstance(region, DiskWorkspace):
        cx, cy, radius = float(region.center[0]), float(region.center[1]), float(region.radius)
        # the rectangle's points in the disk have |x - cx| <= sqrt(R^2 - dy^2), dy the distance
        # from cy to [y_lo, y_hi] (and the same in y); the radicand gets 16 ulps of R^2 for the
        # rounding of R^2, dy^2 and their difference, so the box only grows (by < 1e-7 R)
        slack = 16.0 * np.finfo(float).eps * radius * radius
        dy = np.maximum(np.maximum(y_lo - cy, cy - y_hi), 0.0)
        dx = np.maximum(np.maximum(x_lo - cx, cx - x_hi), 0.0)
        with np.errstate(invalid="ignore"):
            reach_x = np.nextafter(
                np.sqrt(np.maximum(radius * radius - dy * dy, 0.0) + slack), np.inf
            )
            reach_y = np.nextafter(
                np.sqrt(np.maximum(radius * radius - dx * dx, 0.0) + slack), np.inf
            )
        low = (np.nextafter(cx - reach_x, -np.inf), np.nextafter(cy - reach_y, -np.inf))
        high = (np.nextafter(cx + reach_x, np.inf), np.nextafter(cy + reach_y, np.inf))
    else:
        lower, upper = region.bounds()
        low, high = (float(lower[0]), float(lower[1])), (float(upper[0]), float(upper[1]))
    new = (
        np.maximum(x_lo, low[0]),
        np.minimum(x_hi, high[0]),
        np.maximum(y_lo, low[1]),
        np.minimum(y_hi, high[1]),
    )
    usable = (new[0] <= new[1]) & (new[2] <= new[3])
    for k in range(4):
        trimmed[:, k] = np.where(usable, new[k], trimmed[:, k])
    return trimmed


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
