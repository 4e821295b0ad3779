"""The certifier's bookkeeping of cells and joint leaves: halving cells, splitting joint boxes
into octants, the branch check across face-adjacent leaves, and cell and joint sizes in pose
space (:mod:`.certify`). Cells are arrays (N, 6) of x_lo, x_hi, y_lo, y_hi, phi_lo, phi_hi
[m, rad]; leaves are unit boxes (N, 3) of the joint box (in units of eps)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from ..accuracy.cell_bounds import CellReason
from ..accuracy.interval_kinematics import point_jacobian

#: The item columns the certifier keeps, and the shape of one row of each.
ITEM_SHAPES = {
    "cells": (6,),
    "lo": (3,),
    "hi": (3,),
    "pos": (),
    "ori": (),
    "centre": (3,),
    "box": (3,),
}


def split_cells(cells: np.ndarray, lever: float) -> np.ndarray:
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


def split_leaves(cell, lo, hi):
    """Each joint leaf (unit box lo..hi, (N, 3)) into its 8 octants, with its cell index."""
    middle = 0.5 * (lo + hi)
    parts_lo, parts_hi = [], []
    for index in range(8):
        upper = np.array([(index >> bit) & 1 for bit in range(3)], dtype=bool)
        parts_lo.append(np.where(upper, middle, lo))
        parts_hi.append(np.where(upper, hi, middle))
    return np.tile(cell, 8), np.concatenate(parts_lo), np.concatenate(parts_hi)


def uniform_leaves(levels: np.ndarray):
    """Each cell's joint box (the unit box [-1, 1]^3) as a uniform octree of level
    ``levels[i]`` (8^level leaves): (cell index, lo, hi (M, 3), level (M,))."""
    cell, lo, hi, level = [], [], [], []
    for value in np.unique(levels):
        rows = np.flatnonzero(levels == value)
        count = 2**value
        edges = np.linspace(-1.0, 1.0, count + 1)
        index = np.stack(np.meshgrid(*[np.arange(count)] * 3, indexing="ij"), axis=-1).reshape(
            -1, 3
        )
        cell.append(np.repeat(rows, len(index)))
        lo.append(np.tile(edges[index], (rows.size, 1)))
        hi.append(np.tile(edges[index + 1], (rows.size, 1)))
        level.append(np.full(rows.size * len(index), value))
    if not cell:
        return np.empty(0, int), np.empty((0, 3)), np.empty((0, 3)), np.empty(0, int)
    return np.concatenate(cell), np.concatenate(lo), np.concatenate(hi), np.concatenate(level)


def select_leaves(results, mask) -> dict:
    """The per-leaf arrays the certification keeps, of the leaves where ``mask`` holds."""
    merged = merge_columns(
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


def unproven_leaves(count: int):
    """Placeholder bounds of ``count`` leaves that were not evaluated (budget spent)."""
    nan1, nan3 = np.full(count, np.nan), np.full((count, 3), np.nan)
    return SimpleNamespace(
        reason=np.full(count, CellReason.NOT_PROVEN, dtype=np.int8),
        position=nan1,
        orientation=nan1,
        centre_error=nan3,
        box_radius=nan3,
        enclosure_radius=nan3,
        joint_reach=nan3,
    )


def merge_columns(parts: list[dict]) -> dict:
    return {name: np.concatenate([part[name] for part in parts]) for name in parts[0]}


def same_branch(lo, hi, centre, box, enclosure) -> bool:
    """True when one cell's proven joint leaves (unit boxes lo, hi (n, 3); their d*, D, K)
    carry one branch: for every face-adjacent pair, one leaf's enclosure lies in the other's
    uniqueness box, and the leaves touching dq = 0 hold the nominal pose (|d*| <= D)."""
    touch_zero = np.all((lo <= 0.0) & (hi >= 0.0), axis=1)
    if not np.all(np.abs(centre[touch_zero]) <= box[touch_zero]):
        return False
    if len(lo) == 1:
        return True
    first, second = _adjacent_pairs(lo, hi)
    gap = np.abs(centre[first] - centre[second])
    forward = np.all(gap + enclosure[first] <= box[second], axis=1)
    backward = np.all(gap + enclosure[second] <= box[first], axis=1)
    return bool(np.all(forward | backward))


def branch_needs(lo, hi, centre, enclosure) -> np.ndarray:
    """(n, 3) the uniqueness box each of one cell's leaves (unit boxes lo, hi (n, 3); their
    d*, K) needs for :func:`same_branch` to hold in both directions: at least
    |d*_k - d*_j| + K_k over its face-adjacent leaves k, and |d*| where it touches dq = 0."""
    need = np.zeros_like(centre)
    touch_zero = np.all((lo <= 0.0) & (hi >= 0.0), axis=1)
    need[touch_zero] = np.abs(centre[touch_zero])
    first, second = _adjacent_pairs(lo, hi)
    gap = np.abs(centre[first] - centre[second])
    np.maximum.at(need, second, gap + enclosure[first])
    np.maximum.at(need, first, gap + enclosure[second])
    return need


def _adjacent_pairs(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """The face-adjacent pairs (i < j) of boxes lo, hi (n, 3): touching along one axis,
    overlapping with positive length along the others. Cached by the boxes' bytes: most
    cells' leaves are the same uniform octrees, whose pairs cost O(n^2) each time."""
    key = (lo.shape, lo.tobytes(), hi.tobytes())
    pairs = _PAIRS.get(key)
    if pairs is None:
        if len(_PAIRS) >= _PAIRS_KEPT:
            _PAIRS.clear()
        pairs = _PAIRS[key] = _pairs_of(lo, hi)
    return pairs


