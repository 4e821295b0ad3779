"""Workspace regions of the platform centre: disk, polygon, rectangle.

A region answers two questions: its bounding box, and which points lie strictly inside it.
Boundary points are excluded on purpose: the paper's 3-PRR workspace edges are Type 1
singular at phi = 0, and a grid point exactly on a boundary is not a usable pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Points closer than this to the boundary count as outside [m].
BOUNDARY_MARGIN = 1e-9


@dataclass(frozen=True)
class DiskWorkspace:
    """Disk of ``radius`` [m] about ``center`` (2,) [m]."""

    center: np.ndarray
    radius: float

    kind = "disk"

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower-left and upper-right corners of the bounding box, each (2,) [m]."""
        return self.center - self.radius, self.center + self.radius

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Boolean mask, shape (...), for points of shape (..., 2) [m]."""
        return self.contains_xy(points[..., 0], points[..., 1])

    def contains_xy(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """:meth:`contains` for coordinates given apart, broadcast against each other (a grid:
        columns (1, W) and rows (H, 1) give the (H, W) mask, with the same bits)."""
        return np.hypot(px - self.center[0], py - self.center[1]) < self.radius - BOUNDARY_MARGIN

    def grid_mask(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """:meth:`contains_xy` at the nodes of the grid of columns xs (W,) and rows ys (H,),
        both ascending: the (H, W) mask."""
        return self.contains_xy(xs[None, :], ys[:, None])

    def describe(self) -> str:
        return f"disk r={self.radius:g} m about ({self.center[0]:g}, {self.center[1]:g}) m"


@dataclass(frozen=True)
class RectangleWorkspace:
    """Axis-aligned rectangle from ``lower`` (2,) to ``upper`` (2,) [m]."""

    lower: np.ndarray
    upper: np.ndarray

    kind = "rectangle"

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.lower.copy(), self.upper.copy()

    def contains(self, points: np.ndarray) -> np.ndarray:
        return self.contains_xy(points[..., 0], points[..., 1])

    def contains_xy(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        low, high = self.lower + BOUNDARY_MARGIN, self.upper - BOUNDARY_MARGIN
        return ((px > low[0]) & (px < high[0])) & ((py > low[1]) & (py < high[1]))

    def grid_mask(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """:meth:`DiskWorkspace.grid_mask`."""
        return self.contains_xy(xs[None, :], ys[:, None])

    def describe(self) -> str:
        (x_low, y_low), (x_high, y_high) = self.lower, self.upper
        return f"rectangle [{x_low:g}, {x_high:g}] x [{y_low:g}, {y_high:g}] m"


@dataclass(frozen=True)
class PolygonWorkspace:
    """Simple polygon with ``vertices`` (K, 2) [m], in either winding order."""

    vertices: np.ndarray

    kind = "polygon"

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def contains(self, points: np.ndarray) -> np.ndarray:
        return self.contains_xy(points[..., 0], points[..., 1])

    def contains_xy(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        # Every term that depends on one coordinate only is computed on it alone (a row's
        # crossing abscissa, a column's offset): on a grid that is H or W values, not H x W.
        shape = np.broadcast_shapes(np.shape(px), np.shape(py))
        inside = np.zeros(shape, dtype=bool)
        near_edge = np.zeros(shape, dtype=bool)
        start = self.vertices
        end = np.roll(self.vertices, -1, axis=0)
        for edge in zip(start[:, 0], start[:, 1], end[:, 0], end[:, 1], strict=True):
            # Even-odd ray casting towards +x.
            crosses, x_cross = _edge_crossing(edge, py)
            inside ^= crosses & (px < x_cross)
            # Only points near the edge's line can be near the edge: the segment distance
            # is computed for those (the same test, on far fewer points).
            candidates = np.nonzero(_near_line(edge, px, py))
            if candidates[0].size:
                cx = np.broadcast_to(px, shape)[candidates]
                cy = np.broadcast_to(py, shape)[candidates]
                near_edge[candidates] |= _near_segment(edge, cx, cy)
        return inside & ~near_edge

    def grid_mask(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """:meth:`contains_xy` at the nodes of the grid of columns xs (W,) and rows ys (H,),
        both ascending, with the same bits, in O(H K + H W) for K edges instead of the K
        passes over the H x W grid of :meth:`contains_xy` (a map's mask was 30-80 ms).

        In a row, the nodes left of an edge's crossing are a prefix of the columns (a
        searchsorted on xs), so the row is a few runs of constant ray-casting parity; the
        nodes near an edge's line are an interval of columns, which is widened by two columns
        for rounding and then tested with :meth:`contains_xy`'s own expressions."""
        height, width = len(ys), len(xs)
        near_edge = np.zeros((height, width), dtype=bool)
        row_index = np.arange(height)
        crossing_rows, crossing_prefixes = [], []
        start = self.vertices
        end = np.roll(self.vertices, -1, axis=0)
        for edge in zip(start[:, 0], start[:, 1], end[:, 0], end[:, 1], strict=True):
            crosses, x_cross = _edge_crossing(edge, ys)
            crossing_rows.append(row_index[crosses])
            # Columns with xs < x_cross: [0, prefix).
            crossing_prefixes.append(np.searchsorted(xs, x_cross[crosses], side="left"))
            rows, cols = self._line_candidates(xs, ys, edge, _line_threshold(edge))
            if rows.size:
                px, py = xs[cols], ys[rows]
                keep = _near_line(edge, px, py)
                rows, cols = rows[keep], cols[keep]
                near_edge[rows, cols] |= _near_segment(edge, px[keep], py[keep])
        inside = _parity_runs(
            np.concatenate(crossing_rows), np.concatenate(crossing_prefixes), height, width
        )
        return inside & ~near_edge

    @staticmethod
    def _line_candidates(xs, ys, edge, threshold):
        """(rows, cols) of the nodes whose |cross product| with the edge's line may be <=
        threshold: per row, the columns around the line's abscissa, two more on each side."""
        x1, y1, x2, y2 = edge
        slope = y2 - y1  # line(x) = |slope (x - x1) - offset| in a row
        offset = (ys - y1) * (x2 - x1)
        width = len(xs)
        if slope == 0.0:  # horizontal edge: a whole row or nothing
            rows = np.flatnonzero(np.abs(offset) <= threshold * (1.0 + 1e-9) + 1e-300)
            lower = np.zeros(rows.size, dtype=np.int64)
            upper = np.full(rows.size, width, dtype=np.int64)
        else:
            centre = x1 + offset / slope
            half = threshold / abs(slope)
            lower = np.searchsorted(xs, centre - half, side="left") - 2
            upper = np.searchsorted(xs, centre + half, side="right") + 2
            rows = np.arange(len(ys))
            lower = np.clip(lower, 0, width)
            upper = np.clip(upper, 0, width)
        counts = np.maximum(upper - lower, 0)
        rows = np.repeat(rows, counts)
        offsets = np.repeat(np.cumsum(counts) - counts, counts)
        cols = np.repeat(lower, counts) + (np.arange(rows.size) - offsets)
        return rows, cols

    def describe(self) -> str:
        return f"polygon with {len(self.vertices)} vertices"


