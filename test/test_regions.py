"""Cells trimmed to the region (parerr_ros.maps.regions.trim_cells_to_region) against points of
the region sampled independently: the trimmed box holds every sampled point of the cell in the
region, and it is no larger than the extremes of those points allow (tight to the sampling's
resolution), for disks, rectangles and polygons."""

from __future__ import annotations

import numpy as np

from parerr_ros.accuracy.workspace import DiskWorkspace, PolygonWorkspace, RectangleWorkspace
from parerr_ros.maps.regions import cells_meet_region, trim_cells_to_region

SAMPLES = 50_001


def _boundary_points(region, box) -> np.ndarray:
    """Points of the box's edges and of the region's boundary, (M, 2), densely: the extremes
    of the box's part in a convex region lie on these."""
    x_lo, x_hi, y_lo, y_hi = box
    t = np.linspace(0.0, 1.0, SAMPLES)
    edges = [
        np.stack([x_lo + t * (x_hi - x_lo), np.full_like(t, y)], axis=1) for y in (y_lo, y_hi)
    ] + [np.stack([np.full_like(t, x), y_lo + t * (y_hi - y_lo)], axis=1) for x in (x_lo, x_hi)]
    if isinstance(region, DiskWorkspace):
        edges.append(_rim(region))
    return np.concatenate(edges)


def _rim(region, count=4_000_000) -> np.ndarray:
    """Points of the disk's rim (count, 2), pulled in by 1e-12 R (as floats, some would fall
    just outside): 3.8e-7 m apart on a 0.245 m disk."""
    key = (tuple(region.center), region.radius)
    if key not in _RIMS:
        angle = np.linspace(0.0, 2.0 * np.pi, count)
        unit = np.stack([np.cos(angle), np.sin(angle)], axis=1)
        _RIMS[key] = region.center + region.radius * (1.0 - 1e-12) * unit
    return _RIMS[key]


_RIMS: dict = {}


def _check(region, cells, resolution):
    meets = cells_meet_region(region, cells)
    trimmed = trim_cells_to_region(region, cells)
    assert np.array_equal(trimmed[~meets], cells[~meets])
    assert np.array_equal(trimmed[:, 4:], cells[:, 4:])
    for cell, box in zip(cells[meets], trimmed[meets], strict=True):
        points = _boundary_points(region, cell[:4])
        in_cell = (
            (points[:, 0] >= cell[0])
            & (points[:, 0] <= cell[1])
            & (points[:, 1] >= cell[2])
            & (points[:, 1] <= cell[3])
        )
        points = points[in_cell & region.contains(points)]
        if not len(points):
            continue  # the cell only touches the region
        # holds every point of the cell in the region ...
        assert (points[:, 0] >= box[0]).all() and (points[:, 0] <= box[1]).all()
        assert (points[:, 1] >= box[2]).all() and (points[:, 1] <= box[3]).all()
        # ... and is no larger than their extremes, to the sampling's resolution
        assert box[0] >= points[:, 0].min() - resolution
        assert box[1] <= points[:, 0].max() + resolution
        assert box[2] >= points[:, 1].min() - resolution
        assert box[3] <= points[:, 1].max() + resolution
        # never larger than the cell
        assert box[0] >= cell[0] and box[1] <= cell[1]
        assert box[2] >= cell[2] and box[3] <= cell[3]


def _cells_across(rng, centre, reach, count, side):
    """Random square cells (count, 6) of about ``side`` [m] whose centres are within ``reach``
    of ``centre``."""
    angle = rng.uniform(0, 2 * np.pi, count)
    radius = reach * np.sqrt(rng.uniform(0, 1, count))
    cx, cy = centre[0] + radius * np.cos(angle), centre[1] + radius * np.sin(angle)
    half = side * rng.uniform(0.1, 1.0, count)
    return np.stack([cx - half, cx + half, cy - half, cy + half, 0 * cx, 0 * cx + 0.1], axis=1)


def test_disk_cells_are_trimmed_to_the_bounding_box_of_their_part_in_the_disk():
    rng = np.random.default_rng(7)
    region = DiskWorkspace(np.array([0.01, -0.02]), 0.245)
    # cells straddling the rim (most of them), fully inside, fully outside, and a tangent one
    cells = _cells_across(rng, region.center, 0.26, 40, 0.004)
    rim_cells = []
    for angle in rng.uniform(0, 2 * np.pi, 40):
        point = region.center + region.radius * np.array([np.cos(angle), np.sin(angle)])
        shift = rng.uniform(-1.0, 1.0, 2) * 0.0005
        rim_cells.append(
            [
                point[0] + shift[0] - 3e-4,
                point[0] + shift[0] + 3e-4,
                point[1] + shift[1] - 3e-4,
                point[1] + shift[1] + 3e-4,
                0.0,
                0.1,
            ]
        )
    top = region.center[1] + region.radius
    tangent = [[region.center[0] - 1e-3, region.center[0] + 1e-3, top, top + 1e-3, 0.0, 0.1]]
    cells = np.concatenate([cells, np.array(rim_cells), np.array(tangent)])
    assert cells_meet_region(region, cells).sum() > 50
    # the edges are sampled every 1.6e-7 m at most (the rim's axis extremes to ~1e-13 m), and
    # the trimmed box may exceed the exact one by sqrt(16 ulp) R = 1.5e-8 m
    _check(region, cells, resolution=3e-7)


def test_rectangle_and_polygon_cells_are_trimmed_to_the_region_or_its_bounding_box():
    rng = np.random.default_rng(8)
    rectangle = RectangleWorkspace(np.array([-0.1, -0.05]), np.array([0.2, 0.15]))
    cells = _cells_across(rng, np.array([0.05, 0.05]), 0.2, 60, 0.02)
    _check(rectangle, cells, resolution=1e-6)  # edges sampled every 8e-7 m at most
    triangle = PolygonWorkspace(np.array([[0.0, 0.3], [-0.26, -0.15], [0.26, -0.15]]))
    cells = _cells_across(rng, np.array([0.0, 0.0]), 0.3, 60, 0.02)
    trimmed = trim_cells_to_region(triangle, cells)
    lower, upper = triangle.bounds()
    meets = cells_meet_region(triangle, cells)
    # a polygon's cells are clipped to its bounding box only: a superset of their part in it
    assert (trimmed[meets, 0] >= lower[0]).all() and (trimmed[meets, 1] <= upper[0]).all()
    assert (trimmed[meets, 2] >= lower[1]).all() and (trimmed[meets, 3] <= upper[1]).all()
    inside = cells[meets][(cells[meets, 0] >= lower[0]) & (cells[meets, 1] <= upper[0])]
    inside = inside[(inside[:, 2] >= lower[1]) & (inside[:, 3] <= upper[1])]
    assert np.array_equal(trim_cells_to_region(triangle, inside), inside)