#: Pair lists kept by :func:`_adjacent_pairs` (the uniform octrees, and recent mixed ones).
_PAIRS_KEPT = 256
_PAIRS: dict = {}


def _pairs_of(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    meets = (hi[:, None, :] == lo[None, :, :]) | (lo[:, None, :] == hi[None, :, :])
    overlaps = (lo[:, None, :] < hi[None, :, :]) & (lo[None, :, :] < hi[:, None, :])
    adjacent = np.zeros((len(lo), len(lo)), dtype=bool)
    for axis in range(3):
        others = [k for k in range(3) if k != axis]
        adjacent |= meets[..., axis] & overlaps[..., others[0]] & overlaps[..., others[1]]
    return np.nonzero(np.triu(adjacent, 1))


def cell_centres(cells: np.ndarray) -> np.ndarray:
    return np.stack([0.5 * (cells[:, 2 * k] + cells[:, 2 * k + 1]) for k in range(3)], axis=1)


def half_sizes(cells: np.ndarray, lever: float) -> np.ndarray:
    """(N, 3) half widths of the cells in pose-space metres (phi times the lever)."""
    return 0.5 * np.stack(
        [cells[:, 1] - cells[:, 0], cells[:, 3] - cells[:, 2], (cells[:, 5] - cells[:, 4]) * lever],
        axis=1,
    )


def cell_sizes(cells: np.ndarray, lever: float) -> np.ndarray:
    return 2.0 * half_sizes(cells, lever).max(axis=1)


def joint_images(design, items, index, joint_half) -> np.ndarray:
    """(N, 3) the pose-space size of each joint half width, |J_j| r_j at the item's centre
    (position part, with the orientation part times the lever)."""
    centre = cell_centres(items["cells"][index]) + items["centre"][index]
    _, _, inverse = point_jacobian(design, centre)
    lever = max(design.platform_lever, 1e-3)
    size = np.sqrt(inverse[:, 0, :] ** 2 + inverse[:, 1, :] ** 2 + (lever * inverse[:, 2, :]) ** 2)
    return np.nan_to_num(size * joint_half, nan=np.inf)