Workspace = DiskWorkspace | RectangleWorkspace | PolygonWorkspace


def distance_to_segment(px, py, x1, y1, x2, y2):
    """Distance from points (px, py) to the segment (x1, y1)-(x2, y2)."""
    dx, dy = x2 - x1, y2 - y1
    length_sq = dx * dx + dy * dy
    t = np.clip(((px - x1) * dx + (py - y1) * dy) / length_sq, 0.0, 1.0)
    return np.hypot(px - (x1 + t * dx), py - (y1 + t * dy))


# The per-edge expressions of PolygonWorkspace.contains_xy, which grid_mask evaluates at
# fewer points: one copy, so that both give the same bits. edge: (x1, y1, x2, y2) [m].


def _edge_crossing(edge, py):
    """(crosses, x_cross): whether the edge crosses the row(s) py, and where (ray casting)."""
    x1, y1, x2, y2 = edge
    crosses = (y1 > py) != (y2 > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = x1 + (py - y1) * (x2 - x1) / (y2 - y1)
    return crosses, x_cross


def _line_threshold(edge) -> float:
    """Bound on |cross product| below which a point may lie within the margin of the edge."""
    x1, y1, x2, y2 = edge
    return 2.0 * BOUNDARY_MARGIN * max(np.hypot(x2 - x1, y2 - y1), 1e-300)


def _near_line(edge, px, py):
    """Candidates for _near_segment: |cross product| with the edge's line <= the threshold."""
    x1, y1, x2, y2 = edge
    return np.abs((px - x1) * (y2 - y1) - (py - y1) * (x2 - x1)) <= _line_threshold(edge)


def _near_segment(edge, px, py):
    """Points within BOUNDARY_MARGIN of the edge segment."""
    return distance_to_segment(px, py, *edge) <= BOUNDARY_MARGIN


def _parity_runs(rows: np.ndarray, prefixes: np.ndarray, height: int, width: int) -> np.ndarray:
    """(H, W) mask whose node (r, j) is True when an odd number of the crossings (rows[i],
    prefixes[i]) of row r have j < prefix: each row is m + 1 runs of alternating parity
    between its m sorted prefixes, written with one np.repeat."""
    order = np.lexsort((prefixes, rows))
    rows, prefixes = rows[order], prefixes[order]
    per_row = np.bincount(rows, minlength=height)
    runs_per_row = per_row + 1
    first_run = np.cumsum(runs_per_row) - runs_per_row
    rank = np.arange(rows.size) - (np.cumsum(per_row) - per_row)[rows]
    ends = np.empty(int(runs_per_row.sum()), dtype=np.int64)
    ends[first_run[rows] + rank] = prefixes
    ends[first_run + per_row] = width
    starts = np.empty_like(ends)
    starts[1:] = ends[:-1]
    starts[first_run] = 0
    run_row = np.repeat(np.arange(height), runs_per_row)
    run_rank = np.arange(ends.size) - first_run[run_row]
    parity = ((per_row[run_row] - run_rank) & 1).astype(bool)
    return np.repeat(parity, ends - starts).reshape(height, width)


def polygon_area(vertices: np.ndarray) -> float:
    """Signed area (shoelace formula) of a polygon (K, 2) [m^2]; positive if CCW."""
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _grid_indices(workspace: Workspace, step: float) -> tuple[np.ndarray, np.ndarray]:
    lower, upper = workspace.bounds()
    # Small tolerance so a bound that is a multiple of step is kept despite rounding.
    first = np.ceil(lower / step - 1e-9).astype(np.int64)
    last = np.floor(upper / step + 1e-9).astype(np.int64)
    return first, last


def grid_shape(workspace: Workspace, step: float) -> tuple[int, int]:
    """(H, W) of :func:`grid_points` without building the grid (to refuse huge requests)."""
    first, last = _grid_indices(workspace, step)
    width, height = (last - first + 1).tolist()
    return height, width


def grid_points(workspace: Workspace, step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Regular grid over the workspace's bounding box, aligned so that (0, 0) is a node.

    Returns:
        xs: (W,) column coordinates [m]; ys: (H,) row coordinates [m];
        inside: (H, W) mask of nodes strictly inside the workspace.
    """
    first, last = _grid_indices(workspace, step)
    xs = np.arange(first[0], last[0] + 1) * step
    ys = np.arange(first[1], last[1] + 1) * step
    return xs, ys, workspace.grid_mask(xs, ys)
