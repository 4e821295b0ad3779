"""Points of the input-error bounding box, in units of eps (each coordinate in [-1, 1]).

The box is q_i in [q_i0 - eps_i, q_i0 + eps_i]. Its 8 corners are the extrema of the fourth
kind; its 12 edges carry the maxima of the third kind (paper, section II).
"""

from __future__ import annotations

import itertools

import numpy as np


def box_corners() -> np.ndarray:
    """The 8 corners, (8, 3), in lexicographic sign order (-1, -1, -1) ... (1, 1, 1)."""
    return np.array(list(itertools.product((-1.0, 1.0), repeat=3)))


def box_edge_interiors(points_per_edge: int) -> np.ndarray:
    """Interior points of the 12 edges, ((points_per_edge - 2) * 12, 3).

    Each edge is sampled at ``points_per_edge`` evenly spaced points including both corners
    (the paper's n = 21 is 20 intervals); the corners themselves are left out here so that
    ``np.vstack([box_corners(), box_edge_interiors(n)])`` lists every edge point once.
    """
    if points_per_edge < 2:
        raise ValueError(f"points_per_edge must be >= 2 (got {points_per_edge})")
    inner = np.linspace(-1.0, 1.0, points_per_edge)[1:-1]
    edges = []
    for axis in range(3):
        others = [k for k in range(3) if k != axis]
        for signs in itertools.product((-1.0, 1.0), repeat=2):
            points = np.empty((inner.size, 3))
            points[:, axis] = inner
            points[:, others[0]] = signs[0]
            points[:, others[1]] = signs[1]
            edges.append(points)
    return np.vstack(edges)


def box_edge_points(points_per_edge: int) -> np.ndarray:
    """All distinct points on the 12 edges, corners first, (8 + 12 (n - 2), 3)."""
    return np.vstack([box_corners(), box_edge_interiors(points_per_edge)])


def box_grid(points_per_axis: int) -> np.ndarray:
    """A full grid through the box (faces and interior), (points_per_axis ** 3, 3)."""
    axis = np.linspace(-1.0, 1.0, points_per_axis)
    return np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
