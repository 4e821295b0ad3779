"""Regions of the platform centre as the certifier needs them: which cells (rectangles) meet a
region, the area of a region inside a rectangle, and points moved into a region. Exact for the
three workspace kinds (disk, rectangle, polygon); areas of a disk by its circumscribed 720-gon.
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
